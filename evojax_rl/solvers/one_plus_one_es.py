"""(1+1)-ES with the one-fifth success rule, and its (1+lambda) generalisation.

Rechenberg (1973), "Evolutionsstrategie"; in the form of Hansen, Arnold & Auger (2015), "Evolution
Strategies", Springer Handbook of Computational Intelligence, Algorithm 3: the parent ``x`` produces
``x' = x + sigma * z``, ``z ~ N(0, I)``; if ``f(x') >= f(x)`` (higher is better here) the offspring replaces the
parent; the step size follows ``sigma <- sigma * exp((success - 1/5) / d)`` with damping ``d = sqrt(n + 1)``,
so it grows after a success, shrinks after a failure and is stationary at a success rate of one fifth.

With ``pop_size = lambda > 1`` the parent produces lambda offspring, the best of them competes with the
parent, and ``success`` is the fraction of offspring at least as good as the parent — the same rule, with the
one-fifth target applied to the success rate per offspring.

The parent's fitness is not re-measured: on noisy tasks a lucky parent can stall the search (the classic
weakness of plus-selection). Shaping is applied per generation to the offspring and compared with the
parent's shaped value, so only per-candidate transforms (identity, weight decay) are meaningful here.

Defaults: one offspring per generation, sigma 1.0.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from evojax_rl import shaping as shaping_lib
from evojax_rl.solvers import base

SUCCESS_TARGET = 0.2


class OnePlusOneESState(NamedTuple):
    mean: Any                 # pytree like params: the parent
    parent_fitness: jax.Array  # scalar shaped fitness of the parent; -inf before the first tell
    sigma: jax.Array
    best: base.BestSoFar
    generation: jax.Array


def one_plus_one_es(
    pop_size: int = 1,
    *,
    sigma: float = 1.0,
    shaping: base.Shaping | None = None,
) -> base.Solver:
    """Builds a (1+1)-ES (``pop_size=1``) or (1+lambda)-ES with the one-fifth success rule.

    Args:
      pop_size: offspring per generation, lambda (>= 1). Default 1.
      sigma: initial step size (> 0). Default 1.0.
      shaping: per-candidate fitness transform (see the module docstring). Default
        :func:`evojax_rl.shaping.identity`.

    Returns:
      A :class:`~evojax_rl.solvers.base.Solver`; its state is :class:`OnePlusOneESState`.
    """
    name = "one_plus_one_es"
    pop_size = base.check_pop_size(pop_size, minimum=1, solver=name)
    sigma = base.check_positive(sigma, "sigma", solver=name)
    shaping = base.check_shaping(shaping_lib.identity() if shaping is None else shaping, solver=name)

    def init(key: jax.Array, params) -> OnePlusOneESState:
        del key
        base.check_params(params, solver=name)
        flat, _ = base.flatten(params)
        return OnePlusOneESState(
            mean=params,
            parent_fitness=jnp.asarray(-jnp.inf, flat.dtype),
            sigma=jnp.asarray(sigma, flat.dtype),
            best=base.init_best(params, flat.dtype),
            generation=jnp.zeros((), jnp.int32),
        )

    def ask(key: jax.Array, state: OnePlusOneESState):
        flat_mean, unravel = base.flatten(state.mean)
        noise = jax.random.normal(key, (pop_size, flat_mean.size), flat_mean.dtype)
        return base.unflatten_population(unravel, flat_mean + state.sigma * noise), state

    def tell(state: OnePlusOneESState, population, fitness) -> OnePlusOneESState:
        fitness = base.check_fitness(fitness, pop_size, solver=name)
        base.check_population(population, state.mean, pop_size, solver=name)
        flat_population = base.flatten_population(population)
        # Offspring are compared with the parent's value from an earlier generation, so the shaped values
        # must stay on the raw scale: failures stay -inf and can never replace the parent.
        candidate = shaping(base.rankable(fitness), population).astype(state.parent_fitness.dtype)
        candidate = base.rankable(candidate)
        flat_mean, unravel = base.flatten(state.mean)
        winner = jnp.argmax(candidate)
        replace = candidate[winner] >= state.parent_fitness
        # Before the first tell there is no parent fitness: any finite offspring counts as a success.
        success_rate = jnp.mean((candidate >= state.parent_fitness) & jnp.isfinite(candidate))
        damping = math.sqrt(flat_mean.size + 1)
        new_sigma = state.sigma * jnp.exp((success_rate - SUCCESS_TARGET) / damping)
        informative = jnp.any(jnp.isfinite(candidate))
        return OnePlusOneESState(
            mean=unravel(jnp.where(replace & informative, flat_population[winner], flat_mean)),
            parent_fitness=jnp.where(replace & informative, candidate[winner], state.parent_fitness),
            sigma=jnp.where(informative, new_sigma, state.sigma).astype(state.sigma.dtype),
            best=base.update_best(state.best, population, fitness),
            generation=state.generation + 1,
        )

    return base.Solver(init=init, ask=ask, tell=tell, best=base.best_of, center=base.mean_of,
                       pop_size=pop_size, name=name)
