"""What ``flexrt tune`` writes into ``--out``: the front as a table and a plot, the tuned config, study.json.

- ``pareto.csv`` / ``pareto.md``: one row per front point (trial, RMS e1 [mrad], TV [N m/s], worst-corner radius
  and RMS e1, the parameters);
- ``pareto.png``: every feasible trial, the front, the picked point, and the reference controllers (``tune.compare``)
  evaluated the same way on this config's plant and timing;
- ``tuned.yaml``: the whole config with the tuned controller's fields set to the picked point's;
- ``study.json``: the study's counts, the pick, its figures and the references'.

When the search ran shorter simulations than the config's ``duration`` (``tune.duration``), the front's points
are evaluated again at the full duration and the front, the pick and the files are from those figures.
"""

from __future__ import annotations

import csv
import dataclasses
import json
from pathlib import Path
from typing import Any

import yaml

from flexrt.config import RunConfig, load_config, to_mapping
from flexrt.errors import ConfigError
from flexrt.sim.runfolder import write_json
from flexrt.tune import space
from flexrt.tune.front import Point, pareto, rows
from flexrt.tune.objective import Evaluation, evaluate


def reference_config(cfg: RunConfig, compare: Path) -> RunConfig:
    """``cfg`` with the controllers of the config at ``compare`` in place of its own (the same plant, timing
    and window, so that their figures are comparable with the trials')."""
    other = load_config(compare)
    merged = dataclasses.replace(cfg, controllers=dict(other.controllers), hil=dataclasses.replace(cfg.hil,
                                 controller=None), tune=dataclasses.replace(cfg.tune, controller=None))
    return merged


def evaluate_references(cfg: RunConfig, compare: Path | None, cache: Path) -> dict[str, Evaluation]:
    """Each reference controller's evaluation at the config's full duration; cached in ``cache`` (keyed by the
    config evaluated), since a report is written again on every resume."""
    if compare is None:
        return {}
    ref = reference_config(cfg, compare)
    key = json.dumps(to_mapping(ref), sort_keys=True, default=str)
    if cache.is_file():
        stored = json.loads(cache.read_text())
        if stored.get("key") == key:
            return {n: Evaluation(**_floats(v)) for n, v in stored["evaluations"].items()}
    tune = cfg.tune
    out = {n: evaluate(ref, n, tune.spread, tune.max_radius, gate=False) for n in ref.controllers}
    cache.write_text(json.dumps({"key": key, "evaluations": {n: e.as_dict() for n, e in out.items()}}) + "\n")
    return out


def _floats(d: dict[str, Any]) -> dict[str, Any]:
    return {k: (int(v) if k == "diverged" else float(v)) for k, v in d.items() if k in _FIELDS}


_FIELDS = {f.name for f in dataclasses.fields(Evaluation)}


def full_duration_front(cfg: RunConfig, name: str, front: list[Point]) -> list[Point]:
    """The front again from each point evaluated at the config's full duration (only when the search ran
    shorter), keeping the points that stay feasible."""
    tune = cfg.tune
    if tune.duration is None or tune.duration >= cfg.duration:
        return front
    again = []
    for p in front:
        ev = evaluate(space.apply(cfg, name, p.params), name, tune.spread, tune.max_radius)
        if ev.feasible:
            again.append(Point(p.number, p.params, ev.rms_e1, ev.tv, ev.as_dict()))
    return pareto(again)


def tuned_config(cfg: RunConfig, name: str, point: Point, compare: Path | None) -> dict[str, Any]:
    """The plain-data config with ``name`` set to ``point`` and made the bench's controller (``hil.controller``:
    ``flexrt hil tuned.yaml`` runs it), ``tune.compare`` made absolute, so that the file loads from anywhere."""
    tuned = space.apply(cfg, name, point.params)
    tuned = dataclasses.replace(tuned, hil=dataclasses.replace(tuned.hil, controller=name))
    data = to_mapping(tuned)
    data["tune"]["compare"] = str(compare) if compare is not None else None
    return data


def write(out: Path, cfg: RunConfig, name: str, front: list[Point], chosen: Point, refs: dict[str, Evaluation],
          all_points: list[tuple[float, float]], summary: dict[str, Any], compare: Path | None) -> None:
    table = rows(front)
    keys = list(dict.fromkeys(k for r in table for k in r))
    with open(out / "pareto.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=keys)
        w.writeheader()
        w.writerows(table)
    (out / "pareto.md").write_text(_markdown(table, keys, chosen, refs))
    _plot(out / "pareto.png", front, chosen, refs, all_points, name)
    header = (f"# flexrt tune: controller {name}, trial {chosen.number} of study {summary['study']} "
              f"({summary['pick']}): RMS e1 {1e3 * chosen.rms_e1:.3f} mrad, TV {chosen.tv:.3f} N m/s at the true "
              f"plant; worst-corner radius {chosen.figures['radius_worst']:.4f}\n")
    (out / "tuned.yaml").write_text(header + yaml.safe_dump(tuned_config(cfg, name, chosen, compare),
                                                            sort_keys=False))
    write_json(out / "study.json", summary)


def _fmt(v: Any) -> str:
    if isinstance(v, bool) or not isinstance(v, float):
        return str(v)
    return f"{v:.4g}"


def _markdown(table: list[dict[str, Any]], keys: list[str], chosen: Point, refs: dict[str, Evaluation]) -> str:
    lines = ["| " + " | ".join(keys) + " |", "|" + "---|" * len(keys)]
    for r in table:
        mark = " (picked)" if r["trial"] == chosen.number else ""
        lines.append("| " + " | ".join(_fmt(r.get(k, "")) + (mark if k == "trial" else "") for k in keys) + " |")
    if refs:
        lines += ["", "| reference | RMS e1 [mrad] | TV [N m/s] | worst radius | diverged plants | margins missed |",
                  "|---|---|---|---|---|---|"]
        for n, e in refs.items():
            missed = " ".join(r for r in ("R1", "R2", "R3", "R4", "R5") if getattr(e, r) > 0) or "none"
            lines.append(f"| {n} | {1e3 * e.rms_e1:.4g} | {e.tv:.4g} | {e.radius_worst:.4f} | {e.diverged} | "
                         f"{missed} |")
    return "\n".join(lines) + "\n"


def _plot(path: Path, front: list[Point], chosen: Point, refs: dict[str, Evaluation],
          all_points: list[tuple[float, float]], name: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 5))
    if all_points:
        ax.scatter([1e3 * e for e, _ in all_points], [tv for _, tv in all_points], s=8, c="0.75",
                   label="feasible trials")
    ax.plot([1e3 * p.rms_e1 for p in front], [p.tv for p in front], "o-", c="C0", ms=4, label=f"front ({name})")
    ax.plot([1e3 * chosen.rms_e1], [chosen.tv], "*", c="C3", ms=14, label=f"picked: trial {chosen.number}")
    for i, (n, e) in enumerate(refs.items()):
        if e.rms_e1 < float("inf"):
            ax.plot([1e3 * e.rms_e1], [e.tv], "s", c=f"C{i + 1}", ms=8, label=n)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("RMS e1 at the true plant [mrad]")
    ax.set_ylabel("torque TV [N m/s]")
    ax.set_title("flexrt tune: Pareto front (feasible on every corner)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def compare_path(cfg: RunConfig, config_path: Path) -> Path | None:
    """``tune.compare`` resolved against the config's folder; ConfigError if no such file."""
    if cfg.tune.compare is None:
        return None
    p = (config_path.resolve().parent / cfg.tune.compare).resolve()
    if not p.is_file():
        raise ConfigError(f"tune.compare: no such file: {p}")
    return p
