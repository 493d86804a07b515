"""evojax_rl.load: a run directory's policy acts as in training; its actions reproduce `evojax-rl eval`."""

from __future__ import annotations

import json
import os
import re
import shutil

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import evojax_rl
from evojax_rl.cli import main
from evojax_rl.evolve import ROLE_RESET

FIXTURES = os.path.join(os.path.dirname(__file__), "fixtures", "runs_v0")


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    path = str(tmp_path_factory.mktemp("trained") / "run")
    shutil.copytree(os.path.join(FIXTURES, "single_g2"), path)
    return path


def returns_with_act(trained, episodes: int, seed: int) -> np.ndarray:
    """Fresh episodes stepped from Python, every action from trained.act, keyed as `evojax-rl eval` keys them."""
    task = trained.task()
    key = jax.random.PRNGKey(seed)
    states = jax.vmap(task.reset)(jax.random.split(jax.random.fold_in(key, ROLE_RESET), episodes))
    step = jax.jit(jax.vmap(task.step))
    total, done = np.zeros(episodes, np.float32), np.zeros(episodes, bool)
    for t in range(task.episode_length):
        actions = trained.act(states.obs)     # an argmax head: no policy key matters
        states = step(states, actions)
        total += np.where(done, 0.0, np.asarray(states.reward, np.float32))
        done |= np.asarray(states.done, bool)
        if done.all():
            break
    return total


def test_act_reproduces_the_evaluation_of_the_cli(run_dir):
    assert main(["eval", run_dir, "--episodes", "6", "--seed", "7"]) == 0
    with open(os.path.join(run_dir, "eval.json")) as file:
        evaluated = json.load(file)
    trained = evojax_rl.load(run_dir)
    assert trained.generation == evaluated["generation"] == 2 and trained.which == "center"
    returns = returns_with_act(trained, 6, 7)
    assert float(returns.mean()) == evaluated["mean"] and float(returns.std()) == pytest.approx(evaluated["std"])
    single = trained.act(np.zeros(4))
    assert single.shape == () and int(single) in (0, 1)          # cartpole's argmax head: an action index
    assert np.array_equal(trained.act(jnp.zeros((3, 4))), np.full(3, int(single)))


def test_best_and_the_seeds_of_a_sweep(tmp_path):
    sweep = str(tmp_path / "sweep")
    shutil.copytree(os.path.join(FIXTURES, "sweep_g2"), sweep)
    first, second = evojax_rl.load(sweep), evojax_rl.load(sweep, seed=1)
    assert (first.seed, second.seed) == (0, 1)
    leaves = lambda t: jax.tree_util.tree_leaves(t.params)  # noqa: E731
    assert not all(np.array_equal(a, b) for a, b in zip(leaves(first), leaves(second)))
    assert evojax_rl.load(sweep, "best").which == "best"
    with pytest.raises(ValueError, match=r"seed must be one of the sweep's seeds \[0, 1\], got 5"):
        evojax_rl.load(sweep, seed=5)
    # The sweep named is the copy's (the seed's parent), not the path its config.json recorded (/tmp/fx/sweep_g2).
    with pytest.raises(ValueError, match=rf"seed_1 is seed 1 of the sweep {re.escape(sweep)}, whose checkpoint holds "
                                         rf"every seed: load\({re.escape(repr(sweep))}, seed=1\)"):
        evojax_rl.load(os.path.join(sweep, "seed_1"))
    with pytest.raises(ValueError, match=r"which must be one of \('center', 'best'\), got 'worst'"):
        evojax_rl.load(sweep, "worst")


def test_observations_of_the_wrong_size_are_refused(run_dir):
    trained = evojax_rl.load(run_dir)
    with pytest.raises(ValueError, match=r"obs must have shape \[4\] or \[batch, 4\] for task 'cartpole', got \[3\]"):
        trained.act(np.zeros(3))
