"""Recurrent policies: a GRU or LSTM cell over the observation stream, then an affine read-out and the head.

The hidden state is the policy's carry: ``initial_carry(params)`` gives zeros at the start of an episode,
``apply`` returns the next state, and the rollout threads it from step to step. Per step::

    carry' = cell(params["cell"], obs, carry)
    raw    = h' @ params["out"]["w"] + params["out"]["b"]
    action = head.act(raw, key)

The cells are written out in jnp (no flax needed); their gate equations are in :func:`gru` and :func:`lstm`.
Initialisation: input weights LeCun-normal (variance ``1 / obs_size``), recurrent weights orthogonal per gate
(as flax's cells do, so the state neither explodes nor vanishes at the start), read-out LeCun-normal, biases
zero except the LSTM forget gate (see :func:`lstm`).
"""

from __future__ import annotations

import math
import numbers
from typing import Any

import jax
import jax.numpy as jnp

from evojax_rl.policies import _common
from evojax_rl.policies import heads as heads_lib
from evojax_rl.policies.base import Policy


def _cell_params(key: jax.Array, obs_size: int, hidden_size: int, gates: int, bias: jax.Array) -> dict[str, jax.Array]:
    """Fused gate weights ``{"wx": [obs, G H], "wh": [H, G H], "b": [G H]}`` for ``G`` gates of width ``H``."""
    key_x, key_h = jax.random.split(key)
    wx = _common.lecun_normal(key_x, (obs_size, gates * hidden_size), jnp.float32)
    # One orthogonal [H, H] block per gate: an orthogonal matrix of the fused [H, G H] shape would only have
    # orthonormal rows, not an orthogonal map per gate.
    wh = jnp.concatenate(
        [_common.orthogonal(k, (hidden_size, hidden_size), jnp.float32) for k in jax.random.split(key_h, gates)],
        axis=1,
    )
    return {"wx": wx, "wh": wh, "b": bias}


def _check_hidden_size(hidden_size: Any, *, owner: str) -> int:
    return _common.positive_int(hidden_size, "hidden_size", owner=owner)


def gru_cell(cell: dict[str, jax.Array], x: jax.Array, h: jax.Array) -> jax.Array:
    """One GRU step (Cho et al. 2014) for one example: ``x [obs]``, ``h [H]`` -> ``h' [H]``.

    Gate blocks of ``wx``, ``wh``, ``b`` are ordered ``(z, r, n)``; see :func:`gru` for the equations.
    """
    hidden = h.shape[-1]
    gx = x @ cell["wx"] + cell["b"]                      # [3H]: W x + b for all three gates
    gh = h @ cell["wh"][:, : 2 * hidden]                 # [2H]: U h for the update and reset gates
    z = jax.nn.sigmoid(gx[:hidden] + gh[:hidden])
    r = jax.nn.sigmoid(gx[hidden : 2 * hidden] + gh[hidden:])
    # Cho et al. apply the reset gate before the recurrent product: U_n (r * h), not r * (U_n h).
    n = jnp.tanh(gx[2 * hidden :] + (r * h) @ cell["wh"][:, 2 * hidden :])
    return z * h + (1.0 - z) * n


def lstm_cell(
    cell: dict[str, jax.Array], x: jax.Array, carry: tuple[jax.Array, jax.Array]
) -> tuple[jax.Array, jax.Array]:
    """One LSTM step for one example: ``x [obs]``, ``(h [H], c [H])`` -> ``(h', c')``.

    Gate blocks of ``wx``, ``wh``, ``b`` are ordered ``(i, f, g, o)``; see :func:`lstm` for the equations.
    """
    h, c = carry
    hidden = h.shape[-1]
    gates = x @ cell["wx"] + h @ cell["wh"] + cell["b"]  # [4H]
    i = jax.nn.sigmoid(gates[:hidden])
    f = jax.nn.sigmoid(gates[hidden : 2 * hidden])
    g = jnp.tanh(gates[2 * hidden : 3 * hidden])
    o = jax.nn.sigmoid(gates[3 * hidden :])
    c = f * c + i * g
    return o * jnp.tanh(c), c


