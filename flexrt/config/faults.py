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

    duration: float = 0.012  #: [s] how long the emulator is frozen


@dataclass(frozen=True)
class DropTpdo:
    """Each TPDO sent during ``duration`` [s] is lost with ``probability``."""

    probability: float = 1.0  #: the chance that each TPDO is lost
    duration: float = 0.005  #: [s] how long TPDOs are dropped


@dataclass(frozen=True)
class DelayTpdo:
    """Each TPDO sent during ``duration`` [s] goes out ``delay`` [s] late, with ``probability``."""

    delay: float = 0.002  #: [s] how late each delayed TPDO goes out
    probability: float = 1.0  #: the chance that each TPDO is delayed
    duration: float = 0.010  #: [s] how long TPDOs are delayed


@dataclass(frozen=True)
class DuplicateTpdo:
    """Each TPDO sent during ``duration`` [s] goes out twice, with ``probability``."""

    probability: float = 1.0  #: the chance that each TPDO is sent twice
    duration: float = 0.1  #: [s] how long TPDOs are duplicated


@dataclass(frozen=True)
class EncoderGlitch:
    """One sample (the TPDOs of one SYNC) carries the encoder ``counts`` off the true value."""

    counts: int = 2000  #: [counts] the glitch's offset from the true encoder value
    encoder: Encoder = "link"  #: which encoder glitches: link or motor


@dataclass(frozen=True)
class EncoderStuck:
    """The encoder's value in the TPDOs stays the one of the fault's first SYNC for ``duration`` [s]."""

    duration: float = 0.1  #: [s] how long the encoder value stays stuck
    encoder: Encoder = "link"  #: which encoder sticks: link or motor


@dataclass(frozen=True)
class DriveFault:
    """The drive faults as a real one would: EMCY (over-current 0x2310 or encoder 0x7305), Fault reaction, Fault."""

    code: Literal["over_current", "encoder"] = "over_current"  #: the EMCY: over_current (0x2310) or encoder (0x7305)


@dataclass(frozen=True)
class TorqueMismatch:
    """The drive reports a torque actual (0x6077) ``offset`` [N m] off what it applies, for ``duration`` [s]."""

    offset: float = 0.3  #: [N m] the reported torque actual's offset from the applied torque
    duration: float = 0.1  #: [s] how long the torque actual is off


@dataclass(frozen=True)
class Silence:
    """The drive sends nothing (TPDOs, heartbeat, EMCY, SDO) for ``duration`` [s]."""

    duration: float = 0.05  #: [s] how long the drive is silent


@dataclass(frozen=True)
class ForeignNode:
    """Another node's frames on the drive's and the controller's COB-IDs, for ``duration`` [s] at ``rate_hz``.

    frame: ``rpdo1`` (0x200 + node id: ``controlword``, target torque ``torque`` [N m]), ``sync`` (0x080, a
    second SYNC producer), ``nmt`` (``nmt_command`` to the drive, once) or ``sdo`` (an upload of 0x6041 from the
    drive, once).
    """

    frame: Literal["rpdo1", "sync", "nmt", "sdo"] = "rpdo1"  #: which frame the foreign node sends (see above)
    controlword: int = 0x0F  #: rpdo1: the controlword it carries
    torque: float = 1.0  #: [N m] rpdo1: the target torque it carries
    rate_hz: float = 1000.0  #: [Hz] rpdo1, sync: how often the frame is sent
    duration: float = 0.2  #: [s] rpdo1, sync: how long the frames are sent
    nmt_command: int = 0x80  #: nmt: the NMT command sent to the drive (0x80: enter pre-operational)


@dataclass(frozen=True)
class SignalFault:
    """A signal to one of the bench's processes; after SIGSTOP, SIGCONT ``resume_after`` [s] later (None: never,
    the supervisor then ends the frozen process with SIGKILL when the row ends)."""

    #: the process that receives the signal (bus: the embedded loopback hub of ``flexrt hil``)
    process: Literal["controller", "emulator", "bus"] = "controller"
    signal: Literal["SIGKILL", "SIGSTOP"] = "SIGKILL"  #: the signal sent
    resume_after: float | None = 0.2  #: [s] SIGSTOP: SIGCONT this long after; null: never


KINDS = ("stall", "drop_tpdo", "delay_tpdo", "duplicate_tpdo", "encoder_glitch", "encoder_stuck", "drive_fault",
         "torque_mismatch", "silence", "foreign_node", "signal")
DRIVE_KINDS = KINDS[:9]  # played inside the emulator process


@dataclass(frozen=True)
class Fault:
    """One fault at control time ``at`` [s]: exactly one of the kind fields is set (its parameters)."""

    at: float = 1.0  #: [s] control time of the fault, from the drive's brake release
    stall: Stall | None = None  #: the emulator process frozen (:class:`Stall`)
    drop_tpdo: DropTpdo | None = None  #: TPDOs lost (:class:`DropTpdo`)
    delay_tpdo: DelayTpdo | None = None  #: TPDOs late (:class:`DelayTpdo`)
    duplicate_tpdo: DuplicateTpdo | None = None  #: TPDOs sent twice (:class:`DuplicateTpdo`)
    encoder_glitch: EncoderGlitch | None = None  #: one sample's encoder value off (:class:`EncoderGlitch`)
    encoder_stuck: EncoderStuck | None = None  #: an encoder value stuck (:class:`EncoderStuck`)
    drive_fault: DriveFault | None = None  #: the drive goes to Fault (:class:`DriveFault`)
    torque_mismatch: TorqueMismatch | None = None  #: the torque actual off what is applied (:class:`TorqueMismatch`)
    silence: Silence | None = None  #: the drive sends nothing (:class:`Silence`)
    foreign_node: ForeignNode | None = None  #: another node's frames on the bus (:class:`ForeignNode`)
    signal: SignalFault | None = None  #: a signal to one of the bench's processes (:class:`SignalFault`)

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

    name: str = "row"  #: the row's name in the fault table and its run folder
    duration: float = 2.5  #: [s] of control in the row's bench
    faults: tuple[Fault, ...] = ()  #: the faults played in the row (with ``faults.schedule``'s)


@dataclass(frozen=True)
class FaultsConfig:
    """The faults played in every bench of the config, and ``flexrt faults``' rows."""

    #: faults played in every bench of this config (``flexrt hil`` and ``flexrt faults``)
    schedule: tuple[Fault, ...] = ()
    #: ``flexrt faults``: one short bench per row (empty: the standard campaign)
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
