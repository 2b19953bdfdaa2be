"""The sane range of every numeric config field, as data: one line per key in :data:`BOUNDS`.

A key is a field's dotted path, with ``*`` for a name under a mapping section (``controllers.*``,
``plant.perturbation.*``) and ``[*]`` for any list index (an exact index such as ``plant.initial_state[0]`` wins
over ``[*]``). A range is written as in mathematics, then the unit: ``"(0, 20000] Hz"``; an end may be ``nyquist``,
pi x rate_hz [rad/s], the highest frequency a design sampled at rate_hz can hold. A complex value (an explicit
pole) is checked by its modulus. Every numeric field must be finite and within its range, or
:func:`check_bounds` raises a :class:`~flexrt.errors.ConfigError`: ``controllers.a.kappa: must be in [0, 1e6]
1/s^2, got 1000000000.0``. A numeric field missing from the table is still held to :data:`FALLBACK`
(``tests/config/test_bounds.py`` lists such fields, so that each gets its line here).
"""

from __future__ import annotations

import dataclasses
import math
import re
import types
import typing
from dataclasses import dataclass
from typing import Any

from flexrt.config.faults import FAULT_BOUNDS
from flexrt.config.margins import MARGINS_BOUNDS
from flexrt.config.sections import ObjectRef, RunConfig
from flexrt.config.trueplant import TRUE_PLANT_BOUNDS
from flexrt.config.tune import TUNE_BOUNDS
from flexrt.errors import ConfigError

