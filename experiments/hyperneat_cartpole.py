"""HyperNEAT on cartpole: NEAT evolves a CPPN, the CPPN paints a fixed 4-8-2 substrate that balances the pole.

    PYTHONPATH=. python experiments/hyperneat_cartpole.py [--pop 100] [--generations 20] [--seed 0] \\
        [--hidden 8] [--out runs/hyperneat-cartpole]

The task is ``tasks.make("cartpole")`` (500 steps, two discrete actions, argmax over two output nodes). The
substrate is :func:`evojax_rl.policies.grid_substrate` ``(4, (hidden,), 2)``: inputs at ``y = -1``, the hidden
layer at ``y = 0``, outputs at ``y = 1``, each layer's nodes evenly on ``x`` in [-1, 1]. The CPPN has 4 inputs
``(x1, y1, x2, y2)`` and 2 outputs (weight, bias), the activations of
:data:`evojax_rl.policies.hyperneat.CPPN_ACTIVATIONS`; its outputs start as ``tanh`` (signed weights) and every
node's activation mutates with probability 0.2. One episode per genome and generation; after the last
generation the champion (``solver.center``) plays ``--eval-episodes`` fresh episodes.

Prints one line per generation (max and mean return), then the champion's mean return on the fresh episodes;
with ``--out``, writes ``result.json`` (the settings, the curves, the evaluation) and ``champion_cppn.png``
(the CPPN's network, :mod:`evojax_rl.neat_draw`).
"""

from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np

import evojax_rl
from evojax_rl import policies, solvers, tasks
from evojax_rl.policies.hyperneat import CPPN_ACTIVATIONS

# NEAT settings for the CPPN: elites keep the champion, few deletions (the CPPN is small), activations mutate so
# that sin/gauss/abs nodes appear.
SETTINGS = dict(elitism=2, species_elitism=2, max_stagnation=20, conn_add_prob=0.3, conn_delete_prob=0.05,
                node_add_prob=0.2, node_delete_prob=0.05, activation_options=CPPN_ACTIVATIONS,
                activation_default="tanh", activation_mutate_rate=0.2)


def build(pop: int, hidden: int, *, cppn_max_nodes: int = 16, cppn_max_conns: int = 40):
    """``(task, substrate, policy, solver)`` of the experiment."""
    task = tasks.make("cartpole")
    layout = policies.grid_substrate(task.obs_size, (hidden,) if hidden else (), task.action_size)
    policy = policies.hyperneat(layout, cppn_max_nodes, cppn_max_conns, head="argmax",
                                cppn_activations=CPPN_ACTIVATIONS)
    cppn_inputs, cppn_outputs = policies.cppn_io(layout)
    solver = solvers.neat(pop, cppn_inputs, cppn_outputs, max_nodes=cppn_max_nodes, max_conns=cppn_max_conns,
                          **SETTINGS)
    return task, layout, policy, solver


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--pop", type=int, default=100, help="CPPN genomes per generation (default 100)")
    parser.add_argument("--generations", type=int, default=20, help="generations (default 20)")
    parser.add_argument("--seed", type=int, default=0, help="run seed (default 0)")
    parser.add_argument("--hidden", type=int, default=8, help="hidden substrate nodes, 0 for none (default 8)")
    parser.add_argument("--eval-episodes", type=int, default=100, help="fresh episodes for the champion (default 100)")
    parser.add_argument("--out", help="output folder for result.json and champion_cppn.png (default: none)")
    args = parser.parse_args(argv)

    task, layout, policy, solver = build(args.pop, args.hidden)
    began = time.perf_counter()
    result = evojax_rl.evolve(task, policy, solver, generations=args.generations, seed=args.seed,
                              eval_episodes=args.eval_episodes)
    seconds = time.perf_counter() - began
    history = {key: np.asarray(value).tolist() for key, value in result.history.items()
               if key in ("max_return", "mean_return")}
    for generation, (best, mean) in enumerate(zip(history["max_return"], history["mean_return"])):
        print(f"generation {generation:3d}  max return {best:6.1f}  mean return {mean:6.1f}")
    evaluation = result.evaluations[-1]
    summary = {
        "task": "cartpole", "pop": args.pop, "generations": args.generations, "seed": args.seed,
        "substrate": list(layout.sizes), "settings": {k: list(v) if isinstance(v, tuple) else v
                                                      for k, v in SETTINGS.items()},
        "champion_mean": float(evaluation["mean"]), "champion_std": float(evaluation["std"]),
        "eval_episodes": args.eval_episodes, "seconds": round(seconds, 1), "history": history,
    }
    print(f"champion: {summary['champion_mean']:.1f} ± {summary['champion_std']:.1f} over {args.eval_episodes} "
          f"fresh episodes ({seconds:.0f} s, compilation included)")
    if args.out:
        os.makedirs(args.out, exist_ok=True)
        with open(os.path.join(args.out, "result.json"), "w") as handle:
            json.dump(summary, handle, indent=1)
        from evojax_rl import neat_draw

        neat_draw.draw(result.center, os.path.join(args.out, "champion_cppn.png"), num_outputs=2,
                       title=f"HyperNEAT cartpole champion CPPN ({summary['champion_mean']:.0f})",
                       input_names=["x1", "y1", "x2", "y2"], output_names=["weight", "bias"])
    return summary


if __name__ == "__main__":
    main()
