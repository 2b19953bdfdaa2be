"""Checks of a loaded configuration beyond what the types express: first every numeric field's range (the table
of :mod:`flexrt.config.bounds`), then what ties fields together (counts, patterns, cross-field limits)."""

from __future__ import annotations

import re
from pathlib import Path

from flexrt.config.bounds import check_bounds
from flexrt.config.sections import ControllerConfig, RunConfig
from flexrt.errors import ConfigError


def _check(cond: bool, path: str, msg: str) -> None:
    if not cond:
        raise ConfigError(f"{path}: {msg}")


MAX_SAMPLES = 10_000_000  # offline samples (duration x rate_hz) or bench cycles: both are held in memory


def validate(cfg: RunConfig) -> RunConfig:
    """Every numeric field in its range (:func:`~flexrt.config.bounds.check_bounds`), then the consistency checks."""
    check_bounds(cfg)
    _check(re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9._-]{0,63}", cfg.name) is not None, "name",
           f"must be 1-64 letters, digits, '.', '_' or '-' (it names the run folder), got {cfg.name[:80]!r}")
    _check(cfg.duration * cfg.rate_hz <= MAX_SAMPLES, "duration",
           f"{cfg.duration:g} s at {cfg.rate_hz:g} Hz is more than {MAX_SAMPLES:.0e} samples")
    _check(cfg.hil.duration * cfg.rate_hz <= MAX_SAMPLES, "hil.duration",
           f"{cfg.hil.duration:g} s at {cfg.rate_hz:g} Hz is more than {MAX_SAMPLES:.0e} cycles")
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
    _check(r.ramp_in is None or 0 < r.ramp_in <= 3600, "reference.ramp_in",
           f"must be null or in (0, 3600] s, got {r.ramp_in}")
    _check(cfg.disturbance.omega >= 0, "disturbance.omega", f"must be non-negative, got {cfg.disturbance.omega}")
    d = cfg.drive
    _check(1 <= d.node_id <= 127, "drive.node_id", f"must be in [1, 127], got {d.node_id}")
    for name in ("link_counts_per_rev", "motor_counts_per_rev", "rated_torque_mNm", "heartbeat_ms",
                 "heartbeat_timeout_ms", "torque_slope_permille_s"):
        _check(getattr(d, name) > 0, f"drive.{name}", f"must be positive, got {getattr(d, name)}")
    _check(0 < d.max_torque_permille <= 32767, "drive.max_torque_permille", "must be in [1, 32767]")
    _check(d.heartbeat_ms <= 65535 and d.heartbeat_timeout_ms <= 65535, "drive.heartbeat_ms", "must fit in u16")
    if d.eds is not None:
        _check(Path(d.eds).is_file(), "drive.eds", f"no such file: {d.eds}")
    if d.torque_scale == "rated_current":
        _check(d.torque_constant is not None and 0 < d.torque_constant < 1e3, "drive.torque_constant",
               "torque_scale: rated_current needs the motor's torque constant [N m/A], in (0, 1000)")
    _check(0 <= d.torque_ramp <= 60, "drive.torque_ramp", f"must be in [0, 60] s (0: off), got {d.torque_ramp}")
    _check(-32768 <= d.quick_stop_option <= 32767, "drive.quick_stop_option", "must fit in i16 (0x605A)")
    _check(-32768 <= d.abort_connection_option <= 32767, "drive.abort_connection_option", "must fit in i16 (0x6007)")
    for i, w in enumerate(d.sdo):
        _check(w.size in (None, 1, 2, 4), f"drive.sdo[{i}].size", f"must be 1, 2 or 4 bytes, got {w.size}")
        bits = 8 * (w.size or 4)
        lo, hi = (-(1 << (bits - 1)), (1 << (bits - 1)) - 1) if w.signed else (0, (1 << bits) - 1)
        _check(lo <= w.value <= hi, f"drive.sdo[{i}].value", f"{w.value} does not fit in {bits} bits")
    _check(cfg.emulator.sync_timeout_periods > 0, "emulator.sync_timeout_periods",
           f"must be positive, got {cfg.emulator.sync_timeout_periods}")
    _check(cfg.sensing.delay_periods in (0, 1), "sensing.delay_periods", "must be 0 or 1")
    _check(len(cfg.controllers) > 0, "controllers", "at least one controller is needed")
    for name, c in cfg.controllers.items():
        _validate_controller(c, f"controllers.{name}")
        _check(not c.predictor or (cfg.sensing.delay_periods == 1 and c.observer.delay_aware),
               f"controllers.{name}.predictor", "needs sensing.delay_periods 1 and a delay-aware observer")
    w0, w1 = cfg.metrics.window
    _check(0 <= w0 < w1, "metrics.window", f"needs 0 <= start < end, got [{w0}, {w1}]")
    h = cfg.hil
    _check(h.duration > 0, "hil.duration", f"must be positive, got {h.duration}")
    _check(0.05 <= h.deadline_fraction <= 0.95, "hil.deadline_fraction", "must be in [0.05, 0.95]")
    _check(0.0 < h.torque_actual_band <= 100.0, "hil.torque_actual_band", "must be in (0, 100] N m")
    _check(1 <= h.torque_actual_cycles <= 1000, "hil.torque_actual_cycles", "must be in [1, 1000]")
    _check(0.0 <= h.status_period <= 3600.0, "hil.status_period", "must be in [0, 3600] s")
    _check(0.0 < h.recovery_step <= 100.0, "hil.recovery_step", "must be in (0, 100] N m per sample")
    _check(0 <= h.recovery_samples <= 100_000, "hil.recovery_samples", "must be in [0, 100000]")
    _check(0.05 <= cfg.emulator.reply_deadline_fraction <= 0.95, "emulator.reply_deadline_fraction",
           "must be in [0.05, 0.95]")
    _check(h.max_missed >= 1, "hil.max_missed", f"must be at least 1, got {h.max_missed}")
    _check(h.max_following_error is None or h.max_following_error > 0, "hil.max_following_error",
           f"must be null or positive [rad], got {h.max_following_error}")
    _check(h.position_limits is None or h.position_limits[0] < h.position_limits[1], "hil.position_limits",
           f"needs low < high [rad], got {list(h.position_limits or ())}")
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
