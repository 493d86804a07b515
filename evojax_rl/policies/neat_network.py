"""A NEAT genome as a policy: the padded genome arrays are the parameters, the network is their phenotype.

The genome format is :mod:`evojax_rl.solvers.neat_genome`'s: ``{"nodes": [max_nodes, 5], "conns":
[max_conns, 5]}`` float32, padding rows marked by NaN keys, so that a population of different topologies is one
pytree with a leading axis and the rollout vmaps :func:`neat_network`'s ``apply`` over it unchanged.

Genotype to phenotype, once per episode: ``initial_carry(params)`` builds the dense weight matrix of the enabled
connections ``W [N, N]`` (``W[i, j]`` from node row i to row j) and, in feed-forward mode, every node's level
(its longest path from the inputs, computed in JAX with at most ``max_nodes`` relaxations, see
:func:`evojax_rl.solvers.neat_genome.levels`). The carry holds that phenotype (and, in recurrent mode, the node
values), so each step costs one masked product per level instead of a graph traversal.

Per step, with ``v`` the node values and ``obs`` on the input pins (input ``i``, key ``-(i + 1)``)::

    feed-forward:  for l = 1 .. depth:  v_j <- act_j(b_j + r_j * agg_j(W_ij v_i))   for the nodes of level l
    recurrent:     k times:             v   <- act(b + r * agg(W^T v))              all nodes at once (synchronous)

and ``raw = v[outputs]``, ``action = head.act(raw, key)``. Feed-forward evaluates each node after every node it
depends on, i.e. the network function of the DAG; nodes on a cycle output 0. Recurrent mode is neat-python's
``RecurrentNetwork.activate`` repeated ``recurrent_steps`` times per observation, the values carried from
step to step like the GRU's hidden state (zeros at the start of an episode).
"""

from __future__ import annotations

from typing import Any, Sequence

import jax
import jax.numpy as jnp

from evojax_rl.policies import _common
from evojax_rl.policies import heads as heads_lib
from evojax_rl.policies.base import Policy
from evojax_rl.solvers import neat_genome as genes


def check_names(values: Any, allowed: Sequence[str], name: str, *, owner: str) -> tuple[str, ...]:
    """A non-empty tuple of names from ``allowed`` (a single name is accepted), else ValueError naming it."""
    if isinstance(values, str):
        values = (values,)
    try:
        values = tuple(values)
    except TypeError:
        values = None
    if not values:
        raise ValueError(f"{owner}: {name} must be a non-empty sequence of names from {', '.join(allowed)}, "
                         f"got {values!r}")
    for value in values:
        if value not in allowed:
            raise ValueError(f"{owner}: unknown name {value!r} in {name}: choose from {', '.join(allowed)}"
                             f"{_common.closest_hint(value, allowed)}")
    return tuple(dict.fromkeys(values))


def minimal_genome(key: jax.Array, num_inputs: int, num_outputs: int, max_nodes: int, max_conns: int, *,
                   activation: str = "sigmoid", aggregation: str = "sum") -> dict[str, jax.Array]:
    """Inputs and outputs, every input connected to every output (innovations ``0 .. I O - 1`` in
    neat-python's order: input ``-1`` to each output, then ``-2``, ...), weights ``N(0, 1)``, biases 0,
    responses 1."""
    nodes = jnp.full((max_nodes, 5), jnp.nan, jnp.float32)
    keys = jnp.concatenate([jnp.arange(-num_inputs, 0), jnp.arange(num_outputs)]).astype(jnp.float32)
    count = num_inputs + num_outputs
    rows = jnp.stack([keys, jnp.zeros(count), jnp.ones(count),
                      jnp.full(count, genes.activation_id(activation)),
                      jnp.full(count, genes.aggregation_id(aggregation))], axis=1)
    nodes = nodes.at[:count].set(rows.astype(jnp.float32))
    pairs = [(-(i + 1), o) for i in range(num_inputs) for o in range(num_outputs)]
    conns = jnp.full((max_conns, 5), jnp.nan, jnp.float32)
    if pairs:
        number = len(pairs)
        ends = jnp.asarray(pairs, jnp.float32)
        rows = jnp.stack([jnp.arange(number, dtype=jnp.float32), ends[:, 0], ends[:, 1],
                          jax.random.normal(key, (number,), jnp.float32), jnp.ones(number, jnp.float32)], axis=1)
        conns = conns.at[:number].set(rows)
    return {"nodes": nodes, "conns": conns}


