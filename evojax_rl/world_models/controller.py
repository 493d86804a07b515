"""C, the controller of World Models: one linear layer from ``[z_t, h_t]`` to the action.

Ha & Schmidhuber (2018), "World Models", arXiv:1803.10122, section 2.3, equation ``a_t = W_c [z_t h_t] + b_c``:
deliberately tiny (867 parameters for CarRacing: ``(32 + 256) x 3 + 3``) so that the credit assignment is left
to V and M and C can be evolved with CMA-ES. Its observation is the concatenation ``[z, h]`` that both the
dream (:func:`evojax_rl.world_models.dream.dream_task`) and the agent in the real environment
(:func:`evojax_rl.world_models.agent.agent`) hand it, so the same parameters run in both.

Heads (how the ``units`` outputs become the action; :mod:`evojax_rl.policies.heads`):

- ``"continuous"``: ``tanh`` of ``action_size`` outputs (CarRacing's steer, gas, brake; the paper clips
  instead, tanh keeps the task protocol's [-1, 1] range smoothly);
- ``"softmax"``: an action drawn from the softmax of ``action_size`` logits;
- ``"argmax"``: the largest of ``action_size`` logits;
- ``"svo"``: the single-value output of the World Models thesis on Atari Skiing: one tanh unit whose range is
  cut into ``action_size`` equal intervals (so C's size does not grow with the action count).

``use_hidden=False`` reads only ``z`` (the first ``latent_size`` entries of the observation): the paper's "V
model only" row of the CarRacing table and the thesis' "only z" column. ``use_cell=True`` reads M's LSTM cell
state too, ``[z, h, c]``, and ``bias=False`` drops ``b``: the controller of the authors' DoomTakeCover code
(``doomrnn/config.py`` of hardmaru/WorldModelsExperiments: input ``576 + 512`` = ``[z, h, c]`` for z of 64 and
an LSTM of 512, one tanh output, no bias), the paper's 1,088 parameters for Doom; its action is left below
-1/3, right above 1/3 and none between, which is the ``"svo"`` head over the three actions.

This is the library's linear policy (:func:`evojax_rl.policies.linear`) on the selected part of the observation,
with the parameters ``{"w": [inputs, units], "b": [units]}``, starting at zero.
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp

from evojax_rl import checks
from evojax_rl.policies import heads as heads_lib
from evojax_rl.policies.base import Policy
from evojax_rl.policies.linear import linear

HEADS = ("continuous", "softmax", "argmax", "svo")


def make_head(head: str, action_size: int, svo_order=None) -> heads_lib.Head:
    """The :class:`~evojax_rl.policies.heads.Head` named ``head`` (one of :data:`HEADS`) for ``action_size``;
    ``svo_order``: the ``"svo"`` head's action per interval, lowest first (see
    :func:`~evojax_rl.policies.heads.single_value`; None: interval i is action i)."""
    head = checks.choice(head, "head", HEADS)
    action_size = checks.positive_int(action_size, "action_size")
    if svo_order is not None and head != "svo":
        raise ValueError(f"svo_order orders the svo head's intervals; head {head!r} has none (drop svo_order)")
    if head == "continuous":
        return heads_lib.continuous()
    if head == "softmax":
        return heads_lib.softmax_sample()
    if head == "argmax":
        return heads_lib.argmax()
    return heads_lib.single_value(action_size, svo_order)


def parameter_count(latent_size: int, hidden_size: int, action_size: int, *, head: str = "continuous",
                    use_hidden: bool = True, use_cell: bool = False, bias: bool = True) -> int:
    """C's number of parameters: ``inputs x units (+ units with bias)``, ``inputs`` the read part of
    ``[z, h, c]`` (``latent_size``, plus ``hidden_size`` with ``use_hidden``, plus ``hidden_size`` more with
    ``use_cell``), ``units = 1`` for ``"svo"`` else ``action_size``. 867 for CarRacing (32, 256, 3); 1,088 for
    the authors' Doom controller (64, 512, 3, ``head="svo", use_cell=True, bias=False``)."""
    units = make_head(head, action_size).units(action_size)
    inputs = _inputs(latent_size, hidden_size, use_hidden, use_cell)
    return inputs * units + (units if checks.boolean(bias, "bias") else 0)


