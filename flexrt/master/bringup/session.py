"""Drive bring-up over SDO/NMT with the ``canopen`` package, on a Bus object of its own.

The sequence (docs/design.md, "Bring-up"); *required* steps fail with one line naming the object and what to set,
*optional* objects are used where the drive has them and each skip is a note (:attr:`DriveInfo.notes`):

1. NMT reset communication, wait for the boot-up (required);
2. the drive's dictionary: its EDS/DCF (``drive.eds``) or, without one, learnt over SDO as bring-up asks
   (:mod:`flexrt.master.bringup.dictionary`);
3. 0x1000 profile 402, 0x1018:1/2 against ``drive.vendor_id`` / ``product_code``, 0x6502 bit 9 (CST), and
   0x6040/0x6041/0x6060/0x6061/0x6071/0x6077 present (required; :mod:`flexrt.master.bringup.drivechecks`);
4. a drive in Fault: reported with 0x603F / 0x1001 / 0x1003; reset only with ``drive.fault_reset``
   (:mod:`flexrt.master.bringup.faultreset`);
5. PDOs of ``drive.pdo_layout`` mapped with canopen's PDO maps (the link encoder ``drive.link_position``: present,
   INTEGER32, mappable), every other PDO of the drive disabled, COB-ID bit 30 kept
   (:mod:`flexrt.master.bringup.pdoconfig`);
6. 0x1006, 0x60C2 (optional), 0x1017 (required), 0x1016 on the master (optional; the master heartbeat runs from
   here), 0x6007, 0x605A, 0x6087, 0x6072 (optional), then the ``drive.sdo`` extra writes
   (:mod:`flexrt.master.bringup.parameters`);
7. torque scale per ``drive.torque_scale`` (required), motor and link encoder resolutions (optional);
8. 0x6060 = 10, 0x6061 polled until 10 (required); NMT start.

The CiA 402 enabling handshake (0x06, 0x07, 0x0F) is the cycle's (:mod:`flexrt.master.cycle.enabler`). The session runs
the master's heartbeat during bring-up (a small thread on the bring-up bus; never SYNC or torque);
:meth:`DriveSession.hand_over` ends it and closes the bus once the control loop takes over, and
:meth:`DriveSession.close` leaves a session that never got that far with the drive's consumer disarmed and the drive
pre-operational. After a hand-over the run's exit path does that (:func:`flexrt.master.bringup.release.release_drive`).
"""

from __future__ import annotations

import contextlib
import threading
from dataclasses import dataclass, field
from pathlib import Path

import can
import canopen

from flexrt.config import RunConfig
from flexrt.errors import BringUpError
from flexrt.master.bringup import drivechecks, faultreset, parameters, pdoconfig
from flexrt.master.bringup.buswatch import BusWatch
from flexrt.master.bringup.dictionary import DriveDictionary
from flexrt.master.bringup.heartbeater import MASTER_NODE_ID, MasterHeartbeat
from flexrt.master.bringup.release import disarm
from flexrt.master.bringup.sdoaccess import DriveSdo
from flexrt.protocol import cia301

__all__ = ["MASTER_NODE_ID", "DriveInfo", "DriveSession", "bringup_filters", "settle_timeout"]

SETTLE_SDO_TIMEOUTS = 10  # a state the drive must reach (mode display, fault left) is awaited 10 SDO timeouts


def settle_timeout(cfg: RunConfig) -> float:
    """[s] bring-up waits for the drive to confirm a mode or leave Fault (``supervision.sdo_timeout`` based)."""
    return SETTLE_SDO_TIMEOUTS * cfg.supervision.sdo_timeout


@dataclass(frozen=True)
class DriveInfo:
    """What bring-up read from the drive (raw CANopen values; None: not read) and what it skipped (``notes``)."""

    device_type: int
    vendor_id: int
    product_code: int
    supported_modes: int
    rated_torque_mNm: int
    motor_counts_per_rev: int | None
    link_counts_per_rev: int | None
    link_object: str
    rated_current_mA: int | None = None
    rpdos: int = 0  # the drive's PDO counts (all but the layout's disabled)
    tpdos: int = 0
    consumer_sub: int | None = None  # 0x1016 sub watching the master (None: not armed, see the notes)
    eds: str | None = None
    notes: tuple[str, ...] = field(default_factory=tuple)


