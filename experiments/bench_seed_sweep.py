"""CMA-ES vmapped over seeds: seconds per generation with ``solvers.branch.cond`` against ``lax.cond``.

Vmapped over seeds (``evolve(seeds=[...])``), a ``lax.cond`` around CMA-ES's lazy eigendecomposition becomes a
select and decomposes the ``n x n`` covariance in every generation; ``solvers.branch.cond`` keeps it a branch
(see its module). This script times both side by side in one process: S seeds vmapped in one compiled
``lax.scan`` of G generations on the sphere (ask, evaluate, tell), against one seed alone, for each variant
(``lax`` swaps ``lax.cond`` in for ``branch.cond`` before tracing). Every timed call is printed; the median of
``--repeats`` calls after a compiling one is reported, and ``JAX_LOG_COMPILES=1`` shows that nothing compiles
inside the timed calls.

    python experiments/bench_seed_sweep.py --dimensions 200,1000,2410 --pop-size 32 --seeds 3 --generations 20
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time

import jax
import jax.numpy as jnp

from evojax_rl import solvers
from evojax_rl.solvers import branch

VARIANTS = ("branch", "lax")


def program(n: int, pop_size: int, generations: int):
    solver = solvers.cma_es(pop_size, sigma=0.5)

    def run(key):
        state = solver.init(key, jnp.ones(n))

        def body(state, k):
            population, state = solver.ask(k, state)
            return solver.tell(state, population, -jnp.sum(population**2, axis=1)), None

        return jax.lax.scan(body, state, jax.random.split(key, generations))[0].sigma

    return run


def timed(fn, args, repeats: int) -> list[float]:
    jax.block_until_ready(fn(*args))            # compiles
    times = []
    for _ in range(repeats):
        began = time.perf_counter()
        jax.block_until_ready(fn(*args))
        times.append(time.perf_counter() - began)
    return times


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--dimensions", default="200,1000,2410")
    parser.add_argument("--pop-size", type=int, default=32)
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--generations", type=int, default=20)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--json", metavar="OUT")
    args = parser.parse_args(argv)
    if args.seeds < 2 or args.repeats < 1 or args.generations < 1:
        parser.error("--seeds must be >= 2, --repeats and --generations >= 1")
    print(f"jax {jax.__version__}, {jax.devices()[0].device_kind}; CMA-ES pop {args.pop_size}, "
          f"{args.generations} generations per call, {args.seeds} seeds", flush=True)
    original = branch.cond
    rows = []
    for n in (int(d) for d in args.dimensions.split(",")):
        for variant in VARIANTS:
            branch.cond = original if variant == "branch" else (lambda p, t, f, o: jax.lax.cond(p, t, f, o))
            try:
                run = program(n, args.pop_size, args.generations)
                keys = jax.random.split(jax.random.PRNGKey(0), args.seeds)
                one = timed(jax.jit(run), (keys[0],), args.repeats)
                many = timed(jax.jit(jax.vmap(run)), (keys,), args.repeats)
            finally:
                branch.cond = original
            row = {"dimension": n, "variant": variant, "seeds": args.seeds,
                   "one_seed_s_per_gen": statistics.median(one) / args.generations,
                   "all_seeds_s_per_gen": statistics.median(many) / args.generations,
                   "one_seed_calls_s": [round(t, 4) for t in one], "all_seeds_calls_s": [round(t, 4) for t in many]}
            row["vmapped_over_separate"] = row["all_seeds_s_per_gen"] / (args.seeds * row["one_seed_s_per_gen"])
            rows.append(row)
            print(json.dumps(row), flush=True)
    print(f"| n | variant | 1 seed s/gen | {args.seeds} seeds vmapped s/gen | vmapped / ({args.seeds} x 1 seed) |")
    print("| ---: | --- | ---: | ---: | ---: |")
    for row in rows:
        print(f"| {row['dimension']} | {row['variant']} | {row['one_seed_s_per_gen']:.4f} | "
              f"{row['all_seeds_s_per_gen']:.4f} | {row['vmapped_over_separate']:.2f} |")
    if args.json:
        with open(args.json, "w") as file:
            json.dump(rows, file, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
