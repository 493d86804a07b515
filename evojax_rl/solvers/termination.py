"""Termination criteria: when a run has converged, stalled or degenerated, so that a restart can take over.

The criteria and their defaults are pycma's (Hansen, Akimoto & Baudis, pycma 4.x,
``cma.evolution_strategy._CMAStopDict._update`` and ``CMAOptions``), the ones BIPOP-CMA-ES restarts on
(Hansen 2009, "Benchmarking a BI-Population CMA-ES on the BBOB-2009 Function Testbed", GECCO workshop).
pycma minimises ``f``; the history below stores ``f = -fitness`` so that its comparisons read as pycma's.

Criteria of the distribution alone (:func:`distribution_conditions`, what ``Solver.stop(state)`` evaluates),
with ``sigma`` the step size, ``C`` the covariance (``D`` the square roots of its eigenvalues, ``B`` its
eigenvectors), ``p_c`` the rank-one path and ``sigma0`` the initial step size:

- ``tolx``: ``sigma sqrt(C_ii) < tolx`` and ``sigma |p_c,i| < tolx`` for every coordinate i (1e-11);
- ``tolfacupx``: ``sigma sqrt(C_ii) > tolfacupx sigma0`` for some i, the step size diverging (1e3);
- ``tolupsigma``: ``sigma / sigma0 / max(D) > tolupsigma``, sigma creeping up against C (1e20);
- ``noeffectcoord``: adding ``0.2 sigma sqrt(C_ii)`` leaves some coordinate of the mean unchanged;
- ``noeffectaxis``: adding ``0.1 sigma D_i B_i`` (axis ``i = generation mod n``) leaves the whole mean
  unchanged (full covariance only, as pycma's check is off for a diagonal one);
- ``tolconditioncov``: ``max(D) > sqrt(tolconditioncov) min(D)``, a condition number above 1e14.

Criteria of the fitness history (:class:`FitnessHistory`, updated after each ``tell`` by
:func:`update_history`, read by :func:`history_conditions`):

- ``tolfun``: this generation's f-range and that of the last ``10 + 30 n / lambda`` best values both below
  1e-11; ``tolfunhist``: the latter (at least 10 of them) below 1e-12;
- ``tolstagnation``: after more than ``n (5 + 100 / lambda)`` generations, with the run's best found more than
  ``tolstagnation / 2`` generations ago, the median of the most recent ``l`` recorded best values and of the
  recorded medians (recorded every 5th generation) is no better than that of the ``l`` before them,
  ``l = max(tolstagnation / 10, records / 10)``, ``tolstagnation = 100 + 100 n^1.5 / lambda``;
- ``tolflatfitness``: more than 1 generation in a row whose best f equals the f at rank ``0.75 lambda``;
- ``maxiter``: ``100 + 150 (n + 3)^2 / sqrt(lambda)`` generations.

The long records are a fixed-size buffer of ``records_capacity(n, lambda)`` entries, enough for a run of
``maxiter`` generations (pycma keeps up to 2e4): a run stopped by ``maxiter`` never fills it.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp

STATE_CRITERIA = ("tolx", "tolfacupx", "tolupsigma", "noeffectcoord", "noeffectaxis", "tolconditioncov")
HISTORY_CRITERIA = ("tolfun", "tolfunhist", "tolstagnation", "tolflatfitness", "maxiter")
CRITERIA = STATE_CRITERIA + HISTORY_CRITERIA
RECORD_EVERY = 5


class Tolerances(NamedTuple):
    """pycma's default thresholds; ``None`` for ``tolstagnation`` and ``maxiter`` means pycma's formula."""

    tolx: float = 1e-11
    tolfun: float = 1e-11
    tolfunhist: float = 1e-12
    tolfacupx: float = 1e3
    tolupsigma: float = 1e20
    tolconditioncov: float = 1e14
    tolflatfitness: int = 1
    tolstagnation: float | None = None
    maxiter: float | None = None


def check_tolerances(tolerances, *, solver: str) -> Tolerances:
    """``tolerances`` as :class:`Tolerances` (None: the defaults; a dict: its keys over the defaults)."""
    if tolerances is None:
        return Tolerances()
    if isinstance(tolerances, Tolerances):
        return tolerances
    if isinstance(tolerances, dict):
        unknown = sorted(set(tolerances) - set(Tolerances._fields))
        if unknown:
            raise ValueError(f"{solver}: tolerances has unknown keys {unknown}; allowed: {Tolerances._fields}")
        return Tolerances(**tolerances)
    raise TypeError(f"{solver}: tolerances must be a dict or termination.Tolerances, got {tolerances!r}")


def stagnation_generations(dimension: int, pop_size: int, tolerances: Tolerances = Tolerances()) -> float:
    """pycma's ``tolstagnation``: ``int(100 + 100 n^1.5 / lambda)`` unless set."""
    if tolerances.tolstagnation is not None:
        return float(tolerances.tolstagnation)
    return float(int(100 + 100 * dimension**1.5 / pop_size))


