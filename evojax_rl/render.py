"""Replays of a deployed policy, for a person to look at (``evojax-rl render RUN_DIR --format FORMAT``).

- brax tasks: ``html`` (the default) is brax's viewer page (:func:`brax_html`), which loads its scripts from
  brax's CDN; ``gif`` and ``mp4`` are drawn offline by MuJoCo's own renderer (:func:`brax_video`), on the
  OpenGL backend that ``MUJOCO_GL`` names (EGL on a GPU machine, OSMesa on a CPU-only one; both are tried when
  it is unset);
- classic control: ``gif`` (the default) or ``mp4``, drawn with Pillow (:func:`classic_video`).

GIFs need nothing beyond the core dependencies (Pillow comes with brax); MP4s are encoded by imageio's ffmpeg
plugin, an optional extra: ``pip install "evojax_rl[render]"``.

A replay records one episode's states, which the training rollout never does (it streams): this runs
outside the compiled generation, once, for a person to look at.
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
import tempfile
import warnings
from typing import Callable, Iterable

import jax
import jax.numpy as jnp
import numpy as np

from evojax_rl import normalize
from evojax_rl.policies.base import Policy
from evojax_rl.rollout import RolloutConfig, policy_observation, rollout_config
from evojax_rl.tasks.base import Task, policy_params, reset_candidate

CLASSIC_DRAWN = ("cartpole", "cartpole_swingup", "pendulum", "acrobot", "mountain_car_continuous")
FORMATS = ("html", "gif", "mp4")          # what `evojax-rl render --format` writes; html for brax tasks only
VIDEO_FORMATS = ("gif", "mp4")
GL_BACKENDS = ("egl", "osmesa")           # the MUJOCO_GL values tried for an offline brax replay
MP4_EXTRA = 'pip install "evojax_rl[render]"'
GL_INSTALL = ("OSMesa (software, any machine): apt-get install libosmesa6; EGL: a GPU driver's libEGL, or "
              "Mesa's software one: apt-get install libegl1 libgl1-mesa-dri")


class RenderError(RuntimeError):
    """MuJoCo could not render offline on any OpenGL backend tried (the message says which and why)."""


def episode_recorder(task: Task, policy: Policy, obs_stats: normalize.RunningStats,
                     rollout: RolloutConfig | None = None, **fields):
    """A jitted ``record(params, key) -> (states [T+1] stacked TaskStates, episode length, return)``: one
    compiled program for any number of recordings (:func:`record_episode` records one)."""
    rollout = rollout_config(rollout, **fields)
    length = rollout.length(task)
    shift, scale = normalize.standardizer(obs_stats)

    @jax.jit
    def run(params, key):
        own = policy_params(task, params)   # the policy's part of a candidate whose task simulates the rest (a body)
        reset_key, policy_key = jax.random.split(key)
        state = reset_candidate(task, params, reset_key)

        def step(carry, t):
            state, policy_carry, done = carry
            obs = policy_observation(state.obs, shift, scale, rollout)
            action, policy_carry = policy.apply(own, obs, policy_carry, jax.random.fold_in(policy_key, t))
            new_state = task.step(state, action)
            reward = jnp.where(done, 0.0, new_state.reward)
            return (new_state, policy_carry, done | new_state.done), (new_state, reward, done)

        _, (states, rewards, was_done) = jax.lax.scan(
            step, (state, policy.initial_carry(own), jnp.zeros((), bool)), jnp.arange(length))
        first = jax.tree_util.tree_map(lambda leaf: leaf[None], state)
        states = jax.tree_util.tree_map(lambda a, b: jnp.concatenate([a, b]), first, states)
        return states, jnp.sum(~was_done), jnp.sum(rewards)

    return run


def record_episode(task: Task, policy: Policy, params, obs_stats: normalize.RunningStats, key: jax.Array,
                   rollout: RolloutConfig | None = None, **fields):
    """Runs one episode and returns ``(states [T+1] stacked TaskStates, episode length, return)``.

    ``rollout`` (and ``fields``, :class:`~evojax_rl.rollout.RolloutConfig` fields) gives the episode length
    and the observation normalisation, as in training: the policy sees what the rollout would show it."""
    states, steps, total = episode_recorder(task, policy, obs_stats, rollout, **fields)(params, key)
    return states, int(steps), float(total)


def brax_html(env_name: str, backend: str, states) -> str:
    """The brax viewer page for the recorded states (it loads brax's viewer script from its CDN)."""
    from brax import envs
    from brax.io import html

    from evojax_rl.tasks import bodies

    env = envs.get_environment(env_name, backend=backend)
    count = jax.tree_util.tree_leaves(states.env.pipeline_state)[0].shape[0]
    pipeline = [jax.tree_util.tree_map(lambda leaf, i=i: leaf[i], states.env.pipeline_state) for i in range(count)]
    body = bodies.episode_body(states.env)     # a body in the genome: the page draws the episode's own
    system = env.sys if body is None else env.sys.replace(**body)
    return html.render(system.tree_replace({"opt.timestep": env.dt}), pipeline)


# ---------------------------------------------------------------------------------------------------------
# Writing frames
# ---------------------------------------------------------------------------------------------------------


def video_format(path: str, fmt: str | None = None) -> str:
    """``fmt``, or the one ``path``'s extension names; a ValueError names the allowed ones otherwise."""
    fmt = os.path.splitext(path)[1].lstrip(".").lower() if fmt is None else fmt
    if fmt not in VIDEO_FORMATS:
        raise ValueError(f"video format must be one of {', '.join(VIDEO_FORMATS)}, got {fmt!r} (for {path})")
    return fmt


def write_video(frames: Iterable, path: str, fps: float, fmt: str | None = None) -> int:
    """Writes ``frames`` to ``path`` as an animated GIF (Pillow) or an H.264 MP4 (imageio-ffmpeg); returns how
    many frames were written.

    Args:
      frames: PIL images or uint8 arrays of shape ``[height, width, 3]``, all of one size; an MP4's width and
        height should be multiples of 16 (ffmpeg's macro blocks; imageio pads them otherwise, with a warning).
      path: the file to write.
      fps: frames per second (a GIF stores each frame's duration in whole milliseconds).
      fmt: ``"gif"`` or ``"mp4"``; default: ``path``'s extension.

    Raises:
      ImportError: for an MP4 when imageio or imageio-ffmpeg is missing, naming the extra that installs them.
    """
    from PIL import Image

    fmt = video_format(path, fmt)
    if fmt == "mp4":
        try:
            import imageio.v2 as imageio
            import imageio_ffmpeg  # noqa: F401 - imageio's FFMPEG plugin needs it; say so before encoding
        except ImportError as error:
            raise ImportError(f"--format mp4 needs imageio and imageio-ffmpeg, an optional extra: {MP4_EXTRA} "
                              f"({error})") from error
        count = 0
        with warnings.catch_warnings():
            # imageio-ffmpeg starts ffmpeg with a preexec_fn, i.e. fork then exec: JAX warns of forking a
            # multithreaded process, which matters only for a child that goes on running Python.
            warnings.filterwarnings("ignore", r"os\.fork\(\) was called", RuntimeWarning)
            with imageio.get_writer(path, format="FFMPEG", mode="I", fps=fps, codec="libx264",
                                    macro_block_size=16, ffmpeg_log_level="error") as writer:
                for frame in frames:
                    writer.append_data(np.asarray(frame.convert("RGB") if isinstance(frame, Image.Image) else frame))
                    count += 1
        return count
    images = [frame if isinstance(frame, Image.Image) else Image.fromarray(np.asarray(frame, np.uint8))
              for frame in frames]
    if not images:
        raise ValueError(f"no frames to write to {path}")
    images[0].save(path, format="GIF", save_all=True, append_images=images[1:], duration=round(1000 / fps), loop=0)
    return len(images)


# ---------------------------------------------------------------------------------------------------------
# Classic control: drawn with Pillow
# ---------------------------------------------------------------------------------------------------------

CLASSIC_SIZE = (480, 336)        # width, height of a classic-control frame (multiples of 16, for MP4)
CLASSIC_FPS = 25
_LIMITS = {"cartpole": ((-2.6, 2.6), (-0.3, 1.3)), "cartpole_swingup": ((-2.6, 2.6), (-0.8, 0.8)),
           "pendulum": ((-1.2, 1.2), (-1.2, 1.2)), "acrobot": ((-2.2, 2.2), (-2.2, 2.2)),
           "mountain_car_continuous": ((-1.25, 0.65), (-0.05, 1.1))}
# A palette of six colours (white background, black text, greys, then matplotlib's first two line colours):
# frames drawn as palette images are written to a GIF as they are, with no colour quantisation.
_PALETTE = [255, 255, 255, 0, 0, 0, 128, 128, 128, 210, 210, 210, 31, 119, 180, 255, 127, 14]
_WHITE, _BLACK, _GREY, _LIGHT, _COLOURS = 0, 1, 2, 3, (4, 5)
_TITLE_HEIGHT, _MARGIN = 24, 12


def _positions(name: str, env) -> list[tuple[np.ndarray, np.ndarray]]:
    """Line segments (xs, ys) that draw one classic-control state."""
    if name in ("cartpole", "cartpole_swingup"):
        x, theta = float(env.x), float(env.theta)
        pole = 1.0 if name == "cartpole" else 0.6
        cart = (np.array([x - 0.25, x + 0.25, x + 0.25, x - 0.25, x - 0.25]), np.array([-0.1, -0.1, 0.1, 0.1, -0.1]))
        return [cart, (np.array([x, x + pole * math.sin(theta)]), np.array([0.0, pole * math.cos(theta)]))]
    if name == "pendulum":
        theta = float(env.theta)
        return [(np.array([0.0, -math.sin(theta)]), np.array([0.0, math.cos(theta)]))]
    if name == "acrobot":
        t1, t2 = float(env.theta1), float(env.theta2)
        p1 = (math.sin(t1), -math.cos(t1))
        p2 = (p1[0] + math.sin(t1 + t2), p1[1] - math.cos(t1 + t2))
        return [(np.array([0.0, p1[0], p2[0]]), np.array([0.0, p1[1], p2[1]]))]
    position = float(env.position)
    return [(np.array([position]), np.array([0.45 * math.sin(3 * position) + 0.55]))]


def _font():
    from PIL import ImageFont

    try:
        return ImageFont.load_default(size=14)
    except (TypeError, OSError):     # an older Pillow, or one without FreeType: the small bitmap font
        return ImageFont.load_default()


def classic_frames(name: str, states, steps: int, *, every: int = 2) -> list:
    """The recorded classic-control episode drawn as palette (``"P"``) PIL images, one per ``every`` steps.

    Args:
      name: a task of :data:`CLASSIC_DRAWN`.
      states: the stacked ``TaskState`` of :func:`record_episode` ([T+1] leaves, T >= ``steps``).
      steps: the episode's length; frames show steps ``0, every, 2 * every, ...`` up to ``steps``.
      every: draw every ``every``-th step (default 2: at 25 frames/s a cartpole replay runs in real time).

    Returns:
      ``steps // every + 1`` images of :data:`CLASSIC_SIZE` (480 x 336 pixels): the system, its track or
      hill, and a title with the task and step.
    """
    from PIL import Image, ImageDraw

    if name not in CLASSIC_DRAWN:
        raise ValueError(f"no drawing for task {name!r}; classic tasks drawn: {', '.join(CLASSIC_DRAWN)}")
    if isinstance(every, bool) or not isinstance(every, int) or every < 1:
        raise ValueError(f"every must be an int >= 1, got {every!r}")
    env = jax.device_get(states.env)         # once: indexing device arrays per frame dominated the old drawing
    width, height = CLASSIC_SIZE
    (x0, x1), (y0, y1) = _LIMITS[name]
    scale = min((width - 2 * _MARGIN) / (x1 - x0), (height - _TITLE_HEIGHT - 2 * _MARGIN) / (y1 - y0))
    left = (width - scale * (x1 - x0)) / 2
    bottom = _TITLE_HEIGHT + (height - _TITLE_HEIGHT + scale * (y1 - y0)) / 2

    def pixels(xs, ys):
        us, vs = left + (np.asarray(xs) - x0) * scale, bottom - (np.asarray(ys) - y0) * scale
        return list(zip(us.tolist(), vs.tolist()))

    background = Image.new("P", CLASSIC_SIZE, _WHITE)
    background.putpalette(_PALETTE)
    draw = ImageDraw.Draw(background)
    draw.rectangle([*pixels([x0], [y1])[0], *pixels([x1], [y0])[0]], outline=_LIGHT)     # the axes' box
    if name == "mountain_car_continuous":
        hill = np.linspace(-1.2, 0.6, 100)
        draw.line(pixels(hill, 0.45 * np.sin(3 * hill) + 0.55), fill=_GREY, width=2)
    font = _font()
    frames = []
    for step in range(0, steps + 1, every):
        image = background.copy()
        draw = ImageDraw.Draw(image)
        state = jax.tree_util.tree_map(lambda leaf: leaf[step], env)
        for index, (xs, ys) in enumerate(_positions(name, state)):
            points, colour = pixels(xs, ys), _COLOURS[index % len(_COLOURS)]
            if len(points) > 1:
                draw.line(points, fill=colour, width=4, joint="curve")
            for u, v in points:
                draw.ellipse([u - 5, v - 5, u + 5, v + 5], fill=colour)
        draw.text((_MARGIN, 4), f"{name}: step {step}", fill=_BLACK, font=font)
        frames.append(image)
    return frames


def classic_video(name: str, states, steps: int, path: str, *, fmt: str | None = None, every: int = 2,
                  fps: float = CLASSIC_FPS) -> int:
    """Draws the recorded classic-control episode (:func:`classic_frames`) into a GIF or MP4 at ``path``
    (``fmt``: ``"gif"`` or ``"mp4"``, default from the extension) at ``fps`` frames per second (default 25);
    returns the number of frames, ``steps // every + 1``."""
    fmt = video_format(path, fmt)
    return write_video(classic_frames(name, states, steps, every=every), path, fps, fmt)


def classic_gif(name: str, states, steps: int, path: str, *, every: int = 2) -> None:
    """Draws the recorded classic-control episode into an animated GIF at ``path`` (:func:`classic_video`)."""
    classic_video(name, states, steps, path, fmt="gif", every=every)


# ---------------------------------------------------------------------------------------------------------
# Brax: MuJoCo's renderer, offline
# ---------------------------------------------------------------------------------------------------------

_FRAMES_SCRIPT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "_mujoco_frames.py")


