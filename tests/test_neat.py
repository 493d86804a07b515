"""NEAT's genetic operators and population steps, exact against hand-made genomes and reference algorithms."""

import importlib
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from evojax_rl import policies
from evojax_rl.solvers import neat_genome as genes

# The module (evojax_rl.solvers.neat is the factory function once the package is imported).
neat_lib = importlib.import_module("evojax_rl.solvers.neat")
NAN = float("nan")


def genome(nodes, conns, max_nodes=8, max_conns=8, num_inputs=2):
    return jax.tree_util.tree_map(jnp.asarray, genes.from_genes(num_inputs, nodes, conns, max_nodes=max_nodes,
                                                                max_conns=max_conns))


# Hand-made pair for crossover and distance: A's hidden node 7 is excess (beyond B's largest key 4), B's 4 is
# disjoint; connections 3, 8 of A and 2, 5 of B are disjoint, B's 9 is excess.
A = genome([(0, 0.5, 1.0, "sigmoid", "sum"), (3, -1.0, 1.0, "tanh", "sum"), (7, 0.2, 1.0, "sigmoid", "sum")],
           [(0, -1, 0, 1.0, True), (1, -2, 0, -0.5, True), (3, -1, 3, 2.0, False), (8, 3, 0, 0.3, True)])
B = genome([(0, 0.1, 1.5, "sigmoid", "sum"), (3, -1.0, 1.0, "sigmoid", "sum"), (4, 0.0, 1.0, "sigmoid", "sum")],
           [(0, -1, 0, 0.5, True), (1, -2, 0, -0.5, False), (2, -2, 4, 1.0, True), (5, 4, 0, 1.0, True),
            (9, -1, 4, 1.0, True)])


def test_compatibility_distance_by_hand():
    # nodes: matched 0 (|0.5-0.1| + |1-1.5| = 0.9) and 3 (activation differs: 1); disjoint 4, excess 7; n = 3.
    # conns: matched 0 (0.5) and 1 (enabled differs: 1); disjoint 3, 8, 2, 5; excess 9; m = 5.
    expected = (0.5 * 1.9 + 1.0 * 1 + 2.0 * 1) / 3 + (0.5 * 1.5 + 1.0 * 4 + 2.0 * 1) / 5
    for a, b in ((A, B), (B, A)):
        got = genes.distance(a, b, disjoint_coefficient=1.0, excess_coefficient=2.0, weight_coefficient=0.5)
        assert float(got) == pytest.approx(expected, rel=1e-6)
    assert float(genes.distance(A, A, disjoint_coefficient=1.0, excess_coefficient=2.0, weight_coefficient=0.5)) == 0


def test_compatibility_distance_matches_neat_python():
    neat = pytest.importorskip("neat", reason="neat-python is the optional reference for the distance")
    from types import SimpleNamespace

    from neat.genes import DefaultConnectionGene, DefaultNodeGene
    from neat.genome import DefaultGenome

    config = SimpleNamespace(compatibility_disjoint_coefficient=1.0, compatibility_weight_coefficient=0.5)

    def to_neat(ours):
        g = DefaultGenome(0)
        for key, bias, response, act, agg in np.asarray(ours["nodes"]):
            if np.isnan(key) or key < 0:
                continue
            node = DefaultNodeGene(int(key))
            node.bias, node.response, node.time_constant = float(bias), float(response), 1.0
            node.activation, node.aggregation = genes.ACTIVATION_NAMES[int(act)], genes.AGGREGATION_NAMES[int(agg)]
            g.nodes[int(key)] = node
        for innovation, a, b, w, enabled in np.asarray(ours["conns"]):
            if np.isnan(innovation):
                continue
            conn = DefaultConnectionGene((int(a), int(b)), innovation=int(innovation))
            conn.weight, conn.enabled = float(w), bool(enabled > 0.5)
            g.connections[(int(a), int(b))] = conn
        return g

    del neat
    # neat-python keys connections by (in, out), so its "matching" is by pair; the genomes here give every pair
    # one innovation, so both alignments agree.
    ours = genes.distance(A, B, disjoint_coefficient=1.0, excess_coefficient=1.0, weight_coefficient=0.5)
    assert float(ours) == pytest.approx(to_neat(A).distance(to_neat(B), config), rel=1e-6)


