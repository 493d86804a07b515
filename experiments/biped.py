"""The biped study (issue #25): a simple GA, NEAT, CMA-ES, OpenAI-ES and PEPG on Gymnasium's BipedalWalker-v3.

Re-makes the source's table, final / best score on BipedalWalker: GA 163 / 245, NEAT 232, CMA-ES 259 / 244,
TD3 270. Each (solver, seed) cell trains one run on the host Gymnasium task (:func:`evojax_rl.tasks.gymnasium`,
``workers`` processes), then scores two parameter sets on the same ``--eval-episodes`` fresh episodes (100 by
default): the *final* policy (``solver.center``: the GA's elite, NEAT's best genome of the last generation, the
ES's mean) and the *best* one (``solver.best``: the best candidate evaluated during training, on its training
episodes). The same script runs ``--env BipedalWalkerHardcore-v3`` and ``--env LunarLander-v3`` (solved at 200).

``--solve-every N`` also scores the centre on ``--solve-episodes`` fresh episodes (100 by default) every N
generations and records the first generation whose mean reaches the environment's "solved" threshold (300 over
100 trials for the bipeds: issue #32's "generations to solve"); the table then gives, per row, how many seeds
solved and their median generation. The run still goes on to ``--generations``.

    python experiments/biped.py --out runs/biped                                       # 5 seeds, the full budget
    python experiments/biped.py --seeds 2 --generations 30 --pop-size 32 --out runs/biped_cpu
    python experiments/biped.py --env LunarLander-v3 --solvers cma_es,openai_es --out runs/lunar
    python experiments/biped.py --solvers cma_es --bodies fixed,legs --solve-every 25 --out runs/biped_design  # #32

Rows (``--solvers``), each in the source's configuration where it names one:

- ``simple_ga``: roulette-wheel (fitness-proportionate) selection, uniform crossover, 4 elites kept, Gaussian
  mutation sigma 0.1 decaying 0.999 per generation to 0.01 (Such et al. 2017's GA with the source's selection
  and crossover; :func:`evojax_rl.solvers.simple_ga`);
- ``neat``: ``experiments/configs/biped_neat.ini`` (a neat-python INI: tanh nodes, full direct connections),
  :func:`evojax_rl.policies.neat_network`, ``--pop-size`` genomes;
- ``cma_es``, ``openai_es``, ``pepg``: the library's solvers with initial sigma 0.1 (estool's setting) on the
  same MLP policy (``--hidden``, tanh, tanh head; the source's 40-40 network by default).

Bodies (``--bodies``, issue #32's comparison, Ha 2018's "Reinforcement Learning for Improving Agent Design"):
``fixed`` (the stock walker) and ``legs`` (the length and width of each leg segment in the genome, 25-175 % of
the stock sizes: :mod:`evojax_rl.tasks.biped_body`), for every row but NEAT (its genomes have no room for a
body); a ``legs`` cell records the learnt body, and the table lists it under the scores.

TD3, the source's RL column, runs from a maintained library in a separate virtual environment
(``experiments/biped_td3.py``, stable-baselines3 or sbx): it writes ``cells/td3_seed<N>.json`` in the same
folder, which this script then puts in the table; without it the row is marked with the command to run.

Each finished cell is written to ``OUT/cells/<solver>_seed<N>.json`` as soon as it ends and kept when the command
runs again with the same budget (a cell of another budget is run again), so an interrupted study continues where
it stopped. At the end: ``OUT/table.md`` (beside the source's numbers), ``OUT/study.json`` and, when
matplotlib is installed, ``OUT/curves.png`` (the best candidate's return of each generation against env steps
and against wall time, one line per cell).
"""

from __future__ import annotations

import argparse
import glob
import json
import os
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
NEAT_CONFIG = os.path.join(HERE, "configs", "biped_neat.ini")
SOLVERS = ("simple_ga", "neat", "cma_es", "openai_es", "pepg")
BODIES = ("fixed", "legs")
ENVS = ("BipedalWalker-v3", "BipedalWalkerHardcore-v3", "LunarLander-v3")
CONTINUOUS = ("BipedalWalker-v3", "BipedalWalkerHardcore-v3")    # the envs a TD3 row can run on
# The source's table (BipedalWalker-v3): final / best score, None where it gives one number.
SOURCE = {"simple_ga": (163.0, 245.0), "neat": (232.0, None), "cma_es": (259.0, 244.0), "td3": (270.0, None)}
# "Solved" thresholds of the environments (Gymnasium's documentation), for the plots.
TARGETS = {"BipedalWalker-v3": 300.0, "BipedalWalkerHardcore-v3": 300.0, "LunarLander-v3": 200.0}
GA_ELITES = 4          # the source keeps 4 elites
SIGMA = 0.1            # every row's initial mutation / search scale (estool's sigma_init)
MAX_HIDDEN_NODES, MAX_CONNS = 24, 192   # NEAT's padded genome: hidden-node rows beyond the I/O, connection rows


