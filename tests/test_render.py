"""evojax-rl render: GIF or MP4 for classic control (Pillow), the brax viewer page, or a brax GIF or MP4 drawn
offline by MuJoCo's renderer (through a fake renderer where this machine has no OpenGL for MuJoCo)."""

from __future__ import annotations

import os
import sys
import warnings

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from evojax_rl import config as config_lib
from evojax_rl import render, rundir, runner
from evojax_rl.cli import main

BASE = {"hidden": [4], "generations": 2, "eval_every": 2, "eval_episodes": 2, "pop_size": 8}
BRAX = {"task": "inverted_pendulum", "backend": "spring", "episode_length": 50, "solver": "cma_es"}
CARTPOLE = {"task": "cartpole", "solver": "cma_es", "episode_length": 20}      # the replay's length too
MP4_MISSING = ('evojax-rl: error: --format mp4 needs imageio and imageio-ffmpeg, an optional extra: pip install '
               '"evojax_rl[render]"')


def train(run_dir, **config):
    runner.train({**BASE, **config}, run_dir, log=lambda line: None)


def at_its_start(run_dir, **values):
    """RUN_DIR as a run of this config leaves it before its first generation, with the initial carry as its
    checkpoint (config.json and the checkpoint written by evojax_rl.rundir, as train writes them): what render
    reads, without compiling the run's generation and evaluation (two brax programs, ~25 s here). Render on
    directories that train wrote: the slow test below, and a sweep's in tests/test_run_errors.py."""
    config = config_lib.resolve({**BASE, **values})
    prepared = runner.prepare(config)
    carry = jax.jit(prepared.init)(jax.random.PRNGKey(config.seed))
    rundir.create(run_dir, config.to_dict(), {"device": "cpu"}, config.seed_list, config.sweep)
    rundir.save_checkpoint(run_dir, carry, generation=0, identity=config_lib.identity(config), wall_seconds=0.0)
    return prepared, carry


def replayed_steps(out: str) -> int:
    return int(out.split("replayed one episode of ")[1].split(" steps")[0])


def read_mp4(path: str) -> tuple[list[np.ndarray], float]:
    """The frames of an MP4 decoded by ffmpeg, and its frame rate."""
    import imageio.v2 as imageio

    with warnings.catch_warnings():     # ffmpeg starts with fork + exec: JAX's fork warning does not apply
        warnings.filterwarnings("ignore", r"os\.fork\(\) was called", RuntimeWarning)
        with imageio.get_reader(path, format="FFMPEG") as reader:
            return [frame for frame in reader], reader.get_meta_data()["fps"]


@pytest.fixture(scope="module")
def cartpole(tmp_path_factory):
    run_dir = str(tmp_path_factory.mktemp("cartpole") / "run")
    at_its_start(run_dir, **CARTPOLE)
    return run_dir


@pytest.fixture(scope="module")
def pendulum(tmp_path_factory):
    """A brax run directory, and the episode that render replays from it (seed 0, the centre)."""
    run_dir = str(tmp_path_factory.mktemp("pendulum") / "run")
    prepared, carry = at_its_start(run_dir, **BRAX)
    states, steps, _ = render.record_episode(prepared.task, prepared.policy,
                                             prepared.solver.center(carry.solver_state), carry.obs_stats,
                                             jax.random.PRNGKey(0), prepared.rollout)
    return run_dir, states, steps


def test_classic_control_replay_is_an_animated_gif(cartpole, capsys):
    from PIL import Image

    assert main(["render", cartpole]) == 0
    steps = replayed_steps(capsys.readouterr().out)
    assert 1 <= steps <= 20
    image = Image.open(os.path.join(cartpole, "replay.gif"))
    assert image.format == "GIF" and image.n_frames == steps // 2 + 1     # every second step is drawn
    assert image.size == render.CLASSIC_SIZE == (480, 336) and image.info["duration"] == 40      # 25 frames/s
    first = np.asarray(image.convert("RGB"))
    image.seek(image.n_frames - 1)
    last = np.asarray(image.convert("RGB"))
    assert (first != last).any()                                     # the pole moved (and the title's step)


