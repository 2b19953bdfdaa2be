"""The run configuration's sections: frozen dataclasses, one per YAML section, with their defaults.

SI units throughout; a field's name says the unit where it is not SI (``rated_torque_mNm``). Range checks are in
:mod:`flexrt.config.checks`, loading in :mod:`flexrt.config.loader`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Literal, get_args

from flexrt.config.faults import FaultsConfig
from flexrt.config.identify import IdentifyConfig
from flexrt.config.jitter import JitterConfig
from flexrt.config.margins import MarginsConfig
from flexrt.config.objects import ObjectRef, SdoWrite
from flexrt.config.trueplant import ModeConfig
from flexrt.config.tune import TuneConfig


@dataclass(frozen=True)
class PlantConfig:
    """Nominal model (what observer and controllers know) and the true plant's deviation from it."""

    I: float = 1.35e-4
    J: float = 2.16e-3
    K: float = 7.47
    M: float = 0.2
    L: float = 0.02
    g: float = 9.8
    a1: float = 0.0163
    a2: float = 0.00811
    c1: float = 15.0
    c2: float = 15.0
    c3: float = 1.5
    # true plant = nominal * (1 + perturbation) for I, J, K, MgL
    perturbation: dict[str, float] = field(default_factory=lambda: {"I": 0.15, "J": -0.15, "K": -0.15, "MgL": 0.15})
    substeps: int = 10  # RK4 steps per control period
    initial_state: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0)
    # what the true arm and drive do beyond the model (flexrt.config.trueplant; the controllers never see it)
    torque_gain: float = 1.0  # the plant receives torque_gain x the commanded torque (kt error)
    delay_periods: float | None = None  # true transport delay [periods, fractional]; null: sensing.delay_periods
    drive_train: ModeConfig | None = None  # a motor-side mode between the rotor and the joint's spring
    link_mode: ModeConfig | None = None  # a second link-side mode beyond the link encoder
    encoder_noise: float = 0.0  # [counts] std of normal noise on each encoder reading, before quantisation
    noise_seed: int = 0


@dataclass(frozen=True)
class ReferenceConfig:
    kind: Literal["sine", "smooth_step"] = "sine"
    amplitude: float = 2.0 * math.pi  # sine [rad]
    omega: float = 1.0  # sine [rad/s]
    offset: float = 0.0  # sine [rad]
    start: float = 0.0  # smooth_step [rad]
    end: float = 1.0  # smooth_step [rad]
    t0: float = 0.5  # smooth_step start time [s]
    rise_time: float = 1.0  # smooth_step duration [s]
    # [s] control starts from the measured link angle y0: x1d(t) + (y0 - x1d(0)) (1 - b(t / ramp_in)), b a C4 smooth
    # step (no-op when y0 = x1d(0)); null: the reference as given (a jump to x1d(0) if the arm is elsewhere)
    ramp_in: float | None = 2.0


@dataclass(frozen=True)
class DisturbanceConfig:
    kind: Literal["zero", "sine", "step"] = "sine"
    amplitude: float = 0.1  # [N m]
    omega: float = 1.0  # sine [rad/s]
    time: float = 1.0  # step time [s]


PdoLayout = Literal["standard", "compact", "compact_stamped", "compact_dual"]  # flexrt.master.pdomap
PDO_LAYOUTS: tuple[str, ...] = get_args(PdoLayout)
MOTOR_LAYOUTS: tuple[str, ...] = ("compact_dual", "standard")  # the layouts that sample the motor encoder 0x6064


