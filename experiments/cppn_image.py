"""CPPN pictures: NEAT evolves a CPPN of (x, y, d) to reproduce a target pattern, rendered picbreeder-style as PNG.

    PYTHONPATH=. python experiments/cppn_image.py [--target rings] [--pop 150] [--generations 200] [--seed 0] \\
        [--out runs/cppn-image]

A CPPN (Stanley 2007, "Compositional pattern-producing networks: A novel abstraction of development", Genetic
Programming and Evolvable Machines 8(2)) is a NEAT genome whose nodes use ``sin``, ``gauss``, ``abs``,
``square``, ... (:data:`evojax_rl.policies.hyperneat.CPPN_ACTIVATIONS`); queried at every pixel's coordinates it
paints a picture, as in Picbreeder (Secretan et al. 2011). Here the CPPN has three inputs, ``x``, ``y`` in
[-1, 1] and ``d = sqrt(x^2 + y^2)`` (the genome's node biases play the constant input), and one output, the
intensity, clipped to [0, 1]. Fitness is ``-MSE`` against the target on a ``--train-resolution`` grid
(default 32 x 32); NEAT (:func:`evojax_rl.solvers.neat`) runs all generations as one compiled scan.

Targets (:data:`TARGETS`, functions of the coordinates): ``ring`` (one gaussian ring), ``rings`` (concentric
rings, a periodic function of ``d``), ``checker`` (a smooth 2 x 2 checkerboard, a product of periodic functions
of ``x`` and ``y``), ``yinyang``.

NEAT's settings are :data:`SETTINGS`; ``--set KEY=VALUE`` (repeatable) overrides one (a ``solvers.neat``
setting, the value a Python literal), e.g. ``--set target_species=None``.

Writes to ``--out``: ``champion.png`` (the best genome at ``--resolution`` pixels square, default 256),
``target.png`` (same size), ``contact_sheet.png`` (the target, then the champion of ``--snapshots`` generations
spread over the run, each titled with its generation and MSE; 200 x 230 pixels a tile), ``champion_cppn.png``
(the network, :mod:`evojax_rl.neat_draw`) and ``result.json``; prints the MSE curve every few generations.
"""

from __future__ import annotations

import argparse
import ast
import json
import os
import time

import jax
import jax.numpy as jnp
import numpy as np

from evojax_rl import policies, solvers
from evojax_rl.policies.hyperneat import CPPN_ACTIVATIONS


def _smooth_step(z, sharpness=8.0):
    return 0.5 + 0.5 * np.tanh(sharpness * z)


def _yinyang(x, y):
    # The disc of radius 0.9: white on the right half, black on the left, a black and a white half-disc of
    # radius 0.45 swapped on the vertical axis, and the two small eyes.
    r = 0.9
    d = np.hypot(x, y)
    white = x > 0
    upper, lower = np.hypot(x, y - r / 2) < r / 2, np.hypot(x, y + r / 2) < r / 2
    white = np.where(upper, True, np.where(lower, False, white))
    white = np.where(np.hypot(x, y - r / 2) < r / 8, False, white)
    white = np.where(np.hypot(x, y + r / 2) < r / 8, True, white)
    return np.where(d < r, white.astype(float), 0.5)


TARGETS = {
    "ring": lambda x, y: np.exp(-((np.hypot(x, y) - 0.55) / 0.18) ** 2),
    "rings": lambda x, y: 0.5 + 0.5 * np.cos(2 * np.pi * 2.0 * np.hypot(x, y)),
    "checker": lambda x, y: _smooth_step(np.sin(np.pi * x) * np.sin(np.pi * y), 4.0),
    "yinyang": _yinyang,
}


# Outputs and new nodes draw their activation from the whole set (a sigmoid-only start would need many mutations
# before a sin or gauss appears); connections are added more often than deleted so that structure accumulates;
# the dynamic threshold holds about 8 species (with the fixed threshold 3.0 the population settled on one local
# optimum within 40 generations: rings reached MSE 0.107 in 200 generations, 0.0035 in 150 with target_species=8,
# experiments/RESULTS.md, NEAT: "HyperNEAT and CPPN pictures").
SETTINGS = dict(elitism=2, species_elitism=2, max_stagnation=25, target_species=8,
                activation_options=CPPN_ACTIVATIONS, activation_default="random", activation_mutate_rate=0.1,
                conn_add_prob=0.5, conn_delete_prob=0.1, node_add_prob=0.3, node_delete_prob=0.05)


