"""WANN: weight agnostic neural network search, on the padded NEAT genome.

Gaier & Ha (2019), "Weight Agnostic Neural Networks", NeurIPS 2019 (arXiv:1906.04358), with the settings of the
authors' code (google/brain-tokyo-workshop, ``WANNRelease``, ``p/default_wan.json``). The search looks for
topologies that perform with one weight value shared by every connection; no weight is ever trained in it.
A genome is :mod:`evojax_rl.solvers.neat_genome`'s padded arrays; its weight column means nothing here (kept at
1.0), the activations are evolved.

Evaluation over shared weights (sec. 3, "Topology search", step 2). ``ask`` returns every genome once per
shared weight ``w`` of ``weights``: ``pop_size * len(weights)`` members, member ``p * W + k`` being genome ``p``
with every connection's weight set to ``weights[k]`` (:func:`with_shared_weight`). The task scores members
like any other candidates (:func:`evojax_rl.policies.wann_network`, ``neat_network`` with a bias pin, runs
them unchanged; the weights are one more vmapped axis, as episodes per candidate are), and ``tell`` takes
their fitness ``[pop_size * W]`` and reduces it per genome to the mean and the max over the weights.
``evolve`` therefore knows nothing of WANN: the solver's ``pop_size`` is the member count.

One generation (sec. 3; the authors' ``wann_src/wann.py`` and ``_variation.py`` for what the paper leaves open):

1. Ranking (``ask``, sec. 3 "Performance and complexity"): NSGA-II non-dominated sorting and crowding
   distance (:func:`evojax_rl.shaping.nsga2_rank`) on (mean fitness, -connections) with probability
   ``complexity_prob`` (the code's ``alg_probMoo``, 0.8), else on (mean fitness, max fitness); connections
   are the enabled ones, a genome without any counted as one (the code's rule: an empty network would
   always be Pareto-optimal). The code ranks on ``1 / connections``; the order of fronts is the same, only
   the crowding distances differ.
2. Selection: the worst ``cull_ratio`` of the ranked genomes leave the breeding pool; the best
   ``floor(elite_ratio * pool)`` pass unchanged; every other child is a copy of the winner of a tournament
   of ``tournament_size`` genomes drawn uniformly (with replacement) from the pool. No crossover (the
   code's ``prob_crossover`` is 0).
3. Variation (sec. 3 "Topology search"): exactly one of four changes per child, chosen with the
   probabilities ``add_conn_prob``, ``add_node_prob``, ``enable_prob``, ``mutate_activation_prob`` (divided by
   their sum): add a connection between two unconnected nodes that keeps the network feed-forward (uniform
   over every such pair, so it fails only when there is none), insert a node by splitting an enabled
   connection (:func:`~evojax_rl.solvers.neat_genome.split_connection`, its activation drawn from
   ``activation_options``), enable a disabled connection, or give a hidden node another activation of
   ``activation_options``. Historical markings are shared within a generation as in :mod:`.neat`
   (:func:`~evojax_rl.solvers.neat.number_splits`, :func:`~evojax_rl.solvers.neat.number_connections`).

Initial population: the inputs and outputs, every input connected to every output, each connection enabled
with probability ``initial_enable_prob`` (the code's ``prob_initEnable``, 0.5 in ``default_wan.json``). The
outputs never change activation (the code's rule); ``output_activation`` defaults to ``identity`` so that a
``tanh`` head (``policies.continuous``) gives the code's tanh output for cart-pole swing-up. The code's bias
input is :func:`evojax_rl.policies.wann_network`'s constant pin.

Activations: the default :data:`ACTIVATIONS` are the code's definitions (``ann.py``): ``wann_sin`` is
``sin(pi z)``, ``wann_cos`` ``cos(pi z)``, ``wann_gauss`` ``exp(-z^2 / 2)``, ``wann_tanh`` ``tanh(z)``,
``wann_sigmoid`` ``(tanh(z / 2) + 1) / 2``, ``step`` the unsigned step, and the paper's "inverse" is ``negate``
(-z), as the code computes it. :data:`~evojax_rl.solvers.neat_genome.WANN_ACTIVATIONS_NEAT_PYTHON` is the same
set with neat-python's steeper ``sin(5 z)``, ``cos(5 z)``, ``exp(-5 z^2)``, ``tanh(2.5 z)``, ``sigmoid(5 z)``.

Where this differs from the authors' code: the new connection is uniform over all acyclic pairs (the code
draws a source, then a destination in a later layer). Fixed rows: a change that needs a node or connection row
where there is none leaves the child unchanged.

``center`` is the champion of the last evaluated generation (highest mean fitness over the weights) with its
best weight of ``weights``; ``best`` the best member ever evaluated (a genome at one weight) with its raw
fitness; :func:`best_mean` the genome with the highest mean fitness so far (weight column 1.0). After the
search, :func:`tune_shared_weight` and :func:`tune_weights` give the paper's "tuned shared weight" and "tuned
weights" columns (sec. 4, tables 1 and 2).
"""

