"""The seed study of fitness shaping for NEAT: which fitness a NEAT run should maximise, on three control tasks.

NEAT x fitness {``return`` (the vanilla return J), ``standardized`` (the return with the batch's reward mean
and standard deviation removed per step, advantage standardisation), ``reward_to_go`` (sum_t (t + 1) r_t / T,
each reward weighted by the steps it is reached in), ``discounted`` (sum_t gamma^t r_t, gamma 0.99)} x
episodes per candidate N in {1, 10}, on ``cartpole`` (500 steps), ``pendulum`` (200 steps) and, with
``--tasks ...,lunarlander``, Gymnasium's ``LunarLander-v3`` on the host (needs the ``box2d`` extra), 5 seeds
vmapped in one program per cell. Every cell's curve is the generation's best candidate's *vanilla* return
(the mean of its N episodes), whatever fitness the solver saw, so the cells compare on one scale.

    python experiments/neat_fitness_shaping.py --out experiments/runs/neat_shaping
    python experiments/neat_fitness_shaping.py --tasks cartpole --generations 20 --out /tmp/shaping   # quick

Each finished cell is written to ``OUT/cells/<task>_N<N>_<fitness>.json`` as soon as it ends and skipped when
the command runs again, so an interrupted study continues where it stopped. At the end: ``OUT/curves.png``
(one panel per task and N, mean over seeds with the min-max band), ``OUT/table.md`` and ``OUT/study.json``.

NEAT settings: ``experiments/configs/cartpole_neat.ini`` (neat-python's XOR example with low structural churn,
pop 150 here), the task's input and output counts, 24 node rows and 64 connection rows; pendulum's output
nodes use ``tanh`` and the identity head (a sigmoid node cannot give a negative torque), cartpole and
lunarlander take the argmax of their sigmoid outputs. Observation normalisation on (the library's default).
"""

from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
CONFIG = os.path.join(HERE, "configs", "cartpole_neat.ini")
FITNESS = ("return", "standardized", "reward_to_go", "discounted")
TASKS = ("cartpole", "pendulum", "lunarlander")
# What "solved" means on each task (the vanilla return of the generation's best candidate), and the
# generations each task runs by default.
TARGETS = {"cartpole": 475.0, "pendulum": -200.0, "lunarlander": 200.0}
GENERATIONS = {"cartpole": 30, "pendulum": 100, "lunarlander": 100}
MAX_NODES, MAX_CONNS = 24, 64


def build(task_name: str, pop_size: int):
    from evojax_rl import policies, solvers, tasks
    from evojax_rl.solvers.neat_config import from_neat_python_config

    config = from_neat_python_config(CONFIG)
    settings = dict(config.settings)
    if task_name == "lunarlander":
        task = tasks.gymnasium("LunarLander-v3")
    else:
        task = tasks.make(task_name)
    if task_name == "pendulum":
        head, units = "identity", task.action_size
        settings.update(activation_default="tanh", activation_options=("tanh",))
    else:
        head, units = "argmax", task.action_size
    policy = policies.neat_network(task.obs_size, units, MAX_NODES, MAX_CONNS, head=head,
                                   activations=settings["activation_options"])
    solver = solvers.neat(pop_size, task.obs_size, units, max_nodes=MAX_NODES, max_conns=MAX_CONNS, **settings)
    return task, policy, solver


def run_cell(task_name: str, episodes: int, fitness: str, *, seeds: int, generations: int, pop_size: int) -> dict:
    from evojax_rl import evolve

    task, policy, solver = build(task_name, pop_size)
    began = time.perf_counter()
    result = evolve(task, policy, solver, generations=generations, seeds=list(range(seeds)),
                           episodes_per_candidate=episodes, fitness=fitness, eval_episodes=16)
    curves = np.asarray(result.history["max_return"], np.float64).reshape(seeds, generations)
    final = result.evaluations[-1]
    target = TARGETS[task_name]
    reached = curves >= target
    first = np.where(reached.any(axis=1), reached.argmax(axis=1) + 1, -1)
    return {"task": task_name, "episodes": episodes, "fitness": fitness, "seeds": seeds, "generations": generations,
            "pop_size": pop_size, "curves": curves.tolist(),
            "champion_mean": np.asarray(final["mean"]).reshape(-1).tolist(),
            "first_generation_at_target": first.tolist(), "target": target,
            "wall_s": round(time.perf_counter() - began, 1)}


def summary_row(cell: dict) -> str:
    curves = np.asarray(cell["curves"])
    last = curves[:, -1]
    champion = np.asarray(cell["champion_mean"])
    first = [g for g in cell["first_generation_at_target"] if g > 0]
    median = f"{np.median(first):.0f}" if first else "-"
    return (f"| {cell['task']} | {cell['episodes']} | {cell['fitness']} | {last.mean():.1f} ± {last.std():.1f} | "
            f"{champion.mean():.1f} ± {champion.std():.1f} | {len(first)} / {cell['seeds']} | {median} | "
            f"{cell['wall_s']:.0f} |")


