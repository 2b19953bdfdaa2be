"""The run configuration: :class:`RunConfig`, the root of every YAML section, with the sections it holds.

The sections are frozen dataclasses with their defaults, grouped by family: the simulated arm
(:mod:`flexrt.config.arm`), the drive and the bus (:mod:`flexrt.config.drivebus`), the controllers
(:mod:`flexrt.config.controllers`), the run itself (:mod:`flexrt.config.operation`), and the faults, identify,
tune and margins sections beside their own checks. Every section class is importable from here too.

SI units throughout; a field's name says the unit where it is not SI (``rated_torque_mNm``). Range checks are in
:mod:`flexrt.config.checks`, loading in :mod:`flexrt.config.loader`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from flexrt.config.arm import DisturbanceConfig, PlantConfig, ReferenceConfig, SensingConfig
from flexrt.config.controllers import (
    ControllerConfig,
    FilterConfig,
    ObserverConfig,
    ObserverDesignConfig,
    ObserverGainsConfig,
)
from flexrt.config.drivebus import MOTOR_LAYOUTS, PDO_LAYOUTS, BusConfig, DriveConfig, EmulatorConfig, PdoLayout
from flexrt.config.faults import FaultsConfig
from flexrt.config.identify import IdentifyConfig
from flexrt.config.jitter import JitterConfig
from flexrt.config.margins import MarginsConfig
from flexrt.config.objects import ObjectRef, SdoWrite
from flexrt.config.operation import (
    DivergenceConfig,
    HilConfig,
    MetricsConfig,
    RealtimeConfig,
    SupervisionConfig,
)
from flexrt.config.trueplant import ModeConfig
from flexrt.config.tune import TuneConfig

__all__ = [
    "MOTOR_LAYOUTS", "PDO_LAYOUTS", "BusConfig", "ControllerConfig", "DisturbanceConfig", "DivergenceConfig",
    "DriveConfig", "EmulatorConfig", "FaultsConfig", "FilterConfig", "HilConfig", "IdentifyConfig", "JitterConfig",
    "MarginsConfig", "MetricsConfig", "ModeConfig", "ObjectRef", "ObserverConfig", "ObserverDesignConfig",
    "ObserverGainsConfig", "PdoLayout", "PlantConfig", "RealtimeConfig", "ReferenceConfig", "RunConfig",
    "SdoWrite", "SensingConfig", "SupervisionConfig", "TuneConfig",
]


@dataclass(frozen=True)
class RunConfig:
    """The whole run configuration: one field per YAML section."""

    name: str = "run"  #: the run's name: it names the run folder (1-64 letters, digits, '.', '_' or '-')
    rate_hz: float = 1000.0  #: [Hz] the control rate: one SYNC, one sample and one torque per period
    duration: float = 10.0  #: [s] offline simulation length (``flexrt sim``, ``flexrt check``)
    plant: PlantConfig = field(default_factory=PlantConfig)  #: the arm: nominal model and true plant
    reference: ReferenceConfig = field(default_factory=ReferenceConfig)  #: the link angle to track
    disturbance: DisturbanceConfig = field(default_factory=DisturbanceConfig)  #: the torque disturbance
    drive: DriveConfig = field(default_factory=DriveConfig)  #: the servo drive, real or emulated
    emulator: EmulatorConfig = field(default_factory=EmulatorConfig)  #: the emulated drive's own settings
    sensing: SensingConfig = field(default_factory=SensingConfig)  #: the offline simulation's timing and quantisation
    #: the controllers by name: each simulated side by side offline; ``hil.controller`` runs on the bus
    controllers: dict[str, ControllerConfig] = field(default_factory=dict)
    divergence: DivergenceConfig = field(default_factory=DivergenceConfig)  #: when an offline run has diverged
    metrics: MetricsConfig = field(default_factory=MetricsConfig)  #: the metrics' time window
    bus: BusConfig = field(default_factory=BusConfig)  #: the CAN bus
    hil: HilConfig = field(default_factory=HilConfig)  #: the run on the bus: controller, duration, status, time scale
    #: what the master watches on the bus: deadlines, watchdogs, limits, recovery, bring-up timeouts
    supervision: SupervisionConfig = field(default_factory=SupervisionConfig)
    realtime: RealtimeConfig = field(default_factory=RealtimeConfig)  #: real-time scheduling, CPUs and PM QoS
    faults: FaultsConfig = field(default_factory=FaultsConfig)  #: injected faults (:mod:`flexrt.config.faults`)
    identify: IdentifyConfig = field(default_factory=IdentifyConfig)  #: ``flexrt identify``'s excitation
    tune: TuneConfig = field(default_factory=TuneConfig)  #: ``flexrt tune``'s search (:mod:`flexrt.config.tune`)
    margins: MarginsConfig = field(default_factory=MarginsConfig)  #: the robustness asked of designs (R1-R5)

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
