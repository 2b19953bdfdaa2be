"""``flexrt run --dry-run`` against the emulated drive playing each real drive's EDS/DCF (``../shared/drives/``): the
whole bring-up but the NMT start, then the drive as found - an SDO upload of every object the dry run touched equals
its value before, the drive's whole object store is as before, NMT is in the state found. And ``flexrt run`` refuses
the Technosoft iPOS (no cyclic synchronous torque) in one line with exit 2, as ``flexrt probe`` does.
"""

from __future__ import annotations

import re
import threading
import time
import uuid
from pathlib import Path
from typing import Any

import can
import canopen
import pytest
import yaml
from canopen import objectdictionary as odt

from emulator.nmt import NmtState
from flexrt.cli import main
from flexrt.protocol import cia301
from flexrt.protocol.cia402 import DriveState
from tests.app.test_probe import Played, _mapping, play  # noqa: F401 - the fixture
from tests.support.config import CST_DRIVES, REAL_DRIVES, real_drive
from tests.support.drive import Downloads

HEARTBEAT_ON = {(0x1017, 0): 100}  # [ms] the drive's heartbeat on (the files ship 0x1017 = 0)


def _stored(p: Played) -> dict[tuple[int, int], int]:
    """The drive's stored values (what SDO writes changed; the rest is the file's)."""
    return {(i, s): p.drive.objs.stored(i, s) for i, subs in p.drive.objs.data_store.items() for s in subs}


def _store_as(p: Played, found: dict[tuple[int, int], int]) -> bool:
    """Every stored value as ``found`` (a stored default equals no entry)."""
    now = _stored(p)
    return all(found.get(k, p.drive.objs.file_value(*k)) == now.get(k, p.drive.objs.file_value(*k))
               for k in found.keys() | now.keys())


def _run(tmp_path: Path, channel: str, mapping: dict[str, Any], capsys: pytest.CaptureFixture[str],
         *options: str) -> tuple[int, str, str]:
    path = tmp_path / "run.yaml"
    path.write_text(yaml.safe_dump(mapping))
    capsys.readouterr()
    code = main(["run", str(path), "--interface", "virtual", "--channel", channel, "--out", str(tmp_path / "out"),
                 *options])
    out, err = capsys.readouterr()
    return code, out, err


class Uploader:
    """A second master on the channel that reads the drive over SDO with the file's dictionary."""

    def __init__(self, p: Played, name: str) -> None:
        self.network = canopen.Network(can.Bus(interface="virtual", channel=p.channel))
        self.network.NOTIFIER_CYCLE = 0.02
        self.network.connect()
        self.node = self.network.add_node(1, str(real_drive(name)))
        self.node.sdo.RESPONSE_TIMEOUT = 0.5

    def keys(self) -> list[tuple[int, int]]:
        out = []
        for index in self.node.object_dictionary.indices:
            obj = self.node.object_dictionary[index]
            for var in [obj] if isinstance(obj, odt.ODVariable) else obj.subindices.values():
                if var.readable:
                    out.append((var.index, var.subindex))
        return out

    def upload(self, keys: list[tuple[int, int]]) -> dict[tuple[int, int], bytes | None]:
        values: dict[tuple[int, int], bytes | None] = {}
        for key in keys:
            try:
                values[key] = self.node.sdo.upload(*key)
            except canopen.SdoAbortedError:
                values[key] = None
        return values

    def close(self) -> None:
        self.network.disconnect()