def test_classic_control_replay_as_mp4(cartpole, capsys):
    pytest.importorskip("imageio_ffmpeg")
    assert main(["render", cartpole, "--format", "mp4"]) == 0
    out = capsys.readouterr().out
    path = os.path.join(cartpole, "replay.mp4")
    assert out.rstrip().endswith(f"wrote {path}")
    frames, fps = read_mp4(path)
    assert len(frames) == replayed_steps(out) // 2 + 1 and frames[0].shape == (336, 480, 3) and fps == 25


def test_render_refuses_unknown_formats_and_html_for_classic_control(cartpole):
    with pytest.raises(SystemExit) as refused:
        main(["render", cartpole, "--format", "png"])
    assert str(refused.value) == "evojax-rl: error: --format must be one of html, gif, mp4, got 'png'"
    with pytest.raises(SystemExit) as refused:
        main(["render", cartpole, "--format", "html"])
    assert str(refused.value) == ("evojax-rl: error: --format html is brax's viewer page, for brax tasks; task "
                                  "'cartpole' is classic control: choose --format gif or --format mp4")


def test_mp4_without_imageio_names_the_extra(cartpole, monkeypatch):
    monkeypatch.setitem(sys.modules, "imageio", None)        # `import imageio` raises ImportError
    monkeypatch.setitem(sys.modules, "imageio.v2", None)
    with pytest.raises(SystemExit) as refused:
        main(["render", cartpole, "--format", "mp4"])
    assert str(refused.value).startswith(MP4_MISSING + " (")


def assert_viewer_page(run_dir):
    assert main(["render", run_dir]) == 0
    with open(os.path.join(run_dir, "replay.html")) as file:
        page = file.read()
    assert page.lstrip().lower().startswith("<!doctype html>") and "Brax visualizer" in page and "viewer.js" in page
    assert "new Viewer(domElement, system)" in page and len(page) > 4_000   # system and trajectory embedded


def test_brax_replay_is_the_viewer_page(pendulum):
    assert_viewer_page(pendulum[0])


@pytest.mark.slow
def test_brax_replay_of_a_trained_run_is_the_viewer_page(tmp_path):
    """The test above on a run that train wrote (its two brax programs compiled too, ~45 s here)."""
    run_dir = str(tmp_path / "pendulum")
    train(run_dir, **BRAX)
    assert_viewer_page(run_dir)


class FakeRenderer:
    """Stands for MuJoCo's renderer: frame i is filled with grey level i, and the call is kept."""

    def __init__(self):
        self.calls = []

    def __call__(self, mj_model, qpos, *, width, height, camera):
        self.calls.append({"nq": mj_model.nq, "qpos": np.array(qpos), "size": (width, height), "camera": camera})
        return np.repeat(np.arange(len(qpos), dtype=np.uint8)[:, None, None, None] * 3, height * width * 3
                         ).reshape(len(qpos), height, width, 3)


def test_brax_gif_and_mp4_are_the_episode_frame_by_frame(pendulum, monkeypatch, capsys):
    from PIL import Image

    run_dir, states, steps = pendulum
    fake = FakeRenderer()
    monkeypatch.setattr(render, "mujoco_frames", fake)
    assert main(["render", run_dir, "--format", "gif"]) == 0
    assert replayed_steps(capsys.readouterr().out) == steps
    (call,) = fake.calls
    assert call["nq"] == 2 and call["size"] == (320, 240) and call["camera"] is None   # cart slide, pole hinge
    np.testing.assert_allclose(call["qpos"], np.asarray(states.env.pipeline_state.q)[: steps + 1])
    image = Image.open(os.path.join(run_dir, "replay.gif"))
    assert image.n_frames == steps + 1 and image.size == (320, 240)
    assert image.info["duration"] == 20                # real time: inverted_pendulum's dt on spring is 0.02 s
    image.seek(steps)
    assert np.asarray(image.convert("RGB"))[0, 0, 0] == 3 * steps   # the last frame is the last state's

    pytest.importorskip("imageio_ffmpeg")
    assert main(["render", run_dir, "--format", "mp4"]) == 0
    frames, fps = read_mp4(os.path.join(run_dir, "replay.mp4"))
    assert len(frames) == steps + 1 and frames[0].shape == (240, 320, 3) and fps == 50
    assert abs(int(frames[-1].mean()) - 3 * steps) <= 2            # H.264 is lossy, barely on a flat frame


