"""The figures README.md and the docs site quote, recomputed: each quoted number must be the computed value
rounded to the digits it shows (4.82 stands for [4.815, 4.825]).

    python benchmarks/reference_figures.py [--no-mc] [--page docs/results/reference.md]

prints every quoted figure beside the value its command computes and exits 1 if any has drifted. The host tier
(``tests/sim/test_reference_figures.py``) checks the same list except the 200-plant Monte Carlo (~12 s), which
only this script recomputes. Figures measured on a machine (wall times, bus latencies) are not listed.

``--page`` first writes the results page's two tables from the same sources, as its blocks ``shipped`` (the
shipped designs on the P15 plant, :func:`shipped_table`) and ``paper`` (against the paper's own figures,
:func:`paper_table`), then checks every quoted figure as above.
"""

from __future__ import annotations

import argparse
import dataclasses
import re
import sys
from collections.abc import Callable
from dataclasses import dataclass
from decimal import Decimal
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from flexrt.config import RunConfig, from_mapping, load_config  # noqa: E402
from flexrt.control.ilodesign import IloGains, linear_part  # noqa: E402
from flexrt.control.runtime import observer_gains  # noqa: E402
from flexrt.model.build import nominal_params  # noqa: E402
from flexrt.model.plant import PlantParams, friction  # noqa: E402
from flexrt.ops import ARRAY  # noqa: E402
from flexrt.sim.closed_loop import Trace, simulate  # noqa: E402
from flexrt.sim.instability import drive_clamp  # noqa: E402
from flexrt.sim.metrics import trace_metrics  # noqa: E402
from flexrt.sim.montecarlo import run_monte_carlo  # noqa: E402
from flexrt.sim.stability import check  # noqa: E402

sys.path.insert(0, str(ROOT / "benchmarks"))
from results_page import DETERMINISTIC, PageError, block, command_line, say_written, write_block  # noqa: E402

Runs = tuple[dict[str, Trace], dict[str, dict[str, Any]]]


def section5_config() -> RunConfig:
    """control-design.md section 5: CFB-delta (wn 600) and SMC, ESO 1300 rad/s, ideal sensing, no delay."""
    observer = {"delay_aware": True, "design": {"pattern": "coincident", "radius": 1300.0}}
    return from_mapping({
        "sensing": {"delay_periods": 0, "quantise_link": False, "quantise_torque": False},
        "controllers": {
            "cfb": {"kind": "cfb_delta", "filter": {"wn": 600.0}, "observer": observer},
            "smc": {"kind": "smc_backstepping", "observer": observer},
        },
    })


def run_all(cfg: RunConfig) -> Runs:
    """What `flexrt sim` computes: every controller's trace and metrics."""
    traces = {n: simulate(cfg, n) for n in cfg.controllers}
    return traces, {n: trace_metrics(tr, cfg.metrics.window, drive_clamp(cfg)) for n, tr in traces.items()}


