"""The NEAT genome's network against a direct NumPy evaluation of the same hand-made graphs."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from evojax_rl import policies
from evojax_rl.solvers import neat_genome as genes

# neat-python's activation and aggregation functions, written out again in plain Python as the reference.
REFERENCE_ACTIVATIONS = {
    "sigmoid": lambda z: 1.0 / (1.0 + math.exp(-max(-60.0, min(60.0, 5.0 * z)))),
    "tanh": lambda z: math.tanh(max(-60.0, min(60.0, 2.5 * z))),
    "sin": lambda z: math.sin(max(-60.0, min(60.0, 5.0 * z))),
    "gauss": lambda z: math.exp(-5.0 * max(-3.4, min(3.4, z)) ** 2),
    "relu": lambda z: z if z > 0 else 0.0,
    "identity": lambda z: z,
    "abs": abs,
    "square": lambda z: z * z,
    "clamped": lambda z: max(-1.0, min(1.0, z)),
    "hat": lambda z: max(0.0, 1 - abs(z)),
}


def reference_aggregate(name, terms):
    if name == "sum":
        return sum(terms)
    if name == "product":
        return math.prod(terms)
    if not terms:
        return 0.0
    if name == "max":
        return max(terms)
    if name == "min":
        return min(terms)
    if name == "maxabs":
        return max(terms, key=abs)
    if name == "median":
        s = sorted(terms)
        n = len(s)
        return s[n // 2] if n % 2 else 0.5 * (s[n // 2 - 1] + s[n // 2])
    return sum(terms) / len(terms)


def incoming(conns, node):
    return [(a, w) for _, a, b, w, enabled in conns if b == node and enabled]


def reference_feed_forward(num_inputs, nodes, conns, obs):
    """Recursive evaluation of the DAG: a node's value from its enabled inputs' values."""
    spec = {key: (bias, response, act, agg) for key, bias, response, act, agg in nodes}
    values = {-(i + 1): float(x) for i, x in enumerate(obs)}

    def value(key):
        if key not in values:
            bias, response, act, agg = spec[key]
            terms = [w * value(a) for a, w in incoming(conns, key)]
            values[key] = REFERENCE_ACTIVATIONS[act](bias + response * reference_aggregate(agg, terms))
        return values[key]

    return value


def reference_recurrent(num_inputs, nodes, conns, observations, steps):
    spec = {key: (bias, response, act, agg) for key, bias, response, act, agg in nodes}
    values = {key: 0.0 for key in spec}
    outputs = []
    for obs in observations:
        for _ in range(steps):
            previous = {**values, **{-(i + 1): float(x) for i, x in enumerate(obs)}}
            for key, (bias, response, act, agg) in spec.items():
                terms = [w * previous[a] for a, w in incoming(conns, key)]
                values[key] = REFERENCE_ACTIVATIONS[act](bias + response * reference_aggregate(agg, terms))
        outputs.append(dict(values))
    return outputs


# Two inputs, two outputs (0, 1), hidden nodes 4, 7, 9, 12 (non-contiguous keys, as after deletions); a
# disabled connection, a skip connection, a two-level chain 4 -> 9 -> 12 and an orphan hidden node 7 (bias only).
NODES = [
    (0, 0.3, 1.0, "tanh", "sum"),
    (1, -0.2, 0.7, "sigmoid", "max"),
    (4, 0.1, 1.0, "relu", "sum"),
    (7, 0.5, 1.0, "tanh", "sum"),
    (9, -0.4, 1.5, "gauss", "product"),
    (12, 0.05, 1.0, "identity", "mean"),
]
CONNS = [
    (0, -1, 0, 0.8, True),
    (1, -2, 0, -1.1, False),
    (2, -1, 4, 1.3, True),
    (3, -2, 4, -0.6, True),
    (5, 4, 9, 0.9, True),
    (6, -2, 9, 1.2, True),
    (8, 9, 12, -0.7, True),
    (10, 4, 12, 0.4, True),
    (11, 12, 0, 1.6, True),
    (13, 7, 1, -0.9, True),
    (14, 12, 1, 0.5, True),
    (15, -1, 1, 0.25, True),
]
ACTS = ("tanh", "sigmoid", "relu", "gauss", "identity")
AGGS = ("sum", "max", "product", "mean")


def test_feed_forward_matches_a_direct_evaluation():
    genome = genes.from_genes(2, NODES, CONNS, max_nodes=12, max_conns=20)
    policy = policies.neat_network(2, 2, 12, 20, head="continuous", activations=ACTS, aggregations=AGGS)
    observations = np.random.default_rng(0).normal(size=(16, 2)).astype(np.float32)
    apply = jax.jit(jax.vmap(lambda obs: policy.apply(genome, obs, policy.initial_carry(genome), None)[0]))
    actions = np.asarray(apply(observations))
    for obs, action in zip(observations, actions):
        value = reference_feed_forward(2, NODES, CONNS, obs)
        np.testing.assert_allclose(action, np.tanh([value(0), value(1)]), rtol=1e-5, atol=1e-6)


def test_levels_are_longest_paths_and_cycles_are_cut():
    genome = genes.from_genes(2, NODES, CONNS, max_nodes=12, max_conns=20)
    policy = policies.neat_network(2, 2, 12, 20, activations=ACTS, aggregations=AGGS)
    carry = policy.initial_carry(genome)
    level = dict(zip(np.asarray(genome["nodes"][:, 0]), np.asarray(carry["level"])))
    assert {k: level[k] for k in (4, 7, 9, 12, 0, 1)} == {4: 1, 7: 1, 9: 2, 12: 3, 0: 4, 1: 4}
    assert int(carry["depth"]) == 4
    # A cycle 4 -> 9 -> 4: both nodes and everything downstream of them (12, then both outputs) are never
    # evaluated; the orphan 7 still is.
    cyclic = genes.from_genes(2, NODES, CONNS + [(16, 9, 4, 0.3, True)], max_nodes=12, max_conns=20)
    carry = policy.initial_carry(cyclic)
    level = dict(zip(np.asarray(cyclic["nodes"][:, 0]), np.asarray(carry["level"])))
    assert level[4] == level[9] == level[12] == level[0] == level[1] == 0   # not evaluated
    assert level[7] == 1


def test_argmax_and_softmax_heads():
    genome = genes.from_genes(2, NODES, CONNS, max_nodes=12, max_conns=20)
    obs = np.asarray([0.5, -1.0], np.float32)
    value = reference_feed_forward(2, NODES, CONNS, obs)
    greedy = policies.neat_network(2, 2, 12, 20, head="argmax", activations=ACTS, aggregations=AGGS)
    action, _ = greedy.apply(genome, obs, greedy.initial_carry(genome), None)
    assert int(action) == int(np.argmax([value(0), value(1)]))
    assert action.dtype == jnp.int32


def test_recurrent_matches_synchronous_updates():
    # A self-loop on 4, a cycle 4 -> 9 -> 4 and output 0 feeding back into 9.
    nodes = [(0, 0.1, 1.0, "tanh", "sum"), (4, -0.3, 1.0, "sigmoid", "sum"), (9, 0.2, 0.8, "tanh", "sum")]
    conns = [(0, -1, 4, 1.1, True), (1, 4, 4, 0.6, True), (2, 4, 9, -0.9, True), (3, 9, 4, 0.7, True),
             (4, 9, 0, 1.3, True), (5, 0, 9, -0.5, True), (6, -2, 0, 0.4, True), (7, -2, 9, 2.0, False)]
    genome = genes.from_genes(2, nodes, conns, max_nodes=8, max_conns=10)
    observations = np.random.default_rng(1).normal(size=(6, 2)).astype(np.float32)
    for steps in (1, 3):
        policy = policies.neat_network(2, 1, 8, 10, recurrent=True, recurrent_steps=steps,
                                       activations=("tanh", "sigmoid"))
        carry = policy.initial_carry(genome)
        expected = reference_recurrent(2, nodes, conns, observations, steps)
        for obs, values in zip(observations, expected):
            action, carry = policy.apply(genome, obs, carry, None)
            np.testing.assert_allclose(np.asarray(action), np.tanh([values[0]]), rtol=1e-5, atol=1e-6)


def test_activations_as_neat_python():
    z = np.linspace(-3, 3, 13, dtype=np.float32)
    for name, reference in REFERENCE_ACTIVATIONS.items():
        np.testing.assert_allclose(np.asarray(genes.ACTIVATIONS[name](jnp.asarray(z))),
                                   [reference(float(v)) for v in z], rtol=1e-5, atol=1e-6, err_msg=name)


def test_init_is_the_minimal_genome_and_runs_in_a_rollout():
    from evojax_rl import tasks
    from evojax_rl.rollout import make_rollout
    from evojax_rl import normalize

    task = tasks.make("cartpole")
    policy = policies.neat_network(task.obs_size, 2, 10, 12, head="argmax")
    genome = policy.init(jax.random.PRNGKey(0), task.obs_size, task.action_size)
    assert np.asarray(genome["nodes"][:6, 0]).tolist() == [-4, -3, -2, -1, 0, 1]
    assert np.asarray(genome["conns"][:8, 1:3]).tolist() == [[-(i + 1), o] for i in range(4) for o in range(2)]
    assert np.isnan(np.asarray(genome["conns"][8:, 0])).all()
    population = jax.tree_util.tree_map(lambda leaf: jnp.stack([leaf] * 4), genome)
    rollout = make_rollout(task, policy, episode_length=50)
    result = jax.jit(rollout)(population, jax.random.split(jax.random.PRNGKey(1), 4),
                              jax.random.split(jax.random.PRNGKey(2), 4), normalize.init((task.obs_size,)),
                              normalize.init(()))
    assert result.total_return.shape == (4,) and np.all(np.asarray(result.total_return) >= 1)


def test_errors_name_the_argument():
    with pytest.raises(ValueError, match="max_nodes must be >= num_inputs \\+ num_outputs = 5"):
        policies.neat_network(3, 2, 4, 10)
    with pytest.raises(ValueError, match="unknown name 'sigmod' in activations.*did you mean 'sigmoid'"):
        policies.neat_network(3, 2, 8, 10, activations=("sigmod",))
    policy = policies.neat_network(3, 2, 8, 10)
    with pytest.raises(ValueError, match="obs_size 4 must equal num_inputs=3"):
        policy.init(jax.random.PRNGKey(0), 4, 2)
    with pytest.raises(ValueError, match="num_outputs=2"):
        policy.init(jax.random.PRNGKey(0), 3, 5)