U32 = "4294967295"
BOUNDS: dict[str, str] = {
    "rate_hz": "[1, 20000] Hz",
    "duration": "(0, 3600] s",
    "plant.I": "[1e-9, 10] kg m^2",
    "plant.J": "[1e-9, 10] kg m^2",
    "plant.K": "[1e-3, 1e6] N m/rad",
    "plant.M": "(0, 1000] kg",
    "plant.L": "(0, 10] m",
    "plant.g": "(0, 100] m/s^2",
    "plant.a1": "[0, 100] N m",
    "plant.a2": "[0, 100] N m",
    "plant.c1": "[0, 1e4] s/rad",
    "plant.c2": "[0, 1e4] s/rad",
    "plant.c3": "[0, 1e4] s/rad",
    "plant.perturbation.*": "(-0.9, 10)",
    "plant.substeps": "[1, 1000]",
    "plant.initial_state[0]": "[-100, 100] rad",
    "plant.initial_state[1]": "[-1e4, 1e4] rad/s",
    "plant.initial_state[2]": "[-100, 100] rad",
    "plant.initial_state[3]": "[-1e4, 1e4] rad/s",
    "reference.amplitude": "[-100, 100] rad",
    "reference.omega": "[0, 1000] rad/s",
    "reference.offset": "[-100, 100] rad",
    "reference.start": "[-100, 100] rad",
    "reference.end": "[-100, 100] rad",
    "reference.t0": "[0, 3600] s",
    "reference.rise_time": "(0, 3600] s",
    "reference.ramp_in": "(0, 3600] s",
    "disturbance.amplitude": "[-1000, 1000] N m",
    "disturbance.omega": "[0, 1e4] rad/s",
    "disturbance.time": "[0, 3600] s",
    "drive.node_id": "[1, 127]",
    "drive.link_counts_per_rev": "[1, 2147483648] counts",
    "drive.motor_counts_per_rev": "[1, 2147483648] counts",
    "drive.rated_torque_mNm": "[1, 1e7] mN m",
    "drive.max_torque_permille": "[1, 32767] per-mille",
    "drive.heartbeat_ms": "[1, 65535] ms",
    "drive.heartbeat_timeout_ms": "[1, 65535] ms",
    "drive.torque_slope_permille_s": f"[1, {U32}] per-mille/s",
    "drive.vendor_id": f"[0, {U32}]",
    "drive.product_code": f"[0, {U32}]",
    "drive.torque_constant": "(0, 1000] N m/A",
    "drive.quick_stop_option": "[-32768, 32767]",
    "drive.abort_connection_option": "[-32768, 32767]",
    "drive.torque_ramp": "[0, 60] s",
    "drive.sdo[*].value": f"[-2147483648, {U32}]",
    "drive.sdo[*].size": "[1, 4] bytes",
    "emulator.sync_timeout_periods": "[1, 100000] periods",
    "emulator.reply_deadline_fraction": "[0.05, 0.95]",
    "emulator.latch_delay.low_us": "[0, 500] us",
    "emulator.latch_delay.high_us": "[0, 500] us",
    "emulator.latch_delay.mean_us": "[0, 500] us",
    "emulator.latch_delay.std_us": "[0, 500] us",
    "emulator.latch_delay.seed": f"[0, {U32}]",
    "sensing.delay_periods": "[0, 1] periods",
    "sensing.stamp_error_us": "[0, 500] us",
    "sensing.latch_jitter.low_us": "[0, 500] us",
    "sensing.latch_jitter.high_us": "[0, 500] us",
    "sensing.latch_jitter.mean_us": "[0, 500] us",
    "sensing.latch_jitter.std_us": "[0, 500] us",
    "sensing.latch_jitter.seed": f"[0, {U32}]",
    "controllers.*.k[*]": "(0, 1e5)",
    "controllers.*.kappa": "[0, 1e6] 1/s^2",
    "controllers.*.filter.wn": "(0, nyquist] rad/s",
    "controllers.*.filter.zeta": "(0, 10]",
    "controllers.*.torque_lowpass": "(0, nyquist] rad/s",
    "controllers.*.eta": "[0, 1e4] N m",
    "controllers.*.boundary_layer": "(0, 1e4]",
    "controllers.*.observer.design.channel": "[2, 4]",
    "controllers.*.observer.design.radius": "(0, nyquist] rad/s",
    "controllers.*.observer.design.poles[*]": "(0, nyquist] rad/s",
    "controllers.*.observer.gains.L[*]": "[-1e7, 1e7]",
    "controllers.*.observer.gains.mu1[*]": "[-1e7, 1e7]",
    "controllers.*.observer.gains.mu1[*][*]": "[-1e7, 1e7]",
    "controllers.*.observer.gains.mu2[*]": "[-1e7, 1e7]",
    "divergence.max_angle": "(0, 1e4] rad",
    "divergence.max_rate": "(0, 1e6] rad/s",
    "divergence.max_torque": "(0, 1e9] N m",
    "metrics.window[*]": "[0, 3600] s",
    "hil.duration": "(0, 3600] s",
    "hil.time_scale": "[1, 1000]",
    "hil.status_period": "[0, 3600] s",
    "supervision.deadline_fraction": "[0.05, 0.95]",
    "supervision.max_missed": "[1, 100000] samples",
    "supervision.max_following_error": "(0, 100] rad",
    "supervision.torque_actual_band": "(0, 100] N m",
    "supervision.torque_actual_cycles": "[1, 1000] cycles",
    "supervision.position_limits[*]": "[-1e4, 1e4] rad",
    "supervision.recovery_step": "(0, 100] N m",
    "supervision.recovery_samples": "[0, 100000] samples",
    "supervision.recovery_gap": "[1, 100000] samples",
    "supervision.innovation_gate": "(0, 100] rad",
    "supervision.innovation_growth": "[0, 1] rad",
    "supervision.max_sync_lateness": "(0, 1] s",
    "supervision.frozen_samples": "[2, 1000] samples",
    "supervision.frozen_speed": "(0, 1000] rad/s",
    "supervision.sdo_timeout": "(0, 60] s",
    "supervision.bootup_timeout": "(0, 600] s",
    "realtime.cpu": "[0, 1023]",
    "realtime.bus_cpu": "[0, 1023]",
    "realtime.bus_priority": "[0, 79]",
    "realtime.emulator_cpu": "[0, 1023]",
    "realtime.emulator_priority": "[0, 79]",
    "realtime.cpu_latency_us": "[0, 2e9] us",
    "realtime.poll_cpus[*]": "[0, 1023]",
    "identify.amplitude": "(0, 1000] N m",
    "identify.band[*]": "(0, 10000] Hz",
    "identify.duration": "(0, 3600] s",
    "identify.settle": "[0, 60] s",
    "identify.operating_point": "[-100, 100] rad",
    "identify.link_limits[*]": "[-100, 100] rad",
    "identify.guard_margin": "[0, 10] rad",
    "identify.hold_stiffness": "[0, 1e4] N m/rad",
    "identify.hold_damping": "[0, 1e3] N m s/rad",
    "identify.seed": "[0, 4294967295]",
    "identify.holdout": "[0.05, 0.5]",
    **FAULT_BOUNDS,  # the faults: section's ranges, beside its schema (flexrt.config.faults)
    **TUNE_BOUNDS,  # the tune: section's (flexrt.config.tune)
    **MARGINS_BOUNDS,  # the margins: section's (flexrt.config.margins)
    **TRUE_PLANT_BOUNDS,  # the true plant's departures from the model (flexrt.config.trueplant)
}
FALLBACK = "[-1e9, 1e9]"  # a numeric field without its line in BOUNDS

