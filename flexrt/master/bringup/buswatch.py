"""What the bus said while bring-up or ``flexrt probe`` waited for the drive: the evidence for one likely cause.

A :class:`BusWatch` listens beside canopen on the session's bus (a ``can.Listener`` on its notifier) and keeps:
error frames by SocketCAN error class (``linux/can/error.h``: the class bits are the error frame's CAN id), the NMT
state each node's heartbeat last reported, and how many other frames passed. When the drive does not answer,
:meth:`BusWatch.cause` turns that into one line, most telling evidence first:

- error frames: protocol / bus errors mean frames are corrupted on the wire (a bitrate other than the drive's, a
  missing 120 Ohm termination, wiring); only ACK errors mean nobody acknowledged (drive off, not on this bus, or at
  another bitrate); bus-off means the controller gave up (``restart-ms`` brings it back);
- the drive's heartbeat saying NMT stopped (no SDO is served there), or present without SDO answers;
- other nodes heard but not the drive (``drive.node_id``);
- nothing at all. On a SocketCAN bus error frames pass whatever the receive filters (the kernel's error mask); other
  frames only where the bus is unfiltered (``sees_all``), as ``flexrt probe`` opens it.
"""

from __future__ import annotations

import threading
import time
from collections import Counter

import can

from flexrt.protocol import cia301

# SocketCAN error classes (linux/can/error.h), in the order the cause names them
ERROR_CLASSES = ((0x040, "bus-off"), (0x008, "protocol violation"), (0x080, "bus error"),
                 (0x004, "controller problem"), (0x010, "transceiver problem"), (0x020, "no ACK"),
                 (0x001, "TX timeout"), (0x002, "lost arbitration"), (0x100, "controller restarted"))
HINTS = {"an SDO answer": "another master busy with it, or its SDO server elsewhere",
         "a boot-up": "it did not restart on NMT reset communication (CiA 301 has it send a boot-up)"}
WIRE = "check the bitrate (`ip -details link show can0` against the drive's), 120 Ohm termination at both ends, wiring"


class BusWatch(can.Listener):
    """Counts what passes (module docstring); ``node_id`` is the drive's, ``sees_all`` whether the bus is unfiltered."""

    def __init__(self, node_id: int, sees_all: bool = False) -> None:
        self.node_id = node_id
        self.sees_all = sees_all
        self.errors: Counter[str] = Counter()
        self.states: dict[int, int] = {}  # node id -> NMT state of its last heartbeat (toggle bit cleared)
        self.frames = 0
        self._lock = threading.Lock()

    def on_message_received(self, msg: can.Message) -> None:
        with self._lock:
            if msg.is_error_frame:
                for bit, name in ERROR_CLASSES:
                    if msg.arbitration_id & bit:
                        self.errors[name] += 1
                return
            self.frames += 1
            node = msg.arbitration_id - cia301.HEARTBEAT_BASE
            if not msg.is_extended_id and 1 <= node <= 127 and len(msg.data) == 1:
                state = msg.data[0] & 0x7F  # a boot-up (0) leaves the node pre-operational (CiA 301)
                self.states[node] = cia301.HB_PRE_OPERATIONAL if state == cia301.HB_BOOTUP else state

    def evidence(self, timeout: float) -> None:
        """Wait up to ``timeout`` [s] for an error frame or the drive's heartbeat (a drive may beat once a second)."""
        end = time.monotonic() + timeout
        while time.monotonic() < end and not self.errors and self.node_id not in self.states:
            time.sleep(0.02)

    def cause(self, expected: str = "an SDO answer") -> str:
        """The likely cause of the drive's silence (``expected`` did not come), one line (no trailing full stop)."""
        with self._lock:
            errors, states, frames = dict(self.errors), dict(self.states), self.frames
        node = self.node_id
        if errors:
            seen = ", ".join(f"{name} x{count}" for name, count in errors.items())
            if "bus-off" in errors:
                hint = "the CAN controller went bus-off, most often at a wrong bitrate (restart-ms brings it back)"
            elif errors.keys() & {"protocol violation", "bus error"}:
                hint = "frames are corrupted on the wire: most likely a bitrate other than the drive's, or termination"
            elif errors.keys() <= {"no ACK", "TX timeout"}:
                hint = "nobody acknowledged our frames: the drive is off, not on this bus, or at another bitrate"
            else:
                hint = "the bus is in trouble"
            return f"CAN error frames ({seen}): {hint}; {WIRE}"
        if node in states:
            if states[node] == cia301.HB_STOPPED:
                return (f"node {node}'s heartbeat says NMT stopped, where no SDO is served: NMT pre-operational (or a "
                        "power cycle) first")
            hint = HINTS.get(expected, "")
            return (f"node {node}'s heartbeat is on the bus ({cia301.HB_STATE_NAMES.get(states[node], 'state ?')}) "
                    f"but {expected} did not come" + (f": {hint}" if hint else ""))
        if self.sees_all and states:
            heard = ", ".join(str(n) for n in sorted(states))
            return f"heard node(s) {heard} but not node {node}: is drive.node_id right?"
        if self.sees_all and frames:
            return f"{frames} frames on the bus, none from node {node}: is drive.node_id right?"
        where = "nothing at all on the bus" if self.sees_all else f"nothing from node {node}"
        return (f"{where}: drive powered and connected, the bus up at the drive's bitrate? (a wrong bitrate shows as "
                "error frames on a real controller; a bus-off one stays silent without restart-ms)")