def test_brax_qpos_places_mujocos_bodies_where_the_pipeline_has_them():
    """The conversion the renderer sees: MuJoCo's kinematics on brax's q put each body where brax's pipeline
    state says its link is (the generalized pipeline, whose links are the kinematics of q; spring's and
    positional's joints are soft, their links a few cm off q's kinematics; mjx's q is MuJoCo's own qpos)."""
    import types

    import mujoco
    from brax import envs

    env = envs.get_environment("inverted_pendulum", backend="generalized")
    init = jax.jit(env.pipeline_init)
    model, data = env.sys.mj_model, mujoco.MjData(env.sys.mj_model)
    for q in ([0.0, 0.0], [0.4, 0.9], [-0.7, -2.0]):            # cart slide (m), pole hinge (rad)
        state = init(jnp.asarray(q), jnp.zeros(2))
        qpos = render.brax_qpos(types.SimpleNamespace(env=types.SimpleNamespace(pipeline_state=state)))
        assert qpos.shape == (model.nq,) == (2,) and qpos.dtype == np.float64
        data.qpos[:] = qpos
        mujoco.mj_kinematics(model, data)
        np.testing.assert_allclose(data.xpos[1:], np.asarray(state.x.pos), atol=1e-6)
        np.testing.assert_allclose(data.xquat[1:], np.asarray(state.x.rot), atol=1e-6)


def failing_child(tmp_path, monkeypatch):
    """A renderer child that fails on every backend, saying which: as a machine without OpenGL's would."""
    script = tmp_path / "child.py"
    script.write_text("import os, sys\nprint('mujoco prints this first', file=sys.stderr)\n"
                      "print(f\"ImportError: no OpenGL for {os.environ['MUJOCO_GL']} "
                      "({os.environ['PYOPENGL_PLATFORM']})\", file=sys.stderr)\nsys.exit(1)\n")
    monkeypatch.setattr(render, "_FRAMES_SCRIPT", str(script))


def test_without_opengl_the_error_names_each_backend_tried_and_what_to_install(pendulum, tmp_path, monkeypatch):
    failing_child(tmp_path, monkeypatch)
    monkeypatch.delenv("MUJOCO_GL", raising=False)
    with pytest.raises(SystemExit) as refused:
        main(["render", pendulum[0], "--format", "gif"])
    assert str(refused.value) == (
        "evojax-rl: error: MuJoCo could not render offline (MUJOCO_GL tried: osmesa, egl): MUJOCO_GL=osmesa: "
        "ImportError: no OpenGL for osmesa (osmesa); MUJOCO_GL=egl: ImportError: no OpenGL for egl (egl). Install "
        "an OpenGL for one of them: OSMesa (software, any machine): apt-get install libosmesa6; EGL: a GPU "
        "driver's libEGL, or Mesa's software one: apt-get install libegl1 libgl1-mesa-dri; or set MUJOCO_GL to a "
        "backend that works here. --format html needs no OpenGL (brax's viewer page)")


def test_the_backends_tried_follow_mujoco_gl_and_the_device(monkeypatch):
    monkeypatch.setenv("MUJOCO_GL", "EGL ")
    assert render.gl_backends() == ("egl",)                         # the one asked for, and only it
    monkeypatch.delenv("MUJOCO_GL")
    assert render.gl_backends() == ("osmesa", "egl")                # this CPU
    monkeypatch.setattr(jax, "default_backend", lambda: "gpu")
    assert render.gl_backends() == ("egl", "osmesa")


def test_mujoco_renders_the_episode_offline_where_this_machine_has_an_opengl(pendulum):
    """The real renderer (the child process on MUJOCO_GL's backends); skipped, saying why, where none works."""
    from brax import envs

    _, states, steps = pendulum
    model = envs.get_environment("inverted_pendulum", backend="spring").sys.mj_model
    qpos = render.brax_qpos(states, steps)[[0, steps]]
    try:
        frames = render.mujoco_frames(model, qpos, width=64, height=48)
    except render.RenderError as error:
        pytest.skip(str(error))
    assert frames.shape == (2, 48, 64, 3) and frames.dtype == np.uint8
    assert frames.std() > 5 and (frames[0] != frames[1]).any()      # a scene, and the pole moved


def test_function_tasks_have_no_replay(tmp_path):
    run_dir = str(tmp_path / "sphere")
    at_its_start(run_dir, task="function:sphere", solver="cma_es", normalize_obs=False)
    with pytest.raises(SystemExit, match="no replay for task 'function:sphere'"):
        main(["render", run_dir])
