"""Simple genetic algorithm: selection, optional crossover, Gaussian mutation, elitism.

Such, Madhavan, Conti, Lehman, Stanley & Clune (2017), "Deep Neuroevolution: Genetic Algorithms Are a
Competitive Alternative for Training Deep Neural Networks for Reinforcement Learning", arXiv:1712.06567,
Algorithm 1: the best ``T`` candidates are the parents (truncation selection); each child is a uniformly
chosen parent plus ``sigma * eps``, ``eps ~ N(0, I)``; the elite is copied unchanged into the next generation
(and, on noisy tasks, re-evaluated there — the paper's elite re-evaluation). Options, as in estool's
SimpleGA and the classic GA literature:

- ``selection="roulette"``: fitness-proportionate selection over the whole population, with probabilities
  ``(f - min f) / sum(f - min f)`` (uniform when all fitness is equal);
- ``selection="tournament"``: each parent is the best of ``tournament_size`` candidates drawn uniformly;
- ``crossover="uniform"``: each gene from one of two parents with probability 1/2 (estool);
  ``crossover="one_point"``: genes before a uniform cut point from the first parent, after it from the second;
- ``sigma_decay``/``sigma_limit``: estool's mutation schedule.

The GA's "centre" is its elite: the best candidate of the last evaluated generation.

Defaults: sigma 0.1 decaying 0.999 per generation to 0.01 (estool), elite ratio 0.1 (at least one elite),
truncation ratio 0.1, no crossover.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from evojax_rl import shaping as shaping_lib
from evojax_rl.solvers import base

SELECTIONS = ("truncation", "roulette", "tournament")
CROSSOVERS = ("none", "uniform", "one_point")


class SimpleGAState(NamedTuple):
    population: jax.Array      # [P, D] the last evaluated generation, flat (before any tell: copies of params)
    fitness: jax.Array         # [P] its shaped fitness (before any tell: zeros, so selection is uniform)
    template: Any              # pytree like params, used to restore the structure (the initial params)
    sigma: jax.Array           # scalar mutation scale
    best: base.BestSoFar
    generation: jax.Array


def simple_ga(
    pop_size: int,
    *,
    sigma: float = 0.1,
    sigma_decay: float = 0.999,
    sigma_limit: float = 0.01,
    elite_ratio: float = 0.1,
    truncation_ratio: float = 0.1,
    selection: str = "truncation",
    tournament_size: int = 3,
    crossover: str = "none",
    shaping: base.Shaping | None = None,
) -> base.Solver:
    """Builds a simple GA.

    Args:
      pop_size: candidates per generation (>= 2).
      sigma: initial mutation standard deviation (> 0). Default 0.1.
      sigma_decay: per-generation decay of sigma, in (0, 1]. Default 0.999.
      sigma_limit: floor of the decayed sigma (> 0, at most sigma). Default 0.01.
      elite_ratio: fraction of the population copied unchanged, in [0, 1); at least one elite is kept.
        Default 0.1.
      truncation_ratio: with truncation selection, the fraction of best candidates that can be parents, in
        (0, 1]; at least one. Default 0.1.
      selection: one of ``"truncation"``, ``"roulette"``, ``"tournament"``. Default ``"truncation"``.
      tournament_size: candidates per tournament (>= 1). Default 3.
      crossover: one of ``"none"``, ``"uniform"``, ``"one_point"``. Default ``"none"`` (Such et al.).
      shaping: fitness transform used for selection. Default :func:`evojax_rl.shaping.identity`.

    Returns:
      A :class:`~evojax_rl.solvers.base.Solver`; its state is :class:`SimpleGAState`.
    """
    name = "simple_ga"
    pop_size = base.check_pop_size(pop_size, solver=name)
    sigma = base.check_positive(sigma, "sigma", solver=name)
    sigma_decay = base.check_fraction(sigma_decay, "sigma_decay", solver=name, include_low=False)
    sigma_limit = base.check_positive(sigma_limit, "sigma_limit", solver=name)
    if sigma_limit > sigma:
        raise ValueError(f"{name}: sigma_limit ({sigma_limit}) must not exceed sigma ({sigma})")
    elite_ratio = base.check_fraction(elite_ratio, "elite_ratio", solver=name, include_high=False)
    truncation_ratio = base.check_fraction(truncation_ratio, "truncation_ratio", solver=name, include_low=False)
    selection = base.check_choice(selection, "selection", SELECTIONS, solver=name)
    crossover = base.check_choice(crossover, "crossover", CROSSOVERS, solver=name)
    if isinstance(tournament_size, bool) or not isinstance(tournament_size, int) or not 1 <= tournament_size:
        raise ValueError(f"{name}: tournament_size must be an int >= 1, got {tournament_size!r}")
    shaping = base.check_shaping(shaping_lib.identity() if shaping is None else shaping, solver=name)
    elite_count = min(pop_size - 1, max(1, int(round(elite_ratio * pop_size))))
    parent_count = max(1, int(round(truncation_ratio * pop_size)))
    child_count = pop_size - elite_count

    def init(key: jax.Array, params) -> SimpleGAState:
        del key
        base.check_params(params, solver=name)
        flat, _ = base.flatten(params)
        return SimpleGAState(
            population=jnp.broadcast_to(flat, (pop_size, flat.size)),
            fitness=jnp.zeros(pop_size, flat.dtype),
            template=params,
            sigma=jnp.asarray(sigma, flat.dtype),
            best=base.init_best(params, flat.dtype),
            generation=jnp.zeros((), jnp.int32),
        )

    def select(key: jax.Array, fitness: jax.Array, order: jax.Array, count: int) -> jax.Array:
        """Indices of ``count`` parents into the last population."""
        if selection == "truncation":
            return order[jax.random.randint(key, (count,), 0, parent_count)]
        if selection == "roulette":
            weight = fitness - jnp.min(fitness)
            total = jnp.sum(weight)
            probabilities = jnp.where(total > 0, weight / jnp.where(total > 0, total, 1.0), 1.0 / pop_size)
            return jax.random.choice(key, pop_size, (count,), p=probabilities)
        entrants = jax.random.randint(key, (count, tournament_size), 0, pop_size)
        winners = jnp.argmax(fitness[entrants], axis=1)
        return jnp.take_along_axis(entrants, winners[:, None], axis=1)[:, 0]

    def recombine(key: jax.Array, first: jax.Array, second: jax.Array) -> jax.Array:
        if crossover == "uniform":
            return jnp.where(jax.random.bernoulli(key, 0.5, first.shape), first, second)
        cut = jax.random.randint(key, (first.shape[0], 1), 0, first.shape[1] + 1)
        return jnp.where(jnp.arange(first.shape[1]) < cut, first, second)

    def ask(key: jax.Array, state: SimpleGAState):
        select_key, mate_key, cross_key, mutate_key = jax.random.split(key, 4)
        _, unravel = base.flatten(state.template)
        order = base.descending_order(state.fitness)
        elites = state.population[order[:elite_count]]
        parents = state.population[select(select_key, state.fitness, order, child_count)]
        if crossover != "none":
            mates = state.population[select(mate_key, state.fitness, order, child_count)]
            parents = recombine(cross_key, parents, mates)
        noise = jax.random.normal(mutate_key, parents.shape, parents.dtype)
        children = parents + state.sigma * noise
        return base.unflatten_population(unravel, jnp.concatenate([elites, children], axis=0)), state

    def tell(state: SimpleGAState, population, fitness) -> SimpleGAState:
        fitness, flat_population, shaped = base.prepare_tell(
            state.template, population, fitness, pop_size, shaping, solver=name)
        return SimpleGAState(
            population=flat_population.astype(state.population.dtype),
            fitness=shaped.astype(state.fitness.dtype),
            template=state.template,
            sigma=jnp.maximum(state.sigma * sigma_decay, sigma_limit).astype(state.sigma.dtype),
            best=base.update_best(state.best, population, fitness),
            generation=state.generation + 1,
        )

    def center(state: SimpleGAState):
        _, unravel = base.flatten(state.template)
        return unravel(state.population[base.descending_order(state.fitness)[0]])

    return base.Solver(init=init, ask=ask, tell=tell, best=base.best_of, center=center,
                       pop_size=pop_size, name=name)
