"""CiA 402 device control of the emulated axis: state machine, mode of operation, target torque, the torque gate.

One rule decides the motor torque (:meth:`DeviceControl.settle`): the target torque 0x6071 is followed (at SYNC:
clamped to +-0x6072, quantised) only while :attr:`DeviceControl.torque_enabled` - Operation enabled, NMT
operational, mode 10 (CST), encoders healthy; Quick stop active and Fault reaction active ramp the torque to zero
by 0x6087 and then complete the stop; in every other state the torque is zero at once. After each change the
statusword 0x6041 (state bits, bit 7 warning, bit 11 internal limit, bit 12 target torque used) and the torque
actual value 0x6077 are written to the process values.
"""

from __future__ import annotations

from collections.abc import Callable

from emulator import od
from emulator.axis import Axis, TorqueStage
from emulator.emcy import EmcyProducer
from emulator.nmt import NmtSlave
from emulator.statemachine import StateMachine
from flexrt.protocol import cia402, codec


class DeviceControl:
    """Device control of one axis, writing its results into the process values ``pv``.

    ``nmt`` and ``axis`` gate the torque (NMT operational, encoders healthy); ``emcy`` holds the error state
    (warning bit, fault reset, emergencies of a watchdog or fault); ``on_enabled()`` runs when the drive enters
    Operation enabled (the node re-arms its watchdogs).
    """

    def __init__(self, torque: TorqueStage, nmt: NmtSlave, axis: Axis, emcy: EmcyProducer, pv: dict[od.Key, int],
                 on_enabled: Callable[[], None]) -> None:
        self.sm = StateMachine()
        self.torque = torque
        self._nmt = nmt
        self._axis = axis
        self._emcy = emcy
        self._pv = pv
        self._on_enabled = on_enabled
        self.abort_option = cia402.ABORT_QUICK_STOP  # 0x6007
        self.mode = cia402.MODE_CST  # 0x6060
        self.supported_modes: frozenset[int] = frozenset({cia402.MODE_NONE, cia402.MODE_CST})  # accepted 0x6060
        self.target_raw = 0  # 0x6071 [per-mille], latched by the torque stage at SYNC

    @property
    def torque_enabled(self) -> bool:
        """The target torque is followed: Operation enabled, NMT operational, CST mode, encoders healthy."""
        return self.sm.enabled and self._nmt.operational and self.mode == cia402.MODE_CST and self._axis.healthy

    def load(self, stored: Callable[[int], int | None], supported_modes: frozenset[int]) -> None:
        """Parameters from the object store (``stored(index)``: raw sub-0 value, None if the file has no such
        object: then the value the drive has so far stays, the configuration's at power-on) and the 0x6060 values
        the drive accepts: power-on and NMT resets."""
        def keep(index: int, value: int) -> int:
            got = stored(index)
            return value if got is None else got

        self.supported_modes = supported_modes
        self.torque.max_permille = keep(cia402.OD_MAX_TORQUE, self.torque.max_permille)
        self.torque.slope_permille_s = keep(cia402.OD_TORQUE_SLOPE, self.torque.slope_permille_s)
        self.abort_option = keep(cia402.OD_ABORT_CONNECTION, self.abort_option)
        self.sm.quick_stop_option = keep(cia402.OD_QUICK_STOP_OPTION, self.sm.quick_stop_option)
        self._pv.update({
            od.K_CONTROLWORD: keep(cia402.OD_CONTROLWORD, 0),
            od.K_TARGET_TORQUE: self.target_raw,
            od.K_MAX_TORQUE: self.torque.max_permille,
            od.K_TORQUE_ACTUAL: self.torque.applied_raw,
        })
        self._pv.setdefault(od.K_STATUSWORD, self.sm.statusword())
        self.set_mode(keep(cia402.OD_MODES, cia402.MODE_NONE))

    def power_on(self) -> None:
        """NMT reset node: Switch on disabled, target torque 0."""
        self.sm.power_on()
        self.target_raw = 0

    def set_mode(self, mode: int) -> None:
        """0x6060 (its display 0x6061 follows at once): over SDO and RPDO only :attr:`supported_modes`; at start-up
        the file's default (whatever it is: a drive may power on in a mode it then runs without torque here)."""
        self.mode = mode
        self._pv[od.K_MODES] = self._pv[od.K_MODES_DISPLAY] = mode

    def controlword(self, controlword: int) -> None:
        """0x6040 to the state machine; a fault-reset edge clears the errors."""
        was_enabled = self.sm.enabled
        if self.sm.controlword(controlword):
            self._emcy.reset()
        if self.sm.enabled and not was_enabled:
            self._on_enabled()
        self.settle(0.0)

    def receive(self, keys: tuple[od.Key, ...], values: tuple[int, ...]) -> None:
        """Received process data: target torque, mode (if supported) and max torque (at most INT16_MAX) first,
        then the controlword."""
        controlword = None
        for key, value in zip(keys, values, strict=True):
            if key == od.K_CONTROLWORD:
                controlword = value
            elif key == od.K_TARGET_TORQUE:
                self.target_raw = value
            elif key == od.K_MODES:
                if value in self.supported_modes:
                    self.set_mode(value)
                continue
            elif key == od.K_MAX_TORQUE:
                value = min(value, codec.INT16_MAX)
                self.torque.max_permille = value
            self._pv[key] = value
        if controlword is not None:
            self.controlword(controlword)

    def fault(self, code: int) -> None:
        """Internal fault: EMCY ``code``, Fault reaction active (torque ramp), then Fault."""
        self._emcy.emit(code)
        self.sm.fault()
        self.settle(0.0)

    def connection_lost(self, code: int) -> None:
        """A watchdog fired: EMCY ``code`` and the 0x6007 abort-connection reaction."""
        self._emcy.emit(code)
        self.sm.abort_connection(self.abort_option)
        self.settle(0.0)

    def torque_off(self) -> None:
        """Power stage off at once (NMT leaves Operational, NMT reset)."""
        self.torque.off()
        self.settle(0.0)

    def power_off(self) -> None:
        """Process exit: Switch on disabled, torque zero at once."""
        self.sm.disable_voltage()
        self.torque_off()

    def settle(self, dt: float, follow: bool = False) -> None:
        """Bring the torque stage in line with the state over ``dt`` [s] (``follow``: latch the target, at SYNC),
        then the statusword and torque actual value."""
        if self.torque_enabled:
            if follow:
                self.torque.follow(self.target_raw)
        elif self.sm.stopping:
            if self.torque.ramp_down(dt):
                self.sm.stop_complete()
        else:
            self.torque.off()
        extra = ((cia402.SW_CST_TARGET_USED if self.torque_enabled else 0)
                 | (cia402.SW_INTERNAL_LIMIT if self.torque.limited else 0))
        self._pv[od.K_STATUSWORD] = self.sm.statusword(warning=self._emcy.warning, extra=extra)
        self._pv[od.K_TORQUE_ACTUAL] = self.torque.applied_raw
