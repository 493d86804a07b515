"""Fitness shaping against hand-computed values."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from evojax_rl import shaping
from evojax_rl.shaping import finite_fitness, rankable


def test_centered_rank_hand_computed():
    fitness = jnp.array([3.0, -1.0, 10.0, 0.5, 7.0])
    # ascending order: -1 (rank 0), 0.5 (1), 3 (2), 7 (3), 10 (4); rank / 4 - 0.5
    expected = np.array([0.0, -0.5, 0.5, -0.25, 0.25])
    np.testing.assert_allclose(shaping.centered_rank()(fitness), expected, atol=1e-7)


def test_centered_rank_ties_share_the_mean_rank():
    fitness = jnp.array([1.0, 5.0, 1.0, 2.0])
    # ranks 0 and 1 are tied (1.0, 1.0) -> 0.5 each; 2.0 -> 2; 5.0 -> 3; centered: r / 3 - 0.5
    expected = np.array([0.5 / 3 - 0.5, 0.5, 0.5 / 3 - 0.5, 2 / 3 - 0.5])
    np.testing.assert_allclose(shaping.centered_rank()(fitness), expected, atol=1e-6)
    # All equal (e.g. every candidate failed): no direction at all.
    np.testing.assert_allclose(shaping.centered_rank()(jnp.full(6, jnp.nan)), np.zeros(6), atol=1e-7)


def test_centered_rank_nan_and_minus_inf_rank_worst():
    fitness = jnp.array([2.0, jnp.nan, 1.0, -jnp.inf])
    shaped = np.asarray(shaping.centered_rank()(fitness))
    # NaN and -inf tie for the two lowest ranks: (0 + 1) / 2 = 0.5 -> 0.5/3 - 0.5
    np.testing.assert_allclose(shaped, [0.5, 0.5 / 3 - 0.5, 2 / 3 - 0.5, 0.5 / 3 - 0.5], atol=1e-6)


def test_centered_rank_matches_scipy_rankdata_with_many_ties_and_failures():
    from scipy.stats import rankdata  # a dependency of jax itself

    rng = np.random.default_rng(0)
    rank = jax.jit(shaping.centered_rank())
    # Five sizes (each one compile), eight draws of each: the ties, failures and sizes the ranks must survive.
    for trial, size in enumerate(np.repeat([2, 3, 17, 128, 299], 8)):
        size = int(size)
        fitness = rng.integers(0, 4 if trial % 2 else 1000, size=size).astype(np.float32)
        fitness[rng.integers(0, size, 3)] = np.nan
        fitness[0] = -np.inf
        expected = (rankdata(np.where(np.isnan(fitness), -np.inf, fitness)) - 1) / (size - 1) - 0.5
        np.testing.assert_allclose(rank(jnp.asarray(fitness)), expected, atol=1e-5)


def test_ranking_shapings_compile_without_loops():
    # searchsorted's binary search is a while loop, i.e. one host round trip per iteration on GPU: it made a
    # whole OpenAI-ES generation 5x slower than evosax's there (experiments/RESULTS.md, GPU solver table).
    fitness = jnp.linspace(0.0, 1.0, 256)
    for transform in (shaping.centered_rank(), shaping.nes_utilities()):
        text = jax.jit(transform).lower(fitness).as_text()
        assert "while" not in text, transform


def test_z_score_hand_computed():
    fitness = jnp.array([1.0, 2.0, 3.0, 6.0])
    mean, std = 3.0, np.sqrt((4 + 1 + 0 + 9) / 4)
    np.testing.assert_allclose(shaping.z_score(epsilon=0.0)(fitness), (np.array([1, 2, 3, 6]) - mean) / std,
                               rtol=1e-6)


def test_min_max_hand_computed():
    np.testing.assert_allclose(shaping.min_max(epsilon=0.0)(jnp.array([2.0, 4.0, 3.0])), [0.0, 1.0, 0.5])


def test_weight_decay_uses_mean_square_over_all_leaves():
    population = {"a": jnp.array([[1.0, 1.0], [0.0, 2.0]]), "b": jnp.array([[1.0], [2.0]])}
    fitness = jnp.array([10.0, 10.0])
    # candidate 0: mean([1, 1, 1]) = 1; candidate 1: mean([0, 4, 4]) = 8/3
    expected = np.array([10.0 - 0.5 * 1.0, 10.0 - 0.5 * 8 / 3])
    np.testing.assert_allclose(shaping.weight_decay(0.5)(fitness, population), expected, rtol=1e-6)


def test_nes_utilities_hand_computed():
    fitness = jnp.array([4.0, 1.0, 3.0, 2.0])  # best first: 4, 3, 2, 1 -> ranks 1..4 of candidates 0, 2, 3, 1
    raw = np.maximum(0.0, np.log(4 / 2 + 1) - np.log([1, 2, 3, 4]))
    from_best = raw / raw.sum() - 1 / 4
    expected = np.array([from_best[0], from_best[3], from_best[1], from_best[2]])
    shaped = np.asarray(shaping.nes_utilities()(fitness))
    np.testing.assert_allclose(shaped, expected, atol=1e-6)
    assert shaped.sum() == pytest.approx(0.0, abs=1e-6)


def test_chain_applies_left_to_right():
    population = jnp.array([[0.0], [2.0], [1.0]])
    fitness = jnp.array([1.0, 2.0, 3.0])
    ranks_then_decay = shaping.chain(shaping.centered_rank(), shaping.weight_decay(0.1))(fitness, population)
    np.testing.assert_allclose(ranks_then_decay, [-0.5, 0.0 - 0.4, 0.5 - 0.1], atol=1e-6)
    decay_then_ranks = shaping.chain(shaping.weight_decay(1.0), shaping.centered_rank())(fitness, population)
    # 1 - 0, 2 - 4, 3 - 1 = [1, -2, 2] -> ranks [1, 0, 2] -> [0, -0.5, 0.5]
    np.testing.assert_allclose(decay_then_ranks, [0.0, -0.5, 0.5], atol=1e-6)
    np.testing.assert_array_equal(shaping.chain()(fitness), fitness)


def test_shaping_jits_and_vmaps():
    fitness = jax.random.normal(jax.random.PRNGKey(0), (3, 16))
    batched = jax.jit(jax.vmap(shaping.centered_rank()))(fitness)
    for row, shaped in zip(fitness, batched):
        np.testing.assert_allclose(shaping.centered_rank()(row), shaped, atol=1e-7)


def test_finite_fitness_puts_failures_strictly_below_and_keeps_order():
    fitness = jnp.array([1.0, jnp.nan, 3.0, -jnp.inf, jnp.inf])
    out = np.asarray(finite_fitness(fitness))
    assert np.all(np.isfinite(out))
    assert out[1] < 1.0 and out[3] < 1.0 and out[4] > 3.0
    np.testing.assert_array_equal(out[[0, 2]], [1.0, 3.0])
    np.testing.assert_array_equal(finite_fitness(jnp.full(3, jnp.nan)), np.zeros(3))
    assert float(rankable(jnp.array([jnp.nan]))[0]) == -np.inf


def test_shaping_errors_name_the_problem():
    with pytest.raises(ValueError, match=r"fitness must be a vector of shape \(pop_size,\), got shape \(2, 2\)"):
        shaping.centered_rank()(jnp.ones((2, 2)))
    with pytest.raises(TypeError, match="fitness must be a float array, got dtype int32"):
        shaping.z_score()(jnp.arange(3))
    with pytest.raises(ValueError, match="weight_decay: coefficient must be a number >= 0, got -1"):
        shaping.weight_decay(-1)
    with pytest.raises(ValueError, match="weight_decay: needs the population"):
        shaping.weight_decay(0.1)(jnp.ones(3), None)
    with pytest.raises(TypeError, match="chain: transform 1 must be callable"):
        shaping.chain(shaping.identity(), 3)


def test_builtin_transforms_are_marked_finite_preserving_and_user_ones_are_rechecked():
    import optax  # noqa: F401  (the solvers below use optax)
    from evojax_rl import solvers
    from evojax_rl.solvers.base import shape_fitness

    for transform in (shaping.identity(), shaping.centered_rank(), shaping.z_score(), shaping.min_max(),
                      shaping.weight_decay(0.1), shaping.nes_utilities(),
                      shaping.chain(shaping.centered_rank(), shaping.weight_decay(0.1))):
        assert getattr(transform, "preserves_finite", False)
    assert not getattr(shaping.chain(lambda f, p: f), "preserves_finite", False)

    def broken(fitness, population):        # a user's transform that produces NaN
        return fitness * jnp.nan

    out = shape_fitness(broken, jnp.array([1.0, 2.0]), jnp.zeros((2, 1)))
    np.testing.assert_array_equal(out, [0.0, 0.0])
    solver = solvers.openai_es(4, shaping=broken)
    state = solver.init(jax.random.PRNGKey(0), jnp.ones(3))
    population, state = solver.ask(jax.random.PRNGKey(1), state)
    state = solver.tell(state, population, jnp.arange(4.0))
    assert np.all(np.isfinite(np.asarray(state.mean)))