def parse_setting(text: str) -> tuple[str, object]:
    """``KEY=VALUE`` of ``--set``: the value as a Python literal (``0.3``, ``True``, ``'tanh'``), else a string."""
    key, sep, value = text.partition("=")
    if not sep or not key:
        raise argparse.ArgumentTypeError(f"--set takes KEY=VALUE (a solvers.neat setting), got {text!r}")
    try:
        return key, ast.literal_eval(value)
    except (ValueError, SyntaxError):
        return key, value


def grid(resolution: int) -> tuple[np.ndarray, np.ndarray]:
    """Pixel centres of a ``resolution`` square over [-1, 1]^2 (row 0 at the top, y = +1): ``x, y [R, R]``."""
    centres = (np.arange(resolution) + 0.5) / resolution * 2.0 - 1.0
    x, y = np.meshgrid(centres, -centres)
    return x, y


def cppn_inputs(resolution: int) -> np.ndarray:
    """``[R * R, 3]`` float32: ``(x, y, d)`` of every pixel, row-major."""
    x, y = grid(resolution)
    return np.stack([x, y, np.hypot(x, y)], axis=-1).reshape(-1, 3).astype(np.float32)


def target_image(name: str, resolution: int) -> np.ndarray:
    return np.asarray(TARGETS[name](*grid(resolution)), np.float32)


def make_painter(max_nodes: int, max_conns: int):
    """``paint(genome, inputs [M, 3]) -> [M]`` intensities in [0, 1]: the genome as a CPPN (its network from
    :func:`evojax_rl.policies.neat_network`), built once and queried at every pixel in one ``vmap``."""
    cppn = policies.neat_network(3, 1, max_nodes, max_conns, head="identity", activations=CPPN_ACTIVATIONS)

    def paint(genome, inputs):
        phenotype = cppn.initial_carry(genome)
        raw = jax.vmap(lambda q: cppn.apply(genome, q, phenotype, None)[0][0])(inputs)
        return jnp.clip(raw, 0.0, 1.0)

    return cppn, paint


def evolve_image(target: np.ndarray, *, pop: int, generations: int, seed: int, max_nodes: int, max_conns: int,
                 settings: dict | None = None):
    """NEAT on ``-MSE`` against ``target [r, r]``: ``(best genome, best fitness, per-generation champion genomes
    {"nodes": [G, N, 5], "conns": [G, C, 5]}, their fitness [G])``. ``settings`` override :data:`SETTINGS`."""
    resolution = target.shape[0]
    cppn, paint = make_painter(max_nodes, max_conns)
    solver = solvers.neat(pop, 3, 1, max_nodes=max_nodes, max_conns=max_conns, **{**SETTINGS, **(settings or {})})
    inputs, flat_target = jnp.asarray(cppn_inputs(resolution)), jnp.asarray(target.reshape(-1))

    def generation(state, key):
        population, state = solver.ask(key, state)
        images = jax.vmap(paint, (0, None))(population, inputs)
        fitness = -jnp.mean((images - flat_target) ** 2, axis=1)
        state = solver.tell(state, population, fitness)
        champion = jnp.argmax(fitness)
        return state, (jax.tree_util.tree_map(lambda leaf: leaf[champion], population), fitness[champion])

    def run(key):
        state = solver.init(key, cppn.init(key, 3, 1))
        keys = jax.vmap(lambda g: jax.random.fold_in(key, g))(jnp.arange(generations))
        state, (champions, fitness) = jax.lax.scan(generation, state, keys)
        best, best_fitness = solver.best(state)
        return best, best_fitness, champions, fitness

    return jax.jit(run)(jax.random.PRNGKey(seed))


