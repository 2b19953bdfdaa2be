"""The tables the benchmark scripts write into the results pages, made from small synthetic results: each table
function's text, and the deterministic pages' tables still matching the patterns the figure check reads."""

from __future__ import annotations

import math
import re
import statistics
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from benchmarks import (
    bench_core,
    bench_cycle,
    bench_periodic,
    bench_recorder,
    bench_sim_mc,
    bench_stop_latency,
    bench_trial,
    margins_table,
    reference_figures,
)
from flexrt.config import load_config

ROOT = Path(__file__).resolve().parents[2]
BLOCK = re.compile(r"<!-- measured: ([\w-]+) -->\n(.*?)<!-- /measured: \1 -->", re.S)


def rows_of(table: str) -> list[list[str]]:
    """The cells of each row of a Markdown table (the header's separator left out)."""
    return [[c.strip() for c in line.strip().strip("|").split("|")] for line in table.splitlines()
            if line.startswith("|") and not set(line) <= set("|-")]


def test_the_margins_table_has_the_pages_columns_and_says_met_missed_and_unstable() -> None:
    base: dict[str, Any] = {"requirements": 5, "gain_db": [-7.37, 3.56], "delay_margin": 5.17,
                            "worst_corner_rms_e1": 3.697e-3, "tv_tau": 2.4}
    rows = {"robust_link": {**base, "missed": []},
            "design_a": {**base, "missed": ["R1", "R2", "R3", "R4", "R5"], "gain_db": [-8.97, 0.753]},
            "other": {**base, "missed": ["R2", "R4"], "gain_db": None, "delay_margin": math.inf,
                      "worst_corner_rms_e1": math.inf}}
    table = margins_table.shipped_table(rows, 1000.0, "P15", margins_table.LABELS)
    head, *lines = rows_of(table)
    assert head == ["design (1 kHz, P15)", "R1-R5", "gain margin down / up", "delay margin",
                    "worst +/-15 % corner RMS e1", "TV"]
    assert lines[0] == ["robust_link (link encoder)", "met", "-7.4 / +3.6 dB", "5.17 periods", "3.70 mrad",
                        "2.40 N m/s"]
    assert lines[1][:3] == ["design A (reference)", "all five missed", "-9.0 / +0.75 dB"]
    assert lines[2] == ["other", "missed R2 R4", "none / none dB", "> 20 periods", "a corner unstable", "2.40 N m/s"]
    assert rows_of(margins_table.shipped_table({}, 500.0, "P15", {}))[0][0] == "design (500 Hz, P15)"


def test_the_shipped_configs_true_plant_is_named_p15() -> None:
    cfg = load_config(ROOT / "config" / "default.yaml")
    assert margins_table.plant_label(cfg) == "P15"
    other = type(cfg.plant)(**{**cfg.plant.__dict__, "perturbation": {"I": 0.1, "J": 0.0, "K": 0.0, "MgL": 0.0}})
    assert margins_table.plant_label(type(cfg)(**{**cfg.__dict__, "plant": other})) == "I +10% J +0% K +0% MgL +0%"


def test_significant_digits_keep_trailing_zeros() -> None:
    sig = reference_figures.sig
    assert [sig(2.4), sig(140.22), sig(0.094998), sig(28.6), sig(17.149, 4)] == ["2.40", "140", "0.0950", "28.6",
                                                                                  "17.15"]


def reference_tables(section5_rms: float = 4.65) -> tuple[str, str, str]:
    default = {"robust_link": [3.658, 8.26, 0.09491, 2.381], "design_a": [4.817, 9.59, 0.095, 2.4],
               "design_e": [0.627, 1.72, 0.095, 2.37], "smc": [28.6, 46.0, 0.219, 140.2]}
    mc = [100.0, 4.5265, 4.81019]
    shipped = reference_figures.shipped_table(default, 0.003, mc)
    paper, after = reference_figures.paper_table([section5_rms, 0.153], [17.149, 31.1, 267.0],
                                                 [4.81, 9.36, 0.0949, 0.15], default["design_a"], mc)
    return shipped, paper, after


