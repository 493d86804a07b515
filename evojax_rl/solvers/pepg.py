"""PEPG: policy gradients with parameter-based exploration, symmetric sampling.

Sehnke, Osendorfer, Rückstieß, Graves, Peters & Schmidhuber (2010), "Parameter-exploring policy gradients",
Neural Networks 23(4), 551-559, section 2.4 ("symmetric sampling"), in the form estool uses.

Search distribution: ``N(mean, diag(sigma^2))`` with one sigma per parameter. Each pair of candidates is
``mean +- eps_i`` with ``eps_i ~ N(0, diag(sigma^2))``; with shaped fitness ``r+_i, r-_i`` of the pair and the
baseline ``b`` (the population's mean shaped fitness, estool's ``average_baseline``):

- mean (eq. 10 of the paper, symmetric form): ``g_mean = sum_i eps_i (r+_i - r-_i) / (2 * pairs)``, fed
  (negated) to the optimiser (Adam in estool); with ``elite_ratio > 0`` the mean instead moves to the average
  of the best ``elite_ratio * pop_size`` candidates (estool's elite option).
- sigma (eq. 11): ``s_i = (eps_i^2 - sigma^2) / sigma``,
  ``delta = sum_i ((r+_i + r-_i) / 2 - b) s_i / (2 * pairs * stdev)``,
  ``sigma <- sigma + clip(sigma_alpha * delta, -sigma_max_change * sigma, +sigma_max_change * sigma)``.
  ``stdev`` is 1 when the shaping is rank-based (:func:`evojax_rl.shaping.is_rank_based`: centered ranks, NES
  utilities, or a chain containing one) and otherwise the standard deviation of the generation's shaped fitness,
  as in estool (``stdev_reward = reward.std()`` unless ``rank_fitness``), so that the sigma step does not depend
  on the scale of raw returns. The clip (estool's ``sigma_max_change``) keeps every sigma positive. Then sigmas
  above ``sigma_limit`` are multiplied by ``sigma_decay``.

With ``elite_ratio > 0`` the elite has ``floor(elite_ratio * pop_size)`` candidates, as estool's
``int(popsize * elite_ratio)``; a ratio that selects none is refused.

Defaults (estool's PEPG): sigma 0.1, sigma_alpha 0.2, sigma_max_change 0.2, sigma_decay 0.999 down to
sigma_limit 0.01, Adam with learning rate 0.01, no elite, centered ranks.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import optax

from evojax_rl import shaping as shaping_lib
from evojax_rl.solvers import base


class PEPGState(NamedTuple):
    mean: Any                 # pytree like params
    sigma: jax.Array          # [D] one standard deviation per flat parameter
    opt_state: Any
    best: base.BestSoFar
    generation: jax.Array


def pepg(
    pop_size: int,
    *,
    sigma: float = 0.1,
    sigma_alpha: float = 0.2,
    sigma_max_change: float = 0.2,
    sigma_decay: float = 0.999,
    sigma_limit: float = 0.01,
    learning_rate: float = 0.01,
    optimizer: optax.GradientTransformation | None = None,
    elite_ratio: float = 0.0,
    shaping: base.Shaping | None = None,
) -> base.Solver:
    """Builds a PEPG solver with symmetric sampling.

    Args:
      pop_size: candidates per generation; even (>= 2), since candidates come in mirrored pairs.
      sigma: initial per-parameter standard deviation (> 0). Default 0.1.
      sigma_alpha: learning rate of the sigma update (>= 0; 0 freezes sigma apart from decay). Default 0.2.
      sigma_max_change: largest relative change of a sigma per generation, in (0, 1). Default 0.2.
      sigma_decay: decay of sigmas above ``sigma_limit`` per generation, in (0, 1]. Default 0.999.
      sigma_limit: sigmas at or below this are not decayed (> 0). Default 0.01.
      learning_rate: Adam's step size when ``optimizer`` is None. Default 0.01.
      optimizer: optax transformation for the mean; fed the negated gradient. Default Adam.
      elite_ratio: if > 0, the mean jumps to the average of the ``floor(elite_ratio * pop_size)`` best
        candidates (at least one) instead of a gradient step, in [0, 1). Default 0.
      shaping: fitness transform. Default :func:`evojax_rl.shaping.centered_rank`. Unless it is rank-based,
        the sigma step is divided by the shaped fitness' standard deviation (see the module docstring).

    Returns:
      A :class:`~evojax_rl.solvers.base.Solver`; its state is :class:`PEPGState`.
    """
    name = "pepg"
    pop_size = base.check_pop_size(pop_size, even=True, solver=name)
    sigma = base.check_positive(sigma, "sigma", solver=name)
    sigma_alpha = base.check_positive(sigma_alpha, "sigma_alpha", solver=name, allow_zero=True)
    sigma_max_change = base.check_fraction(sigma_max_change, "sigma_max_change", solver=name,
                                           include_low=False, include_high=False)
    sigma_decay = base.check_fraction(sigma_decay, "sigma_decay", solver=name, include_low=False)
    sigma_limit = base.check_positive(sigma_limit, "sigma_limit", solver=name)
    elite_ratio = base.check_fraction(elite_ratio, "elite_ratio", solver=name, include_high=False)
    elite_count = int(elite_ratio * pop_size)   # floored, as estool's int(popsize * elite_ratio)
    if elite_ratio > 0 and elite_count == 0:
        raise ValueError(f"{name}: elite_ratio * pop_size = {elite_ratio * pop_size:g} selects no elite "
                         f"(floor(elite_ratio * pop_size) must be >= 1); use elite_ratio >= {1 / pop_size:g} "
                         "or 0 for the gradient step")
    if optimizer is None:
        optimizer = optax.adam(base.check_positive(learning_rate, "learning_rate", solver=name))
    elif not isinstance(optimizer, optax.GradientTransformation):
        raise TypeError(f"{name}: optimizer must be an optax.GradientTransformation, got {optimizer!r}")
    shaping = base.check_shaping(shaping_lib.centered_rank() if shaping is None else shaping, solver=name)
    rank_based = shaping_lib.is_rank_based(shaping)
    pairs = pop_size // 2

    def init(key: jax.Array, params) -> PEPGState:
        del key
        base.check_params(params, solver=name)
        flat_mean, _ = base.flatten(params)
        return PEPGState(
            mean=params,
            sigma=jnp.full(flat_mean.shape, sigma, flat_mean.dtype),
            opt_state=optimizer.init(flat_mean),
            best=base.init_best(params, flat_mean.dtype),
            generation=jnp.zeros((), jnp.int32),
        )

    def ask(key: jax.Array, state: PEPGState):
        flat_mean, unravel = base.flatten(state.mean)
        noise = base.sample_normal(key, pop_size, flat_mean.size, flat_mean.dtype, antithetic=True)
        return base.unflatten_population(unravel, flat_mean + state.sigma * noise), state

    def tell(state: PEPGState, population, fitness) -> PEPGState:
        fitness, flat_population, shaped = base.prepare_tell(
            state.mean, population, fitness, pop_size, shaping, solver=name)
        flat_mean, unravel = base.flatten(state.mean)
        shaped = shaped.astype(flat_mean.dtype)
        # Recover each pair's perturbation from the candidates: averaging the two halves cancels rounding.
        perturbation = (flat_population[:pairs] - flat_population[pairs:]) / 2
        reward_plus, reward_minus = shaped[:pairs], shaped[pairs:]

        if elite_count:
            elite = base.descending_order(shaped)[:elite_count]
            new_mean = jnp.mean(flat_population[elite], axis=0)
            opt_state = state.opt_state
        else:
            gradient = perturbation.T @ (reward_plus - reward_minus) / (2 * pairs)
            updates, opt_state = optimizer.update(-gradient, state.opt_state, flat_mean)
            new_mean = optax.apply_updates(flat_mean, updates)

        baseline = jnp.mean(shaped)
        score = (perturbation**2 - state.sigma**2) / state.sigma
        delta_sigma = ((reward_plus + reward_minus) / 2 - baseline) @ score / (2 * pairs)
        if not rank_based:
            # estool's stdev_reward: the step is invariant to the fitness scale; a flat generation has
            # rewards equal to the baseline and so no step, whatever it is divided by.
            reward_std = jnp.std(shaped)
            delta_sigma = delta_sigma / jnp.where(reward_std > 0, reward_std, 1.0)
        bound = sigma_max_change * state.sigma
        new_sigma = state.sigma + jnp.clip(sigma_alpha * delta_sigma, -bound, bound)
        new_sigma = jnp.where(new_sigma > sigma_limit, new_sigma * sigma_decay, new_sigma)

        return PEPGState(
            mean=unravel(new_mean),
            sigma=new_sigma,
            opt_state=opt_state,
            best=base.update_best(state.best, population, fitness),
            generation=state.generation + 1,
        )

    return base.Solver(init=init, ask=ask, tell=tell, best=base.best_of, center=base.mean_of,
                       pop_size=pop_size, name=name)
