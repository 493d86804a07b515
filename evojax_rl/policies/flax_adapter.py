"""Any ``flax.linen.Module`` as a policy.

The module computes the raw outputs (``head.units(action_size)`` of them) for ONE observation; the head turns
them into the action. Its variables dict (``{"params": ...}``) is the policy's parameter pytree, so a solver
evolves every leaf in it. flax is an optional dependency: it is imported only when :func:`from_flax` is
called.

Feed-forward modules: ``module(obs [obs_size]) -> raw [units]``. Recurrent modules follow flax's cell
convention ``module(carry, obs) -> (new_carry, raw)``; pass their initial carry as ``carry=``.
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp

from evojax_rl.policies import _common
from evojax_rl.policies import heads as heads_lib
from evojax_rl.policies.base import Policy


def _shapes(tree: Any) -> Any:
    return jax.tree_util.tree_map(lambda x: (tuple(x.shape), jnp.dtype(x.dtype).name), tree)


def from_flax(module: Any, head: heads_lib.Head | str = heads_lib.continuous(), carry: Any = None) -> Policy:
    """Wraps a flax module as a policy.

    Args:
      module: a ``flax.linen.Module``. With ``carry=None``, ``module.apply(variables, obs)`` must return the
        raw outputs, shape ``[head.units(action_size)]``. Otherwise ``module.apply(variables, carry, obs)``
        must return ``(new_carry, raw)`` with ``new_carry`` shaped like ``carry`` (e.g. a module around
        ``nn.GRUCell``).
      head: output head (a :class:`~evojax_rl.policies.heads.Head` or a name). Default
        :func:`~evojax_rl.policies.heads.continuous`.
      carry: ``None`` for a feed-forward module (carry ``()``); else the initial recurrent state, a pytree of
        arrays (e.g. ``jnp.zeros(hidden)``), returned by ``initial_carry`` at the start of every episode.

    Returns:
      ``Policy("flax", init, initial_carry, apply)``: ``init(key, obs_size, action_size)`` calls
      ``module.init(key, [carry,] jnp.zeros(obs_size))`` and returns its variables dict, after checking (by
      shape evaluation, no compute) that the module's output has shape ``[units]``;
      ``apply(params, obs [obs_size], carry, key) -> (action, carry')`` calls ``module.apply``.

    Raises:
      ImportError: flax is not installed.
      TypeError: ``module`` is not a ``flax.linen.Module``.
    """
    try:
        import flax.linen as nn
    except ImportError as err:
        raise ImportError(
            "from_flax needs flax, an optional dependency of evojax_rl: install it with `pip install flax`"
        ) from err
    owner = "from_flax"
    if not isinstance(module, nn.Module):
        raise TypeError(f"{owner}: module must be a flax.linen.Module, got {type(module).__name__}")
    head = heads_lib.get(head, owner=owner)
    recurrent = carry is not None
    start = jax.tree_util.tree_map(jnp.asarray, carry) if recurrent else ()
    name = type(module).__name__

    def init(key: jax.Array, obs_size: int, action_size: int) -> Any:
        obs_size = _common.positive_int(obs_size, "obs_size", owner=owner)
        _common.positive_int(action_size, "action_size", owner=owner)
        units = head.units(action_size)
        x = jnp.zeros((obs_size,), jnp.float32)
        inputs = (start, x) if recurrent else (x,)
        variables = module.init(key, *inputs)
        out = jax.eval_shape(module.apply, variables, *inputs)
        if recurrent:
            if not (isinstance(out, tuple) and len(out) == 2):
                raise ValueError(f"{owner}: with carry given, {name} must return (new_carry, raw), got {_shapes(out)}")
            new_carry, out = out
            if _shapes(new_carry) != _shapes(start):
                raise ValueError(
                    f"{owner}: {name} returns a carry shaped {_shapes(new_carry)}, but the initial carry is "
                    f"shaped {_shapes(start)}; they must match to be threaded through the episode"
                )
        if not hasattr(out, "shape") or tuple(out.shape) != (units,):
            got = tuple(out.shape) if hasattr(out, "shape") else _shapes(out)
            raise ValueError(
                f"{owner}: {name} must output shape ({units},) for the {head.name} head with "
                f"action_size={action_size}, got {got}"
            )
        return variables

    def initial_carry(params: Any) -> Any:
        del params  # the initial state is fixed at construction
        return start

    def apply(params: Any, obs: jax.Array, carry: Any, key: jax.Array | None):
        # The observation size is not recoverable from an arbitrary module's variables; the rank is, and a
        # wrong length fails in flax's own parameter shape check.
        obs = jnp.asarray(obs)
        if obs.ndim != 1:
            raise ValueError(
                f"{owner}: obs must have shape (obs_size,), one observation (vmap apply for batches), "
                f"got shape {tuple(obs.shape)}"
            )
        obs = obs.astype(jnp.float32)
        if recurrent:
            carry, raw = module.apply(params, carry, obs)
        else:
            raw = module.apply(params, obs)
        return heads_lib.act(head, raw, key, owner=owner), carry

    return Policy("flax", init, initial_carry, apply)
