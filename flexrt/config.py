"""Typed, frozen run configuration, loaded from YAML and validated once.

Every section is a frozen dataclass. :func:`load_config` turns a YAML mapping into them, rejecting unknown keys,
wrong types and out-of-range values with a :class:`~flexrt.errors.ConfigError` whose message starts with the
dotted key path, e.g. ``plant.stifness: unknown key``. Floats accept ints and numeric strings such as ``1e-3``
(which PyYAML reads as a string). SI units throughout; names say the unit where it is not SI.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import yaml

from flexrt.errors import ConfigError

# ---------------------------------------------------------------------------------------------- sections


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


@dataclass(frozen=True)
class DisturbanceConfig:
    kind: Literal["zero", "sine", "step"] = "sine"
    amplitude: float = 0.1  # [N m]
    omega: float = 1.0  # sine [rad/s]
    time: float = 1.0  # step time [s]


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
    vendor_id: int = 0x00000F1E
    product_code: int = 0x00402001
    pdo_layout: Literal["standard", "compact"] = "compact"  # cyclic TPDOs the master maps (flexrt.master.pdomap)


@dataclass(frozen=True)
class EmulatorConfig:
    """The emulated drive only (a real drive has its own firmware for these): plant clock and watchdogs."""

    clock: Literal["wall", "sync"] = "wall"  # wall: the plant follows time; sync: whole periods of the SYNC grid
    sync_timeout_periods: int = 20  # no SYNC / no RPDO for this many periods while enabled: EMCY 0x8250


@dataclass(frozen=True)
class SensingConfig:
    """Digital timing and quantisation of the offline simulation (defaults: what the drive does)."""

    delay_periods: int = 1  # torque computed from sample k acts from t_{k+1} (1) or t_k (0)
    quantise_link: bool = True
    quantise_torque: bool = True


@dataclass(frozen=True)
class ObserverDesignConfig:
    """Pole placement of the matched-channel ILO (eq. 7) for the configured sample period."""

    channel: int = 4  # learning channel (state index 1..4 carrying the lumped disturbance)
    pattern: Literal["coincident", "butterworth", "explicit"] = "butterworth"
    radius: float = 400.0  # [rad/s] (coincident: all poles at s = -radius)
    poles: tuple[complex, ...] = ()  # explicit continuous-time poles [rad/s], 5 of them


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
    controller: str | None = None  # which entry of `controllers` runs on the bus (default: the first)
    duration: float = 20.0  # [s] of control after bring-up
    deadline_fraction: float = 0.75  # TPDOs awaited until this fraction of the period (RPDO1 then has the rest)
    max_missed: int = 20  # consecutive missed samples before a safe stop
    max_following_error: float | None = 0.5  # [rad] |y - x1d| beyond this: safe stop (None: off)
    realtime: bool = True  # SCHED_FIFO when permitted
    time_scale: float = 1.0  # wall period = time_scale * period (sync clock only: a slow-motion bench)
    cpu: int | None = None  # pin the control loop to this CPU
    # placement of the bench's other processes (flexrt hil): CPU to pin to (None: any), SCHED_FIFO priority
    # (0: normal scheduler); the controller runs at SCHED_FIFO 80. Applied only when `realtime` is true.
    bus_cpu: int | None = None  # the embedded python-can-remote server (loopback bus only)
    bus_priority: int = 70
    emulator_cpu: int | None = None  # the emulated drive process
    emulator_priority: int = 60
    # PM QoS, applied only when `realtime` is true. cpu_latency_us: a system-wide request held by the controller
    # while it runs (/dev/cpu_dma_latency, as cyclictest does) [us]; 0 keeps every idle CPU polling rather than
    # halting; None: no request. poll_cpus (flexrt hil): only these CPUs idle by polling during the bench (real
    # speed only: not in slow motion, time_scale > 1).
    cpu_latency_us: int | None = None
    poll_cpus: tuple[int, ...] = ()
    sdo_timeout: float = 0.5  # [s]
    bootup_timeout: float = 3.0  # [s]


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

    @property
    def period(self) -> float:
        return 1.0 / self.rate_hz

    def hil_controller(self) -> str:
        return self.hil.controller or next(iter(self.controllers))


# ---------------------------------------------------------------------------------------------- loading


def _type_name(tp: Any) -> str:
    return getattr(tp, "__name__", str(tp)).replace("typing.", "")


def _coerce(value: Any, tp: Any, path: str) -> Any:
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if tp is Any:
        return value
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        errors = []
        for a in args:
            if a is type(None):
                continue
            try:
                return _coerce(value, a, path)
            except ConfigError as e:
                errors.append(str(e))
        raise ConfigError(errors[0] if len(errors) == 1 else f"{path}: expected one of "
                          + ", ".join(_type_name(a) for a in args if a is not type(None)) + f", got {value!r}")
    if origin is Literal:
        if value not in args:
            raise ConfigError(f"{path}: must be one of {', '.join(map(repr, args))}, got {value!r}")
        return value
    if dataclasses.is_dataclass(tp):
        return _build(tp, value, path)
    if origin is dict:
        if not isinstance(value, dict):
            raise ConfigError(f"{path}: expected a mapping, got {type(value).__name__}")
        _, vt = args
        return {str(k): _coerce(v, vt, f"{path}.{k}") for k, v in value.items()}
    if origin is tuple:
        if not isinstance(value, list | tuple):
            raise ConfigError(f"{path}: expected a list, got {type(value).__name__}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_coerce(v, args[0], f"{path}[{i}]") for i, v in enumerate(value))
        if len(value) != len(args):
            raise ConfigError(f"{path}: expected {len(args)} values, got {len(value)}")
        return tuple(_coerce(v, a, f"{path}[{i}]") for i, (v, a) in enumerate(zip(value, args, strict=True)))
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{path}: expected true or false, got {value!r}")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{path}: expected an integer, got {value!r}")
        return value
    if tp is float:
        if isinstance(value, bool):
            raise ConfigError(f"{path}: expected a number, got {value!r}")
        try:
            out = float(value)
        except (TypeError, ValueError):
            raise ConfigError(f"{path}: expected a number, got {value!r}") from None
        if not math.isfinite(out):
            raise ConfigError(f"{path}: must be finite, got {value!r}")
        return out
    if tp is complex:
        if isinstance(value, list | tuple) and len(value) == 2:
            return complex(_coerce(value[0], float, path), _coerce(value[1], float, path))
        if isinstance(value, str):
            try:
                return complex(value.replace(" ", "").replace("i", "j"))
            except ValueError:
                raise ConfigError(f"{path}: expected a complex number like -400 or '-323.6+235.1j'") from None
        return complex(_coerce(value, float, path))
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{path}: expected a string, got {value!r}")
        return value
    raise ConfigError(f"{path}: unsupported type {tp}")  # pragma: no cover - schema bug


def _build(cls: Any, data: Any, path: str) -> Any:
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError(f"{path or 'config'}: expected a mapping, got {type(data).__name__}")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    kwargs = {}
    for key, value in data.items():
        sub = f"{path}.{key}" if path else str(key)
        if key not in fields:
            near = [n for n in fields if _similar(str(key), n)]
            hint = f" (did you mean {near[0]!r}?)" if near else ""
            raise ConfigError(f"{sub}: unknown key{hint}")
        kwargs[key] = _coerce(value, hints[key], sub)
    missing = [
        n for n, f in fields.items()
        if n not in kwargs and f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING
    ]
    if missing:
        raise ConfigError(f"{path + '.' if path else ''}{missing[0]}: required key missing")
    return cls(**kwargs)


def _similar(a: str, b: str) -> bool:
    a, b = a.lower(), b.lower()
    if a == b:
        return True
    if abs(len(a) - len(b)) > 2:
        return False
    # Levenshtein distance <= 2
    prev = list(range(len(b) + 1))
    for i, ca in enumerate(a, 1):
        cur = [i]
        for j, cb in enumerate(b, 1):
            cur.append(min(prev[j] + 1, cur[j - 1] + 1, prev[j - 1] + (ca != cb)))
        prev = cur
    return prev[-1] <= 2


# ---------------------------------------------------------------------------------------------- checks


def _check(cond: bool, path: str, msg: str) -> None:
    if not cond:
        raise ConfigError(f"{path}: {msg}")


def validate(cfg: RunConfig) -> RunConfig:
    """Range and consistency checks that the types alone do not express."""
    _check(cfg.rate_hz > 0, "rate_hz", f"must be positive, got {cfg.rate_hz}")
    _check(cfg.rate_hz <= 20000, "rate_hz", f"must be at most 20000, got {cfg.rate_hz}")
    _check(cfg.duration > 0, "duration", f"must be positive, got {cfg.duration}")
    p = cfg.plant
    for name in ("I", "J", "K", "M", "L", "g"):
        _check(getattr(p, name) > 0, f"plant.{name}", f"must be positive, got {getattr(p, name)}")
    for name in ("a1", "a2", "c1", "c2", "c3"):
        _check(getattr(p, name) >= 0, f"plant.{name}", f"must be non-negative, got {getattr(p, name)}")
    for key, val in p.perturbation.items():
        _check(key in ("I", "J", "K", "MgL"), f"plant.perturbation.{key}", "unknown key (use I, J, K, MgL)")
        _check(-0.9 < val < 10.0, f"plant.perturbation.{key}", f"must be in (-0.9, 10), got {val}")
    _check(1 <= p.substeps <= 1000, "plant.substeps", f"must be in [1, 1000], got {p.substeps}")
    _check(len(p.initial_state) == 4, "plant.initial_state", "needs 4 values (q1, dq1, q2, dq2)")
    r = cfg.reference
    _check(r.omega >= 0, "reference.omega", f"must be non-negative, got {r.omega}")
    _check(r.rise_time > 0, "reference.rise_time", f"must be positive, got {r.rise_time}")
    _check(cfg.disturbance.omega >= 0, "disturbance.omega", f"must be non-negative, got {cfg.disturbance.omega}")
    d = cfg.drive
    _check(1 <= d.node_id <= 127, "drive.node_id", f"must be in [1, 127], got {d.node_id}")
    for name in ("link_counts_per_rev", "motor_counts_per_rev", "rated_torque_mNm", "heartbeat_ms",
                 "heartbeat_timeout_ms", "torque_slope_permille_s"):
        _check(getattr(d, name) > 0, f"drive.{name}", f"must be positive, got {getattr(d, name)}")
    _check(0 < d.max_torque_permille <= 32767, "drive.max_torque_permille", "must be in [1, 32767]")
    _check(d.heartbeat_ms <= 65535 and d.heartbeat_timeout_ms <= 65535, "drive.heartbeat_ms", "must fit in u16")
    _check(cfg.emulator.sync_timeout_periods > 0, "emulator.sync_timeout_periods",
           f"must be positive, got {cfg.emulator.sync_timeout_periods}")
    _check(cfg.sensing.delay_periods in (0, 1), "sensing.delay_periods", "must be 0 or 1")
    _check(len(cfg.controllers) > 0, "controllers", "at least one controller is needed")
    for name, c in cfg.controllers.items():
        _validate_controller(c, f"controllers.{name}")
    w0, w1 = cfg.metrics.window
    _check(0 <= w0 < w1, "metrics.window", f"needs 0 <= start < end, got [{w0}, {w1}]")
    h = cfg.hil
    _check(h.duration > 0, "hil.duration", f"must be positive, got {h.duration}")
    _check(0.05 <= h.deadline_fraction <= 0.95, "hil.deadline_fraction", "must be in [0.05, 0.95]")
    _check(h.max_missed >= 1, "hil.max_missed", f"must be at least 1, got {h.max_missed}")
    _check(h.max_following_error is None or h.max_following_error > 0, "hil.max_following_error",
           f"must be null or positive [rad], got {h.max_following_error}")
    _check(1.0 <= h.time_scale <= 1000.0, "hil.time_scale", f"must be in [1, 1000], got {h.time_scale}")
    _check(h.time_scale == 1.0 or cfg.emulator.clock == "sync", "hil.time_scale",
           "slowing the bench down needs emulator.clock: sync (the plant advances by whole SYNC periods)")
    for name in ("cpu", "bus_cpu", "emulator_cpu"):
        v = getattr(h, name)
        _check(v is None or v >= 0, f"hil.{name}", f"must be a CPU number >= 0 or null, got {v}")
    _check(h.cpu_latency_us is None or 0 <= h.cpu_latency_us <= 2_000_000_000, "hil.cpu_latency_us",
           f"must be null or a latency in [0, 2e9] us, got {h.cpu_latency_us}")
    _check(all(c >= 0 for c in h.poll_cpus), "hil.poll_cpus", f"CPU numbers are >= 0, got {list(h.poll_cpus)}")
    for name in ("bus_priority", "emulator_priority"):
        v = getattr(h, name)
        _check(0 <= v <= 79, f"hil.{name}", f"must be in [0, 79] (0: normal scheduler; the loop runs at 80), got {v}")
    _check(h.controller is None or h.controller in cfg.controllers, "hil.controller",
           f"names no controller (have: {', '.join(cfg.controllers)})")
    return cfg


def _validate_controller(c: ControllerConfig, path: str) -> None:
    _check(len(c.k) == 4, f"{path}.k", f"needs 4 gains, got {len(c.k)}")
    for i, k in enumerate(c.k):
        _check(0 < k < 1e5, f"{path}.k[{i}]", f"must be in (0, 1e5), got {k}")
    _check(c.filter.wn > 0, f"{path}.filter.wn", f"must be positive, got {c.filter.wn}")
    _check(c.filter.zeta > 0, f"{path}.filter.zeta", f"must be positive, got {c.filter.zeta}")
    _check(c.kappa >= 0, f"{path}.kappa", f"must be non-negative, got {c.kappa}")
    _check(c.torque_lowpass is None or c.torque_lowpass > 0, f"{path}.torque_lowpass", "must be positive or null")
    _check(c.eta is None or c.eta >= 0, f"{path}.eta", "must be non-negative or null")
    _check(c.boundary_layer is None or c.boundary_layer > 0, f"{path}.boundary_layer", "must be positive or null")
    if c.kind != "cfb_delta":
        _check(not c.predictor, f"{path}.predictor", "only cfb_delta has the one-step predictor")
    o = c.observer
    op = f"{path}.observer"
    _check((o.design is None) != (o.gains is None), op, "give exactly one of 'design' or 'gains'")
    if o.design is not None:
        d = o.design
        _check(d.channel in (2, 4), f"{op}.design.channel", f"must be 2 or 4, got {d.channel}")
        if d.pattern == "explicit":
            _check(len(d.poles) == 5, f"{op}.design.poles", f"needs 5 poles, got {len(d.poles)}")
            _check(all(p.real < 0 for p in d.poles), f"{op}.design.poles", "must all have negative real part")
        else:
            _check(d.radius > 0, f"{op}.design.radius", f"must be positive, got {d.radius}")
    if o.gains is not None:
        g = o.gains
        _check(len(g.L) == 4, f"{op}.gains.L", f"needs 4 values, got {len(g.L)}")
        _check(len(g.mu2) == 4, f"{op}.gains.mu2", f"needs 4 values, got {len(g.mu2)}")
        _check(len(g.mu1) == 4, f"{op}.gains.mu1", "needs 4 values (diagonal) or 4 rows of 4")
        for i, row in enumerate(g.mu1):
            ok = isinstance(row, int | float) or (isinstance(row, list) and len(row) == 4
                                                  and all(isinstance(v, int | float) for v in row))
            _check(ok and not isinstance(row, bool), f"{op}.gains.mu1[{i}]", "must be a number or a row of 4")


def from_mapping(data: Any, source: str = "config") -> RunConfig:
    return validate(_build(RunConfig, data, ""))


def load_config(path: str | Path) -> RunConfig:
    """Read and validate a YAML run configuration; raises ConfigError with the key path on any mistake."""
    p = Path(path)
    try:
        text = p.read_text()
    except OSError as e:
        raise ConfigError(f"{path}: cannot read ({e.strerror})") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        where = f" line {mark.line + 1}" if mark is not None else ""
        raise ConfigError(f"{path}:{where} invalid YAML ({getattr(e, 'problem', e)})") from None
    return from_mapping(data, str(path))


def to_mapping(cfg: Any) -> Any:
    """Plain-data form (for the resolved config written to a run folder)."""
    if dataclasses.is_dataclass(cfg):
        return {f.name: to_mapping(getattr(cfg, f.name)) for f in dataclasses.fields(cfg)}
    if isinstance(cfg, dict):
        return {k: to_mapping(v) for k, v in cfg.items()}
    if isinstance(cfg, tuple | list):
        return [to_mapping(v) for v in cfg]
    if isinstance(cfg, complex):
        return str(cfg)
    return cfg