def build(args, solver_name: str, body: str = "fixed"):
    """The task, policy and solver of one row (validated arguments)."""
    from evojax_rl import policies, solvers, tasks
    from evojax_rl.solvers.neat_config import from_neat_python_config

    task = tasks.gymnasium(args.env, workers=args.workers, body=None if body == "fixed" else body)
    head = "argmax" if task.discrete else "continuous"
    if solver_name == "neat":
        config = from_neat_python_config(NEAT_CONFIG)._replace(
            pop_size=args.pop_size, num_inputs=task.obs_size, num_outputs=task.action_size)
        max_nodes = task.obs_size + task.action_size + MAX_HIDDEN_NODES
        policy = policies.neat_network(**config.policy_kwargs(), max_nodes=max_nodes, max_conns=MAX_CONNS,
                                       head=head)
        return task, policy, config.solver(max_nodes=max_nodes, max_conns=MAX_CONNS)
    policy = policies.mlp(tuple(args.hidden), activation="tanh", head=head)
    if solver_name == "simple_ga":
        solver = solvers.simple_ga(args.pop_size, sigma=SIGMA, elite_ratio=min(GA_ELITES, args.pop_size - 1)
                                   / args.pop_size, selection="roulette", crossover="uniform")
    elif solver_name == "cma_es":
        solver = solvers.cma_es(args.pop_size, sigma=SIGMA)
    elif solver_name == "openai_es":
        solver = solvers.openai_es(args.pop_size, sigma=SIGMA)
    else:
        solver = solvers.pepg(args.pop_size, sigma=SIGMA)
    return task, policy, solver


def budget(args) -> dict:
    """What makes two cells comparable: a kept cell must have been run with exactly this."""
    settings = {"env": args.env, "generations": args.generations, "pop_size": args.pop_size,
                "episode_length": args.episode_length, "episodes_per_candidate": args.episodes_per_candidate,
                "eval_episodes": args.eval_episodes, "hidden": list(args.hidden)}
    if args.solve_every:    # absent when off, so that the cells of earlier studies stay comparable
        settings.update(solve_every=args.solve_every, solve_episodes=args.solve_episodes)
    return settings


def generations_to_solve(evaluations: list[dict], threshold: float) -> int | None:
    """The first evaluated generation whose mean return reaches ``threshold``; None if none did."""
    for evaluation in evaluations:
        if float(np.asarray(evaluation["mean"])) >= threshold:
            return int(evaluation["generation"])
    return None


def row_name(cell: dict) -> str:
    """A table row: the solver, with the body variant where it is not the stock one."""
    body = cell.get("body", "fixed")
    return cell["solver"] if body == "fixed" else f"{cell['solver']} + {body}"


