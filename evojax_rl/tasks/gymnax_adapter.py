"""gymnax environments as :class:`Task`s (gymnax is an optional extra: ``pip install 'evojax_rl[gymnax]'``).

On the command line: ``--task gymnax:<id>``, e.g. ``gymnax:CartPole-v1`` (:func:`evojax_rl.tasks.make`).

gymnax's ``step`` auto-resets; the adapter calls the underlying ``step_env`` instead, so the rollout sees the
terminal transition and masks what follows. gymnax transitions take a key: the adapter carries one in the
task state and splits it each step, keeping ``step(state, action)`` deterministic given the reset key.
Continuous actions arrive in [-1, 1] (the task protocol) and are mapped affinely onto the environment's box.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from evojax_rl.suggest import closest_hint
from evojax_rl.tasks.base import Task, TaskState


class GymnaxEnvState(NamedTuple):
    inner: Any          # gymnax's own EnvState
    key: jax.Array      # for the next stochastic transition


def gymnax(name_or_env: Any, env_params: Any = None, *, episode_length: int | None = None) -> Task:
    """Wraps a gymnax environment by registry name (``"CartPole-v1"``) or as ``(env, params)``.

    Args:
      name_or_env: a name for ``gymnax.make`` or a gymnax ``Environment`` instance.
      env_params: the environment's params (default: the environment's ``default_params``).
      episode_length: time limit (default: ``env_params.max_steps_in_episode``).

    Returns:
      A :class:`Task`; discrete when the action space is ``Discrete``.
    """
    try:
        import gymnax as gymnax_lib
        from gymnax.environments import spaces
    except ImportError as error:  # pragma: no cover - depends on the environment
        raise ImportError("evojax_rl.tasks.gymnax needs gymnax, an optional extra: pip install "
                          "'evojax_rl[gymnax]'") from error

    if isinstance(name_or_env, str):
        try:
            env, default_params = gymnax_lib.make(name_or_env)
        except (ValueError, KeyError):
            known = list(getattr(gymnax_lib, "registered_envs", []))
            raise ValueError(f"unknown gymnax environment {name_or_env!r}: choose from {', '.join(known)}"
                             f"{closest_hint(name_or_env, known)}") from None
        name = name_or_env
    else:
        env, default_params = name_or_env, name_or_env.default_params
        name = type(env).__name__
    params = default_params if env_params is None else env_params
    if episode_length is None:
        episode_length = int(params.max_steps_in_episode)
    if isinstance(episode_length, bool) or not isinstance(episode_length, int) or episode_length < 1:
        raise ValueError(f"episode_length must be a positive int, got {episode_length!r}")

    action_space = env.action_space(params)
    discrete = isinstance(action_space, spaces.Discrete)
    obs_shape = env.observation_space(params).shape
    obs_size = int(jnp.prod(jnp.asarray(obs_shape))) if obs_shape else 1
    if discrete:
        action_size = int(action_space.n)
    else:
        action_size = int(jnp.prod(jnp.asarray(action_space.shape))) if action_space.shape else 1
        low = jnp.broadcast_to(jnp.asarray(action_space.low, jnp.float32), (action_size,))
        high = jnp.broadcast_to(jnp.asarray(action_space.high, jnp.float32), (action_size,))

    def to_env_action(action):
        if discrete:
            return action
        scaled = low + (jnp.clip(action, -1.0, 1.0) + 1.0) * 0.5 * (high - low)
        return scaled.reshape(action_space.shape)

    def reset(key):
        reset_key, step_key = jax.random.split(key)
        obs, inner = env.reset_env(reset_key, params)
        return TaskState(env=GymnaxEnvState(inner, step_key), obs=jnp.ravel(obs).astype(jnp.float32),
                         reward=jnp.zeros((), jnp.float32), done=jnp.zeros((), bool))

    def step(state, action):
        key, next_key = jax.random.split(state.env.key)
        obs, inner, reward, done, _ = env.step_env(key, state.env.inner, to_env_action(action), params)
        return TaskState(env=GymnaxEnvState(inner, next_key), obs=jnp.ravel(obs).astype(jnp.float32),
                         reward=jnp.asarray(reward, jnp.float32), done=jnp.asarray(done, bool))

    return Task(name=f"gymnax:{name}", reset=reset, step=step, obs_size=obs_size, action_size=action_size,
                discrete=discrete, episode_length=episode_length)
