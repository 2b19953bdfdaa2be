"""``flexrt tune`` as a user runs it: outputs, reproducible with --seed, resumed after a stop, picks, and one-line
errors. Each study is a few trials of 0.15 s (tiny_config) in a real process."""

from __future__ import annotations

import csv
import json
import signal
import subprocess
import time
from pathlib import Path

import yaml

from flexrt.config import load_config
from tests.tune.conftest import trials_of, tune_cmd, tune_here

STUDY = "default-design_a"


def _params(storage: Path) -> list[dict[str, float]]:
    return [t.params for t in sorted(trials_of(str(storage), STUDY), key=lambda t: t.number)]


def test_a_study_writes_its_front_and_a_tuned_config_and_the_same_seed_gives_the_same_designs(
        tiny_config: Path, tmp_path: Path) -> None:
    out = tmp_path / "a"
    code, _, err = tune_here(tiny_config, "--trials", "3", "--out", str(out), "--seed", "11")
    assert code == 0, err
    for name in ("pareto.csv", "pareto.md", "pareto.png", "tuned.yaml", "study.json", "study.log"):
        assert (out / name).is_file(), name
    summary = json.loads((out / "study.json").read_text())
    assert summary["trials"]["complete"] == 3 and summary["ran_now"] == [3]
    # the first trial is design A itself (the configured design), feasible on every corner
    first = min(trials_of(str(out / "study.log"), STUDY), key=lambda t: t.number)
    assert first.params["k1"] == 53.1 and first.params["observer.radius"] == 400.0
    assert all(v <= 0 for v in first.constraints.values())
    tuned = load_config(out / "tuned.yaml")
    picked = summary["picked"]["params"]
    cc = tuned.controllers["design_a"]
    assert cc.k == tuple(picked[f"k{i}"] for i in range(1, 5)) and cc.filter.wn == picked["filter.wn"]
    assert tuned.hil_controller() == "design_a"
    rows = list(csv.DictReader((out / "pareto.csv").read_text().splitlines()))
    assert summary["picked"]["trial"] in [int(r["trial"]) for r in rows]
    for name, seed in (("b", "11"), ("c", "12")):
        assert tune_here(tiny_config, "--trials", "3", "--out", str(tmp_path / name), "--seed", seed)[0] == 0
    assert _params(tmp_path / "a" / "study.log") == _params(tmp_path / "b" / "study.log")
    assert _params(tmp_path / "c" / "study.log")[1:] != _params(tmp_path / "a" / "study.log")[1:]


def test_re_running_resumes_the_study_to_the_new_total(tiny_config: Path, tmp_path: Path) -> None:
    out = tmp_path / "out"
    assert tune_here(tiny_config, "--trials", "2", "--out", str(out))[0] == 0
    before = _params(out / "study.log")
    assert tune_here(tiny_config, "--trials", "4", "--out", str(out))[0] == 0
    after = _params(out / "study.log")
    assert len(after) == 4 and after[:2] == before
    assert json.loads((out / "study.json").read_text())["ran_now"] == [2]
    # done: no new trial, the report again
    assert tune_here(tiny_config, "--trials", "4", "--out", str(out))[0] == 0
    assert json.loads((out / "study.json").read_text())["ran_now"] == [0]


