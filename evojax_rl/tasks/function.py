"""Benchmark functions as one-step tasks, so that they run through the same rollout and generation code.

The action is the point to evaluate (unbounded, not in [-1, 1]: pair it with
:func:`evojax_rl.policies.constant`, whose parameters are the point itself); the single step pays
``-f(action)`` (higher is better) and ends the episode.
"""

from __future__ import annotations

import jax.numpy as jnp

from evojax_rl import functions
from evojax_rl.tasks.base import Task, TaskState


def function_task(name_or_objective: str | functions.Objective, dimension: int = 10, *, shift=None,
                  rotation=None) -> Task:
    """A benchmark objective as a one-step :class:`Task`.

    Args:
      name_or_objective: a name from :data:`evojax_rl.functions.NAMES` or an ``Objective``.
      dimension: the point's dimension when a name is given. Default 10.
      shift, rotation: as :func:`evojax_rl.functions.make`.

    Returns:
      A continuous :class:`Task` with ``obs_size=1`` (a constant observation), ``action_size=dimension`` and
      ``episode_length=1``.
    """
    if isinstance(name_or_objective, functions.Objective):
        objective = name_or_objective
    else:
        objective = functions.make(name_or_objective, dimension, shift=shift, rotation=rotation)

    def reset(key):
        return TaskState(env=(), obs=jnp.zeros(1, jnp.float32), reward=jnp.zeros((), jnp.float32),
                         done=jnp.zeros((), bool))

    def step(state, action):
        reward = -objective.fn(action).astype(jnp.float32)
        return TaskState(env=(), obs=state.obs, reward=reward, done=jnp.ones((), bool))

    return Task(name=f"function:{objective.name}", reset=reset, step=step, obs_size=1,
                action_size=objective.dimension, discrete=False, episode_length=1)
