"""Drive bring-up over SDO/NMT with the ``canopen`` package, on a Bus object of its own.

The sequence: NMT reset communication -> boot-up -> identity and parameter checks -> PDO configuration and
parameters in pre-operational -> mode CST confirmed -> NMT start (docs/design.md, "Bring-up"). Every failing step
raises :class:`~flexrt.errors.BringUpError` naming the step.

The session also runs the master's heartbeat during bring-up (a small thread on the bring-up bus; never SYNC or
torque); :meth:`DriveSession.hand_over` ends it and closes the bus once the control loop takes over (the loop sends
the heartbeat from then on), :meth:`DriveSession.close` ends a session that never got that far.

Every SDO access is a raw upload or download of one (index, subindex) with a precompiled ``struct`` layout of the
object's data type, so the session holds no object dictionary of the drive (its ``canopen.RemoteNode`` has an
empty one): what a drive has is its own description (its EDS), and the controller package never reads the
emulator's.

The CiA 402 enabling handshake (0x06, 0x07, 0x0F) happens in the cycle, see :mod:`flexrt.master.enabler`.
"""

from __future__ import annotations

import contextlib
import struct
import threading
from collections.abc import Iterator
from dataclasses import dataclass

import can
import canopen

from flexrt.config import RunConfig
from flexrt.errors import BringUpError
from flexrt.master import pdomap
from flexrt.protocol import cia301
from flexrt.protocol import cia402 as c

MASTER_NODE_ID = 0x7F  # the controller's own node id (its heartbeat is 0x700 + this)
QUICK_STOP_OPTION = 2  # 0x605A: quick stop ramp (0x6087 in torque mode), then switch on disabled

U8, U16, U32, I8, I16 = (struct.Struct(f) for f in ("<B", "<H", "<I", "<b", "<h"))


@dataclass(frozen=True)
class DriveInfo:
    """What bring-up read from the drive (raw CANopen values)."""

    device_type: int
    vendor_id: int
    product_code: int
    supported_modes: int
    rated_torque_mNm: int
    motor_counts_per_rev: int
    link_counts_per_rev: int