class DriveSession:
    """A CANopen master session with one drive: bring-up, master heartbeat, a safe drive on close.

    ``bus`` is owned by the session (shut down on :meth:`close`); open it with filters for the drive's SDO
    responses and heartbeat only (:func:`bringup_filters`), so that its notifier thread never sees the cycle.
    With ``drive.eds`` the ``RemoteNode`` is built from that file (an unreadable file: BringUpError, bus closed).
    """

    def __init__(self, cfg: RunConfig, bus: can.BusABC, master_id: int = MASTER_NODE_ID) -> None:
        self.cfg = cfg
        self.node_id = cfg.drive.node_id
        self.master_id = master_id if master_id != self.node_id else master_id - 1
        eds = cfg.drive.eds
        try:
            if eds and not Path(eds).is_file():  # the user's file: offline commands never read it, bring-up does
                raise BringUpError(f"bring-up step 'load drive.eds': no such file: {eds} (give your drive's EDS/DCF, "
                                   "or no drive.eds: the dictionary is then learnt over SDO)")
            self.dictionary = DriveDictionary.from_eds(eds, self.node_id) if eds else DriveDictionary.empty()
        except BringUpError:
            bus.shutdown()
            raise
        except Exception as e:  # noqa: BLE001 - canopen's import raises many kinds
            bus.shutdown()
            raise BringUpError(f"bring-up step 'load drive.eds': cannot read {eds}: {e}") from None
        self.network = canopen.Network(bus)
        self.network.NOTIFIER_CYCLE = 0.1  # [s] notifier poll; bounds the time close() takes
        self.watch = BusWatch(self.node_id, sees_all=bus.filters is None)  # why the drive is silent, if it is
        self.network.listeners.append(self.watch)
        self.node = canopen.RemoteNode(self.node_id, self.dictionary.od)
        self.node.sdo.RESPONSE_TIMEOUT = cfg.supervision.sdo_timeout
        self.node.sdo.MAX_RETRIES = 1  # canopen counts attempts: one request, no retry
        self.network.add_node(self.node)
        self.dictionary.attach(self.node.sdo.upload)
        self.sdo = DriveSdo(self.node, self.dictionary, cfg.supervision.sdo_timeout, self.watch.cause)
        self.heartbeat: MasterHeartbeat | None = None
        self.started = False
        self.consumer_sub: int | None = None  # armed 0x1016 sub (disarmed on close)
        self.handed_over = False
        self._bootup = threading.Event()
        self.node.nmt.add_heartbeat_callback(self._on_heartbeat)
        self.network.connect()

    def _on_heartbeat(self, state: int) -> None:
        if state == cia301.HB_BOOTUP:
            self._bootup.set()

    # ------------------------------------------------------------------ the sequence

    def bring_up(self) -> DriveInfo:
        """Run the bring-up sequence (module docstring); the drive ends NMT operational in CST mode."""
        self.reset_communication()
        info = self.configure()
        self.start()
        return info

    def reset_communication(self) -> None:
        """Step 1: NMT reset communication, then the boot-up awaited (``supervision.bootup_timeout``)."""
        cfg, sdo = self.cfg, self.sdo
        self._bootup.clear()
        with sdo.step("NMT reset communication"):
            self.node.nmt.send_command(cia301.NMT_RESET_COMM)
        if not self._bootup.wait(cfg.supervision.bootup_timeout):
            raise sdo.fail("wait for boot-up", f"no boot-up from node {self.node_id} within "
                           f"{cfg.supervision.bootup_timeout:g} s: {self.watch.cause('a boot-up')}")

    def configure(self, dry: bool = False) -> DriveInfo:
        """Steps 2-8 but the NMT start, on a drive in pre-operational: checks, PDOs, parameters, CST confirmed.

        ``dry`` (:mod:`flexrt.master.bringup.dryrun`): a drive in Fault is not reset (a reset cannot be undone), only
        noted."""
        cfg, d, sdo = self.cfg, self.cfg.drive, self.sdo
        sdo.notes.clear()
        device_type, vendor, product = drivechecks.check_identity(sdo, d)
        modes = drivechecks.check_modes(sdo)
        fault_note = faultreset.clear_fault(sdo, d.fault_reset, settle_timeout(cfg), dry)
        if fault_note:
            sdo.note(fault_note)

        rpdos, tpdos = pdoconfig.configure(sdo, self.node_id, d.pdo_layout, d.link_position)
        parameters.write_timing(sdo, cfg)
        if self.heartbeat is None:
            self.heartbeat = MasterHeartbeat(self.network.bus, self.master_id, cfg.wall_ms(d.heartbeat_ms) / 1000.0)
            self.heartbeat.start()
        self.consumer_sub = parameters.write_heartbeats(sdo, cfg, self.master_id)
        parameters.write_options(sdo, cfg)
        parameters.write_extra(sdo, cfg)  # last: the user's writes win, and may set what step 7 checks

        rated_current = drivechecks.check_torque_scale(sdo, d)
        motor = drivechecks.check_resolution(sdo, d.motor_resolution, d.motor_counts_per_rev, "motor")
        link = drivechecks.check_resolution(sdo, d.link_resolution, d.link_counts_per_rev, "link")
        parameters.set_mode_cst(sdo, settle_timeout(cfg))
        return DriveInfo(device_type, vendor, product, modes, d.rated_torque_mNm, motor, link, str(d.link_position),
                         rated_current, rpdos, tpdos, self.consumer_sub, d.eds, tuple(sdo.notes))

    def start(self) -> None:
        """The last step: NMT start (the drive's PDOs run from here)."""
        with self.sdo.step("NMT start"):
            self.node.nmt.send_command(cia301.NMT_START)
        self.started = True

    # ------------------------------------------------------------------ end

    def hand_over(self) -> None:
        """Bring-up done: stop the heartbeat thread and close the bus; the control loop takes over from here.

        The drive stays NMT operational with its consumer armed; the loop then sends the master heartbeat itself
        (raw frames, :class:`~flexrt.master.cycle.loop.ControlLoop` ``master_heartbeat``) and the stop sequence's NMT
        pre-operational; the run's exit path disarms the consumer (:func:`flexrt.master.bringup.release.release_drive`,
        with :attr:`consumer_sub`). One Bus (and thread) fewer during the cycle matters on the python-can-remote
        loopback bus, where every connected client slows the fan-out of every frame.
        """
        self.handed_over = True
        self._end()

    def close(self) -> None:
        """Before a hand-over: the drive's consumer disarmed and NMT pre-operational (best effort, bounded by the
        SDO timeout), then the heartbeat stopped and the bus closed. After one: only the disconnect."""
        try:
            if not self.handed_over and (self.started or self.consumer_sub is not None):
                with contextlib.suppress(Exception):
                    disarm(self.network, self.node, self.master_id, self.consumer_sub)
                self.consumer_sub = None
        finally:
            self.started = False
            self._end()

    def _end(self) -> None:
        if self.heartbeat is not None:
            self.heartbeat.stop()
            self.heartbeat = None
        with contextlib.suppress(Exception):
            self.network.disconnect()

    def __enter__(self) -> DriveSession:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def bringup_filters(node_id: int) -> list[dict[str, int | bool]]:
    """Receive filters of the bring-up Bus: the drive's SDO responses and its heartbeat."""
    return [{"can_id": cia301.SDO_TX_BASE + node_id, "can_mask": 0x7FF, "extended": False},
            {"can_id": cia301.HEARTBEAT_BASE + node_id, "can_mask": 0x7FF, "extended": False}]
