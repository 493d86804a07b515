"""The solver protocol and the helpers every solver shares.

A solver is a :class:`Solver`: a NamedTuple of pure functions built by a factory that closes over the
hyperparameters, the way optax builds a ``GradientTransformation``. Nothing is traced but arrays; every random
draw takes an explicit key; the state is a NamedTuple of arrays (and pytrees of arrays), so ``jax.jit``,
``jax.vmap`` over (key, state) pairs and ``jax.lax.scan`` over generations all apply to it.

Higher fitness is better everywhere. NaN and -inf rank worst and never reach the state.

Internally the distribution-based solvers work on one flat vector per candidate: ``params`` (any pytree of
float arrays) is raveled with :func:`jax.flatten_util.ravel_pytree`, and the population is returned with the
structure of ``params`` plus a leading axis of length ``pop_size``.
"""

from __future__ import annotations

import math
import numbers
from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp

from evojax_rl.suggest import closest_hint

from evojax_rl.shaping import finite_fitness, rankable
from evojax_rl.tree import flatten, flatten_population, param_count, unflatten_population  # noqa: F401 (re-exported)

PyTree = Any
Shaping = Callable[[jax.Array, PyTree], jax.Array]


class Solver(NamedTuple):
    """A black-box optimiser as pure functions.

    Attributes:
      init: ``init(key, params) -> state``. ``params`` is any pytree of float arrays: the initial solution or
        mean of the search distribution.
      ask: ``ask(key, state) -> (population, state)``. ``population`` has the structure of ``params`` with a
        leading axis of length ``pop_size``.
      tell: ``tell(state, population, fitness) -> state``. ``fitness`` is a float array of shape
        ``[pop_size]``; higher is better; NaN and -inf rank worst.
      best: ``best(state) -> (params, fitness)``: the best candidate evaluated so far (its raw fitness;
        ``-inf`` before any tell).
      center: ``center(state) -> params``: the search distribution's centre (the mean for ES and CMA-ES, the
        elite for a GA), i.e. what one deploys.
      pop_size: the number of candidates ``ask`` returns (a Python int, never traced).
      name: the solver's registry name.
      normalize_obs: the observation normalisation the algorithm requires of the rollout that scores its
        candidates: ``True`` (running mean/std normalisation, e.g. ARS V2), ``False`` (raw observations,
        e.g. ARS V1), or ``None`` (default: no requirement; the caller's setting decides). The generation
        follows a ``True``/``False`` requirement and refuses an explicit setting that contradicts it.
    """

    init: Callable[[jax.Array, PyTree], Any]
    ask: Callable[[jax.Array, Any], tuple[PyTree, Any]]
    tell: Callable[[Any, PyTree, jax.Array], Any]
    best: Callable[[Any], tuple[PyTree, jax.Array]]
    center: Callable[[Any], PyTree]
    pop_size: int
    name: str
    normalize_obs: bool | None = None


def resolve_normalize_obs(solver: Solver, normalize_obs: bool | None, *, default: bool = True) -> bool:
    """The observation normalisation to score ``solver``'s candidates with.

    ``normalize_obs`` is the caller's setting (None: unset). A solver without a requirement
    (``solver.normalize_obs is None``) gets the setting, or ``default`` when it is unset; a solver with one gets
    its requirement when the setting is unset, and a ValueError naming both when the setting contradicts it.
    """
    required = getattr(solver, "normalize_obs", None)
    if required is None:
        return default if normalize_obs is None else bool(normalize_obs)
    if normalize_obs is None or bool(normalize_obs) == required:
        return required
    raise ValueError(
        f"{solver.name}: this solver requires normalize_obs={required} (its algorithm's observation "
        f"normalisation), but normalize_obs={normalize_obs} was given; leave normalize_obs unset, or build the "
        f"solver with settings that require {bool(normalize_obs)} (ARS: variant V2/V2-t normalises, V1/V1-t/BRS "
        "do not)"
    )


class BestSoFar(NamedTuple):
    """The best candidate seen so far and its raw (unshaped) fitness."""

    params: PyTree
    fitness: jax.Array


