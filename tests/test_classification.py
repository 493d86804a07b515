"""Tests for evojax_rl.tasks.classification: the minibatch and its fitness against NumPy, the common minibatch of
a generation, the full-pass evaluation, errors, and convergence on the digits with a black-box solver."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from evojax_rl import datasets, normalize, policies, solvers, tasks
from evojax_rl.evolve import evolve, make_evaluation, make_generation
from evojax_rl.rollout import make_rollout
from evojax_rl.tasks.base import evaluation_task, score_tasks
from evojax_rl.tasks.classification import evaluation

BATCH = 64
DIGITS = datasets.digits()
SETTINGS = dict(common_random_numbers=True, normalize_obs=False)


@pytest.fixture(scope="module")
def task():
    return tasks.classification(DIGITS, batch_size=BATCH)


@pytest.fixture(scope="module")
def policy():
    return policies.batched(policies.mlp((16,), activation="relu", head="identity"), batch_size=BATCH)


def numpy_logits(params, pixels):
    """The MLP of ``policy`` in float64 NumPy: relu(x W0 + b0) W1 + b1."""
    (w0, b0), (w1, b1) = [(np.asarray(layer["w"], np.float64), np.asarray(layer["b"], np.float64))
                          for layer in params["layers"]]
    return np.maximum(pixels @ w0 + b0, 0.0) @ w1 + b1


def numpy_log_likelihood(logits, labels):
    shifted = logits - logits.max(axis=1, keepdims=True)
    log_probs = shifted - np.log(np.exp(shifted).sum(axis=1, keepdims=True))
    return log_probs[np.arange(len(labels)), labels]


def minibatch(key):
    """The examples the task's reset draws for ``key``, as the documented draw: without replacement."""
    index = np.asarray(jax.random.choice(key, DIGITS.train_labels.shape[0], (BATCH,), replace=False))
    return DIGITS.train_images[index].reshape(BATCH, 64) / 16.0, DIGITS.train_labels[index]


def test_layout_and_minibatch(task):
    assert task.name == "classification:digits" and task.episode_length == 1 and not task.discrete
    assert task.obs_size == BATCH * 64 and task.action_size == BATCH * 10
    key = jax.random.PRNGKey(3)
    state = jax.jit(task.reset)(key)
    pixels, labels = minibatch(key)
    np.testing.assert_allclose(state.obs.reshape(BATCH, 64), pixels, rtol=0, atol=1e-7)
    np.testing.assert_array_equal(state.env.labels, labels)
    assert len(np.unique(np.asarray(state.obs).reshape(BATCH, 64), axis=0)) > BATCH - 3   # distinct draws
    assert float(state.obs.min()) >= 0.0 and float(state.obs.max()) == 1.0


def test_fitness_is_the_numpy_log_likelihood_of_each_candidate(task, policy):
    """Population of 4 different networks, all given the same reset key (the common random numbers of a
    generation): each fitness is that network's mean log-likelihood on the one minibatch, computed in NumPy."""
    population = 4
    params = jax.vmap(lambda k: policy.init(k, task.obs_size, task.action_size))(
        jax.random.split(jax.random.PRNGKey(0), population))
    run = jax.jit(make_rollout(task, policy, normalize_obs=False))
    key = jax.random.PRNGKey(11)
    reset_keys = jnp.stack([key] * population)
    result = run(params, reset_keys, jax.random.split(key, population), normalize.init((task.obs_size,)),
                 normalize.init(()))
    pixels, labels = minibatch(key)
    for i in range(population):
        mine = jax.tree_util.tree_map(lambda leaf: leaf[i], params)
        expected = numpy_log_likelihood(numpy_logits(mine, pixels), labels).mean()
        np.testing.assert_allclose(float(result.fitness[i]), expected, rtol=2e-5)
    assert len(set(np.round(np.asarray(result.fitness), 6))) == population
    accuracy_task = tasks.classification(DIGITS, batch_size=BATCH, reward="accuracy")
    accuracy = jax.jit(make_rollout(accuracy_task, policy, normalize_obs=False))(
        params, reset_keys, jax.random.split(key, population), normalize.init((task.obs_size,)), normalize.init(()))
    for i in range(population):
        mine = jax.tree_util.tree_map(lambda leaf: leaf[i], params)
        expected = (numpy_logits(mine, pixels).argmax(axis=1) == labels).mean()
        assert float(accuracy.fitness[i]) == pytest.approx(expected, abs=1e-6)


def test_a_generation_scores_the_whole_population_on_one_minibatch(task, policy):
    """Candidates that are all the same network (sigma ~ 0) score exactly alike only if they see the same
    minibatch: with common random numbers they do, without them they do not."""
    solver = solvers.openai_es(pop_size=8, sigma=1e-30, sigma_limit=1e-30)
    spreads = {}
    for common in (True, False):
        init, step = make_generation(task, policy, solver, common_random_numbers=common, normalize_obs=False)
        carry = jax.jit(init)(jax.random.PRNGKey(0))
        _, metrics = jax.jit(step)(carry, jax.random.PRNGKey(5))
        spreads[common] = float(metrics.max_fitness - metrics.min_return)
    assert spreads[True] == 0.0 and spreads[False] > 1e-3


