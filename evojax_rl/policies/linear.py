"""Linear policy: ``raw = obs @ w + b``, then the head.

The static linear policy of ARS (Mania, Guy & Recht 2018, "Simple random search of static linear policies is
competitive for reinforcement learning", arXiv:1803.07055): a single matrix ``M`` acting on the observation,
initialised to zero (their Algorithm 2 starts from ``M_0 = 0``). With the default :func:`continuous` head the
action is ``tanh(obs @ w + b)``, so the zero policy outputs zeros.

Parameters: ``{"w": [obs_size, units], "b": [units]}`` (no ``"b"`` with ``bias=False``), float32, where
``units = head.units(action_size)``.
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp

from evojax_rl.policies import _common
from evojax_rl.policies import heads as heads_lib
from evojax_rl.policies.base import Policy


def linear(
    head: heads_lib.Head | str = heads_lib.continuous(),
    bias: bool = True,
    *,
    init_scale: float = 0.0,
) -> Policy:
    """Builds a linear policy.

    Args:
      head: output head (a :class:`~evojax_rl.policies.heads.Head` or a name such as ``"argmax"``).
        Default :func:`~evojax_rl.policies.heads.continuous`.
      bias: whether to add a bias vector ``b`` (ARS's ``M x`` has none; it helps with uncentred
        observations). Default True.
      init_scale: weights start as ``init_scale * N(0, 1)``; finite, >= 0. Default 0.0: all-zero weights as in
        ARS (the solver's noise breaks the symmetry). Biases always start at zero.

    Returns:
      ``Policy("linear", init, initial_carry, apply)``:
      ``init(key, obs_size, action_size) -> {"w": [obs_size, units], "b": [units]}``;
      ``initial_carry(params) -> ()``; ``apply(params, obs [obs_size], carry, key) -> (action, carry)``.
    """
    owner = "linear"
    head = heads_lib.get(head, owner=owner)
    if not isinstance(bias, bool):
        raise ValueError(f"{owner}: bias must be a bool, got {bias!r}")
    init_scale = _common.finite_nonnegative(init_scale, "init_scale", owner=owner)

    def init(key: jax.Array, obs_size: int, action_size: int) -> dict[str, jax.Array]:
        obs_size = _common.positive_int(obs_size, "obs_size", owner=owner)
        _common.positive_int(action_size, "action_size", owner=owner)
        units = head.units(action_size)
        if init_scale == 0.0:
            w = jnp.zeros((obs_size, units), jnp.float32)
        else:
            w = init_scale * jax.random.normal(key, (obs_size, units), jnp.float32)
        params = {"w": w}
        if bias:
            params["b"] = jnp.zeros((units,), jnp.float32)
        return params

    def initial_carry(params: Any) -> tuple:
        del params  # feed-forward: no state
        return ()

    def apply(params: dict[str, jax.Array], obs: jax.Array, carry: Any, key: jax.Array | None):
        obs = _common.check_obs(obs, params["w"].shape[0], owner=owner)
        raw = obs @ params["w"]
        if "b" in params:
            raw = raw + params["b"]
        return heads_lib.act(head, raw, key, owner=owner), carry

    return Policy("linear", init, initial_carry, apply)
