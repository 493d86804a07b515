"""Any Gymnasium environment as a task: episodes on the host, in worker processes; everything else compiled.

``gymnasium("LunarLander-v3")`` is a :class:`~evojax_rl.tasks.base.Task` whose ``host_rollout`` runs the
episodes of a batch of policies in Gymnasium's vector environments, while the solver's ask and tell, fitness
shaping and the merge of the observation statistics stay compiled (:func:`evojax_rl.evolve.make_generation`
splits the generation around this rollout). It is the only place where a rollout leaves JAX.

How a batch of ``N`` episodes runs (``N`` = population x episodes per candidate, or the evaluation's
episodes):

- ``num_envs`` environments ("slots") are stepped together, spread over ``workers`` processes: with
  ``workers > 1`` a ``gymnasium.vector.AsyncVectorEnv`` of ``workers`` sub-environments, each of which is a
  group of ``num_envs / workers`` environments stepped in turn in its process; with ``workers=1`` a
  ``SyncVectorEnv`` of one such group in this process. A group presents itself to the vector environment as one
  environment whose observation is the rows ``(observation, reward, terminated, truncated, started)`` of its
  environments and whose action is the rows ``(action, command, next seed)``: one round trip through the vector
  environment's pipes and shared memory steps every environment, and resets those whose episode ended with the
  next episode's seed, so a reset costs no extra round trip.
- Per step the policy is applied to all ``num_envs`` observations by ONE jitted, vmapped call (the
  observation normalised with the frozen statistics and clipped, as in the JAX rollout; each slot's parameters
  gathered from the batch by its episode's index; a recurrent policy's carry restarted when its slot starts an
  episode).
- Early stop: a slot whose episode ended (terminated, truncated, or ``episode_length`` steps) starts the next
  episode not yet run; at the end of the batch, slots with nothing left idle. Finished episodes are never
  stepped again, so a generation costs the alive steps of its episodes (plus nothing for the dead ones).
- Scoring: the return, the discounted return, the reward-to-go sums, the alive length and the observation and
  reward statistics accumulate on the host exactly as the JAX rollout accumulates them (float32 sums, the
  same masks), and :func:`evojax_rl.rollout.fitness_value` turns them into the same fitness variants with the
  same survival-bonus removal. ``early_exit`` and ``block_size`` concern the JAX rollout: here finished
  episodes stop anyway, and ``num_envs`` is the block.

Seeds: episode ``i`` of candidate ``j`` of generation ``g`` resets with the 32-bit seed drawn from its reset
key, ``bits(split(fold_in(fold_in(PRNGKey(run seed), g), ROLE_RESET), N)[j * episodes + i])`` (the reset keys
of :func:`~evojax_rl.evolve.make_generation`; with common random numbers, the same for every ``j``). An
episode is thereby a function of (run seed, g, j, i), the parameters and the frozen statistics only, whichever
slot or worker runs it: results do not depend on ``num_envs`` or ``workers``, a run is reproducible and a
resumed run continues bit for bit.

Spaces: observations must be a ``Box`` of shape ``(n,)`` (or a ``Discrete``, given to the policy one-hot);
actions a ``Discrete`` (the policy's int action, offset by the space's ``start``) or a ``Box`` of shape
``(n,)``, whose bounded dimensions receive the policy's ``[-1, 1]`` mapped affinely onto ``[low, high]``
(the Task convention; unbounded dimensions take the action as it is). Anything else (``Dict``, ``Tuple``,
``MultiBinary``, ``MultiDiscrete``, images) is refused when the task is made, naming the space.

Failures: an exception in an environment ends the rollout with a :class:`WorkerError` carrying the
environment's traceback, and so does a worker process that dies; the vector environment is closed, and a run
keeps its last checkpoint (the runner writes one after every chunk).
"""

from __future__ import annotations

import difflib
import functools
import multiprocessing
import signal
import traceback
from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from evojax_rl import checks, normalize
from evojax_rl.tasks import biped_body
from evojax_rl.tasks.base import Task, TaskGenome

