"""The run folder: resolved config, traces (npz + CSV), metrics.json and plots."""

from __future__ import annotations

import json
import math
import time
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from flexrt.config import RunConfig, to_mapping
from flexrt.sim.closed_loop import TRACE_FIELDS, Trace


def default_out_dir(cfg: RunConfig, kind: str) -> Path:
    return Path("runs") / f"{cfg.name}-{kind}-{time.strftime('%Y%m%d-%H%M%S')}"


def prepare(out: Path, cfg: RunConfig) -> Path:
    out.mkdir(parents=True, exist_ok=True)
    (out / "config.yaml").write_text(yaml.safe_dump(to_mapping(cfg), sort_keys=False))
    return out


def write_traces(out: Path, traces: list[Trace]) -> None:
    """trace.npz with arrays ``<controller>/<field>``, and trace.csv with one column per controller and field."""
    arrays = {f"{tr.name}/{f}": tr[f] for tr in traces for f in TRACE_FIELDS}
    np.savez_compressed(out / "trace.npz", **arrays)
    n = max((tr.data["t"].size for tr in traces), default=0)
    header = [f"{tr.name}.{f}" for tr in traces for f in TRACE_FIELDS]
    cols = []
    for tr in traces:
        for f in TRACE_FIELDS:
            col = np.full(n, np.nan)
            col[: tr.n] = tr[f]
            cols.append(col)
    table = np.column_stack(cols) if cols else np.zeros((0, 0))
    np.savetxt(out / "trace.csv", table, delimiter=",", header=",".join(header), comments="", fmt="%.9g")


def _clean(v: Any) -> Any:
    if isinstance(v, dict):
        return {k: _clean(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [_clean(x) for x in v]
    if isinstance(v, float | np.floating):
        return float(v) if math.isfinite(float(v)) else None
    if isinstance(v, np.integer | np.bool_):
        return v.item()
    return v


def write_json(path: Path, data: dict[str, Any]) -> None:
    path.write_text(json.dumps(_clean(data), indent=2) + "\n")


def comparison_table(metrics: dict[str, dict[str, Any]]) -> str:
    """A compact side-by-side table (mrad, N m, N m/s); below it, why each unstable run is (``unstable_reason``)."""
    head = f"{'controller':<14} {'kind':<17} {'status':<16} {'RMS e1':>9} {'max e1':>9} {'RMS tau':>9} {'TV tau':>10}"
    units = f"{'':<14} {'':<17} {'':<16} {'[mrad]':>9} {'[mrad]':>9} {'[N m]':>9} {'[N m/s]':>10}"
    lines = [head, units]
    notes = []
    for name, m in metrics.items():
        status = f"diverged {m['diverged_at']:.3f} s" if m["diverged"] else "unstable" if m.get("unstable") else "ok"
        if m.get("unstable") and not m["diverged"]:
            notes.append(f"{name} unstable: {m.get('unstable_reason')}")

        def fmt(key: str, scale: float = 1.0, spec: str = "9.3f", m: dict[str, Any] = m) -> str:
            v = m.get(key)
            return format(v * scale, spec) if v is not None else format("-", ">" + spec.split(".")[0])

        lines.append(f"{name:<14} {m['kind']:<17} {status:<16} {fmt('rms_e1', 1e3)} {fmt('max_e1', 1e3)} "
                     f"{fmt('rms_tau', 1.0, '9.4f')} {fmt('tv_tau', 1.0, '10.2f')}")
    return "\n".join(lines + notes)