def test_crossover_aligns_by_innovation():
    uniform_nodes = jnp.zeros((8, 5)).at[3].set(0.9)        # node 3 (row 3, after pins -2, -1 and node 0) keeps A's
    uniform_conns = jnp.zeros((8, 6)).at[0, :5].set(0.9)    # connection 0 keeps A's weight and enabled
    uniform_conns = uniform_conns.at[:, 5].set(0.5)          # the 75% disable draw: 0.5 < 0.75, so disable
    child = genes.crossover(uniform_nodes, uniform_conns, A, B)
    expected_nodes = np.asarray(A["nodes"]).copy()
    expected_nodes[2, 1:] = np.asarray(B["nodes"])[2, 1:]   # node 0: B's bias and response (matched, u < 0.5)
    np.testing.assert_array_equal(np.asarray(child["nodes"]), expected_nodes)
    conns = np.asarray(child["conns"])
    # The child has exactly A's genes (innovations 0, 1, 3, 8): disjoint and excess genes of B are not inherited.
    np.testing.assert_array_equal(conns[:4, :3], np.asarray(A["conns"])[:4, :3])
    assert np.isnan(conns[4:, 0]).all()
    assert conns[0, 3:].tolist() == [1.0, 1.0]                # A's weight, enabled in both parents: stays enabled
    assert conns[1, 3:].tolist() == [-0.5, 0.0]               # B's attributes; disabled in B -> disabled
    assert conns[2, 3:].tolist() == [2.0, 0.0] and conns[3, 3:].tolist() == pytest.approx([0.3, 1.0])
    # With the disable draw above 0.75 the matched gene takes the chosen parent's enabled flag as it is.
    kept = genes.crossover(uniform_nodes, uniform_conns.at[:, 5].set(0.8), A, B)
    assert np.asarray(kept["conns"])[1, 4] == 0.0 and np.asarray(kept["conns"])[0, 4] == 1.0


def test_innovation_numbering_is_shared_by_identical_mutations():
    markings = jnp.asarray([5, NAN, 3, 5, 3, 7], jnp.float32)
    node, inn_in, inn_out, next_node, next_innovation = neat_lib.number_splits(markings, 10, 20)
    ok = ~np.isnan(np.asarray(markings))
    assert np.asarray(node)[ok].tolist() == [11, 10, 11, 10, 12]
    assert np.asarray(inn_in)[ok].tolist() == [22, 20, 22, 20, 24]
    assert np.asarray(inn_out)[ok].tolist() == [23, 21, 23, 21, 25]
    assert (int(next_node), int(next_innovation)) == (13, 26)
    a = jnp.asarray([1, NAN, -1, 1, -1], jnp.float32)
    b = jnp.asarray([2, NAN, 0, 2, 3], jnp.float32)
    innovation, next_innovation = neat_lib.number_connections(a, b, 30)
    assert np.asarray(innovation)[[0, 2, 3, 4]].tolist() == [32, 30, 32, 31]
    assert int(next_innovation) == 33


def reference_speciate(values, old_reps, threshold, next_key, max_species=None):
    """neat-python 2.0's speciate, with |a - b| as the distance; old_reps: {species key: value}. With
    ``max_species`` species at most (our slots), a genome that would found one joins its closest instead."""
    unspeciated = list(range(len(values)))
    reps, members = {}, {}
    for key in sorted(old_reps):
        distances = [abs(old_reps[key] - values[i]) for i in unspeciated]
        chosen = unspeciated[int(np.argmin(distances))]
        reps[key], members[key] = chosen, [chosen]
        unspeciated.remove(chosen)
    while unspeciated:
        i = unspeciated.pop(0)
        candidates = [(abs(values[reps[key]] - values[i]), key) for key in reps
                      if abs(values[reps[key]] - values[i]) < threshold]
        if candidates:
            members[min(candidates)[1]].append(i)
        elif max_species is not None and len(reps) >= max_species:
            members[min((abs(values[reps[key]] - values[i]), key) for key in reps)[1]].append(i)
        else:
            reps[next_key], members[next_key] = i, [i]
            next_key += 1
    return reps, members