def neat_network(
    num_inputs: int,
    num_outputs: int,
    max_nodes: int,
    max_conns: int,
    head: heads_lib.Head | str = heads_lib.continuous(),
    *,
    recurrent: bool = False,
    recurrent_steps: int = 1,
    activations: Sequence[str] = ("sigmoid",),
    aggregations: Sequence[str] = ("sum",),
) -> Policy:
    """Builds the policy of a NEAT genome.

    Args:
      num_inputs: input pins, the task's ``obs_size`` (positive int).
      num_outputs: output nodes, ``head.units(action_size)`` (positive int).
      max_nodes: node rows of a genome, inputs and outputs included (>= num_inputs + num_outputs).
      max_conns: connection rows of a genome (positive int).
      head: output head (a :class:`~evojax_rl.policies.heads.Head` or a name). Default
        :func:`~evojax_rl.policies.heads.continuous` (``tanh`` of the output nodes' values).
      recurrent: evaluate the genome as a recurrent network (cycles allowed) instead of feed-forward.
        Default False.
      recurrent_steps: synchronous updates per observation in recurrent mode (positive int). Default 1.
      activations: the activation functions genomes may use, names of
        :data:`~evojax_rl.solvers.neat_genome.ACTIVATIONS` (the solver's ``activation_options``); only these
        are computed. Default ``("sigmoid",)``.
      aggregations: likewise for aggregation functions (:data:`~evojax_rl.solvers.neat_genome.AGGREGATION_NAMES`).
        Default ``("sum",)``.

    Returns:
      ``Policy("neat_network", init, initial_carry, apply, recurrent=recurrent)``: ``init(key, obs_size,
      action_size)`` gives :func:`minimal_genome` (the solver's template; ``solvers.neat`` draws its own population);
      ``initial_carry(params)`` the phenotype ``{"weights": [N, N], "mask": [N, N] bool (only with an
      aggregation other than sum), "level": int32 [N], "depth": int32 []}`` plus ``"values": [N]`` in
      recurrent mode; ``apply(params, obs [num_inputs], carry, key) -> (action, carry)``.
    """
    owner = "neat_network"
    num_inputs = _common.positive_int(num_inputs, "num_inputs", owner=owner)
    num_outputs = _common.positive_int(num_outputs, "num_outputs", owner=owner)
    max_nodes = _common.positive_int(max_nodes, "max_nodes", owner=owner)
    max_conns = _common.positive_int(max_conns, "max_conns", owner=owner)
    if max_nodes < num_inputs + num_outputs:
        raise ValueError(f"{owner}: max_nodes must be >= num_inputs + num_outputs = {num_inputs + num_outputs} "
                         f"(input pins are node rows too), got {max_nodes}")
    head = heads_lib.get(head, owner=owner)
    if not isinstance(recurrent, bool):
        raise ValueError(f"{owner}: recurrent must be True or False, got {recurrent!r}")
    recurrent_steps = _common.positive_int(recurrent_steps, "recurrent_steps", owner=owner)
    activations = check_names(activations, genes.ACTIVATION_NAMES, "activations", owner=owner)
    aggregations = check_names(aggregations, genes.AGGREGATION_NAMES, "aggregations", owner=owner)
    needs_mask = aggregations != ("sum",)
    inputs, outputs = slice(0, num_inputs), slice(num_inputs, num_inputs + num_outputs)

    def init(key: jax.Array, obs_size: int, action_size: int) -> dict[str, jax.Array]:
        obs_size = _common.positive_int(obs_size, "obs_size", owner=owner)
        units = head.units(action_size)
        if obs_size != num_inputs:
            raise ValueError(f"{owner}: the task's obs_size {obs_size} must equal num_inputs={num_inputs}")
        if units != num_outputs:
            raise ValueError(f"{owner}: head {head.name!r} needs {units} output units for action_size "
                             f"{action_size}, but num_outputs={num_outputs}")
        return minimal_genome(key, num_inputs, num_outputs, max_nodes, max_conns,
                              activation=activations[0], aggregation=aggregations[0])

    def check_params(params) -> tuple[jax.Array, jax.Array]:
        nodes, conns = params["nodes"], params["conns"]
        if nodes.shape != (max_nodes, 5) or conns.shape != (max_conns, 5):
            raise ValueError(f"{owner}: params must be a genome {{'nodes': ({max_nodes}, 5), 'conns': "
                             f"({max_conns}, 5)}} (vmap apply for populations), got nodes {tuple(nodes.shape)}, "
                             f"conns {tuple(conns.shape)}")
        return nodes, conns

    def initial_carry(params: dict[str, jax.Array]) -> dict[str, jax.Array]:
        nodes, _ = check_params(params)
        weights, mask = genes.adjacency(params, enabled_only=True)
        valid = genes.node_valid(nodes)
        is_input = jnp.arange(max_nodes) < num_inputs
        carry = {"weights": weights}
        if needs_mask:
            carry["mask"] = mask
        if recurrent:
            carry["values"] = jnp.zeros(max_nodes, jnp.float32)
        else:
            level = genes.levels(mask, is_input)
            runnable = valid & ~is_input & (level < max_nodes)
            carry["level"] = jnp.where(runnable, level, 0).astype(jnp.int32)
            carry["depth"] = jnp.max(carry["level"]).astype(jnp.int32)
        return carry

    def update(nodes, weights, mask, values):
        """Every node's next value from ``values`` (one synchronous step)."""
        z = genes.aggregate(weights, mask, values, nodes[:, genes.AGGREGATION], aggregations)
        z = nodes[:, genes.BIAS] + nodes[:, genes.RESPONSE] * z
        return genes.activate(z, nodes[:, genes.ACTIVATION], activations)

    def apply(params: dict[str, jax.Array], obs: jax.Array, carry: dict[str, jax.Array], key: jax.Array | None):
        nodes, _ = check_params(params)
        x = _common.check_obs(obs, num_inputs, owner=owner)
        pins = x[::-1]                         # row r holds key r - num_inputs, i.e. input num_inputs - 1 - r
        weights, mask = carry["weights"], carry.get("mask")
        if recurrent:
            evaluated = genes.node_valid(nodes) & (jnp.arange(max_nodes) >= num_inputs)
            values = carry["values"]
            for _ in range(recurrent_steps):
                values = values.at[inputs].set(pins)
                values = jnp.where(evaluated, update(nodes, weights, mask, values), 0.0).at[inputs].set(pins)
            carry = {**carry, "values": values}
        else:
            level = carry["level"]

            def body(loop):
                current, values = loop
                values = jnp.where(level == current, update(nodes, weights, mask, values), values)
                return current + 1, values

            values = jnp.zeros(max_nodes, jnp.float32).at[inputs].set(pins)
            _, values = jax.lax.while_loop(lambda loop: loop[0] <= carry["depth"], body,
                                           (jnp.asarray(1, jnp.int32), values))
        raw = values[outputs]
        return heads_lib.act(head, raw, key, owner=owner), carry

    # The feed-forward carry is the phenotype, the same at every step: no state (evojax_rl.load's act may start
    # from initial_carry at each call).
    return Policy("neat_network", init, initial_carry, apply, recurrent=recurrent)