def table(cells: list[dict]) -> str:
    lines = ["| task | N | fitness | best candidate's return, last generation (mean ± std over seeds) | "
             "champion on 16 fresh episodes | seeds at target | median generation at target | wall s |",
             "| --- | ---: | --- | ---: | ---: | ---: | ---: | ---: |"]
    lines += [summary_row(cell) for cell in cells]
    return "\n".join(lines)


def plot(cells: list[dict], path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    panels = sorted({(c["task"], c["episodes"]) for c in cells}, key=lambda p: (TASKS.index(p[0]), p[1]))
    fig, axes = plt.subplots(1, len(panels), figsize=(4.2 * len(panels), 3.4), squeeze=False)
    for axis, (task_name, episodes) in zip(axes[0], panels):
        for cell in cells:
            if (cell["task"], cell["episodes"]) != (task_name, episodes):
                continue
            curves = np.asarray(cell["curves"])
            x = np.arange(1, curves.shape[1] + 1)
            line, = axis.plot(x, curves.mean(axis=0), label=cell["fitness"])
            axis.fill_between(x, curves.min(axis=0), curves.max(axis=0), color=line.get_color(), alpha=0.15)
        axis.axhline(TARGETS[task_name], color="grey", linewidth=0.8, linestyle="--")
        axis.set_title(f"{task_name}, N = {episodes}")
        axis.set_xlabel("generation")
    axes[0][0].set_ylabel("best candidate's return")
    axes[0][-1].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _list(text: str, allowed: tuple, flag: str, parser) -> list[str]:
    values = [v.strip() for v in text.split(",") if v.strip()]
    bad = [v for v in values if v not in allowed]
    if bad or not values:
        parser.error(f"{flag}: unknown {bad or text!r}: choose from {', '.join(allowed)}")
    return values


def main(argv: list[str] | None = None) -> list[dict]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", required=True, help="output folder (cells, curves.png, table.md, study.json)")
    parser.add_argument("--tasks", default="cartpole,pendulum", help="comma list of cartpole, pendulum, "
                        "lunarlander (default cartpole,pendulum)")
    parser.add_argument("--fitness", default=",".join(FITNESS),
                        help=f"comma list of {', '.join(FITNESS)} (default all)")
    parser.add_argument("--episodes", default="1,10", help="comma list of episodes per candidate (default 1,10)")
    parser.add_argument("--seeds", type=int, default=5, help="seeds per cell (default 5)")
    parser.add_argument("--generations", type=int, default=None,
                        help="generations per cell (default: cartpole 30, pendulum 100, lunarlander 100)")
    parser.add_argument("--pop-size", type=int, default=150, help="NEAT population (default 150)")
    args = parser.parse_args(argv)
    task_names = _list(args.tasks, TASKS, "--tasks", parser)
    fitnesses = _list(args.fitness, FITNESS, "--fitness", parser)
    try:
        episode_counts = [int(v) for v in args.episodes.split(",") if v.strip()]
    except ValueError:
        parser.error(f"--episodes must be a comma list of ints >= 1, got {args.episodes!r}")
    if not episode_counts or min(episode_counts) < 1:
        parser.error(f"--episodes must be a comma list of ints >= 1, got {args.episodes!r}")
    for flag, value, low in (("--seeds", args.seeds, 1), ("--pop-size", args.pop_size, 2),
                             ("--generations", args.generations or 1, 1)):
        if value < low:
            parser.error(f"{flag} must be >= {low}, got {value}")
    os.makedirs(os.path.join(args.out, "cells"), exist_ok=True)
    cells = []
    for task_name in task_names:
        for episodes in episode_counts:
            for fitness in fitnesses:
                generations = args.generations or GENERATIONS[task_name]
                path = os.path.join(args.out, "cells", f"{task_name}_N{episodes}_{fitness}.json")
                if os.path.exists(path):
                    with open(path) as handle:
                        cell = json.load(handle)
                    wanted = (args.seeds, generations, args.pop_size)
                    if (cell["seeds"], cell["generations"], cell["pop_size"]) == wanted:
                        cells.append(cell)
                        print(f"kept {path}", flush=True)
                        continue
                cell = run_cell(task_name, episodes, fitness, seeds=args.seeds, generations=generations,
                                pop_size=args.pop_size)
                with open(path + ".tmp", "w") as handle:
                    json.dump(cell, handle)
                os.replace(path + ".tmp", path)
                cells.append(cell)
                print(summary_row(cell), flush=True)
    text = table(cells)
    print(text)
    with open(os.path.join(args.out, "table.md"), "w") as handle:
        handle.write(text + "\n")
    with open(os.path.join(args.out, "study.json"), "w") as handle:
        json.dump(cells, handle)
    try:
        plot(cells, os.path.join(args.out, "curves.png"))
    except ImportError:
        print("curves.png not drawn: matplotlib is not installed (pip install '.[report]')")
    return cells


if __name__ == "__main__":
    main()
