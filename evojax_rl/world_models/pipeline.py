"""The World Models pipeline, stage by stage, in a run directory: collect -> V -> M -> C -> evaluation.

Ha & Schmidhuber (2018), "World Models", arXiv:1803.10122, the procedures of sections 3
(CarRacing) and 4 (DoomTakeCover):

1. ``collect``: rollouts of a random policy (or any policy) in the real environment, written to disk as npz
   shards (:func:`collect`): the data V and M learn from.
2. ``train-vae``: V learns to encode every collected frame (:func:`~evojax_rl.world_models.vae.train_vae`).
3. ``train-mdnrnn``: every frame is encoded (``latents.npz``: V's mean and log-variance per frame,
   :func:`encode_episodes`) and M learns ``P(z_{t+1} | a_t, z_t, h_t)`` on those sequences
   (:func:`~evojax_rl.world_models.mdnrnn.train_mdnrnn`).
4. ``evolve``: C evolved by a solver of the library (CMA-ES, as the paper) with :func:`evojax_rl.evolve`, either
   inside the dream (``train_in = "dream"``, Doom's recipe: :func:`~evojax_rl.world_models.dream.dream_task`)
   or in the real environment through V and M (``"real"``, CarRacing's:
   :func:`~evojax_rl.world_models.agent.agent`).
5. ``eval``: C's centre scored on fresh real episodes through V and M (the paper's 100 trials).
6. ``dream``: pictures to watch (:mod:`~evojax_rl.world_models.pictures`): C's episode inside the dream
   decoded by V (``dream.gif``) and a real episode beside V's reconstruction (``real.gif``).
7. ``iterate`` (with ``iterations`` > 1): the paper's iterative training, collect with C, retrain M, evolve C
   again, evaluate, in ``iteration_<k>/`` (:mod:`~evojax_rl.world_models.iterate`); ``iterations.json``.

Each stage writes its outputs into the run directory and is skipped when they exist, so an interrupted
pipeline resumes at the stage it was in: collect shard by shard, V and M after their last finished epoch
(``vae.msgpack.partial``, ``mdnrnn.msgpack.partial``), the evolve stage after its last chunk
(``controller.msgpack.partial``), each ending with the bytes of an uninterrupted run. Files (all written atomically):
``config.json``, ``rollouts/shard-NNNNN.npz``, ``vae.msgpack`` + ``vae.json`` (loss history) +
``vae_reconstructions.png``, ``latents.npz``, ``mdnrnn.msgpack`` + ``mdnrnn.json``, ``controller.msgpack`` +
``evolve.json`` (per-generation returns; in the dream, the virtual score), ``eval.json`` (the real returns),
``dream.gif`` (+ ``real.gif``).

Shards: ``frames`` ``[F, 64, 64, 3]`` uint8, ``actions`` ``[S]`` int32 or ``[S, A]`` float32, ``dones``
``[S]`` bool and ``lengths`` ``[E]`` int32 (steps of each episode; an episode of ``L`` steps has ``L + 1``
frames: the one before every action and the one after the last). Shard ``i`` holds episodes
``i * episodes_per_shard ...`` drawn with keys folded from the seed and ``i``, so a resumed collection
writes exactly the shards an uninterrupted one would. A shard that cannot be read or whose arrays disagree
(a truncated write from another tool, a disk error) is refused with a :class:`ShardError` naming the file.
"""

from __future__ import annotations

import dataclasses
import io
import json
import os
import time
import zipfile
from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from evojax_rl import checks
from evojax_rl.checkpoint import write_atomically
from evojax_rl.policies.base import Policy
from evojax_rl.tasks.base import Task
from evojax_rl.world_models.controller import HEADS, controller, observation_size
from evojax_rl.world_models.agent import agent
from evojax_rl.world_models.dream import dream_task
from evojax_rl.world_models.mdnrnn import MDNRNN, Sequences, mdnrnn, train_mdnrnn
from evojax_rl.world_models.vae import FRAME_SHAPE, VAE, encode_frames, train_vae, vae

STAGES = ("collect", "train-vae", "train-mdnrnn", "evolve", "eval", "dream", "iterate")
PIXEL_TASKS = ("pixel_cartpole",)
TRAIN_IN = ("dream", "real")
SHARD_KEYS = ("frames", "actions", "dones", "lengths")


class ShardError(ValueError):
    """A rollout shard that cannot be used (truncated, corrupt, or of another layout); the message names it."""


class Episodes(NamedTuple):
    """Episodes of frames and actions, concatenated (the layout of a shard; see the module docstring)."""

    frames: np.ndarray    # [sum(lengths + 1), 64, 64, 3] uint8
    actions: np.ndarray   # [sum(lengths)] int32, or [sum(lengths), A] float32
    dones: np.ndarray     # [sum(lengths)] bool
    lengths: np.ndarray   # [E] int32


# ---------------------------------------------------------------------------------------------------------
# Shards
# ---------------------------------------------------------------------------------------------------------


def shard_path(directory: str, index: int) -> str:
    return os.path.join(directory, f"shard-{index:05d}.npz")


def write_shard(path: str, episodes: Episodes) -> None:
    """Writes ``episodes`` to ``path`` atomically (a temporary file renamed over it: never a torn shard)."""
    buffer = io.BytesIO()
    np.savez(buffer, **episodes._asdict())
    write_atomically(path, buffer.getvalue())


