"""HyperNEAT: a NEAT genome as a CPPN that paints the weights of a fixed, larger network.

Stanley, D'Ambrosio & Gauci (2009), "A Hypercube-Based Encoding for Evolving Large-Scale Neural Networks",
Artificial Life 15(2):185-212. The evolved genome is a compositional pattern-producing network (CPPN, Stanley
2007): an ordinary NEAT network whose nodes use periodic, symmetric and smooth functions (``sin``, ``gauss``,
``abs``, ``square``, ...; :data:`CPPN_ACTIVATIONS`). The policy's network is a *substrate*: nodes at fixed
coordinates, in layers, every node of a layer connected to every node of the next. The weight of the
connection from a node at ``p`` to a node at ``q`` is the CPPN queried at ``(p, q)``, so regularities of the
task's geometry (symmetry, repetition, locality) can be expressed once in the CPPN instead of gene by gene.

CPPN convention (``d`` the substrate's coordinate dimension, ``2 d`` CPPN inputs, :data:`CPPN_OUTPUTS` = 2)::

    inputs:   (p_1 .. p_d, q_1 .. q_d)           the source node's coordinates, then the target's
    output 0: w  = CPPN(p, q)[0]                  the connection's weight, before expression
    output 1: b  = CPPN(0, q)[1]                  the target node's bias: queried with the source at the origin

and every raw value ``v`` (weights and biases alike) passes the paper's expression threshold::

    v <- clip(v, -1, 1)
    v <- 0                                                          if |v| <= weight_threshold
         sign(v) (|v| - weight_threshold) / (1 - weight_threshold) max_weight    otherwise

so a connection is absent where the CPPN's output is small and its magnitude lies in ``(0, max_weight]``
(the clip bounds an unbounded output node, ``identity`` or ``square``, at ``max_weight``). The CPPN's output
nodes should therefore be signed (``tanh``, ``sin``, ``identity``, ...): neat-python's ``sigmoid`` lies in
(0, 1) and paints only non-negative weights (``solvers.neat``'s ``activation_default`` sets the activation of a
new genome's outputs).

Per episode, ``initial_carry`` evaluates the CPPN (its phenotype from
:func:`evojax_rl.policies.neat_network`) at every pair of consecutive layers' nodes in one ``vmap`` and keeps
the expressed weight matrices and biases; per step, ``apply`` is the layered net::

    h_0 = obs;   h_l = hidden_activation(h_{l-1} W_l + b_l)  (hidden layers);   raw = h_{L-1} W_L + b_L;
    action = head.act(raw, key)
"""

from __future__ import annotations

import numbers
from typing import Any, Callable, NamedTuple, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from evojax_rl.policies import _common
from evojax_rl.policies import heads as heads_lib
from evojax_rl.policies.base import Policy
from evojax_rl.policies.neat_network import check_names, minimal_genome, neat_network
from evojax_rl.solvers import neat_genome as genes

# The activation set that makes a NEAT genome a CPPN (neat-python's definitions, see neat_genome.ACTIVATIONS):
# sigmoid and tanh as in NEAT, sin for repetition, gauss and abs for symmetry, square for curvature, identity.
CPPN_ACTIVATIONS = ("sigmoid", "tanh", "sin", "gauss", "abs", "identity", "square")
# The CPPN's outputs: the connection weight and the target node's bias.
CPPN_OUTPUTS = 2
WEIGHT_OUTPUT, BIAS_OUTPUT = 0, 1