def max_generations(dimension: int, pop_size: int, tolerances: Tolerances = Tolerances()) -> float:
    """pycma's ``maxiter``: ``100 + 150 (n + 3)^2 / sqrt(lambda)`` unless set."""
    if tolerances.maxiter is not None:
        return float(tolerances.maxiter)
    return 100 + 150 * (dimension + 3) ** 2 / math.sqrt(pop_size)


def recent_length(dimension: int, pop_size: int) -> int:
    """Length of pycma's short best-f history, ``fit.hist``: ``floor(10 + 30 n / lambda)``."""
    return int(math.floor(10 + 30 * dimension / pop_size))


def records_capacity(dimension: int, pop_size: int, tolerances: Tolerances = Tolerances()) -> int:
    """Entries of the long records needed for a run of ``maxiter`` generations (at most pycma's 2e4)."""
    return int(min(2e4, math.ceil(max_generations(dimension, pop_size, tolerances) / RECORD_EVERY) + 2))


def distribution_conditions(mean, sigma, coordinate_scales, *, sigma0: float, tolerances: Tolerances = Tolerances(),
                            path=None, scales=None, eigenvectors=None, generation=None) -> dict[str, jax.Array]:
    """The state criteria (module docstring) of a Gaussian ``N(mean, sigma^2 C)``.

    Args:
      mean: [n] flat mean.
      sigma: scalar (or [n]) step size.
      coordinate_scales: [n] ``sqrt(C_ii)`` (so ``sigma * coordinate_scales`` is each coordinate's deviation).
      sigma0: the initial step size.
      path: [n] rank-one path ``p_c`` (None: none; ``tolx`` looks at the deviations only).
      scales: [n] ``D``, the square roots of C's eigenvalues (None: isotropic, ``D = 1``; ``tolconditioncov``
        and ``tolupsigma`` then look at ``sigma`` itself).
      eigenvectors: [n, n] ``B`` (columns) for ``noeffectaxis``, with ``generation`` (int) choosing the axis;
        None: ``noeffectaxis`` is False (diagonal covariances).

    Returns:
      ``{criterion: bool[]}`` for :data:`STATE_CRITERIA`.
    """
    deviation = sigma * coordinate_scales
    tolx = jnp.all(deviation < tolerances.tolx)
    if path is not None:
        tolx = tolx & jnp.all(sigma * jnp.abs(path) < tolerances.tolx)
    largest = jnp.max(scales) if scales is not None else jnp.ones((), deviation.dtype)
    sigma_max = jnp.max(sigma)
    conditions = {
        "tolx": tolx,
        "tolfacupx": jnp.any(deviation > sigma0 * tolerances.tolfacupx),
        "tolupsigma": sigma_max / sigma0 / largest > tolerances.tolupsigma,
        "noeffectcoord": jnp.any(mean == mean + 0.2 * deviation),
        "noeffectaxis": jnp.zeros((), bool),
        "tolconditioncov": jnp.zeros((), bool),
    }
    if scales is not None:
        conditions["tolconditioncov"] = jnp.max(scales) > math.sqrt(tolerances.tolconditioncov) * jnp.min(scales)
    if eigenvectors is not None:
        axis = jnp.mod(generation, mean.shape[0])
        step = 0.1 * sigma * scales[axis] * eigenvectors[:, axis]
        conditions["noeffectaxis"] = (generation > 0) & jnp.all(mean == mean + step)
    return conditions


