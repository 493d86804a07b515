"""Mergeable running statistics against numpy on the pooled samples."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from evojax_rl import normalize


def accumulate(samples, mask=None):
    stats = normalize.init(samples.shape[1:])
    for index, sample in enumerate(samples):
        stats = normalize.update(stats, jnp.asarray(sample), True if mask is None else bool(mask[index]))
    return stats


def test_welford_matches_numpy():
    samples = np.random.default_rng(0).normal(3.0, 2.0, size=(50, 4)).astype(np.float32)
    stats = accumulate(samples)
    assert float(stats.count) == 50
    np.testing.assert_allclose(stats.mean, samples.mean(axis=0), rtol=1e-5)
    np.testing.assert_allclose(normalize.variance(stats), samples.var(axis=0), rtol=1e-4)


def test_masked_samples_are_ignored_even_when_nan():
    samples = np.array([[1.0], [np.nan], [3.0], [np.inf]], np.float32)
    stats = accumulate(samples, mask=[True, False, True, False])
    assert float(stats.count) == 2
    np.testing.assert_allclose(stats.mean, [2.0])
    np.testing.assert_allclose(normalize.variance(stats), [1.0])


def test_merge_and_merge_batch_equal_pooled_statistics():
    rng = np.random.default_rng(1)
    parts = [rng.normal(i, 1 + i, size=(n, 3)).astype(np.float32) for i, n in enumerate([5, 17, 1, 30])]
    pooled = np.concatenate(parts)
    stats = [accumulate(p) for p in parts]
    merged = stats[0]
    for s in stats[1:]:
        merged = normalize.merge(merged, s)
    batch = normalize.merge_batch(jax.tree_util.tree_map(lambda *xs: jnp.stack(xs), *stats))
    for result in (merged, batch):
        assert float(result.count) == len(pooled)
        np.testing.assert_allclose(result.mean, pooled.mean(axis=0), rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(normalize.variance(result), pooled.var(axis=0), rtol=1e-4)
    empty = normalize.merge(normalize.init((3,)), normalize.init((3,)))
    assert float(empty.count) == 0 and np.all(np.isfinite(empty.mean))


def test_standardize_floor_clip_and_warm_up():
    stats = accumulate(np.array([[0.0, 5.0], [2.0, 5.0]], np.float32))   # std 1 and 0
    out = normalize.standardize(stats, jnp.array([3.0, 5.5]), min_std=0.1)
    np.testing.assert_allclose(out, [2.0, 5.0], rtol=1e-6)                 # (3-1)/1, (5.5-5)/0.1
    np.testing.assert_allclose(normalize.standardize(stats, jnp.array([30.0, 5.0]), clip=10.0), [10.0, 0.0])
    one = accumulate(np.array([[7.0, 7.0]], np.float32))
    np.testing.assert_array_equal(normalize.standardize(one, jnp.array([1.0, 2.0])), [1.0, 2.0])


def test_shifted_sums_give_the_pooled_statistics():
    rng = np.random.default_rng(2)
    samples = rng.normal(100.0, 0.5, size=(30, 3, 2)).astype(np.float32)   # [steps, episodes, features]
    include = rng.random((30, 3)) < 0.7
    shift = jnp.array([99.8, 100.1])
    sums = normalize.init_sums(3, (2,))
    for step, mask in zip(samples, include):
        poisoned = np.where(mask[:, None], step, np.nan)                       # excluded samples are NaN
        sums = normalize.accumulate(sums, jnp.asarray(poisoned), jnp.asarray(mask), shift)
    stats = normalize.from_shifted_sums(sums, shift)
    kept = samples[include]
    assert float(stats.count) == len(kept)
    np.testing.assert_allclose(stats.mean, kept.mean(axis=0), rtol=1e-6)
    np.testing.assert_allclose(normalize.variance(stats), kept.var(axis=0), rtol=2e-3)
    shift_, scale = normalize.standardizer(stats)
    np.testing.assert_allclose((kept[0] - shift_) * scale, normalize.standardize(stats, jnp.asarray(kept[0])),
                               rtol=1e-5)
