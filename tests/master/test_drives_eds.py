"""Bring-up of the real drives' published EDS/DCF files (``../shared/drives/``), each played by the emulated drive.

maxon EPOS4 (no 0x608F, 0x60E6, 0x1006, 0x6087, 0x6072; 0x6076 ships 0), Elmo Gold (link encoder 0x20A0:0, its
0x60E4 not mappable; 0x1016 limited to 65535 by its file: written anyway, the drive decides), Nanotec C5-E (torque
per-mille of the rated current 0x203B:1; 8 + 8 PDOs, TPDO4 event-driven): each comes up in both layouts with the
config of :data:`tests.support.config.REAL_DRIVES`, maps what the layout needs and disables every other PDO, and then
runs the control loop sample for sample as the offline simulation. Technosoft iPOS (no CST) is refused in one line. The
files are used where they are, never copied.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest

from emulator.nmt import NmtState
from flexrt.config import ObjectRef, RunConfig, load_config
from flexrt.errors import BringUpError
from flexrt.master import pdomap
from flexrt.master.bringup.session import DriveInfo
from flexrt.protocol import cia301
from flexrt.protocol import cia402 as c
from tests.support.benchsim import lockstep_equals_sim
from tests.support.bringup import Parts, parts_factory
from tests.support.config import CST_DRIVES, drive_config, real_drive

ROOT = Path(__file__).resolve().parents[2]
LAYOUTS = ("compact", "standard")
PDO_COUNTS = {"maxon-epos4.eds": (4, 4), "elmo-gold.dcf": (4, 4), "nanotec-c5e.eds": (8, 8)}
NOTES = {
    "maxon-epos4.eds": (
        "0x1006:0 communication cycle period not on the drive: not written",
        "0x6087:0 torque slope not on the drive: not written, its own quick-stop ramp applies",
        "0x6072:0 max torque not on the drive: not written, its own torque limit applies",
        "motor encoder resolution not read (drive.motor_resolution: null): drive.motor_counts_per_rev = 131072 "
        "taken as configured",
        "link encoder resolution not read (drive.link_resolution: null): drive.link_counts_per_rev = 131072 "
        "taken as configured"),
    "elmo-gold.dcf": (
        "0x1016 consumer heartbeat not armed: its EDS allows 0x1016:1 at most 65535, it refuses 0x1016:1 = 0x007F012C "
        "(SDO abort 0x06090031 (value too high)), so the drive cannot watch the master's heartbeat (node 127); its "
        "own SYNC / RPDO timeouts are its only watch on the master",
        "link encoder resolution not read (drive.link_resolution: null): drive.link_counts_per_rev = 131072 "
        "taken as configured"),
    "nanotec-c5e.eds": (),
}


@pytest.fixture
def make() -> Iterator[Callable[..., Parts]]:
    """``make(cfg=None, drive_cfg=None, **drive_options)``: the emulated drive and a bring-up session."""
    yield from parts_factory()


def _keys(entries: tuple[int, ...] | None) -> tuple[tuple[int, int], ...]:
    return tuple(cia301.unmapping(e)[:2] for e in entries or ())


def _file_cob_id(p: Parts, comm: int) -> int:
    return p.drive.objs.file_value(comm, cia301.PDO_COB_ID_SUB)


@pytest.mark.parametrize("layout", LAYOUTS)
@pytest.mark.parametrize("name", CST_DRIVES)
def test_real_drive_comes_up_with_the_layouts_pdos_only(make, name: str, layout: str) -> None:
    cfg = drive_config(name, drive={"pdo_layout": layout})
    p = make(cfg)
    info: DriveInfo = p.session.bring_up()
    assert (info.rpdos, info.tpdos) == PDO_COUNTS[name] and info.eds == str(real_drive(name))
    assert info.notes == NOTES[name]
    assert info.link_object == str(cfg.drive.link_position)
    p.wait_nmt(NmtState.OPERATIONAL)
    planned = [pdo for pdo in pdomap.tpdos(1, layout, cfg.drive.link_position) if pdo.enabled]
    enabled = [t for t in p.drive.pdos.tpdos if t.enabled]
    assert [t.keys for t in enabled] == [_keys(pdo.entries) for pdo in planned]
    assert all(t.transmission_type == cia301.TRANSMISSION_SYNC for t in enabled)
    assert [t.number for t in p.drive.pdos.rpdos if t.enabled] == [1]
    assert p.drive.pdos.rpdos[0].keys == ((c.OD_CONTROLWORD, 0), (c.OD_TARGET_TORQUE, 0))
    # COB-IDs (CiA 301): bit 30 as the file has it, bit 31 only on the disabled ones, never bit 29
    w = p.downloads
    for pdo in (pdomap.rpdo(1), *planned):
        written = w.u32(pdo.comm, cia301.PDO_COB_ID_SUB)
        assert written == pdo.cob_id | (_file_cob_id(p, pdo.comm) & cia301.COB_NO_RTR), hex(written)
    for (index, sub), data in w.data.items():
        if cia301.is_pdo_parameter(index) and index % 0x400 < 0x200 and sub == cia301.PDO_COB_ID_SUB:
            assert not int.from_bytes(data, "little") & cia301.COB_EXTENDED
    # 0x60C2 (all three have it): 1 ms = 1 x 10^-3 s
    assert (w.u32(c.OD_INTERPOLATION_PERIOD, 1), w.data.get((c.OD_INTERPOLATION_PERIOD, 2))) in ((1, None),
                                                                                                (1, b"\xfd"))


def test_epos4_tpdo1_keeps_bit_30_and_nanotec_tpdo4_is_disabled(make) -> None:
    """EPOS4 ships TPDO1 as 0x40000180 + N (no RTR); Nanotec's TPDO4 is event-driven on 0x60FD (digital inputs),
    which sent stray frames at 1 kHz while bring-up left it on."""
    p = make(drive_config("maxon-epos4.eds"))
    assert _file_cob_id(p, 0x1800) == 0x40000181
    p.session.bring_up()
    assert p.downloads.u32(0x1800, 1) == 0x40000181
    q = make(drive_config("nanotec-c5e.eds"))
    assert _file_cob_id(q, 0x1803) == 0x481 and q.drive.objs.file_value(0x1803, 2) == 255
    q.session.bring_up()
    q.wait_nmt(NmtState.OPERATIONAL)
    assert q.downloads.u32(0x1803, 1) == 0x481 | cia301.COB_INVALID
    assert [t.number for t in q.drive.pdos.tpdos if t.enabled] == [1]
    assert [t.number for t in q.drive.pdos.rpdos if t.enabled] == [1]


def test_nanotec_without_a_file_on_the_master_is_learnt_over_sdo(make) -> None:
    """The drive plays Nanotec's file, the master has none: it learns the objects and probes the 8 + 8 PDOs."""
    cfg = drive_config("nanotec-c5e.eds")
    master = dataclasses.replace(cfg, drive=dataclasses.replace(cfg.drive, eds=None))
    p = make(master, cfg)
    info = p.session.bring_up()
    assert (info.rpdos, info.tpdos) == (8, 8) and info.notes == () and info.rated_current_mA == 10000
    p.wait_nmt(NmtState.OPERATIONAL)
    assert [t.number for t in p.drive.pdos.tpdos if t.enabled] == [1]
    assert p.downloads.u32(0x1803, 1) == 0x481 | cia301.COB_INVALID


