"""The results pages' tables as functions of the benches' outputs (run folders, ``identify.json``, ``study.json``):
each script's table from small made-up outputs, and a script's ``--page`` writing its block."""

from __future__ import annotations

import json
import re
import sys
from pathlib import Path
from typing import Any

import pytest

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "benchmarks"))
sys.path.insert(0, str(ROOT))
import commission  # noqa: E402
import identify_bench  # noqa: E402
import profile_bench  # noqa: E402
import stale_check  # noqa: E402
import stamp_bench  # noqa: E402
import tune_bench  # noqa: E402
import two_encoder_bench  # noqa: E402

from flexrt.config import load_config  # noqa: E402


def _metrics(bench: dict[str, float], offline: dict[str, float], rel: float | None = None) -> dict[str, Any]:
    cmp = {"rms_e1_bench": bench["rms_e1"], "rms_e1_offline": offline["rms_e1"],
           "rms_e1_relative_difference": bench["rms_e1"] / offline["rms_e1"] - 1 if rel is None else rel}
    return {"controllers": {"design_a": bench}, "offline": {"design_a": offline}, "comparison": cmp}


def _run_folder(path: Path, metrics: dict[str, Any] | None, timing: dict[str, Any] | None) -> Path:
    path.mkdir(parents=True)
    if metrics is not None:
        (path / "metrics.json").write_text(json.dumps(metrics))
    if timing is not None:
        (path / "timing.json").write_text(json.dumps(timing))
    return path


OFFLINE = {"rms_e1": 4.0e-3, "tv_tau": 2.0, "rms_err_x2": 0.01, "rms_err_x3": 1e-4, "rms_err_x4": 0.02,
           "rms_err_lumped_d": 2.0}


def _bench(factor: float) -> dict[str, float]:
    return {k: v * factor for k, v in OFFLINE.items()}


# -- stamp_bench


def test_the_stamp_table_gives_the_median_offset_error_of_each_stamped_variant_only() -> None:
    def told(mean: float, std: float, iqr: float) -> dict[str, dict[str, float]]:
        return {"told": {"mean": mean, "offset_std": std, "iqr_std": iqr, "p99": 0.0},
                "sync_echo": {"mean": 9.0, "offset_std": 9.0, "iqr_std": 9.0, "p99": 9.0}}

    table = stamp_bench.source_table({
        "none": [told(5.0, 5.0, 5.0)],  # no stamps: nothing told, no row even if the dict had one
        "sync_echo": [told(-3.0, 1.0, 0.5), told(-2.0, 2.0, 0.6), told(-9.0, 40.0, 0.7)],
        "drive+delay": [told(0.1, 0.4, 0.3)],
        "sync_send": [{}],  # a run without a told entry: no row
    })
    lines = table.splitlines()
    assert len(lines) == 4 and "mean / std / iqr-std [us]" in lines[0]
    assert lines[2] == ("| `sync_echo` | none | the bus stamp of the SYNC's own echo (`receive_own_messages`) | 3 "
                        "| -3.0 / 2.0 / 0.6 |")  # medians: a stalled run's 40 us std does not move it
    assert lines[3].startswith("| `drive` | U(0, 100 us) | the drive's own 0x1013") and lines[3].endswith(
        "| 1 | 0.1 / 0.4 / 0.3 |")
    assert "no stamps" not in table and "`sync_send`" not in table


def test_the_ratio_table_has_the_medians_of_bench_over_offline_and_the_stopped_runs(tmp_path: Path) -> None:
    runs = [_run_folder(tmp_path / f"sync_echo-{i}", _metrics(_bench(f), OFFLINE), None)
            for i, f in enumerate((1.1, 1.2, 3.0))]
    figs = {"sync_echo": [stamp_bench.figures(r) for r in runs], "none+delay": []}
    table = stamp_bench.ratio_table(figs, {"sync_echo": 2, "none+delay": 3})
    lines = table.splitlines()
    assert lines[2] == ("| `sync_echo` (default) | 3 (2) | 1.20x | 1.20x | 1.20x | 1.20x | 1.20x (2.40 N m/s) "
                        "| 1.20x |")
    assert lines[3] == "| no stamps, extra latch delay U(0, 100 us) | 0 (3) | - | - | - | - | - | - |"
    assert stamp_bench.offline_line(figs).startswith("Offline (each run's `flexrt sim` of its config; medians): "
                                                     "rms_err_x2 0.0100 rad/s, x4 0.0200 rad/s, lumped 2.00")
    assert "RMS e1 4.00 mrad" in stamp_bench.offline_line(figs)
    assert stamp_bench.offline_line({"none": []}) == "No run completed."


