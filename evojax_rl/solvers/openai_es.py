"""OpenAI-ES: natural evolution strategies for policy search.

Salimans, Ho, Chen, Sidor & Sutskever (2017), "Evolution Strategies as a Scalable Alternative to
Reinforcement Learning", arXiv:1703.03864. Algorithm 1 with the paper's section 2.1 refinements: mirrored
(antithetic) sampling, fitness shaping by centered ranks, an off-the-shelf optimiser (Adam) applied to the
gradient estimate, and L2 weight decay.

Search distribution: ``N(mean, sigma^2 I)``. With noise ``eps_i ~ N(0, I)`` and shaped fitness ``F_i``, the
reference code (OpenAI's evolution-strategies-starter, ``es_distributed/es.py``) forms ``g = eps^T F / n``
(``n = pop_size``) and hands its optimiser ``-g + l2coeff * theta``. Here the optimiser, which minimises,
receives that same vector divided by sigma::

    (-g + weight_decay * mean) / sigma,    g / sigma = 1 / (pop_size * sigma) * sum_i F_i eps_i

so that its gradient part is the paper's estimate of the gradient of the expected fitness (Algorithm 1,
line 5) and ``weight_decay`` is exactly the starter's ``l2coeff``, in the same proportion to ``g`` whatever
sigma is. Adam is invariant to a constant scale of its input, so under a constant sigma its steps are the
starter's. After each tell ``sigma <- max(sigma * sigma_decay, sigma_limit)`` (estool's schedule;
``sigma_decay=1`` keeps it constant).

The default Adam's step size is ``learning_rate``: a float, or an optax schedule ``count -> step size``
evaluated at Adam's own update count. ``learning_rate_decay``/``learning_rate_limit`` build estool's schedule
``max(learning_rate * learning_rate_decay^t, learning_rate_limit)`` (:func:`estool_schedule`); a noisy
gradient estimate keeps a constant-step Adam moving by about ``learning_rate`` per coordinate per generation, so
a decaying step lets the mean settle.

Defaults: sigma 0.1 decaying by 0.999 per generation to 0.01 and Adam with learning rate 0.01 (estool's
OpenES), antithetic sampling (the paper's mirrored sampling; estool's OpenES defaults to
``antithetic=False``), centered ranks, no weight decay; the learning rate stays constant unless
``learning_rate_decay < 1`` (estool's 0.9999 decays by 1 % in 100 generations).
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import optax

from evojax_rl import shaping as shaping_lib
from evojax_rl.solvers import base


def estool_schedule(learning_rate: float, decay: float = 1.0, limit: float = 0.0) -> optax.Schedule:
    """estool's step-size schedule as an optax schedule: ``count -> max(learning_rate * decay^count, limit)``.

    ``count = 0`` at the first update. The expression is written out (not ``optax.exponential_decay``) so that
    the compiled operation, an integer power of ``decay``, is the one earlier runs used on every backend."""

    def schedule(count):
        return jnp.maximum(learning_rate * decay ** count, limit)

    return schedule


def decaying_adam(learning_rate: float | optax.Schedule, decay: float = 1.0,
                  limit: float = 0.0) -> optax.GradientTransformation:
    """Adam whose step size is ``learning_rate``: a float, or an optax schedule evaluated at Adam's own update
    count (``t = 0`` at the first update); a float with ``decay < 1`` is estool's schedule
    :func:`estool_schedule` ``(learning_rate, decay, limit)``. The state is always that of
    ``optax.adam(float)``.

    The step count is Adam's own (``optax.adam(schedule)`` would add a second counter to the state), so that a
    state saved under a constant step size loads under a scheduled one and back: a variant can start from
    another run's state. A float with ``decay == 1`` is exactly ``optax.adam(learning_rate)``."""
    if not callable(learning_rate):
        if decay == 1.0:
            return optax.adam(learning_rate)
        learning_rate = estool_schedule(learning_rate, decay, limit)
    schedule = learning_rate
    scale_by_adam = optax.scale_by_adam()   # optax.adam's first stage, with its defaults

    def update(updates, state, params=None):
        moments, rest = state
        step_size = schedule(moments.count)   # the count before this update
        directions, moments = scale_by_adam.update(updates, moments, params)
        return jax.tree_util.tree_map(lambda d: -step_size * d, directions), (moments, rest)

    # The state of optax.adam with a float step: (ScaleByAdamState, the empty state of its scaling stage).
    return optax.GradientTransformation(optax.adam(1.0).init, update)


class OpenAIESState(NamedTuple):
    mean: Any                 # pytree like params: the centre of the search distribution
    sigma: jax.Array          # scalar noise scale
    opt_state: Any            # the optimiser's state over the flat mean
    best: base.BestSoFar
    generation: jax.Array     # int32, number of tells so far


