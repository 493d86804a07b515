"""experiments/bench_throughput.py: the --gens refusal with evosax and the compile accounting of timed calls."""

from __future__ import annotations

import os
import pathlib
import subprocess
import sys

import jax
import jax.numpy as jnp
import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "experiments"))

import bench_throughput  # noqa: E402
from compile_watch import CompiledInTimedRegion  # noqa: E402


def test_gens_below_three_with_evosax_is_refused_naming_the_flag_and_why():
    # A bogus environment: if the refusal were missing, the script would run (and fail in its workers) instead
    # of stopping at the argument check with exit code 2.
    done = subprocess.run([sys.executable, str(ROOT / "experiments" / "bench_throughput.py"), "--envs", "nosuchenv",
                           "--pops", "8", "--steps", "5", "--gens", "2", "--peers", "ours,evosax"],
                          check=False, capture_output=True, text=True, timeout=120, cwd=ROOT,
                          env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert done.returncode == 2, done.stdout[-2000:] + done.stderr[-2000:]
    assert "--gens must be >= 3 when evosax is among --peers, got 2" in done.stderr
    assert "retraces on its second call" in done.stderr


def test_gens_below_three_without_evosax_and_unknown_peers():
    args = bench_throughput.parse_args(["--gens", "1", "--peers", "ours,raw"])
    assert args.gens == 1 and args.peers == ["ours", "raw"]
    with pytest.raises(SystemExit):
        bench_throughput.parse_args(["--gens", "3", "--peers", "ours,evojax"])


def test_hidden_sizes_parse_and_bad_values_are_refused_naming_the_flag(capsys):
    assert bench_throughput.parse_args(["--peers", "ours,raw"]).hidden_sizes == (64, 64)
    assert bench_throughput.parse_args(["--hidden", "32,32", "--peers", "ours,raw"]).hidden_sizes == (32, 32)
    for bad in ("32,x", "0", ""):
        with pytest.raises(SystemExit):
            bench_throughput.parse_args(["--hidden", bad, "--peers", "ours,raw"])
        assert f"--hidden takes a comma list of ints >= 1, e.g. 64,64 or 32,32; got {bad!r}" in capsys.readouterr().err


def test_interleave_refuses_what_it_cannot_measure_naming_the_flags(capsys):
    args = bench_throughput.parse_args(["--interleave", "--hidden", "64,64/32,32", "--peers", "ours,evosax"])
    assert args.interleave and args.hidden_variants == [(64, 64), (32, 32)]
    cases = [(["--hidden", "64,64/32,32"], "--hidden '64,64/32,32' names several networks; that needs --interleave"),
             (["--interleave", "--cpu-devices", "1,2"], "--interleave runs every side on one device; --cpu-devices "
                                                          "must be 1, got '1,2'"),
             (["--interleave", "--host"], "--interleave measures the brax generation of ours, raw and evosax; it "
                                          "does not combine with --host")]
    for argv, message in cases:
        with pytest.raises(SystemExit):
            bench_throughput.parse_args(argv)
        assert message in capsys.readouterr().err


def _retracing_step():
    """A jitted step whose carry changes type after the first call (int32 in, float32 out), the way
    evosax's generation's carry goes from weak to strong dtypes: its second call retraces."""
    @jax.jit
    def step(carry, key):
        out = carry * 2.0 + jax.random.uniform(key)
        return out.astype(jnp.float32), out
    return step


def test_a_retrace_on_the_first_timed_call_counts_as_compile_not_as_a_generation():
    keys = [jax.random.PRNGKey(g) for g in range(4)]
    first_s, seconds, compiled, outs = bench_throughput.timed_calls(_retracing_step(), jnp.asarray(1, jnp.int32),
                                                                    keys, "test")
    assert compiled == [True, False, False, False]
    steady = bench_throughput.steady_state(first_s, seconds, compiled, "test")
    assert steady["retraces"] == 1
    assert steady["compile_s"] == pytest.approx(first_s + seconds[0], abs=0.01)
    assert steady["sec_per_gen"] == pytest.approx(sorted(seconds[1:])[1], abs=1e-4)
    assert len(outs) == 4


def test_a_compile_after_a_clean_timed_call_or_no_clean_call_is_refused():
    with pytest.raises(CompiledInTimedRegion, match="evosax: timed generation 2 compiled after a generation"):
        bench_throughput.steady_state(10.0, [5.0, 0.1, 4.0, 0.1], [True, False, True, False], "evosax")
    with pytest.raises(CompiledInTimedRegion, match="ours: every one of the 2 timed generations compiled"):
        bench_throughput.steady_state(10.0, [5.0, 4.0], [True, True], "ours")
    clean = bench_throughput.steady_state(10.0, [0.3, 0.1, 0.2], [False, False, False], "ours")
    assert clean == {"compile_s": 10.0, "retraces": 0, "sec_per_gen": 0.2, "times": [0.3, 0.1, 0.2],
                     "compiled": [False, False, False]}


def test_a_shape_change_in_the_middle_is_seen_by_timed_calls():
    calls = {"n": 0}
    step = jax.jit(lambda carry, key: (carry, carry.sum()))

    def call(carry, key):
        calls["n"] += 1
        # The third call (second timed one) passes a new shape: the jitted step compiles again there.
        return step(jnp.ones(3 if calls["n"] == 3 else 2), key)

    keys = [jax.random.PRNGKey(g) for g in range(3)]
    first_s, seconds, compiled, _ = bench_throughput.timed_calls(call, None, keys, "ours")
    assert compiled == [False, True, False]
    with pytest.raises(CompiledInTimedRegion, match="ours: timed generation 1 compiled"):
        bench_throughput.steady_state(first_s, seconds, compiled, "ours")