class MasterHeartbeat:
    """The master's heartbeat (COB-ID 0x700 + master id, state operational) from a small daemon thread."""

    def __init__(self, bus: can.BusABC, master_id: int, period: float) -> None:
        self.period = period
        self.failures = 0
        self._bus = bus
        self._msg = can.Message(arbitration_id=cia301.HEARTBEAT_BASE + master_id, data=[cia301.HB_OPERATIONAL],
                                is_extended_id=False)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="flexrt-master-heartbeat", daemon=True)

    def start(self) -> None:
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                self._bus.send(self._msg)
            except Exception:  # noqa: BLE001 - a failing heartbeat is the drive's watchdog's business
                self.failures += 1
            self._stop.wait(self.period)

    def stop(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(2.0)


class DriveSession:
    """A CANopen master session with one drive: bring-up, master heartbeat, NMT pre-operational on close.

    ``bus`` is owned by the session (shut down on :meth:`close`); open it with filters for the drive's SDO
    responses and heartbeat only (:func:`bringup_filters`), so that its notifier thread never sees the cycle.
    """

    def __init__(self, cfg: RunConfig, bus: can.BusABC, master_id: int = MASTER_NODE_ID) -> None:
        self.cfg = cfg
        self.node_id = cfg.drive.node_id
        self.master_id = master_id if master_id != self.node_id else master_id - 1
        self.network = canopen.Network(bus)
        self.network.NOTIFIER_CYCLE = 0.1  # [s] notifier poll; bounds the time close() takes
        self.node = canopen.RemoteNode(self.node_id, canopen.ObjectDictionary())  # raw SDO only: no OD needed
        self.node.sdo.RESPONSE_TIMEOUT = cfg.hil.sdo_timeout
        self.node.sdo.MAX_RETRIES = 1  # canopen counts attempts: one request, no retry
        self.network.add_node(self.node)
        self.heartbeat: MasterHeartbeat | None = None
        self.started = False
        self._bootup = threading.Event()
        self.node.nmt.add_heartbeat_callback(self._on_heartbeat)
        self.network.connect()

    # ------------------------------------------------------------------ helpers

    def _on_heartbeat(self, state: int) -> None:
        if state == cia301.HB_BOOTUP:
            self._bootup.set()

    @contextlib.contextmanager
    def step(self, name: str) -> Iterator[None]:
        """Turn any failure inside into BringUpError("bring-up step 'NAME': reason")."""
        try:
            yield
        except BringUpError:
            raise
        except canopen.SdoAbortedError as e:
            raise BringUpError(f"bring-up step '{name}': SDO abort {e}") from None
        except canopen.SdoCommunicationError as e:
            reason = (f"SDO timeout after {self.cfg.hil.sdo_timeout:g} s" if "No SDO response" in str(e)
                      else f"SDO error: {e}")
            raise BringUpError(f"bring-up step '{name}': {reason}") from None
        except (can.CanError, OSError) as e:
            raise BringUpError(f"bring-up step '{name}': CAN error: {e}") from None

    def fail(self, name: str, reason: str) -> BringUpError:
        return BringUpError(f"bring-up step '{name}': {reason}")

    def read(self, name: str, index: int, sub: int, layout: struct.Struct) -> int:
        with self.step(name):
            data = self.node.sdo.upload(index, sub)
            if len(data) < layout.size:
                raise self.fail(name, f"expected {layout.size} bytes, got {len(data)}")
            return int(layout.unpack_from(data)[0])

    def write(self, name: str, index: int, sub: int, layout: struct.Struct, value: int) -> None:
        with self.step(name):
            self.node.sdo.download(index, sub, layout.pack(value))

    # ------------------------------------------------------------------ the sequence

    def bring_up(self) -> DriveInfo:
        """Run the bring-up sequence; the drive ends NMT operational in CST mode with PDOs configured."""
        d, hil = self.cfg.drive, self.cfg.hil
        name = "NMT reset communication"
        self._bootup.clear()
        with self.step(name):
            self.node.nmt.send_command(cia301.NMT_RESET_COMM)
        if not self._bootup.wait(hil.bootup_timeout):
            raise self.fail("wait for boot-up", f"no boot-up from node {self.node_id} within {hil.bootup_timeout:g} s")

        name = "read 0x1000 device type"
        device_type = self.read(name, cia301.OD_DEVICE_TYPE, 0, U32)
        if device_type & 0xFFFF != c.DEVICE_TYPE_402 & 0xFFFF:
            raise self.fail(name, f"not a CiA 402 drive: device type 0x{device_type:08X} (profile "
                            f"{device_type & 0xFFFF}, expected 402)")

        name = "read 0x1018 identity"
        vendor = self.read(name, cia301.OD_IDENTITY, 1, U32)
        product = self.read(name, cia301.OD_IDENTITY, 2, U32)
        if (vendor, product) != (d.vendor_id, d.product_code):
            raise self.fail(name, f"vendor/product 0x{vendor:08X}/0x{product:08X}, configured "
                            f"0x{d.vendor_id:08X}/0x{d.product_code:08X}")

        name = "read 0x6502 supported modes"
        modes = self.read(name, c.OD_SUPPORTED_MODES, 0, U32)
        if not modes & c.SUPPORTED_MODES_CST_BIT:
            raise self.fail(name, f"cyclic synchronous torque not supported (0x6502 = 0x{modes:08X}, bit 9 clear)")

        name = "read 0x6076 rated torque"
        rated = self.read(name, c.OD_RATED_TORQUE, 0, U32)
        if rated != d.rated_torque_mNm:
            raise self.fail(name, f"rated torque {rated} mN m, configured drive.rated_torque_mNm = "
                            f"{d.rated_torque_mNm} (the torque scale must equal 0x6076)")

        name = "read 0x608F motor encoder resolution"
        inc = self.read(name, c.OD_POSITION_ENCODER_RES, 1, U32)
        revs = self.read(name, c.OD_POSITION_ENCODER_RES, 2, U32)
        if revs == 0 or inc % revs or inc // revs != d.motor_counts_per_rev:
            raise self.fail(name, f"{inc} counts per {revs} rev, configured drive.motor_counts_per_rev = "
                            f"{d.motor_counts_per_rev}")
        name = "read 0x60E6 link encoder resolution"
        link = self.read(name, c.OD_ADDITIONAL_ENCODER_INC, 1, U32)
        if link != d.link_counts_per_rev:
            raise self.fail(name, f"{link} counts/rev, configured drive.link_counts_per_rev = "
                            f"{d.link_counts_per_rev}")

        self.configure_pdos()
        period_us = round(self.cfg.period * 1e6)
        self.write("write 0x1006 SYNC period", cia301.OD_SYNC_PERIOD, 0, U32, period_us)
        self.write("write 0x1017 producer heartbeat", cia301.OD_PRODUCER_HEARTBEAT, 0, U16, d.heartbeat_ms)
        if self.heartbeat is None:
            self.heartbeat = MasterHeartbeat(self.network.bus, self.master_id, d.heartbeat_ms / 1000.0)
            self.heartbeat.start()
        self.write("write 0x1016 consumer heartbeat", cia301.OD_CONSUMER_HEARTBEAT, 1, U32,
                   (self.master_id << 16) | d.heartbeat_timeout_ms)
        self.write("write 0x6007 abort connection option", c.OD_ABORT_CONNECTION, 0, I16, c.ABORT_QUICK_STOP)
        self.write("write 0x605A quick stop option", c.OD_QUICK_STOP_OPTION, 0, I16, QUICK_STOP_OPTION)
        self.write("write 0x6087 torque slope", c.OD_TORQUE_SLOPE, 0, U32, d.torque_slope_permille_s)
        self.write("write 0x6072 max torque", c.OD_MAX_TORQUE, 0, U16, d.max_torque_permille)

        self.write("write 0x6060 mode CST", c.OD_MODES, 0, I8, c.MODE_CST)
        name = "read 0x6061 mode display"
        mode = self.read(name, c.OD_MODES_DISPLAY, 0, I8)
        if mode != c.MODE_CST:
            raise self.fail(name, f"mode {mode}, expected {c.MODE_CST} (cyclic synchronous torque)")

        with self.step("NMT start"):
            self.node.nmt.send_command(cia301.NMT_START)
        self.started = True
        return DriveInfo(device_type, vendor, product, modes, rated, inc // revs, link)

    def configure_pdos(self) -> None:
        """RPDO1 and TPDO1-3 of ``drive.pdo_layout``: disable, remap, transmission type 1, enable (CiA 301
        order); a TPDO the layout does not use stays disabled."""
        layout = self.cfg.drive.pdo_layout
        for p in (pdomap.rpdo(self.node_id), *pdomap.tpdos(self.node_id, layout)):
            self.write(f"disable {p.name}", p.comm, 1, U32, p.cob_id | cia301.COB_INVALID)
            if p.entries is None:
                continue
            self.write(f"map {p.name}", p.map, 0, U8, 0)
            for i, entry in enumerate(p.entries, 1):
                self.write(f"map {p.name}", p.map, i, U32, entry)
            self.write(f"map {p.name}", p.map, 0, U8, len(p.entries))
            self.write(f"transmission type {p.name}", p.comm, 2, U8, cia301.TRANSMISSION_SYNC)
            self.write(f"enable {p.name}", p.comm, 1, U32, p.cob_id)

    # ------------------------------------------------------------------ end

    def hand_over(self) -> None:
        """Bring-up done: stop the heartbeat thread and close the bus; the control loop takes over from here.

        The drive stays NMT operational; the loop then sends the master heartbeat itself (raw frames, see
        :class:`~flexrt.master.loop.ControlLoop` ``master_heartbeat``) and the stop sequence's NMT pre-operational.
        One Bus (and thread) fewer during the cycle matters on the python-can-remote loopback bus, where every
        connected client slows the fan-out of every frame. :meth:`close` afterwards only finishes the disconnect.
        """
        self.started = False
        if self.heartbeat is not None:
            self.heartbeat.stop()
            self.heartbeat = None
        with contextlib.suppress(Exception):
            self.network.disconnect()

    def close(self) -> None:
        """NMT pre-operational (if started), stop the master heartbeat, disconnect (shuts the bus down)."""
        try:
            if self.started:
                with contextlib.suppress(Exception):
                    self.node.nmt.send_command(cia301.NMT_PRE_OPERATIONAL)
        finally:
            self.hand_over()  # heartbeat stopped, bus disconnected

    def __enter__(self) -> DriveSession:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def bringup_filters(node_id: int) -> list[dict[str, int | bool]]:
    """Receive filters of the bring-up Bus: the drive's SDO responses and its heartbeat."""
    return [{"can_id": cia301.SDO_TX_BASE + node_id, "can_mask": 0x7FF, "extended": False},
            {"can_id": cia301.HEARTBEAT_BASE + node_id, "can_mask": 0x7FF, "extended": False}]
