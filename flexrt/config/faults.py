"""The ``faults:`` section: faults scheduled in control time, and the rows of ``flexrt faults``.

Time: every ``at`` is **control time** [s], counted from the drive's brake release (the first SYNC the drive
handles in Operation enabled; plant time 0 in the emulator's rows, ``plant.stream``), which is the controller's
control start to within a cycle or two. A fault is one entry that names exactly one kind with its parameters::

    faults:
      schedule:                       # played in every bench of this config (flexrt hil and flexrt faults)
        - {at: 1.0, stall: {duration: 0.012}}
      campaign:                       # flexrt faults: one short bench per row (empty: the standard campaign)
        - name: rogue_rpdo1
          duration: 2.5
          faults: [{at: 1.0, foreign_node: {frame: rpdo1, controlword: 0x0F, torque: 1.0}}]

Who plays what: the drive-side kinds (:data:`DRIVE_KINDS`) are played by the emulator process
(:mod:`emulator.faultplayer`) in ``flexrt hil`` and ``flexrt faults`` alike; ``foreign_node`` by a node of its own on
the bus and ``signal`` by the supervisor, both only under ``flexrt faults`` (:mod:`flexrt.app.campaign.runner`).
Ranges of every numeric field: :data:`FAULT_BOUNDS` (registered in :mod:`flexrt.config.bounds`).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Literal

from flexrt.errors import ConfigError

Encoder = Literal["link", "motor"]


@dataclass(frozen=True)
class Stall:
    """The emulator process frozen (its receive loop not run) for ``duration`` [s], as in a host stall."""

    duration: float = 0.012


@dataclass(frozen=True)
class DropTpdo:
    """Each TPDO sent during ``duration`` [s] is lost with ``probability``."""

    probability: float = 1.0
    duration: float = 0.005


@dataclass(frozen=True)
class DelayTpdo:
    """Each TPDO sent during ``duration`` [s] goes out ``delay`` [s] late, with ``probability``."""

    delay: float = 0.002
    probability: float = 1.0
    duration: float = 0.010


@dataclass(frozen=True)
class DuplicateTpdo:
    """Each TPDO sent during ``duration`` [s] goes out twice, with ``probability``."""

    probability: float = 1.0
    duration: float = 0.1


@dataclass(frozen=True)
class EncoderGlitch:
    """One sample (the TPDOs of one SYNC) carries the encoder ``counts`` off the true value."""

    counts: int = 2000
    encoder: Encoder = "link"


@dataclass(frozen=True)
class EncoderStuck:
    """The encoder's value in the TPDOs stays the one of the fault's first SYNC for ``duration`` [s]."""

    duration: float = 0.1
    encoder: Encoder = "link"


@dataclass(frozen=True)
class DriveFault:
    """The drive faults as a real one would: EMCY (over-current 0x2310 or encoder 0x7305), Fault reaction, Fault."""

    code: Literal["over_current", "encoder"] = "over_current"


@dataclass(frozen=True)
class TorqueMismatch:
    """The drive reports a torque actual (0x6077) ``offset`` [N m] off what it applies, for ``duration`` [s]."""

    offset: float = 0.3
    duration: float = 0.1


@dataclass(frozen=True)
class Silence:
    """The drive sends nothing (TPDOs, heartbeat, EMCY, SDO) for ``duration`` [s]."""

    duration: float = 0.05


@dataclass(frozen=True)
class ForeignNode:
    """Another node's frames on the drive's and the controller's COB-IDs, for ``duration`` [s] at ``rate_hz``.

    frame: ``rpdo1`` (0x200 + node id: ``controlword``, target torque ``torque`` [N m]), ``sync`` (0x080, a
    second SYNC producer), ``nmt`` (``nmt_command`` to the drive, once) or ``sdo`` (an upload of 0x6041 from the
    drive, once).
    """

    frame: Literal["rpdo1", "sync", "nmt", "sdo"] = "rpdo1"
    controlword: int = 0x0F
    torque: float = 1.0
    rate_hz: float = 1000.0
    duration: float = 0.2
    nmt_command: int = 0x80  # enter pre-operational


@dataclass(frozen=True)
class SignalFault:
    """A signal to one of the bench's processes; after SIGSTOP, SIGCONT ``resume_after`` [s] later (None: never,
    the supervisor then ends the frozen process with SIGKILL when the row ends)."""

    process: Literal["controller", "emulator"] = "controller"
    signal: Literal["SIGKILL", "SIGSTOP"] = "SIGKILL"
    resume_after: float | None = 0.2


KINDS = ("stall", "drop_tpdo", "delay_tpdo", "duplicate_tpdo", "encoder_glitch", "encoder_stuck", "drive_fault",
         "torque_mismatch", "silence", "foreign_node", "signal")
DRIVE_KINDS = KINDS[:9]  # played inside the emulator process


@dataclass(frozen=True)
class Fault:
    """One fault at control time ``at`` [s]: exactly one of the kind fields is set (its parameters)."""

    at: float = 1.0
    stall: Stall | None = None
    drop_tpdo: DropTpdo | None = None
    delay_tpdo: DelayTpdo | None = None
    duplicate_tpdo: DuplicateTpdo | None = None
    encoder_glitch: EncoderGlitch | None = None
    encoder_stuck: EncoderStuck | None = None
    drive_fault: DriveFault | None = None
    torque_mismatch: TorqueMismatch | None = None
    silence: Silence | None = None
    foreign_node: ForeignNode | None = None
    signal: SignalFault | None = None

    def __post_init__(self) -> None:
        named = [k for k in KINDS if getattr(self, k) is not None]
        if len(named) != 1:
            raise ConfigError(f"faults: the fault at {self.at:g} s must name exactly one kind of "
                              f"{', '.join(KINDS)}; got {', '.join(named) or 'none'}")

    @property
    def kind(self) -> str:
        """The kind's name (``stall``, ``foreign_node``, ...)."""
        return next(k for k in KINDS if getattr(self, k) is not None)

    @property
    def params(self) -> object:
        """The kind's parameters (a :class:`Stall`, :class:`ForeignNode`, ...)."""
        return getattr(self, self.kind)

    def describe(self) -> str:
        """One line: ``stall duration=0.012 at 1 s``."""
        p = ", ".join(f"{f.name}={getattr(self.params, f.name)!r}" for f in dataclasses.fields(self.params))
        return f"{self.kind}({p}) at {self.at:g} s"


