"""A NEAT genome drawn as its network: nodes by layer, enabled connections, weights as colours (PNG).

:func:`layout` is the geometry, plain Python on the genome's arrays (:mod:`evojax_rl.solvers.neat_genome`'s
format, one genome, padding rows ignored): inputs in column 0 (input ``i``, key ``-(i + 1)``, from the top),
each hidden node in the column of its longest path from the inputs over enabled connections (a hidden node
without enabled inputs in column 1; an edge that closes a cycle, in a recurrent genome, does not count), and
every output in the last column, one right of the deepest hidden node. Within a column the nodes go top to
bottom in key order (inputs from ``-1`` down), centred on ``y = 0`` one unit apart. Disabled connections and
connections to a missing node are not drawn.

:func:`draw` writes the PNG with matplotlib (the ``report`` extra; without it, an ImportError that says so).
Connections are coloured by weight on a diverging map centred on 0 (blue negative, red positive), their width
grows with ``|weight|``; an edge that goes back a column or to its own node (recurrent) is drawn as an arc.
"""

from __future__ import annotations

import textwrap
from typing import NamedTuple

import numpy as np

from evojax_rl.solvers import neat_genome as genes


class Layout(NamedTuple):
    """The geometry of one genome's network.

    Attributes:
      inputs, outputs, hidden: node keys by role (inputs ``-1, -2, ...``; outputs ``0 .. num_outputs - 1``;
        hidden in increasing key order).
      column: ``{key: column}``; position: ``{key: (x, y)}`` with ``x`` the column.
      edges: ``[(in_key, out_key, weight)]``, the enabled connections in innovation order.
      depth: the outputs' column.
    """

    inputs: list[int]
    outputs: list[int]
    hidden: list[int]
    column: dict[int, int]
    position: dict[int, tuple[float, float]]
    edges: list[tuple[int, int, float]]
    depth: int


def layout(genome, num_outputs: int) -> Layout:
    """The :class:`Layout` of ``genome`` (``{"nodes": [N, 5], "conns": [C, 5]}``, NumPy or JAX arrays)."""
    nodes, conns = np.asarray(genome["nodes"], np.float64), np.asarray(genome["conns"], np.float64)
    keys = [int(k) for k in nodes[:, genes.KEY] if not np.isnan(k)]
    present = set(keys)
    inputs = sorted((k for k in keys if k < 0), reverse=True)
    outputs = sorted(k for k in keys if 0 <= k < num_outputs)
    hidden = sorted(k for k in keys if k >= num_outputs)
    edges = [(int(row[genes.IN]), int(row[genes.OUT]), float(row[genes.WEIGHT]))
             for row in conns[np.argsort(np.where(np.isnan(conns[:, genes.INNOVATION]), np.inf,
                                                  conns[:, genes.INNOVATION]), kind="stable")]
             if not np.isnan(row[genes.INNOVATION]) and row[genes.ENABLED] > 0.5
             and int(row[genes.IN]) in present and int(row[genes.OUT]) in present]
    hidden_set = set(hidden)
    feeds: dict[int, list[int]] = {k: [] for k in hidden}
    for a, b, _ in edges:
        if b in hidden_set and a != b and (a < 0 or a in hidden_set):
            feeds[b].append(a)
    column = {k: 0 for k in inputs}

    def place(key: int, visiting: set) -> int:
        # Longest path from the inputs; a predecessor still being placed closes a cycle and is skipped.
        if key in column:
            return column[key]
        visiting.add(key)
        below = [place(a, visiting) for a in feeds[key] if a not in visiting]
        visiting.discard(key)
        column[key] = 1 + max(below, default=0)
        return column[key]

    for key in hidden:
        place(key, set())
    depth = 1 + max((column[k] for k in hidden), default=0)
    column.update({k: depth for k in outputs})
    position: dict[int, tuple[float, float]] = {}
    for c in range(depth + 1):
        members = [k for k in (*inputs, *hidden, *outputs) if column[k] == c]
        for index, key in enumerate(members):
            position[key] = (float(c), (len(members) - 1) / 2 - index)
    return Layout(inputs, outputs, hidden, column, position, edges, depth)