class Substrate(NamedTuple):
    """A layered substrate: the coordinates of every node, layer by layer.

    Attributes:
      layers: ``([n_0, d], [n_1, d], ..., [n_L, d])`` float32 NumPy arrays: the input layer first (``n_0`` =
        the task's ``obs_size``), the output layer last (``n_L`` = the head's units), hidden layers between; all
        with the same coordinate dimension ``d``. Layer ``l`` is fully connected to layer ``l + 1``.

    Build one with :func:`substrate` (validated) or :func:`grid_substrate`.
    """

    layers: tuple[np.ndarray, ...]

    @property
    def dim(self) -> int:
        """The coordinate dimension ``d``."""
        return int(self.layers[0].shape[1])

    @property
    def sizes(self) -> tuple[int, ...]:
        """Nodes per layer, ``(n_0, ..., n_L)``."""
        return tuple(int(layer.shape[0]) for layer in self.layers)

    @property
    def num_inputs(self) -> int:
        return self.sizes[0]

    @property
    def num_outputs(self) -> int:
        return self.sizes[-1]

    @property
    def cppn_inputs(self) -> int:
        """The CPPN's input count, ``2 d`` (source and target coordinates): ``solvers.neat``'s ``num_inputs``."""
        return 2 * self.dim

    @property
    def num_connections(self) -> int:
        """Connections of the substrate, ``sum_l n_l n_{l+1}``: the CPPN queries per episode (plus one per
        non-input node for the biases)."""
        sizes = self.sizes
        return sum(a * b for a, b in zip(sizes[:-1], sizes[1:]))


def substrate(*layers: Any) -> Substrate:
    """A :class:`Substrate` from layer coordinate arrays, validated.

    Args:
      *layers: two or more arrays of shape ``[n_l, d]`` (finite numbers, ``n_l >= 1``, one ``d >= 1`` for
        all), the input layer first, the output layer last.

    Returns:
      ``Substrate(layers)`` with float32 NumPy copies. ValueError naming ``layers[i]`` for a bad layer.
    """
    return Substrate(_checked_layers(layers, owner="substrate"))


def _checked_layers(layers: Sequence[Any], *, owner: str) -> tuple[np.ndarray, ...]:
    """The layers as float32 NumPy arrays, each ``[n_l, d]`` with one ``d``, else ValueError naming ``layers[i]``."""
    if not isinstance(layers, (tuple, list)):
        raise ValueError(f"{owner}: layers must be a sequence of [n, d] arrays, got {type(layers).__name__}")
    if len(layers) < 2:
        raise ValueError(f"{owner}: needs at least two layers (inputs and outputs), got {len(layers)}")
    checked = []
    for i, layer in enumerate(layers):
        try:
            array = np.array(layer, dtype=np.float32)
        except (TypeError, ValueError):
            raise ValueError(f"{owner}: layers[{i}] must be an array of coordinates [n, d], got {layer!r}") from None
        if array.ndim != 2 or array.shape[0] < 1 or array.shape[1] < 1:
            raise ValueError(f"{owner}: layers[{i}] must have shape [n, d] with n >= 1 nodes and d >= 1 "
                             f"coordinates, got shape {array.shape}")
        if checked and array.shape[1] != checked[0].shape[1]:
            raise ValueError(f"{owner}: layers[{i}] has {array.shape[1]} coordinates per node but layers[0] has "
                             f"{checked[0].shape[1]}: every layer needs the same d")
        if not np.all(np.isfinite(array)):
            raise ValueError(f"{owner}: layers[{i}] must hold finite coordinates")
        checked.append(array)
    return tuple(checked)


def _spread(count: int) -> np.ndarray:
    """``count`` points evenly over [-1, 1]; a single point at 0."""
    return np.zeros(1) if count == 1 else np.linspace(-1.0, 1.0, count)


