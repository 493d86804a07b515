"""Brax environments (every backend: mjx, spring, positional, generalized) as :class:`Task`s.

The environment is used without brax's training wrappers: no auto-reset (the rollout masks steps after
``done`` itself) and no episode wrapper (the rollout owns the time limit), so one physics step is all that
``step`` does.

Bodies (``body=``, :mod:`evojax_rl.tasks.bodies`): a :class:`~evojax_rl.tasks.bodies.BodySpec` makes some of the
model's fields (limb lengths and radii, gears, masses) part of each candidate's genome, or, with ``randomize``,
draws them for every episode. The spec is an argument of this function rather than a wrapper over any task:
the body is the physics model, which only the brax task holds.
"""

from __future__ import annotations

import contextlib
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from evojax_rl import checks
from evojax_rl.suggest import closest_hint
from evojax_rl.tasks import bodies, cholesky
from evojax_rl.tasks.base import Task, TaskGenome, TaskState

BACKENDS = ("mjx", "spring", "positional", "generalized")
# The MuJoCo tasks of the ES (Salimans et al. 2017) and ARS (Mania et al. 2018) papers, in brax.
ENVIRONMENTS = ("ant", "halfcheetah", "hopper", "walker2d", "humanoid", "humanoidstandup", "swimmer",
                "inverted_pendulum", "inverted_double_pendulum", "reacher", "pusher")
# brax environments that run on one backend only (brax's own constructors refuse the others).
ONLY_BACKEND = {"swimmer": "generalized"}
# Observation size per (name, backend, registered class, constructor arguments): tracing a reset for it takes
# about a second, and scripts and sweeps build the same environment many times in one process.
_OBSERVATION_SIZES: dict = {}


def _clip_with_a_min(x, min=None, max=None, *, a_min=None, a_max=None):
    """``jnp.clip`` that still takes the ``a_min`` / ``a_max`` keywords jax 0.10 removed."""
    return jnp.clip(x, a_min if min is None else min, a_max if max is None else max)


def fluid_compatibility() -> bool:
    """Makes brax's fluid model (``brax.fluid``, the drag of swimmer's generalized pipeline) run on this jax.

    brax 0.14.2, the newest, calls ``jnp.clip(..., a_min=1e-12)`` there, a keyword that jax 0.10 removed, so
    swimmer failed at its first step. Where ``jnp.clip`` refuses the keyword, ``brax.fluid`` is given a copy of
    ``jax.numpy`` whose ``clip`` accepts both spellings; nothing else changes. Returns whether it was needed."""
    import inspect
    import types

    import brax.fluid as fluid

    if "a_min" in inspect.signature(jnp.clip).parameters or getattr(fluid.jp, "clip", None) is _clip_with_a_min:
        return False
    numpy_namespace = types.ModuleType("jax.numpy (brax.fluid's, with clip(a_min=))")
    numpy_namespace.__dict__.update({name: getattr(jnp, name) for name in dir(jnp) if not name.startswith("__")})
    numpy_namespace.clip = _clip_with_a_min
    fluid.jp = numpy_namespace
    return True


@contextlib.contextmanager
def _devices_of_this_process():
    """While an environment is built, ``jax.devices()`` lists this process's devices only.

    MJX's ``put_model``, through which brax builds its systems, places the model on ``jax.devices()[0]``. In a
    multi-process run (:mod:`evojax_rl.distributed`) that is process 0's device, which the other processes
    cannot address: their programs would then fail to close over the model. One process: nothing changes."""
    if jax.process_count() == 1:
        yield
        return
    every_process = jax.devices
    jax.devices = lambda backend=None: jax.local_devices(backend=backend)
    try:
        yield
    finally:
        jax.devices = every_process


def physics_import_message(error: BaseException) -> str:
    """Why brax did not import, with the installed physics distributions (a mismatched mujoco / mujoco-core /
    mujoco-mjx set fails deep inside mujoco.mjx with an AttributeError that names neither)."""
    from importlib import metadata

    installed = []
    for name in ("brax", "mujoco", "mujoco-core", "mujoco-mjx"):
        try:
            installed.append(f"{name} {metadata.version(name)}")
        except metadata.PackageNotFoundError:
            installed.append(f"{name} (not installed)")
    return (f"brax could not be imported ({type(error).__name__}: {error}); installed: {', '.join(installed)}. "
            "mujoco and mujoco-mjx must come from matching releases; evojax_rl is tested with mujoco 4.0.1 and "
            "mujoco-mjx 3.17.0: pip install 'mujoco-mjx>=3.2,<4.1' 'mujoco==4.0.1'")


