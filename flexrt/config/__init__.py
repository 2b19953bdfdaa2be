"""Typed, frozen run configuration, loaded from YAML and validated once.

Every section is a frozen dataclass (:mod:`flexrt.config.sections`, the root, and the families it gathers).
:func:`load_config` turns a YAML mapping into them (:mod:`flexrt.config.loader`), rejecting unknown keys, wrong types
and out-of-range values (:mod:`flexrt.config.checks`) with a :class:`~flexrt.errors.ConfigError` whose message starts
with the dotted key path, e.g. ``plant.stifness: unknown key``.
"""

from flexrt.config.checks import validate
from flexrt.config.loader import from_mapping, load_config, to_mapping
from flexrt.config.sections import (
    BusConfig,
    ControllerConfig,
    DisturbanceConfig,
    DivergenceConfig,
    DriveConfig,
    EmulatorConfig,
    FilterConfig,
    HilConfig,
    JitterConfig,
    MetricsConfig,
    ObjectRef,
    ObserverConfig,
    ObserverDesignConfig,
    ObserverGainsConfig,
    PlantConfig,
    RealtimeConfig,
    ReferenceConfig,
    RunConfig,
    SdoWrite,
    SensingConfig,
    SupervisionConfig,
)

__all__ = [
    "BusConfig",
    "ControllerConfig",
    "DisturbanceConfig",
    "DivergenceConfig",
    "DriveConfig",
    "EmulatorConfig",
    "FilterConfig",
    "HilConfig",
    "JitterConfig",
    "MetricsConfig",
    "ObserverConfig",
    "ObserverDesignConfig",
    "ObjectRef",
    "ObserverGainsConfig",
    "PlantConfig",
    "RealtimeConfig",
    "ReferenceConfig",
    "RunConfig",
    "SdoWrite",
    "SensingConfig",
    "SupervisionConfig",
    "from_mapping",
    "load_config",
    "to_mapping",
    "validate",
]