def snapshot_generations(generations: int, count: int) -> list[int]:
    """``count`` generations spread from the first to the last (fewer when there are fewer generations)."""
    return sorted(set(np.linspace(0, generations - 1, max(1, count)).round().astype(int).tolist()))


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--target", default="rings", choices=sorted(TARGETS), help="pattern to reproduce "
                        "(default rings)")
    parser.add_argument("--pop", type=int, default=150, help="genomes per generation (default 150)")
    parser.add_argument("--generations", type=int, default=200, help="generations (default 200)")
    parser.add_argument("--seed", type=int, default=0, help="run seed (default 0)")
    parser.add_argument("--train-resolution", type=int, default=32, help="fitness grid side (default 32)")
    parser.add_argument("--resolution", type=int, default=256, help="rendered side in pixels (default 256)")
    parser.add_argument("--snapshots", type=int, default=5, help="champions on the contact sheet (default 5)")
    parser.add_argument("--max-nodes", type=int, default=24, help="CPPN node rows, inputs included (default 24)")
    parser.add_argument("--max-conns", type=int, default=64, help="CPPN connection rows (default 64)")
    parser.add_argument("--set", dest="settings", action="append", type=parse_setting, default=[],
                        metavar="KEY=VALUE", help="a solvers.neat setting over SETTINGS (repeatable)")
    parser.add_argument("--out", default="runs/cppn-image", help="output folder (default runs/cppn-image)")
    args = parser.parse_args(argv)

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from evojax_rl import neat_draw

    train_target = target_image(args.target, args.train_resolution)
    began = time.perf_counter()
    best, best_fitness, champions, fitness = evolve_image(
        train_target, pop=args.pop, generations=args.generations, seed=args.seed, max_nodes=args.max_nodes,
        max_conns=args.max_conns, settings=dict(args.settings))
    mse = -np.asarray(fitness)
    seconds = time.perf_counter() - began
    for generation in snapshot_generations(args.generations, 11):
        print(f"generation {generation:4d}  champion MSE {mse[generation]:.5f}")

    os.makedirs(args.out, exist_ok=True)
    _, paint = make_painter(args.max_nodes, args.max_conns)
    paint = jax.jit(paint)
    high = jnp.asarray(cppn_inputs(args.resolution))
    shape = (args.resolution, args.resolution)
    full_target = target_image(args.target, args.resolution)
    champion_image = np.asarray(paint(best, high)).reshape(shape)
    plt.imsave(os.path.join(args.out, "champion.png"), champion_image, cmap="gray", vmin=0.0, vmax=1.0)
    plt.imsave(os.path.join(args.out, "target.png"), full_target, cmap="gray", vmin=0.0, vmax=1.0)
    # The champion's error at the rendering resolution: a CPPN is resolution-independent, so this is close to
    # the training MSE unless the pattern has detail between the training pixels.
    render_mse = float(np.mean((champion_image - full_target) ** 2))

    picked = snapshot_generations(args.generations, args.snapshots)
    tiles = [("target", full_target)] + [
        (f"generation {g}\nMSE {mse[g]:.4f}",
         np.asarray(paint(jax.tree_util.tree_map(lambda leaf, g=g: leaf[g], champions), high)).reshape(shape))
        for g in picked]
    figure, axes = plt.subplots(1, len(tiles), figsize=(2.0 * len(tiles), 2.3), dpi=100, squeeze=False)
    figure.subplots_adjust(left=0.01, right=0.99, bottom=0.01, top=0.84, wspace=0.05)
    for axis, (title, image) in zip(axes[0], tiles):
        axis.imshow(image, cmap="gray", vmin=0.0, vmax=1.0, interpolation="nearest")
        axis.set_title(title, fontsize=8)
        axis.axis("off")
    figure.savefig(os.path.join(args.out, "contact_sheet.png"), dpi=100)
    plt.close(figure)
    neat_draw.draw(best, os.path.join(args.out, "champion_cppn.png"), num_outputs=1,
                   title=f"CPPN for {args.target!r}, MSE {-float(best_fitness):.4f}",
                   input_names=["x", "y", "d"], output_names=["intensity"])

    summary = {
        "target": args.target, "settings": dict(args.settings), "pop": args.pop, "generations": args.generations,
        "seed": args.seed,
        "train_resolution": args.train_resolution, "resolution": args.resolution,
        "best_mse": -float(best_fitness), "render_mse": render_mse,
        "first_mse": float(mse[0]), "snapshots": {int(g): float(mse[g]) for g in picked},
        "hidden_nodes": int(np.sum(~np.isnan(np.asarray(best["nodes"])[:, 0]))) - 4,
        "enabled_connections": int(np.sum(np.asarray(best["conns"])[:, 4] > 0.5)),
        "seconds": round(seconds, 1), "tiles": len(tiles),
    }
    with open(os.path.join(args.out, "result.json"), "w") as handle:
        json.dump(summary, handle, indent=1)
    print(f"best MSE {summary['best_mse']:.5f} (generation 0: {summary['first_mse']:.5f}; at {args.resolution} px: "
          f"{render_mse:.5f}), {summary['hidden_nodes']} hidden nodes, {summary['enabled_connections']} enabled "
          f"connections, {seconds:.0f} s; wrote {args.out}/champion.png, contact_sheet.png, target.png")
    return summary


if __name__ == "__main__":
    main()
