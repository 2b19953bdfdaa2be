"""Checks of a loaded configuration beyond what the types express: first every numeric field's range (the table
of :mod:`flexrt.config.bounds`), then what ties fields together (counts, patterns, cross-field limits)."""

from __future__ import annotations

import math
import re

from flexrt.config.bounds import check_bounds
from flexrt.config.margins import check_margins
from flexrt.config.sections import MOTOR_LAYOUTS, ControllerConfig, RunConfig
from flexrt.config.trueplant import mode_errors
from flexrt.config.tune import check_tune
from flexrt.errors import ConfigError

POSITION_ACTUAL = (0x6064, 0)  # CiA 402 position actual value: the motor encoder, or a drive's only one


def _check(cond: bool, path: str, msg: str) -> None:
    if not cond:
        raise ConfigError(f"{path}: {msg}")


MAX_SAMPLES = 10_000_000  # offline samples (duration x rate_hz) or bench cycles: both are held in memory
MAX_CONTROLLERS = 32


def validate(cfg: RunConfig) -> RunConfig:
    """Every numeric field in its range (:func:`~flexrt.config.bounds.check_bounds`), then the consistency checks."""
    check_bounds(cfg)
    _check(re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9._-]{0,63}", cfg.name) is not None, "name",
           f"must be 1-64 letters, digits, '.', '_' or '-' (it names the run folder), got {cfg.name[:80]!r}")
    _check(cfg.duration * cfg.rate_hz <= MAX_SAMPLES, "duration",
           f"{cfg.duration:g} s at {cfg.rate_hz:g} Hz is more than {MAX_SAMPLES:.0e} samples")
    _check(cfg.hil.duration * cfg.rate_hz <= MAX_SAMPLES, "hil.duration",
           f"{cfg.hil.duration:g} s at {cfg.rate_hz:g} Hz is more than {MAX_SAMPLES:.0e} cycles")
    p = cfg.plant
    for key in p.perturbation:
        _check(key in ("I", "J", "K", "MgL"), f"plant.perturbation.{key}", "unknown key (use I, J, K, MgL)")
    _check(len(p.initial_state) == 4, "plant.initial_state", "needs 4 values (q1, dq1, q2, dq2)")
    for err in mode_errors(p.drive_train, "plant.drive_train") + mode_errors(p.link_mode, "plant.link_mode"):
        raise ConfigError(err)
    check_margins(cfg.margins)
    d = cfg.drive
    if (d.link_position.index, d.link_position.sub) == POSITION_ACTUAL:  # an output-side encoder: the drive's only one
        _check(d.pdo_layout not in MOTOR_LAYOUTS, "drive.pdo_layout",
               f"{d.pdo_layout} maps the motor encoder 0x6064, which drive.link_position 0x6064:0 makes the link "
               "encoder (no motor encoder to map: use compact or compact_stamped)")
        _check(d.motor_resolution is None, "drive.motor_resolution",
               "must be null with drive.link_position 0x6064:0 (no motor encoder; the position encoder's resolution "
               "is the link's: drive.link_resolution, e.g. 0x608F:1)")
    if d.torque_scale == "rated_current":
        _check(d.torque_constant is not None, "drive.torque_constant",
               "torque_scale: rated_current needs the motor's torque constant [N m/A], in (0, 1000]")
    _check(d.peak_current is None or d.torque_scale == "rated_current", "drive.peak_current",
           "a peak current object caps the torque only with torque_scale: rated_current (set it to null)")
    for i, w in enumerate(d.sdo):
        _check(w.size in (None, 1, 2, 4), f"drive.sdo[{i}].size", f"must be 1, 2 or 4 bytes, got {w.size}")
        bits = 8 * (w.size or 4)
        lo, hi = (-(1 << (bits - 1)), (1 << (bits - 1)) - 1) if w.signed else (0, (1 << bits) - 1)
        _check(lo <= w.value <= hi, f"drive.sdo[{i}].value", f"{w.value} does not fit in {bits} bits")
    _check(len(cfg.controllers) > 0, "controllers", "at least one controller is needed")
    _check(len(cfg.controllers) <= MAX_CONTROLLERS, "controllers",
           f"at most {MAX_CONTROLLERS} (each is simulated side by side), got {len(cfg.controllers)}")
    for name, c in cfg.controllers.items():
        _validate_controller(c, f"controllers.{name}")
        _check(not c.predictor or (cfg.sensing.delay_periods == 1 and c.observer.delay_aware),
               f"controllers.{name}.predictor", "needs sensing.delay_periods 1 and a delay-aware observer")
    w0, w1 = cfg.metrics.window
    _check(0 <= w0 < w1, "metrics.window", f"needs 0 <= start < end, got [{w0}, {w1}]")
    limits = cfg.supervision.position_limits
    _check(limits is None or limits[0] < limits[1], "supervision.position_limits",
           f"needs low < high [rad], got {list(limits or ())}")
    h = cfg.hil
    _check(h.time_scale == 1.0 or cfg.emulator.clock == "sync", "hil.time_scale",
           "slowing the bench down needs emulator.clock: sync (the plant advances by whole SYNC periods)")
    jitters = (("sensing.latch_jitter", cfg.sensing.latch_jitter), ("emulator.latch_delay", cfg.emulator.latch_delay))
    for key, j in jitters:
        _check(j.kind != "uniform" or j.low_us <= j.high_us, f"{key}.high_us",
               f"needs low_us <= high_us, got [{j.low_us:g}, {j.high_us:g}] us")
    _check(cfg.emulator.latch_delay.kind == "none" or cfg.emulator.clock == "wall", "emulator.latch_delay",
           "needs emulator.clock: wall (the sync clock's plant moves by whole periods)")
    hc = cfg.controllers.get(h.controller) if h.controller is not None else None
    _check(hc is None or "motor" not in hc.observer.measure or cfg.drive.pdo_layout in MOTOR_LAYOUTS,
           "drive.pdo_layout", f"{cfg.drive.pdo_layout} does not sample the motor encoder 0x6064, which hil.controller "
           f"{h.controller}'s observer measures (use {' or '.join(MOTOR_LAYOUTS)})")
    _check(cfg.sensing.timestamps != "drive" or cfg.drive.pdo_layout == "compact_stamped", "sensing.timestamps",
           "drive needs drive.pdo_layout: compact_stamped (the TPDO with the drive's time stamp 0x1013)")
    _check(h.controller is None or h.controller in cfg.controllers, "hil.controller",
           f"names no controller (have: {', '.join(cfg.controllers)})")
    _validate_identify(cfg)
    check_tune(cfg.tune, tuple(cfg.controllers), math.pi * cfg.rate_hz)
    return cfg


