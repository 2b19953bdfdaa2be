"""Bring-up over SDO/NMT against the emulated drive on the virtual bus: the sequence, and each failure in one line.

The drive (:class:`emulator.drive.DriveNode`, served in a thread) plays the emulator's own EDS here; the master
either has no file (``drive.eds`` null: it learns what the drive has over SDO) or that same file. Drives that differ
from the configuration are the emulator's own options (``overrides``, ``bootup``, ``sdo``, ``eds``); behaviour a
real drive has and the emulator does not (a late 0x6061, a fault during bring-up) is hooked into the real node's
object callbacks. The real drives' files: ``test_drives_eds.py``; the exit paths: ``test_bringup_exit.py``.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import can
import pytest

from emulator.nmt import NmtState
from emulator.od import EDS_PATH
from flexrt.bus.resolve import open_bus
from flexrt.config import BusConfig
from flexrt.errors import BringUpError
from flexrt.master.bringup.session import MASTER_NODE_ID, DriveSession, bringup_filters
from flexrt.protocol import cia301
from flexrt.protocol import cia402 as c
from flexrt.protocol.cia301 import mapping
from tests.support.bringup import Parts, parts_factory
from tests.support.config import make_config
from tests.support.lockstep import drain


@pytest.fixture
def make() -> Iterator[Callable[..., Parts]]:
    """``make(cfg=None, drive_cfg=None, **drive_options)``: :class:`Parts`, closed after the test."""
    yield from parts_factory()


def test_bringup_writes_the_protocol_and_starts_the_node(make) -> None:
    p = make(make_config(drive={"quick_stop_option": 1, "abort_connection_option": 2}))
    cfg, w = p.cfg, p.downloads
    info = p.session.bring_up()
    assert info.rated_torque_mNm == 1000 and info.link_counts_per_rev == 2**17 and info.motor_counts_per_rev == 2**17
    assert info.device_type == c.DEVICE_TYPE_402 and info.supported_modes & c.SUPPORTED_MODES_CST_BIT
    assert (info.rpdos, info.tpdos, info.consumer_sub, info.link_object) == (1, 3, 1, "0x60E4:1")
    assert w.u32(0x1400, 1) == 0x201 and w.u32(0x1400, 2) == 1
    assert [w.u32(0x1600, i) for i in range(3)] == [2, mapping(0x6040, 0, 16), mapping(0x6071, 0, 16)]
    # compact layout: TPDO1 = statusword, link position, torque actual; TPDO2 and TPDO3 disabled
    assert w.u32(0x1800, 1) == 0x181 and w.u32(0x1800, 2) == 1
    assert [w.u32(0x1A00, i) for i in range(4)] == [3, mapping(0x6041, 0, 16), mapping(0x60E4, 1, 32),
                                                    mapping(0x6077, 0, 16)]
    assert [w.u32(0x1801, 1), w.u32(0x1802, 1)] == [0x281 | cia301.COB_INVALID, 0x381 | cia301.COB_INVALID]
    assert w.u32(0x1006, 0) == 1000
    assert w.u32(0x1017, 0) == cfg.drive.heartbeat_ms
    assert w.u32(0x1016, 1) == (MASTER_NODE_ID << 16) | cfg.drive.heartbeat_timeout_ms
    assert (w.u32(0x6007, 0), w.u32(0x605A, 0)) == (2, 1)  # drive.abort_connection_option, quick_stop_option
    assert w.u32(0x6072, 0) == cfg.drive.max_torque_permille and w.u32(0x6087, 0) == cfg.drive.torque_slope_permille_s
    assert w.data[(c.OD_MODES, 0)] == bytes([10])
    # 0x60C2 = 1 ms (1 x 10^-3 s, the index as found): the emulated drive has what real CST drives have, no note
    assert w.u32(c.OD_INTERPOLATION_PERIOD, 1) == 1 and (c.OD_INTERPOLATION_PERIOD, 2) not in w.data
    assert info.notes == ()
    p.wait_nmt(NmtState.OPERATIONAL)
    # the drive took the mapping: it sends exactly the compact TPDO1 on SYNC
    tpdos = p.drive.pdos.tpdos
    assert [t.enabled for t in tpdos] == [True, False, False]
    assert tpdos[0].keys == ((0x6041, 0), (0x60E4, 1), (0x6077, 0)) and tpdos[0].size == 8
    frames = drain(p.sniffer)
    nmt = [bytes(m.data) for m in frames if m.arbitration_id == 0]
    assert nmt[0] == bytes([cia301.NMT_RESET_COMM, 1]) and nmt[-1] == bytes([cia301.NMT_START, 1])
    # the master heartbeat runs (0x700 + master id), and never SYNC or RPDO during bring-up
    time.sleep(0.25)
    frames += drain(p.sniffer)
    ids = {m.arbitration_id for m in frames}
    assert 0x700 + MASTER_NODE_ID in ids and cia301.SYNC_ID not in ids and 0x201 not in ids
    p.session.close()  # before a hand-over: consumer disarmed, pre-operational
    p.wait_nmt(NmtState.PRE_OPERATIONAL)
    assert w.u32(0x1016, 1) == 0


def test_without_a_file_the_dictionary_is_learnt_over_sdo(make) -> None:
    """No drive.eds: the RemoteNode's dictionary starts empty and holds, after bring-up, what the drive answered
    (with CiA types) and nothing it lacks; the PDOs are counted by probing 0x1400 + n / 0x1800 + n."""
    p = make()
    d = p.session.dictionary
    assert len(p.session.node.object_dictionary) == 0 and not d.from_file
    info = p.session.bring_up()
    assert (info.rpdos, info.tpdos) == (1, 3)
    assert d.has(c.OD_STATUSWORD) and d.variable(c.OD_STATUSWORD).data_type == cia301.DT_UNSIGNED16
    assert d.variable(0x60E4, 1).data_type == cia301.DT_INTEGER32
    assert d.has(c.OD_INTERPOLATION_PERIOD, 1) and not d.has(0x1401, 1) and not d.has(0x1803, 1)
    assert d.mappable(c.OD_STATUSWORD) is None  # unknown without a file: the drive decides when mapping
    p.wait_nmt(NmtState.OPERATIONAL)
    assert p.drive.objs.value(c.OD_MODES_DISPLAY) == c.MODE_CST and p.drive.counters.internal_errors == 0


def test_with_the_file_no_upload_asks_what_exists(make) -> None:
    """drive.eds: the file says what the drive has, so no probing uploads (fewer SDO requests), same result."""
    p_none = make()
    p_none.session.bring_up()
    p_file = make(make_config(drive={"eds": str(EDS_PATH)}))
    info = p_file.session.bring_up()
    assert p_file.session.dictionary.from_file and info.eds == str(EDS_PATH)
    assert p_file.drive.counters.sdo_requests < p_none.drive.counters.sdo_requests - 15
    assert p_file.downloads.data == p_none.downloads.data


@pytest.mark.parametrize("drive_options, message", [
    ({"overrides": {(0x1000, 0): 0x00020191}},
     r"^bring-up step 'read 0x1000 device type': not a CiA 402 drive: device type 0x00020191 \(profile 401, "
     r"expected 402\)$"),
    ({"overrides": {(0x6502, 0): 0x0000007F}},
     r"^bring-up step 'read 0x6502 supported modes': cyclic synchronous torque not supported \(0x6502 = "
     r"0x0000007F, bit 9 clear\)$"),
    ({"overrides": {(0x6076, 0): 2000}},
     r"^bring-up step 'read 0x6076 rated torque': rated torque 2000 mN m, configured drive.rated_torque_mNm = 1000 "
     r"\(the torque scale must equal 0x6076\)$"),
    ({"overrides": {(0x6076, 0): 0}},
     r"^bring-up step 'read 0x6076 rated torque': 0x6076 rated torque is 0 on the drive: set the motor's rated "
     r"torque \(drive.sdo: \[\{object: '0x6076', value: <mN m>\}\]\) or set it with the drive's tool$"),
    ({"overrides": {(0x608F, 1): 4096}},
     r"^bring-up step 'read 0x608F:1 motor encoder resolution': 4096 counts per 1 rev \(4096 per rev\), configured "
     r"drive.motor_counts_per_rev = 131072: set drive.motor_counts_per_rev to the encoder's counts per revolution$"),
    ({"overrides": {(0x60EB, 1): 2}},
     r"^bring-up step 'read 0x60E6:1 link encoder resolution': 131072 counts per 2 rev \(65536 per rev\), "
     r"configured drive.link_counts_per_rev = 131072"),
    ({"overrides": {(cia301.OD_IDENTITY, 1): 0x1234}},
     r"^bring-up step 'read 0x1018 identity': vendor/product 0x00001234/0x00402001, configured drive.vendor_id/"
     r"product_code 0x00000F1E/0x00402001$"),
    ({"bootup": False}, r"^bring-up step 'wait for boot-up': no boot-up from node 1 within 0.5 s: nothing from node "
                        r"1: drive powered and connected, the bus up at the drive's bitrate\? \(a wrong bitrate shows "
                        r"as error frames on a real controller; a bus-off one stays silent without restart-ms\)$"),
])
def test_bringup_failures_name_the_step(make, drive_options: dict[str, Any], message: str) -> None:
    p = make(**drive_options)
    with pytest.raises(BringUpError, match=message):
        p.session.bring_up()


def test_bringup_sdo_timeout_message(make) -> None:
    # the drive does not answer SDO (boot-up still comes)
    p = make(make_config(supervision={"sdo_timeout": 0.1}), sdo=False)
    with pytest.raises(BringUpError, match=r"^bring-up step 'read 0x1000 device type': SDO timeout after 0.1 s "
                                           r"\(node 1's heartbeat is on the bus \(pre-operational\) but an SDO "
                                           r"answer did not come: another master busy with it, or its SDO server "
                                           r"elsewhere\)$"):
        p.session.bring_up()
    assert p.drive.counters.sdo_requests == 0 and p.drive.counters.ignored_frames >= 1


def test_link_revolutions_0x60EB_are_used(make) -> None:
    """0x60E6:1 increments per 0x60EB:1 revolutions: 2^18 per 2 is the configured 2^17 per revolution."""
    p = make(overrides={(0x60E6, 1): 2**18, (0x60EB, 1): 2})
    assert p.session.bring_up().link_counts_per_rev == 2**17


@pytest.mark.parametrize("drive, message", [
    ({"link_position": "0x2000:1", "eds": str(EDS_PATH)},  # a diagnostics counter of the emulated drive: UNSIGNED32
     r"^bring-up step 'check TPDO1 0x2000:1': 0x2000:1 link position is not an INTEGER32 \(data type 0x0007\): set "
     r"drive.link_position to the object carrying the link encoder"),
    ({"link_position": "0x2000:1"},  # without a file the type is not known: the drive refuses the mapping
     r"^bring-up step 'map TPDO1': the drive refuses to map 0x6041:0, 0x2000:1, 0x6077:0 \(SDO abort 0x06040041 "
     r"\(object cannot be mapped to the PDO\)\): set drive.link_position to the object carrying the link encoder"),
    ({"link_position": "0x21A0:0"},
     r"^bring-up step 'check TPDO1 0x21A0:0': 0x21A0:0 link position is not in the drive's dictionary \(none over "
     r"SDO\): set drive.link_position"),
    ({"link_position": "0x60E4:2", "eds": str(EDS_PATH)},
     r"^bring-up step 'check TPDO1 0x60E4:2': 0x60E4:2 link position is not in the drive's dictionary "
     r"\(flexrt_drive.eds\): set drive.link_position"),
    ({"torque_scale": "rated_current", "torque_constant": 0.1},
     r"^bring-up step 'read 0x6075:0 rated current': 0x6075:0 rated current is not in the drive's dictionary \(none "
     r"over SDO\): set drive.rated_current to the drive's motor rated current object \[mA\]"),
    ({"sdo": [{"object": "0x6072", "value": 500}]},
     r"^bring-up step 'drive.sdo\[0\] write 0x6072:0': no EDS types 0x6072:0: give drive.sdo\[0\].size \(1, 2 or 4\) "
     r"and drive.sdo\[0\].signed$"),
    ({"sdo": [{"object": "0x6072", "value": 500, "size": 4}], "eds": str(EDS_PATH)},
     r"^bring-up step 'drive.sdo\[0\] write 0x6072:0': 0x6072:0 has 2 bytes in the drive's EDS, drive.sdo\[0\].size "
     r"is 4$"),
    ({"sdo": [{"object": "0x6099", "value": 1}], "eds": str(EDS_PATH)},
     r"^bring-up step 'drive.sdo\[0\] write 0x6099:0': 0x6099:0 is not in the drive's dictionary \(flexrt_drive.eds\): "
     r"drive.sdo\[0\] names an object the drive does not have$"),
    ({"sdo": [{"object": "0x6099", "value": 1, "size": 2}]},
     r"^bring-up step 'drive.sdo\[0\] write 0x6099:0': SDO abort 0x06020000 \(object does not exist\)$"),
])
def test_configuration_the_drive_does_not_fit_fails_in_one_line(make, drive: dict[str, Any], message: str) -> None:
    """The master's config names what the drive lacks (the drive itself plays the plain configuration)."""
    p = make(make_config(drive=drive), make_config())
    with pytest.raises(BringUpError, match=message):
        p.session.bring_up()