@dataclass(frozen=True)
class DriveConfig:
    """What the master expects of the servo drive and writes to it at bring-up (a real drive or the emulator)."""

    node_id: int = 1
    link_counts_per_rev: int = 2**17
    motor_counts_per_rev: int = 2**17
    rated_torque_mNm: int = 1000  # 0x6076
    max_torque_permille: int = 1000  # 0x6072
    heartbeat_ms: int = 100  # 0x1017 of the drive; the master's own heartbeat period too
    heartbeat_timeout_ms: int = 300  # 0x1016: the drive's watch on the master's heartbeat
    torque_slope_permille_s: int = 10000  # 0x6087: quick-stop ramp to zero [per-mille/s]
    vendor_id: int = 0x00000F1E  # 0x1018:01, checked at bring-up (a drive's EDS: [DeviceInfo] VendorNumber)
    product_code: int = 0x00402001  # 0x1018:02 (EDS: ProductNumber)
    # cyclic TPDOs the master maps (flexrt.master.pdomap)
    pdo_layout: PdoLayout = "compact"
    # What differs between drives (a profile in config/drives/ sets these; docs/design.md, "Drive profiles"):
    profile: str | None = None  # a drive profile (YAML mapping of these keys): its values are this section's defaults
    eds: str | None = None  # the drive's EDS/DCF; None: the emulated drive's own (emulator/flexrt_drive.eds)
    link_position: ObjectRef = ObjectRef(0x60E4, 1)  # the object carrying the link encoder [counts], INTEGER32
    link_resolution: ObjectRef | None = ObjectRef(0x60E6, 1)  # its counts per revolution; None: not readable
    motor_resolution: ObjectRef | None = ObjectRef(0x608F, 1)  # motor counts (sub 1) per revolutions (sub 2)
    # torque scale: 0x6071/0x6077 are per-mille of the rated torque 0x6076 ("rated_torque"), or of a rated current
    # ("rated_current": the object `rated_current` [mA] times `torque_constant` [N m/A] must be rated_torque_mNm)
    torque_scale: Literal["rated_torque", "rated_current"] = "rated_torque"
    rated_current: ObjectRef = ObjectRef(0x6075, 0)  # [mA] (0x6075 motor rated current; Nanotec: 0x203B:1)
    torque_constant: float | None = None  # [N m/A], with torque_scale: rated_current
    # with torque_scale: rated_current, the drive's peak current object [mA] where its power stage caps the torque by
    # it (Nanotec: 0x2031 max motor current, 1000 mA in its file); bring-up checks that it allows
    # max_torque_permille (peak current / rated current >= max_torque_permille / 1000). None: no such cap
    peak_current: ObjectRef | None = None
    quick_stop_option: int = 2  # 0x605A: 2 = quick stop ramp (0x6087 in torque mode), then switch on disabled
    abort_connection_option: int = 3  # 0x6007: 3 = quick stop on a communication loss
    fault_reset: bool = False  # bring-up resets a drive found in Fault (0x603F / 0x1003 reported either way)
    # [s] after enable the command is scaled from 0 to 1 over this time (the observer fed the scaled torque); 0: off
    # (the simulation configs: the reference figures are without it; the drive profiles turn it on)
    torque_ramp: float = 0.0
    sdo: tuple[SdoWrite, ...] = ()  # extra writes in pre-operational, after the PDOs, in this order


@dataclass(frozen=True)
class EmulatorConfig:
    """The emulated drive only (a real drive has its own firmware for these): plant clock and watchdogs."""

    clock: Literal["wall", "sync"] = "wall"  # wall: the plant follows time; sync: whole periods of the SYNC grid
    sync_timeout_periods: int = 20  # no SYNC / no RPDO for this many periods while enabled: EMCY 0x8250
    # a SYNC whose answer would go out later than this fraction of a period after its slot on the master's SYNC
    # grid is not answered (counted): a real drive samples at SYNC in hard real time, never answers a backlog
    reply_deadline_fraction: float = 0.5
    # an extra delay from SYNC reception to the encoder latch (a drive's own sampling jitter); none: at reception
    latch_delay: JitterConfig = field(default_factory=JitterConfig)


@dataclass(frozen=True)
class SensingConfig:
    """Digital timing and quantisation of the offline simulation (defaults: what the drive does)."""

    delay_periods: int = 1  # torque computed from sample k acts from t_{k+1} (1) or t_k (0)
    quantise_link: bool = True
    quantise_torque: bool = True
    # the sample's real instant, used by the observer (docs/design.md "Time-stamped samples"): none (k T assumed),
    # sync_send (the master's clock as the SYNC leaves), sync_echo (the bus stamp of the SYNC's own echo), drive (the
    # drive's own 0x1013 stamp of its latch, in TPDO2 of drive.pdo_layout compact_stamped); offline,
    # any of the stamps gives the step the true offset plus a normal stamp error of std stamp_error_us
    timestamps: Literal["none", "sync_send", "sync_echo", "drive"] = "none"
    stamp_error_us: float = 0.0
    # offline only: the sampling instants' offsets from the k T grid that the simulation plays (the bench's jitter)
    latch_jitter: JitterConfig = field(default_factory=JitterConfig)


@dataclass(frozen=True)
class ObserverDesignConfig:
    """Pole placement of the matched-channel ILO (eq. 7) for the configured sample period."""

    channel: int = 4  # learning channel (state index 1..4 carrying the lumped disturbance)
    pattern: Literal["coincident", "butterworth", "explicit"] = "butterworth"
    radius: float = 400.0  # [rad/s] (coincident: all poles at s = -radius)
    poles: tuple[complex, ...] = ()  # explicit continuous-time poles [rad/s], 5 of them (6 with two encoders)


