"""evojax-rl render: a GIF for classic control, the brax viewer page for brax tasks."""

from __future__ import annotations

import os

import jax
import pytest

from evojax_rl import config as config_lib
from evojax_rl import rundir, runner
from evojax_rl.cli import main

pytest.importorskip("matplotlib")

BASE = {"hidden": [4], "generations": 2, "eval_every": 2, "eval_episodes": 2, "pop_size": 8}
BRAX = {"task": "inverted_pendulum", "backend": "spring", "episode_length": 50, "solver": "cma_es"}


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


def test_classic_control_replay_is_an_animated_gif(tmp_path, capsys):
    from PIL import Image

    run_dir = str(tmp_path / "cartpole")
    at_its_start(run_dir, task="cartpole", solver="cma_es", episode_length=20)    # the replay's length too
    assert main(["render", run_dir]) == 0
    out = capsys.readouterr().out
    steps = int(out.split("replayed one episode of ")[1].split(" steps")[0])
    assert 1 <= steps <= 20
    image = Image.open(os.path.join(run_dir, "replay.gif"))
    assert image.format == "GIF" and image.n_frames == steps // 2 + 1     # every second step is drawn


def assert_viewer_page(run_dir):
    assert main(["render", run_dir]) == 0
    with open(os.path.join(run_dir, "replay.html")) as file:
        page = file.read()
    assert page.lstrip().lower().startswith("<!doctype html>") and "Brax visualizer" in page and "viewer.js" in page
    assert "new Viewer(domElement, system)" in page and len(page) > 4_000   # system and trajectory embedded


def test_brax_replay_is_the_viewer_page(tmp_path):
    run_dir = str(tmp_path / "pendulum")
    at_its_start(run_dir, **BRAX)
    assert_viewer_page(run_dir)


@pytest.mark.slow
def test_brax_replay_of_a_trained_run_is_the_viewer_page(tmp_path):
    """The test above on a run that train wrote (its two brax programs compiled too, ~45 s here)."""
    run_dir = str(tmp_path / "pendulum")
    train(run_dir, **BRAX)
    assert_viewer_page(run_dir)


def test_function_tasks_have_no_replay(tmp_path):
    run_dir = str(tmp_path / "sphere")
    at_its_start(run_dir, task="function:sphere", solver="cma_es", normalize_obs=False)
    with pytest.raises(SystemExit, match="no replay for task 'function:sphere'"):
        main(["render", run_dir])
