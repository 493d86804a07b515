"""A whole black-box optimisation as one compiled program: ``lax.scan`` over ask -> evaluate -> tell.

This is the solver layer's own loop, for fitness functions of the parameters (benchmark objectives, or any
``fitness_fn(params) -> scalar``); physics tasks use the same pattern with rollouts in place of
``fitness_fn``.

Keys follow the library's rule: generation ``g`` uses ``fold_in(key, g)``, so a run split into several calls
(``start`` > 0) draws exactly the numbers of an uninterrupted one.
"""

from __future__ import annotations

import functools
import numbers
from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp

from evojax_rl.solvers.base import Solver

PyTree = Any


class Metrics(NamedTuple):
    """Per-generation statistics; each field has a leading axis of length ``generations``."""

    max_fitness: jax.Array      # best fitness in this generation's population (NaN-aware)
    mean_fitness: jax.Array     # mean over the finite fitness values of this generation
    best_fitness: jax.Array     # best fitness evaluated so far (solver.best)
    center_fitness: jax.Array   # fitness of solver.center after this generation's tell


class OptimizeResult(NamedTuple):
    state: Any                  # the final solver state
    metrics: Metrics


def generation_step(solver: Solver, fitness_fn: Callable[[PyTree], jax.Array], key: jax.Array):
    """Returns ``step(state, generation) -> (state, Metrics)``: one ask -> evaluate -> tell.

    ``fitness_fn`` maps one candidate (a pytree like params) to a scalar; it is vmapped over the population.
    """

    def step(state, generation):
        generation_key = jax.random.fold_in(key, generation)
        population, state = solver.ask(generation_key, state)
        fitness = jax.vmap(fitness_fn)(population)
        state = solver.tell(state, population, fitness)
        finite = jnp.isfinite(fitness)
        mean = jnp.sum(jnp.where(finite, fitness, 0.0)) / jnp.maximum(jnp.sum(finite), 1)
        metrics = Metrics(
            max_fitness=jnp.max(jnp.where(jnp.isnan(fitness), -jnp.inf, fitness)),
            mean_fitness=mean,
            best_fitness=solver.best(state)[1],
            center_fitness=fitness_fn(solver.center(state)),
        )
        return state, metrics

    return step


def optimize(
    solver: Solver,
    fitness_fn: Callable[[PyTree], jax.Array],
    params: PyTree,
    *,
    generations: int,
    key: jax.Array,
    state: Any = None,
    start: int = 0,
) -> OptimizeResult:
    """Runs ``generations`` generations of ``solver`` on ``fitness_fn`` in one jit-compiled ``lax.scan``.

    Args:
      solver: any :class:`~evojax_rl.solvers.base.Solver`.
      fitness_fn: ``candidate -> scalar`` to maximise; NaN and -inf are failures.
      params: the initial solution (used only when ``state`` is None).
      generations: number of generations (>= 1).
      key: PRNG key; generation g draws from ``fold_in(key, g)``.
      state: a solver state to continue from (e.g. the state of an earlier call); default ``solver.init``.
      start: index of the first generation, to continue a run with the same random numbers. Default 0.

    Returns:
      :class:`OptimizeResult` with the final state and :class:`Metrics` of shape ``[generations]``.
    """
    if isinstance(generations, bool) or not isinstance(generations, numbers.Integral) or generations < 1:
        raise ValueError(f"optimize: generations must be an int >= 1, got {generations!r}")
    if isinstance(start, bool) or not isinstance(start, numbers.Integral) or start < 0:
        raise ValueError(f"optimize: start must be an int >= 0, got {start!r}")
    if not callable(fitness_fn):
        raise TypeError(f"optimize: fitness_fn must be callable, got {fitness_fn!r}")
    if state is None:
        if start:
            raise ValueError(f"optimize: start={start} continues a run, which needs the state it continues from: "
                             "pass state=result.state of the earlier call as well (without it the run would "
                             "restart from solver.init on later generations' random numbers)")
        state = solver.init(key, params)
    return _run(solver, fitness_fn, int(generations))(state, key, jnp.asarray(start, jnp.int32))


@functools.lru_cache(maxsize=64)
def _run(solver: Solver, fitness_fn, generations: int):
    """The compiled scan, cached so that repeated calls with the same solver and function reuse it."""

    @jax.jit
    def run(state, key, start):
        step = generation_step(solver, fitness_fn, key)
        state, metrics = jax.lax.scan(step, state, start + jnp.arange(generations, dtype=jnp.int32))
        return OptimizeResult(state, metrics)

    return run
