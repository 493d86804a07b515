"""Shared validation and building blocks for the policy factories (private).

Every check here runs in plain Python on static values (ints, names, array *shapes*), so a mistake raises a
ValueError naming the argument before anything is traced, and the shape checks still work inside ``jit`` and
``vmap`` where shapes are static.
"""

from __future__ import annotations

from typing import Any, Callable

import jax
import jax.numpy as jnp

from evojax_rl import checks
from evojax_rl.suggest import closest_hint  # noqa: F401 (re-exported for the policy modules)

# Hidden-layer nonlinearities by name. ``gelu`` is jax's default, the tanh approximation of Hendrycks & Gimpel.
ACTIVATIONS: dict[str, Callable[[jax.Array], jax.Array]] = {
    "tanh": jnp.tanh,
    "relu": jax.nn.relu,
    "elu": jax.nn.elu,
    "gelu": jax.nn.gelu,
    "sigmoid": jax.nn.sigmoid,
    "identity": lambda x: x,
}

# flax.linen.initializers.lecun_normal is this very jax initializer: truncated normal, variance 1 / fan_in.
lecun_normal = jax.nn.initializers.lecun_normal()
orthogonal = jax.nn.initializers.orthogonal()


def positive_int(value: Any, name: str, *, owner: str) -> int:
    """``value`` as a Python int if it is a positive integer (bools rejected), else ValueError naming ``name``."""
    return checks.positive_int(value, f"{owner}: {name}")


def finite_nonnegative(value: Any, name: str, *, owner: str) -> float:
    """``value`` as a float if it is a finite number >= 0, else ValueError naming ``name``."""
    return checks.number(value, f"{owner}: {name}", low=0.0)


def activation(value: str | Callable, *, owner: str) -> Callable[[jax.Array], jax.Array]:
    """The nonlinearity named ``value`` (see :data:`ACTIVATIONS`), or ``value`` itself if it is a callable."""
    if callable(value):
        return value
    if isinstance(value, str) and value in ACTIVATIONS:
        return ACTIVATIONS[value]
    raise ValueError(
        f"{owner}: unknown activation {value!r}: choose one of {', '.join(ACTIVATIONS)}"
        f"{closest_hint(value, ACTIVATIONS)}"
    )


def check_obs(obs: Any, obs_size: int, *, owner: str) -> jax.Array:
    """``obs`` as float32 if its shape is ``(obs_size,)``, else ValueError naming ``obs`` and the shape.

    ``apply`` handles a single observation; batches come from ``vmap``, inside which ``obs.shape`` is the
    per-example shape, so the check is exact under ``jit`` and ``vmap`` alike.
    """
    obs = jnp.asarray(obs)
    if obs.shape != (obs_size,):
        raise ValueError(
            f"{owner}: obs must have shape ({obs_size},), one observation (vmap apply for batches), "
            f"got shape {tuple(obs.shape)}"
        )
    return obs.astype(jnp.float32)


def check_carry_shape(value: Any, expected: tuple[int, ...], name: str, *, owner: str) -> jax.Array:
    """``value`` as float32 if its shape is ``expected``, else ValueError naming it."""
    value = jnp.asarray(value)
    if value.shape != expected:
        raise ValueError(
            f"{owner}: {name} must have shape {expected} (start from policy.initial_carry(params)), "
            f"got shape {tuple(value.shape)}"
        )
    return value.astype(jnp.float32)


def dense_params(key: jax.Array, fan_in: int, fan_out: int) -> dict[str, jax.Array]:
    """One affine layer ``{"w": [fan_in, fan_out], "b": [fan_out]}``: LeCun-normal weights, zero bias."""
    return {
        "w": lecun_normal(key, (fan_in, fan_out), jnp.float32),
        "b": jnp.zeros((fan_out,), jnp.float32),
    }
