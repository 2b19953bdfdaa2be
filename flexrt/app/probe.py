"""``flexrt probe``: what a drive has, read over SDO uploads only, against what the config says of it.

Contract: :func:`probe` sends nothing but SDO upload requests (initiate / segment) to ``drive.node_id`` - no NMT
command, no SDO download, no SYNC, no PDO, no heartbeat - so the drive's NMT state and parameters are left as found. It
reuses the bring-up's checks (:mod:`flexrt.master.bringup.drivechecks`, :mod:`flexrt.master.bringup.faultreset`,
:func:`flexrt.master.bringup.pdoconfig.check_objects`) on a :class:`~flexrt.master.bringup.session.DriveSession` that
never runs its bring-up: each :class:`~flexrt.errors.BringUpError` a check raises becomes one line of ``reasons`` and
the other checks go on. ``reasons`` empty: this config would bring this drive up. An object that ``drive.sdo`` writes is
judged by the value written there (bring-up writes before it checks), with a note of what the drive holds. A drive
without cyclic synchronous torque (:class:`~flexrt.master.bringup.drivechecks.UnsupportedDriveError`) has that one
reason only: no setting helps.

A drive that does not answer at all (dead bus, wrong node id) is one :class:`BringUpError` raised by :func:`probe`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace
from typing import Any

import can
from canopen.sdo import SdoAbortedError, SdoCommunicationError

from flexrt.bus.resolve import open_bus, resolve_bus
from flexrt.config import BusConfig, ObjectRef, RunConfig
from flexrt.errors import BringUpError, BusError
from flexrt.master.bringup import drivechecks, faultreset, pdoconfig
from flexrt.master.bringup.dictionary import object_name
from flexrt.master.bringup.sdoaccess import DriveSdo
from flexrt.master.bringup.session import DriveSession, settle_timeout
from flexrt.protocol import bustime, cia301
from flexrt.protocol import cia402 as c

DEFAULT_BITRATE = 1_000_000  # [bit/s]
OD_SYNC_COUNTER = 0x1019  # synchronous counter overflow value (CiA 301)
SYNC_DLC = 0  # the master's SYNC carries no counter
EVIDENCE_WAIT = 1.0  # [s] a silent drive: this long more for an error frame or its heartbeat, before saying why


def probe_bus(cfg: RunConfig, bus_cfg: BusConfig, bitrate: float = DEFAULT_BITRATE) -> dict[str, Any]:
    """Resolve ``bus_cfg`` (``auto`` as ``flexrt run`` does), open a bring-up Bus on it and :func:`probe`."""
    with resolve_bus(bus_cfg) as resolved:  # unfiltered: what else is on the bus says why a drive is silent
        report = probe(cfg, open_bus(resolved.config, None), bitrate)
        report["bus"] = resolved.description
        return report


def probe(cfg: RunConfig, bus: can.BusABC, bitrate: float = DEFAULT_BITRATE) -> dict[str, Any]:
    """The report (a JSON-able dict, ``reasons`` and ``notes`` lists of one-line strings) of the drive on ``bus``;
    ``bus`` is owned (shut down on return)."""
    session = DriveSession(cfg, bus)
    session.sdo.planned = {(w.object.index, w.object.sub): w.value for w in cfg.drive.sdo}  # judged as bring-up's
    try:
        _alive(session)
        return _report(cfg, session.sdo, bitrate)
    finally:
        session.close()  # never brought up: only the disconnect, nothing sent


def _alive(session: DriveSession) -> None:
    """One upload of 0x1018:1: an abort is an answer too; no answer is the one line, with the likely cause from what the
    bus carried meanwhile (:class:`~flexrt.master.bringup.buswatch.BusWatch`: error frames, heartbeats, other nodes)."""
    node, timeout = session.node_id, session.cfg.supervision.sdo_timeout
    try:
        session.node.sdo.upload(cia301.OD_IDENTITY, 1)
    except SdoAbortedError:
        pass
    except SdoCommunicationError:
        session.watch.evidence(EVIDENCE_WAIT)
        raise BringUpError(f"no SDO answer from node {node} within {timeout:g} s: {session.watch.cause()}") from None
    except (can.CanError, OSError) as e:
        raise BusError(f"CAN error while probing node {node}: {e}") from None


def _report(cfg: RunConfig, sdo: DriveSdo, bitrate: float) -> dict[str, Any]:
    d = cfg.drive
    reasons: list[str] = []
    unsupported = ""

    def check(fn: Callable[..., object], *args: Any) -> bool:
        return _collect(reasons, fn, *args)

    identity = {key: _value(sdo, cia301.OD_IDENTITY, sub) for sub, key in
                ((1, "vendor_id"), (2, "product_code"), (3, "revision"), (4, "serial"))}
    check(drivechecks.check_identity, sdo, d)
    modes = _value(sdo, c.OD_SUPPORTED_MODES)
    try:
        drivechecks.check_modes(sdo)
    except drivechecks.UnsupportedDriveError as e:  # no setting helps: the one reason (the report is still made)
        unsupported = str(e)
    except BringUpError as e:
        reasons.append(str(e))
    check(sdo.require, "check 0x1017 producer heartbeat", cia301.OD_PRODUCER_HEARTBEAT, 0,
          "the master watches the drive's heartbeat", "producer heartbeat time")
    torque = _torque_scale(sdo, cfg)
    check(drivechecks.check_torque_scale, sdo, d)
    resolutions = {}
    for which, ref, counts in (("motor", d.motor_resolution, d.motor_counts_per_rev),
                               ("link", d.link_resolution, d.link_counts_per_rev)):
        resolutions[which] = {"object": str(ref) if ref else None, "found": _counts(sdo, ref),
                              "configured": counts}
        check(drivechecks.check_resolution, sdo, ref, counts, which)
    fault = _fault(sdo)
    try:
        faultreset.clear_fault(sdo, False, settle_timeout(cfg))  # reset False: reads only
    except BringUpError as e:
        (sdo.notes if d.fault_reset else reasons).append(
            str(e) + (" (drive.fault_reset: true, bring-up resets it)" if d.fault_reset else ""))
    pdos = _pdos(sdo, cfg, reasons)
    load = _load(cfg, pdos, bitrate)
    if load["load"] >= 1.0:
        reasons.append(f"bus load: the cycle's frames take {100 * load['load']:.0f} % of {bitrate:g} bit/s at "
                       f"{cfg.rate_hz:g} Hz: lower rate_hz or use pdo_layout: compact")
    elif load["load_worst_case"] >= 1.0:
        sdo.note(f"bus load up to {100 * load['load_worst_case']:.0f} % with worst-case bit stuffing")
    if unsupported:
        reasons[:] = [unsupported]
    report: dict[str, Any] = {
        "node_id": d.node_id, "eds": d.eds,
        "identity": {"device_type": _value(sdo, cia301.OD_DEVICE_TYPE), **identity,
                     "configured": {"vendor_id": d.vendor_id, "product_code": d.product_code}},
        "modes": {"supported": modes, "cst": bool(modes is not None and modes & c.SUPPORTED_MODES_CST_BIT)},
        "torque_scale": torque, "resolutions": resolutions, "timing": _timing(sdo, cfg), "fault": fault,
        "pdos": pdos, "bus_load": load, "reasons": reasons, "notes": list(dict.fromkeys(sdo.notes)),
        "ok": not reasons,
    }
    report["yaml"] = drive_yaml(cfg, report)
    return report


def _collect(reasons: list[str], fn: Callable[..., object], *args: Any) -> bool:
    """``fn(*args)``; False after adding the message of a BringUpError it raised to ``reasons``."""
    try:
        fn(*args)
    except BringUpError as e:
        reasons.append(str(e))
        return False
    return True


def _value(sdo: DriveSdo, index: int, sub: int = 0) -> int | None:
    """The object's value, None if absent or unreadable (the checks say why where it matters)."""
    try:
        var = sdo.find("probe", index, sub)
        return None if var is None else sdo.read_var(f"read {object_name(index, sub)}", var)
    except BringUpError:
        return None


