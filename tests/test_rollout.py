"""The streaming rollout against hand-computed trajectories of a scripted task."""

from __future__ import annotations

import re

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from evojax_rl import normalize
from evojax_rl.policies.base import Policy
from evojax_rl.rollout import make_rollout
from evojax_rl.tasks.base import Task, TaskState

HORIZON = 12


def episode_limit(key):
    """Each episode terminates after a key-dependent number of steps in [2, 7)."""
    return jax.random.randint(key, (), 2, 7)


def scripted_task():
    """Step t (from 0) pays action[0] * (t + 1); obs = [t, 2t + 1]; after the end the reward is NaN."""

    def reset(key):
        env = (jnp.zeros((), jnp.int32), episode_limit(key))
        return TaskState(env=env, obs=jnp.array([0.0, 1.0]), reward=jnp.zeros(()), done=jnp.zeros((), bool))

    def step(state, action):
        t, limit = state.env
        reward = jnp.where(t >= limit, jnp.nan, action[0] * (t + 1))
        t = t + 1
        obs = jnp.stack([t, 2 * t + 1]).astype(jnp.float32)
        return TaskState(env=(t, limit), obs=obs, reward=reward, done=t >= limit)

    return Task("scripted", reset, step, obs_size=2, action_size=2, discrete=False, episode_length=HORIZON)


def constant_policy(echo_obs=False):
    """Action = params["a"] (or the observation it sees); the carry counts the steps it was applied."""

    def apply(params, obs, carry, key):
        action = obs if echo_obs else params["a"] + 0.0 * obs
        return action, carry + 1

    return Policy("constant", init=lambda key, o, a: {"a": jnp.ones(a)},
                  initial_carry=lambda params: jnp.zeros((), jnp.int32), apply=apply)


@pytest.fixture(scope="module")
def batch():
    keys = jax.random.split(jax.random.PRNGKey(3), 6)
    limits = np.asarray(jax.vmap(episode_limit)(keys))
    scales = np.array([1.0, 2.0, -1.0, 0.5, 3.0, 1.5], np.float32)
    params = {"a": jnp.stack([jnp.full(2, s) for s in scales])}
    return keys, limits, scales, params


def run(batch, **kwargs):
    keys, _, _, params = batch
    echo = kwargs.pop("echo", False)
    obs_norm = kwargs.pop("obs_norm", normalize.init((2,)))
    reward_norm = kwargs.pop("reward_norm", normalize.init(()))
    rollout = jax.jit(make_rollout(scripted_task(), constant_policy(echo), **kwargs))
    return rollout(params, keys, keys, obs_norm, reward_norm)


def test_returns_lengths_and_masking(batch):
    _, limits, scales, _ = batch
    result = run(batch, normalize_obs=False)
    assert len(set(limits.tolist())) > 1, "the scripted episodes must end at different steps"
    np.testing.assert_array_equal(result.length, limits)
    expected = scales * limits * (limits + 1) / 2          # sum_{t < L} a (t + 1); NaN after the end masked
    np.testing.assert_allclose(result.total_return, expected, rtol=1e-6)
    np.testing.assert_allclose(result.fitness, expected, rtol=1e-6)


@pytest.mark.parametrize("early_exit", [True, False])
def test_fitness_variants(batch, early_exit):
    _, limits, scales, _ = batch
    gamma = 0.9
    discounted = run(batch, fitness="discounted", discount=gamma, normalize_obs=False, early_exit=early_exit)
    expected = [a * sum(gamma**t * (t + 1) for t in range(L)) for a, L in zip(scales, limits)]
    np.testing.assert_allclose(discounted.fitness, expected, rtol=1e-5)
    to_go = run(batch, fitness="reward_to_go", normalize_obs=False, early_exit=early_exit)
    expected = [np.mean([sum(a * (u + 1) for u in range(t, L)) for t in range(L)]) for a, L in zip(scales, limits)]
    np.testing.assert_allclose(to_go.fitness, expected, rtol=1e-5)
    # Standardised with frozen statistics mu = 2, sigma = 4 (from the samples -2 and 6).
    reward_norm = normalize.merge(normalize.update(normalize.init(()), jnp.float32(-2.0)),
                                  normalize.update(normalize.init(()), jnp.float32(6.0)))
    standardized = run(batch, fitness="standardized", normalize_obs=False, reward_norm=reward_norm,
                       early_exit=early_exit)
    expected = [sum((a * (t + 1) - 2.0) / 4.0 for t in range(L)) for a, L in zip(scales, limits)]
    np.testing.assert_allclose(standardized.fitness, expected, rtol=1e-5)
    np.testing.assert_allclose(standardized.total_return, scales * limits * (limits + 1) / 2, rtol=1e-6)


