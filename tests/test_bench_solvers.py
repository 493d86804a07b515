"""experiments/bench_solvers.py: no timed call may contain a compile, and at least three calls are timed."""

from __future__ import annotations

import pathlib
import sys

import jax
import jax.numpy as jnp
import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "experiments"))

import bench_solvers  # noqa: E402
from compile_watch import CompiledInTimedRegion  # noqa: E402


def test_a_timer_that_compiles_stops_the_benchmark_naming_cell_implementation_and_repeat():
    shapes = iter([2, 2, 3])   # the third repeat of the jitted timer sees a new shape and compiles
    fn = jax.jit(lambda x: x.sum())
    fn(jnp.ones(2)).block_until_ready()

    def compiles_on_third_call():
        return float(fn(jnp.ones(next(shapes))))

    def clean():
        return float(fn(jnp.ones(2)))

    with pytest.raises(CompiledInTimedRegion, match=r"snes sphere d=10: evosax, timed repeat 2: JAX traced or "
                                                    r"compiled inside the timed region"):
        # Each repeat calls each timer once: evosax's third call is its repeat 2; ours never compiles.
        bench_solvers.interleaved({"ours": clean, "evosax": compiles_on_third_call}, 3, "snes sphere d=10")


def test_the_compiled_scans_time_without_compiling():
    pytest.importorskip("evosax", reason="the peer side needs evosax (pip install '.[bench]'); not in the test extra")
    spec = bench_solvers.SPECS["snes"]
    objective = bench_solvers.functions.make("sphere", 4)
    key = jax.random.key(0)
    x0 = jnp.asarray(bench_solvers.start_point(objective, 0), jnp.float32)
    timers = {}
    for label, program in (("ours", bench_solvers.ours_program(spec, 8, objective.fn)),
                           ("evosax", bench_solvers.evosax_program(spec, 8, objective.fn, x0))):
        carry = program.init(key, x0)
        compiled, _ = bench_solvers.compile_scan(program, carry, key, 3)
        timers[label] = bench_solvers.jax_timer(compiled, carry, key, 3)
    seconds = bench_solvers.interleaved(timers, 3, "snes sphere d=4")
    assert all(len(values) == 3 and min(values) > 0 for values in seconds.values())


def test_fewer_than_three_repeats_are_refused():
    with pytest.raises(SystemExit):
        bench_solvers.parse_args(["--repeats", "2", "--peers", "ours"])
    assert bench_solvers.parse_args(["--quick", "--peers", "ours"]).repeats == 3