def _inputs(latent_size, hidden_size, use_hidden, use_cell) -> int:
    latent_size = checks.positive_int(latent_size, "latent_size")
    hidden_size = checks.positive_int(hidden_size, "hidden_size")
    use_hidden, use_cell = checks.boolean(use_hidden, "use_hidden"), checks.boolean(use_cell, "use_cell")
    if use_cell and not use_hidden:
        raise ValueError("use_cell=True reads [z, h, c] and needs use_hidden=True (only z and c is not a "
                         "controller of the paper)")
    return latent_size + hidden_size * (int(use_hidden) + int(use_cell))


def observation_size(latent_size: int, hidden_size: int, *, use_cell: bool = False) -> int:
    """Entries of the observation C is handed: ``[z, h]``, or ``[z, h, c]`` with ``use_cell``."""
    return latent_size + hidden_size * (2 if use_cell else 1)


def observation(z: jax.Array, carry: tuple, *, use_cell: bool = False) -> jax.Array:
    """What C is handed at a step: ``[z, h]``, or ``[z, h, c]`` with ``use_cell``, from M's LSTM carry
    ``(c, h)`` (the dream's and the agent's, so the same parameters run in both)."""
    c, h = carry
    return jnp.concatenate([z, h, c] if use_cell else [z, h])


def controller(latent_size: int, hidden_size: int, action_size: int, *, head: str = "continuous",
               use_hidden: bool = True, use_cell: bool = False, bias: bool = True, svo_order=None) -> Policy:
    """Builds C (Ha & Schmidhuber 2018, section 2.3; see the module docstring) as a Policy.

    Args:
      latent_size: V's ``latent_size``, int >= 1.
      hidden_size: M's ``hidden_size``, int >= 1 (the observation is ``[z, h]`` of
        ``latent_size + hidden_size`` entries whether or not C reads ``h``; ``[z, h, c]`` with ``use_cell``).
      action_size: the task's action size (continuous: vector length; discrete: number of actions).
      head: one of ``"continuous"``, ``"softmax"``, ``"argmax"``, ``"svo"``. Default ``"continuous"``.
      use_hidden: read ``h`` too (default True); False: only ``z``.
      use_cell: read M's cell state ``c`` too, from an observation ``[z, h, c]`` (the dream's and the agent's
        with ``use_cell=True``). Default False.
      bias: add ``b`` (default True; the authors' Doom controller has none).
      svo_order: with ``head="svo"``, the action of each interval, lowest first (ViZDoom's take_cover: ``(2, 0,
        1)``, left / none / right as the authors' controller). Default None: interval i is action i.

    Returns:
      ``Policy("world_models_controller", ...)``; ``init(key, obs_size, action_size)`` checks that
      ``obs_size`` is :func:`observation_size`'s and ``action_size`` is the one given here.
    """
    inputs = _inputs(latent_size, hidden_size, use_hidden, use_cell)
    action_size = checks.positive_int(action_size, "action_size")
    built_head = make_head(head, action_size, svo_order)
    built_head.units(action_size)   # the head's own check (softmax needs two actions), before anything is traced
    obs_size = observation_size(latent_size, hidden_size, use_cell=use_cell)
    layer = linear(built_head, bias=checks.boolean(bias, "bias"))
    owner = "world_models controller"
    parts = "[z, h, c] of latent_size + 2 x hidden_size" if use_cell else "[z, h] of latent_size + hidden_size"

    def init(key: jax.Array, task_obs_size: int, task_action_size: int) -> dict[str, jax.Array]:
        if task_obs_size != obs_size:
            raise ValueError(f"{owner}: the observation must be {parts} = {obs_size} entries, the task's has "
                             f"{task_obs_size}")
        if task_action_size != action_size:
            raise ValueError(f"{owner}: built for action_size {action_size}, the task has {task_action_size}")
        return layer.init(key, inputs, action_size)

    def initial_carry(params: Any) -> tuple:
        del params  # C is feed-forward; the memory is M's, carried by the dream or the agent
        return ()

    def apply(params, obs, carry, key):
        return layer.apply(params, obs[:inputs], carry, key)

    return Policy("world_models_controller", init, initial_carry, apply, recurrent=False)


__all__ = ["controller", "parameter_count", "observation_size", "observation", "make_head", "HEADS"]