def test_stamp_bench_writes_its_block_and_refuses_a_page_without_it(tmp_path: Path,
                                                                     capsys: pytest.CaptureFixture[str]) -> None:
    page = tmp_path / "bench.md"
    page.write_text("# B\n\nprose\n<!-- measured: stamps -->\nold\n<!-- /measured: stamps -->\nafter\n")
    assert stamp_bench.main(["--page", str(page)]) == 0
    text = page.read_text()
    assert "old" not in text and text.endswith("<!-- /measured: stamps -->\nafter\n")
    assert f"**Regenerate** `python benchmarks/stamp_bench.py --page {page}`" in text
    assert "| `sensing.timestamps` |" in text and "| bench | runs (stopped) |" in text and "No run completed." in text
    bare = tmp_path / "bare.md"
    bare.write_text("# B\n")
    assert stamp_bench.main(["--page", str(bare)]) == 2
    assert "no '<!-- measured: stamps -->'" in capsys.readouterr().err and bare.read_text() == "# B\n"


# -- stale_check


def test_the_stale_table_has_a_line_per_checked_run() -> None:
    c = {"used": 19979, "stale_used": 0, "rated": 0, "gap_step": 0.042, "offline_max_step": 0.046,
         "rms_e1_diff_pct": -0.43, "ratios": {"rms_err_x2": 1.054, "rms_err_x4": 1.06, "rms_err_lumped_d": 1.061,
                                              "tv_tau": 1.07}, "end": "completed", "missed_fraction": 0.00105,
         "s2c_p50": 175.2, "s2c_p99": 246.0}
    stopped = c | {"end": "stopped | stall", "ratios": {}, "missed_fraction": None, "s2c_p50": None, "stale_used": 3}
    lines = stale_check.stale_table([c, stopped]).splitlines()
    assert lines[2] == ("| 1 | completed | 0.10 % | -0.4 % | 1.05x / 1.06x / 1.06x | 1.07x | 0 of 19979 | 0 "
                        "| 42.0 / 46.0 | 175 / 246 |")
    assert lines[3] == "| 2 | stopped / stall | - | -0.4 % | - / - / - | - | 3 of 19979 | 0 | 42.0 / 46.0 | - |"


# -- profile_bench


def test_the_profile_table_has_a_line_per_run_and_the_refusal_in_one_cell() -> None:
    run = {"exit": 0, "end": "completed", "rms_bench": 4.834e-3, "rms_offline": 4.808e-3, "rel": 0.0054,
           "missed": 39, "cycles": 10000, "skipped": 2}
    stalled = {"exit": 1, "end": "stopped | host stall", "rms_bench": None, "rms_offline": None, "rel": None,
               "missed": None}
    rows = [profile_bench.Row("maxon-epos4", 0, "ok", [run, stalled]),
            profile_bench.Row("technosoft-ipos", 2, "cyclic synchronous torque not supported | bit 9 clear")]
    lines = profile_bench.profile_table(rows).splitlines()
    assert lines[2] == "| maxon-epos4 | 0 | 1 | 0 / completed | 4.834 mrad | 4.808 mrad | +0.5 % | 39 = 0.39 % (2) |"
    assert lines[3] == "|  |  | 2 | 1 / stopped / host stall | - | - | - | - |"
    assert lines[4].startswith("| technosoft-ipos | 2: cyclic synchronous torque not supported \\| bit 9 clear |")
    assert len(lines) == 5 and all(len(re.split(r"(?<!\\)\|", line)) == 10 for line in lines)  # 8 cells each


# -- two_encoder_bench