def run_cell(args, solver_name: str, seed: int, body: str = "fixed") -> dict:
    """Trains one (solver, body, seed) run and scores its final and best policies on the same fresh episodes."""
    import jax

    # Names from the modules themselves: the packages export functions of the same names.
    from evojax_rl.evolve import compiled, evolve, make_evaluation
    from evojax_rl.tasks.gymnasium import close

    task, policy, solver = build(args, solver_name, body)
    curve = {"max_return": [], "mean_return": [], "env_steps": [], "wall_s": []}
    began = time.perf_counter()

    def record(metrics):
        # Called on the host after every generation (the host task's loop), so the clock is per generation.
        curve["max_return"].append(float(metrics.max_return))
        curve["mean_return"].append(float(metrics.mean_return))
        curve["env_steps"].append(int(metrics.env_steps) + (curve["env_steps"][-1] if curve["env_steps"] else 0))
        curve["wall_s"].append(round(time.perf_counter() - began, 3))

    fields = {"episodes_per_candidate": args.episodes_per_candidate}
    if args.episode_length is not None:
        fields["episode_length"] = args.episode_length
    try:
        # Without --solve-every, one evaluation episode inside evolve (it always scores the centre once at the
        # end); the study's evaluation below scores the final and the best policy on the same episodes instead.
        centre_checks = ({"eval_every": args.solve_every, "eval_episodes": args.solve_episodes} if args.solve_every
                  else {"eval_episodes": 1})
        result = evolve(task, policy, solver, generations=args.generations, seed=seed, on_generation=record,
                        **centre_checks, **fields)
        train_s = time.perf_counter() - began
        evaluate = compiled(make_evaluation(
            task, policy, episodes=args.eval_episodes, **{k: v for k, v in fields.items()
                                                          if k == "episode_length"}), task)
        key = jax.random.fold_in(jax.random.PRNGKey(seed), 1_000_003)   # apart from every training key
        scores = {name: np.asarray(evaluate(params, result.obs_stats, key), np.float64)
                  for name, params in (("final", result.center), ("best", result.best_params))}
        learnt = None if task.genome is None else task.genome.describe(np.asarray(result.center["body"]))
    finally:
        close(task)
    solved = {}
    if args.solve_every:
        solved = {"solve_checks": [{"generation": int(e["generation"]), "mean": float(np.asarray(e["mean"]))}
                                   for e in result.evaluations],
                  "generations_to_solve": generations_to_solve(result.evaluations, TARGETS[args.env])}
    return {"solver": solver_name, "body": body, "learnt_body": learnt, "seed": seed, "budget": budget(args),
            "curve": curve, **solved,
            "final": {"mean": scores["final"].mean(), "std": scores["final"].std()},
            "best": {"mean": scores["best"].mean(), "std": scores["best"].std(),
                     "training_fitness": float(np.asarray(result.best_fitness))},
            "env_steps": int(result.env_steps), "train_s": round(train_s, 1),
            "wall_s": round(time.perf_counter() - began, 1)}


def _mean_std(values) -> str:
    values = np.asarray(values, np.float64)
    return f"{values.mean():.1f} ± {values.std():.1f}"


def _source(env: str, name: str) -> str:
    if env != "BipedalWalker-v3" or name not in SOURCE:
        return "-"
    final, best = SOURCE[name]
    return f"{final:.0f}" if best is None else f"{final:.0f} / {best:.0f}"


def _solved(cells: list[dict]) -> str:
    """``"2 of 3, median 1375"``: how many of a row's seeds reached the threshold at a check, and when."""
    if not all("generations_to_solve" in cell for cell in cells):
        return "-"
    reached = [cell["generations_to_solve"] for cell in cells if cell["generations_to_solve"] is not None]
    median = f", median {np.median(reached):.0f}" if reached else ""
    return f"{len(reached)} of {len(cells)}{median}"


def table(env: str, cells: list[dict], solver_names: list[str], td3_command: str | None,
          bodies: tuple[str, ...] = ("fixed",)) -> str:
    """The markdown table: one row per solver (and body variant), mean ± std over its seeds, the source's numbers
    beside (``td3_command`` None: a discrete env, where the TD3 row says why it has no run), then each learnt
    body's scale factors."""
    lines = [f"| {env} | seeds | final: centre, {{E}} fresh episodes | best: best candidate, same episodes | "
             "source final / best | env steps per run | wall s per run |",
             "| --- | ---: | ---: | ---: | ---: | ---: | ---: |"]
    episodes = "-"
    solving = any("generations_to_solve" in cell for cell in cells)
    if solving:
        lines[0] += f" generations to solve ({TARGETS[env]:.0f} over the checks' episodes): seeds solved, median |"
        lines[1] += " ---: |"
    rows = [name if body == "fixed" else f"{name} + {body}" for name in solver_names for body in bodies
            if not (name == "neat" and body != "fixed")]
    for name in [*rows, "td3"]:
        mine = [cell for cell in cells if row_name(cell) == name]
        if not mine:
            why = (("not measured: run `" + td3_command + "`" if td3_command else
                    f"not a row: TD3 takes continuous actions and {env}'s are discrete") if name == "td3"
                   else "not run")
            lines.append(f"| {name} | 0 | {why} | | {_source(env, name)} | | |" + (" |" if solving else ""))
            continue
        episodes = str(mine[0]["budget"]["eval_episodes"])
        best = (_mean_std([cell["best"]["mean"] for cell in mine]) if all("best" in cell for cell in mine)
                else "-")
        lines.append(f"| {name} | {len(mine)} | {_mean_std([cell['final']['mean'] for cell in mine])} | {best} | "
                     f"{_source(env, name)} | "
                     f"{np.mean([cell['env_steps'] for cell in mine]):,.0f} | "
                     f"{np.mean([cell['wall_s'] for cell in mine]):.0f} |" + (f" {_solved(mine)} |" if solving else ""))
    lines[0] = lines[0].replace("{E}", episodes)
    learnt = [cell for cell in cells if cell.get("learnt_body")]
    if learnt:
        fields = list(learnt[0]["learnt_body"])
        lines += ["", "| learnt body (scale of the stock size) | seed | " + " | ".join(fields) + " |",
                  "| --- | ---: | " + " | ".join("---:" for _ in fields) + " |"]
        lines += [f"| {row_name(cell)} | {cell['seed']} | "
                  + " | ".join(f"{cell['learnt_body'][field]:.2f}" for field in fields) + " |" for cell in learnt]
    return "\n".join(lines)


