"""experiments/wann.py beyond swing-up: the classification columns against NumPy, a WANN network batched over a
minibatch, and the script's control and classification paths at a tiny budget."""

import argparse
import importlib
import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from evojax_rl import datasets, policies
from evojax_rl.solvers import neat_genome as genes
from experiment_scripts import load

wann_lib = importlib.import_module("evojax_rl.solvers.wann")
wann_script = load("wann")
CLASSES = 10


@pytest.fixture(scope="module")
def digits():
    return datasets.load("digits")


def direct_genome(enabled: np.ndarray, max_nodes: int, max_conns: int) -> dict:
    """Inputs (and the bias pin) straight to identity outputs through the ``enabled`` [pins, classes] pattern."""
    pins = enabled.shape[0]
    nodes = [(k, 0.0, 1.0, "identity", "sum") for k in range(CLASSES)]
    conns, innovation = [], 0
    for i in range(pins):
        for j in range(CLASSES):
            conns.append((innovation, -(i + 1), j, 1.0, bool(enabled[i, j])))
            innovation += 1
    genome = genes.from_genes(pins, nodes, conns, max_nodes=max_nodes, max_conns=max_conns)
    return jax.tree_util.tree_map(jnp.asarray, genome)


def test_batched_wann_network_builds_the_phenotype_once_and_equals_each_example():
    inner = policies.wann_network(4, 3, 12, 24, head="identity")
    wrapped = policies.batched(inner, batch_size=5)
    genome = inner.init(jax.random.PRNGKey(3), 4, 3)
    genome = wann_lib.with_shared_weight(genome, 0.7)
    obs = np.random.default_rng(0).uniform(0, 1, size=(5, 4)).astype(np.float32)
    carry = wrapped.initial_carry(genome)
    assert jax.tree_util.tree_structure(carry) == jax.tree_util.tree_structure(inner.initial_carry(genome))
    actions, _ = wrapped.apply(genome, jnp.asarray(obs.reshape(-1)), carry, None)
    one_by_one = [inner.apply(genome, jnp.asarray(x), inner.initial_carry(genome), None)[0] for x in obs]
    np.testing.assert_allclose(np.asarray(actions), np.concatenate(one_by_one), rtol=1e-6)
    recurrent = policies.neat_network(4, 3, 12, 24, head="identity", recurrent=True)
    with pytest.raises(ValueError, match="batched: inner policy 'neat_network' is recurrent"):
        policies.batched(recurrent, batch_size=5).init(jax.random.PRNGKey(0), 20, 15)


def test_classification_columns_match_numpy(digits):
    pins = 64 + 1
    problem = wann_script.build_problem(8, max_hidden=2, task_name="classification:digits", batch_size=32)
    rows = problem.inner.init(jax.random.PRNGKey(0), 64, CLASSES)
    enabled = np.random.default_rng(1).uniform(size=(pins, CLASSES)) < 0.3
    genome = direct_genome(enabled, rows["nodes"].shape[0], rows["conns"].shape[0])
    splits = {name: wann_script.split_of(digits, name) for name in ("train", "test")}
    args = argparse.Namespace(eval_episodes=7, grid=5, batch_size=32, tune_pop=8, tune_sigma=0.1,
                              tune_generations=2)
    got = wann_script.classification_columns(genome, wann_script.make_logits(problem.inner), splits,
                                             jax.random.PRNGKey(5), args)

    def scores(split):   # logits at w are w * scores: every connection carries the shared weight
        x = np.concatenate([np.asarray(split.images), np.ones((split.images.shape[0], 1), np.float32)], axis=1)
        return x @ enabled.astype(np.float32), np.asarray(split.labels)

    def accuracy(split, sign):
        s, labels = scores(split)
        return 100 * np.mean(np.argmax(sign * s, axis=1) == labels)

    def slack(split):
        """Per cent of examples whose two top scores tie (digits' pixels are sixteenths, so sums tie often):
        summed in another order at another weight, rounding may pick either class."""
        top = np.sort(scores(split)[0], axis=1)
        ties = (top[:, -1] - top[:, -2] < 1e-4) | (top[:, 1] - top[:, 0] < 1e-4)
        return 100 * np.mean(ties) + 1e-3

    test_pos, test_neg = accuracy(splits["test"], 1), accuracy(splits["test"], -1)
    test_slack, train_slack = slack(splits["test"]), slack(splits["train"])
    assert test_slack < 10 and test_pos != test_neg   # the checks below still tell the signs apart
    # Random weights: each draw scores test_pos (w > 0) or test_neg (w < 0); the mean is a mix of the two.
    n = args.eval_episodes
    assert any(abs(got["random_shared"][0] - (k * test_pos + (n - k) * test_neg) / n) <= test_slack
               for k in range(n + 1))
    s, labels = scores(splits["test"])
    z = np.stack([w * s for w in wann_lib.WEIGHTS])
    p = np.exp(z - z.max(axis=2, keepdims=True))
    p /= p.sum(axis=2, keepdims=True)
    ensemble = 100 * np.mean(np.argmax(p.mean(axis=0), axis=1) == labels)
    assert got["ensemble"][0] == pytest.approx(ensemble, abs=test_slack)
    # The grid (-2, -1, 0, 1, 2) by training accuracy: 0 ties every class (class 0 wins), the signs differ.
    train = {1: accuracy(splits["train"], 1), -1: accuracy(splits["train"], -1)}
    np.testing.assert_allclose(got["grid_scores"], [train[-1], train[-1],
                                                    100 * np.mean(np.asarray(splits["train"].labels) == 0),
                                                    train[1], train[1]], atol=train_slack)
    best = int(np.argmax(got["grid_scores"]))
    assert got["tuned_shared_weight"] == [-2.0, -1.0, 0.0, 1.0, 2.0][best]
    expected = test_neg if got["tuned_shared_weight"] < 0 else test_pos
    assert got["tuned_shared"][0] == pytest.approx(expected, abs=test_slack)
    assert len(got["tune_history"]) == 2 and 0.0 <= got["tuned_weights"][0] <= 100.0