def test_extra_sdo_writes_come_last_typed_by_the_file_or_the_config(make) -> None:
    """drive.sdo goes after the PDOs and bring-up's own writes (the user's value wins); without a file its size
    types it, with one the file does."""
    for drive in ({"sdo": [{"object": "0x6072", "value": 700, "size": 2}]},
                  {"eds": str(EDS_PATH), "sdo": [{"object": "0x6072", "value": 700}]}):
        p = make(make_config(drive=drive))
        order: list[tuple[int, int]] = []
        p.drive.objs.add_write_callback(lambda index, subindex, od, data, order=order: order.append((index, subindex)))
        p.session.bring_up()
        assert order.count((0x6072, 0)) == 2 and order.index((0x6072, 0)) > order.index((0x1A00, 0))
        assert p.downloads.u32(0x6072, 0) == 700 and p.drive.torque.max_permille == 700


def _late_mode_display(p: Parts, stale_reads: int | None) -> list[int]:
    """0x6061 answers the old mode 0 to the first ``stale_reads`` reads (None: to every read); returns the list of
    the values the drive answered."""
    reads: list[int] = []

    def read(index: int, subindex: int, od: object) -> int | None:
        if (index, subindex) != (c.OD_MODES_DISPLAY, 0):
            return None
        reads.append(0 if stale_reads is None or len(reads) < stale_reads else p.drive.device.mode)
        return reads[-1]

    p.drive.objs._read_callbacks.insert(0, read)  # canopen's LocalNode: the first answer wins, so before the drive's
    return reads


