"""The command line: the results table, and errors that name the bad value and suggest the right one."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from evojax_rl.cli import main


def test_prints_one_row_per_solver_and_function(capsys):
    assert main(["functions", "--solvers", "cma_es,openai_es", "--functions", "sphere,rastrigin",
                 "--dimension", "3", "--generations", "40"]) == 0
    out = capsys.readouterr().out
    rows = [line for line in out.splitlines() if line.startswith("| ") and "---" not in line]
    assert rows[0].startswith("| solver | function | pop |")
    body = [row.split("|")[1:-1] for row in rows[1:]]
    assert [(r[0].strip(), r[1].strip()) for r in body] == [
        ("cma_es", "sphere"), ("openai_es", "sphere"), ("cma_es", "rastrigin"), ("openai_es", "rastrigin")]
    cma_sphere = body[0]
    assert int(cma_sphere[2]) == 7 and int(cma_sphere[3]) == 7 * 40   # default population 4 + 3 ln 3
    assert float(cma_sphere[4]) < 1e-3                                 # 40 generations solve 3-D sphere


def test_unknown_solver_suggests_the_closest(capsys):
    with pytest.raises(SystemExit, match="unknown solver 'cmaes': choose from .*; did you mean 'cma_es'"):
        main(["functions", "--solvers", "cmaes"])
    with pytest.raises(SystemExit, match="unknown function 'rastrigen'.*did you mean 'rastrigin'"):
        main(["functions", "--functions", "rastrigen"])
    with pytest.raises(SystemExit, match="--generations must be >= 1, got 0"):
        main(["functions", "--generations", "0"])
    with pytest.raises(SystemExit, match="dimension must be >= 2 for rosenbrock, got 1"):
        main(["functions", "--functions", "rosenbrock", "--dimension", "1"])
    assert "| solver |" not in capsys.readouterr().out   # refused before any run started


def test_module_entry_point_help(capsys):
    # `python -m evojax_rl` is the process under test: one fresh process; the train subcommand's flags come from
    # the same parser, read in this process.
    result = subprocess.run([sys.executable, "-m", "evojax_rl", "functions", "--help"], capture_output=True,
                            text=True, check=True)
    assert "usage: evojax-rl functions" in result.stdout
    for flag in ("--solvers", "--functions", "--dimension", "--generations", "--shift", "--rotate", "--seed"):
        assert flag in result.stdout
    with pytest.raises(SystemExit, match="^0$"):
        main(["train", "--help"])
    out = capsys.readouterr().out
    assert "usage: evojax-rl train" in out
    for flag in ("--task", "--backend", "--solver", "--pop-size", "--generations", "--eval-episodes"):
        assert flag in out


# The bare main job's stand-in config below (SNES, the main job's sigma 0.5): both tests run the same programs,
# compiled once.
SMALL = {"task": "cartpole", "pop_size": 8, "hidden": [4], "generations": 2, "eval_every": 1, "eval_episodes": 2}


def test_train_prints_progress_and_the_evaluation(capsys):
    assert main(["train", "--task", "cartpole", "--solver", "snes", "--sigma", "0.5", "--pop-size", "8",
                 "--generations", "2", "--eval-every", "1", "--eval-episodes", "2", "--hidden", "4"]) == 0
    out = capsys.readouterr().out
    assert out.count("generation ") == 2
    assert "evaluation: mean return" in out and "over 2 fresh episodes after 2 generations" in out


BRAX_SPLIT = ["train", "--task", "inverted_pendulum", "--backend", "spring", "--episode-length", "10",
              "--pop-size", "4", "--generations", "1", "--eval-every", "1", "--eval-episodes", "2", "--hidden", "4",
              "--cpu-devices", "2"]

# The command line up to the run: runner.train is replaced by a stand-in that reports the task it was given and the
# devices, so the process builds the brax task on the split CPU and compiles nothing.
UP_TO_THE_RUN = """
import sys
import jax
from evojax_rl import runner

def stand_in(config, run_dir, *, prepared, **kwargs):
    print(f"stand-in train: {prepared.task.name} on {len(jax.devices())} devices", flush=True)