def test_the_reference_tables_are_what_the_figure_check_reads(tmp_path: Path) -> None:
    """Written into a page, the generated tables hold each figure the check looks for on reference.md, once, with
    the digits the generator printed."""
    shipped, paper, after = reference_tables()
    page = tmp_path / reference_figures.RP
    page.parent.mkdir(parents=True)
    page.write_text(f"# R\n\n{shipped}\n\n{paper}\n\n{after}\n")
    found = {f.name: reference_figures.quoted(tmp_path, f) for f in reference_figures.FIGURES
             if f.doc == reference_figures.RP or (f.doc == reference_figures.DM and "section5" in f.name)}
    assert found == {
        "results-robust-link": ["3.66", "8.26", "0.0949", "2.38"],
        "results-design-a": ["4.82", "9.59", "0.0950", "2.40"],
        "results-design-e": ["0.627", "1.72", "0.0950", "2.37"], "results-smc": ["28.6", "46.0", "0.219", "140"],
        "results-paper": ["0.003"], "results-monte-carlo": ["100", "4.53", "4.81"],
        "design-section5-cfb": ["4.65", "0.153"], "design-section5-smc": ["17.15", "31.1", "267"]}
    for name in ("design-a-ideal", "design-a-quantised", "design-monte-carlo"):
        fig = next(f for f in reference_figures.FIGURES if f.name == name)
        assert re.findall(fig.pattern, re.sub(r"\s+", " ", paper)), name
    assert "| 4.81 / 9.36, 0.0949, 0.150 |" in paper  # the paper's own column, as printed there


def test_the_section5_gap_line_says_within_or_beyond_the_allowed_gap() -> None:
    assert reference_tables(4.65)[2] == "The section-5 case's RMS e1 is 2.2 % from the paper's, within the 5 % the " \
                                        "issue allows."
    assert "9.9 % from the paper's, beyond the 5 %" in reference_tables(5.0)[2]


def test_the_core_table_gives_each_controllers_step_and_simulations() -> None:
    steps = {"design_a": [float(v) for v in range(1, 101)], "smc": [2.0] * 10}
    table, after = bench_core.core_table(steps, {("design_a", 4): 0.61, ("design_a", 20): 2.345, ("smc", 4): 0.5},
                                         (200, 10.0, 2, 12.34))
    head, a, s = rows_of(table)
    assert head[2] == "one 10 s simulation, substeps 4 / 20 [s]"
    assert a == ["design_a", "50.50 / 100.00", "0.61 / 2.35"] and s == ["smc", "2.00 / 2.00", "0.50 / -"]
    assert after == "Monte Carlo 200 x 10 s (+/-15 %), 2 controllers: 12.3 s wall."
    assert bench_core.core_table(steps, {}, (0, 10.0, 2, 0.0))[1] == ""


def test_the_trial_table_gives_medians_ranges_and_the_monte_carlo() -> None:
    f = {"controller": "design_a", "plants": 17, "duration": 10.0, "threads": 2, "first_call": 0.5,
         "trial_wall": [0.4, 0.34, 0.36], "trial_cpu": [0.45], "check": {True: (0.1, 0.2), False: (1.5, 1.4)},
         "step_us": 2.04}
    lines = rows_of(bench_trial.trial_table(f))
    assert lines[2] == ["one trial of design_a (17 plants x 10 s, 2 threads), median (range) of 3",
                        "0.360 (0.340-0.400)", "0.450"]
    assert [r[1] for r in lines[3:5]] == ["1.500", "0.100"] and "pure Python" in lines[3][0]
    assert lines[-1] == ["compiled loop, one thread, per plant and sample", "", "2.04 us"]
    assert not any("Monte Carlo" in r[0] for r in lines)
    mc = rows_of(bench_trial.trial_table({**f, "mc": (200, 4, 5.3, 8.4)}))[-2]
    assert mc[1:] == ["5.30", "8.40"] and "4 controllers" in mc[0]


def test_the_sim_mc_table_gives_best_and_median_and_the_parts() -> None:
    series = [("cold", str(ROOT / ".venv" / "bin" / "flexrt"), [34.0, 33.0], [24.0, 24.5]),
              ("warm", "/elsewhere/flexrt", [7.2, 11.2, 12.0], [12.0, 12.5, 11.9])]
    table = bench_sim_mc.sim_mc_table(series, [("imports", 0.6, 0.61), ("compiled loop", 8.7, 4.5)])
    cold, warm = rows_of(table)[1:3]
    assert cold == ["cold", "`.venv/bin/flexrt`", "2", "33.00 / 33.50", "24.00 / 24.25"]
    assert warm == ["warm", "`/elsewhere/flexrt`", "3", "7.20 / 11.20", "11.90 / 12.00"]
    assert "| compiled loop | 8.70 | 4.50 |" in table
    assert "part" not in bench_sim_mc.sim_mc_table(series, [])


