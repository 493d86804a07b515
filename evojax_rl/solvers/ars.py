"""ARS: augmented random search.

Mania, Guy & Recht (2018), "Simple random search of static linear policies is competitive for reinforcement
learning", NeurIPS, arXiv:1803.07055, Algorithm 2. Each generation draws ``N = pop_size / 2`` directions
``delta_k ~ N(0, I)`` and evaluates ``theta +- nu delta_k``. With ``r+_k, r-_k`` the (shaped) fitness of a pair
and the ``b`` directions of largest ``max(r+_k, r-_k)`` (the ``-t`` variants; ``b = N`` uses all):

- ``step_rule="v1"`` (and ``"v2"``, whose step is the same): ``theta += alpha / (b sigma_R) *
  sum_k (r+_k - r-_k) delta_k`` where ``sigma_R`` is the standard deviation of the 2b rewards used (line 7);
- ``step_rule="brs"``: basic random search, ``theta += alpha / b * sum_k (r+_k - r-_k) delta_k``
  (Algorithm 1, no reward scaling).

What makes V2 differ from V1 is the normalisation of the policy's observations by their running mean and
standard deviation (Algorithm 2, line 5). That belongs to the rollout, not to the solver: evaluate with
observation normalisation switched on to run ARS V2. The rewards are used raw (no rank shaping), as in the
paper.

Defaults: step size ``alpha = 0.02``, exploration noise ``nu = 0.03``, all directions (``top_directions = None``),
V1 scaling. The paper tunes these per task (its Table 9).
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from evojax_rl import shaping as shaping_lib
from evojax_rl.solvers import base

STEP_RULES = ("v1", "v2", "brs")


class ARSState(NamedTuple):
    mean: Any                 # pytree like params: theta
    best: base.BestSoFar
    generation: jax.Array


def ars(
    pop_size: int,
    *,
    sigma: float = 0.03,
    learning_rate: float = 0.02,
    top_directions: int | None = None,
    step_rule: str = "v1",
    shaping: base.Shaping | None = None,
) -> base.Solver:
    """Builds an ARS solver.

    Args:
      pop_size: candidates per generation, ``2 N`` for ``N`` directions; even, >= 2.
      sigma: exploration noise ``nu`` (> 0). Default 0.03.
      learning_rate: step size ``alpha`` (> 0). Default 0.02.
      top_directions: ``b``, how many of the ``N`` directions enter the update, in [1, N]. Default N.
      step_rule: ``"v1"`` or ``"v2"`` (divide by the reward standard deviation) or ``"brs"`` (do not).
        Default ``"v1"``.
      shaping: fitness transform. Default :func:`evojax_rl.shaping.identity` (raw rewards, as in the paper).

    Returns:
      A :class:`~evojax_rl.solvers.base.Solver`; its state is :class:`ARSState`.
    """
    name = "ars"
    pop_size = base.check_pop_size(pop_size, even=True, solver=name)
    directions = pop_size // 2
    sigma = base.check_positive(sigma, "sigma", solver=name)
    learning_rate = base.check_positive(learning_rate, "learning_rate", solver=name)
    if top_directions is None:
        top_directions = directions
    if isinstance(top_directions, bool) or not isinstance(top_directions, int) or not (
            1 <= top_directions <= directions):
        raise ValueError(
            f"{name}: top_directions must be an int in [1, pop_size / 2 = {directions}], got {top_directions!r}")
    step_rule = base.check_choice(step_rule, "step_rule", STEP_RULES, solver=name)
    shaping = base.check_shaping(shaping_lib.identity() if shaping is None else shaping, solver=name)

    def init(key: jax.Array, params) -> ARSState:
        del key
        base.check_params(params, solver=name)
        flat, _ = base.flatten(params)
        return ARSState(mean=params, best=base.init_best(params, flat.dtype), generation=jnp.zeros((), jnp.int32))

    def ask(key: jax.Array, state: ARSState):
        flat_mean, unravel = base.flatten(state.mean)
        noise = base.sample_normal(key, pop_size, flat_mean.size, flat_mean.dtype, antithetic=True)
        return base.unflatten_population(unravel, flat_mean + sigma * noise), state

    def tell(state: ARSState, population, fitness) -> ARSState:
        fitness, flat_population, shaped = base.prepare_tell(
            state.mean, population, fitness, pop_size, shaping, solver=name)
        flat_mean, unravel = base.flatten(state.mean)
        shaped = shaped.astype(flat_mean.dtype)
        delta = (flat_population[:directions] - flat_population[directions:]) / (2 * sigma)
        reward_plus, reward_minus = shaped[:directions], shaped[directions:]
        top = base.descending_order(jnp.maximum(reward_plus, reward_minus))[:top_directions]
        step = (reward_plus[top] - reward_minus[top]) @ delta[top] / top_directions
        if step_rule != "brs":
            reward_std = jnp.std(jnp.concatenate([reward_plus[top], reward_minus[top]]))
            # A generation whose rewards are all equal has no direction; avoid 0 / 0.
            step = jnp.where(reward_std > 0, step / jnp.where(reward_std > 0, reward_std, 1.0), 0.0)
        return ARSState(
            mean=unravel(flat_mean + learning_rate * step),
            best=base.update_best(state.best, population, fitness),
            generation=state.generation + 1,
        )

    return base.Solver(init=init, ask=ask, tell=tell, best=base.best_of, center=base.mean_of,
                       pop_size=pop_size, name=name)