# Commands, one per environment and step (the action row's second-to-last column).
IDLE, RESET, STEP, LAST = 0, 1, 2, 3
# Columns after the observation in a group's observation rows.
REWARD, TERMINATED, TRUNCATED, STARTED = range(4)
# Time limit of an environment whose registration names none (brax's episodes are as long).
DEFAULT_EPISODE_LENGTH = 1000
# Environments per worker process by default: enough that a step's policy call and pipe round trips are shared
# by many environment steps (experiments/RESULTS.md, "Gymnasium host rollouts").
ENVS_PER_WORKER = 8


# Worker processes start through multiprocessing's fork server, which imports the main script in each of them.
_GUARD = ("the worker processes import the main script again (multiprocessing's forkserver start, as spawn): a "
          "script that runs a gymnasium task with workers > 1 must keep its code under "
          "`if __name__ == \"__main__\":`, or use workers=1")


class WorkerError(RuntimeError):
    """A Gymnasium environment raised, or a worker process died, during a rollout; the message carries the
    environment's traceback (or the process's exit code)."""


class _GroupError(Exception):
    """Raised inside a worker with the formatted traceback as its message, so that it reaches the main process
    (Gymnasium's AsyncVectorEnv re-raises the exception's type and value there, and only logs the trace)."""


class Spaces(NamedTuple):
    """What the policy sees of an environment's spaces (checked by :func:`spaces_of`)."""

    obs_size: int                 # length of the observation vector
    one_hot: bool                 # a Discrete observation, given one-hot
    action_size: int              # discrete: number of actions; continuous: length of the action vector
    discrete: bool
    action_start: int             # Discrete's start
    low: np.ndarray | None        # continuous: the Box's bounds (float64), else None
    high: np.ndarray | None

    @property
    def action_width(self) -> int:
        """Columns of one action in a command row."""
        return 1 if self.discrete else self.action_size


def _supported() -> str:
    return ("observations: a Box of shape (n,) or a Discrete (one-hot); actions: a Discrete or a Box of shape "
            "(n,)")


def spaces_of(env_id: str, observation_space, action_space) -> Spaces:
    """The :class:`Spaces` of an environment, or a ValueError naming the space it cannot take."""
    from gymnasium import spaces

    if isinstance(observation_space, spaces.Box) and len(observation_space.shape) == 1:
        obs_size, one_hot = int(observation_space.shape[0]), False
    elif isinstance(observation_space, spaces.Discrete):
        obs_size, one_hot = int(observation_space.n), True
    else:
        image = isinstance(observation_space, spaces.Box) and len(observation_space.shape) >= 2
        what = (" (an image or a matrix: the policies take a flat vector; flatten it with a wrapper such as "
                "gymnasium.wrappers.FlattenObservation in an environment of your own, or give it a pixel policy)"
                if image else "")
        raise ValueError(f"Gymnasium environment {env_id!r} has observation space {observation_space}{what}, which "
                         f"a policy cannot take; gymnasium tasks take {_supported()}")
    if isinstance(action_space, spaces.Discrete):
        return Spaces(obs_size, one_hot, int(action_space.n), True, int(action_space.start), None, None)
    if (isinstance(action_space, spaces.Box) and len(action_space.shape) == 1
            and np.issubdtype(action_space.dtype, np.floating)):
        return Spaces(obs_size, one_hot, int(action_space.shape[0]), False, 0,
                      np.asarray(action_space.low, np.float64), np.asarray(action_space.high, np.float64))
    raise ValueError(f"Gymnasium environment {env_id!r} has action space {action_space}, which a policy cannot "
                     f"produce; gymnasium tasks take {_supported()}")


def _observation(space: Spaces, obs) -> np.ndarray:
    if space.one_hot:
        vector = np.zeros(space.obs_size)
        vector[int(obs)] = 1.0
        return vector
    return np.asarray(obs, np.float64).reshape(space.obs_size)