def brax_qpos(states, steps: int | None = None) -> np.ndarray:
    """MuJoCo ``qpos`` of a recorded brax episode: ``[steps + 1, nq]`` float64 (all ``T + 1`` states when
    ``steps`` is None).

    Every brax pipeline (mjx, generalized, positional, spring) holds the generalized coordinates of the
    system's MjModel in ``pipeline_state.q``, in ``qpos``'s layout (``sys.q_size() == mj_model.nq``): a
    free joint's position and quaternion, then each hinge's or slide's angle or offset."""
    q = np.asarray(jax.device_get(states.env.pipeline_state.q), np.float64)
    return q if steps is None else q[: steps + 1]


def gl_backends() -> tuple[str, ...]:
    """The ``MUJOCO_GL`` backends to try, in order: only the one ``MUJOCO_GL`` names when it is set; else EGL
    then OSMesa where JAX runs on a GPU, OSMesa then EGL elsewhere (EGL also renders in software with Mesa)."""
    chosen = os.environ.get("MUJOCO_GL", "").strip().lower()
    if chosen:
        return (chosen,)
    return GL_BACKENDS if jax.default_backend() == "gpu" else tuple(reversed(GL_BACKENDS))


def default_camera(mj_model) -> str:
    """The model's ``track`` camera (brax's locomotion models have one that follows the body) or ``"-1"``,
    MuJoCo's free camera."""
    import mujoco

    return "track" if mujoco.mj_name2id(mj_model, mujoco.mjtObj.mjOBJ_CAMERA, "track") >= 0 else "-1"


