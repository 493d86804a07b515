"""Output heads: how a network's raw outputs become an action.

A :class:`Head` tells a policy factory how many raw output units the network needs for a task with
``action_size`` actions (``head.units(action_size)``) and maps those raw outputs to the action the task takes
(``head.act(raw, key)``, for ONE example: ``raw`` has shape ``[units]``). The heads follow the task protocol
(:mod:`evojax_rl.tasks.base`):

- :func:`continuous`: ``tanh(raw)``, a float32 vector of length ``action_size`` in [-1, 1].
- :func:`argmax`: the index of the largest of ``action_size`` logits, an int32 scalar.
- :func:`softmax_sample`: an index drawn from ``softmax(logits / temperature)`` with the key, an int32 scalar.
- :func:`identity`: the raw outputs themselves, unbounded float32 (scores such as a classifier's logits).
- :func:`single_value`: the single-value output (SVO) of Ha's World Models thesis: one tanh unit whose range
  [-1, 1] is cut into ``num_actions`` equal intervals; the interval holding the value is the action.

Each factory returns a new immutable :class:`Head`; :func:`get` also resolves the argument-free heads by name.
"""

from __future__ import annotations

import numbers
from typing import Callable, NamedTuple, Sequence

import jax
import jax.numpy as jnp

from evojax_rl.policies import _common


class Head(NamedTuple):
    """An output head as static metadata plus two functions.

    Attributes:
      name: e.g. ``"continuous"``.
      discrete: whether the action is an int32 index (otherwise a float32 vector in [-1, 1]).
      needs_key: whether ``act`` uses the PRNG key (stochastic heads); deterministic heads ignore it.
      units: ``units(action_size) -> int``, the number of raw outputs the network must produce; validates
        ``action_size`` (ValueError naming it) before anything is built.
      act: ``act(raw, key) -> action`` for one example, ``raw`` of shape ``[units]``; pure, jit-able, vmappable.
    """

    name: str
    discrete: bool
    needs_key: bool
    units: Callable[[int], int]
    act: Callable[[jax.Array, jax.Array | None], jax.Array]


def continuous() -> Head:
    """Continuous actions: ``action = tanh(raw)``, float32 ``[action_size]`` in [-1, 1]; units = ``action_size``.

    tanh squashes into the task protocol's range ([-1, 1], brax's convention) smoothly instead of clipping,
    so a perturbation of the parameters keeps moving the action until the unit saturates.
    """

    def units(action_size: int) -> int:
        return _common.positive_int(action_size, "action_size", owner="continuous head")

    def act(raw: jax.Array, key: jax.Array | None) -> jax.Array:
        del key  # deterministic
        return jnp.tanh(raw).astype(jnp.float32)

    return Head("continuous", False, False, units, act)


def identity() -> Head:
    """Unbounded scores: ``action = raw``, float32 ``[action_size]``; units = ``action_size``.

    For tasks whose action is a vector of scores rather than a motor command in [-1, 1]: a classification
    task takes a classifier's logits (a tanh would cap every logit at 1 and so every class probability below
    ``e / (e + (C - 1) / e)``).
    """

    def units(action_size: int) -> int:
        return _common.positive_int(action_size, "action_size", owner="identity head")

    def act(raw: jax.Array, key: jax.Array | None) -> jax.Array:
        del key  # deterministic
        return jnp.asarray(raw, jnp.float32)

    return Head("identity", False, False, units, act)


def argmax() -> Head:
    """Discrete greedy actions: ``action = argmax(raw)``, an int32 scalar; units = ``action_size`` logits.

    Ties go to the lowest index (``jnp.argmax``). ``action_size = 1`` is allowed (a constant policy).
    """

    def units(action_size: int) -> int:
        return _common.positive_int(action_size, "action_size", owner="argmax head")

    def act(raw: jax.Array, key: jax.Array | None) -> jax.Array:
        del key  # deterministic
        return jnp.argmax(raw).astype(jnp.int32)

    return Head("argmax", True, False, units, act)


def softmax_sample(temperature: float = 1.0) -> Head:
    """Discrete stochastic actions drawn from ``softmax(raw / temperature)`` with the key; int32 scalar.

    Args:
      temperature: finite, > 0. Default 1.0 (the plain softmax of the logits). Lower is greedier.

    Units = ``action_size`` logits; ``action_size`` must be >= 2 (with one action there is nothing to sample).
    """
    if isinstance(temperature, bool) or not isinstance(temperature, numbers.Real) or not (
        0.0 < float(temperature) < float("inf")
    ):
        raise ValueError(f"softmax_sample head: temperature must be a finite number > 0, got {temperature!r}")
    temperature = float(temperature)

    def units(action_size: int) -> int:
        action_size = _common.positive_int(action_size, "action_size", owner="softmax_sample head")
        if action_size < 2:
            raise ValueError(f"softmax_sample head: action_size must be >= 2 to sample from, got {action_size}")
        return action_size

    def act(raw: jax.Array, key: jax.Array | None) -> jax.Array:
        # categorical takes unnormalised log-probabilities: softmax(raw / T) without forming it.
        return jax.random.categorical(key, raw / temperature).astype(jnp.int32)

    return Head("softmax_sample", True, True, units, act)