@dataclass(frozen=True)
class ObserverGainsConfig:
    """Raw ILO gains as in eq. 7: L (4), mu1 (4 diagonal or 4x4), mu2 (4)."""

    L: tuple[float, ...] = ()
    mu1: tuple[Any, ...] = ()
    mu2: tuple[float, ...] = ()


@dataclass(frozen=True)
class ObserverConfig:
    friction_in_model: bool = True
    delay_aware: bool = True  # fed the torque actually acting (u_{k-1} with a one-period delay)
    design: ObserverDesignConfig | None = None
    gains: ObserverGainsConfig | None = None
    # the angles the observer corrects on: [link] (the paper's y = q1) or [link, motor] (both encoders, 0x6064 too:
    # 6 design poles, learning on the link side and the matched channel; docs/design.md "Two encoders")
    measure: tuple[Literal["link", "motor"], ...] = ("link",)


@dataclass(frozen=True)
class FilterConfig:
    wn: float = 800.0  # command filter natural frequency [rad/s]
    zeta: float = 0.9
    initialise: bool = True  # b_i,1c(0) = b_i(0), sequentially


@dataclass(frozen=True)
class ControllerConfig:
    kind: Literal["cfb_paper", "cfb_delta", "smc_backstepping"]
    k: tuple[float, ...] = (53.1, 42.4, 51.7, 67.7)
    kappa: float = 0.01  # cfb_delta: replaces a23 in eq. 26
    filter: FilterConfig = field(default_factory=FilterConfig)
    predictor: bool = False  # cfb_delta: control law on the observer's prediction for t_{k+1}
    torque_lowpass: float | None = None  # first-order low-pass on the torque [rad/s]; None = off
    eta: float | None = None  # smc: switching gain [N m]; None = 1.2 max|tau_d| + 0.05
    boundary_layer: float | None = None  # smc: saturation width on s; None = sign
    true_states: bool = False  # offline diagnostic: the law gets the true states and disturbances
    require_margins: bool = False  # flexrt check fails this controller if it misses a margin of `margins:`
    observer: ObserverConfig = field(default_factory=ObserverConfig)


@dataclass(frozen=True)
class DivergenceConfig:
    max_angle: float = 100.0  # |q1|, |q2| beyond this [rad] = diverged
    max_rate: float = 1.0e4  # |dq1|, |dq2| [rad/s]
    max_torque: float = 1.0e6  # |control law output| before the torque limit [N m]


@dataclass(frozen=True)
class BusConfig:
    """Passed to python-can as-is, except interface ``auto`` (vcan0 if up, else an embedded loopback server)."""

    interface: str = "auto"
    channel: str | None = None
    options: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class HilConfig:
    """The bench on one machine (``flexrt hil``), and the length of a run on the bus (``flexrt run`` too)."""

    #: which entry of ``controllers`` runs on the bus (null: the first)
    controller: str | None = None
    #: [s] of control after bring-up (``flexrt run`` and ``flexrt hil``; ``--duration`` overrides it)
    duration: float = 20.0
    #: [s] between live status lines of ``flexrt run`` / ``flexrt hil`` (0: none)
    status_period: float = 1.0
    #: wall period = time_scale x period (``emulator.clock: sync`` only: a slow-motion bench)
    time_scale: float = 1.0


@dataclass(frozen=True)
class SupervisionConfig:
    """What the master watches on the bus, on a real drive and on the emulator alike (``flexrt run``, ``flexrt hil``,
    ``flexrt probe``): the sample deadline, the watchdogs and safe stops, the recovery after a gap, the innovation
    gate and the bring-up timeouts."""

    #: the sample's TPDOs are awaited until this fraction of the period (RPDO1 then has the rest)
    deadline_fraction: float = 0.75
    #: [samples] consecutive missed samples before a safe stop
    max_missed: int = 20
    #: [rad] |y - x1d| beyond this: safe stop (null: off)
    max_following_error: float | None = 0.5
    #: [N m] the drive's torque actual (0x6077) off the command it follows by more than this ...
    torque_actual_band: float = 0.1
    #: [cycles] ... in this many control cycles in a row: safe stop (another node commanding the drive)
    torque_actual_cycles: int = 3
    #: [N m] after missed samples or skipped periods the command moves at most this per sample, while coasting and
    #: for ``recovery_samples`` samples after the first new measurement (docs/design.md "Recovery")
    recovery_step: float = 0.01
    #: [samples] how long after the first new measurement the command stays bounded by ``recovery_step``
    recovery_samples: int = 20
    #: [samples] shorter gaps are not bounded after (their kick is within the law's own steps)
    recovery_gap: int = 2
    #: [rad] a sample whose link angle is off the observer's prediction by more than innovation_gate +
    #: innovation_growth x n^2 (n: samples coasted before it) is not used: coasted, counted as missed
    innovation_gate: float = 0.02
    #: [rad] the gate's growth per coasted sample squared (see ``innovation_gate``)
    innovation_growth: float = 1e-4
    #: [s] a SYNC sent later than this after its deadline: its sample is not used
    max_sync_lateness: float = 0.0002
    #: [samples] the same link count this many samples in a row while the observer has the arm moving ...
    frozen_samples: int = 5
    #: [rad/s] ... faster than this: a frozen encoder, safe stop
    frozen_speed: float = 0.5
    #: [rad] soft limits (low, high) on the link angle: leaving them is a safe stop (null: none)
    position_limits: tuple[float, float] | None = None
    #: [s] the answer to one SDO request (bring-up, probe, release)
    sdo_timeout: float = 0.5
    #: [s] the drive's boot-up message after NMT reset communication
    bootup_timeout: float = 3.0