# --------------------------------------------------------------------------------------------------------------
# Validation: runs in Python on static values (hyperparameters, shapes, dtypes), before anything is traced.


def check_pop_size(pop_size, *, minimum: int = 2, even: bool = False, solver: str) -> int:
    """Returns ``pop_size`` as an int, or raises naming the argument and what is allowed."""
    if isinstance(pop_size, bool) or not isinstance(pop_size, numbers.Integral):
        raise TypeError(f"{solver}: pop_size must be an int >= {minimum}, got {pop_size!r}")
    if pop_size < minimum:
        raise ValueError(f"{solver}: pop_size must be >= {minimum}, got {pop_size}")
    if even and pop_size % 2:
        raise ValueError(
            f"{solver}: pop_size must be even with antithetic (mirrored) sampling, got {pop_size}; "
            f"use {pop_size + 1} or {pop_size - 1}, or antithetic=False where the solver allows it"
        )
    return int(pop_size)


def check_positive(value, name: str, *, solver: str, allow_zero: bool = False) -> float:
    """Returns ``value`` as a float, or raises unless it is a finite number > 0 (>= 0 with ``allow_zero``)."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise TypeError(f"{solver}: {name} must be a number, got {value!r}")
    value = float(value)
    bad = not math.isfinite(value) or (value < 0 if allow_zero else value <= 0)
    if bad:
        bound = ">= 0" if allow_zero else "> 0"
        raise ValueError(f"{solver}: {name} must be finite and {bound}, got {value}")
    return value


def check_fraction(value, name: str, *, solver: str, low: float = 0.0, high: float = 1.0,
                   include_low: bool = True, include_high: bool = True) -> float:
    """Returns ``value`` as a float in the interval, or raises naming the argument and the interval."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise TypeError(f"{solver}: {name} must be a number, got {value!r}")
    value = float(value)
    ok_low = value >= low if include_low else value > low
    ok_high = value <= high if include_high else value < high
    if not (ok_low and ok_high):
        interval = ("[" if include_low else "(") + f"{low}, {high}" + ("]" if include_high else ")")
        raise ValueError(f"{solver}: {name} must lie in {interval}, got {value}")
    return value


def check_choice(value, name: str, allowed, *, solver: str) -> str:
    """Returns ``value`` if it is one of ``allowed``; otherwise raises, suggesting the closest name."""
    if value in allowed:
        return value
    raise ValueError(f"{solver}: {name} must be one of {tuple(allowed)}, got {value!r}{closest_hint(value, allowed)}")


def check_shaping(shaping, *, solver: str) -> Shaping:
    if not callable(shaping):
        raise TypeError(
            f"{solver}: shaping must be a callable (fitness, population) -> fitness, such as "
            f"evojax_rl.shaping.centered_rank(); got {shaping!r}"
        )
    return shaping


def check_params(params, *, solver: str) -> None:
    """Every leaf of ``params`` must be a float array (no ints, bools or Python objects)."""
    leaves = jax.tree_util.tree_leaves(params)
    if not leaves:
        raise ValueError(f"{solver}: params must contain at least one float array, got {params!r}")
    for path, leaf in jax.tree_util.tree_leaves_with_path(params):
        dtype = getattr(leaf, "dtype", None)
        if dtype is None or not jnp.issubdtype(dtype, jnp.floating):
            where = jax.tree_util.keystr(path) or "params"
            raise TypeError(
                f"{solver}: every leaf of params must be a float array; {where} has "
                f"{'dtype ' + str(dtype) if dtype is not None else 'type ' + type(leaf).__name__}"
            )


def check_fitness(fitness, pop_size: int, *, solver: str) -> jax.Array:
    """Checks shape and dtype of ``fitness`` (static facts, so this runs at trace time as well)."""
    dtype = getattr(fitness, "dtype", None)
    shape = getattr(fitness, "shape", None)
    if dtype is None or not jnp.issubdtype(dtype, jnp.floating):
        raise TypeError(
            f"{solver}: fitness must be a float array of shape ({pop_size},), got "
            f"{'dtype ' + str(dtype) if dtype is not None else type(fitness).__name__}; "
            "cast it with fitness.astype(jnp.float32)"
        )
    if tuple(shape) != (pop_size,):
        raise ValueError(f"{solver}: fitness must have shape ({pop_size},) (one value per candidate), got {shape}")
    return jnp.asarray(fitness)


