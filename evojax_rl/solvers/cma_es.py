"""CMA-ES: covariance matrix adaptation evolution strategy.

Hansen (2016, rev. 2023), "The CMA Evolution Strategy: A Tutorial", arXiv:1604.00772. Equation numbers below
refer to that tutorial; the defaults are its Table 1 (section A, "default parameters"):

- population ``lambda = 4 + floor(3 ln n)``, parents ``mu = floor(lambda / 2)``;
- weights (eq. 49-53): ``w'_i = ln((lambda + 1) / 2) - ln i``; the positive ones sum to 1, the negative ones
  (active CMA) are scaled by ``min(alpha_mu^-, alpha_mueff^-, alpha_posdef^-)``;
- ``c_sigma = (mueff + 2) / (n + mueff + 5)``, ``d_sigma = 1 + 2 max(0, sqrt((mueff - 1) / (n + 1)) - 1) + c_sigma``
  (eq. 55), ``c_c = (4 + mueff / n) / (n + 4 + 2 mueff / n)`` (eq. 56),
  ``c_1 = 2 / ((n + 1.3)^2 + mueff)`` (eq. 57),
  ``c_mu = min(1 - c_1, 2 (1/4 + mueff + 1/mueff - 2) / ((n + 2)^2 + mueff))`` (eq. 58), ``c_m = 1`` (eq. 54).

pycma (4.x) uses the same weights, ``mueff``, ``c_c``, ``c_1`` and ``c_mu``, but other step-size constants:
``c_sigma = min(1/2, (mueff + 2) / (n + mueff + 3))`` and
``d_sigma = 1 + 2 max(0, e_n sqrt((mueff - 1) / (n + 1)) - 1) + c_sigma`` with
``e_n = max(1, 3 (1 - 2^(-n / 9)))`` (``CMAAdaptSigmaCSA.compute_cs`` and ``compute_damps``), a larger damping
once ``mueff`` approaches ``n`` (``lambda >> n``). ``constants="pycma"`` selects that pair; ``"tutorial"`` (the
default) the tutorial's. (pycma itself switches from CSA to two-point adaptation from n = 300 on; the CSA
constants are the ones offered here.)

One generation (section 4, "Summary"): sample ``y_k = B D z_k``, ``x_k = m + sigma y_k`` (eq. 38-40); rank by
fitness, best first; move the mean (eq. 41); cumulative step-size adaptation (eq. 43-44); the rank-one path
(eq. 45) with the ``h_sigma`` stall (section A); the rank-one plus rank-mu covariance update with the active
weights' Mahalanobis rescaling (eq. 46-47).

Lazy eigendecomposition (section B.2): ``B`` and ``D`` are refreshed only when ``1 / (10 n (c_1 + c_mu))``
generations have passed since the last decomposition, as in pycma; in between the stored ``B`` and ``D`` serve
for sampling and for ``C^{-1/2}``. Numerical safeguards (section B.3): ``C`` is kept exactly symmetric, its
eigenvalues are floored at a tiny positive value, and the diagonal is raised when the condition number passes
``1e14``; with ``flat_fitness="widen"`` (the tutorial's rule, the default with its constants) a generation whose
best and ``ceil(0.1 + lambda / 4)``-th best fitness tie increases sigma by ``exp(0.2 + c_sigma / d_sigma)``, while
``"keep"`` (pycma 4.x, the default with ``constants="pycma"``) leaves sigma to the path and lets the
``tolflatfitness`` criterion end the run (a restart strategy then restarts it); sigma changes by at most a
factor ``e`` per generation (as pycma's ``max_delta_log_sigma``); a generation with no finite fitness leaves the
distribution unchanged.

Reproducibility on the CPU: JAX runs the eigendecomposition there with a LAPACK whose rounding depends on its
BLAS's thread count (``OPENBLAS_NUM_THREADS``), and while many of ``C``'s eigenvalues are still equal (early
generations) any rounding rotates ``B`` inside their eigenspace, so the next samples ``B D z`` differ one by one
(from the same distribution). A seed re-runs bitwise with the same thread count; with another (another machine,
or the variable set), CMA-ES follows another trajectory from its first decomposition on.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from evojax_rl import shaping as shaping_lib
from evojax_rl.solvers import base, branch, termination

MAX_CONDITION = 1e14
MAX_LOG_SIGMA_CHANGE = 1.0
CONSTANT_SETS = ("tutorial", "pycma")


def default_pop_size(dimension: int) -> int:
    """``4 + floor(3 ln n)`` (Table 1)."""
    return 4 + int(math.floor(3 * math.log(dimension)))


def resolve_pop_size(pop_size: int | None, dimension: int | None, *, solver: str) -> int:
    """Checks ``dimension`` and returns ``pop_size``, defaulting to :func:`default_pop_size` of ``dimension``."""
    if dimension is not None:
        if isinstance(dimension, bool) or not isinstance(dimension, int) or dimension < 1:
            raise ValueError(f"{solver}: dimension must be a positive int, got {dimension!r}")
    if pop_size is None:
        if dimension is None:
            raise ValueError(f"{solver}: pass pop_size, or dimension so that the default 4 + floor(3 ln n) applies")
        pop_size = default_pop_size(dimension)
    return base.check_pop_size(pop_size, solver=solver)


class CMAConstants(NamedTuple):
    """Strategy parameters of Table 1, computed in float64 numpy for a dimension and population."""

    weights: np.ndarray      # [lambda], best first; positive ones sum to 1, negative ones are active-CMA
    mu: int
    mueff: float
    c_sigma: float
    d_sigma: float
    c_c: float
    c_1: float
    c_mu: float
    chi_n: float             # E||N(0, I)||
    decomposition_gap: float  # generations between eigendecompositions (section B.2)


def cma_constants(dimension: int, pop_size: int, *, active: bool = True,
                  constants: str = "tutorial") -> CMAConstants:
    """Table 1 of the tutorial for ``n = dimension`` and ``lambda = pop_size``; with ``constants="pycma"``,
    pycma's ``c_sigma`` and ``d_sigma`` instead of the tutorial's (see the module docstring)."""
    check_constants(constants, solver="cma_constants")
    n, lam = float(dimension), pop_size
    mu = lam // 2
    raw = math.log((lam + 1) / 2) - np.log(np.arange(1, lam + 1))
    positive, negative = raw[:mu], raw[mu:]
    mueff = positive.sum() ** 2 / (positive**2).sum()
    if constants == "tutorial":
        c_sigma = (mueff + 2) / (n + mueff + 5)                                            # eq. 55
        d_sigma = 1 + 2 * max(0.0, math.sqrt((mueff - 1) / (n + 1)) - 1) + c_sigma
    else:
        # pycma 4.x, CMAAdaptSigmaCSA.compute_cs / compute_damps with the module's defaults (no mirrors).
        c_sigma = min(0.5, (mueff + 2) / (n + mueff + 3))
        inner = max(1.0, 3 * (1 - 0.5 ** (n / 9)))
        d_sigma = 1 + 2 * max(0.0, inner * math.sqrt((mueff - 1) / (n + 1)) - 1) + c_sigma
    c_c = (4 + mueff / n) / (n + 4 + 2 * mueff / n)
    alpha_cov = 2.0
    c_1 = alpha_cov / ((n + 1.3) ** 2 + mueff)
    c_mu = min(1 - c_1, alpha_cov * (0.25 + mueff + 1 / mueff - 2) / ((n + 2) ** 2 + alpha_cov * mueff / 2))
    weights = np.zeros(lam)
    weights[:mu] = positive / positive.sum()
    if active and negative.size and np.any(negative < 0):
        mueff_minus = negative.sum() ** 2 / (negative**2).sum()
        alpha_mu = 1 + c_1 / c_mu
        alpha_mueff = 1 + 2 * mueff_minus / (mueff + 2)
        alpha_posdef = (1 - c_1 - c_mu) / (n * c_mu)
        weights[mu:] = min(alpha_mu, alpha_mueff, alpha_posdef) * negative / np.abs(negative).sum()
    chi_n = math.sqrt(n) * (1 - 1 / (4 * n) + 1 / (21 * n**2))
    gap = 1.0 / ((c_1 + c_mu) * n * 10)
    return CMAConstants(weights, mu, float(mueff), c_sigma, d_sigma, c_c, c_1, c_mu, chi_n, gap)


def check_constants(constants, *, solver: str) -> str:
    """Returns ``constants`` if it names a constant set, else raises naming the allowed ones."""
    return base.check_choice(constants, "constants", CONSTANT_SETS, solver=solver)


FLAT_FITNESS_RULES = ("widen", "keep")


def check_flat_fitness(flat_fitness, constants: str, *, solver: str) -> str:
    """The flat-fitness rule: ``flat_fitness`` if it names one, else (None) the constant set's: ``"widen"`` for
    the tutorial's, ``"keep"`` for pycma's."""
    if flat_fitness is None:
        return "keep" if constants == "pycma" else "widen"
    return base.check_choice(flat_fitness, "flat_fitness", FLAT_FITNESS_RULES, solver=solver)


def flat_fitness_step(order_key, order, pop_size: int, c: CMAConstants, rule: str):
    """The log-sigma increment of the flat-fitness rule (tutorial, section B.3): when the best and the
    ``ceil(0.1 + lambda / 4)``-th best tie, the ranking carries no information; ``"widen"`` widens the search
    by ``0.2 + c_sigma / d_sigma``, ``"keep"`` adds nothing."""
    if rule == "keep":
        return 0.0
    tie_index = min(pop_size - 1, math.ceil(0.1 + pop_size / 4) - 1)
    flat = order_key[order[0]] == order_key[order[tie_index]]
    return jnp.where(flat, 0.2 + c.c_sigma / c.d_sigma, 0.0)


class CMAESState(NamedTuple):
    mean: Any                  # pytree like params: m
    sigma: jax.Array           # scalar step size
    covariance: jax.Array      # [n, n] C
    eigenvectors: jax.Array    # [n, n] B (columns), from the last decomposition
    scales: jax.Array          # [n] D: square roots of C's eigenvalues, from the last decomposition
    path_sigma: jax.Array      # [n] p_sigma (conjugate evolution path)
    path_c: jax.Array          # [n] p_c
    best: base.BestSoFar
    generation: jax.Array      # int32, number of tells so far
    decomposed_at: jax.Array   # int32, the generation of the last eigendecomposition


def cma_es(
    pop_size: int | None = None,
    *,
    dimension: int | None = None,
    sigma: float = 1.0,
    active: bool = True,
    constants: str = "tutorial",
    flat_fitness: str | None = None,
    shaping: base.Shaping | None = None,
    tolerances: dict | termination.Tolerances | None = None,
) -> base.Solver:
    """Builds a CMA-ES solver (full covariance, active CMA).

    Args:
      pop_size: lambda, candidates per generation (>= 4 recommended, >= 2 required). Default (None) is
        ``4 + floor(3 ln dimension)``, which needs ``dimension``.
      dimension: number of scalars in params. Needed only for the default population; if given, ``init``
        checks that params has this size.
      sigma: initial step size (> 0); about a third of the search range per coordinate. Default 1.0.
      active: use the negative (active CMA) weights of eq. 53 in the covariance update. Default True.
      constants: the step-size constants ``c_sigma, d_sigma``: ``"tutorial"`` (eq. 55) or ``"pycma"``
        (pycma 4.x's CSA; see the module docstring). Default ``"tutorial"``.
      flat_fitness: ``"widen"`` (raise sigma when the fitness is flat) or ``"keep"`` (leave it; pycma 4.x, whose
        ``tolflatfitness`` criterion then ends the run). Default None: ``"keep"`` with ``constants="pycma"``,
        else ``"widen"``.
      shaping: fitness transform applied before ranking (monotone transforms change nothing; weight decay
        does). Default :func:`evojax_rl.shaping.identity`.
      tolerances: thresholds of ``stop`` (:class:`~evojax_rl.solvers.termination.Tolerances` or a dict of its
        fields). Default pycma's.

    Returns:
      A :class:`~evojax_rl.solvers.base.Solver` with ``stop`` (:func:`stop_conditions`, any of them); its
      state is :class:`CMAESState`. The strategy constants for
      the params' size are available as ``cma_constants(n, pop_size, active=active, constants=constants)``.
    """
    name = "cma_es"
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
            covariance=jnp.eye(n, dtype=dtype),
            eigenvectors=jnp.eye(n, dtype=dtype),
            scales=jnp.ones(n, dtype),
            path_sigma=jnp.zeros(n, dtype),
            path_c=jnp.zeros(n, dtype),
            best=base.init_best(params, dtype),
            generation=jnp.zeros((), jnp.int32),
            decomposed_at=jnp.zeros((), jnp.int32),
        )

    def ask(key: jax.Array, state: CMAESState):
        flat_mean, unravel = base.flatten(state.mean)
        z = jax.random.normal(key, (pop_size, flat_mean.size), flat_mean.dtype)            # eq. 38
        y = (z * state.scales) @ state.eigenvectors.T                                      # B D z
        population = flat_mean + state.sigma * y                                           # eq. 39-40
        return base.unflatten_population(unravel, population), state

    def tell(state: CMAESState, population, fitness) -> CMAESState:
        fitness, flat_population, shaped = base.prepare_tell(
            state.mean, population, fitness, pop_size, shaping, solver=name)
        flat_mean, unravel = base.flatten(state.mean)
        n, dtype = flat_mean.size, flat_mean.dtype
        c = cma_constants(n, pop_size, active=active, constants=constant_set)
        weights = jnp.asarray(c.weights, dtype)
        generation = state.generation + 1

        # Rank on the shaped fitness, with failures (NaN, -inf in the raw fitness) always last.
        order_key = jnp.where(jnp.isnan(fitness) | (fitness == -jnp.inf), -jnp.inf, shaped)
        order = base.descending_order(order_key)
        y = (flat_population[order] - flat_mean) / state.sigma                               # y_{i:lambda}
        y_mean = weights[: c.mu] @ y[: c.mu]                                                 # <y>_w, eq. 41
        new_mean = flat_mean + state.sigma * y_mean                                          # c_m = 1

        # Cumulative step-size adaptation, eq. 43-44; C^{-1/2} = B D^{-1} B^T with the stored B and D.
        whitened_mean = ((y_mean @ state.eigenvectors) / state.scales) @ state.eigenvectors.T
        path_sigma = (1 - c.c_sigma) * state.path_sigma + math.sqrt(
            c.c_sigma * (2 - c.c_sigma) * c.mueff) * whitened_mean
        norm_sigma = jnp.linalg.norm(path_sigma)
        log_sigma_change = (c.c_sigma / c.d_sigma) * (norm_sigma / c.chi_n - 1)
        log_sigma_change = log_sigma_change + flat_fitness_step(order_key, order, pop_size, c, flat_rule)
        # At most a factor e per generation (pycma's max_delta_log_sigma): one wild path cannot blow sigma up.
        log_sigma_change = jnp.clip(log_sigma_change, -MAX_LOG_SIGMA_CHANGE, MAX_LOG_SIGMA_CHANGE)
        new_sigma = state.sigma * jnp.exp(log_sigma_change)

        # Rank-one path with the stall indicator h_sigma (section A, after eq. 45).
        correction = jnp.sqrt(1 - (1 - c.c_sigma) ** (2 * generation.astype(dtype)))
        h_sigma = (norm_sigma / correction < (1.4 + 2 / (n + 1)) * c.chi_n).astype(dtype)
        path_c = (1 - c.c_c) * state.path_c + h_sigma * math.sqrt(c.c_c * (2 - c.c_c) * c.mueff) * y_mean
        delta_h = (1 - h_sigma) * c.c_c * (2 - c.c_c)

        # Active weights are rescaled by n / ||C^{-1/2} y||^2 so that they cannot make C indefinite (eq. 46).
        # ||C^{-1/2} y|| = ||D^{-1} B^T y|| since B is orthogonal: one [lambda, n] x [n, n] product, not two.
        whitened_sq = jnp.sum((y @ state.eigenvectors) ** 2 / state.scales**2, axis=1)
        weights_circ = jnp.where(weights >= 0, weights, weights * n / jnp.maximum(whitened_sq, 1e-30))
        decay = 1 + c.c_1 * delta_h - c.c_1 - c.c_mu * float(np.sum(c.weights))
        covariance = (decay * state.covariance + c.c_1 * jnp.outer(path_c, path_c)
                      + c.c_mu * (y.T * weights_circ) @ y)                                    # eq. 47
        covariance = (covariance + covariance.T) / 2
        due = (generation - state.decomposed_at).astype(jnp.float32) >= c.decomposition_gap
        # branch.cond, not lax.cond: vmapped over seeds, a lax.cond would decompose in every generation
        covariance, eigenvectors, scales, decomposed_at = branch.cond(
            due,
            lambda ops: (*_decompose(ops[0]), ops[4]),
            lambda ops: ops[:4],
            (covariance, state.eigenvectors, state.scales, state.decomposed_at, generation),
        )

        new_state = CMAESState(
            mean=unravel(new_mean),
            sigma=new_sigma.astype(dtype),
            covariance=covariance,
            eigenvectors=eigenvectors,
            scales=scales,
            path_sigma=path_sigma,
            path_c=path_c,
            best=state.best,
            generation=generation,
            decomposed_at=decomposed_at,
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
    """pycma's state criteria for a CMA-ES state (:func:`evojax_rl.solvers.termination.distribution_conditions`
    with ``D``, ``B`` of the last decomposition and ``C``'s diagonal). ``tolconditioncov`` holds once the
    decomposition's condition bound (1e14, section B.3) has become active."""
    flat_mean, _ = base.flatten(state.mean)
    return termination.distribution_conditions(
        flat_mean, state.sigma, jnp.sqrt(jnp.diag(state.covariance)), sigma0=sigma0, tolerances=tolerances,
        path=state.path_c, scales=state.scales, eigenvectors=state.eigenvectors, generation=state.generation)


def _decompose(covariance: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array]:
    """C -> (C, B, D) with C's eigenvalues floored and its condition number bounded (section B.3)."""
    eigenvalues, eigenvectors = jnp.linalg.eigh(covariance)
    tiny = jnp.finfo(covariance.dtype).tiny
    eigenvalues = jnp.maximum(eigenvalues, tiny)
    largest, smallest = jnp.max(eigenvalues), jnp.min(eigenvalues)
    # Raising every eigenvalue by the same amount is adding a multiple of I to C.
    lift = jnp.maximum(largest / MAX_CONDITION - smallest, 0.0)
    eigenvalues = eigenvalues + lift
    covariance = covariance + lift * jnp.eye(covariance.shape[0], dtype=covariance.dtype)
    return covariance, eigenvectors, jnp.sqrt(eigenvalues)