def read_shard(path: str, *, episodes: int | None = None) -> Episodes:
    """The shard at ``path``, its arrays checked against each other (and, given, its episode count).

    Raises ShardError naming ``path`` when it cannot be read or its arrays disagree."""
    def refuse(reason: str):
        return ShardError(f"rollout shard {path} is {reason}; delete it and run collect again to rewrite it")

    try:
        with np.load(path, allow_pickle=False) as data:
            missing = [key for key in SHARD_KEYS if key not in data.files]
            if missing:
                raise refuse(f"missing arrays {missing}")
            shard = Episodes(*(np.asarray(data[key]) for key in SHARD_KEYS))
    except ShardError:
        raise
    except (OSError, ValueError, EOFError, zipfile.BadZipFile, KeyError) as error:
        raise refuse(f"truncated or corrupt ({type(error).__name__}: {error})") from None
    steps = int(np.sum(shard.lengths))
    if (shard.frames.dtype != np.uint8 or shard.frames.ndim != 4 or shard.frames.shape[1:] != FRAME_SHAPE
            or shard.frames.shape[0] != steps + shard.lengths.shape[0] or shard.actions.shape[0] != steps
            or shard.dones.shape != (steps,) or np.any(shard.lengths < 1)):
        raise refuse(f"inconsistent: frames {shard.frames.shape} {shard.frames.dtype}, actions "
                     f"{shard.actions.shape}, dones {shard.dones.shape} for episode lengths summing to {steps}")
    if episodes is not None and shard.lengths.shape[0] != episodes:
        raise refuse(f"of {shard.lengths.shape[0]} episodes where {episodes} were asked for")
    return shard


def shard_files(directory: str) -> list[str]:
    """The shard files of ``directory`` in order (temporary files of an interrupted write are not shards)."""
    if not os.path.isdir(directory):
        return []
    return sorted(os.path.join(directory, name) for name in os.listdir(directory)
                  if name.startswith("shard-") and name.endswith(".npz"))


# ---------------------------------------------------------------------------------------------------------
# Collect
# ---------------------------------------------------------------------------------------------------------


def random_policy(discrete: bool) -> Policy:
    """Uniformly random actions (the paper's data-collection policy): an index in ``[0, action_size)`` for a
    discrete task, a vector uniform in ``[-1, 1]`` for a continuous one. Its parameters are a zero vector of
    ``action_size`` entries, only there to carry the size into ``apply``."""
    discrete = checks.boolean(discrete, "discrete")

    def init(key, obs_size, action_size):
        del key, obs_size
        return {"size": jnp.zeros((checks.positive_int(action_size, "action_size"),), jnp.float32)}

    def apply(params, obs, carry, key):
        del obs
        size = params["size"].shape[0]
        if discrete:
            return jax.random.randint(key, (), 0, size, jnp.int32), carry
        return jax.random.uniform(key, (size,), jnp.float32, -1.0, 1.0), carry

    return Policy("random", init, lambda params: (), apply, recurrent=False)


def _to_uint8(obs: jax.Array) -> jax.Array:
    return jnp.round(jnp.clip(obs, 0.0, 1.0) * 255.0).astype(jnp.uint8).reshape(FRAME_SHAPE)


def _jax_episodes(task: Task, policy: Policy, params, episode_length: int) -> Callable:
    """``run(keys [E]) -> Episodes`` for a JAX task, one compiled scan over ``episode_length`` steps (the
    frames are the data, so unlike the library's rollouts this one returns them)."""
    def one_episode(key):
        reset_key, policy_key = jax.random.split(key)
        state = task.reset(reset_key)

        def body(carry, time):
            state, policy_carry, alive, final = carry
            action, policy_carry = policy.apply(params, state.obs, policy_carry, jax.random.fold_in(policy_key, time))
            following = task.step(state, action)
            final = jnp.where(alive, _to_uint8(following.obs), final)
            return (following, policy_carry, alive & ~following.done, final), (_to_uint8(state.obs), action,
                                                                               following.done, alive)

        start = (state, policy.initial_carry(params), jnp.ones((), bool), _to_uint8(state.obs))
        (_, _, _, final), (frames, actions, dones, alive) = jax.lax.scan(body, start, jnp.arange(episode_length))
        return frames, actions, dones, alive, final

    run = jax.jit(jax.vmap(one_episode))

    def episodes(keys) -> Episodes:
        frames, actions, dones, alive, final = map(np.asarray, run(keys))
        lengths = alive.sum(axis=1).astype(np.int32)
        return Episodes(
            frames=np.concatenate([np.concatenate([frames[i, :n], final[i:i + 1]]) for i, n in enumerate(lengths)]),
            actions=np.concatenate([actions[i, :n] for i, n in enumerate(lengths)]),
            dones=np.concatenate([dones[i, :n] for i, n in enumerate(lengths)]).astype(bool),
            lengths=lengths)

    return episodes


