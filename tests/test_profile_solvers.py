"""experiments/profile_solvers.py: traces a compiled generation and lists the device's kernels (CPU here)."""

from __future__ import annotations

import contextlib
import io
import os
import pathlib
import re
import subprocess
import sys
from typing import NamedTuple

import experiment_scripts

ROOT = pathlib.Path(__file__).resolve().parents[1]
SCRIPT = str(ROOT / "experiments" / "profile_solvers.py")


class Done(NamedTuple):
    returncode: int
    stdout: str
    stderr: str


def run(*flags):
    """The script's main in this process: no interpreter start and jax import per call (the script's own
    launch is :func:`run_process`'s)."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err), contextlib.chdir(ROOT):
        try:
            code = script().main(list(flags)) or 0
        except SystemExit as exit:        # argparse's errors
            code = exit.code if isinstance(exit.code, int) else 1
    return Done(code, out.getvalue(), err.getvalue())


def run_process(*flags):
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.run([sys.executable, SCRIPT, *flags], capture_output=True, text=True, env=env, timeout=300,
                          cwd=ROOT)


def script():
    return experiment_scripts.load("profile_solvers")


def test_profile_lists_each_timeline_with_its_kernels_and_writes_the_hlo(tmp_path):
    done = run("--solver", "cma_es", "--dimension", "10", "--pop-size", "8", "--generations", "3", "--repeats", "1",
               "--traced", "2", "--top", "4", "--peers", "ours", "--hlo-dir", str(tmp_path))
    assert done.returncode == 0, done.stderr[-3000:]
    out = done.stdout
    assert "cell: cma_es, sphere, d = 10, pop 8" in out
    assert re.search(r"### ours: [0-9.]+ ms per generation untraced \(best of 1 calls of 3; compile", out)
    timelines = re.findall(r"^/host:CPU · tf_XLA\S*: ([0-9,.]+) µs per generation, ([0-9,.]+) events", out, re.M)
    assert timelines, out
    assert sum(float(us.replace(",", "")) for us, _ in timelines) > 0
    # At most --top kernels per timeline, each with its time and launches per generation.
    blocks = out.split("\n\n")
    for block in blocks:
        if block.startswith("/host:CPU"):
            rows = block.splitlines()[1:]
            assert 1 <= len(rows) <= 4 and all(re.match(r"\s+[0-9,.]+ µs  x\s*[0-9.]+  \S", row) for row in rows)
    hlo = (tmp_path / "cma_es_ours.hlo.txt").read_text()
    assert "HloModule" in hlo and "lapack_ssyevd" in hlo     # the eigendecomposition CMA-ES is bound by


def test_profile_refuses_bad_flags_naming_the_allowed_values():
    done = run_process("--solver", "cma", "--peers", "ours")     # the script as a command, once
    assert done.returncode == 2 and "did you mean 'cma_es'" in done.stderr
    done = run("--peers", "ours,pycma")
    assert done.returncode == 2 and "unknown peer 'pycma' in --peers; choose from ours, evosax" in done.stderr
    done = run("--function", "sphere2", "--peers", "ours")
    assert done.returncode == 2 and "unknown --function 'sphere2'; choose from" in done.stderr
    done = run("--solver", "one_plus_one_es", "--traced", "0", "--peers", "ours")
    assert done.returncode == 2 and "--traced must be >= 1" in done.stderr


def test_importing_the_benchmarks_leaves_the_blas_threads_alone():
    """bench_solvers pins OpenBLAS to one thread for its own pycma runs only: a module importing it (the
    profiler, train_to_target) has its numpy already, and the variable would pass on to its subprocesses only,
    whose CMA-ES then takes another trajectory than the parent's (solvers.cma_es, "Reproducibility")."""
    code = ("import os, sys; os.environ.pop('OPENBLAS_NUM_THREADS', None); os.environ.pop('MKL_NUM_THREADS', None); "
            f"sys.path.insert(0, {str(ROOT / 'experiments')!r}); import profile_solvers, train_to_target; "
            "print(sorted(k for k in ('OPENBLAS_NUM_THREADS', 'MKL_NUM_THREADS') if k in os.environ))")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300, cwd=ROOT,
                          env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert done.returncode == 0, done.stderr[-3000:]
    assert done.stdout.strip().splitlines()[-1] == "[]"
