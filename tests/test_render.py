"""evojax-rl render: a GIF for classic control, the brax viewer page for brax tasks."""

from __future__ import annotations

import os

import pytest

from evojax_rl import runner
from evojax_rl.cli import main

pytest.importorskip("matplotlib")


def train(run_dir, **config):
    runner.train({"hidden": [8], "generations": 2, "eval_every": 2, "eval_episodes": 2, "pop_size": 8,
                  **config}, run_dir, log=lambda line: None)


def test_classic_control_replay_is_an_animated_gif(tmp_path, capsys):
    from PIL import Image

    run_dir = str(tmp_path / "cartpole")
    train(run_dir, task="cartpole", solver="cma_es")
    assert main(["render", run_dir]) == 0
    out = capsys.readouterr().out
    steps = int(out.split("replayed one episode of ")[1].split(" steps")[0])
    image = Image.open(os.path.join(run_dir, "replay.gif"))
    assert image.format == "GIF" and image.n_frames == steps // 2 + 1     # every second step is drawn


def test_brax_replay_is_the_viewer_page(tmp_path):
    run_dir = str(tmp_path / "pendulum")
    train(run_dir, task="inverted_pendulum", backend="spring", episode_length=50, solver="cma_es")
    assert main(["render", run_dir]) == 0
    with open(os.path.join(run_dir, "replay.html")) as file:
        page = file.read()
    assert page.lstrip().lower().startswith("<!doctype html>") and "Brax visualizer" in page and "viewer.js" in page
    assert "new Viewer(domElement, system)" in page and len(page) > 4_000   # system and trajectory embedded


def test_function_tasks_have_no_replay(tmp_path):
    run_dir = str(tmp_path / "sphere")
    train(run_dir, task="function:sphere", solver="cma_es", normalize_obs=False)
    with pytest.raises(SystemExit, match="no replay for task 'function:sphere'"):
        main(["render", run_dir])
