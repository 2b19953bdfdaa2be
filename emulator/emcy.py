"""The drive's error reporting: error register 0x1001, error code 0x603F and EMCY frames (CiA 301 / CiA 402).

An emergency sets the 0x1001 bits of its code's class (:func:`flexrt.protocol.cia301.error_register_bits`,
accumulated until cleared), writes the code to 0x603F and sends ``EMCY(code, 0x1001, 5 zero bytes)`` on
COB-ID 0x080 + node id. A fault reset clears both objects and sends the error-reset EMCY 0x0000 once; an NMT
reset clears them silently. EMCY frames go out only in NMT Pre-operational and Operational (not Stopped).
"""

from __future__ import annotations

from collections.abc import Callable

from emulator.counters import DriveCounters
from emulator.nmt import NmtSlave, NmtState
from emulator.od import K_ERROR_CODE, K_ERROR_REGISTER, Key
from flexrt.protocol import cia301, codec

_SENDING_STATES = (NmtState.PRE_OPERATIONAL, NmtState.OPERATIONAL)


class EmcyProducer:
    """The error state of node ``node_id``, kept in the process values ``pv`` (its 0x1001 and 0x603F entries).

    ``send(cob_id, payload)`` puts a frame on the bus; ``counters.emcys`` counts the EMCY frames sent.
    """

    def __init__(self, node_id: int, nmt: NmtSlave, pv: dict[Key, int], send: Callable[[int, bytes], None],
                 counters: DriveCounters) -> None:
        self.cob_id = cia301.EMCY_BASE + node_id
        self._nmt = nmt
        self._pv = pv
        self._send = send
        self._counters = counters
        self.register = 0  # 0x1001
        self.forget()

    @property
    def warning(self) -> bool:
        """An error is registered (statusword bit 7 outside Fault)."""
        return self.register != 0

    def emit(self, code: int) -> None:
        """Emergency ``code``: 0x1001 bits set, 0x603F = ``code``, EMCY frame."""
        self.register |= cia301.error_register_bits(code)
        self._pv[K_ERROR_REGISTER] = self.register
        self._pv[K_ERROR_CODE] = code
        self._frame(code)

    def reset(self) -> None:
        """Fault reset: 0x1001 and 0x603F cleared, EMCY 0x0000 (error reset) if anything was set."""
        if self.register or self._pv[K_ERROR_CODE]:
            self.forget()
            self._frame(cia301.EMCY_NO_ERROR)

    def forget(self) -> None:
        """NMT reset (and power-on): 0x1001 and 0x603F cleared, no frame."""
        self.register = 0
        self._pv[K_ERROR_REGISTER] = 0
        self._pv[K_ERROR_CODE] = 0

    def _frame(self, code: int) -> None:
        if self._nmt.state in _SENDING_STATES:
            self._counters.emcys += 1
            self._send(self.cob_id, codec.EMCY.pack(code, self.register, bytes(5)))
