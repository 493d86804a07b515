"""HyperNEAT: the substrate a hand-made CPPN paints against a NumPy evaluation of the same formula, the layered
forward pass against NumPy, the errors, and the policy on cartpole (a hand CPPN that balances, a short evolve)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import evojax_rl
from evojax_rl import normalize, policies, solvers, tasks
from evojax_rl.policies.hyperneat import CPPN_ACTIVATIONS, express
from evojax_rl.rollout import make_rollout
from evojax_rl.solvers import neat_genome as genes

MAX_NODES, MAX_CONNS = 8, 12
THRESHOLD, MAX_WEIGHT = 0.2, 3.0

# CPPN inputs (x1, y1, x2, y2) are keys -1 .. -4. Output 0 (the weight) is linear in the coordinates plus a gauss
# hidden node 2 of x1 - x2 (raw values beyond +-1 test the clip); output 1 (the bias) a tanh of the target.
CPPN_NODES = [
    (0, 0.1, 1.0, "identity", "sum"),
    (1, -0.2, 1.0, "tanh", "sum"),
    (2, 0.0, 1.0, "gauss", "sum"),
]
CPPN_CONNS = [
    (0, -1, 0, 0.7, True), (1, -3, 0, -0.9, True), (2, -4, 0, 0.4, True), (3, -2, 0, 5.0, False),
    (4, -1, 2, 1.0, True), (5, -3, 2, -1.0, True), (6, 2, 0, 1.2, True),
    (7, -3, 1, 0.5, True), (8, -4, 1, 0.8, True),
]


def reference_cppn(x1, y1, x2, y2):
    """The hand CPPN in NumPy (neat-python's gauss and tanh), raw (weight, bias) outputs."""
    hidden = np.exp(-5.0 * np.clip(x1 - x2, -3.4, 3.4) ** 2)
    weight = 0.1 + 0.7 * x1 - 0.9 * x2 + 0.4 * y2 + 1.2 * hidden
    bias = np.tanh(2.5 * (-0.2 + 0.5 * x2 + 0.8 * y2))
    return weight, bias


def reference_express(v):
    v = np.clip(v, -1.0, 1.0)
    return np.where(np.abs(v) > THRESHOLD, np.sign(v) * (np.abs(v) - THRESHOLD) / (1 - THRESHOLD) * MAX_WEIGHT, 0.0)


def reference_substrate(layout):
    weights, biases = [], []
    for source, target in zip(layout.layers[:-1], layout.layers[1:]):
        (x1, y1), (x2, y2) = source.T[:, :, None], target.T[:, None, :]     # [n, 1] against [1, m]
        weights.append(reference_express(reference_cppn(x1, y1, x2, y2)[0]))
        biases.append(reference_express(reference_cppn(0.0, 0.0, target[:, 0], target[:, 1])[1]))
    return weights, biases


@pytest.fixture(scope="module")
def layout():
    rng = np.random.default_rng(0)
    return policies.substrate(*(rng.uniform(-1, 1, (n, 2)) for n in (3, 5, 2)))


@pytest.fixture(scope="module")
def cppn():
    return genes.from_genes(4, CPPN_NODES, CPPN_CONNS, max_nodes=MAX_NODES, max_conns=MAX_CONNS)


@pytest.fixture(scope="module")
def policy(layout):
    return policies.hyperneat(layout, MAX_NODES, MAX_CONNS, head="identity", weight_threshold=THRESHOLD,
                              max_weight=MAX_WEIGHT)


@pytest.fixture(scope="module")
def carry(policy, cppn):
    return jax.jit(policy.initial_carry)(cppn)


def test_the_substrate_is_the_cppn_over_the_coordinate_pairs_expressed(layout, carry):
    weights, biases = reference_substrate(layout)
    assert [w.shape for w in carry["weights"]] == [(3, 5), (5, 2)]
    for got, want in zip(carry["weights"], weights):
        np.testing.assert_allclose(np.asarray(got), want, rtol=1e-5, atol=1e-5)
    for got, want in zip(carry["biases"], biases):
        np.testing.assert_allclose(np.asarray(got), want, rtol=1e-5, atol=1e-5)
    # The example exercises both sides of the threshold and the clip.
    everything = np.concatenate([w.ravel() for w in weights])
    assert np.any(everything == 0) and np.any(np.abs(everything) == MAX_WEIGHT) and np.any(
        (0 < np.abs(everything)) & (np.abs(everything) < MAX_WEIGHT))


def test_apply_is_the_layered_net(policy, cppn, carry, layout):
    weights, biases = reference_substrate(layout)
    observations = np.random.default_rng(1).normal(size=(8, 3)).astype(np.float32)
    actions = jax.jit(jax.vmap(lambda obs: policy.apply(cppn, obs, carry, None)[0]))(observations)
    hidden = np.tanh(observations @ weights[0] + biases[0])
    np.testing.assert_allclose(np.asarray(actions), hidden @ weights[1] + biases[1], rtol=1e-4, atol=1e-4)
    assert not policy.is_recurrent(cppn)


def test_expression_threshold():
    raw = jnp.asarray([-2.0, -1.0, -0.5, -0.2, 0.0, 0.1, 0.2, 0.6, 1.0, 1.5])
    np.testing.assert_allclose(np.asarray(express(raw, THRESHOLD, MAX_WEIGHT)), reference_express(np.asarray(raw)),
                               rtol=1e-6)
    assert float(express(jnp.asarray(0.6), 0.2, 3.0)) == pytest.approx(0.4 / 0.8 * 3.0)


def test_grid_substrate_and_the_cppn_sizes():
    grid = policies.grid_substrate(3, (2,), 1)
    np.testing.assert_allclose(grid.layers[0], [[-1, -1], [0, -1], [1, -1]])
    np.testing.assert_allclose(grid.layers[1], [[-1, 0], [1, 0]])
    np.testing.assert_allclose(grid.layers[2], [[0, 1]])
    assert (grid.sizes, grid.dim, grid.num_connections) == ((3, 2, 1), 2, 8)
    assert policies.cppn_io(grid) == (4, 2) == (grid.cppn_inputs, 2)
    assert policies.grid_substrate(2, (), 2).sizes == (2, 2)
    three_d = policies.substrate(np.zeros((2, 3)), np.ones((1, 3)))
    assert policies.cppn_io(three_d) == (6, 2)


def test_init_is_the_minimal_cppn_and_checks_the_task(layout):
    policy = policies.hyperneat(layout, MAX_NODES, MAX_CONNS, head="argmax")
    genome = policy.init(jax.random.PRNGKey(0), 3, 2)
    assert genome["nodes"].shape == (MAX_NODES, 5) and genome["conns"].shape == (MAX_CONNS, 5)
    assert int(jnp.sum(genes.conn_valid(genome["conns"]))) == 4 * 2
    assert int(jnp.sum(genes.node_valid(genome["nodes"]))) == 4 + 2
    with pytest.raises(ValueError, match="obs_size 4 must equal the substrate's input nodes"):
        policy.init(jax.random.PRNGKey(0), 4, 2)
    with pytest.raises(ValueError, match="needs 3 output units .* output layer has 2"):
        policy.init(jax.random.PRNGKey(0), 3, 3)


@pytest.mark.parametrize("layers, match", [
    ((np.zeros((3, 2)),), "at least two layers"),
    ((np.zeros(3), np.zeros((2, 2))), r"layers\[0\] must have shape \[n, d\]"),
    ((np.zeros((3, 2)), np.zeros((2, 3))), r"layers\[1\] has 3 coordinates per node but layers\[0\] has 2"),
    ((np.zeros((3, 2)), np.zeros((0, 2))), r"layers\[1\] must have shape"),
    ((np.zeros((3, 2)), np.full((1, 2), np.nan)), r"layers\[1\] must hold finite"),
])
def test_substrate_errors_name_the_layer(layers, match):
    with pytest.raises(ValueError, match=match):
        policies.substrate(*layers)


@pytest.mark.parametrize("kwargs, match", [
    (dict(substrate=[np.zeros((2, 2)), np.zeros((1, 2))]), "substrate must be a Substrate"),
    (dict(substrate=policies.Substrate((np.zeros((2, 2)), np.zeros((1, 3))))),
     r"hyperneat: substrate: layers\[1\] has 3 coordinates"),
    (dict(cppn_max_nodes=5), "cppn_max_nodes must be >= 2 d \\+ 2 = 6"),
    (dict(cppn_max_conns=7), "cppn_max_conns must be >= 8"),
    (dict(cppn_activations=("sigmoid", "sine")), "unknown name 'sine' in cppn_activations.*sin"),
    (dict(cppn_aggregations=("summ",)), "cppn_aggregations"),
    (dict(hidden_activation="tanhh"), "unknown hidden_activation 'tanhh'"),
    (dict(weight_threshold=1.0), "weight_threshold must be a finite number >= 0.0 and < 1.0"),
    (dict(max_weight=0), "max_weight must be a finite number > 0.0"),
    (dict(head="softmax"), "unknown head 'softmax'"),
])
def test_hyperneat_errors_name_the_argument(layout, kwargs, match):
    arguments = {**dict(substrate=layout, cppn_max_nodes=MAX_NODES, cppn_max_conns=MAX_CONNS), **kwargs}
    with pytest.raises(ValueError, match=match):
        policies.hyperneat(**arguments)


def test_grid_and_params_errors(policy):
    with pytest.raises(ValueError, match=r"hidden_sizes\[1\]"):
        policies.grid_substrate(4, (3, 0), 2)
    with pytest.raises(ValueError, match="num_outputs"):
        policies.grid_substrate(4, (3,), 0)
    wrong = genes.from_genes(4, CPPN_NODES, CPPN_CONNS, max_nodes=MAX_NODES + 1, max_conns=MAX_CONNS)
    with pytest.raises(ValueError, match=r"params must be a CPPN genome \{'nodes': \(8, 5\)"):
        policy.initial_carry(wrong)


# --------------------------------------------------------------------------------------------------- cartpole

def balancing_cppn(max_nodes, max_conns):
    """A CPPN whose 4-2 grid substrate pushes right when x_dot + 2.85 theta + 3 theta_dot > 0.

    Weight output: neat-python's ``sigmoid(5 (x1 + x2 + y2 - 1.694))``; the inputs lie at ``y = -1``, the
    outputs at ``y = 1``, so at the right output (x2 = 1) it is ``sigmoid(5 (x1 + 0.306))``: 0.03 (below the
    threshold: no connection) from the x input (x1 = -1), 0.47, 0.96 and 0.999 (weights 1.0, 2.85, 3.0) from
    x_dot, theta and theta_dot (x1 = -1/3, 1/3, 1). At the left output (x2 = -1) it is at most 0.03: no
    connections. With source and target swapped (y2 = -1) every weight would be 0, the action constant. Bias
    output: 0.
    """
    nodes = [(0, -1.694, 1.0, "sigmoid", "sum"), (1, 0.0, 1.0, "identity", "sum")]
    conns = [(0, -1, 0, 1.0, True), (1, -3, 0, 1.0, True), (2, -4, 0, 1.0, True)]
    return genes.from_genes(4, nodes, conns, max_nodes=max_nodes, max_conns=max_conns)


def test_a_hand_cppn_balances_cartpole():
    task = tasks.make("cartpole")
    layout = policies.grid_substrate(task.obs_size, (), task.action_size)
    policy = policies.hyperneat(layout, 8, 12, head="argmax")
    genome = balancing_cppn(8, 12)
    carry = policy.initial_carry(genome)
    x1 = np.asarray([-1, -1 / 3, 1 / 3, 1])       # the inputs x, x_dot, theta, theta_dot
    right = reference_express(1 / (1 + np.exp(-5 * (x1 + 1 + 1 - 1.694))))          # x2 = y2 = 1
    np.testing.assert_allclose(np.asarray(carry["weights"][0]), np.stack([np.zeros(4), right], axis=1), atol=1e-5)
    np.testing.assert_allclose(right, [0, 1.0, 2.85, 3.0], atol=0.02)
    np.testing.assert_array_equal(np.asarray(carry["biases"][0]), 0.0)
    episodes = 8
    rollout = make_rollout(task, policy, normalize_obs=False)
    population = jax.tree_util.tree_map(lambda leaf: jnp.broadcast_to(leaf, (episodes, *leaf.shape)), genome)
    keys = jax.random.split(jax.random.PRNGKey(0), 2 * episodes)
    result = jax.jit(rollout)(population, keys[:episodes], keys[episodes:], normalize.init((task.obs_size,)),
                              normalize.init(()))
    np.testing.assert_array_equal(np.asarray(result.total_return), 500.0)


def test_evolving_a_hyperneat_policy_on_cartpole():
    task = tasks.make("cartpole")
    layout = policies.grid_substrate(task.obs_size, (4,), task.action_size)
    policy = policies.hyperneat(layout, 10, 16, head="argmax")
    solver = solvers.neat(24, *policies.cppn_io(layout), max_nodes=10, max_conns=16, elitism=2,
                          activation_options=CPPN_ACTIVATIONS, activation_default="tanh", activation_mutate_rate=0.2)
    result = evojax_rl.evolve(task, policy, solver, generations=4, seed=0, eval_episodes=8)
    history = result.history
    # A broken substrate (all weights zero, a constant action) would fall within ~10 steps for every genome.
    assert float(history["max_return"][-1]) >= 200
    assert float(history["mean_return"][-1]) > float(history["mean_return"][0])
    assert float(result.evaluations[-1]["mean"]) >= 100