def test_the_two_encoder_table_reads_each_run_folder(tmp_path: Path) -> None:
    timing = {"completed": True, "end": "completed", "missed_fraction": 0.0019,
              "sample_to_command_us": {"p50": 105.4, "p99": 259.0}}
    one = _run_folder(tmp_path / "a", _metrics(_bench(1.002) | {"tv_tau": 2.22, "rms_err_x2": 0.0118}, OFFLINE),
                      timing)
    stalled = _run_folder(tmp_path / "b", None, {"completed": False, "end": "host stall of 100 ms | EMCY 0x8250"})
    f = two_encoder_bench.run_figures(one)
    assert f["ratios"]["tv_tau"] == pytest.approx(1.11) and f["end"] == "completed"
    rows = [("config/two_encoder.yaml", f), ("config/two_encoder.yaml", two_encoder_bench.run_figures(stalled)),
            ("config/two_encoder_500hz.yaml", two_encoder_bench.run_figures(tmp_path / "missing"))]
    lines = two_encoder_bench.encoder_table(rows, 20.0).splitlines()
    assert lines[2] == ("| `flexrt hil config/two_encoder.yaml --duration 20` | completed | 0.19 % | 4.008 / 4.000 "
                        "(**+0.2 %**) | 1.11x | 1.18x / 1.00x / 1.00x | 105 / 259 |")
    assert lines[3] == "| same, again | host stall of 100 ms \\| EMCY 0x8250 | - | - | - | - / - / - | - |"
    assert lines[4].startswith("| `flexrt hil config/two_encoder_500hz.yaml --duration 20` | no timing.json |")


# -- identify_bench


def _ident(true: dict[str, float], errors: dict[str, float], confidence: str = "identified",
           runs: int = 1, used: float = 24.0) -> dict[str, Any]:
    return {"identified": confidence == "identified",
            "parameters": {k: {"value": v * (1 + errors.get(k, 0.0)), "relative_std": 0.005,
                               "confidence": confidence if k == "a2" else "identified"} for k, v in true.items()},
            "excitation": {"seconds_planned": 24.0, "seconds_used": used, "runs": runs, "rate_hz": 1000.0},
            "link_range_rad": [-0.2, 0.18], "validation": {"fit_deflection_percent": 94.9,
                                                           "fit_motor_torque_percent": 99.2}}


def test_identification_is_judged_against_the_plant_the_emulator_plays() -> None:
    plant = load_config(ROOT / "config" / "default.yaml").plant
    true = identify_bench.truth(ROOT / "config" / "default.yaml")
    assert true["I"] == pytest.approx(plant.I * (1 + plant.perturbation["I"]))
    assert true["MgL"] == pytest.approx(plant.M * plant.g * plant.L * (1 + plant.perturbation["MgL"]))
    assert true["a1"] == plant.a1 and set(true) == set(identify_bench.PARAMS)
    runs = [(_ident(true, {"I": 0.0052, "K": -0.0094}), 32.04),
            (_ident(true, {}, confidence="low confidence", runs=3, used=22.2), 47.0)]
    lines = identify_bench.identify_table(runs, true).splitlines()
    assert lines[0] == "| run | I | J | K | MgL | a1 | a2 | wall |"
    assert lines[2] == "| 1 | +0.52 % | +0.00 % | -0.94 % | +0.00 % | +0.00 % | +0.00 % | 32.0 s (1 run) |"
    assert lines[3].endswith("| 47.0 s (3 runs, 22.2 of 24 s used) |")
    summary = identify_bench.identify_summary(runs)
    assert summary.startswith("Every parameter reported identified in 1 of 2 runs; relative std I 0.50 %")
    assert "22.2-24.0 s of excitation used at 1 kHz" in summary and "[-0.20, 0.18] rad" in summary


# -- tune_bench


STUDY = {"trials": {"complete": 300, "fail": 0}, "ran_now": [138, 162], "wall_s": 2202.0, "feasible": 169,
         "front_size": 10, "seed": 1, "search_duration": 10.0, "pick": "knee",
         "picked": {"trial": 200, "rms_e1": 3.3e-3, "tv": 0.401, "params": {"kappa": 0.0032, "k": [37.74, 51.58]},
                    "figures": {"radius_worst": 0.99191, "diverged": 0.0, "worst_corner_rms_e1": 3.32e-3}},
         "references": {"design_a": {"rms_e1": 4.817e-3, "tv": 2.399, "radius_worst": 0.9859, "diverged": 0.0},
                        "broken": {"rms_e1": float("inf"), "tv": float("inf"), "radius_worst": 1.2,
                                   "diverged": -1.0}}}


