"""``flexrt probe CONFIG``: the real drives' files played by the emulated drive (served on a python-can ``virtual``
bus), probed through the command line. CST drives with their profile config exit 0 with identity, CST, torque scale
and the link object's mappability in the JSON; iPOS and config mismatches exit 2 naming them; a silent bus is one
line; and the probe is read-only on the bus (SDO uploads only) and on the drive (NMT state, object store unchanged).
"""

from __future__ import annotations

import copy
import json
import re
import threading
import uuid
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import can
import pytest
import yaml

from emulator.drive import DriveNode
from flexrt.cli import main
from flexrt.config import from_mapping
from flexrt.protocol import cia301
from flexrt.protocol.cia402 import DriveState
from tests.support.config import CST_DRIVES, REAL_DRIVES, TEST_HIL, TEST_REALTIME, TEST_SUPERVISION, real_drive
from tests.support.drive import Downloads, Serving
from tests.support.lockstep import drain

NODE = 1
UPLOAD_CCS = (2, 3)  # CiA 301 client command specifiers: initiate upload, upload segment


def _mapping(name: str, **drive: Any) -> dict[str, Any]:
    """The run configuration of tests.support.config.drive_config as a YAML mapping (``drive`` keys last)."""
    return {"rate_hz": 1000.0,
            "controllers": {"c": {"kind": "cfb_paper", "observer": {"design": {"radius": 400.0}}}},
            "reference": {"kind": "smooth_step", "start": 0.0, "end": 0.5, "t0": 0.0, "rise_time": 0.1},
            "drive": {"eds": str(real_drive(name)), **REAL_DRIVES[name], **drive},
            "emulator": {"clock": "sync"}, "hil": dict(TEST_HIL),
            "supervision": dict(TEST_SUPERVISION), "realtime": dict(TEST_REALTIME)}


class Played:
    """The emulated drive playing ``name`` (with its profile config) on a fresh virtual channel, served."""

    def __init__(self, name: str, overrides: dict[tuple[int, int], int] | None = None) -> None:
        self.channel = f"probe-{uuid.uuid4().hex[:10]}"
        self.bus = can.Bus(interface="virtual", channel=self.channel)
        self.drive = DriveNode(from_mapping(_mapping(name)), self.bus, overrides=overrides)
        self.drive.start()
        self.serving = Serving(self.drive).__enter__()

    def close(self) -> None:
        self.serving.__exit__(None, None, None)
        self.bus.shutdown()


@pytest.fixture
def play() -> Iterator[Any]:
    made: list[Played] = []

    def factory(name: str, **options: Any) -> Played:
        made.append(Played(name, **options))
        return made[-1]

    yield factory
    for p in made:
        p.close()


def _probe(tmp_path: Path, channel: str, mapping: dict[str, Any], capsys: pytest.CaptureFixture[str],
           *options: str) -> tuple[int, str, str]:
    path = tmp_path / "probe.yaml"
    path.write_text(yaml.safe_dump(mapping))
    capsys.readouterr()
    code = main(["probe", str(path), "--interface", "virtual", "--channel", channel, *options])
    out, err = capsys.readouterr()
    return code, out, err


@pytest.mark.parametrize("layout", ["compact", "standard"])
@pytest.mark.parametrize("name", CST_DRIVES)
def test_cst_drive_with_its_profile_config_would_come_up(play, tmp_path, capsys, name: str, layout: str) -> None:
    p = play(name)
    code, out, err = _probe(tmp_path, p.channel, _mapping(name, pdo_layout=layout), capsys, "--json")
    report = json.loads(out)
    assert (code, report["reasons"], err) == (0, [], "")
    real = REAL_DRIVES[name]
    assert (report["identity"]["vendor_id"], report["identity"]["product_code"]) == (real["vendor_id"],
                                                                                      real["product_code"])
    assert report["identity"]["device_type"] & 0xFFFF == 402
    assert report["modes"]["cst"] is True
    torque = report["torque_scale"]
    assert (torque["kind"], torque["found_mNm"], torque["configured_mNm"]) == (real["torque_scale"], 1000, 1000)
    links = [e for pdo in report["pdos"] for e in pdo["entries"] if e["link"]]
    assert [(e["object"], e["present"], e["mappable"], e["direction_ok"], e["ok"]) for e in links] == \
        [(real["link_position"], True, True, True, True)]
    assert all(pdo["fits"] and pdo["bits"] <= 64 for pdo in report["pdos"])
    load = report["bus_load"]
    assert load["frames"] == (3 if layout == "compact" else 5) and 0 < load["load"] <= load["load_worst_case"] < 1
    # the drive: snippet is the drive's: identity, link object, resolutions (null where not read)
    snippet = yaml.safe_load(report["yaml"])["drive"]
    assert {k: snippet[k] for k in ("vendor_id", "product_code", "link_position", "torque_scale")} == \
        {k: real[k] for k in ("vendor_id", "product_code", "link_position", "torque_scale")}
    assert (snippet["motor_resolution"], snippet["link_resolution"]) == (real["motor_resolution"],
                                                                        real["link_resolution"])
    assert snippet["rated_torque_mNm"] == 1000
    # and it is a drive section that comes up on this drive too
    code, out, _ = _probe(tmp_path, p.channel, {**_mapping(name), "drive": snippet}, capsys, "--json")
    assert (code, json.loads(out)["reasons"]) == (0, [])