def env_action(space: Spaces, row: np.ndarray):
    """The environment's action for a policy's action ``row``: a Discrete's index (plus its start), or a Box's
    [-1, 1] mapped onto its finite bounds (clipped first; an unbounded coordinate passes as it is)."""
    if space.discrete:
        return int(row[0]) + space.action_start
    action = np.clip(row, -1.0, 1.0)
    bounded = np.isfinite(space.low) & np.isfinite(space.high)
    mapped = space.low + (action + 1.0) * 0.5 * (space.high - space.low)
    return np.where(bounded, mapped, row).astype(np.float32)


class EnvGroup:
    """``count`` environments of one id, presented to a Gymnasium vector environment as one environment (see the
    module docstring): ``step(commands [count, action_width + 2])`` returns rows ``[count, obs_size + 4]``.

    Duck-typed rather than a ``gymnasium.Env`` subclass, so that importing this module does not import
    Gymnasium; the vector environments need only the attributes set here."""

    def __init__(self, env_id: str, make_kwargs: dict, count: int, body_width: int = 0):
        import gymnasium
        from gymnasium import spaces

        if multiprocessing.parent_process() is not None:
            # In a worker: Ctrl-C is the main process's to handle (it stops after the next checkpoint); the workers
            # must not die of the same SIGINT that the terminal sends to the whole process group.
            signal.signal(signal.SIGINT, signal.SIG_IGN)
        self.envs = [gymnasium.make(env_id, **make_kwargs) for _ in range(count)]
        self.env_id = env_id
        self.space = spaces_of(env_id, self.envs[0].observation_space, self.envs[0].action_space)
        width = self.space.obs_size
        self.observation_space = spaces.Box(-np.inf, np.inf, (count, width + 4), np.float64)
        # command rows: the action, the body of the episode a reset starts (body_width columns), mode, seed
        self.body_width = body_width
        self.action_space = spaces.Box(-np.inf, np.inf, (count, self.space.action_width + body_width + 2),
                                       np.float64)
        self.metadata: dict = {}
        self.render_mode = None
        self.spec = None
        self._rows = np.zeros((count, width + 4))

    def reset(self, *, seed=None, options=None):
        return self._rows.copy(), {}

    def step(self, commands):
        try:
            return self._step(np.asarray(commands)), 0.0, False, False, {}
        except Exception:
            raise _GroupError(f"environment {self.env_id!r} raised:\n{traceback.format_exc()}") from None

    def _step(self, commands: np.ndarray) -> np.ndarray:
        rows, space, width = self._rows, self.space, self.space.obs_size
        act, body = space.action_width, self.body_width
        for row, command, env in zip(rows, commands, self.envs):
            mode, seed = int(command[-2]), int(command[-1])
            options = {"body": command[act:act + body].copy()} if body else None
            row[width:] = 0.0
            if mode == IDLE:
                continue
            if mode == RESET:
                obs, _ = reset_env(env, seed, options)
                row[:width] = _observation(space, obs)
                row[width + STARTED] = 1.0
                continue
            obs, reward, terminated, truncated, _ = env.step(env_action(space, command[:act]))
            row[width + REWARD], row[width + TERMINATED], row[width + TRUNCATED] = reward, terminated, truncated
            if (terminated or truncated or mode == LAST) and seed >= 0:
                obs, _ = reset_env(env, seed, options)
                row[width + STARTED] = 1.0
            row[:width] = _observation(space, obs)
        return rows.copy()

    def close(self):
        for env in self.envs:
            env.close()


def reset_env(env, seed: int, options: dict | None):
    """``env.reset(seed=seed, options=options)`` in a fresh Box2D world where the environment has one (Gymnasium's
    Box2D environments keep theirs across resets, and Box2D's world keeps state across the bodies destroyed and
    made again: an episode of BipedalWalker-v3 depended on the episodes its environment ran before). The world's
    gravity and contact listener are kept; the environment's own ``_destroy`` empties the old world first."""
    inner = env.unwrapped
    world = getattr(inner, "world", None)
    if world is not None and type(world).__module__.startswith("Box2D") and hasattr(inner, "_destroy"):
        import Box2D

        inner._destroy()
        fresh = Box2D.b2World(gravity=world.gravity)
        if world.contactListener is not None:
            fresh.contactListener = world.contactListener
        inner.world = fresh
    return env.reset(seed=seed, options=options)