@pytest.mark.parametrize("slots, threshold", [(12, 1.3), (6, 0.3)])   # the second fills every slot
def test_species_assignment_matches_neat_python_speciate(slots, threshold):
    rng = np.random.default_rng(3)
    values = rng.uniform(0, 10, 40).astype(np.float32)
    # Two existing species in slots 5 and 2 (keys 4 and 7) with representatives from the last generation.
    alive = np.zeros(slots, bool)
    alive[[2, 5]] = True
    key = np.zeros(slots, np.int32)
    key[2], key[5] = 7, 4
    reps = np.zeros(slots, np.float32)
    reps[2], reps[5] = 8.5, 1.0
    fields = {"alive": jnp.asarray(alive), "key": jnp.asarray(key), "created": jnp.zeros(slots, jnp.int32),
              "last_improved": jnp.zeros(slots, jnp.int32), "best": jnp.zeros(slots),
              "representatives": {"x": jnp.asarray(reps)}, "next_key": jnp.asarray(8)}
    found = neat_lib.speciate({"x": jnp.asarray(values)}, fields, threshold, 5,
                              distance=lambda a, b: jnp.abs(a["x"] - b["x"]))
    expected_reps, expected_members = reference_speciate(values.tolist(), {4: 1.0, 7: 8.5}, threshold, 8,
                                                         max_species=slots)
    assert (len(expected_reps) == slots) == (threshold < 1)      # the case is what it says
    species = np.asarray(found["species"])
    slot_keys = np.asarray(found["key"])
    got_members = {}
    for i, slot in enumerate(species):
        got_members.setdefault(int(slot_keys[slot]), []).append(i)
    assert got_members == {key: sorted(members) for key, members in expected_members.items()}
    alive_after = np.asarray(found["alive"])
    assert sorted(slot_keys[alive_after].tolist()) == sorted(expected_reps)
    rep_values = np.asarray(found["representatives"]["x"])
    for slot in np.flatnonzero(alive_after):
        assert rep_values[slot] == values[expected_reps[int(slot_keys[slot])]]
    assert int(found["next_key"]) == max(expected_reps) + 1
    assert np.asarray(found["created"])[alive_after & ~alive].tolist() == [5] * (alive_after & ~alive).sum()


def test_spawn_matches_hand_computation_and_neat_python():
    # Species 0: mean fitness 3.5, species 1: mean 11; min 1, max 14 -> adjusted 2.5/13 and 10/13 (fitness
    # sharing normalised as neat-python); shares 2 and 8 of 10; halfway from sizes 6, 4 -> 4 and 6.
    adjusted = jnp.asarray([2.5 / 13, 10 / 13, 0.0])
    spawn = neat_lib.offspring(adjusted, jnp.asarray([6.0, 4.0, 0.0]), jnp.asarray([True, True, False]),
                               jnp.asarray([0, 1, 2]), pop_size=10, min_size=1, elitism=0)
    assert np.asarray(spawn).tolist() == [4, 6, 0]
    reproduction = pytest.importorskip("neat.reproduction", reason="neat-python is the optional spawn reference")
    # pop_size and min_size traced, so that the 30 cases share one compilation.
    spawn_of = jax.jit(lambda af, sizes, remaining, pop_size, min_size: neat_lib.offspring(
        af, sizes, remaining, jnp.arange(8), pop_size=pop_size, min_size=min_size, elitism=0))
    rng = np.random.default_rng(0)
    for trial in range(30):
        count = int(rng.integers(1, 7))
        pop_size = int(rng.integers(count * 2, 60))
        af = rng.uniform(0, 1, count) * (trial % 5 != 0)       # some trials with all-zero adjusted fitness
        sizes = rng.multinomial(pop_size - count, np.ones(count) / count) + 1
        min_size = int(rng.integers(1, 3))
        reference = reproduction.DefaultReproduction.compute_spawn(af.tolist(), sizes.tolist(), pop_size, min_size)
        reference = reproduction.DefaultReproduction._adjust_spawn_exact(None, reference, pop_size, min_size)
        got = spawn_of(jnp.asarray(np.pad(af, (0, 8 - count)), jnp.float32),
                       jnp.asarray(np.pad(sizes, (0, 8 - count)), jnp.float32), jnp.arange(8) < count,
                       jnp.asarray(pop_size), jnp.asarray(min_size))
        assert np.asarray(got)[:count].tolist() == reference, (af, sizes, pop_size, min_size)
        assert int(np.sum(got)) == pop_size


def test_stagnation_spares_the_elite_species():
    alive = jnp.asarray([True, True, True, False])
    fitness = jnp.asarray([5.0, 1.0, 3.0, 0.0])
    last_improved = jnp.asarray([0, 0, 10, 0])
    # Generation 20, max_stagnation 15: species 0 and 1 are stale; with species_elitism 1 the fittest (0) is
    # spared; species 2 improved at 10.
    stagnant = neat_lib.stagnation(alive, fitness, last_improved, 20, max_stagnation=15, species_elitism=1)
    assert np.asarray(stagnant).tolist() == [False, True, False, False]
    stagnant = neat_lib.stagnation(alive, fitness, last_improved, 20, max_stagnation=15, species_elitism=0)
    assert np.asarray(stagnant).tolist() == [True, True, False, False]
    # species_elitism 3: no removal may bring the count below 3.
    stagnant = neat_lib.stagnation(alive, fitness, last_improved, 20, max_stagnation=15, species_elitism=3)
    assert not np.asarray(stagnant).any()


