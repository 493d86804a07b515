"""Command line: ``evojax-rl`` (or ``python -m evojax_rl``).

- ``evojax-rl`` / ``evojax-rl train``: evolve a policy on a task (default: brax inverted_pendulum on MJX with
  CMA-ES, a couple of minutes on a 2-core CPU) and print progress and the deployed policy's evaluation;
- ``evojax-rl functions``: optimise benchmark functions with every solver and print a results table.
"""

from __future__ import annotations

import argparse
import difflib
import os
import sys
import time

import jax
import numpy as np

from evojax_rl import functions, solvers
from evojax_rl.optimize import optimize

DEFAULT_FUNCTIONS = ("sphere", "rosenbrock", "rastrigin")


def solver_for_function(name: str, objective: functions.Objective) -> solvers.Solver:
    """Each solver with hyperparameters scaled to the function's search box (width ``w``).

    Distribution-based solvers start with a step size of a quarter of the box; gradient-style ES use a
    tenth with a decaying schedule; the population is 64 where the solver has no default of its own.
    """
    low, high = objective.bounds
    width = high - low
    n = objective.dimension
    settings = {
        "openai_es": dict(pop_size=64, sigma=0.1 * width, sigma_decay=0.99, sigma_limit=1e-4 * width,
                          learning_rate=0.02 * width),
        "pepg": dict(pop_size=64, sigma=0.1 * width, sigma_limit=1e-4 * width, learning_rate=0.02 * width),
        "cma_es": dict(dimension=n, sigma=0.25 * width),
        "sep_cma_es": dict(dimension=n, sigma=0.25 * width),
        "simple_ga": dict(pop_size=64, sigma=0.1 * width, sigma_decay=0.99, sigma_limit=1e-4 * width),
        "ars": dict(pop_size=64, sigma=0.02 * width, learning_rate=0.02 * width, top_directions=8),
        "one_plus_one_es": dict(sigma=0.25 * width),
        "snes": dict(dimension=n, sigma=0.25 * width),
    }
    return solvers.get(name)(**settings[name])


def _names(text: str, allowed: tuple[str, ...], what: str) -> list[str]:
    names = [item.strip() for item in text.split(",") if item.strip()]
    for item in names:
        if item not in allowed:
            close = difflib.get_close_matches(item, allowed, n=1)
            hint = f"; did you mean {close[0]!r}?" if close else ""
            raise SystemExit(f"evojax-rl: error: unknown {what} {item!r}: choose from {', '.join(allowed)}{hint}")
    if not names:
        raise SystemExit(f"evojax-rl: error: no {what} given: choose from {', '.join(allowed)}")
    return names


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="evojax-rl",
        description="Neuroevolution on JAX physics. Without a subcommand, runs `train` with its defaults.",
    )
    commands = parser.add_subparsers(dest="command")
    train = commands.add_parser("train", help="evolve a policy on a task (default: brax inverted_pendulum)",
                                description="Evolve a policy on a task; every generation is one compiled "
                                            "ask -> rollouts -> tell step.")
    train.add_argument("--task", default="inverted_pendulum",
                       help="task name: classic control, a brax environment or function:<name> "
                            "(default: inverted_pendulum); `evojax-rl train --task list` lists them")
    train.add_argument("--backend", default="mjx", help="brax backend: mjx, spring, positional, generalized "
                                                        "(default: mjx; ignored by non-brax tasks)")
    train.add_argument("--episode-length", type=int, default=None, help="steps per episode (default: the task's)")
    train.add_argument("--solver", default="cma_es", help=f"one of {', '.join(solvers.NAMES)} (default: cma_es)")
    train.add_argument("--pop-size", type=int, default=32, help="population size (default: 32)")
    train.add_argument("--sigma", type=float, default=0.5, help="initial noise scale (default: 0.5)")
    train.add_argument("--hidden", default="16", help="comma-separated hidden sizes of the MLP (default: 16)")
    train.add_argument("--generations", type=int, default=20, help="generations (default: 20)")
    train.add_argument("--episodes-per-candidate", type=int, default=1, help="episodes averaged per candidate")
    train.add_argument("--eval-every", type=int, default=5, help="evaluate the deployed centre every N generations")
    train.add_argument("--eval-episodes", type=int, default=20, help="fresh episodes per evaluation (default: 20)")
    train.add_argument("--no-normalize-obs", action="store_true", help="turn observation normalisation off")
    train.add_argument("--seed", type=int, default=0, help="PRNG seed (default: 0)")
    train.add_argument("--out", default=None, metavar="RUN_DIR",
                       help="write config.json, metrics.jsonl and a checkpoint after every --eval-every "
                            "generations here; SIGINT/SIGTERM stop after the next checkpoint")
    train.add_argument("--resume", default=None, metavar="RUN_DIR",
                       help="continue the run in RUN_DIR from its checkpoint (its config.json is used); "
                            "the metrics equal those of an uninterrupted run")
    functions_parser = commands.add_parser(
        "functions", help="optimise benchmark functions with every solver and print a table",
        description="Optimise benchmark functions with every evojax_rl solver and print a results table. "
                    "Each (solver, function) run is one jit-compiled lax.scan over generations.")
    _add_function_arguments(functions_parser)
    return parser


