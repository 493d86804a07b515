"""WANN: NSGA-II against a hand-computed front, the shared-weight network against NumPy, the solver's contract,
and a search that must grow a hidden node of the right activation to solve its task."""

import importlib
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from evojax_rl import policies, shaping, solvers
from evojax_rl.solvers import neat_genome as genes

wann_lib = importlib.import_module("evojax_rl.solvers.wann")
NAN, INF = float("nan"), float("inf")

# --------------------------------------------------------------------------------------------------------------
# NSGA-II

# Front 0: A, B, C, H (none dominated); D (dominated by B and H) and F (by B and C) front 1; E (by D) front 2;
# G has a NaN objective and comes last, I an -inf one.
POINTS = {"A": (4.0, 1.0), "B": (3.0, 3.0), "C": (1.0, 4.0), "D": (2.0, 2.0), "E": (1.0, 1.0), "F": (0.0, 3.0),
          "G": (NAN, 5.0), "H": (3.5, 2.0), "I": (9.0, -INF)}


def test_nsga2_fronts_crowding_and_rank_by_hand():
    names = list(POINTS)
    objectives = jnp.asarray([POINTS[n] for n in names], jnp.float32)
    front = shaping.non_dominated_sort(objectives)
    assert dict(zip(names, np.asarray(front).tolist())) == {
        "A": 0, "B": 0, "C": 0, "H": 0, "D": 1, "F": 1, "E": 2, "G": 3, "I": 3}
    crowding = dict(zip(names, np.asarray(shaping.crowding_distance(objectives, front)).tolist()))
    # Front 0 by objective 1: C 1, B 3, H 3.5, A 4 (range 3); by objective 2: A 1, H 2, B 3, C 4 (range 3).
    # B: (3.5 - 1) / 3 + (4 - 2) / 3 = 1.5; H: (4 - 3) / 3 + (3 - 1) / 3 = 1.0; the ends A and C: inf.
    assert crowding["A"] == crowding["C"] == INF
    assert crowding["B"] == pytest.approx(1.5, rel=1e-6) and crowding["H"] == pytest.approx(1.0, rel=1e-6)
    assert crowding["D"] == crowding["F"] == crowding["E"] == INF      # fronts of one or two: all ends
    assert crowding["G"] == crowding["I"] == 0.0
    rank = dict(zip(names, np.asarray(shaping.nsga2_rank(objectives)).tolist()))
    # Front 0 by decreasing crowding (ties by index): A, C (inf), B (1.5), H (1.0); then D, F; E; G, I.
    assert sorted(rank, key=rank.get) == ["A", "C", "B", "H", "D", "F", "E", "G", "I"]


def test_nsga2_single_objective_is_a_sort_and_checks_its_input():
    values = jnp.asarray([[3.0], [1.0], [2.0], [NAN]])
    assert np.asarray(shaping.non_dominated_sort(values)).tolist() == [0, 2, 1, 3]
    assert np.asarray(shaping.nsga2_rank(values)).tolist() == [0, 2, 1, 3]
    with pytest.raises(ValueError, match=r"objectives must have shape \(pop_size, num_objectives\)"):
        shaping.nsga2_rank(jnp.zeros(4))


# --------------------------------------------------------------------------------------------------------------
# The network at a shared weight against a direct evaluation

REFERENCE = {
    "identity": lambda z: z,
    "step": lambda z: 1.0 if z > 0 else 0.0,
    "sin": lambda z: math.sin(max(-60.0, min(60.0, 5.0 * z))),
    "cos": lambda z: math.cos(max(-60.0, min(60.0, 5.0 * z))),
    "gauss": lambda z: math.exp(-5.0 * max(-3.4, min(3.4, z)) ** 2),
    "tanh": lambda z: math.tanh(max(-60.0, min(60.0, 2.5 * z))),
    "sigmoid": lambda z: 1.0 / (1.0 + math.exp(-max(-60.0, min(60.0, 5.0 * z)))),
    "negate": lambda z: -z,
    "abs": abs,
    "relu": lambda z: max(z, 0.0),
    # the authors' definitions (WANNRelease ann.py, applyAct), the default set
    "wann_sin": lambda z: math.sin(math.pi * z),
    "wann_cos": lambda z: math.cos(math.pi * z),
    "wann_gauss": lambda z: math.exp(-z * z / 2.0),
    "wann_tanh": math.tanh,
    "wann_sigmoid": lambda z: (math.tanh(z / 2.0) + 1.0) / 2.0,
}