@dataclass(frozen=True)
class RealtimeConfig:
    """Real-time scheduling, CPU placement and PM QoS of the controller (``flexrt run``, ``flexrt hil``) and of the
    bench's other processes (``flexrt hil``). The controller runs at SCHED_FIFO 80; a priority of 0 is the normal
    scheduler. Nothing here applies unless ``enabled`` is true."""

    #: SCHED_FIFO, CPU pinning and PM QoS when permitted (false: the normal scheduler, nothing pinned)
    enabled: bool = True
    #: pin the control loop to this CPU (null: any)
    cpu: int | None = None
    #: pin the embedded python-can-remote server to this CPU (``flexrt hil``, loopback bus only; null: any)
    bus_cpu: int | None = None
    #: SCHED_FIFO priority of the embedded bus server (0: normal scheduler)
    bus_priority: int = 70
    #: pin the emulated drive process to this CPU (``flexrt hil``; null: any)
    emulator_cpu: int | None = None
    #: SCHED_FIFO priority of the emulated drive process (0: normal scheduler)
    emulator_priority: int = 60
    #: [us] a system-wide PM QoS request held by the controller while it runs (/dev/cpu_dma_latency, as cyclictest
    #: does); 0 keeps every idle CPU polling rather than halting; null: no request
    cpu_latency_us: int | None = None
    #: only these CPUs idle by polling during the bench (``flexrt hil``; real speed only: not with time_scale > 1)
    poll_cpus: tuple[int, ...] = ()


@dataclass(frozen=True)
class MetricsConfig:
    window: tuple[float, float] = (2.0, 10.0)  # metrics over t in [start, end] [s]


@dataclass(frozen=True)
class RunConfig:
    name: str = "run"
    rate_hz: float = 1000.0
    duration: float = 10.0  # offline simulation length [s]
    plant: PlantConfig = field(default_factory=PlantConfig)
    reference: ReferenceConfig = field(default_factory=ReferenceConfig)
    disturbance: DisturbanceConfig = field(default_factory=DisturbanceConfig)
    drive: DriveConfig = field(default_factory=DriveConfig)
    emulator: EmulatorConfig = field(default_factory=EmulatorConfig)
    sensing: SensingConfig = field(default_factory=SensingConfig)
    controllers: dict[str, ControllerConfig] = field(default_factory=dict)
    divergence: DivergenceConfig = field(default_factory=DivergenceConfig)
    metrics: MetricsConfig = field(default_factory=MetricsConfig)
    bus: BusConfig = field(default_factory=BusConfig)
    hil: HilConfig = field(default_factory=HilConfig)
    supervision: SupervisionConfig = field(default_factory=SupervisionConfig)
    realtime: RealtimeConfig = field(default_factory=RealtimeConfig)
    faults: FaultsConfig = field(default_factory=FaultsConfig)  # flexrt.config.faults
    identify: IdentifyConfig = field(default_factory=IdentifyConfig)  # flexrt.config.identify
    tune: TuneConfig = field(default_factory=TuneConfig)  # flexrt tune's search (flexrt.config.tune)
    margins: MarginsConfig = field(default_factory=MarginsConfig)  # robustness asked of designs (config.margins)

    @property
    def period(self) -> float:
        return 1.0 / self.rate_hz

    def wall_ms(self, ms: int) -> int:
        """A heartbeat time [ms] (``drive.heartbeat_ms``, ``heartbeat_timeout_ms``) as written to the drive and
        watched on the wall clock: scaled by ``hil.time_scale``, so that a slow-motion bench keeps the same
        heartbeats per period (at most 65535, the objects' u16)."""
        return min(65535, round(ms * self.hil.time_scale))

    def hil_controller(self) -> str:
        return self.hil.controller or next(iter(self.controllers))
