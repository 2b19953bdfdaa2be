"""The drive's object dictionary: the EDS, canopen's ``LocalNode`` as SDO server and store, start-up values.

The EDS (``flexrt_drive.eds``) is the one description of the emulated drive's objects: their data types, access,
PDO mappability and defaults. The master holds no copy of it (bring-up reads and writes raw values with its own
struct layouts); tools and tests that want named access load this file into a ``canopen.RemoteNode``.

Start-up values are written into the store at power-on and again on every NMT reset (of their area), so they
win over the EDS defaults for the whole run: the drive parameters of the run configuration (rated torque,
encoder resolutions, max torque, identity, heartbeat; :func:`startup_values`), then the node's ``overrides``.
"""

from __future__ import annotations

import struct
from pathlib import Path

from canopen import LocalNode
from canopen.objectdictionary import ODVariable
from canopen.sdo import SdoAbortedError

from flexrt.config import DriveConfig
from flexrt.errors import ConfigError
from flexrt.protocol import cia301, cia402

EDS_PATH = Path(__file__).with_name("flexrt_drive.eds")

Key = tuple[int, int]  # (index, subindex)

# objects the drive acts on or computes (the process values of :class:`~emulator.drive.DriveNode`)
K_ERROR_REGISTER: Key = (cia301.OD_ERROR_REGISTER, 0)
K_ERROR_CODE: Key = (cia402.OD_ERROR_CODE, 0)
K_CONTROLWORD: Key = (cia402.OD_CONTROLWORD, 0)
K_STATUSWORD: Key = (cia402.OD_STATUSWORD, 0)
K_MODES: Key = (cia402.OD_MODES, 0)
K_MODES_DISPLAY: Key = (cia402.OD_MODES_DISPLAY, 0)
K_POSITION: Key = (cia402.OD_POSITION_ACTUAL, 0)
K_VELOCITY: Key = (cia402.OD_VELOCITY_ACTUAL, 0)
K_TARGET_TORQUE: Key = (cia402.OD_TARGET_TORQUE, 0)
K_MAX_TORQUE: Key = (cia402.OD_MAX_TORQUE, 0)
K_TORQUE_ACTUAL: Key = (cia402.OD_TORQUE_ACTUAL, 0)
K_LINK_POSITION: Key = (cia402.OD_ADDITIONAL_POSITION, 1)
K_CONSUMER_HEARTBEAT: Key = (cia301.OD_CONSUMER_HEARTBEAT, 1)
OD_DIAGNOSTICS = 0x2000  # manufacturer object: subs 1..5 = the first five DriveCounters, read-only

# read from the drive's state, never from the store: a start-up value for one of these would never be seen
COMPUTED: frozenset[Key] = frozenset({K_ERROR_REGISTER, K_ERROR_CODE, K_STATUSWORD, K_MODES_DISPLAY, K_POSITION,
                                      K_VELOCITY, K_TARGET_TORQUE, K_TORQUE_ACTUAL, K_LINK_POSITION})


def startup_values(drive: DriveConfig) -> dict[Key, int]:
    """Object values taken from the ``drive`` section of the run configuration (raw integers)."""
    return {
        (cia301.OD_PRODUCER_HEARTBEAT, 0): drive.heartbeat_ms,
        (cia301.OD_IDENTITY, 1): drive.vendor_id,
        (cia301.OD_IDENTITY, 2): drive.product_code,
        (cia402.OD_MAX_TORQUE, 0): drive.max_torque_permille,
        (cia402.OD_RATED_TORQUE, 0): drive.rated_torque_mNm,
        (cia402.OD_TORQUE_SLOPE, 0): drive.torque_slope_permille_s,
        (cia402.OD_POSITION_ENCODER_RES, 1): drive.motor_counts_per_rev,
        (cia402.OD_POSITION_ENCODER_RES, 2): 1,
        (cia402.OD_ADDITIONAL_ENCODER_INC, 1): drive.link_counts_per_rev,
        (cia402.OD_ADDITIONAL_ENCODER_REV, 1): 1,
    }


class DriveObjects(LocalNode):
    """canopen ``LocalNode`` used only as object store and SDO server.

    canopen's NMT slave is not used: it would start its heartbeat with ``send_periodic`` when 0x1017 is written.
    The drive node implements NMT, heartbeat, SYNC and PDOs itself and feeds SDO requests to :attr:`sdo` from
    its own receive loop, so no canopen thread runs in the drive.
    """

    def __init__(self, node_id: int, startup: dict[Key, int]) -> None:
        super().__init__(node_id, str(EDS_PATH))
        self._write_callbacks.remove(self.nmt.on_write)  # no send_periodic heartbeat from canopen
        self._startup = dict(startup)
        for (index, subindex), value in self._startup.items():
            self._check_startup(index, subindex, value)
        self.restore(cia301.ALL_AREAS)

    def _check_startup(self, index: int, subindex: int, value: int) -> None:
        """Raise ``ConfigError`` for a start-up value the store cannot hold or the drive would never report."""
        where = f"0x{index:04X}:{subindex:02X}"
        if (index, subindex) in COMPUTED or index == OD_DIAGNOSTICS:
            raise ConfigError(f"start-up value {where}: computed by the drive, cannot be preset")
        try:
            self._find_object(index, subindex).encode_raw(value)
        except SdoAbortedError:
            raise ConfigError(f"start-up value {where}: no such object in {EDS_PATH.name}") from None
        except (struct.error, TypeError, ValueError) as e:
            raise ConfigError(f"start-up value {where}: {value!r} does not fit its data type ({e})") from None

    def variable(self, index: int, subindex: int = 0) -> ODVariable:
        """The OD entry (raises ``SdoAbortedError`` if it does not exist)."""
        return self._find_object(index, subindex)

    def value(self, index: int, subindex: int = 0) -> int:
        """Current raw value of an object as the master would read it (read callbacks included)."""
        var = self._find_object(index, subindex)
        return var.decode_raw(self.get_data(index, subindex))

    def stored(self, index: int, subindex: int = 0) -> int:
        """Stored raw value, bypassing read callbacks (for configuration objects)."""
        var = self._find_object(index, subindex)
        try:
            data = self.data_store[index][subindex]
        except KeyError:
            return var.value if var.value is not None else var.default
        return var.decode_raw(data)

    def store(self, index: int, subindex: int, value: int) -> None:
        """Write a raw value without SDO checks or write callbacks (start-up, internal state)."""
        var = self._find_object(index, subindex)
        self.data_store.setdefault(index, {})[subindex] = var.encode_raw(value)

    def restore(self, area: tuple[int, int]) -> None:
        """Forget SDO-written values with ``lo <= index <= hi`` and re-apply the start-up values there."""
        lo, hi = area
        for index in [i for i in self.data_store if lo <= i <= hi]:
            del self.data_store[index]
        for (index, subindex), value in self._startup.items():
            if lo <= index <= hi:
                self.store(index, subindex, value)