# Two inputs and the bias pin (key -3), one output; hidden 1 (step), 2 (cos), 3 (negate) and 4 (gauss); a
# disabled connection that must not count. HAND_NODES_NEAT_PYTHON: the same with neat-python's cos and gauss.
HAND_NODES = [(0, 0.0, 1.0, "identity", "sum"), (1, 0.0, 1.0, "step", "sum"), (2, 0.0, 1.0, "wann_cos", "sum"),
              (3, 0.0, 1.0, "negate", "sum"), (4, 0.0, 1.0, "wann_gauss", "sum")]
HAND_NODES_NEAT_PYTHON = [(k, b, r, {"wann_cos": "cos", "wann_gauss": "gauss"}.get(a, a), g)
                          for k, b, r, a, g in HAND_NODES]
HAND_CONNS = [(0, -1, 0, 0.3, True), (1, -2, 0, 0.3, False), (2, -3, 1, 0.3, True), (3, -1, 1, 0.3, True),
              (4, 1, 2, 0.3, True), (5, -2, 2, 0.3, True), (6, 2, 3, 0.3, True), (7, 3, 0, 0.3, True),
              (8, -2, 4, 0.3, True), (9, 4, 0, 0.3, True), (10, 1, 0, 0.3, True)]


def reference_output(obs, weight, nodes=HAND_NODES):
    act = {key: name for key, _, _, name, _ in nodes}
    values = {-1: float(obs[0]), -2: float(obs[1]), -3: 1.0}

    def value(key):
        if key not in values:
            z = sum(weight * value(a) for _, a, b, _, enabled in HAND_CONNS if b == key and enabled)
            values[key] = REFERENCE[act[key]](z)
        return values[key]

    return math.tanh(value(0))


def test_the_default_activations_are_the_authors_definitions():
    assert wann_lib.ACTIVATIONS == genes.WANN_ACTIVATIONS
    z = np.linspace(-3.0, 3.0, 61).astype(np.float32)
    for name in (*genes.WANN_ACTIVATIONS, *genes.WANN_ACTIVATIONS_NEAT_PYTHON):
        np.testing.assert_allclose(np.asarray(genes.ACTIVATIONS[name](jnp.asarray(z))),
                                   [REFERENCE[name](float(v)) for v in z], rtol=1e-5, atol=1e-6, err_msg=name)


@pytest.mark.parametrize("activation_set", ["wann", "neat-python"])
def test_shared_weight_network_matches_numpy(activation_set):
    nodes, activations = ((HAND_NODES, genes.WANN_ACTIVATIONS) if activation_set == "wann"
                          else (HAND_NODES_NEAT_PYTHON, genes.WANN_ACTIVATIONS_NEAT_PYTHON))
    genome = genes.from_genes(3, nodes, HAND_CONNS, max_nodes=10, max_conns=14)
    policy = policies.wann_network(2, 1, 10, 14, **({} if activation_set == "wann" else {"activations": activations}))
    observations = np.random.default_rng(0).uniform(-1.5, 1.5, size=(12, 2)).astype(np.float32)
    members = wann_lib.expand(jax.tree_util.tree_map(lambda leaf: jnp.asarray(leaf)[None], genome),
                              wann_lib.WEIGHTS)
    assert members["conns"].shape == (6, 14, 5)

    def act(params, obs):
        return policy.apply(params, obs, policy.initial_carry(params), None)[0][0]

    actions = np.asarray(jax.jit(jax.vmap(jax.vmap(act, (None, 0)), (0, None)))(members, observations))
    for k, weight in enumerate(wann_lib.WEIGHTS):
        expected = [reference_output(obs, weight, nodes) for obs in observations]
        np.testing.assert_allclose(actions[k], expected, rtol=1e-5, atol=1e-6)


# --------------------------------------------------------------------------------------------------------------
# The solver: a tiny weight agnostic task that needs a hidden node. Inputs x on [-1, 1] (and the bias pin); the
# fitness is the squared correlation of the output with |x|, blind to the output's scale and sign, so that one
# topology can be right at every shared weight: x -> abs -> output scores 1 at all six. Networks without hidden
# nodes compute w x + c, whose correlation with |x| on the symmetric grid is 0 (a constant output scores 0).