def _host_episodes(task: Task, policy: Policy, params, episode_length: int) -> Callable:
    """``run(keys [E]) -> Episodes`` for a Gymnasium frame task, on the task's own worker processes: the host
    rollout's vector environment (:class:`evojax_rl.tasks.gymnasium.HostRollout`: its ``num_envs`` slots over its
    ``workers``, the same environment construction, seeding and action mapping as its rollouts), with every
    frame kept. A slot whose episode ends starts the next one with a reset of its own; the policy steps all
    slots in one jitted, vmapped call, its carry restarted with each episode."""
    from evojax_rl.tasks.gymnasium import IDLE, LAST, RESET, STEP, TERMINATED, TRUNCATED

    host = task.host_rollout
    width, slots, action_width = host.space.obs_size, host.num_envs, host.space.action_width
    act = jax.jit(jax.vmap(policy.apply, in_axes=(None, 0, 0, 0)))
    restart = jax.jit(lambda fresh, carries: jax.tree_util.tree_map(
        lambda start, old: jnp.where(fresh.reshape(fresh.shape + (1,) * (old.ndim - 1)), start, old),
        jax.vmap(lambda _: policy.initial_carry(params))(fresh), carries))
    seeds_of = jax.jit(jax.vmap(lambda key: jax.random.bits(key, (), jnp.uint32)))
    step_keys = jax.jit(jax.vmap(lambda key, time: jax.random.fold_in(jax.random.fold_in(key, 1), time)))

    def episodes(keys) -> Episodes:
        count = int(keys.shape[0])
        seeds = np.asarray(seeds_of(keys)).astype(np.int64)
        envs = host._vector_env(episode_length)
        frames = [[] for _ in range(count)]
        actions = [[] for _ in range(count)]
        dones = [[] for _ in range(count)]
        running = np.full(slots, -1)          # the episode each slot runs, -1: idle
        time = np.zeros(slots, np.int32)
        queue = iter(range(count))
        commands = np.zeros((slots, action_width + 2))

        def start(free) -> np.ndarray:
            """Resets the ``free`` slots with the next episodes (the other slots idle), returns the rows."""
            commands[:] = 0.0
            commands[:, -2] = IDLE
            for slot in free:
                running[slot], time[slot] = next(queue, -1), 0
                if running[slot] >= 0:
                    commands[slot, -2:] = RESET, seeds[running[slot]]
            rows = host._step(envs, commands)
            for slot in free:
                if running[slot] >= 0:
                    frames[running[slot]].append(_to_uint8_host(rows[slot, :width]))
            return rows

        rows = start(range(slots))
        carries = restart(jnp.ones(slots, bool), jax.vmap(lambda _: policy.initial_carry(params))(jnp.zeros(slots)))
        while np.any(running >= 0):
            active = running >= 0
            action, carries = act(params, jnp.asarray(rows[:, :width], jnp.float32), carries,
                                  step_keys(keys[np.maximum(running, 0)], jnp.asarray(time)))
            action = np.asarray(action).reshape(slots, -1)
            last = time + 1 >= episode_length
            commands[:] = 0.0
            commands[:, :action_width] = action
            commands[:, -2] = np.where(active, np.where(last, LAST, STEP), IDLE)
            commands[:, -1] = -1                  # no automatic reset: start() resets with the next seed
            rows = host._step(envs, commands)
            ended = []
            for slot in np.flatnonzero(active):
                episode = running[slot]
                terminated = bool(rows[slot, width + TERMINATED])
                actions[episode].append(action[slot] if not task.discrete else action[slot, 0])
                dones[episode].append(terminated)
                frames[episode].append(_to_uint8_host(rows[slot, :width]))
                time[slot] += 1
                if terminated or rows[slot, width + TRUNCATED] or last[slot]:
                    ended.append(slot)
            if ended:
                rows = start(ended)
                fresh = np.zeros(slots, bool)
                fresh[ended] = True
                carries = restart(jnp.asarray(fresh), carries)
        dtype = np.int32 if task.discrete else np.float32
        return Episodes(np.stack([frame for episode in frames for frame in episode]),
                        np.asarray([a for episode in actions for a in episode], dtype),
                        np.asarray([d for episode in dones for d in episode], bool),
                        np.asarray([len(episode) for episode in actions], np.int32))

    return episodes


def _to_uint8_host(obs) -> np.ndarray:
    return np.clip(np.rint(np.asarray(obs, np.float32) * 255.0), 0, 255).astype(np.uint8).reshape(FRAME_SHAPE)


class CollectReport(NamedTuple):
    written: list[str]    # shards written by this call
    kept: list[str]       # complete shards found and kept


