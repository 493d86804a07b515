"""Multi-layer perceptron policy: affine layers with a hidden nonlinearity, then the head.

``h_0 = obs``, ``h_{k+1} = activation(h_k @ w_k + b_k)`` for each hidden layer, ``raw = h_L @ w_L + b_L``
(no nonlinearity on the last layer: the head squashes or selects), ``action = head.act(raw, key)``.

Parameters: ``{"layers": [{"w": [in, out], "b": [out]}, ...]}``, float32, one entry per hidden layer plus the
output layer (``out = head.units(action_size)``). Weights start LeCun-normal (truncated normal with variance
``1 / fan_in``, the same initializer as flax's ``nn.Dense`` default), biases at zero; ``output_init_scale``
scales the output layer's start, and 0 starts it at zero: the policy then begins as ARS's zero policy (Mania
et al. 2018 start their linear map at ``M_0 = 0``; the solver's noise breaks the symmetry) while its hidden
layers start as random features.
"""

from __future__ import annotations

from typing import Any, Callable, Sequence

import jax

from evojax_rl.policies import _common
from evojax_rl.policies import heads as heads_lib
from evojax_rl.policies.base import Policy


def _check_hidden_sizes(hidden_sizes: Any, *, owner: str) -> tuple[int, ...]:
    if isinstance(hidden_sizes, (str, bytes)) or not isinstance(hidden_sizes, Sequence):
        raise ValueError(
            f"{owner}: hidden_sizes must be a sequence of positive ints such as (64, 64), got {hidden_sizes!r}"
        )
    return tuple(_common.positive_int(size, f"hidden_sizes[{i}]", owner=owner) for i, size in enumerate(hidden_sizes))


def mlp(
    hidden_sizes: Sequence[int] = (64, 64),
    activation: str | Callable[[jax.Array], jax.Array] = "tanh",
    head: heads_lib.Head | str = heads_lib.continuous(),
    output_init_scale: float = 1.0,
) -> Policy:
    """Builds an MLP policy.

    Args:
      hidden_sizes: widths of the hidden layers, positive ints. Default ``(64, 64)``. ``()`` gives a single
        affine layer (a linear policy with LeCun-normal init).
      activation: hidden nonlinearity, one of ``"tanh"``, ``"relu"``, ``"elu"``, ``"gelu"`` (tanh
        approximation), ``"sigmoid"``, ``"identity"``, or any elementwise jnp callable. Default ``"tanh"``.
      head: output head (a :class:`~evojax_rl.policies.heads.Head` or a name). Default
        :func:`~evojax_rl.policies.heads.continuous`.
      output_init_scale: factor on the output layer's initial weights, a finite number >= 0. Default 1.0
        (LeCun-normal like the other layers); 0.0 starts the output layer at zero, so every action starts at
        the head's value for raw 0 (0 for the tanh head) whatever the observation.

    Returns:
      ``Policy("mlp", init, initial_carry, apply)``:
      ``init(key, obs_size, action_size) -> {"layers": [{"w": [in, out], "b": [out]}, ...]}``;
      ``initial_carry(params) -> ()``; ``apply(params, obs [obs_size], carry, key) -> (action, carry)``.
      With ``obs_size = d``, hidden sizes ``h_1..h_L`` and ``u`` output units the parameter count is
      ``sum_k (n_k + 1) n_{k+1}`` over ``n = (d, h_1, ..., h_L, u)``.
    """
    owner = "mlp"
    hidden_sizes = _check_hidden_sizes(hidden_sizes, owner=owner)
    act_fn = _common.activation(activation, owner=owner)
    head = heads_lib.get(head, owner=owner)
    output_init_scale = _common.finite_nonnegative(output_init_scale, "output_init_scale", owner=owner)

    def init(key: jax.Array, obs_size: int, action_size: int) -> dict[str, list[dict[str, jax.Array]]]:
        obs_size = _common.positive_int(obs_size, "obs_size", owner=owner)
        _common.positive_int(action_size, "action_size", owner=owner)
        sizes = (obs_size, *hidden_sizes, head.units(action_size))
        keys = jax.random.split(key, len(sizes) - 1)
        layers = [_common.dense_params(k, n_in, n_out) for k, n_in, n_out in zip(keys, sizes[:-1], sizes[1:])]
        if output_init_scale != 1.0:   # exactly the default's draw otherwise
            layers[-1] = {**layers[-1], "w": output_init_scale * layers[-1]["w"]}
        return {"layers": layers}

    def initial_carry(params: Any) -> tuple:
        del params  # feed-forward: no state
        return ()

    def apply(params: dict[str, list[dict[str, jax.Array]]], obs: jax.Array, carry: Any, key: jax.Array | None):
        layers = params["layers"]
        h = _common.check_obs(obs, layers[0]["w"].shape[0], owner=owner)
        for layer in layers[:-1]:
            h = act_fn(h @ layer["w"] + layer["b"])
        raw = h @ layers[-1]["w"] + layers[-1]["b"]
        return heads_lib.act(head, raw, key, owner=owner), carry

    return Policy("mlp", init, initial_carry, apply)
