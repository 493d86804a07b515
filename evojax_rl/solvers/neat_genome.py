"""The NEAT genome as fixed-size padded arrays, and the gene-level operations on it.

Stanley & Miikkulainen (2002), "Evolving Neural Networks through Augmenting Topologies", Evolutionary
Computation 10(2): a genome is a list of node genes and a list of connection genes, each connection carrying
the historical marking (innovation number) of the structural mutation that created it. Here a genome is a
pytree of two float32 arrays of fixed shape, so that ``vmap`` runs a population of different topologies::

    {"nodes": [max_nodes, 5],   columns (key, bias, response, activation, aggregation)
     "conns": [max_conns, 5]}   columns (innovation, in, out, weight, enabled)

Padding rows have ``NaN`` in their first column (key, innovation); every other column of a padding row is
ignored. Rows are kept sorted by key (nodes) and by innovation (connections), padding last, so that two
genomes align gene by gene with ``searchsorted`` instead of a quadratic comparison.

Keys follow neat-python: input pins are ``-1 .. -num_inputs`` (input ``i`` has key ``-(i + 1)``), outputs
``0 .. num_outputs - 1``, hidden nodes ``num_outputs, num_outputs + 1, ...`` from a global counter. Input pins
are stored as node rows too (their bias, response, activation and aggregation are ignored), so the first
``num_inputs`` rows are the inputs in the order of keys ``-num_inputs .. -1`` and the next ``num_outputs``
rows the outputs; structural mutations never remove either. A connection's ``in``/``out`` are node keys;
``enabled`` is 1.0 or 0.0; ``activation`` and ``aggregation`` are indices into :data:`ACTIVATIONS` and
:data:`AGGREGATIONS` (neat-python's names and definitions: ``sigmoid`` is ``sigmoid(5 z)``, ``tanh`` is
``tanh(2.5 z)``, ...). A (in, out) pair appears at most once in a genome (the solver keeps it so).

Keys and innovation numbers are stored in float32, which holds integers exactly up to 2**24 = 16,777,216;
the solver's counters grow by at most three per child per generation.

A node computes ``activation(bias + response * aggregation(w_ij * v_i over its enabled incoming
connections))``; an empty aggregation is 0 (1 for ``product``), as in neat-python, so a node without inputs
outputs ``activation(bias)``.
"""

from __future__ import annotations

import math
from typing import Callable

import jax
import jax.numpy as jnp

# Node columns, connection columns.
KEY, BIAS, RESPONSE, ACTIVATION, AGGREGATION = range(5)
INNOVATION, IN, OUT, WEIGHT, ENABLED = range(5)
NODE_FIELDS = ("key", "bias", "response", "activation", "aggregation")
CONN_FIELDS = ("innovation", "in", "out", "weight", "enabled")


def _clip(z, low, high):
    return jnp.clip(z, low, high)


def _inv(z):
    safe = jnp.where(z == 0, 1.0, z)
    return jnp.where(z == 0, 0.0, 1.0 / safe)