def test_the_cycle_table_gives_percentiles_and_heap_growth() -> None:
    ts = sorted(float(v) for v in range(1, 201))
    (row,) = rows_of(bench_cycle.cycle_table([("compact", "zero law", ts, 0)]))[1:]
    assert row == ["compact", "zero law", "100.50", "199.00", "200.00", "0 B over 200"]


def test_the_zero_law_answers_the_loops_reference_watchdog() -> None:
    z = bench_cycle.ZeroStep()
    assert z(3, 0.1, None) == 0.0 and z.reference_at(7)[0] == 0.0 and not z.uses_motor


def test_periodic_lateness_finds_the_grid_and_the_skipped_points() -> None:
    period = 1e-3
    k = np.array([i for i in range(1000) if i not in (10, 500, 501)], dtype=float)
    late = np.where(k % 100 == 0, 400e-6, 20e-6)  # most frames 20 us late, one in a hundred 400 us
    stamps = list(5.0 + k * period + late)
    late_us, skipped = bench_periodic.lateness(stamps, period)
    assert skipped == 3
    assert statistics.median(late_us) == pytest.approx(0.0, abs=1.0)  # the on-time cluster defines the grid
    assert late_us.max() == pytest.approx(380.0, abs=1.0)
    run = bench_periodic.Lateness("hub", period, 1.0, late_us, skipped)
    (row,) = rows_of(bench_periodic.periodic_table([run]))[1:]
    assert row[:5] == ["hub", "1 ms", "1 s", "997", "3 (0.3 %)"] and row[6] == "380 us"
    slow = bench_periodic.Lateness("stock server", 0.01, 10.0, np.array([42.0, 1900.0, 5300.0]), 0)
    assert rows_of(bench_periodic.periodic_table([slow]))[1][6] == "5.3 ms"


def test_the_stop_table_gives_each_signal_and_all_and_the_runs_without_a_delay() -> None:
    runs = [("INT", 0.001, True, 0.0, "interrupted"), ("TERM", 0.002, True, 0.0, "terminated"),
            ("INT", 0.003, False, 0.1, "interrupted"), ("TERM", None, False, None, "completed")]
    table = bench_stop_latency.stop_table(runs)
    rows = rows_of(table)
    assert rows[1] == ["SIGINT", "2", "1 of 2", "2.00 / 2.80 / 3.00"]
    assert rows[2] == ["SIGTERM", "2", "1 of 2", "2.00 / 2.00 / 2.00"]
    assert rows[3][:3] == ["all", "4", "2 of 4"]
    assert "Runs without a delay ended by themselves: completed." in table
    only = rows_of(bench_stop_latency.stop_table([("INT", None, False, None, "")]))
    assert len(only) == 2 and only[1][3].startswith("- (no run reached torque 0")


def test_the_recorder_table_gives_the_flushes_and_the_cycles() -> None:
    table = bench_recorder.recorder_table({"controller's records, 50 rows": (6450, [4.7, 5.1, 24.0])},
                                          {False: [26.0, 26.3], True: [26.1, 26.4]}, {False: 320, True: 0}, 20000)
    flush, off, on = rows_of(table)[1:]
    assert flush == ["one flush of the controller's records, 50 rows (6.45 kB)", "5.10", "24.00", "24.00", ""]
    assert off[-1] == "320 B over 20000 cycles" and on[0].endswith("streaming on") and on[-1] == "0 B over 20000 cycles"


@pytest.mark.parametrize("page", ["designs.md", "reference.md", "performance.md"])
def test_each_block_regenerates_into_the_page_it_is_on(page: str) -> None:
    blocks = BLOCK.findall((ROOT / "docs" / "results" / page).read_text())
    assert blocks
    for name, inner in blocks:
        command = re.search(r"\*\*Regenerate\*\* `([^`]+)`", inner)
        assert command is not None and command.group(1).endswith(f"--page docs/results/{page}"), (page, name)
