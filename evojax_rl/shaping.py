"""Fitness shaping: transforms applied to a generation's fitness before a solver's update.

Every transform is built by a factory and has the signature ``shape(fitness [P], population) -> [P]``, so
that transforms which look at the candidates (weight decay) compose with those that look only at the values
(ranks, z-scores). :func:`chain` composes them left to right, like ``optax.chain``::

    shaping = chain(centered_rank(), weight_decay(0.01))   # estool's order: ranks, then the L2 penalty

Higher is better before and after shaping. NaN is treated as -inf (the worst) by every transform; solvers
additionally replace non-finite values by finite ones below every finite fitness before shaping. Ties get
the average of the scores of the tied positions, so equal fitness never produces an update direction.

Rank-based transforms (:func:`centered_rank`, :func:`nes_utilities`, and chains containing one) carry the mark
that :func:`is_rank_based` reads: their output is of order one whatever the fitness scale.
"""

from __future__ import annotations

from typing import Any, Callable

import jax
import jax.numpy as jnp

from evojax_rl.tree import flatten_population

Shaping = Callable[[jax.Array, Any], jax.Array]

__all__ = [
    "Shaping", "rankable", "finite_fitness", "identity", "centered_rank", "z_score", "min_max", "weight_decay",
    "nes_utilities", "chain", "is_rank_based",
]


def rankable(fitness: jax.Array) -> jax.Array:
    """NaN -> -inf, so that sorting puts it with the worst."""
    return jnp.where(jnp.isnan(fitness), -jnp.inf, fitness)


def finite_fitness(fitness: jax.Array) -> jax.Array:
    """Replaces NaN and -inf by a value strictly below every finite fitness (and +inf by one above).

    Solvers whose update uses fitness values (not only their order) need finite numbers; a failed candidate
    must still count as the worst. If no value is finite, every candidate gets 0 and the update carries no
    signal.
    """
    finite = jnp.isfinite(fitness)
    low = jnp.min(jnp.where(finite, fitness, jnp.inf))
    high = jnp.max(jnp.where(finite, fitness, -jnp.inf))
    any_finite = low < jnp.inf           # derived from the reduction above instead of a third one
    margin = jnp.maximum(high - low, 1.0)
    floor = jnp.where(any_finite, low - margin, 0.0)
    ceiling = jnp.where(any_finite, high + margin, 0.0)
    replaced = jnp.where(fitness == jnp.inf, ceiling, floor)
    return jnp.where(finite, fitness, replaced).astype(fitness.dtype)


def _preserves_finite(shape: Shaping) -> Shaping:
    """Marks a built-in transform whose output is finite whenever its input is, so that solvers can skip
    re-checking it (a user's own transform gets the check)."""
    shape.preserves_finite = True
    return shape


def _rank_based(shape: Shaping) -> Shaping:
    """Marks a transform whose output is a function of the ranks only (so of order one whatever the fitness
    scale): PEPG reads the mark to leave its sigma step unnormalised, as estool does with ``rank_fitness``."""
    shape.rank_based = True
    return shape


def is_rank_based(shaping: Shaping) -> bool:
    """True for :func:`centered_rank`, :func:`nes_utilities` and any :func:`chain` that contains one of them."""
    return bool(getattr(shaping, "rank_based", False))


def _check_fitness_vector(fitness) -> jax.Array:
    fitness = jnp.asarray(fitness)
    if fitness.ndim != 1:
        raise ValueError(f"shaping: fitness must be a vector of shape (pop_size,), got shape {fitness.shape}")
    if not jnp.issubdtype(fitness.dtype, jnp.floating):
        raise TypeError(f"shaping: fitness must be a float array, got dtype {fitness.dtype}")
    return fitness


def _tie_averaged(fitness: jax.Array, scores_ascending: jax.Array) -> jax.Array:
    """Gives each candidate ``scores_ascending[rank]``, averaged over the candidates it ties with.

    ``scores_ascending[j]`` is the score of the j-th smallest fitness. A tie group occupying sorted positions
    ``[left, right)`` gets the mean of those positions' scores. One sort, then the group bounds by a running
    max / min over the sorted order and a prefix sum: O(P log P), no P x P comparison matrix, and no
    ``searchsorted``, whose binary search is a while loop that costs a host round trip per iteration on GPU.
    """
    fitness = rankable(fitness)
    pop_size = fitness.shape[0]
    order = jnp.argsort(fitness)
    sorted_fitness = fitness[order]
    position = jnp.arange(pop_size)
    differs = sorted_fitness[1:] != sorted_fitness[:-1]
    starts_group = jnp.concatenate([jnp.ones(1, bool), differs])
    ends_group = jnp.concatenate([differs, jnp.ones(1, bool)])
    left = jax.lax.cummax(jnp.where(starts_group, position, 0))
    right = jax.lax.cummin(jnp.where(ends_group, position + 1, pop_size), reverse=True)
    prefix = jnp.concatenate([jnp.zeros(1, scores_ascending.dtype), jnp.cumsum(scores_ascending)])
    sorted_scores = (prefix[right] - prefix[left]) / (right - left).astype(scores_ascending.dtype)
    return jnp.zeros_like(sorted_scores).at[order].set(sorted_scores)


