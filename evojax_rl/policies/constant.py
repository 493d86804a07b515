"""The constant policy: its parameters are the action itself.

This is how a benchmark function becomes a policy search problem (:func:`evojax_rl.tasks.function_task`):
the solver's candidate is the point, the one-step task evaluates it. The action is not squashed, so it can
reach any point.
"""

from __future__ import annotations

import jax.numpy as jnp

from evojax_rl.policies import _common
from evojax_rl.policies.base import Policy


def constant(init_value: float = 0.0) -> Policy:
    """A policy that ignores its observation and returns its parameter vector.

    Args:
      init_value: every coordinate of the initial parameters. Default 0.

    Returns:
      A :class:`~evojax_rl.policies.base.Policy` with params ``{"action": [action_size]}`` and no carry.
    """
    init_value = float(init_value)

    def init(key, obs_size, action_size):
        _common.positive_int(obs_size, "obs_size", owner="constant")
        action_size = _common.positive_int(action_size, "action_size", owner="constant")
        return {"action": jnp.full((action_size,), init_value, jnp.float32)}

    def initial_carry(params):
        return ()

    def apply(params, obs, carry, key):
        return params["action"], carry

    return Policy(name="constant", init=init, initial_carry=initial_carry, apply=apply)