@pytest.mark.parametrize("name, drive, drive_options, message", [
    ("maxon-epos4.eds", {}, {"overrides": {(0x6076, 0): 0}},
     r"^bring-up step 'read 0x6076 rated torque': 0x6076 rated torque is 0 on the drive: set the motor's rated "
     r"torque \(drive.sdo: \[\{object: '0x6076', value: <mN m>\}\]\) or set it with the drive's tool$"),
    ("elmo-gold.dcf", {"link_position": "0x60E4:0"}, {},
     r"^bring-up step 'check TPDO1 0x60E4:0': 0x60E4:0 link position is not PDO-mappable on this drive \(its EDS: "
     r"PDOMapping=0\): set drive.link_position to the object carrying the link encoder \(INTEGER32, PDO-mappable: "
     r"e.g. 0x60E4:1, Elmo Gold 0x20A0:0\)$"),
    ("elmo-gold.dcf", {"link_position": "0x60E4:1"}, {},
     r"^bring-up step 'check TPDO1 0x60E4:1': 0x60E4:1 link position is not in the drive's dictionary "
     r"\(elmo-gold.dcf\): set drive.link_position"),
    ("nanotec-c5e.eds", {"torque_scale": "rated_torque"}, {},
     r"^bring-up step 'read 0x6076 rated torque': 0x6076:0 rated torque is not in the drive's dictionary "
     r"\(nanotec-c5e.eds\): the drive scales torque otherwise: set drive.torque_scale: rated_current with "
     r"drive.rated_current \(its motor rated current object \[mA\]\) and drive.torque_constant$"),
    ("nanotec-c5e.eds", {"torque_constant": 0.2}, {},
     r"^bring-up step 'read 0x203B:1 rated current': rated current 10000 mA x drive.torque_constant 0.2 N m/A = "
     r"2000.0 mN m, configured drive.rated_torque_mNm = 1000 \(0x6071 / 0x6077 are per-mille of the rated "
     r"current\)$"),
    ("nanotec-c5e.eds", {}, {"overrides": {(0x203B, 1): 0}},
     r"^bring-up step 'read 0x203B:1 rated current': 0x203B:1 rated current is 0 on the drive: set the motor's "
     r"rated current \(drive.sdo: \[\{object: '0x203B:1', value: <mA>\}\]\) or set it with the drive's tool$"),
    ("nanotec-c5e.eds", {"peak_current": "0x2031:0"}, {"overrides": {(0x2031, 0): 1000}},
     r"^bring-up step 'read 0x2031:0 peak current': peak current 1000 mA x drive.torque_constant 0.1 N m/A caps the "
     r"torque at 100 mN m \(100 per-mille of the rated current 10000 mA\), below drive.max_torque_permille = 1000: "
     r"set the motor's peak current, at least 10000 mA \(drive.sdo: \[\{object: '0x2031:0', value: <mA>\}\]\), "
     r"or lower drive.max_torque_permille$"),
    ("technosoft-ipos.eds", {}, {},
     r"^bring-up step 'read 0x6502 supported modes': cyclic synchronous torque not supported \(0x6502 = "
     r"0x001F0065, bit 9 clear\)$"),
])
def test_real_drive_misfits_fail_in_one_line(make, name: str, drive: dict[str, Any], drive_options: dict[str, Any],
                                             message: str) -> None:
    """The master's configuration differs from what the drive (playing its file as REAL_DRIVES says) has."""
    p = make(drive_config(name, drive=drive), drive_config(name), **drive_options)
    with pytest.raises(BringUpError, match=message):
        p.session.bring_up()


