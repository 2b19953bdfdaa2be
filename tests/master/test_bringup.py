"""Bring-up over SDO/NMT against the emulated drive on the virtual bus: success, and each failing step named.

The drive (:class:`emulator.drive.DriveNode`, served in a thread) is the only holder of its object dictionary, the
EDS; the master's session holds none. Drives that differ from the configuration are the emulator's own options
(``overrides``, ``bootup``, ``sdo``).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from typing import Any

import can
import pytest

from emulator.nmt import NmtState
from flexrt.bus.resolve import open_bus
from flexrt.config import BusConfig
from flexrt.errors import BringUpError
from flexrt.master.bringup import MASTER_NODE_ID, DriveSession, bringup_filters
from flexrt.protocol import cia301
from flexrt.protocol import cia402 as c
from flexrt.protocol.cia301 import mapping
from tests.support.config import make_config
from tests.support.drive import Bench, Downloads
from tests.support.lockstep import drain


class Parts:
    """A served emulated drive, a bring-up session on its own bus, a sniffer, and the SDO downloads seen."""

    def __init__(self, hil: dict[str, Any], drive_options: dict[str, Any]) -> None:
        self.cfg = make_config(hil=hil)  # the shipped compact layout
        self.bench = Bench(self.cfg, canopen_master=False, **drive_options)
        self.drive = self.bench.drive
        self.downloads = Downloads(self.drive)
        self.sniffer = can.Bus(interface="virtual", channel=self.bench.channel)
        self.session = DriveSession(self.cfg, open_bus(BusConfig("virtual", self.bench.channel), bringup_filters(1)))
        self.bench.start()
        self.serving = self.bench.serving().__enter__()

    def wait_nmt(self, state: NmtState, timeout: float = 2.0) -> None:
        """The drive thread reaches NMT ``state`` (an NMT command crosses a thread)."""
        end = time.monotonic() + timeout
        while self.drive.nmt.state is not state and time.monotonic() < end:
            time.sleep(0.001)
        assert self.drive.nmt.state is state

    def close(self) -> None:
        self.session.close()
        self.serving.__exit__(None, None, None)
        self.bench.close()
        self.sniffer.shutdown()


@pytest.fixture
def make() -> Iterator[Callable[..., Parts]]:
    made: list[Parts] = []

    def factory(hil: dict[str, Any] | None = None, **drive_options: Any) -> Parts:
        parts = Parts(hil or {}, drive_options)
        made.append(parts)
        return parts

    yield factory
    for parts in made:
        parts.close()


def test_bringup_writes_the_protocol_and_starts_the_node(make) -> None:
    p = make()
    cfg, w = p.cfg, p.downloads
    info = p.session.bring_up()
    assert info.rated_torque_mNm == 1000 and info.link_counts_per_rev == 2**17
    assert info.device_type == c.DEVICE_TYPE_402 and info.supported_modes & c.SUPPORTED_MODES_CST_BIT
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
    assert w.u32(0x6007, 0) == c.ABORT_QUICK_STOP and w.u32(0x6072, 0) == cfg.drive.max_torque_permille
    assert w.data[(c.OD_MODES, 0)] == bytes([10])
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
    p.session.close()
    p.wait_nmt(NmtState.PRE_OPERATIONAL)


def test_bringup_needs_no_copy_of_the_drives_object_dictionary(make) -> None:
    """The master's RemoteNode holds an empty dictionary (raw SDO with its own layouts); the emulator's EDS,
    the one description of the drive, serves the whole bring-up."""
    p = make()
    assert len(p.session.node.object_dictionary) == 0
    info = p.session.bring_up()
    assert len(p.session.node.object_dictionary) == 0
    assert (info.vendor_id, info.product_code) == (p.cfg.drive.vendor_id, p.cfg.drive.product_code)
    assert p.drive.counters.sdo_requests > 20 and p.drive.counters.internal_errors == 0
    p.wait_nmt(NmtState.OPERATIONAL)
    assert p.drive.objs.value(c.OD_MODES_DISPLAY) == c.MODE_CST


@pytest.mark.parametrize("drive_options, message", [
    ({"overrides": {(0x1000, 0): 0x00020191}},
     r"bring-up step 'read 0x1000 device type': not a CiA 402 drive: device type 0x00020191 \(profile 401, "
     r"expected 402\)"),
    ({"overrides": {(0x6502, 0): 0x0000007F}},
     r"bring-up step 'read 0x6502 supported modes': cyclic synchronous torque not supported \(0x6502 = "
     r"0x0000007F, bit 9 clear\)"),
    ({"overrides": {(0x6076, 0): 2000}},
     r"bring-up step 'read 0x6076 rated torque': rated torque 2000 mN m, configured drive.rated_torque_mNm = 1000 "
     r"\(the torque scale must equal 0x6076\)"),
    ({"bootup": False}, r"bring-up step 'wait for boot-up': no boot-up from node 1 within 0.5 s"),
])
def test_bringup_failures_name_the_step(make, drive_options: dict[str, Any], message: str) -> None:
    p = make(**drive_options)
    with pytest.raises(BringUpError, match=message):
        p.session.bring_up()


def test_bringup_identity_mismatch(make) -> None:
    p = make(overrides={(cia301.OD_IDENTITY, 1): 0x1234})
    with pytest.raises(BringUpError, match=r"'read 0x1018 identity': vendor/product 0x00001234/"):
        p.session.bring_up()


def test_bringup_sdo_timeout_message(make) -> None:
    p = make(hil={"sdo_timeout": 0.1}, sdo=False)  # the drive does not answer SDO (boot-up still comes)
    with pytest.raises(BringUpError, match=r"bring-up step 'read 0x1000 device type': SDO timeout after 0.1 s"):
        p.session.bring_up()
    assert p.drive.counters.sdo_requests == 0 and p.drive.counters.ignored_frames >= 1
