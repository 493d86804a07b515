"""(1+1)-ES with the one-fifth success rule, and its (1+lambda) generalisation.

Rechenberg (1973), "Evolutionsstrategie"; in the form of Hansen, Arnold & Auger (2015), "Evolution
Strategies", Springer Handbook of Computational Intelligence, Algorithm 3: the parent ``x`` produces
``x' = x + sigma * z``, ``z ~ N(0, I)``; if ``f(x') >= f(x)`` (higher is better here) the offspring replaces the
parent; the step size follows ``sigma <- sigma * exp((success - 1/5) / d)`` with damping ``d = sqrt(n + 1)``,
so it grows after a success, shrinks after a failure and is stationary at a success rate of one fifth.

The starting point is evaluated first, as in Algorithm 3 (``f(x_0)`` before the loop): the first ``ask``
(``generation == 0``) returns the parent itself in slot 0, and the first ``tell`` takes slot 0's value as the
parent's fitness. With ``pop_size = 1`` that generation only scores the parent (sigma does not change); with
``pop_size = lambda > 1`` slots 1..lambda-1 of that generation are already offspring. The state's
``generation`` counter is the flag, so the state has the same fields as before the parent was scored.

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
from evojax_rl.solvers import base, termination

SUCCESS_TARGET = 0.2


class OnePlusOneESState(NamedTuple):
    mean: Any                 # pytree like params: the parent
    parent_fitness: jax.Array  # scalar shaped fitness of the parent; -inf before the first tell (and while
                               # the parent has no finite fitness)
    sigma: jax.Array
    best: base.BestSoFar
    generation: jax.Array


def one_plus_one_es(
    pop_size: int = 1,
    *,
    sigma: float = 1.0,
    shaping: base.Shaping | None = None,
    tolerances: dict | termination.Tolerances | None = None,
) -> base.Solver:
    """Builds a (1+1)-ES (``pop_size=1``) or (1+lambda)-ES with the one-fifth success rule.

    Args:
      pop_size: offspring per generation, lambda (>= 1). Default 1.
      sigma: initial step size (> 0). Default 1.0.
      shaping: per-candidate fitness transform (see the module docstring). Default
        :func:`evojax_rl.shaping.identity`.
      tolerances: thresholds of ``stop`` (:class:`~evojax_rl.solvers.termination.Tolerances` or a dict).
        Default pycma's.

    Returns:
      A :class:`~evojax_rl.solvers.base.Solver` with ``stop`` (:func:`stop_conditions`); its state is
      :class:`OnePlusOneESState`.
    """
    name = "one_plus_one_es"
    pop_size = base.check_pop_size(pop_size, minimum=1, solver=name)
    sigma = base.check_positive(sigma, "sigma", solver=name)
    shaping = base.check_shaping(shaping_lib.identity() if shaping is None else shaping, solver=name)
    tolerances = termination.check_tolerances(tolerances, solver=name)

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
        # Algorithm 3 scores x_0 before the first offspring: slot 0 of the first generation is the parent.
        parent_slot = (state.generation == 0) & (jnp.arange(pop_size) == 0)
        noise = jnp.where(parent_slot[:, None], jnp.zeros_like(noise), noise)
        return base.unflatten_population(unravel, flat_mean + state.sigma * noise), state

    def tell(state: OnePlusOneESState, population, fitness) -> OnePlusOneESState:
        fitness = base.check_fitness(fitness, pop_size, solver=name, params_dtype=state.sigma.dtype)
        base.check_population(population, state.mean, pop_size, solver=name)
        flat_population = base.flatten_population(population)
        # Offspring are compared with the parent's value from an earlier generation, so the shaped values
        # must stay on the raw scale: failures stay -inf and can never replace the parent.
        candidate = shaping(base.rankable(fitness), population).astype(state.parent_fitness.dtype)
        candidate = base.rankable(candidate)
        first = state.generation == 0
        # In the first generation slot 0 is the parent itself (see ask): its value is the parent's fitness,
        # and only the other slots are offspring.
        parent_fitness = jnp.where(first, candidate[0], state.parent_fitness)
        offspring = ~(first & (jnp.arange(pop_size) == 0))
        candidate = jnp.where(offspring, candidate, -jnp.inf)
        flat_mean, unravel = base.flatten(state.mean)
        winner = jnp.argmax(candidate)
        replace = candidate[winner] >= parent_fitness
        # While the parent has no finite fitness, any finite offspring counts as a success.
        successes = (candidate >= parent_fitness) & jnp.isfinite(candidate)
        success_rate = jnp.sum(successes) / jnp.maximum(jnp.sum(offspring), 1)
        damping = math.sqrt(flat_mean.size + 1)
        new_sigma = state.sigma * jnp.exp((success_rate - SUCCESS_TARGET) / damping)
        # A generation without finite offspring (the parent-only first generation with pop_size 1, or one
        # where every offspring failed) leaves the step size and the parent as they were.
        informative = jnp.any(jnp.isfinite(candidate))
        moved = replace & informative
        return OnePlusOneESState(
            mean=unravel(jnp.where(moved, flat_population[winner], flat_mean)),
            parent_fitness=jnp.where(moved, candidate[winner], parent_fitness),
            sigma=jnp.where(informative, new_sigma, state.sigma).astype(state.sigma.dtype),
            best=base.update_best(state.best, population, fitness),
            generation=state.generation + 1,
        )

    def stop(state: OnePlusOneESState) -> jax.Array:
        return termination.any_condition(stop_conditions(state, sigma0=sigma, tolerances=tolerances))

    return base.Solver(init=init, ask=ask, tell=tell, best=base.best_of, center=base.mean_of,
                       pop_size=pop_size, name=name, stop=stop)


def stop_conditions(state: OnePlusOneESState, *, sigma0: float,
                    tolerances: termination.Tolerances = termination.Tolerances()) -> dict[str, jax.Array]:
    """pycma's state criteria for the isotropic ``N(x, sigma^2 I)`` (``C = I``: no path, no condition)."""
    flat_mean, _ = base.flatten(state.mean)
    return termination.distribution_conditions(
        flat_mean, state.sigma, jnp.ones_like(flat_mean), sigma0=sigma0, tolerances=tolerances)
