"""One definition of a seed sweep's figures: across seeds.

Each seed gives one figure (its deployed policy's mean return over fresh episodes, or one of the task's
scores). A sweep's figure is the **mean over seeds** of those figures, **± their standard deviation across
seeds** (``ddof=0``: the spread of the seeds themselves), with the per-seed values listed. The final line of
``evojax-rl train --seeds``, ``evojax-rl eval`` of a sweep, its ``summary.json`` and ``evojax-rl report`` all
go through :func:`summarize` and :func:`describe`, so that they print the same numbers and say which they
are. (The mean over seeds of each seed's standard deviation over episodes, which the final line printed
before, measures episode noise within a seed, not how the seeds differ; it is no longer reported for sweeps.)

How sure the mean over a few seeds is: :func:`bootstrap_interval`, a percentile bootstrap of the mean
(seeded, hence deterministic; NumPy only). It stays inside the seeds' [min, max], so it never leaves the
task's range of returns, which mean ± 1.96 · sd did with 4 seeds (a band up to ~605 on CartPole, whose
maximum return is 500). With two seeds it is their min–max.
"""

from __future__ import annotations

from typing import NamedTuple, Sequence

import numpy as np

# What a sweep's figures are, in words (summary.json and eval.json keep it beside the numbers).
DEFINITION = "mean over seeds of each seed's figure, ± the std across seeds (ddof 0); per-seed values listed"
# The percentile bootstrap's resamples: its quantiles then vary by well under 1 % of the seeds' range.
RESAMPLES = 10_000


class AcrossSeeds(NamedTuple):
    """A figure over the seeds of a sweep.

    Attributes:
      seeds: the seeds, in the sweep's order.
      values: each seed's figure, in the same order.
      mean: the mean over seeds of ``values``.
      std: the standard deviation of ``values`` across seeds (``ddof=0``; 0 for a single seed).
    """

    seeds: tuple[int, ...]
    values: tuple[float, ...]
    mean: float
    std: float


def summarize(values: Sequence[float] | np.ndarray, seeds: Sequence[int] | None = None) -> AcrossSeeds:
    """The mean over seeds and the std across seeds of per-seed figures.

    Args:
      values: shape ``[seeds]``, one figure per seed (e.g. each seed's mean evaluation return).
      seeds: the seed of each value (default: ``0 .. len(values) - 1``).

    Raises ValueError for no values, or seeds of another length than the values.
    """
    values = np.asarray(values, dtype=np.float64).reshape(-1)
    if values.size == 0:
        raise ValueError("summarize needs at least one seed's value, got none")
    seeds = tuple(range(values.size)) if seeds is None else tuple(int(k) for k in seeds)
    if len(seeds) != values.size:
        raise ValueError(f"summarize: {values.size} values for {len(seeds)} seeds {list(seeds)}")
    return AcrossSeeds(seeds, tuple(float(v) for v in values), float(values.mean()), float(values.std()))


def bootstrap_interval(values: Sequence[float] | np.ndarray, *, confidence: float = 0.95,
                       resamples: int = RESAMPLES, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Percentile bootstrap interval of the mean over seeds (axis 0), ``(low, high)``.

    Args:
      values: shape ``[seeds, ...]``: per seed, a figure or a curve (e.g. ``[seeds, evaluations]``).
      confidence: the interval's coverage, in (0, 1). Default 0.95.
      resamples: bootstrap resamples of the seeds (with replacement). Default :data:`RESAMPLES`.
      seed: seed of the resampling; the same inputs give the same interval. Default 0.

    Returns:
      ``low, high`` of shape ``values.shape[1:]``, each between the seeds' min and max; for one seed, its value.
    """
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must lie in (0, 1), got {confidence!r}")
    values = np.asarray(values, dtype=np.float64)
    count = values.shape[0]
    if count == 1:
        return values[0].copy(), values[0].copy()
    rng = np.random.default_rng(seed)
    # How often each seed is drawn in each resample: the resampled means are then one matrix product.
    counts = rng.multinomial(count, np.full(count, 1.0 / count), size=resamples)         # [resamples, seeds]
    means = counts @ values.reshape(count, -1) / count                                   # [resamples, rest]
    tail = (1.0 - confidence) / 2
    low, high = np.quantile(means, [tail, 1.0 - tail], axis=0)
    return low.reshape(values.shape[1:]), high.reshape(values.shape[1:])


def describe(summary: AcrossSeeds, *, digits: int = 1, interval: bool = False) -> str:
    """``"390.6 ± 189.5 (mean ± std over 4 seeds; per seed 0: 500.0, 1: 120.3, 2: 500.0, 3: 442.1)"``.

    One seed: ``"388.0 (seed 0 alone)"``. ``interval=True`` adds the 95 % bootstrap interval of the mean
    (:func:`bootstrap_interval`) before the per-seed values. ``digits``: decimals shown. Default 1.
    """
    number = lambda value: f"{value:.{digits}f}"  # noqa: E731
    if len(summary.values) == 1:
        return f"{number(summary.mean)} (seed {summary.seeds[0]} alone)"
    band = ""
    if interval:
        low, high = bootstrap_interval(np.asarray(summary.values))
        band = f"; 95 % bootstrap interval of the mean {number(float(low))} to {number(float(high))}"
    per_seed = ", ".join(f"{k}: {number(v)}" for k, v in zip(summary.seeds, summary.values))
    return (f"{number(summary.mean)} ± {number(summary.std)} (mean ± std over {len(summary.values)} seeds{band}; "
            f"per seed {per_seed})")