def test_the_script_on_digits_and_on_a_short_swing_up(tmp_path):
    common = ["--pop", "8", "--generations", "2", "--grid", "3", "--tune-generations", "2", "--tune-pop", "6",
              "--eval-episodes", "4", "--finalists", "2", "--seeds", "0", "1"]
    summary = wann_script.main(["--task", "classification:digits", "--batch-size", "16", "--max-hidden", "4",
                                "--out", str(tmp_path / "digits"), *common])
    assert set(summary["columns"]) == set(wann_script.CLASSIFICATION_COLUMNS)
    assert summary["fixed_source"] is None and summary["source"] == wann_script.MNIST_SOURCE
    for entry in summary["seeds"]:
        assert len(entry["search_max_return"]) == 2
        assert all(0.0 <= entry[c][0] <= 100.0 for c in wann_script.CLASSIFICATION_COLUMNS)
    written = json.loads((tmp_path / "digits" / "result.json").read_text())
    assert written["task"] == "classification:digits"
    assert (tmp_path / "digits" / "champion_seed1.png").stat().st_size > 0

    # Swing-up with 20-step episodes: at most 1 per step, so no column can exceed 20.
    with pytest.raises(SystemExit, match="--max-hidden 4 leaves no room for the fixed topology"):
        wann_script.main(["--max-hidden", "4", *common])
    summary = wann_script.main(["--episode-length", "20", "--select-episodes", "2", "--tune-episodes", "1",
                                *common])
    assert set(summary["columns"]) == {*wann_script.CONTROL_COLUMNS,
                                       *(f"fixed_{c}" for c in wann_script.CONTROL_COLUMNS)}
    assert all(value[0] <= 20.0 for value in summary["columns"].values())
    assert max(max(entry["search_max_return"]) for entry in summary["seeds"]) <= 20.0


def test_the_script_on_the_biped_through_the_host_gymnasium_task(tmp_path):
    """The biped row's path (issue #28): WANN candidates at every shared weight as host Gymnasium episodes."""
    pytest.importorskip("gymnasium")
    pytest.importorskip("Box2D", reason='the biped needs the box2d extra: pip install ".[box2d]"')
    summary = wann_script.main(["--task", "gymnasium:BipedalWalker-v3", "--workers", "1", "--pop", "4",
                                "--generations", "1", "--grid", "3", "--tune-generations", "1", "--tune-pop", "4",
                                "--eval-episodes", "2", "--finalists", "1", "--seeds", "0", "--episode-length", "10",
                                "--select-episodes", "1", "--tune-episodes", "1", "--max-hidden", "24",
                                "--out", str(tmp_path / "biped")])
    assert summary["task"] == "gymnasium:BipedalWalker-v3"
    assert set(summary["columns"]) == set(wann_script.CONTROL_COLUMNS)    # the source's biped row: WANN alone
    # 10-step episodes: the walker's shaping reward is a few points at most, a fall costs 100.
    assert all(-110.0 <= value[0] <= 10.0 for value in summary["columns"].values())
    assert (tmp_path / "biped" / "champion_seed0.png").stat().st_size > 0


def test_a_discrete_task_is_refused_naming_what_works():
    with pytest.raises(ValueError, match=r"--task 'cartpole' has discrete actions; WANN's control rows take a "
                                         r"continuous task \(cartpole_swingup"):
        wann_script.build_problem(8, task_name="cartpole")


def test_the_activation_set_reaches_solver_and_policy_and_a_bad_name_is_refused():
    problem = wann_script.build_problem(8, max_hidden=4, activations="neat-python")
    assert problem.activations == genes.WANN_ACTIVATIONS_NEAT_PYTHON
    solver, key = problem.solver, jax.random.PRNGKey(0)
    state = solver.init(key, problem.inner.init(key, problem.task.obs_size, problem.task.action_size))
    wann_lib = importlib.import_module("evojax_rl.solvers.wann")
    for generation in range(8):   # fitness = connections, so that networks grow and their nodes change activation
        members, state = solver.ask(jax.random.fold_in(key, generation), state)
        state = solver.tell(state, members, jax.vmap(wann_lib.enabled_connections)(members).astype(jnp.float32))
    nodes = np.asarray(state.population["nodes"])
    hidden = nodes[(nodes[:, :, genes.KEY] >= problem.num_outputs) & ~np.isnan(nodes[:, :, genes.KEY])]
    assert len(hidden) > 0
    assert {genes.ACTIVATION_NAMES[int(a)] for a in hidden[:, genes.ACTIVATION]} <= set(
        genes.WANN_ACTIVATIONS_NEAT_PYTHON)
    assert wann_script.build_problem(8, max_hidden=2).activations == genes.WANN_ACTIVATIONS
    with pytest.raises(ValueError, match=r"activations must be one of 'wann', 'neat-python', got 'steep'"):
        wann_script.build_problem(8, activations="steep")