SYMBOLS: dict[str, tuple[str, typing.Callable[[RunConfig], float]]] = {
    "nyquist": ("pi x rate_hz", lambda cfg: math.pi * cfg.rate_hz),
}
_RANGE = re.compile(r"^([\[(])\s*([^,\s]+)\s*,\s*([^\]\s)]+)\s*([\])])\s*(.*)$")


@dataclass(frozen=True)
class Range:
    """``lo``..``hi`` (numbers or names of :data:`SYMBOLS`), each end open or closed, and the unit."""

    text: str
    lo: str
    hi: str
    lo_open: bool
    hi_open: bool
    unit: str

    @classmethod
    def parse(cls, spec: str) -> Range:
        m = _RANGE.match(spec.strip())
        if m is None:
            raise ValueError(f"bad range {spec!r}")  # a schema bug, found by the tests
        lo_b, lo, hi, hi_b, unit = m.groups()
        for end in (lo, hi):
            if end not in SYMBOLS:
                float(end)
        return cls(f"{lo_b}{lo}, {hi}{hi_b}", lo, hi, lo_b == "(", hi_b == ")", unit)

    def ends(self, cfg: RunConfig | None) -> tuple[float, float]:
        return _end(self.lo, cfg), _end(self.hi, cfg)

    def contains(self, x: float, cfg: RunConfig | None) -> bool:
        lo, hi = self.ends(cfg)
        return (lo < x if self.lo_open else lo <= x) and (x < hi if self.hi_open else x <= hi)

    def describe(self, cfg: RunConfig | None) -> str:
        unit = f" {self.unit}" if self.unit else ""
        names = [e for e in (self.lo, self.hi) if e in SYMBOLS]
        if not names:
            return f"{self.text}{unit}"
        lo, hi = self.ends(cfg)
        lo_b, hi_b = self.text[0], self.text[-1]
        why = "; ".join(f"{n} = {SYMBOLS[n][0]}" for n in names)
        return f"{lo_b}{lo:.6g}, {hi:.6g}{hi_b}{unit} ({why})"


def _end(end: str, cfg: RunConfig | None) -> float:
    if end not in SYMBOLS:
        return float(end)
    if cfg is None:
        raise ValueError(f"{end} needs the config")  # a flag's range naming a symbol: a schema bug
    return SYMBOLS[end][1](cfg)


RANGES: dict[str, Range] = {key: Range.parse(spec) for key, spec in BOUNDS.items()}
_FALLBACK = Range.parse(FALLBACK)