def test_ipos_is_refused_for_cst(play, tmp_path, capsys) -> None:
    p = play("technosoft-ipos.eds")
    code, out, err = _probe(tmp_path, p.channel, _mapping("technosoft-ipos.eds"), capsys)
    assert code == 2
    # one line: no other setting would help (its missing 0x6076 is no reason of its own)
    assert err.splitlines() == ["flexrt probe: bring-up step 'read 0x6502 supported modes': cyclic synchronous "
                                "torque not supported (0x6502 = 0x001F0065, bit 9 clear)"]
    assert "CST NO" in out and "vendor 0x000001A3" in out


def test_a_nanotec_whose_peak_current_caps_the_torque_is_refused(play, tmp_path, capsys) -> None:
    """The file's 0x2031 = 1000 mA (nobody set the motor's) against a 10 A rated current: the drive would apply at
    most 0.1 N m; the probe says so in one line, and reports the current it found."""
    p = play("nanotec-c5e.eds")
    code, out, _ = _probe(tmp_path, p.channel, _mapping("nanotec-c5e.eds", peak_current="0x2031:0"), capsys,
                          "--json")
    report = json.loads(out)
    assert code == 2 and report["torque_scale"]["peak_current_mA"] == 1000
    assert report["reasons"] == [
        "bring-up step 'read 0x2031:0 peak current': peak current 1000 mA x drive.torque_constant 0.1 N m/A caps "
        "the torque at 100 mN m (100 per-mille of the rated current 10000 mA), below drive.max_torque_permille = "
        "1000: set the motor's peak current, at least 10000 mA (drive.sdo: [{object: '0x2031:0', value: <mA>}]), "
        "or lower drive.max_torque_permille"]


@pytest.mark.parametrize("drive, message", [
    ({"vendor_id": 0x1234}, "vendor/product 0x000000FB/0x61500000, configured drive.vendor_id/product_code "
                            "0x00001234/0x61500000"),
    ({"rated_torque_mNm": 900}, "rated torque 1000 mN m, configured drive.rated_torque_mNm = 900"),
    ({"link_position": "0x6064:0", "pdo_layout": "compact"}, None),  # a 0x6064 link: passes (INTEGER32, mappable)
])
def test_a_config_mismatch_is_named(play, tmp_path, capsys, drive: dict[str, Any], message: str | None) -> None:
    p = play("maxon-epos4.eds")
    code, out, _ = _probe(tmp_path, p.channel, _mapping("maxon-epos4.eds", **drive), capsys, "--json")
    reasons = json.loads(out)["reasons"]
    if message is None:
        assert (code, reasons) == (0, [])
    else:
        assert code == 2 and len(reasons) == 1 and message in reasons[0]


def test_an_unmappable_link_object_is_reported_per_entry(play, tmp_path, capsys) -> None:
    """Elmo Gold's 0x60E4:0 is in its file but not PDO-mappable: the entry says so, the reason is bring-up's."""
    p = play("elmo-gold.dcf")
    code, out, _ = _probe(tmp_path, p.channel, _mapping("elmo-gold.dcf", link_position="0x60E4:0"), capsys, "--json")
    report = json.loads(out)
    link = next(e for pdo in report["pdos"] for e in pdo["entries"] if e["link"])
    assert code == 2 and (link["present"], link["mappable"], link["ok"]) == (True, False, False)
    assert report["reasons"] == ["bring-up step 'check TPDO1 0x60E4:0': 0x60E4:0 link position is not PDO-mappable "
                                 "on this drive (its EDS: PDOMapping=0): set drive.link_position to the object "
                                 "carrying the link encoder (INTEGER32, PDO-mappable: e.g. 0x60E4:1, Elmo Gold "
                                 "0x20A0:0)"]


