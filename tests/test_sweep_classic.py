"""experiments/sweep_classic.py: a sweep stopped (here: finished early) and resumed with --resume --generations
continues its runs, and gives the metrics of a sweep run for that many generations from the start."""

from __future__ import annotations

import contextlib
import io
import os
import subprocess
import sys

import experiment_scripts
import pytest
from run_metrics import metrics

SWEEP = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "experiments", "sweep_classic.py")
ARGS = ["--tasks", "cartpole", "--solvers", "cma_es", "--seeds", "0-1", "--eval-every", "2"]


def sweep(*args):
    """The script's main in this process: no interpreter start and jax import per call (the script's own
    launch is :func:`sweep_process`'s). Returns the exit code and stdout + stderr, as a process would."""
    out = io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(out):
        try:
            code = script().main([*ARGS, *args])
        except SystemExit as exit:
            if isinstance(exit.code, str):    # a message: Python prints it to stderr and exits 1
                print(exit.code, file=sys.stderr)
            code = 1 if isinstance(exit.code, str) else exit.code or 0
    return code, out.getvalue()


def sweep_process(*args):
    done = subprocess.run([sys.executable, SWEEP, *ARGS, *args], capture_output=True, text=True, timeout=600,
                          check=False)
    return done.returncode, done.stdout + done.stderr


def script():
    return experiment_scripts.load("sweep_classic")


@pytest.fixture(scope="module")
def four_generations(tmp_path_factory):
    out = str(tmp_path_factory.mktemp("sweep") / "whole")
    code, text = sweep("--generations", "4", "--out", out)
    assert code == 0, text
    return out


def test_resume_extends_a_sweep_to_the_uninterrupted_metrics(four_generations, tmp_path):
    out = str(tmp_path / "parts")
    code, text = sweep("--generations", "2", "--out", out)
    assert code == 0, text
    code, text = sweep("--generations", "4", "--out", out)   # without --resume: refused, nothing overwritten
    assert code != 0 and "cartpole_cma_es already holds a run; continue the sweep with --resume" in text
    code, text = sweep("--generations", "4", "--out", out, "--resume")
    assert code == 0, text
    assert "cartpole_cma_es: 2 seeds in" in text and "(resumed)" in text
    for seed in ("seed_0", "seed_1"):
        resumed = metrics(os.path.join(out, "cartpole_cma_es", seed))
        assert [line["generation"] for line in resumed] == [0, 1, 2, 3]
        assert resumed == metrics(os.path.join(four_generations, "cartpole_cma_es", seed))
    assert os.path.exists(os.path.join(out, "report_cartpole", "report.md"))
    code, text = sweep("--generations", "4", "--out", out, "--resume")   # finished: reported, not trained
    assert code == 0 and "cartpole_cma_es: finished (4 generations), reported as it is" in text, text
    # The script as a command (a process of its own), refusing to resume with other seeds.
    code, text = sweep_process("--generations", "4", "--out", out, "--resume", "--seeds", "0-2")
    assert code != 0 and "ran seeds [0, 1], not --seeds 0-2; resume it with the same seeds" in text, text
