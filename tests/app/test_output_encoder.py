"""A drive whose only position object is 0x6064 (an integrated actuator: one encoder on the output side, behind the
gearbox; a dual-loop drive reporting the load): ``link_position: 0x6064:0``, no motor encoder. The config refuses
the layouts that map a motor encoder; the emulated drive plays it (its 0x6064 follows the link encoder) from a
vendor file without 0x60E4 - maxon's EPOS4 file with its 0x60E4 taken out, and the Technosoft iPOS as published,
which the probe refuses for want of CST in one line. ``flexrt hil`` runs against it (real processes, wall clock).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import can
import pytest
import yaml

import flexrt.app.bench.hil as hil
from emulator.drive import DriveNode
from flexrt.config import from_mapping, load_config
from flexrt.errors import ConfigError
from tests.app.test_probe import _probe
from tests.support.config import REAL_DRIVES, TEST_HIL, real_drive
from tests.support.drive import Serving

OUTPUT_ONLY = {"link_position": "0x6064:0", "motor_resolution": None}


def without(name: str, tmp_path: Path, index: int) -> Path:
    """The vendor file ``name`` with object ``index`` (its section and sub-sections) taken out."""
    keep, skip = [], False
    for line in real_drive(name).read_text(errors="replace").splitlines():
        if line.startswith("["):
            skip = line.upper().startswith((f"[{index:04X}]", f"[{index:04X}SUB"))
        if not skip:
            keep.append(line)
    path = tmp_path / f"{Path(name).stem}-without-{index:04X}{Path(name).suffix}"
    path.write_text("\n".join(keep) + "\n")
    return path


def mapping(name: str, eds: Path, **drive: Any) -> dict[str, Any]:
    return {"rate_hz": 1000.0,
            "controllers": {"c": {"kind": "cfb_paper", "observer": {"design": {"radius": 400.0}}}},
            "reference": {"kind": "smooth_step", "start": 0.0, "end": 0.5, "t0": 0.0, "rise_time": 0.1},
            "drive": {**REAL_DRIVES[name], "eds": str(eds), **OUTPUT_ONLY, **drive},
            "emulator": {"clock": "sync"}, "hil": dict(TEST_HIL)}


@pytest.mark.parametrize(("drive", "message"), [
    ({"pdo_layout": "compact_dual"}, r"^drive\.pdo_layout: compact_dual maps the motor encoder 0x6064, which "
                                     r"drive\.link_position 0x6064:0 makes the link encoder \(no motor encoder"),
    ({"pdo_layout": "standard"}, r"^drive\.pdo_layout: standard maps the motor encoder 0x6064"),
    ({"motor_resolution": "0x608F:1"}, r"^drive\.motor_resolution: must be null with drive\.link_position 0x6064:0"),
])
def test_two_encoder_layouts_are_refused_in_one_line(drive: dict[str, Any], message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        from_mapping({"controllers": {"c": {"kind": "cfb_paper", "observer": {"design": {}}}},
                      "drive": {**OUTPUT_ONLY, **drive}})


def test_the_drives_0x6064_follows_the_link_encoder(tmp_path: Path) -> None:
    """EPOS4 without 0x60E4: 0x6064 carries the link counts (the plant's q1, not its motor angle q2)."""
    eds = without("maxon-epos4.eds", tmp_path, 0x60E4)
    cfg = from_mapping({**mapping("maxon-epos4.eds", eds, link_counts_per_rev=2**18),
                        "plant": {"initial_state": [0.5, 0.0, 0.4, 0.0]}})
    bus = can.Bus(interface="virtual", channel=f"out-{tmp_path.name}")
    try:
        drive = DriveNode(cfg, bus)
        assert not drive.objs.has(0x60E4, 1) and drive.link_key == (0x6064, 0)
        assert drive.objs.value(0x6064) == math.floor(0.5 * 2**18 / (2 * math.pi))  # q1, not q2 = 0.4
    finally:
        bus.shutdown()


@pytest.fixture
def served(tmp_path: Path) -> Any:
    made: list[tuple[can.BusABC, Serving]] = []

    def serve(cfg_mapping: dict[str, Any]) -> str:
        channel = f"out-{len(made)}-{tmp_path.name}"
        bus = can.Bus(interface="virtual", channel=channel)
        drive = DriveNode(from_mapping(cfg_mapping), bus)
        drive.start()
        made.append((bus, Serving(drive).__enter__()))
        return channel

    yield serve
    for bus, serving in made:
        serving.__exit__(None, None, None)
        bus.shutdown()


def test_probe_passes_the_cst_drive_and_refuses_the_ipos_naming_cst(served, tmp_path: Path, capsys) -> None:
    eds = without("maxon-epos4.eds", tmp_path, 0x60E4)
    cfg = mapping("maxon-epos4.eds", eds)
    code, out, err = _probe(tmp_path, served(cfg), cfg, capsys)
    assert (code, err) == (0, ""), out + err
    ipos = mapping("technosoft-ipos.eds", real_drive("technosoft-ipos.eds"))  # as published: no 0x60E4, no CST
    code, out, err = _probe(tmp_path, served(ipos), ipos, capsys)
    assert code == 2 and err.splitlines() == [
        "flexrt probe: bring-up step 'read 0x6502 supported modes': cyclic synchronous torque not supported "
        "(0x6502 = 0x001F0065, bit 9 clear)"]


@pytest.mark.realtime
def test_hil_runs_against_a_drive_whose_only_encoder_is_the_links(root: Path, tmp_path: Path) -> None:
    """``flexrt hil`` (emulator and controller processes) on EPOS4's file without 0x60E4: the run completes and
    tracks like offline (4 s: the comparison's window is metrics.window [2, 10] cut to [2, 4])."""
    eds = without("maxon-epos4.eds", tmp_path, 0x60E4)
    data = yaml.safe_load((root / "config" / "default.yaml").read_text())  # its bench controller, robust_link
    data["drive"].update({**REAL_DRIVES["maxon-epos4.eds"], "eds": str(eds), **OUTPUT_ONLY})
    data["emulator"]["sync_timeout_periods"] = 200  # a host stall of this shared machine is not what is tested
    path = tmp_path / "output-encoder.yaml"
    path.write_text(yaml.safe_dump(data))
    cfg = load_config(path)
    why = None
    for attempt in range(3):  # a host stall can end a run by its watchdogs: that costs data, not correctness
        res = hil.run_hil(cfg, path, tmp_path / f"attempt{attempt + 1}", duration=4.0, log=lambda s: None,
                          echo_children=False)
        t = res.timing or {}
        cmp = res.summary or {}
        if res.exit_codes == {"emulator": 0, "controller": 0} and t.get("completed"):
            # tracks like the offline simulation, loosely (test_profile_bench's bound): the link angle is what 0x6064
            # reported, as the model assumes
            assert abs(cmp["rms_e1_relative_difference"]) <= 1.0 and cmp["rms_e1_bench"] < 0.03, cmp
            return
        why = (res.exit_codes, res.controller_error)
        if "host stall" not in (res.controller_error or "") and not t.get("missed"):
            break
    pytest.fail(f"hil did not complete: {why}")
