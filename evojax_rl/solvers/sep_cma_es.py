"""Separable CMA-ES: CMA-ES with a diagonal covariance matrix, for large dimensions.

Ros & Hansen (2008), "A Simple Modification in CMA-ES Achieving Linear Time and Space Complexity", PPSN X,
LNCS 5199, 296-305. The covariance is restricted to its diagonal ``c`` (``C = diag(c)``, ``B = I``,
``D = sqrt(c)``), so sampling and the update cost O(n) per candidate instead of O(n^2) and no
eigendecomposition is needed. Because a diagonal has n instead of n (n + 1) / 2 free parameters, the
covariance learning rates are multiplied by ``(n + 2) / 3`` (section 3 of the paper):
``c_1' = c_1 (n + 2) / 3``, ``c_mu' = min(1 - c_1', c_mu (n + 2) / 3)``.

Everything else is the full CMA-ES of :mod:`evojax_rl.solvers.cma_es` (Hansen's tutorial, arXiv:1604.00772;
equation numbers refer to it), written here for the diagonal: the weights and constants of its Table 1
(:func:`~evojax_rl.solvers.cma_es.cma_constants`) with positive recombination weights only, as in the paper
(active CMA's negative weights are defined for the full matrix); the mean, the step-size path and the rank-one
path as in the full algorithm with ``C^{-1/2} = diag(c)^{-1/2}``; the covariance update of eq. 47 taken on the
diagonal. The safeguards are the full algorithm's: the flat-fitness rule, sigma changing by at most a factor
``e`` per generation, the diagonal floored at the smallest positive float, a generation without finite fitness
leaving the distribution unchanged.

The state is :class:`~evojax_rl.solvers.cma_es.CMAESState` with ``covariance`` and ``scales`` of shape ``[n]``
(the diagonal and its square root) and an empty ``eigenvectors`` (``B`` is the identity).

Defaults: population ``4 + floor(3 ln n)``, sigma 1.0, the tutorial's step-size constants.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np

from evojax_rl import shaping as shaping_lib
from evojax_rl.solvers import base, termination
from evojax_rl.solvers.cma_es import (
    MAX_LOG_SIGMA_CHANGE,
    CMAConstants,
    CMAESState,
    check_constants,
    check_flat_fitness,
    cma_constants,
    flat_fitness_step,
    resolve_pop_size,
)

__all__ = ["CMAESState", "sep_cma_constants", "sep_cma_es", "stop_conditions"]


def sep_cma_constants(dimension: int, pop_size: int, *, constants: str = "tutorial") -> CMAConstants:
    """The full CMA-ES constants without active weights, with ``c_1`` and ``c_mu`` raised by ``(n + 2) / 3``."""
    c = cma_constants(dimension, pop_size, active=False, constants=constants)
    # Ros & Hansen (2008), section 3: a diagonal C has n, not n^2 / 2, degrees of freedom, so it can learn
    # (n + 2) / 3 times faster; c_1 + c_mu stays at most 1.
    c_1 = c.c_1 * (dimension + 2) / 3
    c_mu = min(1 - c_1, c.c_mu * (dimension + 2) / 3)
    return c._replace(c_1=c_1, c_mu=c_mu)


def sep_cma_es(
    pop_size: int | None = None,
    *,
    dimension: int | None = None,
    sigma: float = 1.0,
    constants: str = "tutorial",
    flat_fitness: str | None = None,
    shaping: base.Shaping | None = None,
    tolerances: dict | termination.Tolerances | None = None,
) -> base.Solver:
    """Builds a separable (diagonal) CMA-ES solver.

    Args:
      pop_size: lambda (>= 2). Default (None) ``4 + floor(3 ln dimension)``, which needs ``dimension``.
      dimension: number of scalars in params; needed only for the default population, checked by ``init``.
      sigma: initial step size (> 0). Default 1.0.
      constants: the step-size constants ``c_sigma, d_sigma``, ``"tutorial"`` or ``"pycma"`` (see
        :mod:`evojax_rl.solvers.cma_es`). Default ``"tutorial"``.
      flat_fitness: ``"widen"`` or ``"keep"``, as :func:`~evojax_rl.solvers.cma_es.cma_es`'s (default: the
        constant set's).
      shaping: fitness transform applied before ranking. Default :func:`evojax_rl.shaping.identity`.
      tolerances: thresholds of ``stop`` (:class:`~evojax_rl.solvers.termination.Tolerances` or a dict).
        Default pycma's.

    Returns:
      A :class:`~evojax_rl.solvers.base.Solver` with ``stop`` (:func:`stop_conditions`) whose state is a
      :class:`~evojax_rl.solvers.cma_es.CMAESState`
      with ``covariance`` and ``scales`` of shape ``[n]`` (the diagonal) and an empty ``eigenvectors``.
    """
    name = "sep_cma_es"
    pop_size = resolve_pop_size(pop_size, dimension, solver=name)
    sigma = base.check_positive(sigma, "sigma", solver=name)
    constant_set = check_constants(constants, solver=name)
    flat_rule = check_flat_fitness(flat_fitness, constant_set, solver=name)
    shaping = base.check_shaping(shaping_lib.identity() if shaping is None else shaping, solver=name)
    tolerances = termination.check_tolerances(tolerances, solver=name)

    def init(key: jax.Array, params) -> CMAESState:
        del key
        base.check_params(params, solver=name)
        flat_mean, _ = base.flatten(params)
        n, dtype = flat_mean.size, flat_mean.dtype
        if dimension is not None and n != dimension:
            raise ValueError(f"{name}: params has {n} scalars but dimension={dimension} was given")
        return CMAESState(
            mean=params,
            sigma=jnp.asarray(sigma, dtype),
            covariance=jnp.ones(n, dtype),              # diag(C)
            eigenvectors=jnp.zeros((0,), dtype),        # B = I, not stored
            scales=jnp.ones(n, dtype),                  # D = sqrt(diag(C))
            path_sigma=jnp.zeros(n, dtype),
            path_c=jnp.zeros(n, dtype),
            best=base.init_best(params, dtype),
            generation=jnp.zeros((), jnp.int32),
            decomposed_at=jnp.zeros((), jnp.int32),
        )

    def ask(key: jax.Array, state: CMAESState):
        flat_mean, unravel = base.flatten(state.mean)
        z = jax.random.normal(key, (pop_size, flat_mean.size), flat_mean.dtype)            # eq. 38
        population = flat_mean + state.sigma * (z * state.scales)                          # eq. 39-40, B = I
        return base.unflatten_population(unravel, population), state

    def tell(state: CMAESState, population, fitness) -> CMAESState:
        fitness, flat_population, shaped = base.prepare_tell(
            state.mean, population, fitness, pop_size, shaping, solver=name)
        flat_mean, unravel = base.flatten(state.mean)
        n, dtype = flat_mean.size, flat_mean.dtype
        c = sep_cma_constants(n, pop_size, constants=constant_set)
        weights = jnp.asarray(c.weights, dtype)     # positive for the mu best, zero for the rest
        generation = state.generation + 1

        # Rank on the shaped fitness, with failures (NaN, -inf in the raw fitness) always last.
        order_key = jnp.where(jnp.isnan(fitness) | (fitness == -jnp.inf), -jnp.inf, shaped)
        order = base.descending_order(order_key)
        y = (flat_population[order] - flat_mean) / state.sigma                               # y_{i:lambda}
        y_mean = weights[: c.mu] @ y[: c.mu]                                                 # <y>_w, eq. 41
        new_mean = flat_mean + state.sigma * y_mean                                          # c_m = 1

        # Cumulative step-size adaptation, eq. 43-44, with C^{-1/2} = diag(1 / scales).
        path_sigma = (1 - c.c_sigma) * state.path_sigma + math.sqrt(
            c.c_sigma * (2 - c.c_sigma) * c.mueff) * (y_mean / state.scales)
        norm_sigma = jnp.linalg.norm(path_sigma)
        log_sigma_change = (c.c_sigma / c.d_sigma) * (norm_sigma / c.chi_n - 1)
        log_sigma_change = log_sigma_change + flat_fitness_step(order_key, order, pop_size, c, flat_rule)
        log_sigma_change = jnp.clip(log_sigma_change, -MAX_LOG_SIGMA_CHANGE, MAX_LOG_SIGMA_CHANGE)
        new_sigma = state.sigma * jnp.exp(log_sigma_change)

        # Rank-one path with the stall indicator h_sigma (tutorial, section A, after eq. 45).
        correction = jnp.sqrt(1 - (1 - c.c_sigma) ** (2 * generation.astype(dtype)))
        h_sigma = (norm_sigma / correction < (1.4 + 2 / (n + 1)) * c.chi_n).astype(dtype)
        path_c = (1 - c.c_c) * state.path_c + h_sigma * math.sqrt(c.c_c * (2 - c.c_c) * c.mueff) * y_mean
        delta_h = (1 - h_sigma) * c.c_c * (2 - c.c_c)

        # Eq. 47 on the diagonal: rank-one term p_c^2, rank-mu term sum_i w_i y_i^2 (no negative weights).
        decay = 1 + c.c_1 * delta_h - c.c_1 - c.c_mu * float(np.sum(c.weights))
        covariance = decay * state.covariance + c.c_1 * path_c**2 + c.c_mu * (weights @ (y**2))
        covariance = jnp.maximum(covariance, jnp.finfo(dtype).tiny)

        new_state = CMAESState(
            mean=unravel(new_mean),
            sigma=new_sigma.astype(dtype),
            covariance=covariance,
            eigenvectors=state.eigenvectors,
            scales=jnp.sqrt(covariance),
            path_sigma=path_sigma,
            path_c=path_c,
            best=state.best,
            generation=generation,
            decomposed_at=generation,                   # the diagonal is its own decomposition
        )
        # A generation without any finite fitness carries no information: keep the distribution as it was.
        informative = jnp.any(jnp.isfinite(fitness))
        new_state = jax.tree_util.tree_map(lambda new, old: jnp.where(informative, new, old), new_state, state)
        return new_state._replace(best=base.update_best(state.best, population, fitness), generation=generation)

    def stop(state: CMAESState) -> jax.Array:
        return termination.any_condition(stop_conditions(state, sigma0=sigma, tolerances=tolerances))

    return base.Solver(init=init, ask=ask, tell=tell, best=base.best_of, center=base.mean_of,
                       pop_size=pop_size, name=name, stop=stop)


def stop_conditions(state: CMAESState, *, sigma0: float,
                    tolerances: termination.Tolerances = termination.Tolerances()) -> dict[str, jax.Array]:
    """pycma's state criteria for a diagonal covariance (``B = I``; no ``noeffectaxis``, as pycma with
    ``CMA_diagonal=True``)."""
    flat_mean, _ = base.flatten(state.mean)
    return termination.distribution_conditions(
        flat_mean, state.sigma, state.scales, sigma0=sigma0, tolerances=tolerances, path=state.path_c,
        scales=state.scales)