def test_mode_display_is_polled_until_it_confirms_cst(make) -> None:
    """A drive whose 0x6061 follows 0x6060 only after a while (5 reads of the old mode) still comes up."""
    p = make()
    reads = _late_mode_display(p, 5)
    p.session.bring_up()
    assert reads == [0, 0, 0, 0, 0, c.MODE_CST]


def test_mode_display_that_never_confirms_fails_after_the_timeout(make) -> None:
    p = make(make_config(supervision={"sdo_timeout": 0.05}))
    reads = _late_mode_display(p, None)
    t0 = time.monotonic()
    with pytest.raises(BringUpError, match=r"^bring-up step 'read 0x6061 mode display': mode 0 0.5 s after 0x6060 = "
                                           r"10, expected 10 \(cyclic synchronous torque\): the drive did not switch$"):
        p.session.bring_up()
    assert 0.5 <= time.monotonic() - t0 < 3.0 and len(reads) > 5 and set(reads) == {0}


def _fault_at_bringup(p: Parts, again: bool = False) -> None:
    """The drive faults (EMCY 0x7305, encoder) while bring-up reads its identity, after the reset communication;
    ``again``: it faults anew at each fault reset as well (a cause that stays)."""
    state = {"done": False}

    def fault(index: int, sub: int) -> None:
        if (index, sub) == (c.OD_SUPPORTED_MODES, 0) and not state["done"]:
            state["done"] = True
            p.drive.raise_fault(cia301.EMCY_ENCODER)

    p.on_read(fault)
    if again:
        def refault(index: int, subindex: int, od: object, data: bytes) -> None:
            if (index, subindex) == (c.OD_CONTROLWORD, 0) and int.from_bytes(data, "little") & 0x80:
                p.drive.raise_fault(cia301.EMCY_OVERCURRENT)

        p.drive.objs.add_write_callback(refault)