from __future__ import annotations

import math
import numbers
from typing import Callable, NamedTuple, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from evojax_rl.shaping import nsga2_rank, rankable
from evojax_rl.solvers import base
from evojax_rl.solvers import neat_genome as genes
from evojax_rl.solvers.neat import initial_pairs, number_connections, number_splits
from evojax_rl.suggest import closest_hint

# The source's shared weights ("alg_wDist": "standard": double, same and half signal of either sign).
WEIGHTS = (-2.0, -1.0, -0.5, 0.5, 1.0, 2.0)
# The source's hidden activation set (sec. 3; cart-pole swing-up's h_act), as its code defines them.
ACTIVATIONS = genes.WANN_ACTIVATIONS
# The four changes of the variation step, in the order of their probabilities.
MUTATIONS = ("add_conn", "add_node", "enable", "mutate_activation")

NAME = "wann"


class WannState(NamedTuple):
    """The solver state (``P`` genomes, ``W`` shared weights)."""

    population: dict          # {"nodes": [P, N, 5], "conns": [P, C, 5]}: the last asked genomes, weights 1.0
    fitness: jax.Array        # [P, W] raw fitness of each genome at each shared weight (-inf before a tell)
    next_node_key: jax.Array  # int32 counters of the historical markings
    next_innovation: jax.Array
    best: base.BestSoFar      # the best member so far: a genome at one shared weight, its raw fitness
    best_mean: base.BestSoFar  # the genome of the highest mean fitness over the weights so far (weights 1.0)
    generation: jax.Array     # int32 number of tells so far


def _fail(argument: str, allowed: str, value) -> None:
    raise ValueError(f"{NAME}: {argument} must be {allowed}, got {value!r}")


