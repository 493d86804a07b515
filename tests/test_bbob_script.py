"""experiments/bbob.py on cocoex's bbob suite: trials, COCO's folders, resuming, the table (in a subprocess:
the script turns on jax_enable_x64 for its process)."""

import json
import os
import pathlib
import subprocess
import sys

import pytest

pytest.importorskip("cocoex", reason='experiments/bbob.py needs coco-experiment: pip install "evojax_rl[bbob]"')
pytest.importorskip("cma")

ROOT = pathlib.Path(__file__).resolve().parents[1]
ARGS = ["--solvers", "bipop", "pycma-bipop", "--dimensions", "2", "--functions", "1,2", "--instances", "1",
        "--budget-multiplier", "500", "--max-restarts", "1"]


def bbob(output, *extra):
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    done = subprocess.run([sys.executable, str(ROOT / "experiments" / "bbob.py"), *ARGS, "--output", str(output),
                           *extra], capture_output=True, text=True, env=env, timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    return done.stdout


@pytest.fixture(scope="module")
def first_run(tmp_path_factory):
    output = tmp_path_factory.mktemp("bbob")
    return output, bbob(output)


def test_trials_hit_the_sphere_and_write_cocos_folders(first_run):
    output, stdout = first_run
    records = [json.loads(line) for line in (output / "results.jsonl").read_text().splitlines()]
    assert {(r["solver"], r["function"]) for r in records} == {(s, f) for s in ("bipop", "pycma-bipop")
                                                               for f in (1, 2)}
    sphere = [r for r in records if r["function"] == 1]
    # f1 in 2-D reaches f_opt + 1e-8 in a few hundred evaluations on both sides, well inside the 1,000
    assert all(r["success"] and 50 < r["evaluations"] < 1000 for r in sphere), sphere
    assert all(r["budget"] == 1000 and r["evaluations"] <= 1000 + 6 for r in records)
    for solver in ("bipop", "pycma-bipop"):
        assert list((output / "exdata" / f"{solver}-2D" / "f01-i01").glob("**/*.info"))
    assert "2 trials; final targets hit: bipop 2, pycma-bipop 2" in stdout and "| 2 | 1 | 1/1 |" in stdout
    assert "| ERT bipop / pycma-bipop | 90% bootstrap interval |" in stdout
    row = next(line for line in stdout.splitlines() if line.startswith("| 2 | 1 |")).strip("| ").split(" | ")
    ratio = sphere[0]["evaluations"] / sphere[1]["evaluations"] if sphere[0]["solver"] == "bipop" else \
        sphere[1]["evaluations"] / sphere[0]["evaluations"]
    # one trial a side: the ratio is the evaluations', and every resampled draw is that same ratio
    assert row[-2:] == [f"{ratio:.2f}", f"{ratio:.2f}-{ratio:.2f}"]


def test_a_second_run_skips_the_trials_already_done(first_run):
    output, _ = first_run
    before = (output / "results.jsonl").read_text()
    stdout = bbob(output)
    assert "4 trials, 4 already in" in stdout and "0 to run" in stdout
    assert (output / "results.jsonl").read_text() == before


def test_bad_dimension_is_refused():
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    done = subprocess.run([sys.executable, str(ROOT / "experiments" / "bbob.py"), "--dimensions", "7"],
                          capture_output=True, text=True, env=env, timeout=120)
    assert done.returncode == 2
    assert "--dimensions: cocoex's bbob suite has dimensions (2, 3, 5, 10, 20, 40), got 7" in done.stderr


def test_a_last_line_cut_off_mid_write_is_dropped_and_its_trial_run_again(first_run, tmp_path):
    output, _ = first_run
    lines = (output / "results.jsonl").read_text().splitlines(keepends=True)
    last = json.loads(lines[-1])
    assert last["solver"] == "pycma-bipop"  # solvers innermost: the last trial needs no JAX compile
    (tmp_path / "results.jsonl").write_text("".join(lines[:-1]) + lines[-1][:25])
    stdout = bbob(tmp_path, "--solvers", "pycma-bipop")
    assert "dropped its last line, cut off mid-write" in stdout
    assert "2 trials, 1 already in" in stdout and "1 to run" in stdout
    rerun = [json.loads(line) for line in (tmp_path / "results.jsonl").read_text().splitlines()]
    assert [json.loads(line) for line in lines[:-1] if json.loads(line)["solver"] == "pycma-bipop"] + [
        {**last, "seconds": rerun[-1]["seconds"]}] == [r for r in rerun if r["solver"] == "pycma-bipop"]


def test_a_malformed_line_before_the_last_is_refused_naming_file_and_line(first_run, tmp_path):
    output, _ = first_run
    lines = (output / "results.jsonl").read_text().splitlines(keepends=True)
    (tmp_path / "results.jsonl").write_text(lines[0] + "{not json\n" + "".join(lines[1:]))
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    done = subprocess.run([sys.executable, str(ROOT / "experiments" / "bbob.py"), *ARGS, "--output", str(tmp_path)],
                          capture_output=True, text=True, env=env, timeout=120)
    assert done.returncode == 1
    assert f"{tmp_path / 'results.jsonl'}, line 2: not a JSON trial record" in done.stderr