def test_an_interrupted_study_resumes_where_it_stopped(tiny_config: Path, tmp_path: Path) -> None:
    out = tmp_path / "out"
    proc = subprocess.Popen([*tune_cmd(tiny_config, "--trials", "1000", "--out", str(out))], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    log = out / "study.log"
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and not (log.is_file() and len(_complete(log)) >= 2):
            time.sleep(0.3)
        proc.send_signal(signal.SIGTERM)  # as Ctrl-C (SIGINT), which a background shell's children ignore
        _, err = proc.communicate(timeout=60)
    finally:  # never a worker left behind, whatever failed
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 130 and err.strip().splitlines() == ["flexrt tune: interrupted"], err
    trials = trials_of(str(log), STUDY)
    assert not [t for t in trials if t.state.name == "RUNNING"]  # the interrupted trial is marked failed
    done = len(_complete(log))
    assert tune_here(tiny_config, "--trials", str(done + 2), "--out", str(out))[0] == 0
    assert len(_complete(log)) == done + 2


def _complete(log: Path) -> list[object]:
    return [t for t in trials_of(str(log), STUDY) if t.state.name == "COMPLETE"]


def test_pick_variants_write_the_picked_design(tiny_config: Path, tmp_path: Path) -> None:
    out = tmp_path / "out"
    assert tune_here(tiny_config, "--trials", "5", "--out", str(out), "--pick", "min-e1")[0] == 0
    rows = list(csv.DictReader((out / "pareto.csv").read_text().splitlines()))
    e1 = {int(r["trial"]): float(r["rms_e1_mrad"]) for r in rows}
    tv = {int(r["trial"]): float(r["tv_Nm_s"]) for r in rows}
    assert json.loads((out / "study.json").read_text())["picked"]["trial"] == min(e1, key=e1.get)
    bound = max(tv.values()) + 1.0
    assert tune_here(tiny_config, "--trials", "5", "--out", str(out), "--pick", "max-tv", str(bound))[0] == 0
    s = json.loads((out / "study.json").read_text())
    assert s["pick"] == f"max-tv {bound:g}" and s["picked"]["trial"] == min(e1, key=e1.get)
    code, _, err = tune_here(tiny_config, "--trials", "5", "--out", str(out), "--pick", "max-tv", "1e-6")
    assert code == 1 and err.startswith("flexrt tune: --pick max-tv 1e-06: no feasible design"), err
    assert tune_here(tiny_config, "--trials", "5", "--out", str(out), "--pick", "knee")[0] == 0
    header = (out / "tuned.yaml").read_text().splitlines()[0]
    assert header.startswith("# flexrt tune: controller design_a, trial ") and "(knee)" in header
    assert yaml.safe_load((out / "tuned.yaml").read_text())["controllers"]["design_a"]["kind"] == "cfb_delta"


def test_user_mistakes_are_one_line(tiny_config: Path, tmp_path: Path) -> None:
    cases = {
        ("--storage", "postgresql://nobody@127.0.0.1:1/none"): "flexrt tune: --storage postgresql://nobody@127.0.0.1:1"
                                                              "/none: cannot open (",
        ("--storage", "redis://x:1"): "flexrt tune: --storage redis://x:1: unknown scheme 'redis'",
        ("--storage", "postgresql://u:secret@127.0.0.1:1/db"): "flexrt tune: --storage postgresql://u:***@127.0.0.1:1",
        ("--storage", "grpc://host"): "flexrt tune: --storage grpc://host: expected grpc://HOST:PORT",
        ("--storage", str(tmp_path)): f"flexrt tune: --storage {tmp_path}: is a folder",
        ("--pick", "best"): "flexrt tune: --pick: must be knee, min-e1 or max-tv X, got 'best'",
        ("--pick", "max-tv"): "flexrt tune: --pick max-tv: needs the TV bound X",
        ("--controller", "nope"): "flexrt tune: --controller: names no controller (have: design_a, design_e, "
                                  "robust_link, robust_dual, smc)",
        ("--workers", "0"): "flexrt tune: --workers: must be in [1, 256] processes, got 0",
    }
    for args, start in cases.items():
        code, _, err = tune_here(tiny_config, "--trials", "2", "--out", str(tmp_path / "o"), *args)
        lines = err.strip().splitlines()
        assert code != 0 and len(lines) == 1 and lines[0].startswith(start), (args, err)
        assert "secret" not in err
    # a study made for another controller is not resumed with this one
    assert tune_here(tiny_config, "--trials", "1", "--out", str(tmp_path / "s"), "--study", "x")[0] == 0
    code, _, err = tune_here(tiny_config, "--trials", "2", "--out", str(tmp_path / "s"), "--study", "x",
                             "--controller", "smc")
    assert code == 2 and err.startswith("flexrt tune: --study x: made for controller 'design_a'"), err
