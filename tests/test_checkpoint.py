"""Checkpoints: atomic msgpack files; a resumed run is bitwise identical; bad files are refused unharmed."""

from __future__ import annotations

import os

import jax
import numpy as np
import pytest

from evojax_rl import checkpoint, policies, solvers, tasks
from evojax_rl.evolve import evolve, make_generation

CONFIG = {"task": "cartpole", "solver": "cma_es", "pop_size": 16}


@pytest.fixture(scope="module")
def setup():
    return tasks.make("cartpole"), policies.mlp(hidden_sizes=(8,), head=policies.argmax()), \
        solvers.cma_es(16, sigma=0.5)


def test_resume_from_a_checkpoint_is_bitwise_identical(setup, tmp_path):
    task, policy, solver = setup
    whole = evolve(task, policy, solver, generations=6, seed=1, eval_every=3, eval_episodes=4)
    saved = {}

    def save(report):
        if report["generation"] == 3:
            checkpoint.save(tmp_path / "run.ckpt", report["carry"], generation=3, config=CONFIG)
            saved["done"] = True

    evolve(task, policy, solver, generations=3, seed=1, eval_every=3, eval_episodes=4, callback=save)
    assert saved and (tmp_path / "run.ckpt").exists()
    init, _ = make_generation(task, policy, solver)
    template = jax.eval_shape(init, jax.random.PRNGKey(0))
    carry, meta = checkpoint.load(tmp_path / "run.ckpt", template, config=CONFIG)
    assert meta["generation"] == 3 and meta["format_version"] == checkpoint.FORMAT_VERSION
    resumed = evolve(task, policy, solver, generations=6, seed=1, eval_every=3, eval_episodes=4, carry=carry)
    for field in ("max_return", "mean_return", "best_fitness", "env_steps"):
        np.testing.assert_array_equal(resumed.history[field], whole.history[field][3:])
    np.testing.assert_array_equal(resumed.evaluations[-1]["mean"], whole.evaluations[-1]["mean"])
    for a, b in zip(jax.tree_util.tree_leaves(resumed.carry), jax.tree_util.tree_leaves(whole.carry)):
        np.testing.assert_array_equal(a, b)


def test_corrupt_truncated_and_mismatched_checkpoints_are_refused_without_damage(setup, tmp_path):
    task, policy, solver = setup
    init, _ = make_generation(task, policy, solver)
    carry = jax.jit(init)(jax.random.PRNGKey(0))
    path = tmp_path / "good.ckpt"
    checkpoint.save(path, carry, generation=0, config=CONFIG)
    good = path.read_bytes()

    truncated = tmp_path / "truncated.ckpt"
    truncated.write_bytes(good[: len(good) // 2])
    with pytest.raises(checkpoint.CheckpointError, match="corrupt or truncated"):
        checkpoint.load(truncated, carry, config=CONFIG)
    garbage = tmp_path / "garbage.ckpt"
    garbage.write_bytes(b"not a checkpoint at all")
    with pytest.raises(checkpoint.CheckpointError, match="corrupt or truncated|not an evojax_rl checkpoint"):
        checkpoint.load(garbage, carry, config=CONFIG)
    with pytest.raises(checkpoint.CheckpointError, match="another configuration"):
        checkpoint.load(path, carry, config={**CONFIG, "pop_size": 32})
    other_init, _ = make_generation(task, policy, solvers.openai_es(16))   # another solver: another state
    with pytest.raises(checkpoint.CheckpointError, match="does not match this run's state"):
        checkpoint.load(path, jax.eval_shape(other_init, jax.random.PRNGKey(0)), config=CONFIG)
    # any_config (a variant started from another run's state) skips only the configuration check.
    loaded, _ = checkpoint.load(path, carry, config={**CONFIG, "pop_size": 32}, any_config=True)
    leaves = zip(jax.tree_util.tree_leaves(loaded), jax.tree_util.tree_leaves(carry))
    assert all(np.array_equal(a, b) for a, b in leaves)
    with pytest.raises(checkpoint.CheckpointError, match="does not match this run's state"):
        checkpoint.load(path, jax.eval_shape(other_init, jax.random.PRNGKey(0)), any_config=True)
    with pytest.raises(checkpoint.CheckpointError, match="no checkpoint at"):
        checkpoint.load(tmp_path / "missing.ckpt", carry, config=CONFIG)
    assert path.read_bytes() == good, "loading must never modify a checkpoint"


def test_save_is_atomic_and_leaves_no_temporary_files(setup, tmp_path, monkeypatch):
    task, policy, solver = setup
    init, _ = make_generation(task, policy, solver)
    carry = jax.jit(init)(jax.random.PRNGKey(0))
    path = tmp_path / "run.ckpt"
    checkpoint.save(path, carry, generation=0, config=CONFIG)
    good = path.read_bytes()

    def crash(*args, **kwargs):
        raise KeyboardInterrupt("interrupted during the rename")

    monkeypatch.setattr(os, "replace", crash)
    with pytest.raises(KeyboardInterrupt):
        checkpoint.save(path, carry, generation=5, config=CONFIG)
    assert path.read_bytes() == good                      # the old checkpoint is intact
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.ckpt"]
    assert checkpoint.read_metadata(path)["generation"] == 0