def test_epos4_rated_torque_set_by_an_sdo_entry(make) -> None:
    """EPOS4 ships 0x6076 = 0: an ``sdo:`` entry (typed by the EDS: UNSIGNED32) sets it before the check."""
    p = make(drive_config("maxon-epos4.eds", drive={"sdo": [{"object": "0x6076", "value": 1000}]}),
             overrides={(0x6076, 0): 0})
    assert p.session.bring_up().rated_torque_mNm == 1000
    assert p.downloads.data[(c.OD_RATED_TORQUE, 0)] == (1000).to_bytes(4, "little")


def test_nanotec_peak_current_set_by_an_sdo_entry(make) -> None:
    """The Nanotec's file ships 0x2031 = 1000 mA: an ``sdo:`` entry with the motor's peak current passes the check
    (which comes after the extra writes), and the drive then allows the whole 0x6072."""
    p = make(drive_config("nanotec-c5e.eds", drive={"peak_current": "0x2031:0",
                                                    "sdo": [{"object": "0x2031", "value": 12000}]}),
             drive_config("nanotec-c5e.eds", drive={"peak_current": "0x2031:0"}), overrides={(0x2031, 0): 1000})
    assert p.session.bring_up().rated_current_mA == 10000
    assert p.drive.torque.peak_permille == 1200 and p.drive.torque.max_permille == 1000


def test_epos4_with_the_default_resolution_objects_notes_them_absent(make) -> None:
    """0x608F:1 and 0x60E6:1 are the config's defaults; EPOS4 has neither: noted, taken as configured."""
    cfg = drive_config("maxon-epos4.eds")
    cfg = dataclasses.replace(cfg, drive=dataclasses.replace(cfg.drive, motor_resolution=ObjectRef(0x608F, 1),
                                                             link_resolution=ObjectRef(0x60E6, 1)))
    info = make(cfg, drive_config("maxon-epos4.eds")).session.bring_up()
    assert info.motor_counts_per_rev is None and info.link_counts_per_rev is None
    assert "0x608F:1 motor encoder resolution not on the drive: drive.motor_counts_per_rev = 131072 taken as " \
           "configured" in info.notes
    assert "0x60E6:1 link encoder resolution not on the drive: drive.link_counts_per_rev = 131072 taken as " \
           "configured" in info.notes