def openai_es(
    pop_size: int,
    *,
    sigma: float = 0.1,
    sigma_decay: float = 0.999,
    sigma_limit: float = 0.01,
    learning_rate: float | optax.Schedule = 0.01,
    learning_rate_decay: float = 1.0,
    learning_rate_limit: float = 0.0,
    optimizer: optax.GradientTransformation | None = None,
    weight_decay: float = 0.0,
    antithetic: bool = True,
    shaping: base.Shaping | None = None,
) -> base.Solver:
    """Builds an OpenAI-ES solver.

    Args:
      pop_size: candidates per generation (>= 2; even when ``antithetic``).
      sigma: initial standard deviation of the Gaussian perturbations (> 0). Default 0.1.
      sigma_decay: multiplicative decay of sigma per generation, in (0, 1]. Default 0.999.
      sigma_limit: floor for the decayed sigma (> 0, at most ``sigma``). Default 0.01.
      learning_rate: the default Adam's step size: a float, or an optax schedule ``count -> step size``
        (e.g. ``optax.exponential_decay(...)``) evaluated at Adam's update count. Default 0.01.
      learning_rate_decay: with a float ``learning_rate``, multiplicative decay of that step size per
        generation, in (0, 1]. Default 1.0 (constant).
      learning_rate_limit: floor for the decayed step size, in [0, learning_rate]. Default 0.0. The two build
        :func:`estool_schedule` ``(learning_rate, learning_rate_decay, learning_rate_limit)``; with a schedule
        as ``learning_rate`` they must stay at their defaults.
      optimizer: any optax transformation; it is fed ``(-g + weight_decay * mean) / sigma`` (see the module
        docstring), so it minimises as usual. Default :func:`decaying_adam` of the learning-rate arguments; with
        an optimizer of your own the learning-rate arguments must stay at their defaults (give it a schedule).
      weight_decay: L2 coefficient, exactly OpenAI's ``l2coeff``: added to ``-g = -eps^T F / pop_size`` before
        the division by sigma (>= 0). Default 0.
      antithetic: mirrored sampling, ``mean +- sigma * eps``. Default True.
      shaping: fitness transform ``(fitness, population) -> fitness``. Default
        :func:`evojax_rl.shaping.centered_rank`.

    Returns:
      A :class:`~evojax_rl.solvers.base.Solver`; its state is :class:`OpenAIESState`.
    """
    name = "openai_es"
    pop_size = base.check_pop_size(pop_size, even=antithetic, solver=name)
    sigma = base.check_positive(sigma, "sigma", solver=name)
    sigma_decay = base.check_fraction(sigma_decay, "sigma_decay", solver=name, include_low=False)
    sigma_limit = base.check_positive(sigma_limit, "sigma_limit", solver=name)
    if sigma_limit > sigma:
        raise ValueError(f"{name}: sigma_limit ({sigma_limit}) must not exceed sigma ({sigma})")
    weight_decay = base.check_positive(weight_decay, "weight_decay", solver=name, allow_zero=True)
    learning_rate_decay = base.check_fraction(learning_rate_decay, "learning_rate_decay", solver=name,
                                              include_low=False)
    learning_rate_limit = base.check_positive(learning_rate_limit, "learning_rate_limit", solver=name,
                                              allow_zero=True)
    if optimizer is None and callable(learning_rate):
        if (learning_rate_decay, learning_rate_limit) != (1.0, 0.0):
            raise ValueError(f"{name}: learning_rate_decay and learning_rate_limit build a schedule from a float "
                             "learning_rate; with a schedule as learning_rate leave them at their defaults")
        optimizer = decaying_adam(learning_rate)
    elif optimizer is None:
        learning_rate = base.check_positive(learning_rate, "learning_rate", solver=name)
        if learning_rate_limit > learning_rate:
            raise ValueError(f"{name}: learning_rate_limit ({learning_rate_limit}) must not exceed learning_rate "
                             f"({learning_rate})")
        optimizer = decaying_adam(learning_rate, learning_rate_decay, learning_rate_limit)
    elif not isinstance(optimizer, optax.GradientTransformation):
        raise TypeError(f"{name}: optimizer must be an optax.GradientTransformation, got {optimizer!r}")
    elif (learning_rate, learning_rate_decay, learning_rate_limit) != (0.01, 1.0, 0.0):
        raise ValueError(f"{name}: learning_rate, learning_rate_decay and learning_rate_limit set the default "
                         "Adam; with an optimizer of your own give it the step size (or an optax schedule) instead")
    shaping = base.check_shaping(shaping_lib.centered_rank() if shaping is None else shaping, solver=name)

    def init(key: jax.Array, params) -> OpenAIESState:
        del key  # the initial state is deterministic; the argument keeps every solver's init alike
        base.check_params(params, solver=name)
        flat_mean, _ = base.flatten(params)
        return OpenAIESState(
            mean=params,
            sigma=jnp.asarray(sigma, flat_mean.dtype),
            opt_state=optimizer.init(flat_mean),
            best=base.init_best(params, flat_mean.dtype),
            generation=jnp.zeros((), jnp.int32),
        )

    def ask(key: jax.Array, state: OpenAIESState):
        flat_mean, unravel = base.flatten(state.mean)
        noise = base.sample_normal(key, pop_size, flat_mean.size, flat_mean.dtype, antithetic=antithetic)
        population = flat_mean + state.sigma * noise
        return base.unflatten_population(unravel, population), state

    def tell(state: OpenAIESState, population, fitness) -> OpenAIESState:
        fitness, flat_population, shaped = base.prepare_tell(
            state.mean, population, fitness, pop_size, shaping, solver=name)
        flat_mean, unravel = base.flatten(state.mean)
        # The noise is recovered from the population, so a caller that edits candidates (clipping, say)
        # gets the gradient of what was actually evaluated.
        noise = (flat_population - flat_mean) / state.sigma
        gradient = noise.T @ shaped.astype(noise.dtype) / (pop_size * state.sigma)
        # The starter's -g + l2coeff * theta, divided by sigma as the gradient is (weight_decay = 0 adds zeros).
        updates, opt_state = optimizer.update(-gradient + (weight_decay / state.sigma) * flat_mean,
                                              state.opt_state, flat_mean)
        new_mean = optax.apply_updates(flat_mean, updates)
        return OpenAIESState(
            mean=unravel(new_mean),
            sigma=jnp.maximum(state.sigma * sigma_decay, sigma_limit).astype(state.sigma.dtype),
            opt_state=opt_state,
            best=base.update_best(state.best, population, fitness),
            generation=state.generation + 1,
        )

    return base.Solver(init=init, ask=ask, tell=tell, best=base.best_of, center=base.mean_of,
                       pop_size=pop_size, name=name)