def range_of(pattern: str) -> Range | None:
    """The table's range for a field pattern (exact indices first, then ``[*]``), None if it has none."""
    return RANGES.get(pattern) or RANGES.get(re.sub(r"\[\d+\]", "[*]", pattern))


def check_value(value: Any, pattern: str, cfg: RunConfig, label: str) -> None:
    """Raise ConfigError ``label: ...`` unless ``value`` is finite and within the range of ``pattern``."""
    check_range(value, range_of(pattern) or _FALLBACK, label, cfg)


def check_range(value: Any, rng: Range, label: str, cfg: RunConfig | None = None) -> None:
    """Raise ConfigError ``label: ...`` unless ``value`` is finite and within ``rng`` (``cfg``: for its symbols)."""
    if isinstance(value, complex):
        if not (math.isfinite(value.real) and math.isfinite(value.imag)):
            raise ConfigError(f"{label}: must be finite, got {value}")
        if not rng.contains(abs(value), cfg):
            raise ConfigError(f"{label}: modulus must be in {rng.describe(cfg)}, got {abs(value):g}")
        return
    if isinstance(value, float) and not math.isfinite(value):
        raise ConfigError(f"{label}: must be finite, got {value}")
    if not rng.contains(value, cfg):
        raise ConfigError(f"{label}: must be in {rng.describe(cfg)}, got {value}")


def numeric_fields(cfg: RunConfig) -> list[tuple[str, str, Any]]:
    """Every numeric value of ``cfg``: (dotted path, table pattern, value); ObjectRefs (checked when loaded) aside."""
    out: list[tuple[str, str, Any]] = []
    _walk(cfg, RunConfig, "", "", out)
    return out


def check_bounds(cfg: RunConfig) -> RunConfig:
    """Every numeric field finite and within its range (:data:`BOUNDS`); raises ConfigError naming the first not."""
    for path, pattern, value in numeric_fields(cfg):
        check_value(value, pattern, cfg, path)
    return cfg


def _join(path: str, name: str) -> str:
    return f"{path}.{name}" if path else name


def _walk(value: Any, tp: Any, path: str, pattern: str, out: list[tuple[str, str, Any]]) -> None:
    if value is None or isinstance(value, bool | str | ObjectRef):
        return
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if origin in (typing.Union, types.UnionType):
        tp = next((a for a in args if a is not type(None) and _fits(value, a)), Any)
        origin, args = typing.get_origin(tp), typing.get_args(tp)
    if dataclasses.is_dataclass(value):
        hints = typing.get_type_hints(type(value))
        for f in dataclasses.fields(value):
            _walk(getattr(value, f.name), hints[f.name], _join(path, f.name), _join(pattern, f.name), out)
    elif isinstance(value, dict):
        if origin is not dict or args[1] is Any:
            return  # a free-form mapping (bus.options): bounded by flexrt.config.freeform, passed on as it is
        for k, v in value.items():
            _walk(v, args[1], f"{path}.{k}", f"{pattern}.*", out)
    elif isinstance(value, list | tuple):
        for i, v in enumerate(value):
            _walk(v, _element_type(origin, args, i), f"{path}[{i}]", f"{pattern}[{i}]", out)
    elif isinstance(value, int | float | complex):
        out.append((path, pattern, value))


def _element_type(origin: Any, args: tuple[Any, ...], i: int) -> Any:
    """The type of item ``i`` of a ``tuple[X, ...]`` or ``tuple[X, Y]`` (Any in a free-form list)."""
    if origin is not tuple:
        return Any
    if len(args) == 2 and args[1] is Ellipsis:
        return args[0]
    return args[i] if i < len(args) else Any


def _fits(value: Any, tp: Any) -> bool:
    base = typing.get_origin(tp) or tp
    return isinstance(value, base) if isinstance(base, type) else True