@pytest.mark.parametrize("with_file", [True, False])
@pytest.mark.parametrize("layout", ["compact", "standard"])
def test_probe_is_read_only(play, tmp_path, capsys, with_file: bool, layout: str) -> None:
    """Only SDO upload requests on the bus (no NMT, SYNC, PDO, download); the drive's NMT state and its whole object
    store (PDO parameters included) as before. Without a file the dictionary is learnt over uploads too."""
    name = "nanotec-c5e.eds"
    p = play(name)
    sniffer = can.Bus(interface="virtual", channel=p.channel)
    downloads = Downloads(p.drive)
    state = p.drive.nmt.state
    store = copy.deepcopy(p.drive.objs.data_store)
    mapping = _mapping(name, pdo_layout=layout, **({} if with_file else {"eds": None}))
    code, out, _ = _probe(tmp_path, p.channel, mapping, capsys, "--json")
    assert (code, json.loads(out)["reasons"]) == (0, [])
    frames = drain(sniffer)
    sniffer.shutdown()
    requests = [m for m in frames if m.arbitration_id == cia301.SDO_RX_BASE + NODE]
    assert requests and all(m.data[0] >> 5 in UPLOAD_CCS for m in requests)
    others = {m.arbitration_id for m in frames} - {cia301.SDO_RX_BASE + NODE, cia301.SDO_TX_BASE + NODE,
                                                   cia301.HEARTBEAT_BASE + NODE}
    assert others == set(), sorted(hex(i) for i in others)  # no NMT (0x000), SYNC (0x080), PDO, ...
    assert p.drive.nmt.state is state and downloads.data == {} and p.drive.objs.data_store == store


def test_no_answer_is_one_line(tmp_path, capsys) -> None:
    """Nobody on the channel: one line on stderr, non-zero, no traceback."""
    code, out, err = _probe(tmp_path, f"probe-{uuid.uuid4().hex[:10]}", _mapping("maxon-epos4.eds"), capsys)
    assert code != 0 and out == ""
    assert err.splitlines() == ["flexrt probe: no SDO answer from node 1 within 0.5 s: nothing at all on the bus: "
                                "drive powered and connected, the bus up at the drive's bitrate? (a wrong bitrate "
                                "shows as error frames on a real controller; a bus-off one stays silent without "
                                "restart-ms)"]


class Beating:
    """Frames from another node on ``channel`` every 20 ms (a thread) while inside: error frames, or a heartbeat."""

    def __init__(self, channel: str, msg: can.Message) -> None:
        self.bus = can.Bus(interface="virtual", channel=channel)
        self.msg = msg
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        while not self.stop.wait(0.02):
            self.bus.send(self.msg)

    def __enter__(self) -> Beating:
        self.thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop.set()
        self.thread.join(2.0)
        self.bus.shutdown()


@pytest.mark.parametrize("msg, cause", [
    # what a controller at a bitrate other than the drive's reports: stuff / form errors (protocol violations)
    (can.Message(arbitration_id=0x008 | 0x080, is_error_frame=True, data=bytes([0, 0, 0x04, 0, 0, 0, 0, 0])),
     "CAN error frames \\(protocol violation x\\d+, bus error x\\d+\\): frames are corrupted on the wire: most "
     "likely a bitrate other than the drive's, or termination; check the bitrate"),
    (can.Message(arbitration_id=0x040, is_error_frame=True, data=bytes(8)),
     "CAN error frames \\(bus-off x\\d+\\): the CAN controller went bus-off, most often at a wrong bitrate "
     "\\(restart-ms"),
    (can.Message(arbitration_id=0x020, is_error_frame=True, data=bytes(8)),
     "CAN error frames \\(no ACK x\\d+\\): nobody acknowledged our frames: the drive is off, not on this bus, or at "
     "another bitrate"),
    (can.Message(arbitration_id=0x705, is_extended_id=False, data=bytes([0x7F])),
     "heard node\\(s\\) 5 but not node 1: is drive.node_id right\\?"),
])
def test_a_silent_drive_is_one_line_with_the_likely_cause(tmp_path, capsys, msg: can.Message, cause: str) -> None:
    channel = f"probe-{uuid.uuid4().hex[:10]}"
    with Beating(channel, msg):
        code, out, err = _probe(tmp_path, channel, _mapping("maxon-epos4.eds"), capsys)
    assert code == 3 and out == "" and len(err.splitlines()) == 1
    assert re.match(r"^flexrt probe: no SDO answer from node 1 within 0.5 s: " + cause, err), err


def test_a_stopped_drive_is_named_so(play, tmp_path, capsys) -> None:
    p = play("maxon-epos4.eds")
    master = can.Bus(interface="virtual", channel=p.channel)
    master.send(can.Message(arbitration_id=cia301.NMT_ID, is_extended_id=False, data=bytes([cia301.NMT_STOP, NODE])))
    master.shutdown()
    code, _, err = _probe(tmp_path, p.channel, _mapping("maxon-epos4.eds"), capsys)
    assert code == 3 and err.splitlines() == [
        "flexrt probe: no SDO answer from node 1 within 0.5 s: node 1's heartbeat says NMT stopped, where no SDO is "
        "served: NMT pre-operational (or a power cycle) first"]


