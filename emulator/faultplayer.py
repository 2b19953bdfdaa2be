"""Drive-side fault injection: the faults of ``faults.schedule`` that the emulator process plays on its node.

:class:`FaultPlayer` sits between the process's receive loop and its :class:`~emulator.drive.DriveNode`, and
:class:`FaultBus` between the node and its python-can bus, so that the node itself is untouched. Each fault
starts at its control time ``at`` [s] (the plant time of the drive, 0 at the brake release; nothing is played
while the brake holds) and acts as the drive or its host would:

=============== ===========================================================================================
stall           the process's receive loop frozen for ``duration`` (frames queue up in the socket, as in a host
                stall; the node then meets its backlog as a real drive does)
drop_tpdo       each TPDO lost with ``probability``, for ``duration``
delay_tpdo      each TPDO sent ``delay`` late with ``probability``, for ``duration`` (order kept)
duplicate_tpdo  each TPDO sent twice with ``probability``, for ``duration``
encoder_glitch  the encoder value in the TPDOs of one SYNC off by ``counts``
encoder_stuck   the encoder value in the TPDOs held at the first SYNC's for ``duration``
drive_fault     EMCY over-current (:data:`EMCY_OVERCURRENT_OUTPUT`) or encoder (0x7305), then Fault reaction
                and Fault (:meth:`emulator.drive.DriveNode.raise_fault`)
torque_mismatch the torque actual (0x6077) in the TPDOs ``offset`` [N m] off what the drive applies
silence         nothing sent at all (TPDOs, heartbeat, EMCY, SDO) for ``duration``
=============== ===========================================================================================

Each fault says when it took effect, in one line on stdout (the run folder's ``emulator.log``), with the
machine's CLOCK_MONOTONIC so that the campaign can place it among the controller's cycles::

    flexrt-emulator: fault torque_mismatch began at 1234.567890 s (monotonic), control time 1.000 s
"""

from __future__ import annotations

import random
import time
from collections import deque
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import can

from emulator import od
from flexrt.config.faults import Fault
from flexrt.protocol import cia301, cia402

if TYPE_CHECKING:
    from emulator.drive import DriveNode

EMCY_OVERCURRENT_OUTPUT = 0x2310  # CiA 301 error code: current, device output side (a continuous over-current)
DRIVE_FAULT_CODES = {"over_current": EMCY_OVERCURRENT_OUTPUT, "encoder": cia301.EMCY_ENCODER}
K_TORQUE_ACTUAL: od.Key = (cia402.OD_TORQUE_ACTUAL, 0)
BEGAN_LINE = "flexrt-emulator: fault {kind} began at {mono:.6f} s (monotonic), control time {t:.3f} s"
ENDED_LINE = "flexrt-emulator: fault {kind} ended at {mono:.6f} s (monotonic), {n} frames affected"
_INT16, _INT32 = (-0x8000, 0x7FFF), (-0x8000_0000, 0x7FFF_FFFF)


class _Active:
    """One scheduled fault and its progress (began, frames affected, state of a held value)."""

    def __init__(self, fault: Fault) -> None:
        self.fault = fault
        self.kind = fault.kind
        self.p: Any = fault.params
        self.began: float | None = None  # control time the fault took effect [s]
        self.done = False
        self.frames = 0
        self.sync: int | None = None  # encoder_glitch: the SYNC whose TPDOs carry it
        self.held: int | None = None  # encoder_stuck: the value held

    def window(self, t: float) -> bool:
        """True while control time ``t`` [s] is in [at, at + duration) (faults without duration: at their start)."""
        duration = getattr(self.p, "duration", None)
        return t >= self.fault.at and (duration is None or t < self.fault.at + duration)


class FaultBus:
    """The node's view of ``bus``: what it sends passes the active faults (:meth:`FaultPlayer.outgoing`)."""

    def __init__(self, bus: can.BusABC, player: FaultPlayer) -> None:
        self.inner = bus
        self._player = player
        self._later: deque[tuple[float, can.Message]] = deque()  # delayed frames, due time [s, monotonic]

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self._release_due()
        for out, delay in self._player.outgoing(msg):
            if delay > 0.0:
                self._later.append((time.monotonic() + delay, out))
            else:
                self.inner.send(out, timeout)

    def recv(self, timeout: float | None = None) -> can.Message | None:
        self._release_due()
        if self._later and timeout is not None:
            timeout = min(timeout, max(0.0, self._later[0][0] - time.monotonic()))
        msg = self.inner.recv(timeout)
        self._release_due()
        return msg

    def _release_due(self) -> None:
        now = time.monotonic()
        while self._later and self._later[0][0] <= now:
            self.inner.send(self._later.popleft()[1])

    def __getattr__(self, name: str) -> Any:  # everything else (shutdown, channel_info, ...) is the bus's
        return getattr(self.inner, name)