def any_condition(conditions: dict[str, jax.Array]) -> jax.Array:
    """``bool[]``: whether any criterion of ``conditions`` holds."""
    return jnp.any(jnp.stack([jnp.asarray(value, bool) for value in conditions.values()]))


def condition_bits(conditions: dict[str, jax.Array]) -> jax.Array:
    """int32 bit mask: bit ``CRITERIA.index(name)`` set for each criterion that holds (for reporting)."""
    bits = jnp.zeros((), jnp.int32)
    for name, value in conditions.items():
        bits = bits | (jnp.asarray(value, jnp.int32) << CRITERIA.index(name))
    return bits


def criteria_names(bits) -> tuple[str, ...]:
    """The names in a :func:`condition_bits` mask (a Python int or a concrete array)."""
    bits = int(bits)
    return tuple(name for index, name in enumerate(CRITERIA) if bits >> index & 1)


class FitnessHistory(NamedTuple):
    """A run's fitness history for the history criteria; ``f = -fitness`` (pycma's minimisation sign)."""

    recent_best: jax.Array       # [L] best f of the most recent generations, most recent first (pycma fit.hist)
    recent_count: jax.Array      # int32 generations pushed into recent_best (not capped)
    current_range: jax.Array     # this generation's max f - min f over the finite values
    record_best: jax.Array       # [S] best f every 5th generation, most recent first (fit.histbest)
    record_median: jax.Array     # [S] median f every 5th generation (fit.histmedian)
    record_count: jax.Array      # int32 records pushed (capped at S)
    records_stagnant: jax.Array  # bool: the median comparison of tolstagnation at the last record
    run_best: jax.Array          # best f of the run
    run_best_evaluations: jax.Array  # int32 evaluations of the run when run_best was found (es.best.evals)
    evaluations: jax.Array       # int32 evaluations of the run
    generation: jax.Array        # int32 generations of the run (countiter)
    flat_generations: jax.Array  # int32 consecutive generations with flat fitness


def init_history(recent: int, records: int, dtype) -> FitnessHistory:
    """An empty history with ``recent`` short and ``records`` long entries (see :func:`recent_length`,
    :func:`records_capacity`; the regime with the smallest population needs the most)."""
    int32 = jnp.zeros((), jnp.int32)
    return FitnessHistory(
        recent_best=jnp.full(recent, jnp.nan, dtype), recent_count=int32,
        current_range=jnp.asarray(jnp.inf, dtype),
        record_best=jnp.full(records, jnp.nan, dtype), record_median=jnp.full(records, jnp.nan, dtype),
        record_count=int32, records_stagnant=jnp.zeros((), bool),
        run_best=jnp.asarray(jnp.inf, dtype), run_best_evaluations=int32, evaluations=int32, generation=int32,
        flat_generations=int32)


def _push(buffer, value):
    return jnp.concatenate([value[None].astype(buffer.dtype), buffer[:-1]])


def _window_median(values, start, stop):
    index = jnp.arange(values.shape[0])
    return jnp.nanmedian(jnp.where((index >= start) & (index < stop), values, jnp.nan))