def brax(name_or_env: Any, backend: str = "mjx", episode_length: int = 1000, *, body=None, randomize: bool = False,
         smaller_body_bonus: bool = False, **env_kwargs) -> Task:
    """Wraps a brax environment, by registry name or as an instance, as a :class:`Task`.

    Args:
      name_or_env: a name from ``brax.envs`` (e.g. ``"ant"``; see :data:`ENVIRONMENTS`) or a
        ``brax.envs.Env`` instance (then ``backend`` and ``env_kwargs`` must be left at their defaults).
      backend: physics pipeline, one of :data:`BACKENDS`. Default ``"mjx"``.
      episode_length: time limit in steps. Default 1000.
      body: ``None`` (default: the environment's own body), a :class:`~evojax_rl.tasks.bodies.BodySpec`, a
        mapping ``{"KIND:TARGET": (low, high)}`` (:func:`~evojax_rl.tasks.bodies.body_spec`) or a preset name
        (``"legs"``: :data:`~evojax_rl.tasks.bodies.PRESETS`). Without ``randomize`` the body is in the genome:
        the task's :attr:`~evojax_rl.tasks.base.Task.genome` is ``"body"``, float32 ``[fields]`` unconstrained
        values, and the candidate's parameters become ``{"policy": ..., "body": ...}``; ``task.reset(key)``
        alone (no candidate) simulates the default body.
      randomize: with ``body``, draw every episode's body instead: scale factors uniform in the spec's bounds,
        from the episode's reset key (the same key, the same body). Default False. Bounds ``(v, v)`` pin a
        field to ``v``: a held-out body to evaluate on.
      smaller_body_bonus: with ``body``, multiply every reward by ``1 + log(V0 / V)``, ``V`` the volume of the
        geoms the spec's length and radius fields name and ``V0`` the default body's: the source's "smaller legs"
        variant (Ha 2018 scales the biped's reward by ``1 + log(original leg area / new leg area)``; here the
        limbs are 3-D, so their volume stands for the area). The training's fitness and returns are the scaled
        ones; the evaluations of the deployed centre (``task.evaluation``) the environment's own rewards, as the
        source reports them. Default False.
      **env_kwargs: passed to the environment's constructor (e.g. ``reset_noise_scale``).

    Returns:
      A continuous-action :class:`Task` whose ``TaskState.env`` is the brax ``State`` (with a body: a
      :class:`~evojax_rl.tasks.bodies.BodyState`, the ``State`` and the episode's model fields).
    """
    try:
        from brax import envs  # imported here so that solver-only users never pay for brax's import
    except (ImportError, AttributeError) as error:
        raise ImportError(physics_import_message(error)) from error

    episode_length = checks.positive_int(episode_length, "episode_length")
    if isinstance(name_or_env, str):
        registered = tuple(sorted(envs._envs)) if hasattr(envs, "_envs") else ENVIRONMENTS
        if name_or_env not in registered:
            raise ValueError(f"unknown brax environment {name_or_env!r}: choose one of "
                             f"{', '.join(registered)}{closest_hint(name_or_env, registered)}")
        if backend not in BACKENDS:
            raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}{closest_hint(backend, BACKENDS)}")
        only = ONLY_BACKEND.get(name_or_env)
        if only is not None and backend != only:
            raise ValueError(f"brax's {name_or_env!r} runs on backend {only!r} only (its constructor refuses the "
                             f"others), got backend {backend!r}")
        if backend == "generalized":
            fluid_compatibility()
        with _devices_of_this_process():
            env = envs.get_environment(name_or_env, backend=backend, **env_kwargs)
        name = name_or_env
        size_key = (name, backend, id(envs._envs[name]) if hasattr(envs, "_envs") else None,
                    repr(sorted(env_kwargs.items())))
    elif isinstance(name_or_env, envs.Env):
        if env_kwargs:
            raise ValueError(f"env_kwargs {sorted(env_kwargs)} apply to a name, not to an Env instance")
        env = name_or_env
        if getattr(env.unwrapped, "_backend", None) == "generalized":
            fluid_compatibility()
        name = type(env.unwrapped).__name__.lower()
        size_key = None
    else:
        raise TypeError(f"name_or_env must be a brax environment name or a brax.envs.Env, got {name_or_env!r}")

    uses_mjx = getattr(env.unwrapped, "_backend", backend) == "mjx"

    def physics():
        """MJX traced for several CPU devices gets a pure-JAX Cholesky (evojax_rl.tasks.cholesky says why)."""
        several_cpus = jax.default_backend() == "cpu" and jax.local_device_count() > 1
        return cholesky.routed() if uses_mjx and several_cpus else contextlib.nullcontext()

    def reset(key):
        with physics():
            state = env.reset(key)
        return TaskState(env=state, obs=state.obs, reward=jnp.zeros((), jnp.float32), done=jnp.zeros((), bool))

    def step(task_state: TaskState, action):
        with physics():
            state = env.step(task_state.env, action)
        # Some brax environments report Python floats (e.g. reward 1.0 of inverted_pendulum): make them arrays.
        return TaskState(env=state, obs=state.obs, reward=jnp.asarray(state.reward, jnp.float32),
                         done=jnp.asarray(state.done) > 0.5)

    # brax's env.observation_size runs a reset eagerly, op by op: about a thousand small XLA compiles for an
    # MJX model (over a minute for ant on a CPU). Tracing the reset for its shapes compiles nothing.
    obs_size = _OBSERVATION_SIZES.get(size_key) if size_key is not None else None
    if obs_size is None:
        observation = jax.eval_shape(env.reset, jax.random.PRNGKey(0)).obs
        if not hasattr(observation, "shape"):
            raise TypeError(f"brax environment {name!r} observes a {type(observation).__name__}, not one array: "
                            "a Task needs a flat observation vector")
        obs_size = int(observation.shape[-1])
        if size_key is not None:
            _OBSERVATION_SIZES[size_key] = obs_size
    if not isinstance(randomize, bool):
        raise ValueError(f"randomize must be True or False, got {randomize!r}")
    if not isinstance(smaller_body_bonus, bool):
        raise ValueError(f"smaller_body_bonus must be True or False, got {smaller_body_bonus!r}")
    if body is None:
        if smaller_body_bonus:
            raise ValueError("smaller_body_bonus rewards a body smaller than the default one: give body= too (e.g. "
                             "body='legs')")
        if randomize:
            raise ValueError("randomize=True draws a body per episode from a body spec: give body= too "
                             "(e.g. body='legs' or {'length:thigh_geom': (0.5, 1.5)})")
        return Task(name=name, reset=reset, step=step, obs_size=obs_size,
                    action_size=int(env.action_size), discrete=False, episode_length=episode_length)
    return _with_body(env, name, body, randomize, smaller_body_bonus, physics, obs_size, episode_length)