def _torque_scale(sdo: DriveSdo, cfg: RunConfig) -> dict[str, Any]:
    """What the drive's torque scale is, per ``drive.torque_scale``: 0x6076, or rated current x torque constant."""
    d = cfg.drive
    if d.torque_scale == "rated_torque":
        found = _value(sdo, c.OD_RATED_TORQUE)
        return {"kind": d.torque_scale, "object": str(ObjectRef(c.OD_RATED_TORQUE)), "raw": found,
                "found_mNm": found, "configured_mNm": d.rated_torque_mNm}
    current = _value(sdo, d.rated_current.index, d.rated_current.sub)
    torque = round(current * d.torque_constant) if current is not None and d.torque_constant else None
    peak = _value(sdo, d.peak_current.index, d.peak_current.sub) if d.peak_current else None
    return {"kind": d.torque_scale, "object": str(d.rated_current), "raw": current, "rated_current_mA": current,
            "torque_constant": d.torque_constant, "found_mNm": torque, "configured_mNm": d.rated_torque_mNm,
            "peak_current_mA": peak}


def _counts(sdo: DriveSdo, ref: ObjectRef | None) -> float | None:
    """Counts per revolution the drive reports at ``ref`` (with its revolutions object where CiA 402 pairs one)."""
    if ref is None or (increments := _value(sdo, ref.index, ref.sub)) is None:
        return None
    rev_ref = drivechecks.revolutions_of(ref)
    revolutions = _value(sdo, rev_ref.index, rev_ref.sub) if rev_ref else None
    revolutions = revolutions or 1
    return increments // revolutions if increments % revolutions == 0 else increments / revolutions