def _validate_identify(cfg: RunConfig) -> None:
    """The excitation's band below Nyquist, its limits around its operating point with room for the guard."""
    i = cfg.identify
    f0, f1 = i.band
    _check(f0 < f1 < cfg.rate_hz / 2, "identify.band", f"needs low < high < rate_hz / 2 [Hz], got [{f0:g}, {f1:g}]")
    lo, hi = i.link_limits
    _check(lo + i.guard_margin < i.operating_point < hi - i.guard_margin, "identify.link_limits",
           f"needs low + guard_margin < operating_point < high - guard_margin [rad], got [{lo:g}, {hi:g}] around "
           f"{i.operating_point:g} with margin {i.guard_margin:g}")


def _validate_controller(c: ControllerConfig, path: str) -> None:
    _check(len(c.k) == 4, f"{path}.k", f"needs 4 gains, got {len(c.k)}")
    if c.kind != "cfb_delta":
        _check(not c.predictor, f"{path}.predictor", "only cfb_delta has the one-step predictor")
    o = c.observer
    op = f"{path}.observer"
    _check((o.design is None) != (o.gains is None), op, "give exactly one of 'design' or 'gains'")
    _check(o.measure in (("link",), ("link", "motor")), f"{op}.measure",
           f"must be [link] or [link, motor], got [{', '.join(o.measure)}]")
    two = "motor" in o.measure
    n_poles = 6 if two else 5
    if o.design is not None:
        d = o.design
        _check(d.channel in (2, 4), f"{op}.design.channel", f"must be 2 or 4, got {d.channel}")
        _check(not two or d.pattern != "coincident", f"{op}.design.pattern",
               "coincident poles cannot be placed with two encoders (multiplicity > 2); use butterworth or explicit")
        if d.pattern == "explicit":
            _check(len(d.poles) == n_poles, f"{op}.design.poles", f"needs {n_poles} poles, got {len(d.poles)}")
            _check(all(p.real < 0 for p in d.poles), f"{op}.design.poles", "must all have negative real part")
    if o.gains is not None:
        g = o.gains
        n = 8 if two else 4
        _check(len(g.L) == n, f"{op}.gains.L", f"needs {n} values, got {len(g.L)}")
        _check(len(g.mu2) == n, f"{op}.gains.mu2", f"needs {n} values, got {len(g.mu2)}")
        _check(len(g.mu1) == 4, f"{op}.gains.mu1", "needs 4 values (diagonal) or 4 rows of 4")
        for i, row in enumerate(g.mu1):
            ok = isinstance(row, int | float) or (isinstance(row, list) and len(row) == 4
                                                  and all(isinstance(v, int | float) for v in row))
            _check(ok and not isinstance(row, bool), f"{op}.gains.mu1[{i}]", "must be a number or a row of 4")