class Sources:
    """The runs the figures come from, each computed once on first use. Runs already at hand (the tests' shared
    simulations) can be passed in instead."""

    def __init__(self, root: Path = ROOT, **given: Any) -> None:
        self.root = root
        self.__dict__.update(given)  # pre-fills the cached properties of the same names

    def config(self, name: str) -> RunConfig:
        return load_config(self.root / "config" / f"{name}.yaml")

    @cached_property
    def default_runs(self) -> Runs:  # flexrt sim config/default.yaml
        return run_all(self.config("default"))

    @cached_property
    def paper_runs(self) -> Runs:  # flexrt sim config/paper.yaml
        return run_all(self.config("paper"))

    @cached_property
    def section5_metrics(self) -> dict[str, dict[str, Any]]:
        return run_all(section5_config())[1]

    @cached_property
    def ideal_metrics(self) -> dict[str, dict[str, Any]]:
        """Design A on the default plant and timing with ideal sensing (no encoder or torque quantisation)."""
        cfg = self.config("default")
        cfg = dataclasses.replace(cfg, controllers={"design_a": cfg.controllers["design_a"]},
                                  sensing=dataclasses.replace(cfg.sensing, quantise_link=False, quantise_torque=False))
        return run_all(cfg)[1]

    @cached_property
    def check_default(self) -> dict[str, Any]:  # flexrt check config/default.yaml
        return check(self.config("default"))["controllers"]

    @cached_property
    def check_paper(self) -> dict[str, Any]:  # flexrt check config/paper.yaml
        return check(self.config("paper"))["controllers"]

    @cached_property
    def monte_carlo(self) -> dict[str, Any]:  # flexrt sim config/default.yaml --monte-carlo 200 (seed 1, 15 %)
        return run_monte_carlo(self.config("default"), 200, 0.15, 1, show_progress=False)[0]["controllers"]

    @cached_property
    def design_a_gains(self) -> IloGains:
        cfg = self.config("default")
        return observer_gains(cfg.controllers["design_a"], nominal_params(cfg), cfg.period)

    @cached_property
    def paper_gain_eig(self) -> complex:
        """The eigenvalue of A - L C with positive real and imaginary part, L as printed in the paper."""
        cfg = self.config("paper")
        L = np.asarray(cfg.controllers["paper_cfb"].observer.gains.L)
        eig = np.linalg.eigvals(linear_part(nominal_params(cfg).coefficients()) - np.outer(L, [1.0, 0.0, 0.0, 0.0]))
        return complex(max(eig, key=lambda z: (z.real, z.imag)))

    @cached_property
    def breakaway(self) -> tuple[float, float]:
        """Peak of |f(v)| [N m] over v in (0, 3] rad/s and where it is [rad/s] (default plant parameters)."""
        v = np.arange(1, 300_001) * 1e-5
        f = -friction(v, PlantParams(), ARRAY)
        return float(f.max()), float(v[f.argmax()])

    # what the figures below read off the sources
    def row(self, runs: str, ctrl: str, keys: tuple[str, ...] = ("rms_e1", "max_e1", "rms_tau", "tv_tau")) -> list:
        """Metrics of one controller, e1 in mrad (as the docs quote them), the rest in SI units."""
        m = getattr(self, runs)[1][ctrl] if runs.endswith("_runs") else getattr(self, runs)[ctrl]
        return [m[k] * (1e3 if k.endswith("e1") else 1.0) for k in keys]

    def peak_e1(self, ctrl: str) -> float:
        """max |e1| [rad] over the whole default run, start-up included."""
        tr = self.default_runs[0][ctrl]
        return float(np.max(np.abs(tr["q1"] - tr["r"])))

    def radii(self, which: str, ctrl: str) -> list:
        r = getattr(self, which)[ctrl]
        cl = r["closed_loop_radius"]
        return [r["observer_radius"], cl["nominal"], cl["worst_corner"], "stable" if r["stable"] else "unstable"]

    def mc_row(self) -> list:
        a = self.monte_carlo["design_a"]
        return [100 * a["fraction_stable"], 1e3 * a["rms_e1"]["p50"], 1e3 * a["rms_e1"]["max"]]


@dataclass(frozen=True)
class Figure:
    """Quoted figures: ``pattern`` matches exactly once in ``doc`` (whitespace folded to single spaces) and
    captures one group per value that ``values`` computes."""

    name: str
    doc: str  # "README.md" (its "Results" section), a page of the docs site, or "docs" (all of its pages)
    pattern: str
    values: Callable[[Sources], list[Any]]
    slow: bool = False


N = r"([0-9.]+(?:e[0-9]+)?)"  # a quoted number
RM, DM, RP = "README.md", "docs", "docs/results/reference.md"  # DM: a figure quoted once on the whole site
ROW = rf"{N} mrad \| {N} mrad \| {N} N m \| {N} N m/s \|"
CHECK_ROW = rf"{N} \| {N} \| {N} \| (stable|unstable) \|"

