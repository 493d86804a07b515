"""The dream: M as an environment, a pure-JAX :class:`~evojax_rl.tasks.base.Task`.

Ha & Schmidhuber (2018), "World Models", arXiv:1803.10122, sections 3 and 4 (the CarRacing dreams and
the VizDoom experiment): M predicts the next latent (and, for Doom, whether the agent dies), so sampling from it is
a simulator in which C can be trained without the real environment. Here that simulator is a Task like any
other, so ``evolve(dream_task(...), controller(...), cma_es(...))`` compiles a whole generation of dreamed
episodes, vmapped over the population, like every other task.

- ``reset(key)``: a start latent drawn uniformly from ``initial_latents`` (the V encodings of real first
  frames, held as an array), M's LSTM state at zero; the observation is ``[z_0, h_0]`` (``[z_0, h_0, c_0]``
  with ``use_cell``, M's cell state too: the authors' Doom controller).
- ``step(state, action)``: M reads ``[z_t, a_t]`` and its new state ``h_{t+1}``; ``z_{t+1}`` is drawn from its
  mixture at the dream's ``temperature`` (section 4: logits / tau, sigma * sqrt(tau)); if M predicts done,
  done is drawn with its probability. The observation is ``[z_{t+1}, h_{t+1}]`` (``c_{t+1}`` appended with
  ``use_cell``).
- Reward: by default +1 per step survived (the paper's DoomTakeCover dream, whose score is the time alive;
  the terminating step counts, as Gymnasium's CartPole); ``reward_fn(z, action, z_next, done)`` replaces it.

The state carries its own PRNG key (split at every step), since the Task protocol's ``step`` takes none: a
dreamed episode is a function of its reset key and the actions alone. After done the state freezes (reward 0),
as the classic tasks do.
"""

from __future__ import annotations

from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from evojax_rl import checks
from evojax_rl.tasks.base import Task, TaskState
from evojax_rl.world_models.controller import observation, observation_size
from evojax_rl.world_models.mdnrnn import MDNRNN


class DreamState(NamedTuple):
    z: jax.Array       # [latent_size] the current latent
    carry: Any         # M's LSTM state (c, h), each [hidden_size]
    key: jax.Array     # the episode's PRNG key, split at every step


def survival_reward(z, action, z_next, done) -> jax.Array:
    """+1 for every step taken (DoomTakeCover's score: time survived)."""
    del z, action, z_next, done
    return jnp.ones((), jnp.float32)


def dream_task(
    model: MDNRNN,
    params: Any,
    initial_latents,
    *,
    temperature: float = 1.0,
    episode_length: int = 1000,
    reward_fn: Callable | None = None,
    name: str = "dream",
    use_cell: bool = False,
) -> Task:
    """M as a Task (see the module docstring).

    Args:
      model: the :func:`~evojax_rl.world_models.mdnrnn.mdnrnn` (its ``action_size`` and ``discrete`` are the
        task's).
      params: M's trained parameters.
      initial_latents: ``[N, latent_size]`` start latents (e.g. V's means of the first frame of each collected
        episode), N >= 1.
      temperature: tau, finite > 0. Default 1.0. (The paper's Doom table: 0.10, 0.50, 1.00, 1.15, 1.30.)
      episode_length: the rollout's default time limit, int >= 1. Default 1000 (CarRacing's; DoomTakeCover's is
        2100).
      reward_fn: ``reward_fn(z, action, z_next, done) -> float32 scalar``, pure JAX. Default
        :func:`survival_reward`.
      name: the task's name. Default ``"dream"``.
      use_cell: hand C ``[z, h, c]`` (M's LSTM cell state too; the authors' Doom controller) instead of
        ``[z, h]``. Default False.

    Returns:
      A :class:`~evojax_rl.tasks.base.Task` with ``obs_size = latent_size + hidden_size`` (``+ hidden_size``
      with ``use_cell``).
    """
    if not isinstance(model, MDNRNN):
        raise TypeError(f"model must be a world_models.mdnrnn(...), got {model!r}")
    temperature = checks.number(temperature, "temperature", low=0.0, include_low=False,
                                what=" (the dream's sampling temperature tau)")
    episode_length = checks.positive_int(episode_length, "episode_length")
    initial_latents = np.asarray(initial_latents, np.float32)
    if initial_latents.ndim != 2 or initial_latents.shape[1] != model.latent_size or initial_latents.shape[0] < 1:
        raise ValueError(f"initial_latents must have shape [N >= 1, latent_size={model.latent_size}], "
                         f"got {initial_latents.shape}")
    if not np.all(np.isfinite(initial_latents)):
        raise ValueError("initial_latents must be finite")
    reward_fn = survival_reward if reward_fn is None else reward_fn
    if not callable(reward_fn):
        raise TypeError(f"reward_fn must be callable as reward_fn(z, action, z_next, done), got {reward_fn!r}")
    starts = jnp.asarray(initial_latents)
    count = starts.shape[0]

    use_cell = checks.boolean(use_cell, "use_cell")

    def observe(z, carry):
        return observation(z, carry, use_cell=use_cell)

    def reset(key: jax.Array) -> TaskState:
        pick_key, episode_key = jax.random.split(key)
        z = starts[jax.random.randint(pick_key, (), 0, count)]
        carry = model.initial_carry()
        return TaskState(env=DreamState(z, carry, episode_key), obs=observe(z, carry),
                         reward=jnp.zeros((), jnp.float32), done=jnp.zeros((), bool))

    def step(state: TaskState, action: jax.Array) -> TaskState:
        dream = state.env
        step_key, next_key = jax.random.split(dream.key)
        carry, z_next, died = model.sample_next(params, dream.carry, dream.z, action, step_key, temperature)
        reward = jnp.asarray(reward_fn(dream.z, action, z_next, died), jnp.float32)
        was_done = state.done
        keep = lambda old, new: jnp.where(was_done, old, new)  # noqa: E731 -- frozen after done
        env = DreamState(keep(dream.z, z_next), jax.tree_util.tree_map(keep, dream.carry, carry), next_key)
        return TaskState(env=env, obs=observe(env.z, env.carry), reward=jnp.where(was_done, 0.0, reward),
                         done=jnp.logical_or(was_done, died))

    obs_size = observation_size(model.latent_size, model.hidden_size, use_cell=use_cell)
    return Task(name, reset, step, obs_size=obs_size, action_size=model.action_size,
                discrete=model.discrete, episode_length=episode_length)


__all__ = ["dream_task", "DreamState", "survival_reward"]