@pytest.mark.parametrize("operational", [False, True])
@pytest.mark.parametrize("name", list(REAL_DRIVES))
def test_dry_run_leaves_the_drive_as_found(play, tmp_path, capsys, name: str, operational: bool) -> None:  # noqa: F811
    """Each vendor file as published (EPOS4's: 0x6060 = 1 and no 0x6502 value, the drive found in profile position);
    the iPOS, without CST, is refused before anything is written, and left as found too."""
    p = play(name, overrides=HEARTBEAT_ON)
    reader = Uploader(p, name)
    try:
        if operational:
            reader.network.nmt.send_command(cia301.NMT_START)
            reader.network.nmt.state = "OPERATIONAL"
        before = reader.upload(reader.keys())
        store = _stored(p)
        state = p.drive.nmt.state
        downloads = Downloads(p.drive)
        code, out, err = _run(tmp_path, p.channel, _mapping(name), capsys, "--dry-run")
        if name not in CST_DRIVES:
            assert code == 2 and "cyclic synchronous torque not supported" in err and downloads.data == {}
            assert reader.upload(reader.keys()) == before and _store_as(p, store) and p.drive.nmt.state is state
            return
        assert (code, err) == (0, ""), out + err
        touched = sorted(downloads.data)
        assert (0x1A00, 1) in touched and (0x1016, 1) in touched or name == "elmo-gold.dcf"
        after = reader.upload(touched)
        assert after == {k: before[k] for k in touched}
        assert _store_as(p, store) and p.drive.nmt.state is state
    finally:
        reader.close()
    found = "operational" if operational else "pre-operational"
    lines = out.splitlines()
    assert lines[0].startswith("dry run: bring-up checked up to NMT start, ") and lines[0].endswith(
        f"NMT found {found}, left {found}")
    assert "  would write 0x1A00:0  = 0x3 (found 0x" in out  # the compact TPDO1: statusword, link, torque actual
    assert lines[-1] == "dry run: the drive is as it was found"
    assert not (tmp_path / "out").exists()  # nothing ran: no run folder
    # restored by SDO, PDOs not valid first; only Elmo's PDOs found valid with nothing mapped (its file: RPDO2, TPDO2,
    # TPDO4, a state no master can re-create by SDO on a strict drive) take the NMT reset communication
    reloads = [line for line in lines if "NMT reset communication" in line]
    if name == "elmo-gold.dcf":
        assert len(reloads) == 1 and "restore 0x1803:1, 0x1401:1, 0x1801:1 by SDO" in reloads[0]
    else:
        assert reloads == []


def test_dry_run_without_a_drive_heartbeat_turns_it_on_to_look_and_off_again(play, tmp_path, capsys) -> None:  # noqa: F811
    """A drive without a heartbeat (0x1017 = 0): the dry run sets it for one look at the NMT state, restored with the
    rest."""
    name = "nanotec-c5e.eds"
    p = play(name, overrides={(0x1017, 0): 0})
    store = _stored(p)
    code, out, _ = _run(tmp_path, p.channel, _mapping(name, torque_constant=0.1), capsys, "--dry-run")
    assert code == 0 and out.splitlines()[0].endswith("NMT found pre-operational, left pre-operational")
    assert _store_as(p, store) and p.drive.nmt.state is NmtState.PRE_OPERATIONAL
    assert p.drive.objs.stored(0x1017, 0) == 0 and "would write 0x1017:0  = 0x64 (found 0x0)" in out


def test_a_dry_run_bring_up_failure_restores_then_fails_in_one_line(play, tmp_path, capsys) -> None:  # noqa: F811
    """EPOS4 with 0x6076 = 0: bring-up fails at its torque scale check, after the PDOs and parameters were written;
    all of it is restored, then the bring-up's own line and its exit code."""
    name = "maxon-epos4.eds"
    p = play(name, overrides={**HEARTBEAT_ON, (0x6076, 0): 0})
    store = _stored(p)
    downloads = Downloads(p.drive)
    code, out, err = _run(tmp_path, p.channel, _mapping(name), capsys, "--dry-run")
    assert code == 3 and err.splitlines() == ["flexrt run: bring-up step 'read 0x6076 rated torque': 0x6076 rated "
                                              "torque is 0 on the drive: set the motor's rated torque (drive.sdo: "
                                              "[{object: '0x6076', value: <mN m>}]) or set it with the drive's tool"]
    assert out.splitlines()[0].startswith("dry run: bring-up failed up to NMT start")
    assert (0x1A00, 0) in downloads.data and _store_as(p, store)
    assert out.splitlines()[-1] == "dry run: the drive is as it was found"