def _add_function_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--solvers", default=",".join(solvers.NAMES),
                        help=f"comma-separated solver names (default: all): {', '.join(solvers.NAMES)}")
    parser.add_argument("--functions", default=",".join(DEFAULT_FUNCTIONS),
                        help=f"comma-separated functions (default: {','.join(DEFAULT_FUNCTIONS)}); "
                             f"available: {', '.join(functions.NAMES)}")
    parser.add_argument("--dimension", type=int, default=10, help="search-space dimension (default: 10)")
    parser.add_argument("--generations", type=int, default=500, help="generations per run (default: 500)")
    parser.add_argument("--shift", type=float, default=None,
                        help="place every function's optimum at this value in each coordinate (default: none)")
    parser.add_argument("--rotate", action="store_true", help="rotate each function by a random orthogonal matrix")
    parser.add_argument("--seed", type=int, default=0, help="PRNG seed (default: 0)")


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    if not argv or argv[0] not in ("train", "functions", "-h", "--help"):
        argv = ["train", *argv]
    args = build_parser().parse_args(argv)
    if args.command == "functions":
        return run_functions(args)
    return run_train(args)


def _fail(message: str):
    raise SystemExit(f"evojax-rl: error: {message}")


def run_train(args) -> int:
    """Resolves the flags into a config (every check before anything compiles) and runs it."""
    from evojax_rl import runner, tasks

    if args.task == "list":
        print("\n".join(tasks.names()))
        return 0
    if args.resume is None:
        try:
            hidden = [int(h) for h in args.hidden.split(",") if h.strip()]
        except ValueError:
            _fail(f"--hidden must be comma-separated positive ints, got {args.hidden!r}")
        config = {"task": args.task, "backend": args.backend, "episode_length": args.episode_length,
                  "solver": args.solver, "pop_size": args.pop_size, "sigma": args.sigma, "hidden": hidden,
                  "generations": args.generations, "episodes_per_candidate": args.episodes_per_candidate,
                  "normalize_obs": not args.no_normalize_obs, "eval_every": args.eval_every,
                  "eval_episodes": args.eval_episodes, "seed": args.seed}
        try:
            config = runner.resolve(config)
            runner.build(config)       # builds nothing heavy: a bad task, backend or size fails here
        except (ValueError, TypeError) as error:
            _fail(str(error).replace("pop_size must be an int >= 2", "--pop-size must be >= 2")
                  .replace("generations must be an int >= 1", "--generations must be >= 1"))
        run_dir = args.out
    else:
        config, run_dir = None, args.resume
        if not os.path.isdir(run_dir):
            _fail(f"--resume {run_dir}: no such run directory")

    device = jax.devices()[0]
    if config is not None:
        print(f"evojax_rl train: {config['task']}, {config['solver']} pop {config['pop_size']}, MLP "
              f"{tuple(config['hidden'])}, {config['generations']} generations, seed {config['seed']}, on "
              f"{device.platform} ({device.device_kind})" + (f", run directory {run_dir}" if run_dir else ""),
              flush=True)
    try:
        result = runner.train(config, run_dir, resume=args.resume is not None,
                              log=lambda line: print(line, flush=True))
    except runner.Interrupted as stopped:
        print(f"evojax-rl: {stopped}; checkpoint written, continue with: evojax-rl train --resume {run_dir}",
              flush=True)
        return 130
    except checkpoint_errors() as error:
        _fail(str(error))
    final = result.evaluations[-1]
    print(f"evaluation: mean return {float(np.mean(final['mean'])):.1f} ± {float(np.mean(final['std'])):.1f} "
          f"over {args.eval_episodes if config is None else config['eval_episodes']} fresh episodes after "
          f"{final['generation']} generations; {result.env_steps:,} env steps in {result.wall_seconds:.0f} s "
          f"(compilation included)")
    return 0


def checkpoint_errors():
    from evojax_rl.checkpoint import CheckpointError
    return CheckpointError


def run_functions(args) -> int:
    solver_names = _names(args.solvers, solvers.NAMES, "solver")
    function_names = _names(args.functions, functions.NAMES, "function")
    if args.dimension < 1:
        raise SystemExit(f"evojax-rl: error: --dimension must be >= 1, got {args.dimension}")
    if args.generations < 1:
        raise SystemExit(f"evojax-rl: error: --generations must be >= 1, got {args.generations}")

    objectives = []
    for function_name in function_names:   # every input is checked before anything is compiled
        try:
            objectives.append(functions.make(function_name, args.dimension, shift=args.shift,
                                             rotation=args.seed if args.rotate else None))
        except ValueError as error:
            raise SystemExit(f"evojax-rl: error: {error}") from None

    device = jax.devices()[0]
    print(f"evojax_rl on {device.platform} ({device.device_kind}), jax {jax.__version__}; "
          f"d={args.dimension}, {args.generations} generations, seed {args.seed}")
    print("f - f* is the gap to the known optimum (lower is better); 'center' is what a solver would deploy.\n")
    header = ("| solver | function | pop | evaluations | best f - f* | center f - f* | seconds (with compile) |\n"
              "| --- | --- | ---: | ---: | ---: | ---: | ---: |")
    print(header, flush=True)
    key = jax.random.PRNGKey(args.seed)
    for objective in objectives:
        low, high = objective.bounds
        # The start is drawn from the function's usual box; a --shift moves the optimum, not the box.
        start = jax.random.uniform(jax.random.fold_in(key, 1), (args.dimension,), minval=low, maxval=high)
        fitness = functions.as_fitness(objective)
        for solver_name in solver_names:
            solver = solver_for_function(solver_name, objective)
            began = time.perf_counter()
            result = optimize(solver, fitness, start, generations=args.generations, key=key)
            best = -float(result.metrics.best_fitness[-1]) - objective.optimum_value
            center = -float(result.metrics.center_fitness[-1]) - objective.optimum_value
            seconds = time.perf_counter() - began
            print(f"| {solver_name} | {objective.name} | {solver.pop_size} | {solver.pop_size * args.generations} | "
                  f"{best:.3g} | {center:.3g} | {seconds:.1f} |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
