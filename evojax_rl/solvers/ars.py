"""ARS: augmented random search.

Mania, Guy & Recht (2018), "Simple random search of static linear policies is competitive for reinforcement
learning", NeurIPS, arXiv:1803.07055, Algorithms 1 and 2. Each generation draws ``N = pop_size / 2`` directions
``delta_k ~ N(0, I)`` and evaluates ``theta +- nu delta_k``; ``r+_k, r-_k`` are the (shaped) fitness of a pair.
The paper's variants, chosen by ``variant``:

- ``"V1"``: ``theta += alpha / (b sigma_R) * sum_k (r+_k - r-_k) delta_k`` over all ``b = N`` directions, with
  ``sigma_R`` the standard deviation of the 2b rewards used (Algorithm 2, line 7), on raw observations;
- ``"V2"``: the V1 step, on observations normalised by their running mean and standard deviation
  (Algorithm 2, line 5: the policy sees ``diag(Sigma)^(-1/2) (x - mu)``);
- ``"V1-t"``, ``"V2-t"``: the same, with only the ``b = top_directions`` directions of largest
  ``max(r+_k, r-_k)`` (Algorithm 2, line 6);
- ``"BRS"``: basic random search, ``theta += alpha / N * sum_k (r+_k - r-_k) delta_k`` (Algorithm 1: no reward
  scaling, all directions, raw observations).

The normalisation belongs to the rollout, not to the solver: the solver states it as its
``Solver.normalize_obs`` (True for V2 and V2-t, False for V1, V1-t and BRS), which the generation follows.
The rewards are used raw (no rank shaping), as in the paper.

``step_rule`` (``"v1"``, ``"v2"`` -- the same step -- or ``"brs"``) is the older way of choosing the step
alone; it is still accepted, states no normalisation (``normalize_obs=None``: the caller's setting decides,
as before), and warns with the variant to use instead.

Defaults: variant ``"V2"`` (``"V2-t"`` when ``top_directions < N`` is given), step size ``alpha = 0.02``,
exploration noise ``nu = 0.03``. The paper tunes these per task (its Table 9).
"""

from __future__ import annotations

import warnings
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from evojax_rl import shaping as shaping_lib
from evojax_rl.solvers import base

VARIANTS = ("V1", "V1-t", "V2", "V2-t", "BRS")
STEP_RULES = ("v1", "v2", "brs")   # the older choice of the step alone (see the module docstring)
NORMALIZES_OBS = {"V1": False, "V1-t": False, "V2": True, "V2-t": True, "BRS": False}


class ARSState(NamedTuple):
    mean: Any                 # pytree like params: theta
    best: base.BestSoFar
    generation: jax.Array


def ars(
    pop_size: int,
    *,
    sigma: float = 0.03,
    learning_rate: float = 0.02,
    variant: str | None = None,
    top_directions: int | None = None,
    step_rule: str | None = None,
    shaping: base.Shaping | None = None,
) -> base.Solver:
    """Builds an ARS solver.

    Args:
      pop_size: candidates per generation, ``2 N`` for ``N`` directions; even, >= 2.
      sigma: exploration noise ``nu`` (> 0). Default 0.03.
      learning_rate: step size ``alpha`` (> 0). Default 0.02.
      variant: one of ``"V1"``, ``"V1-t"``, ``"V2"``, ``"V2-t"``, ``"BRS"`` (see the module docstring). Default
        ``"V2"``, or ``"V2-t"`` when ``top_directions`` below ``N`` is given.
      top_directions: ``b``, how many of the ``N`` directions enter the update: an int in [1, N], required by
        the ``-t`` variants; the others use all ``N`` (leave it None or pass N). Default None.
      step_rule: the older choice of the step alone, ``"v1"``/``"v2"`` (the V1 step) or ``"brs"``, with no
        normalisation requirement; give ``variant`` instead. Default None.
      shaping: fitness transform. Default :func:`evojax_rl.shaping.identity` (raw rewards, as in the paper).

    Returns:
      A :class:`~evojax_rl.solvers.base.Solver` whose ``normalize_obs`` is the variant's requirement (True for
      V2 and V2-t, False for V1, V1-t and BRS, None with ``step_rule``); its state is :class:`ARSState`.
    """
    name = "ars"
    pop_size = base.check_pop_size(pop_size, even=True, solver=name)
    directions = pop_size // 2
    sigma = base.check_positive(sigma, "sigma", solver=name)
    learning_rate = base.check_positive(learning_rate, "learning_rate", solver=name)
    if top_directions is not None and (isinstance(top_directions, bool) or not isinstance(top_directions, int)
                                       or not 1 <= top_directions <= directions):
        raise ValueError(
            f"{name}: top_directions must be an int in [1, pop_size / 2 = {directions}], got {top_directions!r}")
    keeps_top = top_directions is not None and top_directions < directions
    if step_rule is not None:
        step_rule = base.check_choice(step_rule, "step_rule", STEP_RULES, solver=name)
        if variant is not None:
            raise ValueError(f"{name}: give variant or step_rule, not both (step_rule is the older name of the "
                             f"step; variant={variant!r} already chooses it)")
        replacement = "BRS" if step_rule == "brs" else ("V1-t or V2-t" if keeps_top else "V1 or V2")
        warnings.warn(f"{name}: step_rule={step_rule!r} chooses the step alone; give variant={replacement} (the "
                      "paper's names, which also choose the observation normalisation)", DeprecationWarning,
                      stacklevel=2)
        scale_by_reward_std, normalize_obs = step_rule != "brs", None
    else:
        if variant is None:
            variant = "V2-t" if keeps_top else "V2"
        variant = base.check_choice(variant, "variant", VARIANTS, solver=name)
        if variant.endswith("-t") and top_directions is None:
            raise ValueError(f"{name}: variant {variant!r} keeps the top b directions: pass top_directions, an int "
                             f"in [1, pop_size / 2 = {directions}]")
        if not variant.endswith("-t") and keeps_top:
            raise ValueError(f"{name}: variant {variant!r} uses all {directions} directions, but "
                             f"top_directions={top_directions}; use variant V1-t or V2-t")
        scale_by_reward_std, normalize_obs = variant != "BRS", NORMALIZES_OBS[variant]
    if top_directions is None:
        top_directions = directions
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
        if scale_by_reward_std:
            reward_std = jnp.std(jnp.concatenate([reward_plus[top], reward_minus[top]]))
            # A generation whose rewards are all equal has no direction; avoid 0 / 0.
            step = jnp.where(reward_std > 0, step / jnp.where(reward_std > 0, reward_std, 1.0), 0.0)
        return ARSState(
            mean=unravel(flat_mean + learning_rate * step),
            best=base.update_best(state.best, population, fitness),
            generation=state.generation + 1,
        )

    return base.Solver(init=init, ask=ask, tell=tell, best=base.best_of, center=base.mean_of,
                       pop_size=pop_size, name=name, normalize_obs=normalize_obs)