def grid_substrate(num_inputs: int, hidden_sizes: Sequence[int], num_outputs: int) -> Substrate:
    """A 2-D layered substrate: layer ``l`` at ``y = _spread(L + 1)[l]`` (inputs at ``y = -1``, outputs at
    ``y = 1``), its nodes evenly on ``x`` in [-1, 1] in order (a layer of one node at ``x = 0``).

    Args:
      num_inputs: input nodes, the task's ``obs_size`` (positive int).
      hidden_sizes: nodes of each hidden layer (positive ints; ``()`` for none).
      num_outputs: output nodes, the head's units (positive int).

    Returns:
      :class:`Substrate` with ``d = 2``, coordinates ``(x, y)``.
    """
    owner = "grid_substrate"
    num_inputs = _common.positive_int(num_inputs, "num_inputs", owner=owner)
    num_outputs = _common.positive_int(num_outputs, "num_outputs", owner=owner)
    if isinstance(hidden_sizes, (str, bytes)) or not isinstance(hidden_sizes, Sequence):
        raise ValueError(f"{owner}: hidden_sizes must be a sequence of positive ints, got {hidden_sizes!r}")
    hidden = [_common.positive_int(size, f"hidden_sizes[{i}]", owner=owner) for i, size in enumerate(hidden_sizes)]
    sizes = [num_inputs, *hidden, num_outputs]
    ys = _spread(len(sizes))
    return substrate(*[np.stack([_spread(n), np.full(n, y)], axis=1) for n, y in zip(sizes, ys)])


def cppn_io(layout: Substrate) -> tuple[int, int]:
    """``(num_inputs, num_outputs)`` of the CPPN for ``layout``, i.e. ``(2 d, 2)``: the sizes to give
    ``solvers.neat``."""
    return layout.cppn_inputs, CPPN_OUTPUTS


def express(raw: jax.Array, weight_threshold: float, max_weight: float) -> jax.Array:
    """HyperNEAT's expression (Stanley et al. 2009) of raw CPPN outputs, elementwise: 0 where
    ``|clip(v, -1, 1)| <= weight_threshold``, else ``sign(v) (|v| - t) / (1 - t) max_weight``."""
    value = jnp.clip(raw, -1.0, 1.0)
    magnitude = (jnp.abs(value) - weight_threshold) / (1.0 - weight_threshold) * max_weight
    return jnp.where(jnp.abs(value) > weight_threshold, jnp.sign(value) * magnitude, 0.0)


def _number(value: Any, name: str, *, owner: str, low: float, high: float | None, open_low: bool) -> float:
    real = isinstance(value, numbers.Real) and not isinstance(value, bool) and np.isfinite(float(value))
    ok = real and (float(value) > low if open_low else float(value) >= low) and (high is None or float(value) < high)
    if not ok:
        bound = f"{'>' if open_low else '>='} {low}" + (f" and < {high}" if high is not None else "")
        raise ValueError(f"{owner}: {name} must be a finite number {bound}, got {value!r}")
    return float(value)


