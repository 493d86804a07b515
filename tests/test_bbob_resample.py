"""experiments/bbob_resample.py: the bootstrap interval of an ERT ratio, and a run beside a bbob.py log (the run in
a subprocess: the script turns on jax_enable_x64 for its process)."""

import json
import os
import pathlib
import subprocess
import sys

import pytest

from experiment_scripts import load

ROOT = pathlib.Path(__file__).resolve().parents[1]


def trials(evaluations, successes):
    return [{"evaluations": e, "success": s} for e, s in zip(evaluations, successes)]


def test_the_ratio_is_the_erts_and_the_interval_spans_the_resampled_ratios():
    resample = load("bbob_resample")
    same = trials([100, 200, 300, 400], [True] * 4)
    double = trials([200, 400, 600, 800], [True] * 4)
    assert resample.bootstrap_ratio(double, double)[0] == 1.0
    ratio, low, high = resample.bootstrap_ratio(double, same)
    # ERT 500 against 250; resampling moves each side's mean, so the interval is wide but holds the ratio
    assert ratio == 2.0 and low < 2.0 < high
    constant = trials([500] * 5, [True] * 5)
    assert resample.bootstrap_ratio(constant, trials([250] * 5, [True] * 5)) == (2.0, 2.0, 2.0)
    # a side that fails in every trial has ERT inf: its ratio and its whole interval are inf
    ratio, low, high = resample.bootstrap_ratio(trials([1000] * 3, [False] * 3), constant)
    assert ratio == low == high == float("inf")
    # half the trials fail: ERT = 1000 / 1 hit and the draws with no hit are inf, above every finite ratio
    ratio, low, high = resample.bootstrap_ratio(trials([300, 700], [True, False]), trials([500, 500], [True, True]))
    assert ratio == 2.0 and high == float("inf") and low <= 2.0


def test_the_interval_does_not_depend_on_the_order_of_the_trials_in_the_log():
    resample = load("bbob_resample")
    ours = [{**t, "instance": i} for i, t in enumerate(trials([900, 150, 4000, 300, 2200], [True] * 5), 1)]
    theirs = [{**t, "instance": i} for i, t in enumerate(trials([500, 700, 450, 3100, 800], [True] * 5), 1)]
    in_order = resample.bootstrap_ratio(ours, theirs)
    assert resample.bootstrap_ratio(ours[::-1], theirs[2:] + theirs[:2]) == in_order
    assert in_order[1] < in_order[0] < in_order[2]


def script(*args):
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.run([sys.executable, str(ROOT / "experiments" / "bbob_resample.py"), *args],
                          capture_output=True, text=True, env=env, timeout=600)


@pytest.mark.skipif(not all(__import__("importlib").util.find_spec(m) for m in ("cocoex", "cma")),
                    reason='needs coco-experiment and cma: pip install "evojax_rl[test]"')
def test_new_trials_beside_a_logs_trials(tmp_path):
    log = tmp_path / "results.jsonl"
    logged = [{"evaluations": 400, "success": True, "restarts": 0, "best": 79.48, "solver": s, "dimension": 2,
               "function": 1, "instance": 1, "budget": 1000, "seconds": 1.0} for s in ("bipop", "pycma-bipop")]
    log.write_text("".join(json.dumps(r) + "\n" for r in logged))
    done = script("--function", "1", "--dimension", "2", "--instances", "1", "--seeds", "2",
                  "--budget-multiplier", "500", "--max-restarts", "1", "--include", str(log),
                  "--json", str(tmp_path / "new.json"))
    assert done.returncode == 0, done.stderr[-2000:]
    new = json.loads((tmp_path / "new.json").read_text())
    assert sorted(new) == ["bipop", "pycma-bipop"] and all(len(rows) == 2 for rows in new.values())
    assert all(r["success"] and r["evaluations"] < 1000 for rows in new.values() for r in rows)
    # seeded apart from bbob.py's trials and from each other: two seeds, two different runs
    assert len({r["evaluations"] for r in new["bipop"]}) == 2
    lines = done.stdout.strip().splitlines()[-3:]
    assert lines[0].startswith("f1 2-D, 2 new trials each: bipop ERT ")
    assert lines[1].startswith(f"{log}'s trials: bipop ERT 400 (1/1 hits); pycma-bipop ERT 400 (1/1 hits); "
                               "ratio 1.00")
    assert lines[2].startswith("pooled: bipop ERT ") and "(3/3 hits)" in lines[2]


def test_bad_arguments_are_refused_naming_them(tmp_path):
    done = script("--function", "25", "--dimension", "2")
    assert done.returncode == 2 and "--function must be a bbob function 1-24, got 25" in done.stderr
    done = script("--function", "1", "--dimension", "7")
    assert done.returncode == 2 and "--dimension: cocoex's bbob suite has dimensions (2, 3, 5, 10, 20, 40), got 7" \
        in done.stderr
    done = script("--function", "1", "--dimension", "2", "--pop-size", "1")
    assert done.returncode == 2 and "--pop-size must be >= 2, got 1" in done.stderr
    done = script("--function", "1", "--dimension", "2", "--include", str(tmp_path / "none.jsonl"))
    assert done.returncode == 2 and f"--include: no such file {tmp_path / 'none.jsonl'}" in done.stderr