def test_epos4_fault_report_decodes_the_error_history(make) -> None:
    """EPOS4 has 0x1003: a drive found in Fault is reported with its history, newest first, each code named."""
    p = make(drive_config("maxon-epos4.eds"),
             overrides={(0x1003, 0): 2, (0x1003, 1): 0x12348130, (0x1003, 2): 0x00002220})
    state = {"done": False}

    def fault(index: int, subindex: int, od: object) -> None:
        if (index, subindex) == (c.OD_SUPPORTED_MODES, 0) and not state["done"]:
            state["done"] = True
            p.drive.raise_fault(cia301.EMCY_ENCODER)

    p.drive.objs._read_callbacks.insert(0, fault)  # canopen's LocalNode: first (0x6502 answers from the store)
    with pytest.raises(BringUpError, match=r"the drive is in Fault \(statusword 0x[0-9A-F]{4}; error code 0x7305 "
                                           r"encoder fault; error register 0x[0-9A-F]{2}; error history 0x8130 "
                                           r"heartbeat loss, 0x2220 over-current\)"):
        p.session.bring_up()


def _bench_config(name: str, layout: str) -> RunConfig:
    """config/default.yaml (design A) on the real drive ``name``, for a short lockstep run."""
    base = load_config(ROOT / "config" / "default.yaml")
    drive = drive_config(name, drive={"pdo_layout": layout, "heartbeat_timeout_ms": 60000}).drive
    return dataclasses.replace(
        base, drive=drive, emulator=dataclasses.replace(base.emulator, clock="sync"),
        hil=dataclasses.replace(base.hil, duration=0.5), realtime=dataclasses.replace(base.realtime, enabled=False))


@pytest.mark.parametrize("layout", LAYOUTS)
@pytest.mark.parametrize("name", CST_DRIVES)
def test_real_drive_bench_equals_the_offline_simulation(tmp_path: Path, name: str, layout: str) -> None:
    """Bring-up of the real file, then the loop in lockstep: sample for sample the offline simulation (the link
    encoder through the drive's own object, the torque through its own scale)."""
    cfg = _bench_config(name, layout)
    lockstep_equals_sim(cfg, tmp_path, 500)


def test_the_consumer_entry_goes_where_it_does_not_displace_another(make) -> None:
    """EPOS4 has two 0x1016 entries; with the first watching node 5 the master's goes into the second, and a disarm
    at close clears only that one."""
    other = cia301.consumer_heartbeat(5, 500)
    p = make(drive_config("maxon-epos4.eds"), overrides={(0x1016, 1): other})
    info = p.session.bring_up()
    assert info.consumer_sub == 2 and (0x1016, 1) not in p.downloads.data
    assert p.downloads.u32(0x1016, 2) == cia301.consumer_heartbeat(0x7F, p.cfg.drive.heartbeat_timeout_ms)
    p.session.close()
    assert p.downloads.u32(0x1016, 2) == 0 and p.drive.objs.stored(0x1016, 1) == other


def _elmo_with_consumer_limit(tmp_path: Path, high: str) -> Path:
    """Elmo Gold's DCF with [1016sub1] HighLimit replaced (what a drive whose firmware takes any UNSIGNED32 plays)."""
    text = real_drive("elmo-gold.dcf").read_text(errors="replace")
    start = text.index("[1016sub1]")
    end = text.index("HighLimit=65535", start)
    path = tmp_path / "elmo-gold-1016.dcf"
    path.write_text(text[:end] + f"HighLimit={high}" + text[end + len("HighLimit=65535"):])
    return path


def test_elmo_consumer_entry_is_written_despite_its_files_limit(make, tmp_path: Path) -> None:
    """Elmo's DCF limits the UNSIGNED32 0x1016:1 to 65535, which no entry naming a node (bits 16-23) fits: taken for
    the vendor tool's artefact, the entry is written anyway. A drive that takes it is armed (and the file's limit
    noted); one that enforces the limit (the emulator playing the file as is) refuses with 0x06090031: noted, not
    armed, as before."""
    cfg = drive_config("elmo-gold.dcf")
    p = make(cfg, eds=str(_elmo_with_consumer_limit(tmp_path, "0xFFFFFFFF")))
    info = p.session.bring_up()
    entry = cia301.consumer_heartbeat(0x7F, cfg.drive.heartbeat_timeout_ms)
    assert info.consumer_sub == 1 and p.downloads.u32(0x1016, 1) == entry
    assert "0x1016 consumer heartbeat: its EDS allows 0x1016:1 at most 65535, below any entry naming a node " \
           "(CiA 301: node id in bits 16-23): written anyway, and the drive took 0x007F012C" in info.notes
    p.session.close()
    assert p.downloads.u32(0x1016, 1) == 0  # and disarmed at the end
    q = make(cfg)
    info = q.session.bring_up()
    assert info.consumer_sub is None and (0x1016, 1) not in q.downloads.data
    assert info.notes[0] == NOTES["elmo-gold.dcf"][0]
