"""SNES: separable natural evolution strategies.

Schaul, Glasmachers & Schmidhuber (2011), "High Dimensions and Heavy Tails for Natural Evolution
Strategies", GECCO, Algorithm 2 (and Wierstra et al. 2014, JMLR 15, Algorithm 6). The search distribution is
``N(mu, diag(sigma^2))``. With ``s_k ~ N(0, I)``, candidates ``z_k = mu + sigma * s_k`` and rank-based utilities
``u_k`` (:func:`evojax_rl.shaping.nes_utilities`, which sum to zero):

    grad_mu    = sum_k u_k s_k
    grad_sigma = sum_k u_k (s_k^2 - 1)
    mu    <- mu + eta_mu * sigma * grad_mu
    sigma <- sigma * exp(eta_sigma / 2 * grad_sigma)

Defaults (the paper's): population ``4 + floor(3 ln d)``, ``eta_mu = 1``, ``eta_sigma = (3 + ln d) / (5 sqrt d)``,
sigma 1.0, NES utilities.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from evojax_rl import shaping as shaping_lib
from evojax_rl.solvers import base, termination
from evojax_rl.solvers.cma_es import resolve_pop_size


def default_sigma_learning_rate(dimension: int) -> float:
    """``(3 + ln d) / (5 sqrt d)`` (Schaul et al. 2011, Table 1)."""
    return (3 + math.log(dimension)) / (5 * math.sqrt(dimension))


class SNESState(NamedTuple):
    mean: Any                 # pytree like params: mu
    sigma: jax.Array          # [D] per-parameter standard deviation
    best: base.BestSoFar
    generation: jax.Array


def snes(
    pop_size: int | None = None,
    *,
    dimension: int | None = None,
    sigma: float = 1.0,
    mean_learning_rate: float = 1.0,
    sigma_learning_rate: float | None = None,
    shaping: base.Shaping | None = None,
    tolerances: dict | termination.Tolerances | None = None,
) -> base.Solver:
    """Builds an SNES solver.

    Args:
      pop_size: candidates per generation (>= 2). Default (None) ``4 + floor(3 ln dimension)``, which needs
        ``dimension``.
      dimension: number of scalars in params; needed only for the default population, checked by ``init``.
      sigma: initial per-parameter standard deviation (> 0). Default 1.0.
      mean_learning_rate: ``eta_mu`` (> 0). Default 1.0.
      sigma_learning_rate: ``eta_sigma`` (> 0). Default ``(3 + ln d) / (5 sqrt d)`` for the params' size d.
      shaping: fitness transform whose output serves as the utilities. Default
        :func:`evojax_rl.shaping.nes_utilities`.
      tolerances: thresholds of ``stop`` (:class:`~evojax_rl.solvers.termination.Tolerances` or a dict).
        Default pycma's.

    Returns:
      A :class:`~evojax_rl.solvers.base.Solver` with ``stop`` (:func:`stop_conditions`); its state is
      :class:`SNESState`.
    """
    name = "snes"
    pop_size = resolve_pop_size(pop_size, dimension, solver=name)
    sigma = base.check_positive(sigma, "sigma", solver=name)
    mean_learning_rate = base.check_positive(mean_learning_rate, "mean_learning_rate", solver=name)
    if sigma_learning_rate is not None:
        sigma_learning_rate = base.check_positive(sigma_learning_rate, "sigma_learning_rate", solver=name)
    shaping = base.check_shaping(shaping_lib.nes_utilities() if shaping is None else shaping, solver=name)
    tolerances = termination.check_tolerances(tolerances, solver=name)

    def init(key: jax.Array, params) -> SNESState:
        del key
        base.check_params(params, solver=name)
        flat, _ = base.flatten(params)
        if dimension is not None and flat.size != dimension:
            raise ValueError(f"{name}: params has {flat.size} scalars but dimension={dimension} was given")
        return SNESState(
            mean=params,
            sigma=jnp.full(flat.shape, sigma, flat.dtype),
            best=base.init_best(params, flat.dtype),
            generation=jnp.zeros((), jnp.int32),
        )

    def ask(key: jax.Array, state: SNESState):
        flat_mean, unravel = base.flatten(state.mean)
        noise = jax.random.normal(key, (pop_size, flat_mean.size), flat_mean.dtype)
        return base.unflatten_population(unravel, flat_mean + state.sigma * noise), state

    def tell(state: SNESState, population, fitness) -> SNESState:
        fitness, flat_population, utilities = base.prepare_tell(
            state.mean, population, fitness, pop_size, shaping, solver=name)
        flat_mean, unravel = base.flatten(state.mean)
        utilities = utilities.astype(flat_mean.dtype)
        noise = (flat_population - flat_mean) / state.sigma
        eta_sigma = (default_sigma_learning_rate(flat_mean.size) if sigma_learning_rate is None
                     else sigma_learning_rate)
        grad_mean = utilities @ noise
        grad_sigma = utilities @ (noise**2 - 1)
        return SNESState(
            mean=unravel(flat_mean + mean_learning_rate * state.sigma * grad_mean),
            sigma=state.sigma * jnp.exp(eta_sigma / 2 * grad_sigma),
            best=base.update_best(state.best, population, fitness),
            generation=state.generation + 1,
        )

    def stop(state: SNESState) -> jax.Array:
        return termination.any_condition(stop_conditions(state, sigma0=sigma, tolerances=tolerances))

    return base.Solver(init=init, ask=ask, tell=tell, best=base.best_of, center=base.mean_of,
                       pop_size=pop_size, name=name, stop=stop)


def stop_conditions(state: SNESState, *, sigma0: float,
                    tolerances: termination.Tolerances = termination.Tolerances()) -> dict[str, jax.Array]:
    """pycma's state criteria for ``N(mu, diag(sigma^2))``: the per-coordinate sigma plays ``sigma sqrt(C_ii)``
    and ``D`` (no evolution path); ``tolupsigma`` is always False, as there is no global step size apart from
    the axes."""
    flat_mean, _ = base.flatten(state.mean)
    conditions = termination.distribution_conditions(
        flat_mean, state.sigma, jnp.ones_like(state.sigma), sigma0=sigma0, tolerances=tolerances,
        scales=state.sigma)
    conditions["tolupsigma"] = jnp.zeros((), bool)
    return conditions