def gru(hidden_size: int = 32, head: heads_lib.Head | str = heads_lib.continuous()) -> Policy:
    """Builds a GRU policy (Cho et al. 2014, "Learning phrase representations using RNN encoder-decoder for
    statistical machine translation", arXiv:1406.1078, eqs. 5-8).

    With ``sigma`` the logistic function and ``*`` the elementwise product, per step::

        z  = sigma(W_z x + U_z h + b_z)              # update gate
        r  = sigma(W_r x + U_r h + b_r)              # reset gate
        n  = tanh(W_n x + U_n (r * h) + b_n)         # candidate state
        h' = z * h + (1 - z) * n

    (Cho et al.'s convention: ``z`` keeps the old state; the reset gate acts before ``U_n``.)

    Args:
      hidden_size: ``H``, positive int. Default 32.
      head: output head (a :class:`~evojax_rl.policies.heads.Head` or a name). Default
        :func:`~evojax_rl.policies.heads.continuous`.

    Returns:
      ``Policy("gru", init, initial_carry, apply)``. Parameters
      ``{"cell": {"wx": [obs_size, 3H], "wh": [H, 3H], "b": [3H]}, "out": {"w": [H, units], "b": [units]}}``
      with gate blocks ordered ``(z, r, n)``; carry ``h``: float32 ``[H]``, zeros from ``initial_carry``;
      ``apply(params, obs [obs_size], h [H], key) -> (action, h')``.
    """
    owner = "gru"
    hidden_size = _check_hidden_size(hidden_size, owner=owner)
    head = heads_lib.get(head, owner=owner)

    def init(key: jax.Array, obs_size: int, action_size: int) -> dict[str, dict[str, jax.Array]]:
        obs_size = _common.positive_int(obs_size, "obs_size", owner=owner)
        _common.positive_int(action_size, "action_size", owner=owner)
        units = head.units(action_size)
        key_cell, key_out = jax.random.split(key)
        bias = jnp.zeros((3 * hidden_size,), jnp.float32)
        return {
            "cell": _cell_params(key_cell, obs_size, hidden_size, 3, bias),
            "out": _common.dense_params(key_out, hidden_size, units),
        }

    def initial_carry(params: dict[str, dict[str, jax.Array]]) -> jax.Array:
        return jnp.zeros((params["cell"]["wh"].shape[0],), jnp.float32)

    def apply(params: dict[str, dict[str, jax.Array]], obs: jax.Array, carry: jax.Array, key: jax.Array | None):
        cell = params["cell"]
        x = _common.check_obs(obs, cell["wx"].shape[0], owner=owner)
        h = _common.check_carry_shape(carry, (cell["wh"].shape[0],), "carry", owner=owner)
        h = gru_cell(cell, x, h)
        raw = h @ params["out"]["w"] + params["out"]["b"]
        return heads_lib.act(head, raw, key, owner=owner), h

    return Policy("gru", init, initial_carry, apply)


def lstm(
    hidden_size: int = 32,
    head: heads_lib.Head | str = heads_lib.continuous(),
    *,
    forget_bias: float = 1.0,
) -> Policy:
    """Builds an LSTM policy (Hochreiter & Schmidhuber 1997, "Long short-term memory", Neural Computation
    9(8); with the forget gate of Gers, Schmidhuber & Cummins 2000, as in every modern LSTM).

    With ``sigma`` the logistic function and ``*`` the elementwise product, per step::

        i  = sigma(W_i x + U_i h + b_i)              # input gate
        f  = sigma(W_f x + U_f h + b_f)              # forget gate
        g  = tanh(W_g x + U_g h + b_g)               # cell input
        o  = sigma(W_o x + U_o h + b_o)              # output gate
        c' = f * c + i * g
        h' = o * tanh(c')

    Args:
      hidden_size: ``H``, positive int. Default 32.
      head: output head (a :class:`~evojax_rl.policies.heads.Head` or a name). Default
        :func:`~evojax_rl.policies.heads.continuous`.
      forget_bias: initial value of ``b_f``, a finite number. Default 1.0 (Gers et al. 2000; Jozefowicz et al.
        2015): the cell starts out remembering instead of forgetting. The other biases start at zero.

    Returns:
      ``Policy("lstm", init, initial_carry, apply)``. Parameters
      ``{"cell": {"wx": [obs_size, 4H], "wh": [H, 4H], "b": [4H]}, "out": {"w": [H, units], "b": [units]}}``
      with gate blocks ordered ``(i, f, g, o)``; carry ``(h, c)``: two float32 ``[H]``, zeros from
      ``initial_carry``; ``apply(params, obs [obs_size], (h, c), key) -> (action, (h', c'))``.
    """
    owner = "lstm"
    hidden_size = _check_hidden_size(hidden_size, owner=owner)
    head = heads_lib.get(head, owner=owner)
    if isinstance(forget_bias, bool) or not isinstance(forget_bias, numbers.Real) or not math.isfinite(forget_bias):
        raise ValueError(f"{owner}: forget_bias must be a finite number, got {forget_bias!r}")
    forget_bias = float(forget_bias)

    def init(key: jax.Array, obs_size: int, action_size: int) -> dict[str, dict[str, jax.Array]]:
        obs_size = _common.positive_int(obs_size, "obs_size", owner=owner)
        _common.positive_int(action_size, "action_size", owner=owner)
        units = head.units(action_size)
        key_cell, key_out = jax.random.split(key)
        bias = jnp.zeros((4 * hidden_size,), jnp.float32).at[hidden_size : 2 * hidden_size].set(forget_bias)
        return {
            "cell": _cell_params(key_cell, obs_size, hidden_size, 4, bias),
            "out": _common.dense_params(key_out, hidden_size, units),
        }

    def initial_carry(params: dict[str, dict[str, jax.Array]]) -> tuple[jax.Array, jax.Array]:
        hidden = params["cell"]["wh"].shape[0]
        return jnp.zeros((hidden,), jnp.float32), jnp.zeros((hidden,), jnp.float32)

    def apply(params: dict[str, dict[str, jax.Array]], obs: jax.Array, carry: tuple[jax.Array, jax.Array],
              key: jax.Array | None):
        cell = params["cell"]
        x = _common.check_obs(obs, cell["wx"].shape[0], owner=owner)
        hidden = cell["wh"].shape[0]
        if not (isinstance(carry, (tuple, list)) and len(carry) == 2):
            raise ValueError(
                f"{owner}: carry must be the pair (h, c) from policy.initial_carry(params), "
                f"got {type(carry).__name__}"
            )
        h = _common.check_carry_shape(carry[0], (hidden,), "carry h", owner=owner)
        c = _common.check_carry_shape(carry[1], (hidden,), "carry c", owner=owner)
        h, c = lstm_cell(cell, x, (h, c))
        raw = h @ params["out"]["w"] + params["out"]["b"]
        return heads_lib.act(head, raw, key, owner=owner), (h, c)

    return Policy("lstm", init, initial_carry, apply)