def mujoco_frames(mj_model, qpos: np.ndarray, *, width: int = 320, height: int = 240, camera: str | None = None,
                  backends: tuple[str, ...] | None = None) -> np.ndarray:
    """MuJoCo's renderer on each ``qpos`` row: ``[T, height, width, 3]`` uint8 frames.

    MuJoCo reads ``MUJOCO_GL`` when ``mujoco`` is imported, which brax did long before; so the frames are
    rendered in a child process (evojax_rl/_mujoco_frames.py, which imports mujoco and numpy only) with
    ``MUJOCO_GL`` (and PyOpenGL's ``PYOPENGL_PLATFORM``) set, one backend after the other until one works.

    Args:
      mj_model: the ``mujoco.MjModel`` (a brax system's ``sys.mj_model``).
      qpos: ``[T, nq]`` positions (:func:`brax_qpos`).
      width, height: pixels (default 320 x 240; at most the model's offscreen buffer, 640 x 480 by default).
      camera: a camera name, or ``"-1"`` for the free camera; default :func:`default_camera`.
      backends: the ``MUJOCO_GL`` values to try; default :func:`gl_backends`.

    Raises:
      RenderError: no backend could render; it names each one tried with its error, and what to install.
    """
    import mujoco

    qpos = np.asarray(qpos, np.float64)
    if qpos.ndim != 2 or qpos.shape[1] != mj_model.nq:
        raise ValueError(f"qpos must have shape [T, nq] = [T, {mj_model.nq}], got {list(qpos.shape)}")
    backends = gl_backends() if backends is None else tuple(backends)
    camera = default_camera(mj_model) if camera is None else str(camera)
    failures = []
    with tempfile.TemporaryDirectory(prefix="evojax_rl_frames_") as work:
        mujoco.mj_saveModel(mj_model, os.path.join(work, "model.mjb"), None)
        np.save(os.path.join(work, "qpos.npy"), qpos)
        for backend in backends:
            env = {**os.environ, "MUJOCO_GL": backend}
            if backend in GL_BACKENDS:
                env["PYOPENGL_PLATFORM"] = backend
            done = subprocess.run([sys.executable, "-P", _FRAMES_SCRIPT, work, camera, str(width), str(height)],
                                  env=env, capture_output=True, text=True)
            if done.returncode == 0:
                return np.load(os.path.join(work, "frames.npy"))
            said = [line for line in done.stderr.splitlines() if line.strip()]    # the child's last line says why
            why = said[-1].rstrip(".") if said else f"exit status {done.returncode}"
            failures.append(f"MUJOCO_GL={backend}: {why}")
    raise RenderError(f"MuJoCo could not render offline (MUJOCO_GL tried: {', '.join(backends)}): "
                      + "; ".join(failures) + f". Install an OpenGL for one of them: {GL_INSTALL}; or set MUJOCO_GL "
                      "to a backend that works here. --format html needs no OpenGL (brax's viewer page)")