@pytest.mark.parametrize("options", [(), ("--dry-run",)])
def test_run_refuses_the_ipos_in_one_line_with_exit_2(play, tmp_path, capsys, options: tuple[str, ...]) -> None:  # noqa: F811
    p = play("technosoft-ipos.eds", overrides=HEARTBEAT_ON)
    code, _, err = _run(tmp_path, p.channel, _mapping("technosoft-ipos.eds"), capsys, *options)
    assert code == 2
    assert err.splitlines() == ["flexrt run: bring-up step 'read 0x6502 supported modes': cyclic synchronous torque "
                                "not supported (0x6502 = 0x001F0065, bit 9 clear)"]


def test_a_channel_nobody_answers_is_one_line(tmp_path, capsys) -> None:
    code, _, err = _run(tmp_path, f"dry-{uuid.uuid4().hex[:8]}", _mapping("maxon-epos4.eds"), capsys, "--dry-run")
    assert code == 3 and len(err.splitlines()) == 1 and "SDO timeout" in err


def test_dry_run_with_a_dictionary_learnt_over_sdo(play, tmp_path, capsys) -> None:  # noqa: F811
    """No file on the master: the objects are learnt by uploads, and the journal restores what was written."""
    name = "nanotec-c5e.eds"
    p = play(name, overrides=HEARTBEAT_ON)
    store = _stored(p)
    code, out, _ = _run(tmp_path, p.channel, _mapping(name, eds=None), capsys, "--dry-run")
    assert code == 0 and out.splitlines()[-1] == "dry run: the drive is as it was found"
    assert _store_as(p, store) and p.drive.nmt.state is NmtState.PRE_OPERATIONAL


class OtherMaster:
    """Another master driving the drive: RPDO1 (Nanotec's default: controlword, modes of operation) then SYNC every
    2 ms from a thread, so that the drive's RPDO / SYNC watchdog (20 periods) stays quiet."""

    def __init__(self, channel: str) -> None:
        self.bus = can.Bus(interface="virtual", channel=channel)
        self.controlword = 0x06
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self) -> None:
        while not self.stop.wait(0.002):
            self.bus.send(can.Message(arbitration_id=0x201, is_extended_id=False,
                                      data=self.controlword.to_bytes(2, "little") + bytes([10])))
            self.bus.send(can.Message(arbitration_id=cia301.SYNC_ID, is_extended_id=False))

    def close(self) -> None:
        self.stop.set()
        self.thread.join(2.0)
        self.bus.shutdown()


def test_a_drive_in_operation_enabled_is_not_taken_over(play, tmp_path, capsys) -> None:  # noqa: F811
    """Another master drives it (operational, Operation enabled): one line, nothing written, left as it runs."""
    name = "nanotec-c5e.eds"
    p = play(name, overrides=HEARTBEAT_ON)
    # the other master is a thread of this test process: a GIL stall of 20 ms would trip the drive's SYNC / RPDO
    # watchdog (20 periods) and fault it, which is not what this test is about
    p.drive.sync.timeout_periods = p.drive.pdos.timeout_periods = 500
    reader = Uploader(p, name)
    other = OtherMaster(p.channel)
    try:
        reader.network.nmt.send_command(cia301.NMT_START)
        for cw in (0x06, 0x07, 0x0F):
            other.controlword = cw
            time.sleep(0.05)
        assert p.drive.state is DriveState.OPERATION_ENABLED
        downloads = Downloads(p.drive)
        code, out, err = _run(tmp_path, p.channel, _mapping(name, torque_constant=0.1), capsys, "--dry-run")
        assert p.drive.state is DriveState.OPERATION_ENABLED and p.drive.nmt.state is NmtState.OPERATIONAL
    finally:
        other.close()
        reader.close()
    assert code == 3 and len(err.splitlines()) == 1 and re.match(
        r"^flexrt run: bring-up step 'drive state': the drive is in 'operation enabled' \(statusword 0x[0-9A-F]{4}\): "
        r"another master is driving it; stop that first, the dry run does not take a drive over$", err)
    assert downloads.data == {}