def _make_group(env_id: str, make_kwargs: dict, count: int, body_width: int = 0) -> EnvGroup:
    return EnvGroup(env_id, make_kwargs, count, body_width)


class _Slots(NamedTuple):
    """The host-side state of the slots during a batch (NumPy arrays [num_envs])."""

    episode: np.ndarray    # int: the episode each slot runs, -1 when idle
    reserved: np.ndarray   # int: the episode it starts when that one ends, -1 for none
    time: np.ndarray       # int32: steps taken in the running episode


class HostRollout:
    """A Gymnasium task's ``host_rollout``: ``host_rollout(policy, rollout_config)`` returns
    ``rollout(params, reset_keys, policy_keys, obs_norm, reward_norm) -> EpisodeResult`` with the contract of
    :func:`evojax_rl.rollout.make_rollout`, running on the host (see the module docstring).

    The vector environment is started at the first rollout (so that building the task, e.g. to load a
    checkpoint, starts no process) and kept for the next ones; :meth:`close` stops it."""

    def __init__(self, env_id: str, make_kwargs: dict, space: Spaces, num_envs: int, workers: int,
                 episode_length: int, body: tuple | None = None):
        self.env_id, self.make_kwargs, self.space = env_id, dict(make_kwargs), space
        # body: (names, low, high) of the fields a candidate's "body" genome scales (tasks.biped_body), or None
        self.body = body
        self.body_width = 0 if body is None else len(biped_body.FIELDS)
        self.num_envs, self.workers, self.episode_length = num_envs, workers, episode_length
        self._envs = None
        self._episode_length = None
        self._runs: dict = {}
        self._acts: dict = {}

    def close(self) -> None:
        """Stops the worker processes (a later rollout starts them again)."""
        envs, self._envs = self._envs, None
        if envs is not None:
            try:
                envs.close(terminate=True) if self.workers > 1 else envs.close()
            except Exception:   # a broken vector environment: its processes are daemons and go with us
                pass

    def __del__(self):
        self.close()

    def _vector_env(self, episode_length: int):
        if self._envs is not None and self._episode_length == episode_length:
            return self._envs
        self.close()
        from gymnasium.vector import AsyncVectorEnv, AutoresetMode, SyncVectorEnv

        # The rollout's time limit is the environment's: Gymnasium's TimeLimit truncates where the rollout stops.
        kwargs = {**self.make_kwargs, "max_episode_steps": episode_length}
        make = functools.partial(_make_group, self.env_id, kwargs, self.num_envs // self.workers, self.body_width)
        if self.workers == 1:
            envs = SyncVectorEnv([make], autoreset_mode=AutoresetMode.DISABLED)
        else:
            if multiprocessing.current_process().daemon:
                raise RuntimeError(_GUARD)
            # forkserver, not fork: this process runs JAX's threads, which a fork would copy mid-flight. The fork
            # server imports this module (and with it JAX) once, so that each worker starts without importing it.
            multiprocessing.get_context("forkserver").set_forkserver_preload([__name__])
            try:
                envs = AsyncVectorEnv([make] * self.workers, context="forkserver",
                                      autoreset_mode=AutoresetMode.DISABLED)
            except (EOFError, OSError) as error:
                raise WorkerError(f"the Gymnasium worker processes of {self.env_id!r} did not start "
                                  f"({type(error).__name__}: {error}); {_GUARD}") from error
        envs.reset()
        self._envs, self._episode_length = envs, episode_length
        return envs

    def _step(self, envs, commands: np.ndarray) -> np.ndarray:
        groups = commands.reshape(self.workers, self.num_envs // self.workers, -1)
        try:
            rows = envs.step(groups)[0]
        except Exception as error:
            message = self._failure(envs, error)
            self.close()
            raise WorkerError(message) from error
        return np.asarray(rows).reshape(self.num_envs, -1)

    def _failure(self, envs, error: Exception) -> str:
        if isinstance(error, _GroupError) or any(isinstance(arg, _GroupError) for arg in error.args):
            return f"a Gymnasium worker failed: {error}"
        for process in getattr(envs, "processes", []):
            process.join(timeout=0.5)   # a process whose pipe broke is exiting: let it be reaped
        died = [(index, process.exitcode) for index, process in enumerate(getattr(envs, "processes", []))
                if process.exitcode is not None]
        if died:
            return (f"Gymnasium worker process {died[0][0]} of {self.env_id!r} died (exit code {died[0][1]}) "
                    f"during a rollout: {type(error).__name__}: {error}")
        return (f"Gymnasium environment {self.env_id!r} failed: {type(error).__name__}: {error}\n"
                + "".join(traceback.format_exception(error)))

    def __call__(self, policy, rollout) -> Callable:
        if rollout.block_size is not None:
            raise ValueError(f"block_size {rollout.block_size} is for JAX rollouts; a gymnasium task runs its "
                             f"episodes {self.num_envs} at a time (num_envs): leave block_size unset")
        key = (policy, rollout)
        try:
            hash(key)
        except TypeError:   # an unhashable policy (arrays in its fields): not cached
            return self._build(policy, rollout)
        # The generation's and the evaluation's rollouts are alike: one compiled policy step serves both.
        if key not in self._runs:
            self._runs[key] = self._build(policy, rollout)
        return self._runs[key]

    def _policy_step(self, policy, normalize_obs, obs_clip) -> Callable:
        """The jitted policy step over the slots, shared by every rollout with this policy and normalisation."""
        from evojax_rl.rollout import RolloutConfig, policy_observation

        key = (policy, normalize_obs, obs_clip)
        try:
            return self._acts[key]
        except TypeError:   # an unhashable policy
            key = None
        except KeyError:
            pass
        seeing = RolloutConfig(normalize_obs=normalize_obs, obs_clip=obs_clip)

        @jax.jit
        def act(params, episode, time, obs, carries, fresh, policy_keys, obs_shift, obs_scale):
            slot_params = jax.tree_util.tree_map(lambda leaf: leaf[episode], params)
            restart = jax.vmap(policy.initial_carry)(slot_params)
            carries = jax.tree_util.tree_map(
                lambda new, old: jnp.where(fresh.reshape(fresh.shape + (1,) * (old.ndim - 1)), new, old),
                restart, carries)
            seen = policy_observation(obs, obs_shift, obs_scale, seeing)
            keys = jax.vmap(jax.random.fold_in)(policy_keys[episode], time)
            return jax.vmap(policy.apply)(slot_params, seen, carries, keys)

        if key is not None:
            self._acts[key] = act
        return act

    def _build(self, policy, rollout) -> Callable:
        from evojax_rl.rollout import EpisodeResult, fitness_value

        space, slots_count = self.space, self.num_envs
        discount = np.float32(rollout.discount)
        act = self._policy_step(policy, rollout.normalize_obs, rollout.obs_clip)

        def first_carries(params):   # any valid carries: act restarts every slot's at its first step
            return jax.eval_shape(lambda p: jax.vmap(policy.initial_carry)(
                jax.tree_util.tree_map(lambda leaf: leaf[jnp.zeros(slots_count, jnp.int32)], p)), params)

        def run(params, reset_keys, policy_keys, obs_norm, reward_norm) -> EpisodeResult:
            episode_length = self.episode_length if rollout.episode_length is None else rollout.episode_length
            if self.body is not None:      # each episode's body goes to its worker with the reset
                names, low, high = self.body
                body = biped_body.all_fields(names, biped_body.scale_factors(params["body"], low, high))
                params = params["policy"]
            seeds = np.asarray(_seeds_of(reset_keys)).astype(np.int64)
            batch = seeds.shape[0]
            envs = self._vector_env(episode_length)
            obs_shift, obs_scale = normalize.standardizer(obs_norm)
            shift = np.asarray(obs_shift, np.float64)
            reward_shift = float(np.where(np.asarray(reward_norm.count) > 0, np.asarray(reward_norm.mean), 0.0))
            total = np.zeros(batch, np.float32)
            discounted = np.zeros(batch, np.float32)
            weighted = np.zeros(batch, np.float32)
            length = np.zeros(batch, np.int32)
            obs_sums = [0.0, np.zeros(space.obs_size), np.zeros(space.obs_size)]    # count, sum, sum of squares
            reward_sums = [0.0, 0.0, 0.0]
            slots = _Slots(np.full(slots_count, -1), np.full(slots_count, -1), np.zeros(slots_count, np.int32))
            queue = iter(range(batch))
            width, act_width, body_width = space.obs_size, space.action_width, self.body_width
            commands = np.zeros((slots_count, act_width + body_width + 2))
            body_columns = slice(act_width, act_width + body_width)
            # First round: every slot starts an episode and reserves the one after.
            for slot in range(min(slots_count, batch)):
                slots.episode[slot] = next(queue)
                commands[slot, -2], commands[slot, -1] = RESET, seeds[slots.episode[slot]]
                if body_width:
                    commands[slot, body_columns] = body[slots.episode[slot]]
            for slot in range(slots_count):
                slots.reserved[slot] = next(queue, -1) if slots.episode[slot] >= 0 else -1
            rows = self._step(envs, commands)
            obs = rows[:, :width]
            fresh = slots.episode >= 0
            carries = jax.tree_util.tree_map(lambda leaf: jnp.zeros(leaf.shape, leaf.dtype), first_carries(params))
            steps = 0
            while np.any(slots.episode >= 0):
                active = slots.episode >= 0
                index = np.maximum(slots.episode, 0).astype(np.int32)
                actions, carries = act(params, index, slots.time, obs.astype(np.float32), carries, fresh,
                                       policy_keys, obs_shift, obs_scale)
                actions = np.asarray(actions).reshape(slots_count, -1)
                last = slots.time + 1 >= episode_length
                commands[:] = 0.0
                commands[:, :act_width] = actions
                commands[:, -2] = np.where(active, np.where(last, LAST, STEP), IDLE)
                commands[:, -1] = np.where(slots.reserved >= 0, seeds[np.maximum(slots.reserved, 0)], -1)
                if body_width:     # the reserved episode's body, for the reset that follows an episode's end
                    commands[:, body_columns] = body[np.maximum(slots.reserved, 0)]
                starting = {}
                for slot in np.flatnonzero(~active):   # idle slots take what another slot has reserved
                    holders = np.flatnonzero(slots.reserved >= 0)
                    if holders.size == 0:
                        break
                    holder = holders[0]
                    starting[slot], slots.reserved[holder] = slots.reserved[holder], -1
                    commands[holder, -1] = -1
                    commands[slot, -2], commands[slot, -1] = RESET, seeds[starting[slot]]
                    if body_width:
                        commands[slot, body_columns] = body[starting[slot]]
                rows = self._step(envs, commands)
                steps += int(np.sum(active))
                reward = rows[:, width + REWARD].astype(np.float32)
                ended = active & ((rows[:, width + TERMINATED] > 0) | (rows[:, width + TRUNCATED] > 0) | last)
                # The alive step of every active slot, accumulated as the JAX rollout accumulates it.
                ran = slots.episode[active]
                paid, time = reward[active], slots.time[active].astype(np.float32)
                total[ran] += paid
                discounted[ran] += discount ** time * paid
                weighted[ran] += (time + np.float32(1.0)) * paid
                length[ran] += 1
                deviation = obs[active] - shift
                obs_sums[0] += deviation.shape[0]
                obs_sums[1] += deviation.sum(axis=0)
                obs_sums[2] += (deviation**2).sum(axis=0)
                reward_deviation = paid.astype(np.float64) - reward_shift
                reward_sums[0] += paid.shape[0]
                reward_sums[1] += reward_deviation.sum()
                reward_sums[2] += (reward_deviation**2).sum()
                slots.time[active] += 1
                fresh = np.zeros(slots_count, bool)
                for slot in np.flatnonzero(ended):
                    following = slots.reserved[slot]
                    slots.episode[slot] = following
                    if following >= 0:
                        slots.time[slot], fresh[slot], slots.reserved[slot] = 0, True, next(queue, -1)
                for slot, following in starting.items():
                    slots.episode[slot], slots.time[slot], fresh[slot] = following, 0, True
                    slots.reserved[slot] = next(queue, -1)
                obs = rows[:, :width]
            fitness = fitness_value(rollout, jnp.asarray(total), jnp.asarray(discounted), jnp.asarray(weighted),
                                    jnp.asarray(length), reward_norm)
            return EpisodeResult(
                total_return=jnp.asarray(total), fitness=fitness, length=jnp.asarray(length),
                obs_stats=_stats(*obs_sums, shift), reward_stats=_stats(*reward_sums, reward_shift),
                steps_simulated=jnp.asarray(steps, jnp.float32))

        return run


@jax.jit
@jax.vmap
def _seeds_of(key):
    """An episode's reset seed: 32 random bits of its reset key."""
    return jax.random.bits(key, (), jnp.uint32)


def _stats(count: float, total, squares, shift) -> normalize.RunningStats:
    """:func:`evojax_rl.normalize.from_shifted_sums` for sums accumulated on the host (float64)."""
    total, squares = np.asarray(total, np.float64), np.asarray(squares, np.float64)
    safe = max(count, 1.0)
    mean = np.where(count > 0, shift + total / safe, 0.0)
    m2 = np.where(count > 0, np.maximum(squares - total**2 / safe, 0.0), 0.0)
    return normalize.RunningStats(jnp.asarray(count, jnp.float32), jnp.asarray(mean, jnp.float32),
                                  jnp.asarray(m2, jnp.float32))


def _unknown_id(env_id: str, error: Exception) -> ValueError:
    import gymnasium

    names = list(gymnasium.registry)
    close = difflib.get_close_matches(env_id, names, n=5, cutoff=0.5)
    hint = f"; did you mean {', '.join(repr(name) for name in close)}?" if close else ""
    return ValueError(f"unknown Gymnasium id {env_id!r} ({error}){hint} (gymnasium.pprint_registry() lists them)")


def _not_a_host_step(name: str):
    def refuse(*args, **kwargs):
        raise TypeError(f"task {name!r} runs its episodes on the host (Gymnasium): it has no pure reset/step; run "
                        "it through evojax_rl.rollout.make_rollout (evolve and the CLI do)")
    return refuse


def gymnasium(env_id: str, *, num_envs: int | None = None, workers: int | None = None, body=None,
              **make_kwargs) -> Task:
    """A Gymnasium environment as a host task (see the module docstring).

    Args:
      env_id: a registered Gymnasium id, e.g. ``"CartPole-v1"``, ``"LunarLander-v3"`` (needs the ``box2d``
        extra) or ``"my_package.envs:MyEnv-v0"`` (Gymnasium imports the module first, in every worker too).
      num_envs: environments stepped together, each step's policy batch; a multiple of ``workers``. Default:
        ``8 x workers``.
      workers: worker processes stepping them (``1``: in this process, no subprocess). Default: the usable
        cores (:func:`evojax_rl.cpu.usable_cores`), at most ``num_envs`` and dividing it.
      body: ``None`` (default), or for ``BipedalWalker-v3`` and ``BipedalWalkerHardcore-v3`` a body whose leg
        segments join the genome (:mod:`evojax_rl.tasks.biped_body`): the preset ``"legs"`` (every segment's
        length and width within 25-175 % of the stock walker's) or ``{field: (low, high)}``.
      **make_kwargs: keyword arguments of ``gymnasium.make`` (e.g. ``continuous=True``, ``max_episode_steps``).

    Returns:
      A :class:`Task` named ``"gymnasium:<env_id>"`` with ``host_rollout`` set (its ``reset`` and ``step``
      raise); ``episode_length`` is the id's time limit (``max_episode_steps``; 1000 where it names none).
      With ``body``, ``task.genome`` is the body (``"body"``, one unconstrained float per field).

    Raises:
      ValueError: an unknown id (with Gymnasium's close names), spaces a policy cannot take (naming the space),
        or ``num_envs``/``workers`` that are not positive ints or do not divide.
    """
    import gymnasium as gym
    from gymnasium import error as gym_error

    from evojax_rl import cpu

    if not isinstance(env_id, str) or not env_id:
        raise ValueError(f"env_id must be a Gymnasium id such as 'CartPole-v1', got {env_id!r}")
    num_envs = checks.integer(num_envs, "num_envs", minimum=1, optional=True, absent=f"{ENVS_PER_WORKER} x workers")
    workers = checks.integer(workers, "workers", minimum=1, optional=True, absent="the usable cores")
    if workers is None:
        workers = cpu.usable_cores() if num_envs is None else min(cpu.usable_cores(), num_envs)
        while num_envs is not None and num_envs % workers:
            workers -= 1
    if num_envs is None:
        num_envs = ENVS_PER_WORKER * workers
    if num_envs % workers:
        raise ValueError(f"num_envs {num_envs} must be a multiple of workers {workers} (every worker steps as many "
                         f"environments); e.g. num_envs={workers * max(1, num_envs // workers)}")
    bounds, made_id = None, env_id
    if body is not None:
        if env_id not in biped_body.BIPED_IDS:
            raise ValueError(f"body= is defined for the Gymnasium ids {', '.join(biped_body.BIPED_IDS)} (legs "
                             f"learnt with the policy), not for {env_id!r}; drop body or choose one of those")
        bounds = biped_body.body_bounds(body)
        made_id = biped_body.MODULE_ID.format(biped_body.BIPED_IDS[env_id])
    try:
        env = gym.make(made_id, **make_kwargs)
    except (gym_error.NameNotFound, gym_error.VersionNotFound, gym_error.NamespaceNotFound,
            gym_error.UnregisteredEnv) as error:
        raise _unknown_id(env_id, error) from None
    except gym_error.DependencyNotInstalled as error:
        extra = ' (pip install "evojax_rl[box2d]")' if "box2d" in str(error).lower() else ""
        raise ValueError(f"Gymnasium environment {env_id!r} needs a package that is not installed{extra}: "
                         f"{error}") from None
    try:
        space = spaces_of(env_id, env.observation_space, env.action_space)
        episode_length = (env.spec.max_episode_steps if env.spec is not None else None) or DEFAULT_EPISODE_LENGTH
    finally:
        env.close()
    host = HostRollout(made_id, make_kwargs, space, num_envs, workers, int(episode_length), body=bounds)
    name = f"gymnasium:{env_id}"
    genome = None if bounds is None else _body_genome(name, *bounds)
    return Task(name, _not_a_host_step(name), _not_a_host_step(name), obs_size=space.obs_size,
                action_size=space.action_size, discrete=space.discrete, episode_length=int(episode_length),
                host_rollout=host, genome=genome)


def _body_genome(name: str, names: tuple, low: np.ndarray, high: np.ndarray) -> TaskGenome:
    """The biped's body as a task genome: starts at the stock body; its episodes start in the host rollout."""
    initial = biped_body.initial_genome(low, high)

    def describe(params) -> dict:
        return {field: float(value) for field, value in zip(names, biped_body.scale_factors(params, low, high))}

    return TaskGenome("body", init=lambda key: jnp.asarray(initial), reset=_not_a_host_step(name),
                      describe=describe)


def close(task: Task) -> None:
    """Stops the worker processes of a Gymnasium task (they stop with this process anyway)."""
    if isinstance(task.host_rollout, HostRollout):
        task.host_rollout.close()


__all__ = ["gymnasium", "close", "WorkerError", "Spaces", "spaces_of", "EnvGroup", "HostRollout"]
