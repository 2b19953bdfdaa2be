"""The drive's object dictionary: the EDS, canopen's ``LocalNode`` as SDO server and store, start-up values.

The EDS (``flexrt_drive.eds``) is the schema shared with the master (``canopen.RemoteNode``). Values that are
drive parameters in the run configuration (rated torque, encoder resolutions, max torque, identity, heartbeat)
are written into the store at start-up and restored on NMT reset, so an SDO read returns the configured drive.
"""

from __future__ import annotations

from pathlib import Path

from canopen import LocalNode
from canopen.objectdictionary import ODVariable

from flexrt.config import DriveConfig
from flexrt.protocol import cia301, cia402

EDS_PATH = Path(__file__).with_name("flexrt_drive.eds")

Key = tuple[int, int]  # (index, subindex)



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
        self.restore(cia301.ALL_AREAS)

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