def update_history(history: FitnessHistory, fitness: jax.Array, *, dimension: int, pop_size: int,
                   tolerances: Tolerances = Tolerances()) -> FitnessHistory:
    """The history after a generation of ``fitness [pop_size]`` (higher is better; non-finite values count as
    evaluations but not in the f statistics)."""
    f = jnp.where(jnp.isfinite(fitness), -fitness, jnp.inf).astype(history.run_best.dtype)
    ordered = jnp.sort(f)
    finite_count = jnp.sum(jnp.isfinite(ordered))
    best = ordered[0]
    worst = ordered[jnp.maximum(finite_count - 1, 0)]
    middle = pop_size // 2
    median = ordered[middle] if pop_size % 2 else (ordered[middle - 1] + ordered[middle]) / 2
    generation = history.generation + 1
    evaluations = history.evaluations + pop_size
    improved = best < history.run_best
    flat = ~(ordered[0] < ordered[int(0.75 * pop_size)])

    record = jnp.mod(generation, RECORD_EVERY) == 0
    record_best = jnp.where(record, _push(history.record_best, best), history.record_best)
    record_median = jnp.where(record, _push(history.record_median, median), history.record_median)
    record_count = jnp.where(record, jnp.minimum(history.record_count + 1, history.record_best.shape[0]),
                             history.record_count)

    def stagnant():
        window = jnp.floor(jnp.maximum(stagnation_generations(dimension, pop_size, tolerances) / 10,
                                       record_count / 10))
        return ((_window_median(record_median, 0, window) >= _window_median(record_median, window, 2 * window))
                & (_window_median(record_best, 0, window) >= _window_median(record_best, window, 2 * window))
                & (2 * window < record_count))

    records_stagnant = jax.lax.cond(record & (record_count > 100), stagnant,
                                    lambda: history.records_stagnant & ~record)
    return FitnessHistory(
        recent_best=_push(history.recent_best, best), recent_count=history.recent_count + 1,
        current_range=worst - best,
        record_best=record_best, record_median=record_median, record_count=record_count,
        records_stagnant=records_stagnant,
        run_best=jnp.where(improved, best, history.run_best),
        run_best_evaluations=jnp.where(improved, evaluations, history.run_best_evaluations),
        evaluations=evaluations, generation=generation,
        flat_generations=jnp.where(flat, history.flat_generations + 1, 0),
    )


def history_conditions(history: FitnessHistory, *, dimension: int, pop_size: int,
                       tolerances: Tolerances = Tolerances()) -> dict[str, jax.Array]:
    """``{criterion: bool[]}`` for :data:`HISTORY_CRITERIA` (module docstring) with population ``pop_size``."""
    length = recent_length(dimension, pop_size)
    valid = jnp.arange(history.recent_best.shape[0]) < jnp.minimum(history.recent_count, length)
    recent_range = (jnp.max(jnp.where(valid, history.recent_best, -jnp.inf))
                    - jnp.min(jnp.where(valid, history.recent_best, jnp.inf)))
    recent_range = jnp.where(jnp.isnan(recent_range), jnp.inf, recent_range)
    counted = jnp.minimum(history.recent_count, length)
    stagnation = stagnation_generations(dimension, pop_size, tolerances)
    window = jnp.maximum(stagnation / 10, history.record_count / 10)
    return {
        "tolfun": (history.recent_count > 0) & (history.current_range < tolerances.tolfun)
                  & (recent_range < tolerances.tolfun),
        "tolfunhist": (counted > 9) & (recent_range < tolerances.tolfunhist),
        "tolstagnation": ((window <= history.generation)
                          & (history.generation > dimension * (5 + 100 / pop_size))
                          & ((history.evaluations - history.run_best_evaluations) / pop_size > stagnation / 2)
                          & history.records_stagnant),
        "tolflatfitness": history.flat_generations > tolerances.tolflatfitness,
        "maxiter": history.generation >= max_generations(dimension, pop_size, tolerances),
    }