def hyperneat(
    substrate: Substrate,
    cppn_max_nodes: int,
    cppn_max_conns: int,
    head: heads_lib.Head | str = heads_lib.continuous(),
    *,
    weight_threshold: float = 0.2,
    max_weight: float = 3.0,
    hidden_activation: str | Callable[[jax.Array], jax.Array] = "tanh",
    cppn_activations: Sequence[str] = CPPN_ACTIVATIONS,
    cppn_aggregations: Sequence[str] = ("sum",),
) -> Policy:
    """Builds a HyperNEAT policy: the params are a CPPN genome, the network is the substrate it paints.

    Args:
      substrate: the fixed network's node coordinates (:class:`Substrate`, from :func:`substrate` or
        :func:`grid_substrate`): ``substrate.num_inputs`` must be the task's ``obs_size`` and
        ``substrate.num_outputs`` the head's units.
      cppn_max_nodes: node rows of a CPPN genome, inputs and outputs included (>= ``2 d + 2``).
      cppn_max_conns: connection rows of a CPPN genome (>= ``4 d``, the minimal genome's).
      head: output head (a :class:`~evojax_rl.policies.heads.Head` or a name). Default ``continuous()``.
      weight_threshold: expression threshold ``t`` in [0, 1): raw CPPN outputs with ``|v| <= t`` give no
        connection (weight 0) or a zero bias. Default 0.2.
      max_weight: largest expressed magnitude (> 0). Default 3.0.
      hidden_activation: the substrate's hidden nonlinearity, a name of the policies' activations
        (``tanh``, ``relu``, ``elu``, ``gelu``, ``sigmoid``, ``identity``; these are the plain functions, not
        neat-python's scaled ones) or a callable. Default ``"tanh"``. The output layer is linear; the head maps
        it to the action.
      cppn_activations: the activation functions CPPN genomes may use, names of
        :data:`~evojax_rl.solvers.neat_genome.ACTIVATIONS`; pass the same as ``solvers.neat``'s
        ``activation_options``. Default :data:`CPPN_ACTIVATIONS`.
      cppn_aggregations: likewise for aggregation functions (``aggregation_options``). Default ``("sum",)``.

    Returns:
      ``Policy("hyperneat", init, initial_carry, apply, recurrent=False)``:

      - ``init(key, obs_size, action_size)``: the minimal CPPN genome ``{"nodes": [cppn_max_nodes, 5],
        "conns": [cppn_max_conns, 5]}`` (every input to both outputs, ``N(0, 1)`` weights): the template
        ``solvers.neat(pop_size, *cppn_io(substrate), max_nodes=cppn_max_nodes, max_conns=cppn_max_conns,
        activation_options=cppn_activations)`` takes. Validates ``obs_size`` and the head's units against
        the substrate.
      - ``initial_carry(params) -> {"weights": ([n_0, n_1], ..., [n_{L-1}, n_L]), "biases": ([n_1], ...,
        [n_L])}``: the expressed substrate, a constant of the episode.
      - ``apply(params, obs [n_0], carry, key) -> (action, carry)``.

    The CPPN's sizes for the solver: :func:`cppn_io` ``(substrate)`` = ``(substrate.cppn_inputs,``
    :data:`CPPN_OUTPUTS` ``)``.
    """
    owner = "hyperneat"
    if not isinstance(substrate, Substrate):
        raise ValueError(f"{owner}: substrate must be a Substrate (from policies.substrate(...) or "
                         f"policies.grid_substrate(...)), got {type(substrate).__name__}")
    # Again here: a Substrate(...) built directly skips substrate()'s checks.
    substrate = Substrate(_checked_layers(substrate.layers, owner=f"{owner}: substrate"))
    dim = substrate.dim
    cppn_inputs, cppn_outputs = cppn_io(substrate)
    cppn_max_nodes = _common.positive_int(cppn_max_nodes, "cppn_max_nodes", owner=owner)
    cppn_max_conns = _common.positive_int(cppn_max_conns, "cppn_max_conns", owner=owner)
    if cppn_max_nodes < cppn_inputs + cppn_outputs:
        raise ValueError(f"{owner}: cppn_max_nodes must be >= 2 d + 2 = {cppn_inputs + cppn_outputs} (the CPPN's "
                         f"input pins and outputs for a {dim}-D substrate), got {cppn_max_nodes}")
    if cppn_max_conns < cppn_inputs * cppn_outputs:
        raise ValueError(f"{owner}: cppn_max_conns must be >= {cppn_inputs * cppn_outputs} (the minimal CPPN's "
                         f"connections, every input to both outputs), got {cppn_max_conns}")
    head = heads_lib.get(head, owner=owner)
    weight_threshold = _number(weight_threshold, "weight_threshold", owner=owner, low=0.0, high=1.0,
                               open_low=False)
    max_weight = _number(max_weight, "max_weight", owner=owner, low=0.0, high=None, open_low=True)
    if not callable(hidden_activation) and hidden_activation not in _common.ACTIVATIONS:
        names = _common.ACTIVATIONS
        raise ValueError(f"{owner}: unknown hidden_activation {hidden_activation!r}: choose one of "
                         f"{', '.join(names)}{_common.closest_hint(hidden_activation, names)}")
    hidden_fn = _common.activation(hidden_activation, owner=owner)
    cppn_activations = check_names(cppn_activations, genes.ACTIVATION_NAMES, "cppn_activations", owner=owner)
    cppn_aggregations = check_names(cppn_aggregations, genes.AGGREGATION_NAMES, "cppn_aggregations", owner=owner)
    cppn = neat_network(cppn_inputs, cppn_outputs, cppn_max_nodes, cppn_max_conns, head=heads_lib.identity(),
                        activations=cppn_activations, aggregations=cppn_aggregations)

    # Every CPPN query of an episode as one host constant [Q, 2 d]: the connections of each consecutive pair of
    # layers (source-major, so a block reshapes to [n_l, n_{l+1}]), then one bias query per non-input node.
    sizes = substrate.sizes
    blocks = []
    for source, target in zip(substrate.layers[:-1], substrate.layers[1:]):
        pairs = np.concatenate([np.repeat(source, len(target), axis=0), np.tile(target, (len(source), 1))], axis=1)
        blocks.append(pairs)
    targets = np.concatenate(substrate.layers[1:], axis=0)
    blocks.append(np.concatenate([np.zeros_like(targets), targets], axis=1))
    queries = np.concatenate(blocks, axis=0).astype(np.float32)
    weight_ends = np.cumsum([0] + [a * b for a, b in zip(sizes[:-1], sizes[1:])])
    bias_ends = weight_ends[-1] + np.cumsum([0, *sizes[1:]])

    def init(key: jax.Array, obs_size: int, action_size: int) -> dict[str, jax.Array]:
        obs_size = _common.positive_int(obs_size, "obs_size", owner=owner)
        units = head.units(action_size)
        if obs_size != substrate.num_inputs:
            raise ValueError(f"{owner}: the task's obs_size {obs_size} must equal the substrate's input nodes "
                             f"({substrate.num_inputs}, len(substrate.layers[0]))")
        if units != substrate.num_outputs:
            raise ValueError(f"{owner}: head {head.name!r} needs {units} output units for action_size "
                             f"{action_size}, but the substrate's output layer has {substrate.num_outputs} nodes")
        return minimal_genome(key, cppn_inputs, cppn_outputs, cppn_max_nodes, cppn_max_conns,
                              activation=cppn_activations[0], aggregation=cppn_aggregations[0])

    def initial_carry(params: dict[str, jax.Array]) -> dict[str, tuple[jax.Array, ...]]:
        nodes, conns = params["nodes"], params["conns"]
        if nodes.shape != (cppn_max_nodes, 5) or conns.shape != (cppn_max_conns, 5):
            raise ValueError(f"{owner}: params must be a CPPN genome {{'nodes': ({cppn_max_nodes}, 5), 'conns': "
                             f"({cppn_max_conns}, 5)}} (vmap for populations), got nodes {tuple(nodes.shape)}, "
                             f"conns {tuple(conns.shape)}")
        phenotype = cppn.initial_carry(params)
        raw = jax.vmap(lambda q: cppn.apply(params, q, phenotype, None)[0])(jnp.asarray(queries))   # [Q, 2]
        weights = tuple(express(raw[a:b, WEIGHT_OUTPUT], weight_threshold, max_weight).reshape(n, m)
                        for a, b, n, m in zip(weight_ends[:-1], weight_ends[1:], sizes[:-1], sizes[1:]))
        biases = tuple(express(raw[a:b, BIAS_OUTPUT], weight_threshold, max_weight)
                       for a, b in zip(bias_ends[:-1], bias_ends[1:]))
        return {"weights": weights, "biases": biases}

    def apply(params, obs: jax.Array, carry: dict, key: jax.Array | None):
        del params   # the carry is the expressed network
        h = _common.check_obs(obs, substrate.num_inputs, owner=owner)
        last = len(carry["weights"]) - 1
        for layer, (w, b) in enumerate(zip(carry["weights"], carry["biases"])):
            h = h @ w + b
            if layer < last:
                h = hidden_fn(h)
        return heads_lib.act(head, h, key, owner=owner), carry

    # Like neat_network's feed-forward carry, the expressed substrate is the same at every step: no state.
    return Policy("hyperneat", init, initial_carry, apply, recurrent=False)