FIGURES: tuple[Figure, ...] = (
    # README.md's "Results" and the results page it links to (docs/results/reference.md): the same rows
    *(f for where, doc in (("readme", RM), ("results", RP)) for f in (
        Figure(f"{where}-robust-link", doc, rf"\| robust_link \(the bench's\) \| {ROW}",
               lambda s: s.row("default_runs", "robust_link")),
        Figure(f"{where}-design-a", doc, rf"\| design A \(reference\) \| {ROW}",
               lambda s: s.row("default_runs", "design_a")),
        Figure(f"{where}-design-e", doc, rf"\| design E \(two encoders\) \| {ROW}",
               lambda s: s.row("default_runs", "design_e")),
        Figure(f"{where}-smc", doc, rf"\| sliding-mode baseline \| {ROW}", lambda s: s.row("default_runs", "smc")),
        Figure(f"{where}-paper", doc, rf"\| paper as printed \| diverges at {N} s \|",
               lambda s: s.row("paper_runs", "paper_cfb", ("diverged_at",))),
        Figure(f"{where}-monte-carlo", doc,
               rf"\| design A, 200 plants \+/-15 % \| {N} % stable, p50 {N}, max {N} mrad \|", Sources.mc_row,
               slow=True),
    )),
    Figure("readme-check-paper", f"{RM}:all", rf"# \.\.\. and why: observer radius {N}, loop {N}",
           lambda s: s.radii("check_paper", "paper_cfb")[:2]),
    # the docs site: the control design's "Two configurations"
    Figure("design-paper-config", DM,
           rf"`paper_cfb` diverges at t = {N} s \(the law output reaches {N} N m at the 3rd sample\); "
           rf"observer radius {N}, closed-loop radius {N}",
           lambda s: [*s.row("paper_runs", "paper_cfb", ("diverged_at",)), s.paper_runs[0]["paper_cfb"]["u_law"][-1],
                      *s.radii("check_paper", "paper_cfb")[:2]]),
    Figure("design-default-config", DM,
           rf"design A RMS e1 {N} mrad, max {N} mrad, RMS tau {N} N m, TV {N} N m/s; SMC {N} mrad, TV {N} N m/s",
           lambda s: [*s.row("default_runs", "design_a"), *s.row("default_runs", "smc", ("rms_e1", "tv_tau"))]),
    # the control design's "Deviations from the paper"
    Figure("design-breakaway", DM, rf"breakaway {N} N m at {N} rad/s", lambda s: list(s.breakaway)),
    Figure("design-paper-gains-eig", DM, rf"eig\(A - LC\) = {N} \+/- {N}j",
           lambda s: [s.paper_gain_eig.real, s.paper_gain_eig.imag]),
    Figure("design-paper-observer-radius", DM, rf"the discrete error system's radius is {N} at 1 kHz",
           lambda s: s.radii("check_paper", "paper_cfb")[:1]),
    Figure("design-paper-loop-radius", DM, rf"`flexrt check config/paper.yaml`: radius {N}\)",
           lambda s: s.radii("check_paper", "paper_cfb")[1:2]),
    Figure("design-a-gains", DM, rf"mu2 = \(0,0,0,{N}\), L = \({N}, {N}, {N}, {N}\) at 1 kHz",
           lambda s: [s.design_a_gains.mu2[3], *s.design_a_gains.L]),
    # stability and margins, "Stability check"
    *(Figure(f"design-check-{cfg}-{ctrl}", DM, rf"\| {cfg} {ctrl} \| {CHECK_ROW}",
             lambda s, which=f"check_{cfg}", ctrl=ctrl: s.radii(which, ctrl))
      for cfg, ctrl in (("default", "design_a"), ("default", "design_e"), ("default", "smc"), ("paper", "paper_cfb"),
                        ("paper", "paper_smc"))),
    # results, reference figures: against the paper's own
    Figure("design-section5-cfb", DM, rf"\| CFB-delta \+ ESO 1300, ideal sensing, no delay \| {N} mrad, TV {N} \|",
           lambda s: s.row("section5_metrics", "cfb", ("rms_e1", "tv_tau"))),
    Figure("design-section5-smc", DM, rf"\| SMC \(sign\), same \| {N} mrad, {N} max, TV {N} \|",
           lambda s: s.row("section5_metrics", "smc", ("rms_e1", "max_e1", "tv_tau"))),
    Figure("design-a-ideal", DM, rf"\| design A ideal, one-period delay \| {N} / {N} mrad, {N} N m, TV {N} \|",
           lambda s: s.row("ideal_metrics", "design_a")),
    Figure("design-a-quantised", DM,
           rf"\| design A, 2\^17 counts/rev \+ 1 mN m LSB \| {N} / {N} mrad, {N} N m, TV {N} \|",
           lambda s: s.row("default_runs", "design_a")),
    Figure("design-monte-carlo", DM,
           rf"\| Monte Carlo 200 plants \+/-15 % \(design A\) \| {N} % stable, RMS e1 p50 {N} mrad, max {N} \|",
           Sources.mc_row, slow=True),
    # explanation, "On the bus"
    Figure("design-start-up-peaks", DM,
           rf"Design A's start-up transient peaks at {N} rad and the SMC's at {N} rad \(offline, default config\)",
           lambda s: [s.peak_e1("design_a"), s.peak_e1("smc")]),
)


# -- the results page's tables (docs/results/reference.md) ----------------------------------------------------------