XS = jnp.linspace(-1.0, 1.0, 9)
POP, MAX_NODES, MAX_CONNS = 32, 8, 12


def squared_correlation(out, target):
    out, target = out - jnp.mean(out), target - jnp.mean(target)
    var = jnp.mean(out ** 2)
    return jnp.where(var > 1e-12, jnp.mean(out * target) ** 2 / jnp.maximum(var * jnp.mean(target ** 2), 1e-30), 0.0)


@pytest.fixture(scope="module")
def tiny():
    policy = policies.wann_network(1, 1, MAX_NODES, MAX_CONNS, head="identity")
    solver = solvers.wann(POP, 1, 1, max_nodes=MAX_NODES, max_conns=MAX_CONNS)

    def outputs(params):
        carry = policy.initial_carry(params)
        return jax.vmap(lambda x: policy.apply(params, x[None], carry, None)[0][0])(XS)

    @jax.jit
    def generation(state, key):
        members, state = solver.ask(key, state)
        fitness = jax.vmap(lambda params: squared_correlation(outputs(params), jnp.abs(XS)))(members)
        return solver.tell(state, members, fitness), (members, fitness)

    # For the tuning: the mean squared error to |x| itself, which only the right weights make 0.
    mse = jax.jit(jax.vmap(lambda params: -jnp.mean((outputs(params) - jnp.abs(XS)) ** 2)))
    state = solver.init(jax.random.PRNGKey(0), policy.init(jax.random.PRNGKey(1), 1, 1))
    return {"policy": policy, "solver": solver, "mse": mse, "generation": generation, "state": state}


def test_ask_gives_every_genome_at_every_weight_and_never_trains_weights(tiny):
    solver, generation, state = tiny["solver"], tiny["generation"], tiny["state"]
    assert solver.pop_size == POP * 6
    for g in range(4):
        state, (members, fitness) = generation(state, jax.random.PRNGKey(10 + g))
        conns = np.asarray(members["conns"]).reshape(POP, 6, MAX_CONNS, 5)
        valid = ~np.isnan(conns[..., genes.INNOVATION])
        for k, w in enumerate(wann_lib.WEIGHTS):
            assert np.all(conns[:, k, :, genes.WEIGHT][valid[:, k]] == np.float32(w))
        # The members of a genome differ in their weights only.
        structure = np.delete(conns, genes.WEIGHT, axis=-1)
        np.testing.assert_array_equal(np.isnan(structure), np.isnan(structure[:, :1]).repeat(6, axis=1))
        np.testing.assert_array_equal(np.nan_to_num(structure, nan=-7), np.nan_to_num(structure[:, :1], nan=-7)
                                      .repeat(6, axis=1))
    population = state.population
    conns, nodes = np.asarray(population["conns"]), np.asarray(population["nodes"])
    valid = ~np.isnan(conns[..., genes.INNOVATION])
    assert np.all(conns[..., genes.WEIGHT][valid] == 1.0)                   # the stored genomes' weights
    node_valid = ~np.isnan(nodes[..., genes.KEY])
    keys = nodes[..., genes.KEY]
    assert np.all(nodes[..., genes.BIAS][node_valid] == 0.0)               # no biases either
    hidden = node_valid & (keys >= 1)
    assert hidden.any(), "four generations of add-node mutations grew no hidden node"
    allowed = {genes.activation_id(n) for n in wann_lib.ACTIVATIONS}
    assert set(nodes[..., genes.ACTIVATION][hidden].astype(int).tolist()) <= allowed
    assert np.all(nodes[..., genes.ACTIVATION][node_valid & (keys == 0)] == genes.activation_id("identity"))
    for p in range(POP):                                                    # feed-forward, no duplicate pairs
        genome = jax.tree_util.tree_map(lambda leaf: leaf[p], population)
        pairs = [tuple(row[1:3]) for row in conns[p][valid[p]]]
        assert len(pairs) == len(set(pairs))
        _, mask = genes.adjacency(genome, enabled_only=False)
        assert not np.any(np.diag(np.asarray(genes.reachability(mask))))
    mean, best = wann_lib.genome_fitness(state)
    np.testing.assert_allclose(np.asarray(mean), np.asarray(fitness).reshape(POP, 6).mean(axis=1), rtol=1e-6)
    np.testing.assert_allclose(np.asarray(best), np.asarray(fitness).reshape(POP, 6).max(axis=1))