@dataclass(frozen=True)
class CampaignRow:
    """One bench of ``flexrt faults``: ``duration`` [s] of control with ``faults`` played."""

    name: str = "row"
    duration: float = 2.5
    faults: tuple[Fault, ...] = ()


@dataclass(frozen=True)
class FaultsConfig:
    schedule: tuple[Fault, ...] = ()
    campaign: tuple[CampaignRow, ...] = ()

    def drive_side(self) -> tuple[Fault, ...]:
        """The faults the emulator process plays."""
        return tuple(f for f in self.schedule if f.kind in DRIVE_KINDS)


_PER_FAULT: dict[str, str] = {
    "at": "[0, 3600] s",
    "stall.duration": "(0, 10] s",
    "drop_tpdo.probability": "[0, 1]",
    "drop_tpdo.duration": "(0, 3600] s",
    "delay_tpdo.delay": "(0, 1] s",
    "delay_tpdo.probability": "[0, 1]",
    "delay_tpdo.duration": "(0, 3600] s",
    "duplicate_tpdo.probability": "[0, 1]",
    "duplicate_tpdo.duration": "(0, 3600] s",
    "encoder_glitch.counts": "[-2147483648, 2147483647] counts",
    "encoder_stuck.duration": "(0, 3600] s",
    "torque_mismatch.offset": "[-1000, 1000] N m",
    "torque_mismatch.duration": "(0, 3600] s",
    "silence.duration": "(0, 3600] s",
    "foreign_node.controlword": "[0, 65535]",
    "foreign_node.torque": "[-1000, 1000] N m",
    "foreign_node.rate_hz": "(0, 20000] Hz",
    "foreign_node.duration": "(0, 3600] s",
    "foreign_node.nmt_command": "[0, 255]",
    "signal.resume_after": "(0, 3600] s",
}
FAULT_BOUNDS: dict[str, str] = {
    **{f"faults.schedule[*].{k}": v for k, v in _PER_FAULT.items()},
    **{f"faults.campaign[*].faults[*].{k}": v for k, v in _PER_FAULT.items()},
    "faults.campaign[*].duration": "(0, 3600] s",
}