def draw(genome, path: str, *, num_outputs: int, title: str | None = None, input_names=None,
         output_names=None, activations: bool = False) -> Layout:
    """Writes the network of ``genome`` as a PNG at ``path``; returns its :class:`Layout`.

    ``input_names`` / ``output_names``: labels of the input pins and output nodes (default ``in i`` and
    ``out j``); hidden nodes are labelled by their key. ``activations``: add each hidden and output node's
    activation name to its label (a weight agnostic network is its topology and its activations, the way
    Gaier & Ha (2019) draw theirs). Raises ImportError naming the package when matplotlib is missing."""
    try:
        import matplotlib
    except ImportError:
        raise ImportError("drawing a NEAT network needs matplotlib: pip install matplotlib") from None
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import TwoSlopeNorm
    from matplotlib.patches import FancyArrowPatch

    shape = layout(genome, num_outputs)
    rows = max(sum(1 for c in shape.column.values() if c == col) for col in range(shape.depth + 1))
    figure_width = max(5.0, 2.2 + 1.8 * shape.depth)
    figure, axis = plt.subplots(figsize=(figure_width, 1.4 + 0.55 * rows), constrained_layout=True)
    limit = max([abs(w) for _, _, w in shape.edges] + [1e-6])
    norm = TwoSlopeNorm(vmin=-limit, vcenter=0.0, vmax=limit)
    cmap = plt.get_cmap("coolwarm")
    for a, b, weight in shape.edges:
        (x0, y0), (x1, y1) = shape.position[a], shape.position[b]
        colour, width = cmap(norm(weight)), 0.6 + 2.4 * abs(weight) / limit
        if a == b:           # a self-loop: a small circle above the node
            axis.add_patch(plt.Circle((x0, y0 + 0.17), 0.12, fill=False, color=colour, linewidth=width, zorder=1))
            continue
        backwards = shape.column[b] <= shape.column[a]
        axis.add_patch(FancyArrowPatch((x0, y0), (x1, y1), arrowstyle="-|>", mutation_scale=9, color=colour,
                                       linewidth=width, shrinkA=9, shrinkB=9, zorder=1,
                                       connectionstyle="arc3,rad=0.35" if backwards else "arc3,rad=0.0"))
    styles = {"input": ("#d9d9d9", "s"), "hidden": ("#ffffff", "o"), "output": ("#c7e9c0", "o")}
    node_rows = np.asarray(genome["nodes"], np.float64)
    activation_of = {int(row[genes.KEY]): genes.ACTIVATION_NAMES[int(row[genes.ACTIVATION])]
                     for row in node_rows if not np.isnan(row[genes.KEY])}
    names_in = list(input_names) if input_names is not None else [f"in {i}" for i in range(len(shape.inputs))]
    names_out = list(output_names) if output_names is not None else [f"out {j}" for j in range(len(shape.outputs))]
    for role, members in (("input", shape.inputs), ("hidden", shape.hidden), ("output", shape.outputs)):
        face, marker = styles[role]
        for key in members:
            x, y = shape.position[key]
            axis.scatter([x], [y], s=260, c=face, marker=marker, edgecolors="black", linewidths=0.8, zorder=2)
            label = (names_in[-key - 1] if role == "input" else names_out[key] if role == "output" else str(key))
            if activations and role != "input":
                label = f"{label}\n{activation_of[key]}" if role == "hidden" else f"{label} ({activation_of[key]})"
            offset = {"input": (-0.12, "right"), "output": (0.12, "left"), "hidden": (0.0, "center")}[role]
            axis.annotate(label, (x + offset[0], y + (0.0 if role != "hidden" else -0.28)), fontsize=8,
                          ha=offset[1], va="center")
    mappable = plt.cm.ScalarMappable(norm=norm, cmap=cmap)
    figure.colorbar(mappable, ax=axis, label="connection weight", shrink=0.8)
    axis.set_xlim(-0.9, shape.depth + 0.9)
    half = max(rows / 2, 1.0)
    axis.set_ylim(-half - 0.2, half + 0.3)
    axis.set_axis_off()
    axis.set_title(textwrap.fill(title or f"NEAT network: {describe(genome, num_outputs)}", int(figure_width * 10)),
                   fontsize=9)
    figure.savefig(path, dpi=110)
    plt.close(figure)
    return shape


def describe_activations(genome, num_outputs: int) -> str:
    """``"hidden 3 sin, 4 gauss; out 0 tanh"``: each hidden node's (by key, in the layout's order) and each
    output's activation, the part of a weight agnostic network that its shared weight does not say."""
    shape = layout(genome, num_outputs)
    rows = np.asarray(genome["nodes"], np.float64)
    name = {int(row[genes.KEY]): genes.ACTIVATION_NAMES[int(row[genes.ACTIVATION])]
            for row in rows if not np.isnan(row[genes.KEY])}
    hidden = ", ".join(f"{key} {name[key]}" for key in shape.hidden)
    outputs = ", ".join(f"{key} {name[key]}" for key in shape.outputs)
    return f"hidden {hidden}; out {outputs}" if hidden else f"out {outputs}"


def describe(genome, num_outputs: int) -> str:
    """``"2 hidden nodes, 9 enabled connections of 11"``: a genome's size in words."""
    conns = np.asarray(genome["conns"])
    total = int(np.sum(~np.isnan(conns[:, genes.INNOVATION])))
    shape = layout(genome, num_outputs)
    return (f"{len(shape.hidden)} hidden node{'s' if len(shape.hidden) != 1 else ''}, {len(shape.edges)} enabled "
            f"connection{'s' if len(shape.edges) != 1 else ''} of {total}")
