"""The policy protocol: a neural network as pure functions over its parameters.

    params = policy.init(key, obs_size, action_size)          # any pytree of float arrays
    carry = policy.initial_carry(params)                      # () for feed-forward policies
    action, carry = policy.apply(params, obs, carry, key)     # one observation [obs_size] -> one action

``apply`` handles a single observation; the rollout vmaps it over the population and the episodes. ``key`` is
used only by stochastic heads (softmax sampling); deterministic policies ignore it. Actions follow the task
protocol (:mod:`evojax_rl.tasks.base`): continuous heads return a float vector in [-1, 1], discrete heads an
int32 index.
"""

from __future__ import annotations

from typing import Any, Callable, NamedTuple

import jax


class Policy(NamedTuple):
    """A policy as pure functions.

    Attributes:
      name: e.g. ``"mlp"``.
      init: ``init(key, obs_size, action_size) -> params``.
      initial_carry: ``initial_carry(params) -> carry``, the recurrent state at the start of an episode
        (``()`` when the policy has none).
      apply: ``apply(params, obs, carry, key) -> (action, carry)``.
      recurrent: whether the carry is state that ``apply`` changes from step to step, so that an action depends
        on the episode so far. ``None`` (the default): whenever ``initial_carry`` is non-empty. A feed-forward
        policy whose carry is a per-episode constant (NEAT's phenotype, built once per episode) says False.
    """

    name: str
    init: Callable[[jax.Array, int, int], Any]
    initial_carry: Callable[[Any], Any]
    apply: Callable[[Any, jax.Array, Any, jax.Array], tuple[jax.Array, Any]]
    recurrent: bool | None = None

    def is_recurrent(self, params) -> bool:
        """:attr:`recurrent`, or, where it is None, whether ``initial_carry(params)`` has any leaves."""
        if self.recurrent is not None:
            return self.recurrent
        return bool(jax.tree_util.tree_leaves(self.initial_carry(params)))