runner.train = stand_in
from evojax_rl.cli import main
sys.exit(main(sys.argv[1:]))
"""


def test_cpu_devices_split_before_a_brax_task_is_built(tmp_path):
    """Building a brax task runs JAX (MJX and spring put their model on the device), so the CPU split must
    come first: this command failed with 'must run before the first JAX computation' when the flags' check built
    the task before splitting. The run itself is the slow test below."""
    result = subprocess.run([sys.executable, "-c", UP_TO_THE_RUN, *BRAX_SPLIT, "--out", str(tmp_path / "run")],
                            capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stderr[-2000:]
    assert "on cpu (cpu) x2, population sharded" in result.stdout
    assert "stand-in train: inverted_pendulum on 2 devices" in result.stdout


@pytest.mark.slow
def test_cpu_devices_split_then_the_brax_run_trains_to_its_evaluation(tmp_path):
    """The whole command of the test above, in a fresh process: a sharded brax run to its evaluation (two brax
    programs compiled for two devices, ~40 s on a 2-core CPU)."""
    result = subprocess.run([sys.executable, "-m", "evojax_rl", *BRAX_SPLIT, "--out", str(tmp_path / "run")],
                            capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stderr[-2000:]
    assert "on cpu (cpu) x2, population sharded" in result.stdout
    assert "evaluation: mean return" in result.stdout


def test_train_errors_before_compiling():
    with pytest.raises(SystemExit, match="unknown task 'cartpol'.*did you mean 'cartpole'"):
        main(["train", "--task", "cartpol"])
    with pytest.raises(SystemExit, match="unknown solver 'cma': choose from .*did you mean 'cma_es'"):
        main(["train", "--solver", "cma"])
    with pytest.raises(SystemExit, match="--pop-size must be an int >= 2, got 1"):
        main(["train", "--pop-size", "1"])
    with pytest.raises(SystemExit, match="backend must be one of"):
        main(["train", "--backend", "mjxx"])
    with pytest.raises(SystemExit, match="pop_size must be even with antithetic"):
        main(["train", "--task", "cartpole", "--solver", "openai_es", "--pop-size", "7"])
    with pytest.raises(SystemExit, match="--output-init-scale applies to policy 'mlp' only, got policy 'linear'"):
        main(["train", "--policy", "linear", "--output-init-scale", "0"])


def test_block_size_hint_only_where_blocks_were_measured_to_pay():
    from evojax_rl import runner
    from evojax_rl.cli import block_size_hint

    ant = runner.resolve({"task": "ant", "backend": "spring", "pop_size": 4096})
    assert block_size_hint(ant, "cpu", 2) == (
        "hint: 4096 episodes over 2 CPU devices; --block-size 256 (128 episodes per device at a time) ran such "
        "brax generations 1.6-1.9x faster on spring, 1.2x on mjx (experiments/RESULTS.md); results then agree with "
        "the unblocked run up to float rounding")
    assert block_size_hint({**ant, "episodes_per_candidate": 2}, "cpu", 4).startswith(
        "hint: 8192 episodes over 4 CPU devices; --block-size 512 ")
    assert block_size_hint(ant, "cpu", 1) is None                                # one device: no gain measured
    assert block_size_hint(ant, "gpu", 2) is None
    assert block_size_hint({**ant, "block_size": 256}, "cpu", 2) is None
    assert block_size_hint({**ant, "pop_size": 512}, "cpu", 2) is None           # 256 per device: already small
    assert block_size_hint({**ant, "pop_size": 4000}, "cpu", 2) is None          # 256 does not divide 4000
    assert block_size_hint({**ant, "task": "cartpole"}, "cpu", 2) is None        # classic control: not measured


def test_bare_main_job_keeps_its_run_and_prints_where_the_report_is(tmp_path, monkeypatch, capsys):
    # `evojax-rl` alone: the README's main job. A tiny stand-in for the defaults keeps this test fast; the
    # code path (a fresh runs/main-job-* directory, then the report) is the one the real default takes.
    import glob

    from evojax_rl import cli, config, report

    for key, value in SMALL.items():
        monkeypatch.setitem(config.DEFAULTS, key, value)
    monkeypatch.chdir(tmp_path)
    assert cli.main([]) == 0
    (run_dir,) = glob.glob("runs/main-job-*")
    out = capsys.readouterr().out
    assert f"report: {run_dir}/report/report.md (table and learning curves)" in out
    assert "| cartpole | jax | snes | 1 |" in (tmp_path / run_dir / "report" / "report.md").read_text()
    assert glob.glob(f"{run_dir}/report/*.png") and os.path.exists(f"{run_dir}/checkpoint.msgpack")
    # Without matplotlib (not a core dependency) the table is still written, and the line says how to get curves.
    monkeypatch.setattr(report, "matplotlib_available", lambda: False)
    assert cli.main([]) == 0
    second = sorted(set(glob.glob("runs/main-job-*")) - {run_dir})
    assert len(second) == 1
    out = capsys.readouterr().out
    assert (f"report: {second[0]}/report/report.md (table; for the learning curves install matplotlib, pip "
            f"install matplotlib, then: evojax-rl report {second[0]} --out {second[0]}/report)") in out
    assert not glob.glob(f"{second[0]}/report/*.png")