def interval_index(value: jax.Array, num_actions: int) -> jax.Array:
    """The SVO mapping: index of the interval of [-1, 1], cut into ``num_actions`` equal parts, holding ``value``.

    Intervals are half-open ``[-1 + 2k/n, -1 + 2(k+1)/n)`` except the last, which is closed so that
    ``value = 1.0`` maps to ``num_actions - 1``. Values outside [-1, 1] clip to the end intervals.
    E.g. with 3 actions: -1.0 -> 0, -0.9 -> 0, 0.0 -> 1, 0.5 -> 2, 1.0 -> 2.

    Args:
      value: float array of any shape (tanh outputs).
      num_actions: int >= 1, static.

    Returns:
      int32 array of ``value``'s shape with entries in [0, num_actions).
    """
    num_actions = _common.positive_int(num_actions, "num_actions", owner="interval_index")
    value = jnp.asarray(value, jnp.float32)
    index = jnp.floor((value + 1.0) * 0.5 * num_actions)
    return jnp.clip(index, 0, num_actions - 1).astype(jnp.int32)


def single_value(num_actions: int, order: Sequence[int] | None = None) -> Head:
    """Single-value output (SVO): one tanh unit, its range split into ``num_actions`` equal intervals.

    The single-value output of Ha's World Models thesis: a discrete policy whose network has a single output
    ``v = tanh(raw[0])``; the action is :func:`interval_index` ``(v, num_actions)``. Units = 1, so the
    network's size does not grow with the number of actions.

    Args:
      num_actions: the task's number of actions, int >= 2. It is part of the head (not inferred at ``init``)
        because the network has one output unit, so nothing in the parameters records the action count and
        ``apply`` could not otherwise know how to cut [-1, 1]. ``init`` checks it equals ``action_size``.
      order: the action of each interval, lowest first: a permutation of ``range(num_actions)``. Default
        None: interval i is action i. (World Models' DoomTakeCover controller turns left below -1/3, does
        nothing between and turns right above 1/3; ViZDoom's wrapper numbers its actions none, right, left,
        so its order is ``(2, 0, 1)``.)
    """
    num_actions = _common.positive_int(num_actions, "num_actions", owner="single_value head")
    if num_actions < 2:
        raise ValueError(f"single_value head: num_actions must be >= 2, got {num_actions}")
    if order is not None:
        order = tuple(order)
        if (not all(isinstance(a, numbers.Integral) and not isinstance(a, bool) for a in order)
                or sorted(int(a) for a in order) != list(range(num_actions))):
            raise ValueError(f"single_value head: order must be a permutation of 0..{num_actions - 1} (the action "
                             f"of each interval, lowest first), got {list(order)}")
    table = None if order is None else jnp.asarray([int(a) for a in order], jnp.int32)

    def units(action_size: int) -> int:
        action_size = _common.positive_int(action_size, "action_size", owner="single_value head")
        if action_size != num_actions:
            raise ValueError(
                f"single_value head: action_size must equal the head's num_actions={num_actions}, "
                f"got {action_size}; build the head with single_value({action_size})"
            )
        return 1

    def act(raw: jax.Array, key: jax.Array | None) -> jax.Array:
        del key  # deterministic
        interval = interval_index(jnp.tanh(raw[0]), num_actions)
        return interval if table is None else table[interval]

    return Head("single_value", True, False, units, act)


# Heads that take no required argument, by name (single_value needs num_actions, so it is not here).
HEADS: dict[str, Callable[[], Head]] = {
    "continuous": continuous,
    "argmax": argmax,
    "softmax_sample": softmax_sample,
    "identity": identity,
}


def get(head: Head | str, *, owner: str = "policy") -> Head:
    """``head`` itself if it is a :class:`Head`; a name in :data:`HEADS` gives that head with its defaults.

    Raises ValueError for an unknown name (listing the names, suggesting the closest) and for
    ``"single_value"`` (which needs ``single_value(num_actions)``); TypeError for anything else.
    """
    if isinstance(head, Head):
        return head
    if isinstance(head, str):
        if head in HEADS:
            return HEADS[head]()
        if head == "single_value":
            raise ValueError(f"{owner}: the single_value head needs the action count: pass single_value(num_actions)")
        raise ValueError(
            f"{owner}: unknown head {head!r}: choose one of {', '.join([*HEADS, 'single_value'])}"
            f"{_common.closest_hint(head, [*HEADS, 'single_value'])}"
        )
    raise TypeError(f"{owner}: head must be a Head (e.g. heads.continuous()) or a head name, got {head!r}")


def act(head: Head, raw: jax.Array, key: jax.Array | None, *, owner: str) -> jax.Array:
    """Maps the raw outputs to the action; a stochastic head without a key is a ValueError, not a trace error."""
    if head.needs_key and key is None:
        raise ValueError(f"{owner}: head {head.name!r} samples its action and needs a PRNG key, got key=None")
    return head.act(raw, key)
