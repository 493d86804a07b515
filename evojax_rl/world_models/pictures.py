"""Pictures of World Models a person can look at: V's reconstructions, a dreamed episode, a real one.

- :func:`reconstruction_png`: frames (top row) above V's reconstructions of them (bottom row), the check the
  paper's figures make of V (Ha & Schmidhuber 2018, arXiv:1803.10122, section 3).
- :func:`dream_gif`: one episode of C inside the dream, every latent decoded by V into the frame M imagines
  (the paper's dream videos, sections 3 and 4).
- :func:`real_gif`: one episode of the agent in a JAX pixel task, each real frame beside V's reconstruction of
  it (what C's ``z`` retains of the frame); :func:`host_real_gif` the same for a Gymnasium game (CarRacing,
  DoomTakeCover, Skiing), stepped in this process.

Episodes are recorded with :func:`evojax_rl.render.episode_recorder` and written with
:func:`evojax_rl.render.write_video` (Pillow's GIF writer), frames scaled up ``scale`` times (nearest
neighbour) so that a 64x64 frame is visible.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from evojax_rl import checks
from evojax_rl.policies.base import Policy
from evojax_rl.tasks.base import Task
from evojax_rl.world_models.vae import FRAME_SHAPE, VAE, as_float_frames


def _uint8(frames) -> np.ndarray:
    return np.clip(np.rint(np.asarray(frames, np.float32) * 255.0), 0, 255).astype(np.uint8)


def _scaled(image: np.ndarray, scale: int) -> np.ndarray:
    return np.repeat(np.repeat(image, scale, axis=-3), scale, axis=-2)


def reconstruction_png(model: VAE, params, frames, path: str, *, scale: int = 2) -> None:
    """Writes ``path``: ``frames`` ``[N, 64, 64, 3]`` (uint8 or [0, 1] floats; N >= 1) in the top row, V's
    reconstructions from their means in the bottom row."""
    from PIL import Image

    scale = checks.positive_int(scale, "scale")
    frames = as_float_frames(frames)
    mean, _ = jax.jit(model.encode)(params, jnp.asarray(frames))
    reconstructions = np.asarray(jax.jit(model.decode)(params, mean))
    rows = [np.concatenate(list(row), axis=1) for row in (frames, reconstructions)]
    Image.fromarray(_scaled(_uint8(np.concatenate(rows, axis=0)), scale)).save(path)


def _record(task: Task, policy: Policy, params, key: jax.Array, candidates: int = 1):
    """The episode of median return among ``candidates`` episodes (keys ``fold_in(key, i)``; one: ``key``
    itself), as :func:`evojax_rl.render.record_episode` returns it."""
    from evojax_rl import normalize
    from evojax_rl.render import episode_recorder

    if task.host_rollout is not None:
        raise ValueError(f"task {task.name!r} runs on the host (Gymnasium): only JAX tasks are recorded here")
    record = episode_recorder(task, policy, normalize.init((task.obs_size,)), normalize_obs=False)
    keys = [key] if candidates == 1 else [jax.random.fold_in(key, i) for i in range(candidates)]
    totals = [float(record(params, k)[2]) for k in keys] if candidates > 1 else [0.0]
    chosen = keys[int(np.argsort(totals, kind="stable")[len(totals) // 2])]
    states, steps, total = record(params, chosen)
    return states, int(steps), float(total)


def dream_gif(model: VAE, vae_params, dream: Task, controller: Policy, params, path: str, *, key: jax.Array,
              scale: int = 4, fps: float = 25.0, candidates: int = 8) -> tuple[int, float]:
    """Writes ``path``: C's episode in ``dream`` (a :func:`~evojax_rl.world_models.dream.dream_task`), each
    dreamed latent decoded by V: of ``candidates`` dreamed episodes (default 8), the one of median return, so
    that one unlucky draw of M's done (a 4-step dream) does not stand for C. Returns ``(steps, dreamed
    return)``."""
    scale = checks.positive_int(scale, "scale")
    candidates = checks.positive_int(candidates, "candidates")
    states, steps, total = _record(dream, controller, params, key, candidates)
    frames = np.asarray(jax.jit(model.decode)(vae_params, states.env.z[:steps + 1]))
    from evojax_rl.render import write_video

    write_video(_scaled(_uint8(frames), scale), path, fps=fps)
    return steps, total


def real_gif(model: VAE, vae_params, task: Task, agent_policy: Policy, params, path: str, *, key: jax.Array,
             scale: int = 4, fps: float = 25.0) -> tuple[int, float]:
    """Writes ``path``: the agent's episode in a JAX pixel ``task``, each real frame (left) beside V's
    reconstruction of it (right). Returns ``(steps, return)``."""
    scale = checks.positive_int(scale, "scale")
    states, steps, total = _record(task, agent_policy, params, key)
    frames = np.asarray(states.obs[:steps + 1]).reshape(-1, *FRAME_SHAPE)
    _beside_reconstruction(model, vae_params, frames, path, scale, fps)
    return steps, total


def _beside_reconstruction(model: VAE, vae_params, frames: np.ndarray, path: str, scale: int, fps: float) -> None:
    mean, _ = jax.jit(model.encode)(vae_params, jnp.asarray(frames))
    seen = np.asarray(jax.jit(model.decode)(vae_params, mean))
    from evojax_rl.render import write_video

    write_video(_scaled(_uint8(np.concatenate([frames, seen], axis=2)), scale), path, fps=fps)


def host_real_gif(model: VAE, vae_params, env_id: str, make_kwargs: dict, agent_policy: Policy, params, path: str, *,
                  seed: int = 0, episode_length: int | None = None, scale: int = 4,
                  fps: float = 25.0) -> tuple[int, float]:
    """Writes ``path``: the agent's episode in the Gymnasium game ``env_id`` (its 64x64 frames, as
    :func:`~evojax_rl.world_models.frames.frame_task` observes them), each frame beside V's reconstruction.

    The episode runs in this process, one environment stepped with the jitted ``agent_policy`` (the same
    actions as the host task's workers give it: :func:`evojax_rl.tasks.gymnasium.env_action`), from
    ``reset(seed=seed)``, up to ``episode_length`` steps (default: the environment's time limit, else 1000).
    Returns ``(steps, return)``."""
    from evojax_rl.tasks.gymnasium import env_action, reset_env, spaces_of
    from evojax_rl.world_models.frames import FRAMES_ID, _frames_env

    scale = checks.positive_int(scale, "scale")
    env = _frames_env(env_id, **make_kwargs)
    try:
        space = spaces_of(FRAMES_ID, env.observation_space, env.action_space)
        limit = episode_length or getattr(env.spec, "max_episode_steps", None) or 1000
        apply = jax.jit(agent_policy.apply)
        carry = agent_policy.initial_carry(params)
        key = jax.random.PRNGKey(seed)
        obs, _ = reset_env(env, seed, None)
        frames, total, steps = [np.asarray(obs, np.float32)], 0.0, 0
        while steps < limit:
            key, act_key = jax.random.split(key)
            action, carry = apply(params, jnp.asarray(obs, jnp.float32), carry, act_key)
            obs, reward, terminated, truncated, _ = env.step(
                env_action(space, np.atleast_1d(np.asarray(action, np.float64))))
            frames.append(np.asarray(obs, np.float32))
            total, steps = total + float(reward), steps + 1
            if terminated or truncated:
                break
    finally:
        env.close()
    _beside_reconstruction(model, vae_params, np.stack(frames).reshape(-1, *FRAME_SHAPE), path, scale, fps)
    return steps, total


__all__ = ["reconstruction_png", "dream_gif", "real_gif", "host_real_gif"]