@pytest.mark.parametrize("early_exit", [True, False])
def test_survival_bonus_shifts_every_alive_reward_in_the_fitness_only(batch, early_exit):
    """Each variant's fitness equals the variant computed step by step on r_t - b (the reference); the
    reported return keeps r_t, and the standardized variant (which subtracts the running mean) is unchanged."""
    _, limits, scales, _ = batch
    bonus, gamma = 2.5, 0.9
    shifted = [[a * (t + 1) - bonus for t in range(L)] for a, L in zip(scales, limits)]
    plain = run(batch, normalize_obs=False, survival_bonus=bonus, early_exit=early_exit)
    np.testing.assert_allclose(plain.fitness, [sum(r) for r in shifted], rtol=1e-6)
    np.testing.assert_allclose(plain.total_return, scales * limits * (limits + 1) / 2, rtol=1e-6)
    for discount in (gamma, 1.0):
        discounted = run(batch, fitness="discounted", discount=discount, normalize_obs=False,
                         survival_bonus=bonus, early_exit=early_exit)
        expected = [sum(discount**t * r_t for t, r_t in enumerate(r)) for r in shifted]
        np.testing.assert_allclose(discounted.fitness, expected, rtol=1e-5)
    to_go = run(batch, fitness="reward_to_go", normalize_obs=False, survival_bonus=bonus, early_exit=early_exit)
    expected = [np.mean([sum(r[t:]) for t in range(len(r))]) for r in shifted]
    np.testing.assert_allclose(to_go.fitness, expected, rtol=1e-5)
    reward_norm = normalize.update(normalize.update(normalize.init(()), jnp.float32(-2.0)), jnp.float32(6.0))
    standardized = [run(batch, fitness="standardized", normalize_obs=False, reward_norm=reward_norm,
                        survival_bonus=b, early_exit=early_exit).fitness for b in (0.0, bonus)]
    np.testing.assert_array_equal(standardized[0], standardized[1])


def test_statistics_cover_exactly_the_alive_steps(batch):
    _, limits, scales, _ = batch
    result = run(batch, normalize_obs=False)
    seen = np.array([[t, 2 * t + 1] for L in limits for t in range(L)], np.float32)
    assert float(result.obs_stats.count) == len(seen)
    np.testing.assert_allclose(result.obs_stats.mean, seen.mean(axis=0), rtol=1e-5)
    np.testing.assert_allclose(normalize.variance(result.obs_stats), seen.var(axis=0), rtol=1e-4)
    rewards = np.array([a * (t + 1) for a, L in zip(scales, limits) for t in range(L)], np.float32)
    np.testing.assert_allclose(result.reward_stats.mean, rewards.mean(), rtol=1e-5)


def test_policy_sees_normalized_observations(batch):
    _, limits, _, _ = batch
    # Frozen statistics: mean (1, 3), std (2, 4) from the samples (-1, -1) and (3, 7).
    stats = normalize.merge(normalize.update(normalize.init((2,)), jnp.array([-1.0, -1.0])),
                            normalize.update(normalize.init((2,)), jnp.array([3.0, 7.0])))
    result = run(batch, echo=True, obs_norm=stats)    # action = normalised obs, so reward = (t - 1) / 2 * (t + 1)
    expected = [sum((t - 1) / 2 * (t + 1) for t in range(L)) for L in limits]
    np.testing.assert_allclose(result.total_return, expected, rtol=1e-5)
    raw = run(batch, echo=True, obs_norm=stats, normalize_obs=False)
    np.testing.assert_allclose(raw.total_return, [sum(t * (t + 1) for t in range(L)) for L in limits], rtol=1e-5)