def test_search_grows_the_hidden_node_the_task_needs(tiny):
    generation, state = tiny["generation"], tiny["state"]
    state, (_, fitness) = generation(state, jax.random.PRNGKey(100))
    assert float(jnp.max(fitness)) < 1e-6                  # no hidden node yet: |x| is out of reach
    for g in range(1, 30):
        state, _ = generation(state, jax.random.PRNGKey(100 + g))
    genome, mean = wann_lib.best_mean(state)
    assert float(mean) > 0.999, f"30 generations of 32 genomes found no weight agnostic |x| (best mean {float(mean)})"
    nodes = np.asarray(genome["nodes"])
    hidden = nodes[~np.isnan(nodes[:, genes.KEY]) & (nodes[:, genes.KEY] >= 1)]
    assert genes.activation_id("abs") in hidden[:, genes.ACTIVATION].astype(int).tolist()
    assert float(tiny["solver"].best(state)[1]) >= float(mean) - 1e-6


def test_tuning_the_shared_weight_then_every_weight(tiny):
    mse = tiny["mse"]
    # x -> abs -> output computes w |w x|: exactly |x| at w = 1 only.
    genome = jax.tree_util.tree_map(jnp.asarray, genes.from_genes(
        2, [(0, 0.0, 1.0, "identity", "sum"), (1, 0.0, 1.0, "abs", "sum")],
        [(0, -1, 0, 1.0, False), (1, -2, 0, 1.0, False), (2, -1, 1, 1.0, True), (3, 1, 0, 1.0, True)],
        max_nodes=MAX_NODES, max_conns=MAX_CONNS))
    weight, grid, scores = wann_lib.tune_shared_weight(mse, genome, points=9)
    assert grid.shape == scores.shape == (9,) and weight == pytest.approx(1.0) and scores.max() > -1e-9
    # Every weight tuned with CMA-ES, from a poor shared weight (0.5): the centre ends far better than it began.
    start = wann_lib.with_shared_weight(genome, 0.5)
    tuned, tuned_best, history = wann_lib.tune_weights(lambda members, key: mse(members), start,
                                                       solvers.cma_es(8, sigma=0.3), jax.random.PRNGKey(3),
                                                       generations=15)
    assert history.shape == (15,) and tuned["conns"].shape == (MAX_CONNS, 5)
    before, after = (float(mse(jax.tree_util.tree_map(lambda leaf: leaf[None], g))[0]) for g in (start, tuned))
    assert after > before / 10 and float(tuned_best) >= after - 1e-6
    # Only the enabled connections' weights moved.
    conns, tuned_conns = np.asarray(start["conns"]), np.asarray(tuned["conns"])
    valid = ~np.isnan(conns[:, genes.INNOVATION])
    moved = tuned_conns[valid, genes.WEIGHT] != conns[valid, genes.WEIGHT]
    enabled = conns[valid, genes.ENABLED] > 0.5
    assert moved.any() and not np.any(moved & ~enabled)
    # On the host (a score that is not traceable JAX: a host Gymnasium task's episodes) the same keys give the
    # same search, ask and tell jitted one generation at a time.
    def host_score(members, key):
        return jnp.asarray(np.asarray(mse(members)))      # np.asarray fails on a tracer: host only
    looped, looped_best, looped_history = wann_lib.tune_weights(host_score, start, solvers.cma_es(8, sigma=0.3),
                                                                jax.random.PRNGKey(3), generations=15, compiled=False)
    np.testing.assert_allclose(looped_history, history, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(np.asarray(looped["conns"][valid]), tuned_conns[valid], rtol=1e-5, atol=1e-6)
    with pytest.raises(Exception, match="TracerArrayConversionError|__array__"):
        wann_lib.tune_weights(host_score, start, solvers.cma_es(8, sigma=0.3), jax.random.PRNGKey(3), generations=2)


def test_wann_runs_through_evolve_on_cartpole_swingup():
    from evojax_rl import tasks
    from evojax_rl.evolve import evolve

    task = tasks.make("cartpole_swingup")
    policy = policies.wann_network(5, 1, 10, 14)
    solver = solvers.wann(4, 5, 1, max_nodes=10, max_conns=14, weights=(-1.0, 1.0))
    result = evolve(task, policy, solver, generations=2, episode_length=20, eval_episodes=2)
    assert result.history["max_return"].shape == (2,)
    assert np.isfinite(result.evaluations[-1]["mean"])
    center = result.center
    used = np.asarray(center["conns"])[~np.isnan(np.asarray(center["conns"])[:, genes.INNOVATION])]
    assert set(np.unique(used[:, genes.WEIGHT]).tolist()) <= {-1.0, 1.0}   # the champion at one shared weight


# --------------------------------------------------------------------------------------------------------------
# Validation


@pytest.mark.parametrize("kwargs, message", [
    (dict(max_nodes=3), r"wann: max_nodes must be >= num_inputs \+ bias \+ num_outputs = 4"),
    (dict(max_conns=2), r"wann: max_conns must be >= \(num_inputs \+ bias\) \* num_outputs = 3"),
    (dict(weights=()), r"wann: weights must be a non-empty sequence of finite numbers"),
    (dict(weights=(1.0, float("nan"))), r"wann: weights must be a non-empty sequence of finite numbers"),
    (dict(activation_options=("sigmoid", "gaus")), r"unknown activation 'gaus' in activation_options: choose "
                                                    r"from .*gauss"),
    (dict(output_activation="tanhh"), r"unknown activation 'tanhh' in output_activation"),
    (dict(cull_ratio=1.0), r"wann: cull_ratio must be a number in \[0, 1\), got 1.0"),
    (dict(elite_ratio=-0.1), r"wann: elite_ratio must be a number in \[0, 1\], got -0.1"),
    (dict(tournament_size=0), r"wann: tournament_size must be an int >= 1, got 0"),
    (dict(bias="yes"), r"wann: bias must be True or False, got 'yes'"),
    (dict(add_conn_prob=0, add_node_prob=0, enable_prob=0, mutate_activation_prob=0),
     r"must not all be 0 \(each child gets exactly one of these changes\)"),
])
def test_invalid_settings_name_the_argument_and_what_is_allowed(kwargs, message):
    sizes = dict(max_nodes=8, max_conns=8)
    with pytest.raises(ValueError, match=message):
        solvers.wann(8, 2, 1, **{**sizes, **kwargs})


def test_init_checks_the_template_against_the_solver():
    solver = solvers.wann(8, 2, 1, max_nodes=8, max_conns=8)
    with pytest.raises(ValueError, match=r"wann: params\['nodes'\] must have shape \(8, 5\)"):
        solver.init(jax.random.PRNGKey(0), policies.wann_network(2, 1, 9, 8).init(jax.random.PRNGKey(0), 2, 1))
    with pytest.raises(ValueError, match=r"wann: the policy's genome has 2 input pins, the solver's 3"):
        solver.init(jax.random.PRNGKey(0),
                    policies.wann_network(2, 1, 8, 8, bias=False).init(jax.random.PRNGKey(0), 2, 1))
    with pytest.raises(ValueError, match=r"wann: fitness must have shape \(48,\)"):
        state = solver.init(jax.random.PRNGKey(0), policies.wann_network(2, 1, 8, 8).init(jax.random.PRNGKey(0), 2, 1))
        members, state = solver.ask(jax.random.PRNGKey(1), state)
        solver.tell(state, members, jnp.zeros(8))


def test_a_run_config_builds_wann_with_its_policy():
    from evojax_rl import config as config_lib
    from evojax_rl import runner

    task, policy, solver = runner.build({"task": "cartpole_swingup", "solver": "wann", "pop_size": 4,
                                         "solver_options": {"weights": [-1.0, 1.0], "max_nodes": 12}})
    assert (solver.name, solver.pop_size, policy.name) == ("wann", 8, "wann_network")
    params = policy.init(jax.random.PRNGKey(0), task.obs_size, task.action_size)
    assert params["nodes"].shape == (12, 5) and params["conns"].shape == (6 + 3 * runner.NEAT_SPARE_NODES, 5)
    solver.init(jax.random.PRNGKey(0), params)                 # the policy's and the solver's genomes agree
    with pytest.raises(ValueError, match=r"solver_options for wann: unknown key 'weight'; allowed: .*weights"):
        runner.build({"task": "cartpole_swingup", "solver": "wann", "solver_options": {"weight": [1.0]}})
    with pytest.raises(ValueError, match=r"sigma is not a setting of solver 'wann' \(it trains no weight"):
        config_lib.resolve({"task": "cartpole_swingup", "solver": "wann", "sigma": 0.1})
