"""The pure-JAX Cholesky that MJX gets on a split CPU: values against LAPACK, the routing, and the deadlock."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

import jax
import jax.scipy.linalg
import numpy as np
import pytest

from evojax_rl.tasks import cholesky


@pytest.fixture(scope="module")
def systems():
    rng = np.random.default_rng(0)
    a = rng.normal(size=(6, 14, 14)).astype(np.float32)
    a = a @ np.swapaxes(a, -1, -2) + 14 * np.eye(14, dtype=np.float32)   # well conditioned, like a mass matrix
    return a, rng.normal(size=(6, 14)).astype(np.float32), rng.normal(size=(6, 14, 3)).astype(np.float32)


@pytest.mark.parametrize("lower", [False, True])
def test_factor_and_solve_match_lapack(systems, lower):
    a, b, rhs = systems
    factor = jax.jit(lambda m: cholesky.cho_factor(m, lower=lower)[0])(a)
    reference, _ = jax.scipy.linalg.cho_factor(a, lower=lower)
    triangle = np.tril if lower else np.triu
    assert cholesky.cho_factor(a, lower=lower)[1] is lower
    np.testing.assert_allclose(factor, triangle(np.asarray(reference)), rtol=1e-5, atol=1e-5)
    np.testing.assert_array_equal(factor, triangle(np.asarray(factor)))       # zeros in the other triangle
    np.testing.assert_allclose(cholesky.cho_solve((factor, lower), b), np.linalg.solve(a, b[..., None])[..., 0],
                               rtol=1e-4, atol=1e-5)
    np.testing.assert_allclose(cholesky.cho_solve((factor, lower), rhs), np.linalg.solve(a, rhs), rtol=1e-4,
                               atol=1e-5)
    # LAPACK leaves whatever was there in the other triangle: only the named one may be read.
    np.testing.assert_allclose(cholesky.cho_solve((reference, lower), b),
                               np.linalg.solve(a, b[..., None])[..., 0], rtol=1e-4, atol=1e-5)


def test_routed_swaps_the_functions_and_always_restores_them():
    original = jax.scipy.linalg.cho_factor, jax.scipy.linalg.cho_solve
    with cholesky.routed():
        assert (jax.scipy.linalg.cho_factor, jax.scipy.linalg.cho_solve) == (cholesky.cho_factor, cholesky.cho_solve)
    assert (jax.scipy.linalg.cho_factor, jax.scipy.linalg.cho_solve) == original
    with pytest.raises(KeyError), cholesky.routed():
        raise KeyError("inside")
    assert (jax.scipy.linalg.cho_factor, jax.scipy.linalg.cho_solve) == original


# Ant on MJX with 256 episodes per device hung on two CPU devices inside LAPACK's batched Cholesky
# (evojax_rl.cpu). The hang needs that custom call in the compiled program, so the guard reads the program:
# the generation traced for two CPU devices at 256 episodes per device must hold no LAPACK call, where MJX's
# own step (the positive control) holds one. Lowering traces without compiling, so this runs in seconds.
SPLIT_MJX = textwrap.dedent("""
    import os
    os.environ.pop("XLA_FLAGS", None)
    from evojax_rl import cpu
    assert cpu.split(2) == 2
    import jax, jax.numpy as jnp
    from brax import envs
    from evojax_rl import policies, solvers, tasks
    from evojax_rl.evolve import make_generation

    key = jax.random.key(0)
    task = tasks.brax("ant", backend="mjx", episode_length=2)
    init, step = make_generation(task, policies.linear(), solvers.openai_es(512, sigma=0.1))
    program = jax.jit(step).lower(jax.eval_shape(init, key), key).as_text()
    print("generation", program.count("lapack"))

    env = envs.get_environment("ant", backend="mjx")
    states = jax.eval_shape(jax.vmap(env.reset), jax.random.split(key, 512))
    actions = jax.ShapeDtypeStruct((512, env.action_size), jnp.float32)
    print("mjx", jax.jit(jax.vmap(env.step)).lower(states, actions).as_text().count("lapack"))
""")


def test_mjx_generation_on_two_cpu_devices_calls_no_lapack():
    env = {key: value for key, value in os.environ.items() if key != "XLA_FLAGS"}
    done = subprocess.run([sys.executable, "-c", SPLIT_MJX], capture_output=True, text=True, env=env, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    # Only this script's lines: mujoco prints its own notes on stdout ("Failed to import warp...").
    counts = {line.split(" ")[0]: int(line.split(" ")[1]) for line in done.stdout.splitlines()
              if line.split(" ")[0] in ("generation", "mjx")}
    assert counts["mjx"] > 0, counts          # the check sees LAPACK where MJX calls it
    assert counts["generation"] == 0, counts  # and the split generation routes around every call


def test_routed_mjx_step_equals_mjx_own():
    from brax import envs

    env = envs.get_environment("inverted_pendulum", backend="mjx")
    states = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.key(0), 4))
    actions = jax.random.uniform(jax.random.key(1), (4, env.action_size), minval=-1, maxval=1)

    def both(states, actions):
        own = jax.vmap(env.step)(states, actions)
        with cholesky.routed():
            routed = jax.vmap(env.step)(states, actions)
        return own.obs, routed.obs

    own, routed = jax.jit(both)(states, actions)
    np.testing.assert_allclose(routed, own, rtol=1e-5, atol=1e-5)