def _integer(value, argument: str, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < minimum:
        _fail(argument, f"an int >= {minimum}", value)
    return int(value)


def _number(value, argument: str, low: float, high: float, *, include_low: bool = True) -> float:
    ok = isinstance(value, numbers.Real) and not isinstance(value, bool) and math.isfinite(value)
    if not ok or not ((value >= low if include_low else value > low) and value <= high):
        _fail(argument, f"a number in {'[' if include_low else '('}{low:g}, {high:g}]", value)
    return float(value)


def _activations(values, argument: str) -> tuple[str, ...]:
    values = (values,) if isinstance(values, str) else values
    if not isinstance(values, (tuple, list)) or not values:
        _fail(argument, f"a non-empty list of names from {', '.join(genes.ACTIVATION_NAMES)}", values)
    for value in values:
        if value not in genes.ACTIVATION_NAMES:
            hint = closest_hint(value, genes.ACTIVATION_NAMES) if isinstance(value, str) else ""
            raise ValueError(f"{NAME}: unknown activation {value!r} in {argument}: choose from "
                             f"{', '.join(genes.ACTIVATION_NAMES)}{hint}")
    return tuple(dict.fromkeys(values))


def with_shared_weight(genome: dict, weight) -> dict:
    """``genome`` (one, or a batch with leading axes) with every connection's weight set to ``weight``
    (padding rows keep their NaN). Disabled connections get it too; the network ignores them."""
    conns = genome["conns"]
    valid = ~jnp.isnan(conns[..., genes.INNOVATION])
    weight = jnp.asarray(weight, conns.dtype)
    return {**genome, "conns": conns.at[..., genes.WEIGHT].set(jnp.where(valid, weight, conns[..., genes.WEIGHT]))}


def expand(population: dict, weights) -> dict:
    """Every genome of ``population`` (leading axis P) at every shared weight of ``weights`` [W]: members
    with leading axis ``P * W``, member ``p * W + k`` genome ``p`` at ``weights[k]``."""
    weights = jnp.asarray(weights, jnp.float32)
    members = jax.vmap(lambda genome: jax.vmap(lambda w: with_shared_weight(genome, w))(weights))(population)
    return jax.tree_util.tree_map(lambda leaf: leaf.reshape(-1, *leaf.shape[2:]), members)


def enabled_connections(genome: dict) -> jax.Array:
    """The number of valid, enabled connections of one genome (int32; vmap for a population)."""
    conns = genome["conns"]
    return jnp.sum(genes.conn_valid(conns) & (conns[:, genes.ENABLED] > 0.5)).astype(jnp.int32)


def wann(pop_size: int, num_inputs: int, num_outputs: int, *, max_nodes: int, max_conns: int,
         weights: Sequence[float] = WEIGHTS, bias: bool = True, activation_options: Sequence[str] = ACTIVATIONS,
         output_activation: str = "identity", initial_enable_prob: float = 0.5, add_conn_prob: float = 0.20,
         add_node_prob: float = 0.25, enable_prob: float = 0.05, mutate_activation_prob: float = 0.50,
         complexity_prob: float = 0.80, cull_ratio: float = 0.2, elite_ratio: float = 0.2,
         tournament_size: int = 8) -> base.Solver:
    """Builds WANN.

    Args:
      pop_size: genomes per generation (>= 2); ``ask`` returns ``pop_size * len(weights)`` members.
      num_inputs: the task's ``obs_size``.
      num_outputs: output nodes, the head's units for the task's ``action_size``.
      max_nodes: node rows per genome, input pins included (>= num_inputs + bias + num_outputs).
      max_conns: connection rows per genome (>= (num_inputs + bias) * num_outputs, the initial ones).
      weights: the shared weight values every genome is evaluated at. Default :data:`WEIGHTS`
        ``(-2, -1, -0.5, 0.5, 1, 2)``.
      bias: the genome has one more input pin, the constant 1 of :func:`evojax_rl.policies.wann_network`'s
        ``bias`` (the source's bias node; it too carries the shared weight). Must match the policy's. Default
        True.
      activation_options: the activations of new and mutated hidden nodes, names of
        :data:`~evojax_rl.solvers.neat_genome.ACTIVATIONS`. Default :data:`ACTIVATIONS` (the paper's ten, as its
        code defines them; :data:`~evojax_rl.solvers.neat_genome.WANN_ACTIVATIONS_NEAT_PYTHON` for neat-python's).
      output_activation: the outputs' activation (never mutated). Default ``"identity"``.
      initial_enable_prob: probability that an initial input-to-output connection is enabled. Default 0.5.
      add_conn_prob, add_node_prob, enable_prob, mutate_activation_prob: the weights of the four changes of
        the variation step (>= 0, not all 0). Defaults 0.20, 0.25, 0.05, 0.50.
      complexity_prob: probability that a generation ranks on (mean, -connections) rather than (mean, max).
        Default 0.8.
      cull_ratio: the fraction of worst-ranked genomes that do not breed, in [0, 1). Default 0.2.
      elite_ratio: the fraction of the breeding pool copied unchanged, in [0, 1]. Default 0.2.
      tournament_size: genomes per tournament (>= 1). Default 8.

    Returns:
      A :class:`~evojax_rl.solvers.base.Solver` named ``"wann"`` whose ``pop_size`` is
      ``pop_size * len(weights)``; its state is :class:`WannState`. ``init`` takes the template genome of
      :func:`evojax_rl.policies.wann_network` (or ``neat_network``) and checks its shapes and input pins.
    """
    genomes = base.check_pop_size(pop_size, solver=NAME)
    num_inputs = _integer(num_inputs, "num_inputs", 1)
    if not isinstance(bias, bool):
        _fail("bias", "True or False", bias)
    num_inputs += bias                 # the genome's input pins from here on
    num_outputs = _integer(num_outputs, "num_outputs", 1)
    max_nodes = _integer(max_nodes, "max_nodes", 1)
    max_conns = _integer(max_conns, "max_conns", 1)
    if max_nodes < num_inputs + num_outputs:
        raise ValueError(f"{NAME}: max_nodes must be >= num_inputs + bias + num_outputs = "
                         f"{num_inputs + num_outputs} (input pins are node rows too), got {max_nodes}")
    pairs = initial_pairs(num_inputs, num_outputs, 0, direct=True, feed_forward=True)
    if max_conns < len(pairs):
        raise ValueError(f"{NAME}: max_conns must be >= (num_inputs + bias) * num_outputs = {len(pairs)} (the "
                         f"initial connections), got {max_conns}")
    if isinstance(weights, (str, bytes)) or not isinstance(weights, Sequence) or not weights or not all(
            isinstance(w, numbers.Real) and not isinstance(w, bool) and math.isfinite(w) for w in weights):
        _fail("weights", "a non-empty sequence of finite numbers, e.g. (-2, -1, -0.5, 0.5, 1, 2)", weights)
    weight_values = tuple(float(w) for w in weights)
    num_weights = len(weight_values)
    options = _activations(activation_options, "activation_options")
    output_activation = _activations(output_activation, "output_activation")
    if len(output_activation) != 1:
        _fail("output_activation", "one activation name", output_activation)
    probs = tuple(_number(value, argument, 0.0, 1.0) for value, argument in (
        (add_conn_prob, "add_conn_prob"), (add_node_prob, "add_node_prob"), (enable_prob, "enable_prob"),
        (mutate_activation_prob, "mutate_activation_prob")))
    if sum(probs) <= 0:
        raise ValueError(f"{NAME}: add_conn_prob, add_node_prob, enable_prob and mutate_activation_prob must not "
                         f"all be 0 (each child gets exactly one of these changes), got {probs}")
    initial_enable_prob = _number(initial_enable_prob, "initial_enable_prob", 0.0, 1.0)
    complexity_prob = _number(complexity_prob, "complexity_prob", 0.0, 1.0)
    cull_ratio = _number(cull_ratio, "cull_ratio", 0.0, 1.0)
    if cull_ratio >= 1.0:
        _fail("cull_ratio", "a number in [0, 1)", cull_ratio)
    elite_ratio = _number(elite_ratio, "elite_ratio", 0.0, 1.0)
    tournament_size = _integer(tournament_size, "tournament_size", 1)
    pool = max(1, genomes - int(math.floor(cull_ratio * genomes)))
    elites = int(math.floor(elite_ratio * pool))
    members = genomes * num_weights
    option_ids = jnp.asarray([genes.activation_id(n) for n in options], jnp.float32)
    output_id = float(genes.activation_id(output_activation[0]))
    identity_id = float(genes.activation_id("identity"))
    sum_id = float(genes.aggregation_id("sum"))
    edges = jnp.cumsum(jnp.asarray(probs, jnp.float32)) / sum(probs)
    weight_array = jnp.asarray(weight_values, jnp.float32)

    # ------------------------------------------------------------------------------------------ initial genomes

    def initial_population(key):
        nodes = jnp.full((max_nodes, 5), jnp.nan, jnp.float32)
        keys = jnp.concatenate([jnp.arange(-num_inputs, 0), jnp.arange(num_outputs)]).astype(jnp.float32)
        count = num_inputs + num_outputs
        activation = jnp.where(keys < 0, identity_id, output_id)
        rows = jnp.stack([keys, jnp.zeros(count), jnp.ones(count), activation, jnp.full(count, sum_id)], axis=1)
        nodes = nodes.at[:count].set(rows)
        ends = jnp.asarray(pairs, jnp.float32)
        number = len(pairs)
        enabled = jax.random.uniform(key, (genomes, number)) < initial_enable_prob
        conns = jnp.full((genomes, max_conns, 5), jnp.nan, jnp.float32)
        conns = conns.at[:, :number, genes.INNOVATION].set(jnp.arange(number, dtype=jnp.float32))
        conns = conns.at[:, :number, genes.IN].set(ends[:, 0]).at[:, :number, genes.OUT].set(ends[:, 1])
        conns = conns.at[:, :number, genes.WEIGHT].set(1.0)
        conns = conns.at[:, :number, genes.ENABLED].set(enabled.astype(jnp.float32))
        return {"nodes": jnp.broadcast_to(nodes, (genomes, max_nodes, 5)), "conns": conns}

    def init(key: jax.Array, params) -> WannState:
        if not isinstance(params, dict) or set(params) != {"nodes", "conns"}:
            raise ValueError(f"{NAME}: params must be a genome {{'nodes', 'conns'}} from policies.wann_network, "
                             f"got {type(params).__name__}")
        for field, shape in (("nodes", (max_nodes, 5)), ("conns", (max_conns, 5))):
            if tuple(jnp.shape(params[field])) != shape:
                raise ValueError(f"{NAME}: params[{field!r}] must have shape {shape} (max_nodes={max_nodes}, "
                                 f"max_conns={max_conns}: the policy's and the solver's sizes must agree), got "
                                 f"{tuple(jnp.shape(params[field]))}")
        # The pins can be counted only on a concrete template (evolve traces init, with the policy's init).
        if not isinstance(params["nodes"], jax.core.Tracer):
            pins = int(np.sum(np.asarray(params["nodes"])[:, genes.KEY] < 0))
            if pins != num_inputs:
                raise ValueError(f"{NAME}: the policy's genome has {pins} input pins, the solver's "
                                 f"{num_inputs} (num_inputs + bias): build policies.wann_network with the same "
                                 "num_inputs and bias")
        population = initial_population(key)
        template = jax.tree_util.tree_map(lambda leaf: leaf[0], population)
        return WannState(
            population=population, fitness=jnp.full((genomes, num_weights), -jnp.inf, jnp.float32),
            next_node_key=jnp.asarray(num_outputs, jnp.int32), next_innovation=jnp.asarray(len(pairs), jnp.int32),
            best=base.init_best(template, jnp.float32), best_mean=base.init_best(template, jnp.float32),
            generation=jnp.zeros((), jnp.int32))

    # ------------------------------------------------------------------------------------------------ variation
    # Random numbers come in as uniforms drawn for the whole population at once (genes.draw says why).

    def split_proposal(r, genome, wanted):
        nodes, conns = genome["nodes"], genome["conns"]
        enabled = genes.conn_valid(conns) & (conns[:, genes.ENABLED] > 0.5)    # the code splits enabled ones
        row, exists = genes.choose(r["split_row"], enabled)
        ok = (wanted & exists & (genes.free_rows(nodes[:, genes.KEY]) >= 1)
              & (genes.free_rows(conns[:, genes.INNOVATION]) >= 2))
        return row, jnp.where(ok, conns[row, genes.INNOVATION], jnp.nan)

    def apply_split(r, genome, row, marking, node_key, in_innovation, out_innovation):
        pick = jnp.minimum((r["split_act"] * option_ids.shape[0]).astype(jnp.int32), option_ids.shape[0] - 1)
        node = jnp.stack([node_key.astype(jnp.float32), 0.0, 1.0, option_ids[pick], sum_id]).astype(jnp.float32)
        return genes.split_connection(genome, row, node, in_innovation, out_innovation, ~jnp.isnan(marking))

    def connection_proposal(r, genome, wanted):
        """A uniformly random (in, out) pair: in an input or hidden node, out a hidden or output node, not yet
        connected either way, and out not reaching in (no cycle, disabled connections counted)."""
        nodes, conns = genome["nodes"], genome["conns"]
        valid = genes.node_valid(nodes)
        keys = jnp.nan_to_num(nodes[:, genes.KEY], nan=-1.0)
        _, mask = genes.adjacency(genome, enabled_only=False)
        reach = genes.reachability(mask)
        source = valid & ((keys < 0) | (keys >= num_outputs))
        target = valid & (keys >= 0)
        allowed = (source[:, None] & target[None, :] & ~mask & ~reach.T
                   & ~jnp.eye(max_nodes, dtype=bool))
        flat, exists = genes.choose(r["conn_pair"].reshape(-1), allowed.reshape(-1))
        ok = wanted & exists & (genes.free_rows(conns[:, genes.INNOVATION]) >= 1)
        a, b = nodes[flat // max_nodes, genes.KEY], nodes[flat % max_nodes, genes.KEY]
        return jnp.where(ok, a, jnp.nan), jnp.where(ok, b, jnp.nan)

    def apply_connection(genome, a, b, innovation):
        gene = jnp.stack([innovation.astype(jnp.float32), a, b, 1.0, 1.0]).astype(jnp.float32)
        return genes.append_connection(genome, gene, ~jnp.isnan(a))

    def enable_connection(r, genome, wanted):
        conns = genome["conns"]
        row, exists = genes.choose(r["enable_row"], genes.conn_valid(conns) & (conns[:, genes.ENABLED] < 0.5))
        ok = wanted & exists
        return {**genome, "conns": conns.at[row, genes.ENABLED].set(jnp.where(ok, 1.0, conns[row, genes.ENABLED]))}

    def mutate_activation(r, genome, wanted):
        """A hidden node's activation becomes another of the options (uniformly)."""
        nodes = genome["nodes"]
        hidden = genes.node_valid(nodes) & (jnp.nan_to_num(nodes[:, genes.KEY], nan=-1.0) >= num_outputs)
        row, exists = genes.choose(r["act_row"], hidden)
        current = nodes[row, genes.ACTIVATION]
        same = option_ids == current
        others = option_ids.shape[0] - jnp.sum(same)
        # The options other than the current one first (stable), then the pick among them.
        order = jnp.argsort(same, stable=True)
        pick = jnp.minimum((r["act_value"] * others).astype(jnp.int32), jnp.maximum(others - 1, 0))
        ok = wanted & exists & (others > 0)
        new = jnp.where(ok, option_ids[order[pick]], current)
        return {**genome, "nodes": nodes.at[row, genes.ACTIVATION].set(new)}

    def mutate_population(key, population, active, next_node, next_innovation):
        """Exactly one of the four changes for every ``active`` genome (an impossible one leaves it as it is)."""
        r = genes.draw(key, genomes, {"kind": (), "split_row": (max_conns,), "split_act": (),
                                      "conn_pair": (max_nodes, max_nodes), "enable_row": (max_conns,),
                                      "act_row": (max_nodes,), "act_value": ()})
        kind = jnp.minimum(jnp.sum(r["kind"][:, None] >= edges[None, :], axis=1), len(MUTATIONS) - 1)
        choice = (kind[:, None] == jnp.arange(len(MUTATIONS))[None, :]) & active[:, None]
        rows, markings = jax.vmap(split_proposal)(r, population, choice[:, 1])
        node_keys, in_innovations, out_innovations, next_node, next_innovation = number_splits(
            markings, next_node, next_innovation)
        population = jax.vmap(apply_split)(r, population, rows, markings, node_keys, in_innovations,
                                           out_innovations)
        a, b = jax.vmap(connection_proposal)(r, population, choice[:, 0])
        innovations, next_innovation = number_connections(a, b, next_innovation)
        population = jax.vmap(apply_connection)(population, a, b, innovations)
        population = jax.vmap(enable_connection)(r, population, choice[:, 2])
        population = jax.vmap(mutate_activation)(r, population, choice[:, 3])
        return jax.vmap(genes.sort_genome)(population), next_node, next_innovation

    # ---------------------------------------------------------------------------------------------------- ask

    def objectives(state: WannState, use_complexity) -> jax.Array:
        fitness = rankable(state.fitness)
        mean, best = jnp.mean(fitness, axis=1), jnp.max(fitness, axis=1)
        connections = jnp.maximum(jax.vmap(enabled_connections)(state.population), 1).astype(jnp.float32)
        return jnp.where(use_complexity, jnp.stack([mean, -connections], axis=1), jnp.stack([mean, best], axis=1))

    def reproduce(key, state: WannState) -> WannState:
        moo_key, select_key, mutate_key = jax.random.split(key, 3)
        use_complexity = jax.random.uniform(moo_key) < complexity_prob
        order = jnp.argsort(nsga2_rank(objectives(state, use_complexity)))      # best first
        # A tournament between uniformly drawn positions of the pool is won by the best-ranked, i.e. the lowest.
        entrants = jax.random.randint(select_key, (genomes, tournament_size), 0, pool)
        position = jnp.arange(genomes)
        is_elite = position < elites
        parents = order[jnp.where(is_elite, position, jnp.min(entrants, axis=1))]
        children = jax.tree_util.tree_map(lambda leaf: leaf[parents], state.population)
        children, next_node, next_innovation = mutate_population(mutate_key, children, ~is_elite,
                                                                 state.next_node_key, state.next_innovation)
        return state._replace(population=children, fitness=jnp.full((genomes, num_weights), -jnp.inf, jnp.float32),
                              next_node_key=next_node, next_innovation=next_innovation)

    def ask(key: jax.Array, state: WannState):
        state = jax.lax.cond(state.generation > 0, lambda s: reproduce(key, s), lambda s: s, state)
        return expand(state.population, weight_array), state

    # ---------------------------------------------------------------------------------------------------- tell

    def tell(state: WannState, population, fitness) -> WannState:
        fitness = base.check_fitness(fitness, members, solver=NAME)
        base.check_population(population, state.best.params, members, solver=NAME)
        raw = rankable(fitness).astype(jnp.float32)
        per_genome = raw.reshape(genomes, num_weights)
        # The genomes are the members at the first weight (every member of a genome has its structure).
        asked = jax.tree_util.tree_map(lambda leaf: leaf.reshape(genomes, num_weights, *leaf.shape[1:])[:, 0],
                                       population)
        asked = with_shared_weight(asked, 1.0)
        return state._replace(
            population=asked, fitness=per_genome, best=base.update_best(state.best, population, raw),
            best_mean=base.update_best(state.best_mean, asked, jnp.mean(per_genome, axis=1)),
            generation=state.generation + 1)

    def center(state: WannState):
        mean = jnp.mean(rankable(state.fitness), axis=1)
        champion = jnp.argmax(mean)
        weight = weight_array[jnp.argmax(state.fitness[champion])]
        genome = jax.tree_util.tree_map(lambda leaf: leaf[champion], state.population)
        return with_shared_weight(genome, weight)

    return base.Solver(init=init, ask=ask, tell=tell, best=base.best_of, center=center, pop_size=members, name=NAME)


def best_mean(state: WannState) -> tuple[dict, jax.Array]:
    """The genome with the highest mean fitness over the shared weights so far (weight column 1.0), and that
    mean: the WANN objective's champion (``Solver.best`` is the best single member)."""
    return state.best_mean.params, state.best_mean.fitness


def genome_fitness(state: WannState) -> tuple[jax.Array, jax.Array]:
    """``(mean [P], max [P])`` fitness over the shared weights of the last told generation."""
    fitness = rankable(state.fitness)
    return jnp.mean(fitness, axis=1), jnp.max(fitness, axis=1)


# --------------------------------------------------------------------------------------------------------------
# After the search: the shared weight tuned, then every weight (sec. 4, tables 1 and 2)


def tune_shared_weight(score: Callable[[dict], jax.Array], genome: dict, *, low: float = -2.0, high: float = 2.0,
                       points: int = 41) -> tuple[float, np.ndarray, np.ndarray]:
    """A 1-D grid search over the shared weight: ``score(members) -> [points]`` (higher is better) is called
    once with ``genome`` at each of ``points`` weights evenly spaced on ``[low, high]`` (a leading axis).

    Returns ``(best weight, weights [points], scores [points])``; the scores also give the performance against
    the shared weight, the curve the paper plots for its champions.
    """
    points = _integer(points, "points", 2)
    for value, argument in ((low, "low"), (high, "high")):
        if isinstance(value, bool) or not isinstance(value, numbers.Real) or not math.isfinite(value):
            _fail(argument, "a finite number", value)
    if not low < high:
        raise ValueError(f"{NAME}: tune_shared_weight needs low < high, got low={low}, high={high}")
    grid = np.linspace(low, high, points).astype(np.float32)
    members = jax.vmap(lambda w: with_shared_weight(genome, w))(jnp.asarray(grid))
    scores = np.asarray(score(members), np.float64)
    return float(grid[int(np.argmax(np.where(np.isnan(scores), -np.inf, scores)))]), grid, scores


def weight_vector(genome: dict) -> tuple[jax.Array, Callable[[jax.Array], dict]]:
    """The weights of ``genome``'s enabled connections as a flat vector ``[E]`` and ``rebuild(vector) -> genome``
    that writes such a vector back (jit- and vmap-safe), for tuning the weights with any ES solver."""
    conns = np.asarray(genome["conns"])
    rows = np.flatnonzero(~np.isnan(conns[:, genes.INNOVATION]) & (conns[:, genes.ENABLED] > 0.5))
    if rows.size == 0:
        raise ValueError(f"{NAME}: the genome has no enabled connection: there is no weight to tune")
    template = jax.tree_util.tree_map(jnp.asarray, genome)
    index = jnp.asarray(rows)

    def rebuild(vector: jax.Array) -> dict:
        return {**template, "conns": template["conns"].at[index, genes.WEIGHT].set(vector)}

    return template["conns"][index, genes.WEIGHT], rebuild


def tune_weights(score: Callable[[dict, jax.Array], jax.Array], genome: dict, solver: base.Solver, key: jax.Array,
                 *, generations: int, compiled: bool = True) -> tuple[dict, jax.Array, np.ndarray]:
    """Every enabled connection's weight tuned with an ES ``solver`` (e.g. ``solvers.cma_es(16, sigma=0.5)``),
    starting from ``genome``'s own weights (the tuned shared weight: :func:`with_shared_weight`).

    ``score(members, key) -> [solver.pop_size]`` scores a batch of genomes (leading axis), higher is better;
    ``key`` is the generation's (fresh episodes each generation). With ``compiled`` (default True) the search
    runs ``generations`` ask/tell steps compiled into one ``lax.scan``, so ``score`` must be traceable JAX;
    ``compiled=False`` loops on the host around jitted ask and tell, for a ``score`` that is not (a host
    Gymnasium task's episodes), with the same keys and so the same search.

    Returns ``(the tuned genome (the solver's centre), the best fitness seen, the best fitness per generation
    [generations])``.
    """
    generations = _integer(generations, "generations", 1)
    if not isinstance(compiled, bool):
        _fail("compiled", "a bool", compiled)
    start, rebuild = weight_vector(genome)
    state = solver.init(key, start)

    def step(state, generation_key):
        ask_key, score_key = jax.random.split(generation_key)
        vectors, state = solver.ask(ask_key, state)
        fitness = score(jax.vmap(rebuild)(vectors), score_key).astype(start.dtype)
        return solver.tell(state, vectors, fitness), jnp.max(rankable(fitness))

    keys = jax.random.split(jax.random.fold_in(key, 1), generations)
    if compiled:
        state, history = jax.jit(lambda s, k: jax.lax.scan(step, s, k))(state, keys)
    else:
        ask, tell, build = jax.jit(solver.ask), jax.jit(solver.tell), jax.jit(jax.vmap(rebuild))
        history = []
        for generation_key in keys:
            ask_key, score_key = jax.random.split(generation_key)
            vectors, state = ask(ask_key, state)
            fitness = jnp.asarray(score(build(vectors), score_key)).astype(start.dtype)
            state = tell(state, vectors, fitness)
            history.append(float(jnp.max(rankable(fitness))))
    _, best_fitness = solver.best(state)
    return rebuild(solver.center(state)), best_fitness, np.asarray(history)