@pytest.fixture(scope="module")
def split_everything():
    """One input, one output, every child splits a connection: pop 8, 1 generation."""
    policy = policies.neat_network(1, 1, 4, 6)
    solver = neat_lib.neat(8, 1, 1, max_nodes=4, max_conns=6, node_add_prob=1.0, node_delete_prob=0.0,
                           conn_add_prob=0.0, conn_delete_prob=0.0, enabled_mutate_rate=0.0, elitism=0)
    key = jax.random.PRNGKey(0)
    state = jax.jit(solver.init)(key, policy.init(key, 1, 1))
    population = state.population            # what the first ask returns
    state = jax.jit(solver.tell)(state, population, jnp.arange(8, dtype=jnp.float32))
    children, state = jax.jit(solver.ask)(jax.random.PRNGKey(1), state)
    return solver, state, population, children


def test_one_generation_of_splits_shares_markings(split_everything):
    solver, state, population, children = split_everything
    # The initial genomes: pins -1, output 0, one connection (innovation 0).
    assert np.asarray(population["conns"][:, 0, :3]).tolist() == [[0, -1, 0]] * 8
    # Every child split connection 0: node key 1, innovations 1 (-1 -> 1, weight 1) and 2 (1 -> 0), the old
    # connection disabled; one set of markings for all eight.
    conns = np.asarray(children["conns"])
    assert (conns[:, :3, :3] == [[0, -1, 0], [1, -1, 1], [2, 1, 0]]).all()
    assert (conns[:, :3, 4] == [0, 1, 1]).all()
    assert np.asarray(children["nodes"][:, :3, 0]).tolist() == [[-1, 0, 1]] * 8
    assert (int(state.next_node_key), int(state.next_innovation)) == (2, 3)
    champion = solver.center(state)
    assert np.asarray(champion["nodes"]).shape == (4, 5)


def one_generation(**settings):
    """The children of the first generation of pop 4 (one input, one output), every parent equally fit."""
    policy = policies.neat_network(1, 1, 4, 6)
    solver = neat_lib.neat(4, 1, 1, max_nodes=4, max_conns=6, node_delete_prob=0.0, conn_add_prob=0.0,
                           conn_delete_prob=0.0, enabled_mutate_rate=0.0, elitism=0, **settings)
    key = jax.random.PRNGKey(0)
    state = solver.init(key, policy.init(key, 1, 1))
    state = solver.tell(state, state.population, jnp.zeros(4))
    return jax.tree_util.tree_map(np.asarray, solver.ask(jax.random.PRNGKey(1), state)[0])


def test_a_split_takes_a_disabled_connection_and_surer_connects_an_unconnected_genome():
    # neat-python 2.0 splits any connection: the only one here is disabled, and every child splits it.
    children = one_generation(node_add_prob=1.0, enabled_default=False)
    assert (children["conns"][:, :3, :3] == [[0, -1, 0], [1, -1, 1], [2, 1, 0]]).all()
    assert (children["conns"][:, :3, 4] == [0, 1, 1]).all()
    # With nothing to split, the surer variant (single_structural_mutation's default) adds a connection instead.
    children = one_generation(node_add_prob=1.0, initial_connection="unconnected", single_structural_mutation=True)
    assert (children["conns"][:, 0, 1:3] == [-1, 0]).all() and np.isnan(children["conns"][:, 1:, 0]).all()
    assert np.isnan(children["nodes"][:, 2:, 0]).all()            # no hidden node
    children = one_generation(node_add_prob=1.0, initial_connection="unconnected")
    assert np.isnan(children["conns"][:, :, 0]).all()              # without surer: nothing


def test_settings_errors_name_the_key():
    with pytest.raises(ValueError, match="unknown setting 'conn_add_prb'.*did you mean 'conn_add_prob'"):
        neat_lib.neat(10, 2, 1, max_nodes=8, max_conns=8, conn_add_prb=0.5)
    with pytest.raises(ValueError, match="node_add_prob must be a number in \\[0, 1\\], got 1.5"):
        neat_lib.neat(10, 2, 1, max_nodes=8, max_conns=8, node_add_prob=1.5)
    with pytest.raises(ValueError, match="max_nodes must be >= num_inputs \\+ num_outputs \\+ num_hidden = 5"):
        neat_lib.neat(10, 2, 1, max_nodes=4, max_conns=8, num_hidden=2)
    with pytest.raises(ValueError, match="max_conns must be >= the 6 connections"):
        neat_lib.neat(10, 3, 2, max_nodes=8, max_conns=4)
    with pytest.raises(ValueError, match="activation_default 'tanh' must be one of activation_options"):
        neat_lib.neat(10, 2, 1, max_nodes=8, max_conns=8, activation_default="tanh")
    with pytest.raises(ValueError, match="max_species \\(8\\) x max\\(min_species_size, elitism\\) \\(2\\)"):
        neat_lib.neat(10, 2, 1, max_nodes=8, max_conns=8, max_species=8, elitism=2)
    assert math.isfinite(neat_lib.SETTINGS["compatibility_threshold"][0])
