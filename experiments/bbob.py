"""COCO/BBOB: our solvers (with IPOP/BIPOP restarts) beside pycma on cocoex's bbob suite.

Each (solver, dimension, function, instance) is one COCO trial: start uniform in [-4, 4]^n, sigma0 2
(Hansen's BIPOP-CMA-ES setting on BBOB 2009), a budget of ``budget_multiplier * n`` evaluations, ended at
COCO's final target (f_opt + 1e-8), at the budget, or when the restart strategy has used its restarts.
Observed problems write COCO's standard folders under ``OUTPUT/exdata/`` (``python -m cocopp
OUTPUT/exdata/*`` draws the usual ECDF figures from them). The printed table is per function: trials that hit
the final target and the expected running time ERT (evaluations over all trials / successes), with ours
against pycma's.

Our solvers run in float64 (``jax_enable_x64``: BBOB's f-values carry offsets of order 10-1000, see
``Solver.tell``) in a host ask/tell loop, since cocoex's functions are C: one jitted ``ask`` and one jitted
``tell`` per generation; only the run's active candidates are evaluated.

Solvers: ``bipop`` / ``ipop`` (our CMA-ES with restarts, ``constants="pycma"``), ``cma_es`` (one run),
``pycma-bipop`` / ``pycma-ipop`` (``cma.fmin(..., restarts=9, bipop=...)``), ``pycma`` (one run).

    python experiments/bbob.py --solvers bipop pycma-bipop --dimensions 10 20 --functions 1-24 \
        --instances 1-15 --budget-multiplier 1e5 --output /tmp/bbob
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
import warnings

import numpy as np

SOLVERS = ("bipop", "ipop", "cma_es", "pycma-bipop", "pycma-ipop", "pycma")


def index_list(text: str) -> list[int]:
    """'1-5,7' -> [1, 2, 3, 4, 5, 7]."""
    out = []
    for part in text.split(","):
        low, _, high = part.partition("-")
        out.extend(range(int(low), int(high or low) + 1))
    return out


def run_ours(name: str, problem, budget: int, seed: int, max_restarts: int) -> dict:
    import jax
    import jax.numpy as jnp

    from evojax_rl import solvers
    from evojax_rl.solvers import restarts

    n = problem.dimension
    pop_size = 4 + int(math.floor(3 * math.log(n)))
    solver = _solver(name, n, pop_size, max_restarts)
    ask, tell = _compiled(solver)
    key = jax.random.PRNGKey(seed)
    start = jax.random.uniform(jax.random.fold_in(key, 2**30), (n,), jnp.float64, -4.0, 4.0)
    state = solver.init(key, start)
    with_restarts = isinstance(solver, restarts.RestartSolver)
    generation = 0
    restarts_used = 0
    while problem.evaluations < budget and not problem.final_target_hit:
        population, state = ask(jax.random.fold_in(key, generation), state)
        active = int(solver.active_pop_size(state)) if with_restarts else solver.pop_size
        take = min(active, budget - problem.evaluations)
        fitness = np.full(solver.pop_size, -np.inf)
        for index, x in enumerate(np.asarray(population[:take])):
            fitness[index] = -problem(x)
            if problem.final_target_hit:
                break
        if take < active or problem.final_target_hit:
            break          # the budget or the target ends inside this generation
        state = tell(state, population, jnp.asarray(fitness))
        generation += 1
        if with_restarts:
            restarts_used = int(state.restarts)
            if bool(solver.finished(state)):
                break
        elif bool(solver.stop(state)):
            break
    del solvers
    return {"evaluations": int(problem.evaluations), "success": bool(problem.final_target_hit),
            "restarts": restarts_used, "best": float(problem.best_observed_fvalue1)}


_CACHE: dict = {}


def _solver(name, n, pop_size, max_restarts):
    import jax
    import jax.numpy as jnp

    from evojax_rl import solvers

    key = (name, n, pop_size, max_restarts)
    if key not in _CACHE:
        def factory(p):
            return solvers.cma_es(p, sigma=2.0, constants="pycma")
        def start(key):
            return jax.random.uniform(key, (n,), jnp.float64, -4.0, 4.0)
        if name == "bipop":
            _CACHE[key] = solvers.bipop(factory, pop_size=pop_size, max_restarts=max_restarts, start=start)
        elif name == "ipop":
            _CACHE[key] = solvers.ipop(factory, pop_size=pop_size, max_restarts=max_restarts, start=start)
        else:
            _CACHE[key] = factory(pop_size)
    return _CACHE[key]


def _compiled(solver):
    import jax

    if ("jit", solver) not in _CACHE:
        _CACHE[("jit", solver)] = (jax.jit(solver.ask), jax.jit(solver.tell))
    return _CACHE[("jit", solver)]


def run_pycma(name: str, problem, budget: int, seed: int, max_restarts: int) -> dict:
    import cma

    n = problem.dimension
    rng = np.random.default_rng(seed)
    options = {"maxfevals": budget, "verbose": -9, "seed": seed,
               "termination_callback": lambda es: problem.final_target_hit}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        if name == "pycma":
            es = cma.CMAEvolutionStrategy(rng.uniform(-4, 4, n), 2.0, options)
            while not es.stop() and not problem.final_target_hit:
                candidates = es.ask()
                es.tell(candidates, [problem(x) for x in candidates])
            restarts_used = 0
        else:
            result = cma.fmin(problem, lambda: rng.uniform(-4, 4, n), 2.0, options, restarts=max_restarts,
                              bipop=name == "pycma-bipop")
            restarts_used = len(result[-2].all_stoppings) - 2 if hasattr(result[-2], "all_stoppings") else -1
    return {"evaluations": int(problem.evaluations), "success": bool(problem.final_target_hit),
            "restarts": restarts_used, "best": float(problem.best_observed_fvalue1)}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--solvers", nargs="+", default=["bipop", "pycma-bipop"], choices=SOLVERS)
    parser.add_argument("--dimensions", nargs="+", type=int, default=[10, 20],
                        help="any of cocoex's 2 3 5 10 20 40")
    parser.add_argument("--functions", default="1-24", help="bbob function indices, e.g. 1-14,20")
    parser.add_argument("--instances", default="1-15", help="instance indices")
    parser.add_argument("--budget-multiplier", type=float, default=1e5, help="evaluations per dimension")
    parser.add_argument("--max-restarts", type=int, default=9)
    parser.add_argument("--output", default="bbob_output", help="folder for exdata/ and results.jsonl")
    parser.add_argument("--summarize", nargs="+", metavar="JSONL",
                        help="print the table of earlier runs' results.jsonl files and exit")
    args = parser.parse_args(argv)
    if args.summarize:
        records = [json.loads(line) for path in args.summarize for line in open(path) if line.strip()]
        # A trial run twice (same solver, seed and problem: the same numbers) counts once.
        records = list({(r["solver"], r["dimension"], r["function"], r["instance"]): r
                        for r in reversed(records)}.values())
        print_table(records, [s for s in args.solvers if any(r["solver"] == s for r in records)])
        return 0

    import jax

    jax.config.update("jax_enable_x64", True)
    import cocoex

    os.makedirs(args.output, exist_ok=True)
    os.chdir(args.output)
    functions, instances = index_list(args.functions), index_list(args.instances)
    records = []
    log = open("results.jsonl", "a")
    for solver_name in args.solvers:
        runner = run_pycma if solver_name.startswith("pycma") else run_ours
        for dimension in args.dimensions:
            suite = cocoex.Suite("bbob", "", f"dimensions:{dimension} function_indices:{args.functions} "
                                             f"instance_indices:{args.instances}")
            observer = cocoex.Observer("bbob", f"result_folder: {solver_name}-{dimension}D "
                                               f"algorithm_name: {solver_name}")
            budget = int(args.budget_multiplier * dimension)
            for problem in suite:
                problem.observe_with(observer)
                began = time.perf_counter()
                record = runner(solver_name, problem, budget, seed=1000 * problem.id_function + problem.id_instance,
                                max_restarts=args.max_restarts)
                record |= {"solver": solver_name, "dimension": dimension, "function": problem.id_function,
                           "instance": problem.id_instance, "budget": budget,
                           "seconds": round(time.perf_counter() - began, 2)}
                records.append(record)
                log.write(json.dumps(record) + "\n")
                log.flush()
                print(json.dumps(record), flush=True)
                problem.free()
    print_table(records, args.solvers)
    del functions, instances
    return 0


def ert(rows) -> float:
    successes = sum(r["success"] for r in rows)
    return sum(r["evaluations"] for r in rows) / successes if successes else math.inf


def print_table(records, solver_names):
    """Per (dimension, function): successes/trials and ERT of each solver, and ERT ratios to the last one, over
    the trials (dimension, function, instance) that every solver has run."""
    trial_sets = [{(r["dimension"], r["function"], r["instance"]) for r in records if r["solver"] == s}
                  for s in solver_names]
    common = set.intersection(*trial_sets) if trial_sets else set()
    records = [r for r in records if (r["dimension"], r["function"], r["instance"]) in common]
    totals = {s: sum(r["success"] for r in records if r["solver"] == s) for s in solver_names}
    print(f"{len(common)} trials; final targets hit: " + ", ".join(f"{s} {n}" for s, n in totals.items()))
    keys = sorted({(r["dimension"], r["function"]) for r in records})
    header = "| D | f | " + " | ".join(f"{s} hits | {s} ERT" for s in solver_names)
    if len(solver_names) > 1:
        header += f" | ERT {solver_names[0]} / {solver_names[-1]}"
    print(header + " |")
    print("|" + "---|" * (2 + 2 * len(solver_names) + (len(solver_names) > 1)))
    for dimension, function in keys:
        cells = [str(dimension), str(function)]
        erts = []
        for s in solver_names:
            rows = [r for r in records if (r["dimension"], r["function"], r["solver"]) == (dimension, function, s)]
            erts.append(ert(rows))
            cells += [f"{sum(r['success'] for r in rows)}/{len(rows)}", f"{erts[-1]:.4g}"]
        if len(solver_names) > 1:
            ratio = erts[0] / erts[-1] if math.isfinite(erts[-1]) and math.isfinite(erts[0]) else math.nan
            cells.append(f"{ratio:.2f}")
        print("| " + " | ".join(cells) + " |")


if __name__ == "__main__":
    sys.exit(main())