class FaultPlayer:
    """Plays ``faults`` (drive-side kinds) on the node given to :meth:`attach`; see the module docstring.

    ``bus``: the process's bus; the node is built on :attr:`bus` (the bus itself when there is nothing to play).
    ``say``: where the began/ended lines go (stdout, flushed); ``seed``: the probabilities' random stream.
    """

    def __init__(self, faults: tuple[Fault, ...], bus: can.BusABC, *, say: Callable[[str], None] | None = None,
                 seed: int = 0) -> None:
        self._faults = [_Active(f) for f in faults]
        self.bus: can.BusABC | FaultBus = FaultBus(bus, self) if self._faults else bus
        self._say = say or (lambda s: print(s, flush=True))
        self._rng = random.Random(seed)
        self.node: DriveNode | None = None

    def attach(self, node: DriveNode) -> None:
        self.node = node

    # ------------------------------------------------------------------ the receive loop

    def poll(self, timeout: float) -> int:
        """One turn of the node's receive loop (:meth:`emulator.drive.DriveNode.poll`), after the faults due now
        started."""
        node = self.node
        assert node is not None, "attach the node first"
        if self._faults:
            self._start_due(node)
        return node.poll(timeout)

    def _start_due(self, node: DriveNode) -> None:
        t = self._control_time()
        if t is None:
            return
        for a in self._faults:
            if a.done or not a.window(t):
                if a.began is not None and not a.done and t >= a.fault.at:
                    self._end(a)
                continue
            if a.kind == "stall" and a.began is None:
                self._begin(a, t)
                time.sleep(a.p.duration)  # frozen: nothing received, nothing sent, no timer run
                self._end(a)
            elif a.kind == "drive_fault" and a.began is None:
                self._begin(a, t)
                node.raise_fault(DRIVE_FAULT_CODES[a.p.code])
                self._end(a)

    def _control_time(self) -> float | None:
        node = self.node
        if node is None or not node.axis.released:
            return None
        return float(node.axis.t)

    def _begin(self, a: _Active, t: float) -> None:
        a.began = t
        self._say(BEGAN_LINE.format(kind=a.kind, mono=time.monotonic(), t=t))

    def _end(self, a: _Active) -> None:
        a.done = True
        self._say(ENDED_LINE.format(kind=a.kind, mono=time.monotonic(), n=a.frames))

    # ------------------------------------------------------------------ frames out

    def outgoing(self, msg: can.Message) -> list[tuple[can.Message, float]]:
        """What goes on the bus for ``msg`` the node sends: ``(frame, delay [s])`` pairs (none: it is lost)."""
        t = self._control_time()
        node = self.node
        if t is None or node is None:
            return [(msg, 0.0)]
        layouts = {lay.cob_id: lay for lay in node.pdos.tpdos if lay.enabled}
        layout = layouts.get(msg.arbitration_id)
        out: list[tuple[can.Message, float]] = [(msg, 0.0)]
        for a in self._faults:
            if a.done or not a.window(t) or a.kind in ("stall", "drive_fault"):
                continue
            if a.kind == "silence":
                self._hit(a, t)
                return []
            if layout is None:
                continue
            if a.kind in ("drop_tpdo", "delay_tpdo", "duplicate_tpdo"):
                if self._rng.random() >= a.p.probability:
                    continue
                self._hit(a, t)
                if a.kind == "drop_tpdo":
                    return []
                out = ([(m, d + a.p.delay) for m, d in out] if a.kind == "delay_tpdo" else
                       [pair for pair in out for _ in range(2)])
            else:
                out = [(self._rewrite(a, node, layout, m, t), d) for m, d in out]
        return out

    def _hit(self, a: _Active, t: float) -> None:
        if a.began is None:
            self._begin(a, t)
        a.frames += 1

    def _rewrite(self, a: _Active, node: DriveNode, layout: Any, msg: can.Message, t: float) -> can.Message:
        """The TPDO ``msg`` with the encoder or torque actual value the fault reports instead of the true one."""
        key = K_TORQUE_ACTUAL if a.kind == "torque_mismatch" else (
            node.link_key if a.p.encoder == "link" else od.K_POSITION)
        if key not in layout.keys:
            return msg
        if a.kind == "encoder_glitch":
            syncs = node.counters.syncs
            if a.sync is None:
                a.sync = syncs
            elif syncs != a.sync:
                self._end(a)
                return msg
        i = layout.keys.index(key)
        values = list(layout.codec.unpack(bytes(msg.data)))
        true = values[i]
        if a.kind == "torque_mismatch":
            rated = node.scaling.rated_torque
            values[i] = _clamp(true + round(a.p.offset * 1000.0 / rated), _INT16)
        elif a.kind == "encoder_glitch":
            values[i] = _clamp(true + a.p.counts, _INT32)
        else:  # encoder_stuck
            a.held = true if a.held is None else a.held
            values[i] = a.held
        self._hit(a, t)
        return can.Message(arbitration_id=msg.arbitration_id, data=layout.codec.pack(*values),
                           is_extended_id=False)


def _clamp(v: int, lim: tuple[int, int]) -> int:
    return max(lim[0], min(lim[1], int(v)))