def check_population(population, template, pop_size: int, *, solver: str) -> None:
    """The population passed to ``tell`` must have the structure of ``params`` plus a leading pop axis."""
    pop_def = jax.tree_util.tree_structure(population)
    ref_def = jax.tree_util.tree_structure(template)
    if pop_def != ref_def:
        raise ValueError(f"{solver}: population must have the structure of params {ref_def}, got {pop_def}")
    for leaf, ref in zip(jax.tree_util.tree_leaves(population), jax.tree_util.tree_leaves(template)):
        expected = (pop_size, *jnp.shape(ref))
        if tuple(jnp.shape(leaf)) != expected:
            raise ValueError(
                f"{solver}: population leaves must have shape (pop_size, *param_shape) = {expected}, "
                f"got {tuple(jnp.shape(leaf))}"
            )


# --------------------------------------------------------------------------------------------------------------
# Fitness bookkeeping shared by every solver.


def shape_fitness(shaping: Shaping, fitness: jax.Array, population: PyTree) -> jax.Array:
    """Applies a shaping transform to finite fitness values; the result is finite too."""
    shaped = shaping(finite_fitness(fitness), population)
    if getattr(shaping, "preserves_finite", False):
        return shaped
    return finite_fitness(shaped)


def init_best(params: PyTree, dtype) -> BestSoFar:
    return BestSoFar(params=params, fitness=jnp.asarray(-jnp.inf, dtype=dtype))


def update_best(best: BestSoFar, population: PyTree, fitness: jax.Array) -> BestSoFar:
    """Keeps the higher of the incumbent and this generation's best. NaN never wins."""
    fitness = rankable(fitness)
    index = jnp.argmax(fitness)
    candidate_fitness = fitness[index].astype(best.fitness.dtype)
    better = candidate_fitness > best.fitness
    candidate = jax.tree_util.tree_map(lambda leaf: leaf[index], population)
    params = jax.tree_util.tree_map(lambda new, old: jnp.where(better, new, old), candidate, best.params)
    return BestSoFar(params=params, fitness=jnp.where(better, candidate_fitness, best.fitness))


def descending_order(fitness: jax.Array) -> jax.Array:
    """Indices that sort fitness from best to worst; NaN and -inf last."""
    return jnp.argsort(-rankable(fitness), stable=True)


def prepare_tell(state_template: PyTree, population: PyTree, fitness, pop_size: int, shaping: Shaping,
                 *, solver: str) -> tuple[jax.Array, jax.Array, jax.Array]:
    """The common start of every ``tell``: checks, flattening and shaping.

    Returns ``(fitness, flat_population [P, D], shaped_fitness [P])``; ``fitness`` is the raw array (for
    best-so-far tracking), ``shaped_fitness`` is finite.
    """
    fitness = check_fitness(fitness, pop_size, solver=solver)
    check_population(population, state_template, pop_size, solver=solver)
    flat_population = flatten_population(population)
    shaped = shape_fitness(shaping, fitness, population)
    return fitness, flat_population, shaped


def sample_normal(key: jax.Array, pop_size: int, dimension: int, dtype, *, antithetic: bool) -> jax.Array:
    """Standard normal noise [pop_size, dimension]; mirrored pairs ``(e_i, -e_i)`` when ``antithetic``.

    The mirrored half follows the first half (row i and row i + pop_size/2 are a pair), as in estool.
    """
    if antithetic:
        half = jax.random.normal(key, (pop_size // 2, dimension), dtype)
        return jnp.concatenate([half, -half], axis=0)
    return jax.random.normal(key, (pop_size, dimension), dtype)


def best_of(state) -> tuple[PyTree, jax.Array]:
    """``Solver.best`` for every state with a ``best: BestSoFar`` field."""
    return state.best.params, state.best.fitness


def mean_of(state) -> PyTree:
    """``Solver.center`` for distribution-based solvers whose state has a ``mean`` pytree."""
    return state.mean