def collect(task: Task, directory: str, *, episodes: int, episodes_per_shard: int, seed: int = 0,
            policy: Policy | None = None, params: Any = None, episode_length: int | None = None,
            log: Callable[[str], None] | None = None) -> CollectReport:
    """Rollouts of ``policy`` in ``task`` (a pixel task: observations are flattened 64x64 RGB frames in [0, 1]),
    written to ``directory`` as shards (see the module docstring).

    Args:
      task: a JAX pixel task (:func:`~evojax_rl.world_models.pixel_cartpole.pixel_cartpole`) or a Gymnasium
        frame task (:func:`~evojax_rl.world_models.frames.frame_task`).
      directory: where the shards go (made if missing).
      episodes: total episodes, int >= 1.
      episodes_per_shard: episodes per file, int >= 1 (the last shard may hold fewer).
      seed: the collection's seed; shard ``i`` uses ``fold_in(PRNGKey(seed), i)``.
      policy: the policy acting. Default :func:`random_policy` of the task's kind.
      params: its parameters. Default: from its ``init``.
      episode_length: steps per episode at most (default the task's).
      log: called with a line per shard.

    Existing complete shards are kept and not collected again; an unreadable or inconsistent one raises
    :class:`ShardError` naming it.
    """
    episodes = checks.positive_int(episodes, "episodes")
    episodes_per_shard = checks.positive_int(episodes_per_shard, "episodes_per_shard")
    episode_length = task.episode_length if episode_length is None else checks.positive_int(
        episode_length, "episode_length")
    if task.obs_size != int(np.prod(FRAME_SHAPE)):
        raise ValueError(f"collect needs a pixel task (observations of 64 x 64 x 3 = {int(np.prod(FRAME_SHAPE))} "
                         f"entries), task {task.name!r} has obs_size {task.obs_size}")
    if policy is None:
        policy = random_policy(task.discrete)
    if params is None:
        params = policy.init(jax.random.PRNGKey(seed), task.obs_size, task.action_size)
    os.makedirs(directory, exist_ok=True)
    run = (_host_episodes if task.host_rollout is not None else _jax_episodes)(task, policy, params, episode_length)
    written, kept = [], []
    shards = -(-episodes // episodes_per_shard)
    for index in range(shards):
        path = shard_path(directory, index)
        count = min(episodes_per_shard, episodes - index * episodes_per_shard)
        if os.path.exists(path):
            read_shard(path, episodes=count)
            kept.append(path)
            continue
        keys = jax.random.split(jax.random.fold_in(jax.random.PRNGKey(seed), index), count)
        shard = run(keys)
        write_shard(path, shard)
        written.append(path)
        if log is not None:
            log(f"collect: {path}: {count} episodes, {int(shard.lengths.sum())} steps "
                f"(mean length {float(shard.lengths.mean()):.1f})")
    return CollectReport(written, kept)


def load_episodes(directory: str) -> Episodes:
    """Every shard of ``directory`` concatenated, in order (ShardError for a bad one)."""
    paths = shard_files(directory)
    if not paths:
        raise FileNotFoundError(f"no rollout shards in {directory}: run the collect stage first")
    parts = [read_shard(path) for path in paths]
    return Episodes(*(np.concatenate([getattr(part, field) for part in parts]) for field in Episodes._fields))


# ---------------------------------------------------------------------------------------------------------
# Encoding
# ---------------------------------------------------------------------------------------------------------


def encode_episodes(model: VAE, params, episodes: Episodes, *, batch_size: int = 256) -> Sequences:
    """Every frame encoded by V, the episodes padded to the longest (:class:`~evojax_rl.world_models.mdnrnn.
    Sequences`; padded steps are masked, padded frames repeat the episode's last latent)."""
    mean, log_var = encode_frames(model, params, episodes.frames, batch_size=batch_size)
    lengths = episodes.lengths.astype(np.int64)
    count, steps = lengths.shape[0], int(lengths.max())
    frame_starts = np.concatenate([[0], np.cumsum(lengths + 1)])
    step_starts = np.concatenate([[0], np.cumsum(lengths)])
    latent = mean.shape[1]
    out_mean = np.zeros((count, steps + 1, latent), np.float32)
    out_log_var = np.zeros((count, steps + 1, latent), np.float32)
    action_shape = episodes.actions.shape[1:]
    actions = np.zeros((count, steps, *action_shape), episodes.actions.dtype)
    dones = np.zeros((count, steps), bool)
    mask = np.zeros((count, steps), bool)
    for i, length in enumerate(lengths):
        frames = slice(frame_starts[i], frame_starts[i + 1])
        out_mean[i, :length + 1], out_log_var[i, :length + 1] = mean[frames], log_var[frames]
        out_mean[i, length + 1:], out_log_var[i, length + 1:] = mean[frames][-1], log_var[frames][-1]
        actions[i, :length] = episodes.actions[step_starts[i]:step_starts[i + 1]]
        dones[i, :length] = episodes.dones[step_starts[i]:step_starts[i + 1]]
        mask[i, :length] = True
    return Sequences(out_mean, out_log_var, actions, dones, mask)


def save_sequences(path: str, sequences: Sequences) -> None:
    buffer = io.BytesIO()
    np.savez(buffer, **sequences._asdict())
    write_atomically(path, buffer.getvalue())


def load_sequences(path: str) -> Sequences:
    with np.load(path, allow_pickle=False) as data:
        return Sequences(*(np.asarray(data[field]) for field in Sequences._fields))


# ---------------------------------------------------------------------------------------------------------
# The run's configuration
# ---------------------------------------------------------------------------------------------------------


def _env_name(value, name):
    if not isinstance(value, str) or not value:
        raise ValueError(f"{name} must be {' or '.join(repr(task) for task in PIXEL_TASKS)} or a Gymnasium id such "
                         f"as 'CarRacing-v3', got {value!r}")
    return value


def _dict(value, name):
    if not isinstance(value, dict):
        raise ValueError(f"{name} must be a table of keyword arguments, got {value!r}")
    return dict(value)


def _optional_int_list(value, name):
    if value is None:
        return None
    if (not isinstance(value, (list, tuple)) or not value
            or not all(isinstance(v, int) and not isinstance(v, bool) for v in value)):
        raise ValueError(f"{name} must be a list of action numbers, e.g. [2, 0, 1], got {value!r}")
    return [int(v) for v in value]


def _solver_name(value, name):
    from evojax_rl import solvers
    return checks.choice(value, name, solvers.NAMES)


_int = lambda minimum: (lambda v, n: checks.integer(v, n, minimum=minimum))  # noqa: E731
_optional_int = (lambda v, n: checks.integer(v, n, minimum=1, optional=True, absent="the environment's"))  # noqa: E731
_positive = (lambda v, n: checks.number(v, n, low=0.0, include_low=False))  # noqa: E731


@dataclasses.dataclass(frozen=True)
class WorldModelsConfig:
    """A pipeline run's settings (keys of its TOML file; the paper's CarRacing values where it names them)."""

    env: str = checks.setting("pixel_cartpole", "the real environment: pixel_cartpole or a Gymnasium id "
                              "(CarRacing-v3, VizdoomTakeCover-v1, ALE/Skiing-v5)", _env_name)
    env_options: dict = checks.setting({}, "keyword arguments of gymnasium.make for a Gymnasium env", _dict)
    episode_length: int | None = checks.setting(None, "real episodes' time limit", _optional_int)
    workers: int | None = checks.setting(
        None, "worker processes of a Gymnasium env's rollouts (default: the usable cores)",
        lambda v, n: checks.integer(v, n, minimum=1, optional=True, absent="the usable cores"))
    seed: int = checks.setting(0, "the run's seed (every stage's keys fold from it)", _int(0))
    collect_episodes: int = checks.setting(10000, "random-policy episodes collected (the paper: 10,000)", _int(1))
    episodes_per_shard: int = checks.setting(100, "episodes per rollout shard", _int(1))
    latent_size: int = checks.setting(32, "size of z (the paper: 32 CarRacing, 64 Doom)", _int(1))
    vae_width: float = checks.setting(1.0, "V's channel multiplier (1: the paper's network)", _positive)
    vae_epochs: int = checks.setting(10, "V's training epochs", _int(1))
    vae_batch_size: int = checks.setting(100, "V's frames per Adam step", _int(1))
    vae_learning_rate: float = checks.setting(1e-4, "V's Adam learning rate", _positive)
    kl_tolerance: float = checks.setting(0.5, "V's free nats per latent dimension",
                                         lambda v, n: checks.number(v, n, low=0.0))
    hidden_size: int = checks.setting(256, "M's LSTM units (the paper: 256 CarRacing, 512 Doom)", _int(1))
    num_mixtures: int = checks.setting(5, "M's Gaussians per latent dimension", _int(1))
    predict_done: bool = checks.setting(False, "M predicts done (the paper's Doom model)", checks.boolean)
    mdnrnn_epochs: int = checks.setting(20, "M's training epochs", _int(1))
    mdnrnn_batch_size: int = checks.setting(100, "M's episodes per Adam step", _int(1))
    mdnrnn_learning_rate: float = checks.setting(1e-3, "M's Adam learning rate", _positive)
    head: str = checks.setting("continuous", "C's head: continuous, softmax, argmax or svo",
                               lambda v, n: checks.choice(v, n, HEADS))
    use_hidden: bool = checks.setting(True, "C reads [z, h] (false: only z, the paper's V-only row)", checks.boolean)
    use_cell: bool = checks.setting(False, "C also reads M's LSTM cell state, [z, h, c] (the authors' Doom "
                                    "controller)", checks.boolean)
    svo_order: list | None = checks.setting(None, "the svo head's action per interval, lowest first (ViZDoom's "
                                            "take_cover: [2, 0, 1], left / none / right as the authors' Doom "
                                            "controller); default: interval i is action i", _optional_int_list)
    controller_bias: bool = checks.setting(True, "C adds a bias (the authors' Doom controller has none: 1,088 "
                                           "parameters with use_cell)", checks.boolean)
    train_in: str = checks.setting("real", "where C is evolved: real (CarRacing's recipe) or dream (Doom's)",
                                   lambda v, n: checks.choice(v, n, TRAIN_IN))
    temperature: float = checks.setting(1.0, "the dream's temperature tau", _positive)
    dream_episode_length: int | None = checks.setting(None, "dreamed episodes' time limit (default: the real "
                                                      "episodes')", _optional_int)
    solver: str = checks.setting("cma_es", "the solver evolving C", _solver_name)
    pop_size: int = checks.setting(64, "candidates per generation (the paper: 64)", _int(2))
    sigma: float = checks.setting(0.1, "the solver's initial step size", _positive)
    generations: int = checks.setting(100, "generations of C", _int(1))
    episodes_per_candidate: int = checks.setting(16, "episodes averaged per candidate (the paper: 16)", _int(1))
    eval_episodes: int = checks.setting(100, "fresh real episodes scoring C's centre (the paper: 100)", _int(1))
    iterations: int = checks.setting(1, "rounds of the paper's iterative training: after the first pass, collect "
                                     "with C, retrain M on every episode so far, evolve C again, evaluate "
                                     "(evojax_rl.world_models.iterate); 1: the single pass", _int(1))

    def __post_init__(self):
        checks.check_fields(self)
        if self.use_cell and not self.use_hidden:
            raise ValueError("use_cell = true reads [z, h, c] and needs use_hidden = true (got use_hidden = false)")

    @classmethod
    def from_dict(cls, values: dict) -> "WorldModelsConfig":
        """A config from a dict of keys (unknown keys: a ValueError listing the keys, suggesting the closest)."""
        from evojax_rl.suggest import closest_hint

        known = [field.name for field in dataclasses.fields(cls)]
        for key in values:
            if key not in known:
                raise ValueError(f"unknown world models config key {key!r}{closest_hint(key, known)}; the keys are "
                                 f"{', '.join(known)}")
        return cls(**values)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


# ---------------------------------------------------------------------------------------------------------
# Stages
# ---------------------------------------------------------------------------------------------------------


class Models(NamedTuple):
    vae: VAE
    mdnrnn: MDNRNN


def real_task(config: WorldModelsConfig) -> Task:
    """The real environment of ``config`` as a pixel task (observations: flattened 64x64 frames)."""
    if config.env == "pixel_cartpole":
        from evojax_rl.world_models.pixel_cartpole import pixel_cartpole
        return pixel_cartpole(config.episode_length or 500)
    from evojax_rl.world_models.frames import frame_task
    task = frame_task(config.env, workers=config.workers, **config.env_options)
    if config.episode_length is not None:
        task = task._replace(episode_length=config.episode_length)
    return task


def models(config: WorldModelsConfig, task: Task) -> Models:
    return Models(vae(config.latent_size, config.vae_width),
                  mdnrnn(config.latent_size, task.action_size, discrete=task.discrete, hidden_size=config.hidden_size,
                         num_mixtures=config.num_mixtures, predict_done=config.predict_done))


def save_params(path: str, params) -> None:
    from flax import serialization
    write_atomically(path, serialization.to_bytes(params))


def load_params(path: str, template):
    from flax import serialization
    with open(path, "rb") as file:
        return serialization.from_bytes(template, file.read())


def _write_json(path: str, value) -> None:
    write_atomically(path, json.dumps(value, indent=1, sort_keys=True) + "\n")


def _read_json(path: str):
    with open(path) as file:
        return json.load(file)


def _key(config: WorldModelsConfig, stage: str) -> jax.Array:
    return jax.random.fold_in(jax.random.PRNGKey(config.seed), STAGES.index(stage))


def open_run(run_dir: str, config: WorldModelsConfig | None) -> WorldModelsConfig:
    """The run directory's config: ``config`` is written there on first use; a later call must give the same
    config or none (a ValueError naming the keys that differ: the stages already done used the stored one)."""
    path = os.path.join(run_dir, "config.json")
    if os.path.exists(path):
        stored = WorldModelsConfig.from_dict(_read_json(path))
        if config is not None and config != stored:
            differ = [key for key, value in config.to_dict().items() if stored.to_dict()[key] != value]
            raise ValueError(f"run directory {run_dir} was made with another config (keys {', '.join(differ)} "
                             "differ); use a new run directory, or leave --config out to continue this one")
        return stored
    if config is None:
        raise ValueError(f"run directory {run_dir} has no config.json yet: give a config (--config FILE)")
    os.makedirs(run_dir, exist_ok=True)
    _write_json(path, config.to_dict())
    return config


def stage_collect(run_dir: str, config: WorldModelsConfig, task: Task, log) -> None:
    """The collect stage: random-policy episodes into ``rollouts/`` (resumes shard by shard)."""
    collect(task, os.path.join(run_dir, "rollouts"), episodes=config.collect_episodes,
            episodes_per_shard=config.episodes_per_shard, seed=config.seed, episode_length=config.episode_length,
            log=log)


def _batches(progress, stage: str, epochs: int):
    """``on_batch`` for a training stage: ``progress(stage, steps done, steps in all)`` (None: no display)."""
    if progress is None:
        return None
    return lambda epoch, done, batches: progress(stage, epoch * batches + done, epochs * batches)


def stage_vae(run_dir: str, config: WorldModelsConfig, task: Task, log, progress=None) -> None:
    """The train-vae stage: V on every collected frame; ``vae.msgpack``, ``vae.json``, the PNG."""
    path = os.path.join(run_dir, "vae.msgpack")
    if os.path.exists(path):
        return
    model = models(config, task).vae
    frames = load_episodes(os.path.join(run_dir, "rollouts")).frames
    result = train_vae(model, frames, _key(config, "train-vae"), epochs=config.vae_epochs,
                       batch_size=config.vae_batch_size, learning_rate=config.vae_learning_rate,
                       kl_tolerance=config.kl_tolerance, checkpoint=path + PARTIAL,
                       on_epoch=lambda epoch, values: log(f"train-vae: epoch {epoch}: " + _show(values)),
                       on_batch=_batches(progress, "train-vae", config.vae_epochs))
    _write_json(os.path.join(run_dir, "vae.json"), {"frames": int(frames.shape[0]), "history": result.history})
    from evojax_rl.world_models.pictures import reconstruction_png

    shown = np.linspace(0, frames.shape[0] - 1, min(8, frames.shape[0])).astype(int)
    reconstruction_png(model, result.params, frames[shown], os.path.join(run_dir, "vae_reconstructions.png"))
    save_params(path, result.params)
    remove_partial(path)


PARTIAL = ".partial"   # suffix of a stage's epoch (or chunk) checkpoint beside the output it becomes


def remove_partial(path: str) -> None:
    """Deletes ``path``'s checkpoint once ``path`` itself is written (the stage is done)."""
    if os.path.exists(path + PARTIAL):
        os.remove(path + PARTIAL)


def _show(values: dict) -> str:
    return ", ".join(f"{name} {value:.4g}" for name, value in values.items())


def _output(run_dir: str, name: str) -> str:
    """The path of an earlier stage's output, or a FileNotFoundError naming the stage that writes it."""
    path = os.path.join(run_dir, name)
    if not os.path.exists(path):
        raise FileNotFoundError(f"{path} does not exist: run the {OUTPUTS[name]} stage first")
    return path


OUTPUTS = {"vae.msgpack": "train-vae", "latents.npz": "train-mdnrnn", "mdnrnn.msgpack": "train-mdnrnn",
           "mdnrnn.json": "train-mdnrnn", "controller.msgpack": "evolve", "eval.json": "eval"}


def trained_vae(run_dir: str, config: WorldModelsConfig, task: Task):
    """V and its parameters from ``run_dir``."""
    model = models(config, task).vae
    return model, load_params(_output(run_dir, "vae.msgpack"), model.init(jax.random.PRNGKey(0)))


def trained_mdnrnn(run_dir: str, config: WorldModelsConfig, task: Task):
    """M and its parameters from ``run_dir``."""
    model = models(config, task).mdnrnn
    return model, load_params(_output(run_dir, "mdnrnn.msgpack"), model.init(jax.random.PRNGKey(0)))


def stage_mdnrnn(run_dir: str, config: WorldModelsConfig, task: Task, log, progress=None) -> None:
    """The train-mdnrnn stage: the frames encoded (``latents.npz``), then M on those sequences."""
    path = os.path.join(run_dir, "mdnrnn.msgpack")
    if os.path.exists(path):
        return
    latents = os.path.join(run_dir, "latents.npz")
    if not os.path.exists(latents):
        vae_model, vae_params = trained_vae(run_dir, config, task)
        save_sequences(latents, encode_episodes(vae_model, vae_params,
                                                load_episodes(os.path.join(run_dir, "rollouts"))))
    sequences = load_sequences(latents)
    model = models(config, task).mdnrnn
    result = train_mdnrnn(model, sequences, _key(config, "train-mdnrnn"), epochs=config.mdnrnn_epochs,
                          batch_size=config.mdnrnn_batch_size, learning_rate=config.mdnrnn_learning_rate,
                          checkpoint=path + PARTIAL,
                          on_epoch=lambda epoch, values: log(f"train-mdnrnn: epoch {epoch}: " + _show(values)),
                          on_batch=_batches(progress, "train-mdnrnn", config.mdnrnn_epochs))
    _write_json(os.path.join(run_dir, "mdnrnn.json"), {"episodes": int(sequences.mean.shape[0]),
                                                       "history": result.history})
    save_params(path, result.params)
    remove_partial(path)


def build_controller(config: WorldModelsConfig, task: Task) -> Policy:
    """C for ``config`` and the real task's actions."""
    return controller(config.latent_size, config.hidden_size, task.action_size, head=config.head,
                      use_hidden=config.use_hidden, use_cell=config.use_cell, bias=config.controller_bias,
                      svo_order=config.svo_order)


def training_setup(run_dir: str, config: WorldModelsConfig, task: Task) -> tuple[Task, Policy]:
    """The task C is evolved on and the policy acting there: the dream and C, or the real task and the agent."""
    mdnrnn_model, mdnrnn_params = trained_mdnrnn(run_dir, config, task)
    controller_policy = build_controller(config, task)
    if config.train_in == "dream":
        starts = load_sequences(_output(run_dir, "latents.npz")).mean[:, 0]
        length = config.dream_episode_length or config.episode_length or task.episode_length
        return dream_task(mdnrnn_model, mdnrnn_params, starts, temperature=config.temperature,
                          episode_length=length, use_cell=config.use_cell), controller_policy
    vae_model, vae_params = trained_vae(run_dir, config, task)
    return task, agent(vae_model, vae_params, mdnrnn_model, mdnrnn_params, controller_policy,
                       use_cell=config.use_cell)


def make_solver(config: WorldModelsConfig):
    from evojax_rl import solvers
    return solvers.get(config.solver)(config.pop_size, sigma=config.sigma)


def stage_evolve(run_dir: str, config: WorldModelsConfig, task: Task, log) -> None:
    """The evolve stage: C's centre after ``generations`` (``controller.msgpack``, ``evolve.json``).

    The generation carry is checkpointed after every chunk (``controller.msgpack.partial``, with the curve
    so far); an interrupted stage continues from it with the numbers of an uninterrupted run."""
    from evojax_rl import checkpoint as checkpoint_lib
    from evojax_rl.evolve import evolve, make_generation, with_solver
    from evojax_rl.rollout import rollout_config

    path = os.path.join(run_dir, "controller.msgpack")
    if os.path.exists(path):
        return
    train_task, policy = training_setup(run_dir, config, task)
    solver = make_solver(config)
    rollout = with_solver(rollout_config(episodes_per_candidate=config.episodes_per_candidate, normalize_obs=False,
                                         episode_length=train_task.episode_length),   # explicit: see evaluate_real
                          solver)
    identity = dataclasses.asdict(config)
    partial = path + PARTIAL
    carry, record = None, {"history": {"max_return": [], "mean_return": []}, "evaluations": [], "wall_seconds": 0.0}
    if os.path.exists(partial):
        init, _ = make_generation(train_task, policy, solver, rollout)
        carry, meta = checkpoint_lib.load(partial, jax.eval_shape(init, jax.random.PRNGKey(config.seed)),
                                          config=identity)
        record = meta["extra"]
        log(f"evolve ({config.train_in}): resuming after generation {meta['generation']} from {partial}")
    began = time.perf_counter() - record["wall_seconds"]

    def on_chunk(info):
        for name in record["history"]:
            record["history"][name].extend(np.asarray(getattr(info["metrics"], name)).tolist())
        evaluation = info["evaluation"]
        record["evaluations"].append({"generation": int(evaluation["generation"]),
                                      "mean": float(evaluation["mean"]), "std": float(evaluation["std"])})
        record["wall_seconds"] = time.perf_counter() - began
        checkpoint_lib.save(partial, info["carry"], generation=info["generation"], config=identity, extra=record)
        centre = record["evaluations"][-1]["mean"]
        log(f"evolve ({config.train_in}): generation {info['generation']}: centre {centre:.2f}")

    result = evolve(train_task, policy, solver, generations=config.generations, seed=config.seed, rollout=rollout,
                    eval_every=max(1, config.generations // 10), eval_episodes=min(config.eval_episodes, 16),
                    callback=on_chunk, carry=carry)
    _write_json(os.path.join(run_dir, "evolve.json"), {"train_in": config.train_in, **record})
    save_params(path, jax.tree_util.tree_map(np.asarray, result.center))
    remove_partial(path)


def real_agent(run_dir: str, config: WorldModelsConfig, task: Task) -> Policy:
    vae_model, vae_params = trained_vae(run_dir, config, task)
    mdnrnn_model, mdnrnn_params = trained_mdnrnn(run_dir, config, task)
    return agent(vae_model, vae_params, mdnrnn_model, mdnrnn_params, build_controller(config, task),
                 use_cell=config.use_cell)


def evaluate_real(task: Task, policy: Policy, params, *, episodes: int, seed: int) -> np.ndarray:
    """Returns ``[episodes]`` of ``params`` on fresh real episodes of ``task.episode_length`` steps at most (a
    compiled rollout for a JAX task, the host rollout for a Gymnasium one)."""
    from evojax_rl import normalize
    from evojax_rl.evolve import compiled, make_evaluation

    # The length is passed explicitly: a Gymnasium task's host rollout keeps the time limit it was made with,
    # whatever Task.episode_length a _replace gave the task since.
    evaluate = compiled(make_evaluation(task, policy, episodes=episodes, normalize_obs=False,
                                        episode_length=task.episode_length), task)
    return np.asarray(evaluate(params, normalize.init((task.obs_size,)), jax.random.PRNGKey(seed)))


def stage_eval(run_dir: str, config: WorldModelsConfig, task: Task, log) -> None:
    """The eval stage: C through V and M on ``eval_episodes`` fresh real episodes (``eval.json``)."""
    path = os.path.join(run_dir, "eval.json")
    if os.path.exists(path):
        return
    policy = real_agent(run_dir, config, task)
    template = policy.init(jax.random.PRNGKey(0), task.obs_size, task.action_size)
    params = load_params(_output(run_dir, "controller.msgpack"), template)
    returns = evaluate_real(task, policy, params, episodes=config.eval_episodes,
                            seed=int(jax.random.randint(_key(config, "eval"), (), 0, 2**30)))
    log(f"eval: {returns.shape[0]} real episodes: {returns.mean():.2f} +- {returns.std():.2f}")
    _write_json(path, {"episodes": int(returns.shape[0]), "mean": float(returns.mean()),
                       "std": float(returns.std()), "returns": returns.tolist()})


def stage_dream(run_dir: str, config: WorldModelsConfig, task: Task, log) -> None:
    """The dream stage: ``dream.gif`` (C in the dream) and ``real.gif`` (C in the real environment, each frame
    beside V's reconstruction; a Gymnasium game's episode is stepped in this process)."""
    from evojax_rl.world_models import pictures

    path = os.path.join(run_dir, "dream.gif")
    if os.path.exists(path):
        return
    vae_model, vae_params = trained_vae(run_dir, config, task)
    mdnrnn_model, mdnrnn_params = trained_mdnrnn(run_dir, config, task)
    controller_policy = build_controller(config, task)
    template = controller_policy.init(jax.random.PRNGKey(0), observation_size(config.latent_size,
                                      config.hidden_size, use_cell=config.use_cell), task.action_size)
    params = load_params(_output(run_dir, "controller.msgpack"), template)
    key = _key(config, "dream")
    policy = agent(vae_model, vae_params, mdnrnn_model, mdnrnn_params, controller_policy, use_cell=config.use_cell)
    real = os.path.join(run_dir, "real.gif")
    if task.host_rollout is None:
        steps, total = pictures.real_gif(vae_model, vae_params, task, policy, params, real, key=key)
    else:
        steps, total = pictures.host_real_gif(vae_model, vae_params, config.env, config.env_options, policy, params,
                                              real, seed=config.seed, episode_length=config.episode_length)
    log(f"dream: real.gif, a real episode of {steps} steps (return {total:.1f}) beside V's reconstruction")
    starts = load_sequences(_output(run_dir, "latents.npz")).mean[:, 0]
    length = config.dream_episode_length or config.episode_length or task.episode_length
    dream = dream_task(mdnrnn_model, mdnrnn_params, starts, temperature=config.temperature, episode_length=length,
                       use_cell=config.use_cell)
    steps, total = pictures.dream_gif(vae_model, vae_params, dream, controller_policy, params, path, key=key)
    log(f"dream: dream.gif, a dreamed episode of {steps} steps (dream return {total:.1f}, the median of 8) "
        "decoded by V")


def stage_iterate(run_dir: str, config: WorldModelsConfig, task: Task, log) -> None:
    """The iterate stage: iterations 2..``config.iterations`` (:mod:`evojax_rl.world_models.iterate`)."""
    from evojax_rl.world_models import iterate

    iterate.stage_iterate(run_dir, config, task, log)


STAGE_FUNCTIONS = {"collect": stage_collect, "train-vae": stage_vae, "train-mdnrnn": stage_mdnrnn,
                   "evolve": stage_evolve, "eval": stage_eval, "dream": stage_dream, "iterate": stage_iterate}


def run(run_dir: str, config: WorldModelsConfig | None = None, *, stages=STAGES, log: Callable[[str], None] = print,
        task: Task | None = None, progress: Callable[[str, int, int], None] | None = None) -> WorldModelsConfig:
    """Runs ``stages`` (default all, in order) of the pipeline in ``run_dir``, each skipped where its outputs
    exist (see the module docstring). ``config``: required for a new run directory; ``task``: the real task
    already built (default: :func:`real_task` of the config); ``progress(stage, steps done, steps in all)``:
    called after every Adam step of V's and M's training (the CLI's progress bar). Returns the run's config."""
    for stage in stages:
        checks.choice(stage, "stage", STAGES)
    config = open_run(run_dir, config)
    task = real_task(config) if task is None else task
    for stage in STAGES:
        if stage in stages:
            trains = stage in ("train-vae", "train-mdnrnn")
            STAGE_FUNCTIONS[stage](run_dir, config, task, log, **({"progress": progress} if trains else {}))
    return config


__all__ = ["WorldModelsConfig", "ShardError", "Episodes", "collect", "read_shard", "write_shard", "shard_path",
           "shard_files", "load_episodes", "encode_episodes", "save_sequences", "load_sequences", "random_policy",
           "real_task", "run", "STAGES", "evaluate_real", "save_params", "load_params", "open_run"]