@pytest.mark.parametrize("fault_reset", [False, True])
def test_a_drive_in_fault_is_reported_with_its_history(play, tmp_path, capsys, fault_reset: bool) -> None:
    """The fault decoded (0x603F, 0x1001, 0x1003) either way; a reason unless drive.fault_reset lets bring-up reset
    it (then a note); never reset by the probe."""
    p = play("maxon-epos4.eds", overrides={(0x1003, 0): 2, (0x1003, 1): 0x12348130, (0x1003, 2): 0x2220})
    p.drive.raise_fault(cia301.EMCY_ENCODER)
    code, out, _ = _probe(tmp_path, p.channel, _mapping("maxon-epos4.eds", fault_reset=fault_reset), capsys,
                          "--json")
    report = json.loads(out)
    fault = report["fault"]
    assert (fault["state"], fault["error_code_text"]) == ("fault", "0x7305 encoder fault")
    assert fault["error_register"] and fault["history"] == ["0x8130 heartbeat loss", "0x2220 over-current"]
    lines = report["notes"] if fault_reset else report["reasons"]
    assert code == (0 if fault_reset else 2)
    assert [line for line in lines if "the drive is in Fault (statusword" in line]
    assert p.drive.state is DriveState.FAULT  # not reset


@pytest.mark.parametrize("name", list(REAL_DRIVES))
def test_the_stamped_layout_needs_the_drives_time_stamp_0x1013(play, tmp_path, capsys, name: str) -> None:
    """``pdo_layout: compact_stamped`` maps 0x1013 into TPDO2: of the real files only the iPOS has it (UNSIGNED32,
    mappable), and the probe says so for each; 4 frames a cycle stay within the 1 Mbit/s bus."""
    p = play(name)
    code, out, _ = _probe(tmp_path, p.channel, _mapping(name, pdo_layout="compact_stamped"), capsys, "--json")
    report = json.loads(out)
    stamp = [e for pdo in report["pdos"] for e in pdo["entries"] if e["object"] == "0x1013:0"]
    has = name == "technosoft-ipos.eds"
    assert [(e["present"], e["ok"]) for e in stamp] == [(has, has)]
    assert code == 2 and any("0x1013:0 is not in the drive's dictionary" in r for r in report["reasons"]) != has
    assert report["bus_load"]["frames"] == 4 and report["bus_load"]["load_worst_case"] < 0.5


@pytest.mark.parametrize("name", CST_DRIVES)
def test_every_cst_drive_can_map_both_encoders(play, tmp_path, capsys, name: str) -> None:
    """``pdo_layout: compact_dual`` adds the motor encoder 0x6064 (INTEGER32, mappable in every real file) as TPDO2
    beside the link object of the drive's profile: the probe passes each entry, 4 frames a cycle within budget."""
    p = play(name)
    code, out, _ = _probe(tmp_path, p.channel, _mapping(name, pdo_layout="compact_dual"), capsys, "--json")
    report = json.loads(out)
    assert (code, report["reasons"]) == (0, [])
    entries = {e["object"]: e for pdo in report["pdos"] for e in pdo["entries"]}
    assert entries["0x6064:0"]["ok"] and entries["0x6064:0"]["mappable"]
    assert entries[REAL_DRIVES[name]["link_position"]]["ok"]
    assert report["bus_load"]["frames"] == 4 and report["bus_load"]["load_worst_case"] < 0.5


def test_a_peak_current_set_through_drive_sdo_is_judged_as_bring_up_will_leave_it(play, tmp_path, capsys) -> None:
    """Bring-up writes ``drive.sdo`` before it checks the torque scale; the read-only probe judges 0x2031:0 by the
    value written there, and notes the drive's own (bring-up with the same entry: tests/master/test_drives_eds.py)."""
    p = play("nanotec-c5e.eds")
    m = _mapping("nanotec-c5e.eds", peak_current="0x2031:0", sdo=[{"object": "0x2031:0", "value": 10000}])
    code, out, _ = _probe(tmp_path, p.channel, m, capsys, "--json")
    report = json.loads(out)
    assert (code, report["reasons"]) == (0, [])
    assert ("0x2031:0 is 1000 on the drive; judged as 10000, the value drive.sdo writes at bring-up"
            in report["notes"])
    assert p.drive.objs.stored(0x2031, 0) == 1000  # the probe wrote nothing
