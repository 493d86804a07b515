"""A small convolutional network in pure JAX: (conv -> activation -> max-pool) blocks, then one affine layer.

For one image, flattened row-major from ``input_shape = (height, width, channels)``::

    h_0 = obs.reshape(input_shape)
    h_{k+1} = max_pool(activation(conv(h_k, w_k) + b_k))      # "SAME" convolution, stride 1; pool window = stride
    raw = flatten(h_K) @ w_out + b_out                        # head.units(action_size) outputs
    action = head.act(raw, key)

With the defaults (channels 8 and 16, 5x5 kernels, 2x2 pools, ReLU) this is the MNIST network of EvoJAX's
``examples/train_mnist.py`` (Tang et al. 2022) and of Ha's "Evolving Stable Strategies" (2017) experiment:
11,274 parameters on 28x28 images, 4,074 on 8x8 digits.

Parameters: ``{"convs": [{"w": [k, k, c_in, c_out], "b": [c_out]}, ...], "out": {"w": [features, units],
"b": [units]}}``, float32, LeCun-normal weights (fan-in ``k * k * c_in``: flax's ``nn.Conv`` default) and zero
biases. Max-pooling uses non-overlapping windows without padding (flax's ``nn.max_pool`` with ``"VALID"``), so
each pool floors the spatial size.
"""

from __future__ import annotations

import math
from typing import Any, Callable, Sequence

import jax
import jax.numpy as jnp

from evojax_rl.policies import _common
from evojax_rl.policies import heads as heads_lib
from evojax_rl.policies.base import Policy

F32 = jnp.float32


def _shape(value: Any, owner: str) -> tuple[int, int, int]:
    if not (isinstance(value, Sequence) and len(value) == 3):
        raise ValueError(f"{owner}: input_shape must be (height, width, channels), e.g. (28, 28, 1), got {value!r}")
    return tuple(_common.positive_int(v, f"input_shape[{i}]", owner=owner) for i, v in enumerate(value))


def conv(
    input_shape: Sequence[int] = (28, 28, 1),
    channels: Sequence[int] = (8, 16),
    kernel_size: int = 5,
    pool_size: int = 2,
    activation: str | Callable[[jax.Array], jax.Array] = "relu",
    head: heads_lib.Head | str = heads_lib.identity(),
) -> Policy:
    """Builds a convolutional policy for flattened images.

    Args:
      input_shape: ``(height, width, channels)`` of one image; the observation is that image flattened
        row-major (``obs_size = height * width * channels``). Default ``(28, 28, 1)`` (MNIST).
      channels: output channels of each conv block, positive ints. Default ``(8, 16)``.
      kernel_size: square kernel side, a positive int. Default 5.
      pool_size: square max-pool window and stride after each conv, a positive int (1: no pooling). Default 2.
      activation: nonlinearity after each convolution (names as :func:`~evojax_rl.policies.mlp`). Default
        ``"relu"``.
      head: output head. Default :func:`~evojax_rl.policies.heads.identity` (a classifier's logits).

    Returns:
      ``Policy("conv", init, initial_carry, apply)``: ``init(key, obs_size, action_size)`` (``obs_size`` must
      equal ``prod(input_shape)``); ``apply(params, obs [obs_size], (), key) -> (action, ())``.

    Raises:
      ValueError: a bad size, or pooling that shrinks the image to nothing (naming the block).
    """
    owner = "conv"
    input_shape = _shape(input_shape, owner)
    if isinstance(channels, (str, bytes)) or not isinstance(channels, Sequence) or not channels:
        raise ValueError(f"{owner}: channels must be a non-empty sequence of positive ints such as (8, 16), "
                         f"got {channels!r}")
    channels = tuple(_common.positive_int(c, f"channels[{i}]", owner=owner) for i, c in enumerate(channels))
    kernel_size = _common.positive_int(kernel_size, "kernel_size", owner=owner)
    pool_size = _common.positive_int(pool_size, "pool_size", owner=owner)
    act_fn = _common.activation(activation, owner=owner)
    head = heads_lib.get(head, owner=owner)
    height, width, _ = input_shape
    for block in range(len(channels)):
        height, width = height // pool_size, width // pool_size
        if height == 0 or width == 0:
            raise ValueError(f"{owner}: {pool_size}x{pool_size} pooling after conv block {block} leaves no pixels "
                             f"of a {input_shape[0]}x{input_shape[1]} image; use fewer channels entries or a "
                             "smaller pool_size")
    features = height * width * channels[-1]
    obs_size_expected = math.prod(input_shape)

    def init(key: jax.Array, obs_size: int, action_size: int) -> dict[str, Any]:
        obs_size = _common.positive_int(obs_size, "obs_size", owner=owner)
        if obs_size != obs_size_expected:
            raise ValueError(f"{owner}: obs_size {obs_size} is not one image of input_shape {input_shape} "
                             f"({obs_size_expected} values)")
        units = head.units(action_size)
        keys = jax.random.split(key, len(channels) + 1)
        convs, c_in = [], input_shape[2]
        for k, c_out in zip(keys[:-1], channels):
            shape = (kernel_size, kernel_size, c_in, c_out)
            convs.append({"w": _common.lecun_normal(k, shape, F32), "b": jnp.zeros((c_out,), F32)})
            c_in = c_out
        return {"convs": convs, "out": _common.dense_params(keys[-1], features, units)}

    def initial_carry(params: Any) -> tuple:
        del params  # feed-forward
        return ()

    def apply(params: dict[str, Any], obs: jax.Array, carry: Any, key: jax.Array | None):
        h = _common.check_obs(obs, obs_size_expected, owner=owner).reshape(1, *input_shape)   # NHWC, N = 1
        for layer in params["convs"]:
            h = jax.lax.conv_general_dilated(h, layer["w"], window_strides=(1, 1), padding="SAME",
                                             dimension_numbers=("NHWC", "HWIO", "NHWC"))
            h = act_fn(h + layer["b"])
            if pool_size > 1:
                window = (1, pool_size, pool_size, 1)
                h = jax.lax.reduce_window(h, -jnp.inf, jax.lax.max, window, window, "VALID")
        raw = h.reshape(-1) @ params["out"]["w"] + params["out"]["b"]
        return heads_lib.act(head, raw, key, owner=owner), carry

    return Policy("conv", init, initial_carry, apply)
