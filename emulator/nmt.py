"""NMT slave (CiA 301): node state, heartbeat producer (0x1017) and heartbeat consumer (0x1016). Pure, time injected.

Times are seconds on the drive's clock (whatever ``now`` the caller passes); heartbeat periods are in ms as in
the object dictionary. :mod:`emulator.nmt_effects` turns frames into these calls and the results into frames.
"""

from __future__ import annotations

from enum import Enum

from flexrt.protocol import cia301


class NmtState(Enum):
    """NMT states with their heartbeat codes."""

    INITIALISING = cia301.HB_BOOTUP
    PRE_OPERATIONAL = cia301.HB_PRE_OPERATIONAL
    OPERATIONAL = cia301.HB_OPERATIONAL
    STOPPED = cia301.HB_STOPPED


class NmtAction(Enum):
    """What an NMT command asks of the node."""

    ENTER_OPERATIONAL = "operational"
    LEAVE_OPERATIONAL = "leave operational"
    RESET_NODE = "reset node"
    RESET_COMMUNICATION = "reset communication"


class NmtSlave:
    """The NMT state of node ``node_id``; :meth:`command` interprets an NMT frame ``[command, node]``."""

    def __init__(self, node_id: int) -> None:
        self.node_id = node_id
        self.state = NmtState.INITIALISING

    @property
    def operational(self) -> bool:
        return self.state is NmtState.OPERATIONAL

    def boot(self) -> None:
        """Initialisation finished (after the boot-up frame): Pre-operational."""
        self.state = NmtState.PRE_OPERATIONAL

    def command(self, command: int, node: int) -> NmtAction | None:
        """Apply an NMT command addressed to ``node`` (0 = all); returns the action for the node, if any."""
        if node not in (0, self.node_id):
            return None
        was_operational = self.operational
        if command == cia301.NMT_START:
            self.state = NmtState.OPERATIONAL
            return None if was_operational else NmtAction.ENTER_OPERATIONAL
        if command == cia301.NMT_STOP:
            self.state = NmtState.STOPPED
        elif command == cia301.NMT_PRE_OPERATIONAL:
            self.state = NmtState.PRE_OPERATIONAL
        elif command == cia301.NMT_RESET_NODE:
            self.state = NmtState.INITIALISING
            return NmtAction.RESET_NODE
        elif command == cia301.NMT_RESET_COMM:
            self.state = NmtState.INITIALISING
            return NmtAction.RESET_COMMUNICATION
        else:
            return None  # unknown command: ignored
        return NmtAction.LEAVE_OPERATIONAL if was_operational else None


class HeartbeatProducer:
    """Heartbeat schedule of 0x1017 [ms]; 0 disables it. Missed beats are skipped, never sent in a burst."""

    def __init__(self, period_ms: int = 0) -> None:
        self.period = period_ms / 1000.0
        self._due = float("inf")

    def configure(self, period_ms: int, now: float) -> None:
        """New 0x1017 value: the next heartbeat is one period from ``now``."""
        self.period = period_ms / 1000.0
        self._due = now + self.period if period_ms > 0 else float("inf")

    def due(self, now: float) -> bool:
        """True once per period when a heartbeat is to be sent at ``now`` [s]."""
        if now < self._due:
            return False
        self._due += self.period
        if self._due <= now:  # late by more than a period: restart the schedule from now
            self._due = now + self.period
        return True


class HeartbeatConsumer:
    """Watch on one producer per 0x1016 sub 1 (``node << 16 | time_ms``); 0 in either field disables it.

    Monitoring starts with the first heartbeat received after configuration (CiA 301); a loss is reported once,
    and the watch re-arms with the next heartbeat.
    """

    def __init__(self) -> None:
        self.node = 0
        self.timeout = 0.0
        self._last: float | None = None
        self._lost = False

    def configure(self, value: int) -> None:
        """Set from a raw 0x1016:01 value."""
        node = (value >> 16) & 0xFF
        ms = value & 0xFFFF
        self.node = node if (1 <= node <= 127 and ms > 0) else 0
        self.timeout = ms / 1000.0
        self._last = None
        self._lost = False

    @property
    def cob_id(self) -> int | None:
        """COB-ID watched, or None when disabled."""
        return cia301.HEARTBEAT_BASE + self.node if self.node else None

    def heard(self, now: float) -> None:
        """A heartbeat (or boot-up) of the watched node arrived at ``now`` [s]."""
        self._last = now
        self._lost = False

    def expired(self, now: float) -> bool:
        """True exactly once when no heartbeat came for longer than the consumer time."""
        if self._last is None or self._lost or not self.node:
            return False
        if now - self._last > self.timeout:
            self._lost = True
            return True
        return False