#: /work/shared/docs/control-design.md's own figures for the cases of :func:`paper_table` (quoted, as printed there)
PAPER = {"section5-cfb": "4.55 mrad, TV 0.15", "section5-smc": "17.2, 31.1, 267",
         "ideal": "4.81 / 9.36, 0.0949, 0.150", "quantised": "4.80 / 9.53, 0.0950, 2.45", "monte-carlo": "100 % stable"}
PAPER_SECTION5_RMS_E1 = 4.55  # [mrad] the paper's section-5 CFB figure (PAPER["section5-cfb"])
ALLOWED_GAP = 5.0  # [%] the tolerance on the section-5 case


def sig(v: float, digits: int = 3) -> str:
    """``v`` to ``digits`` significant digits, trailing zeros kept (2.40, 0.0950, 140)."""
    text = f"{v:#.{digits}g}"
    return text if "e" in text else text.rstrip(".")


def _row(metrics: list[float]) -> str:
    rms, peak, tau, tv = metrics
    return f"{sig(rms)} mrad | {sig(peak)} mrad | {sig(tau)} N m | {sig(tv)} N m/s"


def shipped_table(default: dict[str, list[float]], paper_diverged_at: float | None, mc: list[float]) -> str:
    """The shipped designs on the P15 plant: ``default`` maps robust_link, design_a, design_e and smc to their
    [RMS e1 mrad, max e1 mrad, RMS tau N m, TV N m/s] (:meth:`Sources.row`); the paper's design's divergence
    time [s] (None: it did not diverge); ``mc``: design A's [% stable, p50 mrad, max mrad] over 200 plants."""
    paper = "does not diverge" if paper_diverged_at is None else f"diverges at {paper_diverged_at:g} s"
    return "\n".join([
        "| | RMS e1 | max e1 | RMS tau | torque TV | command |", "|---|---|---|---|---|---|",
        f"| robust_link (the bench's) | {_row(default['robust_link'])} | `flexrt sim config/default.yaml` |",
        f"| design A (reference) | {_row(default['design_a'])} | same |",
        f"| design E (two encoders) | {_row(default['design_e'])} | same (\"Two encoders\") |",
        f"| sliding-mode baseline | {_row(default['smc'])} | same |",
        f"| paper as printed | {paper} | | | | `flexrt sim config/paper.yaml` |",
        f"| design A, 200 plants +/-15 % | {mc[0]:g} % stable, p50 {sig(mc[1])}, max {sig(mc[2])} mrad | | | | "
        "`--monte-carlo 200` |"])


def paper_table(section5_cfb: list[float], section5_smc: list[float], ideal: list[float], quantised: list[float],
                mc: list[float]) -> tuple[str, str]:
    """flexrt beside the paper's own figures (:data:`PAPER`), and the line under the table (the section-5 gap):
    ``section5_cfb`` [RMS e1 mrad, TV], ``section5_smc`` [RMS e1, max e1 mrad, TV], ``ideal`` and ``quantised``
    design A's [RMS e1, max e1 mrad, RMS tau N m, TV], ``mc`` as in :func:`shipped_table`."""
    def full(m: list[float]) -> str:
        return f"{sig(m[0])} / {sig(m[1])} mrad, {sig(m[2])} N m, TV {sig(m[3])}"

    table = "\n".join([
        "| case | flexrt | control-design.md |", "|---|---|---|",
        f"| CFB-delta + ESO 1300, ideal sensing, no delay | {sig(section5_cfb[0])} mrad, TV {sig(section5_cfb[1])} "
        f"| {PAPER['section5-cfb']} |",
        f"| SMC (sign), same | {sig(section5_smc[0], 4)} mrad, {sig(section5_smc[1])} max, TV {sig(section5_smc[2])} "
        f"| {PAPER['section5-smc']} |",
        f"| design A ideal, one-period delay | {full(ideal)} | {PAPER['ideal']} |",
        f"| design A, 2^17 counts/rev + 1 mN m LSB | {full(quantised)} | {PAPER['quantised']} |",
        f"| Monte Carlo 200 plants +/-15 % (design A) | {mc[0]:g} % stable, RMS e1 p50 {sig(mc[1])} mrad, "
        f"max {sig(mc[2])} | {PAPER['monte-carlo']} |"])
    gap = 100 * abs(section5_cfb[0] - PAPER_SECTION5_RMS_E1) / PAPER_SECTION5_RMS_E1
    after = (f"The section-5 case's RMS e1 is {gap:.1f} % from the paper's, "
             f"{'within' if gap <= ALLOWED_GAP else 'beyond'} the {ALLOWED_GAP:g} % the issue allows.")
    return table, after


