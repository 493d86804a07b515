"""Mergeable running mean and variance (parallel Welford), for observation and reward statistics.

Statistics are accumulated per episode inside the rollout's scan (Welford's update, one sample at a time)
and merged across the whole population with the pairwise formula of Chan, Golub & LeVeque (1979), "Updating
formulae and a pairwise algorithm for computing sample variances":

    n = n_a + n_b,   delta = mean_b - mean_a,
    mean = mean_a + delta * n_b / n,   M2 = M2_a + M2_b + delta^2 * n_a * n_b / n

so the result does not depend on how the samples were split (up to float reassociation). ARS V2 (Mania et
al. 2018, Algorithm 2) normalises observations with exactly these statistics over every step of the whole
population, frozen while a generation is evaluated.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp


class RunningStats(NamedTuple):
    count: jax.Array   # () float32 number of samples (float so that huge counts do not overflow int32)
    mean: jax.Array    # [...] sample mean
    m2: jax.Array      # [...] sum of squared deviations from the mean


def init(shape: tuple[int, ...] = (), dtype=jnp.float32) -> RunningStats:
    """Empty statistics for samples of ``shape``."""
    return RunningStats(jnp.zeros((), dtype), jnp.zeros(shape, dtype), jnp.zeros(shape, dtype))


def update(stats: RunningStats, sample: jax.Array, include: jax.Array = True) -> RunningStats:
    """Adds one sample (Welford's update) where ``include`` is true, and leaves the statistics unchanged
    elsewhere. The masked branch is a select, not a multiplication by 0, so a NaN in a masked sample (a
    physics state after the episode ended) never leaks in."""
    count = stats.count + 1
    delta = sample - stats.mean
    mean = stats.mean + delta / count
    m2 = stats.m2 + delta * (sample - mean)
    include = jnp.asarray(include)
    return RunningStats(jnp.where(include, count, stats.count), jnp.where(include, mean, stats.mean),
                        jnp.where(include, m2, stats.m2))


def merge(a: RunningStats, b: RunningStats) -> RunningStats:
    """Statistics of the union of two sample sets (Chan et al. 1979)."""
    count = a.count + b.count
    safe = jnp.maximum(count, 1e-30)
    delta = b.mean - a.mean
    mean = a.mean + delta * (b.count / safe)
    m2 = a.m2 + b.m2 + delta**2 * (a.count * b.count / safe)
    return RunningStats(count, jnp.where(count > 0, mean, a.mean), m2)


def merge_batch(stats: RunningStats) -> RunningStats:
    """Merges statistics with a leading batch axis (one per episode) into one, in a single pass.

    Equivalent to folding :func:`merge` over the batch: the total mean is the count-weighted mean, and the
    total M2 adds each part's M2 and its between-part term ``n_i (mean_i - mean)^2``.
    """
    count = jnp.sum(stats.count)
    safe = jnp.maximum(count, 1e-30)
    weights = stats.count.reshape(stats.count.shape + (1,) * (stats.mean.ndim - 1))
    mean = jnp.sum(weights * stats.mean, axis=0) / safe
    m2 = jnp.sum(stats.m2, axis=0) + jnp.sum(weights * (stats.mean - mean) ** 2, axis=0)
    return RunningStats(count, mean, m2)


def variance(stats: RunningStats) -> jax.Array:
    """Population variance ``M2 / n`` (0 with fewer than one sample)."""
    return jnp.where(stats.count > 0, stats.m2 / jnp.maximum(stats.count, 1e-30), 0.0)


def standardize(stats: RunningStats, value: jax.Array, *, min_std: float = 1e-4,
                clip: float | None = None) -> jax.Array:
    """``(value - mean) / std`` with ``std`` floored at ``min_std``; identity until two samples are seen.

    The floor keeps constant features (zero variance, common in brax observations) from being divided by
    zero; ``clip`` bounds the result, as brax's training does, when not None.
    """
    std = jnp.sqrt(jnp.maximum(variance(stats), min_std**2))
    ready = stats.count >= 2
    normalized = jnp.where(ready, (value - stats.mean) / std, value)
    if clip is not None:
        normalized = jnp.clip(normalized, -clip, clip)
    return normalized


class ShiftedSums(NamedTuple):
    """Per-episode sums of ``x - shift`` and its square: the rollout's cheap per-step accumulator.

    Two adds and a multiply per step instead of Welford's division; with ``shift`` the frozen running mean
    the sums stay well conditioned (no large mean to cancel), and every episode shares the shift, so the
    batch's statistics follow from plain sums (:func:`from_shifted_sums`).
    """

    count: jax.Array     # [N]
    total: jax.Array     # [N, ...] sum of (x - shift)
    squares: jax.Array   # [N, ...] sum of (x - shift)^2


def init_sums(batch: int, shape: tuple[int, ...] = (), dtype=jnp.float32) -> ShiftedSums:
    return ShiftedSums(jnp.zeros(batch, dtype), jnp.zeros((batch, *shape), dtype), jnp.zeros((batch, *shape), dtype))


def accumulate(sums: ShiftedSums, sample: jax.Array, include: jax.Array, shift: jax.Array) -> ShiftedSums:
    """Adds ``sample [N, ...]`` where ``include [N]``; a select keeps NaN in excluded samples out."""
    mask = include.reshape(include.shape + (1,) * (sample.ndim - 1))
    deviation = jnp.where(mask, sample - shift, 0.0)
    return ShiftedSums(sums.count + include.astype(sums.count.dtype), sums.total + deviation,
                       sums.squares + deviation**2)


def from_shifted_sums(sums: ShiftedSums, shift: jax.Array) -> RunningStats:
    """The :class:`RunningStats` of every sample accumulated in ``sums`` (all episodes together)."""
    count = jnp.sum(sums.count)
    total = jnp.sum(sums.total, axis=0)
    safe = jnp.maximum(count, 1.0)
    mean = shift + total / safe
    m2 = jnp.maximum(jnp.sum(sums.squares, axis=0) - total**2 / safe, 0.0)
    return RunningStats(count, jnp.where(count > 0, mean, jnp.zeros_like(mean)), jnp.where(count > 0, m2, 0.0))


def standardizer(stats: RunningStats, *, min_std: float = 1e-4) -> tuple[jax.Array, jax.Array]:
    """``(shift, scale)`` such that ``(x - shift) * scale`` is :func:`standardize`'s result before clipping.

    Computed once per rollout, outside the step loop.
    """
    ready = stats.count >= 2
    std = jnp.sqrt(jnp.maximum(variance(stats), min_std**2))
    return jnp.where(ready, stats.mean, 0.0), jnp.where(ready, 1.0 / std, 1.0)