def _timing(sdo: DriveSdo, cfg: RunConfig) -> dict[str, Any]:
    value = _value(sdo, c.OD_INTERPOLATION_PERIOD, c.INTERPOLATION_VALUE_SUB)
    index = _value(sdo, c.OD_INTERPOLATION_PERIOD, c.INTERPOLATION_INDEX_SUB)
    period = None if value is None else value * 10.0 ** (-3 if index is None else index)
    return {"interpolation_period_s": period, "interpolation_value": value, "interpolation_index": index,
            "sync_period_us": _value(sdo, cia301.OD_SYNC_PERIOD), "sync_counter": _value(sdo, OD_SYNC_COUNTER),
            "configured_period_s": cfg.period}


def _fault(sdo: DriveSdo) -> dict[str, Any]:
    sw = _value(sdo, c.OD_STATUSWORD)
    state = c.decode_state(sw) if sw is not None else None
    code = _value(sdo, c.OD_ERROR_CODE)
    try:
        history = faultreset.error_history(sdo)
    except BringUpError:
        history = None
    return {"statusword": sw, "state": state.value if state else None, "error_code": code,
            "error_code_text": faultreset.describe_code(code) if code is not None else None,
            "error_register": _value(sdo, cia301.OD_ERROR_REGISTER),
            "history": None if history is None else [faultreset.describe_code(e & 0xFFFF) for e in history]}