def identity() -> Shaping:
    """Leaves the fitness unchanged."""

    def shape(fitness, population=None):
        return _check_fitness_vector(fitness)

    return _preserves_finite(shape)


def centered_rank() -> Shaping:
    """Centered ranks in [-0.5, 0.5] (Salimans et al. 2017, section 2.1; estool's ``compute_centered_ranks``).

    The worst candidate gets -0.5, the best +0.5, equally spaced in between: ``rank / (P - 1) - 0.5`` with
    ranks 0..P-1 in ascending fitness. Invariant to any monotone transform of the fitness, which removes the
    influence of outliers. Tied candidates share the mean of their ranks.
    """

    def shape(fitness, population=None):
        fitness = _check_fitness_vector(fitness)
        pop_size = fitness.shape[0]
        positions = jnp.arange(pop_size, dtype=fitness.dtype) / max(pop_size - 1, 1) - 0.5
        return _tie_averaged(fitness, positions)

    return _rank_based(_preserves_finite(shape))


def z_score(epsilon: float = 1e-8) -> Shaping:
    """``(f - mean(f)) / (std(f) + epsilon)``: zero mean, unit variance across the population."""

    def shape(fitness, population=None):
        fitness = _check_fitness_vector(fitness)
        return (fitness - jnp.mean(fitness)) / (jnp.std(fitness) + epsilon)

    return _preserves_finite(shape)


def min_max(epsilon: float = 1e-8) -> Shaping:
    """``(f - min(f)) / (max(f) - min(f) + epsilon)``: the worst maps to 0, the best to (almost) 1."""

    def shape(fitness, population=None):
        fitness = _check_fitness_vector(fitness)
        low, high = jnp.min(fitness), jnp.max(fitness)
        return (fitness - low) / (high - low + epsilon)

    return _preserves_finite(shape)


def weight_decay(coefficient: float) -> Shaping:
    """L2 penalty on the parameters: ``f_i - coefficient * mean(theta_i ** 2)``.

    As estool's ``compute_weight_decay``: the mean (not the sum) of the squared parameters over all leaves of
    candidate i, so the coefficient does not depend on the network size. Usually chained after
    :func:`centered_rank`, so that the penalty is measured against ranks in [-0.5, 0.5].
    """
    if isinstance(coefficient, bool) or not isinstance(coefficient, (int, float)) or coefficient < 0:
        raise ValueError(f"weight_decay: coefficient must be a number >= 0, got {coefficient!r}")
    coefficient = float(coefficient)

    def shape(fitness, population):
        fitness = _check_fitness_vector(fitness)
        if population is None:
            raise ValueError("weight_decay: needs the population (shape(fitness, population)), got None")
        flat = flatten_population(population)
        if flat.shape[0] != fitness.shape[0]:
            raise ValueError(
                f"weight_decay: population has {flat.shape[0]} candidates but fitness has {fitness.shape[0]}"
            )
        return fitness - coefficient * jnp.mean(flat**2, axis=1).astype(fitness.dtype)

    return _preserves_finite(shape)


def nes_utilities() -> Shaping:
    """Rank-based utilities of natural evolution strategies (Wierstra et al. 2014, JMLR 15, eq. 19).

    For rank k = 1 (best) .. P: ``u_k = max(0, ln(P/2 + 1) - ln k) / sum_j max(0, ln(P/2 + 1) - ln j) - 1/P``.
    They sum to zero; the worse half of the population gets ``-1/P``. Ties share the mean utility.
    """

    def shape(fitness, population=None):
        fitness = _check_fitness_vector(fitness)
        pop_size = fitness.shape[0]
        rank_from_best = jnp.arange(1, pop_size + 1, dtype=fitness.dtype)
        raw = jnp.maximum(0.0, jnp.log(pop_size / 2 + 1) - jnp.log(rank_from_best))
        utilities_from_best = raw / jnp.sum(raw) - 1.0 / pop_size
        return _tie_averaged(fitness, utilities_from_best[::-1])

    return _rank_based(_preserves_finite(shape))


def chain(*transforms: Shaping) -> Shaping:
    """Applies ``transforms`` left to right; ``chain()`` is the identity."""
    for index, transform in enumerate(transforms):
        if not callable(transform):
            raise TypeError(f"chain: transform {index} must be callable, got {transform!r}")

    def shape(fitness, population=None):
        fitness = _check_fitness_vector(fitness)
        for transform in transforms:
            fitness = transform(fitness, population)
        return fitness

    if all(getattr(t, "preserves_finite", False) for t in transforms):
        _preserves_finite(shape)
    # Ranks followed by a small penalty (estool's rank_fitness with weight_decay) are still of order one.
    if any(is_rank_based(t) for t in transforms):
        _rank_based(shape)
    return shape