def test_a_drive_in_fault_is_reported_with_its_error_code(make) -> None:
    p = make()
    _fault_at_bringup(p)
    with pytest.raises(BringUpError, match=r"^bring-up step 'drive state': the drive is in Fault \(statusword "
                                           r"0x0[0-9A-F]{3}; error code 0x7305 encoder fault; error register 0x21; "
                                           r"no error history 0x1003\): remove the cause, then set "
                                           r"drive.fault_reset: true \(or reset the fault with the drive's tool\)$"):
        p.session.bring_up()
    assert (c.OD_CONTROLWORD, 0) not in p.downloads.data  # no reset without drive.fault_reset


def test_fault_reset_is_opt_in_and_the_drive_leaves_fault(make) -> None:
    p = make(make_config(drive={"fault_reset": True}))
    _fault_at_bringup(p)
    info = p.session.bring_up()
    assert info.notes[0].startswith("the drive was in Fault (error code 0x7305 encoder fault; error register 0x21;")
    assert info.notes[0].endswith("fault reset, now switch on disabled")
    assert p.downloads.data[(c.OD_CONTROLWORD, 0)] == bytes(2)  # the edge 0x00 -> 0x80, then 0x00 again
    p.wait_nmt(NmtState.OPERATIONAL)
    assert p.drive.state is c.DriveState.SWITCH_ON_DISABLED