def _pdos(sdo: DriveSdo, cfg: RunConfig, reasons: list[str]) -> list[dict[str, Any]]:
    """Each PDO of ``drive.pdo_layout`` and its entries, from the dictionary; the bring-up's checks per entry."""
    d, out = cfg.drive, []
    numbers: dict[bool, list[int]] = {}
    try:
        with sdo.step("count PDOs"):
            numbers = {r: sdo.dictionary.pdo_numbers(r) for r in (True, False)}
    except BringUpError as e:
        reasons.append(str(e))
    for p in pdoconfig.planned(d.node_id, d.pdo_layout, d.link_position):
        if not p.enabled:
            continue
        receive = cia301.is_receive_pdo_parameter(p.comm)
        number = p.comm - (cia301.RPDO_COMM if receive else cia301.TPDO_COMM) + 1
        has = number in numbers.get(receive, ())
        if not has:
            reasons.append(str(sdo.fail(f"map {p.name}", f"the drive has no {p.name} "
                                        f"({object_name(p.comm, cia301.PDO_COB_ID_SUB)} is not in its dictionary)")))
        entries, bits_total = [], 0
        for entry in p.entries or ():
            index, sub, bits = cia301.unmapping(entry)
            bits_total += bits
            is_link = (index, sub) == (d.link_position.index, d.link_position.sub)
            ok = _collect(reasons, pdoconfig.check_objects, sdo, (replace(p, entries=(entry,)),), d.link_position)
            var = _find(sdo, index, sub)
            entries.append({"object": object_name(index, sub), "bits": bits, "link": is_link,
                            "present": var is not None, "dictionary_bits": len(var) if var is not None else None,
                            "access": var.access_type if var is not None else None,
                            "direction_ok": bool(var is not None and (var.writable if receive else var.readable)),
                            "mappable": sdo.dictionary.mappable(index, sub), "ok": ok})
        fits = bits_total <= 64
        if not fits:
            reasons.append(str(sdo.fail(f"map {p.name}", f"{p.name} maps {bits_total} bits, a CAN frame carries 64")))
        out.append({"name": p.name, "cob_id": p.cob_id, "on_drive": has, "bits": bits_total, "fits": fits,
                    "entries": entries})
    return out


def _find(sdo: DriveSdo, index: int, sub: int) -> Any:
    try:
        return sdo.find("probe", index, sub)
    except BringUpError:
        return None


def _load(cfg: RunConfig, pdos: list[dict[str, Any]], bitrate: float) -> dict[str, Any]:
    """SYNC, RPDO1 and the layout's TPDOs each cycle at ``rate_hz`` on ``bitrate`` (:func:`bustime.cycle_load`)."""
    dlcs = [SYNC_DLC, *((p["bits"] + 7) // 8 for p in pdos)]
    best, worst = bustime.cycle_load(dlcs, bitrate, cfg.rate_hz)
    return {"bitrate": bitrate, "rate_hz": cfg.rate_hz, "frames": len(dlcs), "dlcs": dlcs, "load": best,
            "load_worst_case": worst}


def drive_yaml(cfg: RunConfig, report: dict[str, Any]) -> str:
    """A ``drive:`` section matching what the probe found (config values where nothing was found)."""
    d, ident, torque = cfg.drive, report["identity"], report["torque_scale"]

    def hexa(v: int | None, fallback: int) -> str:
        return f"0x{fallback if v is None else v:X}"

    lines = ["drive:", f"  node_id: {d.node_id}"]
    if d.eds:
        lines.append(f"  eds: '{d.eds}'")
    lines += [f"  vendor_id: {hexa(ident['vendor_id'], d.vendor_id)}",
              f"  product_code: {hexa(ident['product_code'], d.product_code)}",
              f"  torque_scale: {d.torque_scale}"]
    if d.torque_scale == "rated_current":
        lines += [f"  rated_current: '{d.rated_current}'  # found {torque['rated_current_mA']} mA",
                  f"  torque_constant: {d.torque_constant}"]
        if d.peak_current:
            lines.append(f"  peak_current: '{d.peak_current}'  # found {torque['peak_current_mA']} mA")
    found = torque["found_mNm"]
    lines.append(f"  rated_torque_mNm: {found}" if found else "  # rated_torque_mNm: not found on the drive")
    for which in ("motor", "link"):
        r = report["resolutions"][which]
        counts = r["found"]
        lines.append(f"  {which}_resolution: {repr(r['object']) if counts is not None else 'null'}")
        if isinstance(counts, int):
            lines.append(f"  {which}_counts_per_rev: {counts}")
    lines += [f"  link_position: '{d.link_position}'", f"  pdo_layout: {d.pdo_layout}"]
    return "\n".join(lines) + "\n"
