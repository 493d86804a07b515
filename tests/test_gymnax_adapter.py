"""The gymnax adapter: the wrapped environment steps exactly like gymnax's own step_env."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

gymnax = pytest.importorskip("gymnax")

from evojax_rl import policies, solvers, tasks  # noqa: E402
from evojax_rl.evolve import evolve  # noqa: E402


def test_cartpole_matches_gymnax_step_env():
    task = tasks.gymnax("CartPole-v1")
    env, params = gymnax.make("CartPole-v1")
    assert (task.obs_size, task.action_size, task.discrete, task.episode_length) == (4, 2, True, 500)
    key = jax.random.PRNGKey(0)
    state = task.reset(key)
    reset_key, step_key = jax.random.split(key)
    obs, inner = env.reset_env(reset_key, params)
    np.testing.assert_array_equal(state.obs, obs)
    for action in [1, 0, 1, 1, 0, 1, 1, 1]:
        step_key, now = jax.random.split(step_key)
        obs, inner, reward, done, _ = env.step_env(now, inner, action, params)
        state = task.step(state, jnp.int32(action))
        np.testing.assert_array_equal(state.obs, obs)
        assert float(state.reward) == float(reward) and bool(state.done) == bool(done)


def test_continuous_actions_are_mapped_onto_the_box():
    task = tasks.gymnax("Pendulum-v1")
    env, params = gymnax.make("Pendulum-v1")
    assert not task.discrete and task.action_size == 1
    key = jax.random.PRNGKey(1)
    state = task.reset(key)
    reset_key, step_key = jax.random.split(key)
    _, inner = env.reset_env(reset_key, params)
    step_key, now = jax.random.split(step_key)
    obs, _, reward, _, _ = env.step_env(now, inner, jnp.array([1.0]), params)   # +1 in [-1, 1] -> torque 2 / 2
    state = task.step(state, jnp.array([0.5]))
    np.testing.assert_allclose(state.obs, obs, rtol=1e-6)
    np.testing.assert_allclose(state.reward, reward, rtol=1e-6)


def test_evolves_through_the_same_machinery():
    result = evolve(tasks.gymnax("CartPole-v1"), policies.mlp(hidden_sizes=(8,), head=policies.argmax()),
                    solvers.cma_es(16, sigma=0.5), generations=3, seed=0)
    assert result.history["mean_return"].shape == (3,)
    assert np.all(result.history["mean_length"] >= 1)


def test_unknown_name():
    with pytest.raises(ValueError, match="unknown gymnax environment 'CartPole-v9'"):
        tasks.gymnax("CartPole-v9")