# neat-python's activation functions (neat/activations.py), with its clamps, in its registration order; the
# index of a name in this table is what a node's activation column stores.
ACTIVATIONS: dict[str, Callable[[jax.Array], jax.Array]] = {
    "sigmoid": lambda z: jax.nn.sigmoid(_clip(5.0 * z, -60.0, 60.0)),
    "tanh": lambda z: jnp.tanh(_clip(2.5 * z, -60.0, 60.0)),
    "sin": lambda z: jnp.sin(_clip(5.0 * z, -60.0, 60.0)),
    "gauss": lambda z: jnp.exp(-5.0 * _clip(z, -3.4, 3.4) ** 2),
    "relu": lambda z: jnp.where(z > 0, z, 0.0),
    "elu": lambda z: jnp.where(z > 0, z, jnp.expm1(jnp.minimum(z, 0.0))),
    "lelu": lambda z: jnp.where(z > 0, z, 0.005 * z),
    "selu": lambda z: 1.0507009873554805 * jnp.where(z > 0, z, 1.6732632423543772 * jnp.expm1(jnp.minimum(z, 0.0))),
    "softplus": lambda z: 0.2 * jax.nn.softplus(_clip(5.0 * z, -60.0, 60.0)),
    "identity": lambda z: z,
    "clamped": lambda z: _clip(z, -1.0, 1.0),
    "inv": _inv,
    "log": lambda z: jnp.log(jnp.maximum(z, 1e-7)),
    "exp": lambda z: jnp.exp(_clip(z, -60.0, 60.0)),
    "abs": jnp.abs,
    "hat": lambda z: jnp.maximum(0.0, 1.0 - jnp.abs(z)),
    "square": jnp.square,
    "cube": lambda z: z ** 3,
    # Beyond neat-python (appended, so that neat-python's indices stay): the rest of the activation set of
    # weight agnostic networks (Gaier & Ha 2019, sec. 3: linear, step, sin, cosine, gaussian, tanh, sigmoid,
    # inverse, absolute value, relu). "step" is the source code's unsigned step; "cos" has the frequency of
    # neat-python's "sin" above; "negate" is what the source code computes for the paper's "inverse" (-z, not
    # neat-python's 1 / z, which is "inv").
    "step": lambda z: jnp.where(z > 0, 1.0, 0.0).astype(z.dtype),
    "cos": lambda z: jnp.cos(_clip(5.0 * z, -60.0, 60.0)),
    "negate": lambda z: -z,
    # The weight agnostic networks' own definitions (the authors' code, WANNRelease ``ann.py``, ``applyAct``),
    # gentler than neat-python's: with shared weights of |w| <= 2 neat-python's saturate where these do not.
    "wann_sin": lambda z: jnp.sin(jnp.pi * z),
    "wann_cos": lambda z: jnp.cos(jnp.pi * z),
    "wann_gauss": lambda z: jnp.exp(-0.5 * _clip(z, -40.0, 40.0) ** 2),
    "wann_tanh": jnp.tanh,
    "wann_sigmoid": lambda z: (jnp.tanh(0.5 * z) + 1.0) / 2.0,
}
ACTIVATION_NAMES = tuple(ACTIVATIONS)
# The hidden-node activations of weight agnostic networks (Gaier & Ha 2019, sec. 3: linear, step, sin, cosine,
# gaussian, tanh, sigmoid, inverse, absolute value, relu) as the authors' code defines them, by this table's
# names; WANN_ACTIVATIONS_NEAT_PYTHON is the same set with neat-python's steeper sin, cos, gauss, tanh, sigmoid.
WANN_ACTIVATIONS = ("identity", "step", "wann_sin", "wann_cos", "wann_gauss", "wann_tanh", "wann_sigmoid", "negate",
                    "abs", "relu")
WANN_ACTIVATIONS_NEAT_PYTHON = ("identity", "step", "sin", "cos", "gauss", "tanh", "sigmoid", "negate", "abs", "relu")
AGGREGATION_NAMES = ("sum", "product", "max", "min", "maxabs", "median", "mean")


def activation_id(name: str) -> int:
    return ACTIVATION_NAMES.index(name)


def aggregation_id(name: str) -> int:
    return AGGREGATION_NAMES.index(name)


# --------------------------------------------------------------------------------------------------------------
# Masks and lookups (one genome; vmap for populations)


def node_valid(nodes: jax.Array) -> jax.Array:
    return ~jnp.isnan(nodes[:, KEY])


def conn_valid(conns: jax.Array) -> jax.Array:
    return ~jnp.isnan(conns[:, INNOVATION])


def sort_key(column: jax.Array) -> jax.Array:
    """A column with padding (NaN) as +inf, the order the rows are kept in."""
    return jnp.where(jnp.isnan(column), jnp.inf, column)


def sort_genome(genome: dict) -> dict:
    """Rows reordered by key and innovation, padding last (after structural edits)."""
    nodes, conns = genome["nodes"], genome["conns"]
    nodes = nodes[jnp.argsort(sort_key(nodes[:, KEY]), stable=True)]
    conns = conns[jnp.argsort(sort_key(conns[:, INNOVATION]), stable=True)]
    return {"nodes": nodes, "conns": conns}