def test_a_fault_that_stays_after_the_reset_fails_in_one_line(make) -> None:
    p = make(make_config(drive={"fault_reset": True}, supervision={"sdo_timeout": 0.05}))
    _fault_at_bringup(p, again=True)
    with pytest.raises(BringUpError, match=r"^bring-up step 'fault reset': the drive stays in Fault 0.5 s after a "
                                           r"fault reset \(error code 0x2220 over-current; .*before: error code "
                                           r"0x7305 encoder fault.*\): remove the cause of the fault$"):
        p.session.bring_up()


def test_standard_layout_maps_three_tpdos(make) -> None:
    p = make(make_config(drive={"pdo_layout": "standard"}))
    p.session.bring_up()
    p.wait_nmt(NmtState.OPERATIONAL)
    assert [t.keys for t in p.drive.pdos.tpdos] == [((0x6041, 0), (0x6077, 0), (0x6061, 0)),
                                                     ((0x6064, 0), (0x606C, 0)), ((0x60E4, 1),)]
    assert all(t.enabled and t.transmission_type == 1 for t in p.drive.pdos.tpdos)


def test_an_unreadable_file_fails_before_any_frame(tmp_path) -> None:
    bad = tmp_path / "drive.eds"
    bad.write_text("[1000]\nObjectType=0x7\nDataType=0x0007\nAccessType=ro\nDefaultValue=zz\n")
    cfg = make_config(drive={"eds": str(bad)})
    bus = can.Bus(interface="virtual", channel="bringup-bad-eds")
    try:
        with pytest.raises(BringUpError, match=r"^bring-up step 'load drive.eds': cannot read .*drive.eds: "):
            DriveSession(cfg, open_bus(BusConfig("virtual", "bringup-bad-eds"), bringup_filters(1)))
    finally:
        bus.shutdown()