def test_early_exit_simulates_fewer_steps_with_identical_results(batch):
    _, limits, _, _ = batch
    fixed = run(batch, normalize_obs=False, early_exit=False)
    early = run(batch, normalize_obs=False, early_exit=True, chunk_size=2)
    for a, b in zip(jax.tree_util.tree_leaves(fixed), jax.tree_util.tree_leaves(early)):
        if np.ndim(a):
            np.testing.assert_allclose(a, b, rtol=1e-6)
    assert float(fixed.steps_simulated) == 6 * HORIZON
    assert float(early.steps_simulated) == 6 * (2 * int(np.ceil(limits.max() / 2)))
    # chunk_size 5 does not divide HORIZON = 12: the rollout uses 4, so no step past the limit is simulated
    capped = run(batch, normalize_obs=False, early_exit=True, chunk_size=5, episode_length=HORIZON)
    assert float(capped.steps_simulated) == 6 * (4 * int(np.ceil(limits.max() / 4)))


def test_blocks_give_the_unblocked_results(batch):
    """Blocks of 2 and 3 episodes: every episode keeps its row, its return, length and statistics."""
    _, limits, scales, _ = batch
    whole = run(batch, early_exit=False)
    for block_size in (2, 3):
        blocked = run(batch, early_exit=False, block_size=block_size)
        np.testing.assert_array_equal(blocked.length, limits)
        for a, b in zip(jax.tree_util.tree_leaves(whole), jax.tree_util.tree_leaves(blocked)):
            np.testing.assert_allclose(a, b, rtol=1e-6)
        assert float(blocked.steps_simulated) == 6 * HORIZON
        # with early exit each block stops when its own episodes end: never more steps than the whole batch
        early = run(batch, early_exit=True, chunk_size=1, block_size=block_size)
        np.testing.assert_allclose(early.total_return, whole.total_return, rtol=1e-6)
        per_block = limits.reshape(block_size, -1).max(axis=0)   # episode i runs in block i % (6 / block_size)
        assert float(early.steps_simulated) == block_size * per_block.sum()
    np.testing.assert_allclose(whole.total_return, scales * [sum(range(1, L + 1)) for L in limits], rtol=1e-6)
    with pytest.raises(ValueError, match="block_size 4 must divide the batch of 6 episodes"):
        run(batch, block_size=4)


def test_memory_does_not_grow_with_episode_length(batch):
    """The compiled rollout's temporary memory at 100 and 1000 steps is the same: nothing per step is stored."""
    keys, _, _, params = batch

    def temp_bytes(length):
        rollout = make_rollout(scripted_task(), constant_policy(), episode_length=length, early_exit=False)
        compiled = jax.jit(rollout).lower(params, keys, keys, normalize.init((2,)), normalize.init(())).compile()
        analysis = compiled.memory_analysis()
        return analysis.temp_size_in_bytes + analysis.output_size_in_bytes

    assert temp_bytes(1000) == temp_bytes(100)


def test_bad_arguments_fail_before_tracing():
    with pytest.raises(ValueError, match="fitness must be one of .*got 'retrun'; did you mean 'return'"):
        make_rollout(scripted_task(), constant_policy(), fitness="retrun")
    with pytest.raises(ValueError, match=r"episode_length must be an int >= 1 \(or absent for the task's own\), got 0"):
        make_rollout(scripted_task(), constant_policy(), episode_length=0)
    with pytest.raises(ValueError, match=r"discount must lie in \(0, 1\], got 1.5"):
        make_rollout(scripted_task(), constant_policy(), discount=1.5)
    with pytest.raises(ValueError,
                       match=r"block_size must be an int >= 1 \(or absent for the whole population at once\), got 0"):
        make_rollout(scripted_task(), constant_policy(), block_size=0)
    for bad in (float("nan"), "1", True):
        with pytest.raises(ValueError, match=r"survival_bonus must be a finite number \(the reward per alive step"
                                             rf".*got {re.escape(repr(bad))}$"):
            make_rollout(scripted_task(), constant_policy(), survival_bonus=bad)
