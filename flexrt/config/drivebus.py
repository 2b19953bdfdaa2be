"""The drive and the bus: what the master expects of the servo drive and writes to it (``drive:``), the emulated
drive's own settings (``emulator:``) and the CAN bus (``bus:``).

A drive profile (``config/drives/``) gives the ``drive:`` section's defaults; the PDO layouts are
:mod:`flexrt.master.pdomap`'s.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal, get_args

from flexrt.config.jitter import JitterConfig
from flexrt.config.objects import ObjectRef, SdoWrite

PdoLayout = Literal["standard", "compact", "compact_stamped", "compact_dual"]  # flexrt.master.pdomap
PDO_LAYOUTS: tuple[str, ...] = get_args(PdoLayout)
MOTOR_LAYOUTS: tuple[str, ...] = ("compact_dual", "standard")  # the layouts that sample the motor encoder 0x6064


@dataclass(frozen=True)
class DriveConfig:
    """What the master expects of the servo drive and writes to it at bring-up (a real drive or the emulator).

    What differs between drives (identity, objects, torque scale, options) a profile in ``config/drives/`` sets
    (docs/design.md, "Drive profiles").
    """

    node_id: int = 1  #: the drive's CANopen node id
    link_counts_per_rev: int = 2**17  #: [counts] the link encoder's counts per revolution
    motor_counts_per_rev: int = 2**17  #: [counts] the motor encoder's counts per revolution
    #: [mN m] the rated torque (0x6076): the unit of the torque objects 0x6071 and 0x6077 (per-mille of it)
    rated_torque_mNm: int = 1000
    #: [per-mille] the torque limit (0x6072) written to the drive, and flexrt's own clamp of the command
    max_torque_permille: int = 1000
    heartbeat_ms: int = 100  #: [ms] the drive's heartbeat period (0x1017); the master's own heartbeat period too
    heartbeat_timeout_ms: int = 300  #: [ms] the drive's watch on the master's heartbeat (0x1016)
    torque_slope_permille_s: int = 10000  #: [per-mille/s] the quick stop's ramp of the torque to zero (0x6087)
    vendor_id: int = 0x00000F1E  #: 0x1018:01, checked at bring-up (a drive's EDS: [DeviceInfo] VendorNumber)
    product_code: int = 0x00402001  #: 0x1018:02, checked at bring-up (EDS: ProductNumber)
    #: the cyclic PDOs the master maps: which objects each sample carries (:mod:`flexrt.master.pdomap`)
    pdo_layout: PdoLayout = "compact"
    #: a drive profile (a YAML mapping of this section's keys): its values are this section's defaults, the keys
    #: given here win (a path relative to the config's folder)
    profile: str | None = None
    #: your drive's EDS/DCF file (a path relative to the config's folder; offline commands never read it); null:
    #: bring-up learns the dictionary over SDO, and the emulator plays its own (emulator/flexrt_drive.eds) with the
    #: objects this section names
    eds: str | None = None
    #: the object carrying the link encoder [counts], INTEGER32
    link_position: ObjectRef = ObjectRef(0x60E4, 1)
    #: the object with the link encoder's counts per revolution; null: not readable (``link_counts_per_rev`` is
    #: taken as configured)
    link_resolution: ObjectRef | None = ObjectRef(0x60E6, 1)
    #: the object with the motor's counts (sub 1) per revolutions (sub 2); null: not readable
    #: (``motor_counts_per_rev`` is taken as configured)
    motor_resolution: ObjectRef | None = ObjectRef(0x608F, 1)
    #: torque scale: 0x6071/0x6077 are per-mille of the rated torque 0x6076 ("rated_torque"), or of a rated current
    #: ("rated_current": the object ``rated_current`` [mA] times ``torque_constant`` [N m/A] must be rated_torque_mNm)
    torque_scale: Literal["rated_torque", "rated_current"] = "rated_torque"
    #: the object with the rated current [mA], with torque_scale: rated_current (0x6075 motor rated current;
    #: Nanotec: 0x203B:1)
    rated_current: ObjectRef = ObjectRef(0x6075, 0)
    torque_constant: float | None = None  #: [N m/A] the motor's torque constant, with torque_scale: rated_current
    #: with torque_scale: rated_current, the drive's peak current object [mA] where its power stage caps the torque by
    #: it (Nanotec: 0x2031 max motor current, 1000 mA in its file); bring-up checks that it allows
    #: max_torque_permille (peak current / rated current >= max_torque_permille / 1000). null: no such cap
    peak_current: ObjectRef | None = None
    quick_stop_option: int = 2  #: 0x605A: 2 = quick stop ramp (0x6087 in torque mode), then switch on disabled
    abort_connection_option: int = 3  #: 0x6007: 3 = quick stop on a communication loss
    fault_reset: bool = False  #: bring-up resets a drive found in Fault (0x603F / 0x1003 reported either way)
    #: [s] after enable the command is scaled from 0 to 1 over this time (the observer fed the scaled torque); 0: off
    #: (the simulation configs: the reference figures are without it; the drive profiles turn it on)
    torque_ramp: float = 0.0
    sdo: tuple[SdoWrite, ...] = ()  #: extra SDO writes in pre-operational, after the PDOs, in this order


@dataclass(frozen=True)
class EmulatorConfig:
    """The emulated drive only (a real drive has its own firmware for these): plant clock and watchdogs."""

    clock: Literal["wall", "sync"] = "wall"  #: wall: the plant follows time; sync: whole periods of the SYNC grid
    #: [periods] no SYNC / no RPDO for this many periods while enabled: EMCY 0x8250, quick stop
    sync_timeout_periods: int = 20
    #: a SYNC whose answer would go out later than this fraction of a period after its slot on the master's SYNC
    #: grid is not answered (counted): a real drive samples at SYNC in hard real time, never answers a backlog
    reply_deadline_fraction: float = 0.5
    #: an extra delay from SYNC reception to the encoder latch (a drive's own sampling jitter); none: at reception
    latch_delay: JitterConfig = field(default_factory=JitterConfig)


@dataclass(frozen=True)
class BusConfig:
    """Passed to python-can as-is, except interface ``auto`` (vcan0 if up, else an embedded loopback server)."""

    #: the python-can interface (socketcan, virtual, remote, ...); auto: vcan0 if it is up, else an embedded
    #: python-can-remote loopback server
    interface: str = "auto"
    channel: str | None = None  #: the python-can channel (can0, vcan0, ...); null: the interface's default
    options: dict[str, Any] = field(default_factory=dict)  #: further keyword arguments to python-can's Bus