def eds_without(tmp_path: Path, *indices: int) -> Path:
    """The emulator's EDS without the objects ``indices`` (their sections and sub-sections)."""
    keep, skip = [], False
    for line in EDS_PATH.read_text().splitlines():
        if line.startswith("["):
            skip = any(line.upper().startswith(f"[{i:04X}]") or line.upper().startswith(f"[{i:04X}SUB")
                       for i in indices)
        if not skip:
            keep.append(line)
    path = tmp_path / "reduced.eds"
    path.write_text("\n".join(keep) + "\n")
    return path


@pytest.mark.parametrize("index, message", [
    (0x6502, r"^bring-up step 'read 0x6502 supported modes': 0x6502:0 supported drive modes is not in the drive's "
             r"dictionary \(none over SDO\): the drive does not say which modes it supports, so cyclic synchronous "
             r"torque cannot be confirmed$"),
    (0x6077, r"^bring-up step 'check 0x6077 torque actual value': 0x6077:0 torque actual value is not in the drive's "
             r"dictionary \(none over SDO\): a CiA 402 drive in cyclic synchronous torque needs it$"),
    (0x1017, r"^bring-up step 'write 0x1017 producer heartbeat': 0x1017:0 producer heartbeat time is not in the "
             r"drive's dictionary \(none over SDO\): the control loop watches the drive's heartbeat$"),
])
def test_a_required_object_the_drive_lacks_fails_in_one_line(make, tmp_path: Path, index: int, message: str) -> None:
    """The drive plays a file without the object; the master, without a file, learns it is absent."""
    p = make(make_config(), eds=eds_without(tmp_path, index))
    with pytest.raises(BringUpError, match=message):
        p.session.bring_up()


def test_optional_objects_the_drive_lacks_are_noted_and_skipped(make, tmp_path: Path) -> None:
    p = make(make_config(), eds=eds_without(tmp_path, 0x1006, 0x60C2, 0x1016, 0x6007, 0x605A, 0x6087, 0x6072))
    info = p.session.bring_up()
    assert info.consumer_sub is None
    assert [n.split(" not ")[0] for n in info.notes] == [
        "0x1006:0 communication cycle period", "0x60C2:1 interpolation time period", "0x1016:1 consumer heartbeat time",
        "0x6007:0 abort connection option code", "0x605A:0 quick stop option code", "0x6087:0 torque slope",
        "0x6072:0 max torque"]
    written = {index for index, _ in p.downloads.data}
    assert not written & {0x1006, 0x60C2, 0x1016, 0x6007, 0x605A, 0x6087, 0x6072}


@pytest.mark.parametrize("name", ["maxon-epos4", "elmo-gold", "nanotec-c5e"])
def test_a_shipped_profile_comes_up_on_the_emulators_own_dictionary(make, root: Path, name: str) -> None:
    """No vendor file (a plain clone): the emulator's own dictionary plays the profile's drive, with the vendor
    objects it names added (Elmo's link 0x20A0:0, Nanotec's rated current 0x203B:1 and peak current 0x2031:0), and
    bring-up, learning the dictionary over SDO, brings it up on them."""
    drive: dict[str, Any] = {"profile": str(root / "config" / "drives" / f"{name}.yaml")}
    if name == "nanotec-c5e":
        drive["torque_constant"] = 0.1  # the motor's
    p = make(make_config(drive=drive))
    info = p.session.bring_up()
    d = p.cfg.drive
    assert p.drive.objs.own and d.eds is None and info.link_object == str(d.link_position)
    assert info.rated_current_mA == (10000 if name == "nanotec-c5e" else None)
    assert not [n for n in info.notes if "not on the drive" in n], info.notes