def test_evaluation_is_the_exact_accuracy_of_a_full_pass(task, policy):
    held_out = evaluation_task(task)
    assert held_out is task.evaluation and held_out.name == "classification:digits:test"
    assert held_out.episode_length == 6 and held_out.obs_size == task.obs_size   # 360 = 5 x 64 + 40
    params = policy.init(jax.random.PRNGKey(1), task.obs_size, task.action_size)
    stats = normalize.init((task.obs_size,))
    evaluate = jax.jit(make_evaluation(held_out, policy, episodes=2, normalize_obs=False))
    returns = evaluate(params, stats, jax.random.PRNGKey(0))
    logits = numpy_logits(params, DIGITS.test_images.reshape(-1, 64) / 16.0)
    expected = (logits.argmax(axis=1) == DIGITS.test_labels).mean()
    np.testing.assert_allclose(returns, [expected, expected], rtol=0, atol=1e-6)   # every episode: the same pass
    train_ll = evaluation(DIGITS, batch_size=BATCH, split="train", reward="log_likelihood")
    value = jax.jit(make_evaluation(train_ll, policy, episodes=1, normalize_obs=False))(params, stats,
                                                                                         jax.random.PRNGKey(0))
    logits = numpy_logits(params, DIGITS.train_images.reshape(-1, 64) / 16.0)
    np.testing.assert_allclose(value, [numpy_log_likelihood(logits, DIGITS.train_labels).mean()], rtol=2e-5)


def test_evaluation_task_defaults_and_mismatch():
    cartpole = tasks.make("cartpole")
    assert evaluation_task(cartpole) is cartpole
    with pytest.raises(ValueError, match="evaluation task 'cartpole' has obs_size 4, the task 8"):
        evaluation_task(cartpole._replace(obs_size=8, evaluation=cartpole))
    assert score_tasks(cartpole) == ()
    with pytest.raises(ValueError, match="its score 'pass', task 'cartpole' has obs_size 4, the task 8"):
        score_tasks(cartpole._replace(obs_size=8, scores=(("pass", cartpole),)))
    with pytest.raises(ValueError, match="score names must be distinct identifiers, got 'a'"):
        score_tasks(cartpole._replace(scores=(("a", cartpole), ("a", cartpole))))
    with pytest.raises(TypeError, match=r"each score must be a \(name, Task\) pair"):
        score_tasks(cartpole._replace(scores=(cartpole,)))


def test_errors():
    with pytest.raises(ValueError, match="batch_size 2000 exceeds the 1437 training examples of 'digits'"):
        tasks.classification(DIGITS, batch_size=2000)
    with pytest.raises(ValueError, match="reward must be one of .*did you mean 'accuracy'"):
        tasks.classification(DIGITS, reward="acuracy")
    with pytest.raises(ValueError, match="data_dir must name the directory"):
        tasks.make("classification:mnist")
    with pytest.raises(TypeError, match="dataset must be an evojax_rl.datasets.Dataset"):
        tasks.classification(np.zeros(3))
    wrapped = policies.batched(policies.mlp((4,), head="identity"), batch_size=48)
    with pytest.raises(ValueError, match="batched: obs_size 4096 must be a multiple of batch_size 48"):
        wrapped.init(jax.random.PRNGKey(0), 4096, 640)
    with pytest.raises(ValueError, match="recurrent"):
        policies.batched(policies.gru(hidden_size=3, head="identity"), batch_size=2).init(jax.random.PRNGKey(0), 8, 4)
    assert "classification:digits" in tasks.names()
    assert tasks.make("classification:digits", batch_size=32).obs_size == 32 * 64


def test_identity_head_passes_logits_through():
    head = policies.identity()
    raw = jnp.array([-3.0, 0.5, 7.0])
    np.testing.assert_array_equal(head.act(raw, None), raw)
    assert head.units(10) == 10 and not head.discrete


def test_digits_convergence_with_a_black_box_solver(task, policy):
    """Softmax regression on the digits (650 weights) by PEPG, 60 generations of 32 candidates on minibatches
    of 64: the centre's test accuracy passes 70 % (chance is 10 %; seeds 0 and 1 reach 76 and 78 %)."""
    linear = policies.batched(policies.mlp((), head="identity"), batch_size=BATCH)
    result = evolve(task, linear, solvers.pepg(pop_size=32, sigma=0.1, learning_rate=0.1), generations=60,
                    **SETTINGS)
    test = jax.jit(make_evaluation(task.evaluation, linear, episodes=1, normalize_obs=False))(
        result.center, result.obs_stats, jax.random.PRNGKey(0))
    assert float(test[0]) > 0.70
    # evolve's own evaluation scores the task's evaluation task: the test-set accuracy, exactly
    assert float(result.evaluations[-1]["mean"]) == pytest.approx(float(test[0]), abs=1e-6)
    # ... and its scores are the train and test passes (Task.scores), reported with every evaluation
    scores = result.evaluations[-1]["scores"]
    assert float(scores["test_accuracy"]) == pytest.approx(float(test[0]), abs=1e-6)
    train = jax.jit(make_evaluation(evaluation(DIGITS, batch_size=BATCH, split="train"), linear, episodes=1,
                                    normalize_obs=False))(result.center, result.obs_stats, jax.random.PRNGKey(0))
    assert float(scores["train_accuracy"]) == pytest.approx(float(train[0]), abs=1e-6)
