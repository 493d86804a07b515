"""Command line: ``evojax-rl`` (or ``python -m evojax_rl``).

Today the main job optimises benchmark functions with every solver and prints a results table; the physics
tasks take this place once the rollout layer lands.
"""

from __future__ import annotations

import argparse
import difflib
import sys
import time

import jax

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
        description="Optimise benchmark functions with every evojax_rl solver and print a results table. "
                    "Each (solver, function) run is one jit-compiled lax.scan over generations.",
    )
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
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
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