def write_page(page: Path, sources: Sources, argv: list[str]) -> None:
    """Blocks ``shipped`` and ``paper`` of ``page``, from ``sources`` (:class:`PageError` if a block's markers are
    missing)."""
    command = command_line("benchmarks/reference_figures.py", argv)
    default = {n: sources.row("default_runs", n) for n in ("robust_link", "design_a", "design_e", "smc")}
    paper = sources.paper_runs[1]["paper_cfb"]
    diverged = paper["diverged_at"] if paper["diverged"] else None
    mc = sources.mc_row()
    write_block(page, "shipped", block(shipped_table(default, diverged, mc), command, DETERMINISTIC))
    say_written(page, "shipped")
    table, after = paper_table(sources.row("section5_metrics", "cfb", ("rms_e1", "tv_tau")),
                               sources.row("section5_metrics", "smc", ("rms_e1", "max_e1", "tv_tau")),
                               sources.row("ideal_metrics", "design_a"), default["design_a"], mc)
    write_block(page, "paper", block(table, command, DETERMINISTIC, after))
    say_written(page, "paper")


def doc_text(root: Path, doc: str) -> str:
    """The text a figure is looked for in: ``README.md`` means its "Results" section, ``README.md:all`` the whole
    file, ``docs`` every Markdown page of the docs site (the build's output aside); other documents whole."""
    doc, _, part = doc.partition(":")
    if (root / doc).is_dir():
        pages = sorted(p for p in (root / doc).rglob("*.md") if "_build" not in p.parts and "api" not in p.parts)
        text = "\n".join(p.read_text() for p in pages)
    else:
        text = (root / doc).read_text()
    if doc == RM and part != "all":  # only the "Results" section
        start = text.index("## Results")
        end = text.find("\n## ", start + 1)
        text = text[start:] if end < 0 else text[start:end]
    return re.sub(r"\s+", " ", text)  # a figure's sentence may wrap


def quoted(root: Path, fig: Figure) -> list[str]:
    """The quoted figures (as printed) that ``fig`` names; raises if its text is not there exactly once."""
    hits = re.findall(fig.pattern, doc_text(root, fig.doc))
    if len(hits) != 1:
        raise LookupError(f"{fig.doc}: {len(hits)} matches (want 1) for {fig.pattern!r}")
    return list(hits[0]) if isinstance(hits[0], tuple) else [hits[0]]


def agrees(text: str, value: Any) -> bool:
    """``text`` is ``value`` rounded to the digits it shows (a word such as "stable" must be equal)."""
    if isinstance(value, str):
        return text == value
    q = Decimal(text)
    half = 0.5 * 10.0 ** q.as_tuple().exponent
    return bool(np.isfinite(value)) and abs(float(value) - float(q)) <= half * (1 + 1e-9)


def compare(fig: Figure, sources: Sources, root: Path = ROOT) -> list[tuple[str, Any, bool]]:
    """(quoted, computed, agrees) for each value of ``fig``."""
    texts = quoted(root, fig)
    values = fig.values(sources)
    if len(texts) != len(values):
        raise ValueError(f"{fig.name}: {len(texts)} quoted figures, {len(values)} computed")
    return [(t, v, agrees(t, v)) for t, v in zip(texts, values, strict=True)]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--no-mc", action="store_true", help="skip the 200-plant Monte Carlo figures")
    ap.add_argument("--page", type=Path, help="write the tables into this results page's 'shipped' and 'paper' blocks")
    args = ap.parse_args()
    if args.page is not None and args.no_mc:
        print("reference_figures: --page needs the Monte Carlo (its tables quote it): drop --no-mc", file=sys.stderr)
        return 2
    sources = Sources()
    if args.page is not None:
        try:
            write_page(args.page, sources, sys.argv[1:])
        except PageError as e:
            print(f"reference_figures: {e}", file=sys.stderr)
            return 2
    drifted = 0
    for fig in FIGURES:
        if fig.slow and args.no_mc:
            continue
        rows = compare(fig, sources)
        drifted += sum(not ok for *_, ok in rows)
        print(f"{fig.name} ({fig.doc})")
        for text, value, ok in rows:
            shown = value if isinstance(value, str) else f"{value:.6g}"
            print(f"    {text:>10}  computed {shown:>12}  {'ok' if ok else 'DRIFTED'}")
    print(f"{drifted} drifted figure(s)")
    return 1 if drifted else 0


if __name__ == "__main__":
    sys.exit(main())