def brax_video(env_name: str, backend: str, states, steps: int, path: str, *, fmt: str | None = None,
               width: int = 320, height: int = 240, camera: str | None = None,
               frames: Callable[..., np.ndarray] | None = None) -> int:
    """Renders a recorded brax episode offline into a GIF or MP4 at ``path``; returns the number of frames,
    ``steps + 1`` (the reset state, then every step).

    Args:
      env_name, backend: the brax environment and pipeline the episode ran on (its MjModel and ``dt``).
      states: the stacked ``TaskState`` of :func:`record_episode`; steps: the episode's length.
      path, fmt: the file, and ``"gif"`` or ``"mp4"`` (default: the extension).
      width, height, camera: as in :func:`mujoco_frames`.
      frames: what renders ``(mj_model, qpos, width=, height=, camera=)`` into ``[T, height, width, 3]`` uint8
        (default :func:`mujoco_frames`; the tests pass a fake one).

    The video plays in real time: ``1 / env.dt`` frames per second (inverted_pendulum: 25 on mjx, 50 on
    spring; ant: 20).
    """
    from brax import envs

    fmt = video_format(path, fmt)
    from evojax_rl.tasks import bodies

    env = envs.get_environment(env_name, backend=backend)
    frames = mujoco_frames if frames is None else frames
    body = bodies.episode_body(states.env)     # a body in the genome: the video draws the episode's own
    mj_model = env.sys.mj_model if body is None else bodies.mj_model_with(env.sys.mj_model, body)
    drawn = frames(mj_model, brax_qpos(states, steps), width=width, height=height, camera=camera)
    return write_video(drawn, path, round(1.0 / float(env.dt), 3), fmt)     # dt is float32: 25.0000006 otherwise