def lookup(sorted_keys: jax.Array, queries: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Row of each query in a sorted key column (padding as +inf) and whether it is there."""
    rows = jnp.clip(jnp.searchsorted(sorted_keys, queries, method="compare_all"), 0, sorted_keys.shape[0] - 1)
    return rows, (sorted_keys[rows] == queries) & ~jnp.isnan(queries)


def endpoint_rows(genome: dict) -> tuple[jax.Array, jax.Array, jax.Array]:
    """Node rows of each connection's ends and whether the connection is valid with both ends present."""
    nodes, conns = genome["nodes"], genome["conns"]
    keys = sort_key(nodes[:, KEY])
    src, src_ok = lookup(keys, conns[:, IN])
    dst, dst_ok = lookup(keys, conns[:, OUT])
    return src, dst, conn_valid(conns) & src_ok & dst_ok


def adjacency(genome: dict, *, enabled_only: bool) -> tuple[jax.Array, jax.Array]:
    """``(weights [N, N], mask [N, N])`` by node row: ``[i, j]`` is the connection from row i to row j."""
    n = genome["nodes"].shape[0]
    conns = genome["conns"]
    src, dst, ok = endpoint_rows(genome)
    if enabled_only:
        ok = ok & (conns[:, ENABLED] > 0.5)
    weights = jnp.zeros((n, n), jnp.float32).at[src, dst].add(jnp.where(ok, conns[:, WEIGHT], 0.0))
    mask = jnp.zeros((n, n), bool).at[src, dst].max(ok)
    return weights, mask


# --------------------------------------------------------------------------------------------------------------
# The phenotype: levels of a feed-forward net, aggregation, one synchronous update


def levels(mask: jax.Array, is_input: jax.Array) -> jax.Array:
    """Longest-path depth of every node from the inputs (inputs 0; a node without inputs 1), int32 [N].

    Iterates ``level_j = 1 + max(level_i over edges i -> j)`` at most ``N`` times (the fixed bound: a DAG of
    ``N`` nodes has paths of at most ``N - 1`` edges). Nodes on a cycle, or downstream of one, keep growing
    and end at ``>= N``: the feed-forward pass never evaluates them (they output 0), as neat-python's
    ``feed_forward_layers`` never reaches them.
    """
    n = mask.shape[0]

    def relax(level):
        incoming = jnp.max(jnp.where(mask, level[:, None], -1), axis=0)   # -1: no incoming edge
        return jnp.where(is_input, 0, 1 + jnp.maximum(incoming, 0)).astype(jnp.int32)

    def body(loop):
        level, _, count = loop
        new = relax(level)
        return new, jnp.any(new != level), count + 1

    level, _, _ = jax.lax.while_loop(lambda loop: loop[1] & (loop[2] < n), body,
                                     (jnp.zeros(n, jnp.int32), jnp.asarray(True), jnp.asarray(0)))
    return level


def aggregate(weights: jax.Array, mask: jax.Array | None, values: jax.Array, aggregation: jax.Array,
              options: tuple[str, ...]) -> jax.Array:
    """Every node's aggregated input [N]: ``agg_j(w_ij v_i over edges i -> j)`` for the aggregation ids in
    ``aggregation`` [N]; only the functions named in ``options`` are computed (ids outside them fall back to
    the first option)."""
    if options == ("sum",):
        return values @ weights
    terms = weights * values[:, None]                      # [i, j]
    count = jnp.sum(mask, axis=0)
    empty = count == 0
    result = None
    for name in options:
        if name == "sum":
            value = jnp.sum(jnp.where(mask, terms, 0.0), axis=0)
        elif name == "product":
            value = jnp.prod(jnp.where(mask, terms, 1.0), axis=0)
        elif name == "max":
            value = jnp.where(empty, 0.0, jnp.max(jnp.where(mask, terms, -jnp.inf), axis=0))
        elif name == "min":
            value = jnp.where(empty, 0.0, jnp.min(jnp.where(mask, terms, jnp.inf), axis=0))
        elif name == "maxabs":
            row = jnp.argmax(jnp.where(mask, jnp.abs(terms), -1.0), axis=0)
            value = jnp.where(empty, 0.0, jnp.take_along_axis(terms, row[None, :], axis=0)[0])
        elif name == "median":
            ordered = jnp.sort(jnp.where(mask, terms, jnp.inf), axis=0)
            low = jnp.clip((count - 1) // 2, 0, None)
            high = jnp.clip(count // 2, 0, None)
            pick = lambda r, ordered=ordered: jnp.take_along_axis(ordered, r[None, :], axis=0)[0]   # noqa: E731
            value = jnp.where(empty, 0.0, 0.5 * (pick(low) + pick(high)))
        else:   # mean
            value = jnp.sum(jnp.where(mask, terms, 0.0), axis=0) / jnp.maximum(count, 1)
        result = value if result is None else jnp.where(aggregation == aggregation_id(name), value, result)
    return result


def activate(z: jax.Array, activation: jax.Array, options: tuple[str, ...]) -> jax.Array:
    """``activation_j(z_j)`` for the ids in ``activation`` [N], computing only the functions in ``options``
    (ids outside them fall back to the first option)."""
    result = ACTIVATIONS[options[0]](z)
    for name in options[1:]:
        result = jnp.where(activation == activation_id(name), ACTIVATIONS[name](z), result)
    return result


# --------------------------------------------------------------------------------------------------------------
# Gene alignment: compatibility distance and crossover (Stanley & Miikkulainen 2002, sec. 3.2 and 3.3)


def _gene_counts(keys_a, valid_a, keys_b, valid_b):
    """Matched rows of a in b, and the disjoint and excess counts of the pair (neat-python counts both as
    disjoint; the NEAT paper's excess genes are those beyond the other genome's largest marking)."""
    rows, matched = lookup(sort_key(keys_b), keys_a)        # keys_b is sorted; the masks only drop rows
    matched = matched & valid_a & valid_b[rows]
    n_a, n_b, n_match = jnp.sum(valid_a), jnp.sum(valid_b), jnp.sum(matched)
    max_a = jnp.max(jnp.where(valid_a, keys_a, -jnp.inf))
    max_b = jnp.max(jnp.where(valid_b, keys_b, -jnp.inf))
    excess = jnp.sum(valid_a & ~matched & (keys_a > max_b)) + jnp.sum(valid_b & (keys_b > max_a))
    disjoint = n_a + n_b - 2 * n_match - excess
    return rows, matched, n_a, n_b, disjoint, excess


def distance(a: dict, b: dict, *, disjoint_coefficient: float, excess_coefficient: float,
             weight_coefficient: float) -> jax.Array:
    """Compatibility distance of two genomes, neat-python's form of the paper's eq. (1)::

        delta = (c_w * sum_matching d(node) + c_d * D_n + c_e * E_n) / max(n_a, n_b)        (nodes)
              + (c_w * sum_matching d(conn) + c_d * D_c + c_e * E_c) / max(m_a, m_b)        (connections)

    with ``d(node) = |bias_a - bias_b| + |response_a - response_b| + [activation differs] + [aggregation
    differs]``, ``d(conn) = |weight_a - weight_b| + [enabled differs]``, ``D`` and ``E`` the disjoint and excess
    genes, ``n``/``m`` the node (inputs excluded) and connection counts. With ``c_e = c_d`` this is
    neat-python's ``DefaultGenome.distance`` exactly.
    """
    na, nb, ca, cb = a["nodes"], b["nodes"], a["conns"], b["conns"]
    va = node_valid(na) & (jnp.nan_to_num(na[:, KEY], nan=-1.0) >= 0)
    vb = node_valid(nb) & (jnp.nan_to_num(nb[:, KEY], nan=-1.0) >= 0)
    rows, matched, n_a, n_b, disjoint, excess = _gene_counts(na[:, KEY], va, nb[:, KEY], vb)
    other = nb[rows]
    gene = (jnp.abs(na[:, BIAS] - other[:, BIAS]) + jnp.abs(na[:, RESPONSE] - other[:, RESPONSE])
            + (na[:, ACTIVATION] != other[:, ACTIVATION]) + (na[:, AGGREGATION] != other[:, AGGREGATION]))
    node_sum = jnp.sum(jnp.where(matched, gene, 0.0))
    node_size = jnp.maximum(n_a, n_b)
    node_part = jnp.where(node_size > 0, (weight_coefficient * node_sum + disjoint_coefficient * disjoint
                                          + excess_coefficient * excess) / jnp.maximum(node_size, 1), 0.0)
    va, vb = conn_valid(ca), conn_valid(cb)
    rows, matched, m_a, m_b, disjoint, excess = _gene_counts(ca[:, INNOVATION], va, cb[:, INNOVATION], vb)
    other = cb[rows]
    gene = jnp.abs(ca[:, WEIGHT] - other[:, WEIGHT]) + ((ca[:, ENABLED] > 0.5) != (other[:, ENABLED] > 0.5))
    conn_sum = jnp.sum(jnp.where(matched, gene, 0.0))
    conn_size = jnp.maximum(m_a, m_b)
    conn_part = jnp.where(conn_size > 0, (weight_coefficient * conn_sum + disjoint_coefficient * disjoint
                                          + excess_coefficient * excess) / jnp.maximum(conn_size, 1), 0.0)
    return (node_part + conn_part).astype(jnp.float32)


def crossover(uniform_nodes: jax.Array, uniform_conns: jax.Array, fitter: dict, other: dict, *,
              disable_probability: float = 0.75) -> dict:
    """A child of two genomes, ``fitter`` the fitter parent (sec. 3.2; neat-python 2.0's
    ``configure_crossover``): the child has the fitter parent's genes, disjoint and excess included; each
    attribute of a matching gene (same innovation, same node key) comes from either parent with probability
    1/2, and a matching connection disabled in either parent is disabled with ``disable_probability``.

    The random numbers come in as uniforms on [0, 1): ``uniform_nodes [N, 5]`` (one per node attribute),
    ``uniform_conns [C, 6]`` (one per connection attribute, then the disable draw), so that a population's
    draws are one call (see :func:`draw`).
    """
    nodes = fitter["nodes"]
    rows, matched = lookup(sort_key(other["nodes"][:, KEY]), nodes[:, KEY])
    mate = other["nodes"][rows]
    pick = (uniform_nodes < 0.5) & matched[:, None]
    pick = pick.at[:, KEY].set(False)
    nodes = jnp.where(pick, mate, nodes)
    conns = fitter["conns"]
    rows, matched = lookup(sort_key(other["conns"][:, INNOVATION]), conns[:, INNOVATION])
    mate = other["conns"][rows]
    pick = (uniform_conns[:, :5] < 0.5) & matched[:, None]
    pick = pick.at[:, :WEIGHT].set(False)                  # innovation, in, out: identical when matched
    child = jnp.where(pick, mate, conns)
    either_disabled = matched & ((conns[:, ENABLED] < 0.5) | (mate[:, ENABLED] < 0.5))
    disable = either_disabled & (uniform_conns[:, 5] < disable_probability)
    child = child.at[:, ENABLED].set(jnp.where(disable, 0.0, child[:, ENABLED]))
    return {"nodes": nodes, "conns": child}


def draw(key: jax.Array, batch: int, uniform: dict[str, tuple[int, ...]],
         normal: dict[str, tuple[int, ...]] | None = None) -> dict[str, jax.Array]:
    """Named blocks of random numbers, ``[batch, *shape]`` each: uniforms on [0, 1) and standard normals,
    from one call per kind. Every ``jax.random`` call compiles to its own copy of the threefry hash, which
    costs XLA's CPU compiler about half a second, so a NEAT generation draws everything in a few calls."""
    normal = normal or {}
    out = {}
    for kind, shapes, sample in (("u", uniform, jax.random.uniform), ("z", normal, jax.random.normal)):
        if not shapes:
            continue
        sizes = [math.prod(shape) for shape in shapes.values()]
        block = sample(jax.random.fold_in(key, kind == "z"), (batch, sum(sizes)), jnp.float32)
        start = 0
        for (name, shape), size in zip(shapes.items(), sizes):
            out[name] = block[:, start:start + size].reshape(batch, *shape)
            start += size
    return out


def choose(uniform: jax.Array, mask: jax.Array) -> tuple[jax.Array, jax.Array]:
    """A uniformly random True index of ``mask`` (the largest of iid uniforms over it) and whether any."""
    return jnp.argmax(jnp.where(mask, uniform, -1.0)), jnp.any(mask)


# --------------------------------------------------------------------------------------------------------------
# Structural edits shared by the topology solvers (solvers.neat, solvers.wann): one genome, fixed rows


def free_rows(column: jax.Array) -> jax.Array:
    """Padding rows left in a key or innovation column (its NaNs)."""
    return jnp.sum(jnp.isnan(column))


def reaches(genome: dict, start_row, target_row) -> jax.Array:
    """Whether node row ``target_row`` is reachable from ``start_row`` over any valid connection, disabled ones
    included (a disabled connection may be enabled again, so a feed-forward genome must stay acyclic with it)."""
    max_nodes = genome["nodes"].shape[0]
    _, mask = adjacency(genome, enabled_only=False)

    def body(loop):
        reach, _, count = loop
        new = reach | jnp.any(mask & reach[:, None], axis=0)
        return new, jnp.any(new != reach), count + 1

    start = jnp.zeros(max_nodes, bool).at[start_row].set(True)
    reach, _, _ = jax.lax.while_loop(lambda loop: loop[1] & (loop[2] < max_nodes), body,
                                     (start, jnp.asarray(True), jnp.asarray(0)))
    return reach[target_row]


def reachability(mask: jax.Array) -> jax.Array:
    """``[i, j]``: a path of one or more edges of ``mask [N, N]`` leads from row i to row j (the transitive
    closure, by repeated squaring: ``ceil(log2 N)`` boolean products instead of ``N`` relaxations)."""
    reach = mask
    for _ in range(max(1, math.ceil(math.log2(max(mask.shape[0], 2))))):
        reach = reach | (jnp.matmul(reach.astype(jnp.float32), reach.astype(jnp.float32)) > 0)
    return reach


def split_connection(genome: dict, row, node_gene: jax.Array, in_innovation, out_innovation, ok) -> dict:
    """The add-node mutation (Stanley & Miikkulainen 2002, sec. 3.1, fig. 3): connection ``row`` (in -> out) is
    disabled and replaced by in -> new (weight 1) and new -> out (the old weight), so that the network changes
    little. ``node_gene [5]`` is the new node's row (its key the new key); ``ok`` False leaves the genome as it
    is. The new rows go in the first padding rows: the caller checks there is room (:func:`free_rows`) and
    sorts afterwards (:func:`sort_genome`) where the new markings are not the largest."""
    nodes, conns = genome["nodes"], genome["conns"]
    max_nodes, max_conns = nodes.shape[0], conns.shape[0]
    node_row = jnp.sum(node_valid(nodes))               # rows are sorted, padding last
    conn_row = jnp.sum(conn_valid(conns))
    old = conns[row]
    node_key = node_gene[KEY]
    nodes = nodes.at[node_row].set(jnp.where(ok, node_gene, nodes[jnp.minimum(node_row, max_nodes - 1)]), mode="drop")
    first = jnp.stack([in_innovation, old[IN], node_key, 1.0, 1.0]).astype(jnp.float32)
    second = jnp.stack([out_innovation, node_key, old[OUT], old[WEIGHT], 1.0]).astype(jnp.float32)
    conns = conns.at[row, ENABLED].set(jnp.where(ok, 0.0, old[ENABLED]))
    conns = conns.at[conn_row].set(jnp.where(ok, first, conns[jnp.minimum(conn_row, max_conns - 1)]), mode="drop")
    conns = conns.at[conn_row + 1].set(jnp.where(ok, second, conns[jnp.minimum(conn_row + 1, max_conns - 1)]),
                                       mode="drop")
    return {"nodes": nodes, "conns": conns}


def append_connection(genome: dict, gene: jax.Array, ok) -> dict:
    """The add-connection mutation's last step: connection ``gene [5]`` (innovation, in, out, weight, enabled)
    in the first padding row when ``ok`` (the caller checks room, duplicates and cycles)."""
    conns = genome["conns"]
    row = jnp.sum(conn_valid(conns))
    conns = conns.at[row].set(jnp.where(ok, gene, conns[jnp.minimum(row, conns.shape[0] - 1)]), mode="drop")
    return {**genome, "conns": conns}


# --------------------------------------------------------------------------------------------------------------
# Building genomes by hand (tests, examples, importing networks)


def from_genes(num_inputs: int, nodes, conns, *, max_nodes: int, max_conns: int) -> dict[str, jax.Array]:
    """A genome from gene lists, as host arrays.

    Args:
      num_inputs: input pins (keys ``-1 .. -num_inputs``), added as node rows.
      nodes: output and hidden node genes ``(key, bias, response, activation, aggregation)``; activation and
        aggregation by name or index.
      conns: connection genes ``(innovation, in_key, out_key, weight, enabled)``.
      max_nodes, max_conns: the padded sizes (>= the gene counts, inputs included).

    Returns:
      ``{"nodes": [max_nodes, 5], "conns": [max_conns, 5]}`` float32, sorted, NaN-padded.
    """
    import numpy as np

    rows = [(-(i + 1), 0.0, 1.0, activation_id("identity"), aggregation_id("sum")) for i in range(num_inputs)]
    for key, bias, response, act, agg in nodes:
        rows.append((key, bias, response, activation_id(act) if isinstance(act, str) else act,
                     aggregation_id(agg) if isinstance(agg, str) else agg))
    if len(rows) > max_nodes or len(conns) > max_conns:
        raise ValueError(f"from_genes: {len(rows)} nodes (inputs included) and {len(conns)} connections do not fit "
                         f"max_nodes={max_nodes}, max_conns={max_conns}")
    node_array = np.full((max_nodes, 5), np.nan, np.float32)
    node_array[: len(rows)] = sorted(rows)
    conn_array = np.full((max_conns, 5), np.nan, np.float32)
    if conns:
        conn_array[: len(conns)] = sorted((float(i), float(a), float(b), float(w), float(bool(e)))
                                          for i, a, b, w, e in conns)
    return {"nodes": node_array, "conns": conn_array}