def _with_body(env, name: str, body, randomize: bool, smaller_body_bonus: bool, physics, obs_size: int,
               episode_length: int) -> Task:
    """The brax task whose episodes step a body of ``body``'s spec: the genome's, or one drawn per episode."""
    if env.unwrapped is not env:
        raise ValueError(f"body= needs an unwrapped brax environment (its system is the body); {name!r} is wrapped "
                         f"in {type(env).__name__}")
    spec = bodies.preset(body, name) if isinstance(body, str) else bodies.body_spec(body)
    model = bodies.make_body(env.sys, spec, name)
    # (brax's locomotion environments keep their health check's torso heights here; others have none)
    bodies.check_bounds(model, spec, env.sys.mj_model, name, getattr(env, "_healthy_z_range", None))
    if smaller_body_bonus and not any(field.startswith(("length:", "radius:")) for field in spec.names):
        raise ValueError(f"smaller_body_bonus weighs the volume of the geoms a body spec's length and radius fields "
                         f"name; the spec names none ({', '.join(spec.names)})")
    default_size = float(model.size(jax.jit(model.fields)(jnp.ones(len(spec.fields), jnp.float32)))) \
        if smaller_body_bonus else 1.0

    def start(scales, key):
        fields = model.fields(scales)
        with physics():
            state = bodies.with_system(env, model.system(fields)).reset(key)
        return TaskState(env=bodies.BodyState(state, fields), obs=state.obs, reward=jnp.zeros((), jnp.float32),
                         done=jnp.zeros((), bool))

    def reset(key):
        if randomize:   # the body from its own stream of the episode's key: the physics' draws stay the key's
            return start(model.sample(jax.random.fold_in(key, _BODY_ROLE)), key)
        return start(jnp.ones(len(spec.fields), jnp.float32), key)

    def step(task_state: TaskState, action):
        carried = task_state.env
        with physics():
            state = bodies.with_system(env, model.system(carried.model)).step(carried.physics, action)
        return TaskState(env=bodies.BodyState(state, carried.model), obs=state.obs,
                         reward=jnp.asarray(state.reward, jnp.float32), done=jnp.asarray(state.done) > 0.5)

    def smaller_body_step(task_state: TaskState, action):
        stepped = step(task_state, action)
        utility = 1.0 + jnp.log(default_size / model.size(task_state.env.model))
        return stepped._replace(reward=stepped.reward * utility)

    genome = None if randomize else TaskGenome(
        name="body", init=lambda key: model.initial(), reset=lambda x, key: start(model.scales(x), key),
        describe=lambda x: dict(zip(model.names, (float(v) for v in np.asarray(model.scales(x))))))
    task = Task(name=name, reset=reset, step=step, obs_size=obs_size, action_size=int(env.action_size),
                discrete=False, episode_length=episode_length, genome=genome)
    if not smaller_body_bonus:
        return task
    # Training sees the scaled rewards; the deployed centre is scored on the task's own (the source reports the
    # unscaled score), by the same body on the plain reward.
    return task._replace(step=smaller_body_step, evaluation=task)


# fold_in role of an episode's reset key that draws its random body
_BODY_ROLE = 7