def test_the_tune_table_has_the_start_the_pick_and_the_references() -> None:
    check = {"controllers": {"paper": {"closed_loop_radius": {"nominal": 1.0, "worst_corner": 1.0104}}}}
    sim = {"controllers": {"paper": {"diverged_at": 4.09, "rms_e1": None, "tv_tau": None}}}
    start = tune_bench.start_figures(check, sim)
    lines = tune_bench.tune_table(start, STUDY).splitlines()
    assert lines[2] == "| start: `paper` of the config | diverges at 4.09 s | - | 1.0104 | - |"
    assert lines[3] == "| tuned: trial 200 (knee) | **3.300** | **0.401** | 0.9919 | 0 |"
    assert lines[4] == "| reference `design_a` (`tune.compare`) | 4.817 | 2.399 | 0.9859 | 0 |"
    assert lines[5] == "| reference `broken` (`tune.compare`) | - | - | 1.2000 | not simulated |"
    running = tune_bench.start_figures(check, {"controllers": {"paper": {"diverged_at": None, "rms_e1": 4.4e-2,
                                                                          "tv_tau": 3.0}}})
    assert "| 44.000 | 3.000 | 1.0104 |" in tune_bench.tune_table(running, STUDY)
    summary = tune_bench.tune_summary(STUDY)
    assert summary.startswith("300 complete trials (138 + 162 by the 2 workers) in 36.7 min, 169 feasible, a front "
                              "of 10; seed 1, 10 s per trial.")
    assert "kappa 0.0032, k [37.74, 51.58]" in summary and summary.endswith("worst-corner RMS e1 3.320 mrad.")


# -- commission


def test_the_commissioning_table_follows_the_steps_and_compares_the_bench_with_the_tuned_simulation() -> None:
    true = {"I": 1.0, "J": 2.0, "K": 3.0, "MgL": 4.0}
    r: dict[str, Any] = {
        "identified": {"I": 1.0054, "J": 2.002, "K": 3.0126, "MgL": 4.0232}, "truth": true,
        "excitation": {"seconds_used": 24.0, "runs": 1},
        "study": {"trials": {"complete": 150}, "ran_now": [70, 80], "feasible": 73, "front_size": 10,
                  "pick": "max-tv 2.4", "picked": {"trial": 103, "rms_e1": 3.734e-3, "tv": 2.305,
                                                   "figures": {"radius_worst": 0.99191}}},
        "check": {"observer_radius": 0.862, "closed_loop_radius": {"nominal": 0.972, "worst_corner": 0.992},
                  "worst_corner": {"I": 0.15, "J": -0.15}, "stable": True},
        "sim": {"rms_e1": 3.734e-3, "tv_tau": 2.305},
        "hil": {"rms_e1_bench": 3.709e-3, "rms_e1_offline": 3.722e-3},
        "timing": {"completed": True, "missed": 23, "cycles": 19978}, "duration": 19.978}
    lines = commission.commission_table(r).splitlines()
    assert lines[2] == "| identify (24 s of excitation, 1 run(s)) | I +0.54 %, J +0.10 %, K +0.42 %, MgL +0.58 % |"
    assert lines[3].startswith("| tune, 150 trials, 2 workers | 73 feasible, front of 10; picked trial 103 "
                               "(max-tv 2.4): RMS e1 3.734 mrad at TV 2.305 N m/s, worst-corner radius 0.9919 |")
    assert "observer 0.862, loop 0.972 nominal / 0.992 worst corner (I +15, J -15 %): stable" in lines[4]
    assert lines[6] == ("| hil, the true arm (19.98 s) | 3.709 mrad (offline on the true arm 3.722), 23 of 19978 "
                        "samples missed |")
    assert lines[7] == "| **bench vs the tuned simulation** | **-0.7 %** (target: within 10 %) |"
    failed = commission.commission_table({"identified": r["identified"], "truth": true, "tune_error": "exit 1"})
    assert failed.splitlines()[-1] == "| tune | exit 1 |" and "bench vs" not in failed
