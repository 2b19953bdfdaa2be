"""What ``flexrt identify`` writes: ``identify.json`` (values, standard deviations, confidence, warnings),
``identified.yaml`` (a ``plant:`` section to paste), ``validation.png`` and ``excitation.png``, and the table it
prints."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from flexrt.config import RunConfig
from flexrt.ident.assess import Assessment
from flexrt.ident.fit import PARAMS, UNITS, Estimate
from flexrt.ident.validate import Validation

FIXED = ("c1", "c2", "c3")  # the friction's shape, kept from the nominal model (not identified)


def summary(cfg: RunConfig, est: Estimate, assessment: Assessment, val: Validation | None,
            facts: dict[str, Any]) -> dict[str, Any]:
    """The content of identify.json."""
    p = cfg.plant
    nominal = {"I": p.I, "J": p.J, "K": p.K, "MgL": p.M * p.g * p.L, "a1": p.a1, "a2": p.a2}
    params = {name: {"value": est.values[name], "std": est.std[name],
                     "relative_std": est.relative_std(name), "unit": UNITS[name],
                     "confidence": assessment.confidence[name], "nominal": nominal[name],
                     **({"reason": assessment.reasons[name]} if name in assessment.reasons else {})}
              for name in PARAMS}
    out: dict[str, Any] = {
        "parameters": params,
        "identified": assessment.identified,
        "warnings": assessment.warnings,
        "fixed": {name: getattr(p, name) for name in FIXED},
        "method": "linear-in-parameters least squares on filtered signals (link equation, then motor and "
                  "rigid-body equations), jackknife standard deviations over contiguous blocks",
        "torque_delay_periods": est.delay,
        "condition_number": est.condition,
        "residual_rms": {"link_equation_N_m": est.residual_rms[0], "motor_equation_N_m": est.residual_rms[1]},
        **facts,
    }
    if val is not None:
        out["validation"] = {"fit_deflection_percent": val.fit_deflection, "fit_motor_torque_percent": val.fit_torque,
                             "seconds": float(val.t[-1]) if val.t.size else 0.0}
    return out


def plant_section(cfg: RunConfig, est: Estimate) -> str:
    """identified.yaml: the config's ``plant:`` with I, J, K, M (from MgL, with the config's g and L), a1, a2."""
    p = cfg.plant
    v = est.values
    plant = {"I": v["I"], "J": v["J"], "K": v["K"], "M": v["MgL"] / (p.g * p.L), "L": p.L, "g": p.g,
             "a1": v["a1"], "a2": v["a2"], "c1": p.c1, "c2": p.c2, "c3": p.c3, "substeps": p.substeps}
    plant = {k: float(f"{x:.6g}") if isinstance(x, float) else x for k, x in plant.items()}
    head = ("# flexrt identify: the arm's model, to paste over the config's plant: section (M from the identified\n"
            "# MgL with this g and L; c1..c3 kept, not identified). On the emulator keep its perturbation: apart:\n"
            "# it is the emulated arm's truth relative to the old nominal model.\n")
    return head + yaml.safe_dump({"plant": plant}, sort_keys=False)


def write(out: Path, data: dict[str, Any], plant_yaml: str) -> None:
    (out / "identify.json").write_text(json.dumps(data, indent=2) + "\n")
    (out / "identified.yaml").write_text(plant_yaml)


def table(data: dict[str, Any]) -> list[str]:
    """The lines ``flexrt identify`` prints: one per parameter, then the warnings."""
    lines = [f"{'param':<5} {'value':>12} {'std':>10} {'rel':>8}  {'nominal':>11}  confidence"]
    for name, p in data["parameters"].items():
        lines.append(f"{name:<5} {p['value']:>12.5g} {p['std']:>10.2g} {100 * p['relative_std']:>7.2g}%  "
                     f"{p['nominal']:>11.5g}  {p['confidence']}{' (' + p['reason'] + ')' if 'reason' in p else ''}"
                     f"  [{p['unit']}]")
    v = data.get("validation")
    if v:
        lines.append(f"held-out {v['seconds']:.1f} s: deflection fit {v['fit_deflection_percent']:.1f} %, "
                     f"motor torque fit {v['fit_motor_torque_percent']:.1f} %")
    lines += [f"warning: {w}" for w in data["warnings"]]
    if not data["identified"]:
        lines.append("low confidence: " + ", ".join(n for n, p in data["parameters"].items()
                                                     if p["confidence"] != "identified")
                     + " not identified by this data (see the reasons above)")
    return lines


def plot_validation(val: Validation, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a, b) = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    a.plot(val.t, 1e3 * val.deflection[0], "k", lw=0.8, label="measured")
    a.plot(val.t, 1e3 * val.deflection[1], "r--", lw=0.8, label=f"predicted ({val.fit_deflection:.1f} %)")
    a.set_ylabel("deflection q1 - q2 [mrad]")
    a.legend(loc="upper right", fontsize=8)
    a.set_title("Held-out data: the identified model against the measurement")
    b.plot(val.t_torque, val.torque[0], "k", lw=0.8, label="applied (filtered)")
    b.plot(val.t_torque, val.torque[1], "r--", lw=0.8, label=f"model needs ({val.fit_torque:.1f} %)")
    b.set_ylabel("motor torque [N m]")
    b.set_xlabel("t [s] from the held-out window's start")
    b.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_excitation(t: np.ndarray, y: np.ndarray, qm: np.ndarray, u: np.ndarray, limits: tuple[float, float],
                    path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a, b) = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    a.plot(t, y, lw=0.7, label="link q1")
    a.plot(t, qm, lw=0.7, label="motor q2")
    for lim in limits:
        a.axhline(lim, color="r", ls=":", lw=1)
    a.set_ylabel("angle [rad]")
    a.legend(loc="upper right", fontsize=8)
    a.set_title("Excitation over the bus (limits dotted)")
    b.plot(t, u, lw=0.6)
    b.set_ylabel("torque commanded [N m]")
    b.set_xlabel("control time t [s]")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