def plot(env: str, cells: list[dict], path: str) -> None:
    """Best candidate's return per generation (TD3: its training episodes) against env steps and wall time."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = sorted({row_name(cell) for cell in cells}, key=lambda n: ([*SOLVERS, "td3"].index(n.split(" + ")[0]), n))
    colours = {name: f"C{index}" for index, name in enumerate(names)}
    figure, axes = plt.subplots(1, 2, figsize=(11, 4), sharey=True)
    for cell in cells:
        curve = cell["curve"]
        values = curve["max_return"] if "max_return" in curve else curve["return"]
        for axis, x in zip(axes, (curve["env_steps"], curve["wall_s"])):
            axis.plot(x, values, color=colours[row_name(cell)], linewidth=1,
                      label=row_name(cell) if cell["seed"] == min(c["seed"] for c in cells
                                                                   if row_name(c) == row_name(cell)) else None)
    for axis, label in zip(axes, ("env steps", "wall time, s")):
        axis.axhline(TARGETS[env], color="grey", linewidth=0.8, linestyle="--")
        axis.set_xlabel(label)
        axis.grid(alpha=0.3)
    axes[0].set_ylabel("best candidate's return (TD3: episode return)")
    axes[0].set_title(f"{env}, one line per seed")
    axes[1].legend(fontsize=8)
    figure.tight_layout()
    figure.savefig(path, dpi=110)
    plt.close(figure)


def _choices(text: str, allowed: tuple, flag: str, parser) -> list[str]:
    values = [value.strip() for value in text.split(",") if value.strip()]
    bad = [value for value in values if value not in allowed]
    if bad or not values:
        parser.error(f"{flag}: unknown {', '.join(bad) or repr(text)}: choose from {', '.join(allowed)}")
    return values


def parse(argv: list[str] | None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", required=True, help="output folder (cells/, table.md, study.json, curves.png)")
    parser.add_argument("--env", default="BipedalWalker-v3", help=f"one of {', '.join(ENVS)} (default "
                        "BipedalWalker-v3)")
    parser.add_argument("--solvers", default=",".join(SOLVERS), help=f"comma list of {', '.join(SOLVERS)} "
                        "(default all)")
    parser.add_argument("--bodies", default="fixed", help=f"comma list of {', '.join(BODIES)}: the stock walker "
                        "and/or its legs in the genome (default fixed; NEAT runs fixed only)")
    parser.add_argument("--seeds", type=int, default=5, help="seeds per solver, 0..N-1 (default 5)")
    parser.add_argument("--generations", type=int, default=500, help="generations per run (default 500)")
    parser.add_argument("--pop-size", type=int, default=64, help="candidates per generation (default 64)")
    parser.add_argument("--episode-length", type=int, default=None,
                        help="steps per episode, training and evaluation (default: the id's time limit, 1600 for "
                        "BipedalWalker, 2000 for Hardcore, 1000 for LunarLander)")
    parser.add_argument("--episodes-per-candidate", type=int, default=1,
                        help="training episodes averaged per candidate (default 1; the talk's Hardcore agent: 16)")
    parser.add_argument("--eval-episodes", type=int, default=100, help="fresh episodes of the final and best "
                        "policy (default 100)")
    parser.add_argument("--hidden", type=int, nargs="+", default=[40, 40], help="MLP hidden sizes (default 40 40)")
    parser.add_argument("--solve-every", type=int, default=0, help="every this many generations score the centre "
                        "on --solve-episodes fresh episodes and record the first generation that reaches the env's "
                        "solved threshold (300 for the bipeds, 200 for LunarLander); 0: off (default)")
    parser.add_argument("--solve-episodes", type=int, default=100, help="episodes of each --solve-every check "
                        "(default 100, the solved criterion's trials)")
    parser.add_argument("--workers", type=int, default=None, help="Gymnasium worker processes (default: the "
                        "usable cores)")
    args = parser.parse_args(argv)
    if args.env not in ENVS:
        parser.error(f"--env: unknown {args.env!r}: choose from {', '.join(ENVS)}")
    args.solvers = _choices(args.solvers, SOLVERS, "--solvers", parser)
    args.bodies = tuple(_choices(args.bodies, BODIES, "--bodies", parser))
    if "legs" in args.bodies and args.env not in CONTINUOUS:
        parser.error(f"--bodies legs: learnable legs are BipedalWalker's ({', '.join(CONTINUOUS)}), not {args.env}'s")
    if args.bodies == ("legs",) and args.solvers == ["neat"]:
        parser.error("--bodies legs: NEAT's genomes have no room for a body; choose another solver or add fixed")
    for flag, value, low in (("--seeds", args.seeds, 1), ("--generations", args.generations, 1),
                             ("--pop-size", args.pop_size, 4),
                             ("--episode-length", 1 if args.episode_length is None else args.episode_length, 1),
                             ("--episodes-per-candidate", args.episodes_per_candidate, 1),
                             ("--eval-episodes", args.eval_episodes, 1), ("--solve-every", args.solve_every, 0),
                             ("--solve-episodes", args.solve_episodes, 1),
                             ("--workers", 1 if args.workers is None else args.workers, 1)):
        if value < low:
            parser.error(f"{flag} must be an int >= {low}, got {value}")
    if min(args.hidden) < 1:
        parser.error(f"--hidden sizes must be ints >= 1, got {args.hidden}")
    if "openai_es" in args.solvers and args.pop_size % 2:
        parser.error(f"--pop-size must be even for openai_es (antithetic pairs), got {args.pop_size}")
    return args


def _load(path: str) -> dict | None:
    try:
        with open(path) as handle:
            return json.load(handle)
    except (OSError, ValueError):
        return None


def main(argv: list[str] | None = None) -> list[dict]:
    args = parse(argv)
    cells_dir = os.path.join(args.out, "cells")
    os.makedirs(cells_dir, exist_ok=True)
    cells = []
    runs = [(name, body) for name in args.solvers for body in args.bodies if not (name == "neat" and body != "fixed")]
    for solver_name, body in runs:
        for seed in range(args.seeds):
            variant = "" if body == "fixed" else f"_{body}"
            path = os.path.join(cells_dir, f"{solver_name}{variant}_seed{seed}.json")
            kept = _load(path)
            if kept is not None and kept.get("budget") == budget(args):
                cells.append(kept)
                print(f"kept {path}", flush=True)
                continue
            cell = run_cell(args, solver_name, seed, body)
            with open(path + ".tmp", "w") as handle:
                json.dump(cell, handle)
            os.replace(path + ".tmp", path)     # a cell on disk is always a finished one
            cells.append(cell)
            print(f"{row_name(cell)} seed {seed}: final {cell['final']['mean']:.1f}, best {cell['best']['mean']:.1f}, "
                  f"{cell['env_steps']:,} env steps, {cell['wall_s']:.0f} s", flush=True)
    # TD3 cells come from experiments/biped_td3.py (another virtual environment), on this env only.
    for path in sorted(glob.glob(os.path.join(cells_dir, "td3_seed*.json"))):
        cell = _load(path)
        if cell is not None and cell.get("budget", {}).get("env") == args.env:
            cells.append(cell)
    steps = int(np.mean([cell["env_steps"] for cell in cells if cell["solver"] != "td3"]))
    td3_command = (f"python experiments/biped_td3.py --env {args.env} --steps {steps} --seeds {args.seeds} "
                   f"--eval-episodes {args.eval_episodes} --out {args.out}" if args.env in CONTINUOUS else None)
    text = table(args.env, cells, args.solvers, td3_command, args.bodies)
    print(text)
    with open(os.path.join(args.out, "table.md"), "w") as handle:
        handle.write(text + "\n")
    with open(os.path.join(args.out, "study.json"), "w") as handle:
        json.dump({"command": " ".join(sys.argv), "budget": budget(args), "cells": cells}, handle)
    try:
        plot(args.env, cells, os.path.join(args.out, "curves.png"))
    except ImportError:
        print("curves.png not drawn: matplotlib is not installed (pip install '.[report]')")
    return cells


if __name__ == "__main__":   # the Gymnasium workers import this script again (multiprocessing's forkserver)
    main()
