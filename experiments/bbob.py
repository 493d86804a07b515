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
``pycma-bipop`` / ``pycma-ipop`` (``cma.fmin(..., restarts=9, bipop=...)``), ``pycma`` (one run),
``evosax-cma_es`` (evosax 0.3.2's ``CMA_ES``, one run in float64: evosax has neither restarts nor stop criteria,
so a run that misses the target uses the whole budget).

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

SOLVERS = ("bipop", "ipop", "cma_es", "pycma-bipop", "pycma-ipop", "pycma", "evosax-cma_es")


def index_list(text: str) -> list[int]:
    """'1-5,7' -> [1, 2, 3, 4, 5, 7]."""
    out = []
    for part in text.split(","):
        low, _, high = part.partition("-")
        out.extend(range(int(low), int(high or low) + 1))
    return out


def default_pop_size(n: int) -> int:
    """CMA-ES's default population 4 + floor(3 ln n), the first run's of every solver here."""
    return 4 + int(math.floor(3 * math.log(n)))


def run_ours(name: str, problem, budget: int, seed: int, max_restarts: int, pop_size: int | None = None) -> dict:
    import jax
    import jax.numpy as jnp

    from evojax_rl.solvers import restarts

    n = problem.dimension
    pop_size = pop_size or default_pop_size(n)
    solver = _solver(name, n, pop_size, max_restarts)
    with_restarts = isinstance(solver, restarts.RestartSolver)
    ask, tell = _compiled(solver, with_restarts)
    key = jax.random.PRNGKey(seed)
    start = jax.random.uniform(jax.random.fold_in(key, 2**30), (n,), jnp.float64, -4.0, 4.0)
    state = solver.init(key, start)
    generation = 0
    restarts_used = 0
    while problem.evaluations < budget and not problem.final_target_hit:
        population, active, state = ask(key, generation, state)
        population, active = np.asarray(population), int(active)
        take = min(active, budget - problem.evaluations)
        fitness = np.full(solver.pop_size, -np.inf)
        for index, x in enumerate(population[:take]):
            fitness[index] = -problem(x)
            if problem.final_target_hit:
                break
        if take < active or problem.final_target_hit:
            break          # the budget or the target ends inside this generation
        state, restarts_used, done = tell(state, population, fitness)
        restarts_used, done = jax.device_get((restarts_used, done))
        generation += 1
        if done:
            break
    return {"evaluations": int(problem.evaluations), "success": bool(problem.final_target_hit),
            "restarts": int(restarts_used), "best": float(problem.best_observed_fvalue1)}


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


def _compiled(solver, with_restarts):
    """Jitted ``ask(key, generation, state) -> (population, active, state)`` and ``tell(state, population,
    fitness) -> (state, restarts, done)``: two compiled calls per generation and no eager JAX operation (the
    host loop's eager calls, e.g. ``active_pop_size``, had cost more than the solver's own programs)."""
    import jax

    if ("jit", solver) not in _CACHE:
        def ask(key, generation, state):
            population, state = solver.ask(jax.random.fold_in(key, generation), state)
            active = solver.active_pop_size(state) if with_restarts else solver.pop_size
            return population, active, state

        def tell(state, population, fitness):
            state = solver.tell(state, population, fitness)
            if with_restarts:
                return state, state.restarts, solver.finished(state)
            return state, 0, solver.stop(state)

        _CACHE[("jit", solver)] = (jax.jit(ask), jax.jit(tell))
    return _CACHE[("jit", solver)]


def run_pycma(name: str, problem, budget: int, seed: int, max_restarts: int, pop_size: int | None = None) -> dict:
    import cma

    n = problem.dimension
    rng = np.random.default_rng(seed)
    options = {"maxfevals": budget, "verbose": -9, "seed": seed,
               "termination_callback": lambda es: problem.final_target_hit}
    if pop_size is not None:       # else pycma's own default, 4 + int(3 ln n), the same number
        options["popsize"] = pop_size
    hit = {}

    def objective(x):
        # pycma ends its generation after the target is hit; count the evaluations to the hit, as COCO does
        value = problem(x)
        if "at" not in hit and problem.final_target_hit:
            hit["at"] = int(problem.evaluations)
        return value

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        if name == "pycma":
            es = cma.CMAEvolutionStrategy(rng.uniform(-4, 4, n), 2.0, options)
            while not es.stop() and not problem.final_target_hit:
                candidates = es.ask()
                es.tell(candidates, [objective(x) for x in candidates])
            restarts_used = 0
        else:
            result = cma.fmin(objective, lambda: rng.uniform(-4, 4, n), 2.0, options, restarts=max_restarts,
                              bipop=name == "pycma-bipop")
            restarts_used = len(result[-2].all_stoppings) - 2 if hasattr(result[-2], "all_stoppings") else -1
    return {"evaluations": hit.get("at", int(problem.evaluations)), "success": bool(problem.final_target_hit),
            "restarts": restarts_used, "best": float(problem.best_observed_fvalue1)}


def run_evosax(name: str, problem, budget: int, seed: int, max_restarts: int, pop_size: int | None = None) -> dict:
    """evosax's CMA_ES as its users run it: one run from the same start, sigma and population as ours."""
    import jax
    import jax.numpy as jnp

    del name, max_restarts
    n = problem.dimension
    pop_size = pop_size or default_pop_size(n)
    es, init, ask, tell = _evosax_compiled(n, pop_size)
    key = jax.random.PRNGKey(seed)
    start = jax.random.uniform(jax.random.fold_in(key, 2**30), (n,), jnp.float64, -4.0, 4.0)
    params = es.default_params.replace(std_init=jnp.asarray(2.0, jnp.float64))
    state = init(key, start, params)
    generation = 0
    while problem.evaluations < budget and not problem.final_target_hit:
        population, state = ask(key, generation, state, params)
        population = np.asarray(population)
        values = np.full(pop_size, np.inf)
        for index, x in enumerate(population[:min(pop_size, budget - problem.evaluations)]):
            values[index] = problem(x)
            if problem.final_target_hit:
                break
        if problem.final_target_hit or problem.evaluations >= budget:
            break
        state = tell(key, generation, population, values, state, params)    # evosax minimises
        generation += 1
    return {"evaluations": int(problem.evaluations), "success": bool(problem.final_target_hit), "restarts": 0,
            "best": float(problem.best_observed_fvalue1)}


def _evosax_compiled(n, pop_size):
    import jax
    import jax.numpy as jnp
    from evosax.algorithms import CMA_ES

    if ("evosax", n, pop_size) not in _CACHE:
        es = CMA_ES(pop_size, jnp.zeros(n, jnp.float64))

        def ask(key, generation, state, params):
            return es.ask(jax.random.fold_in(key, 2 * generation), state, params)

        def tell(key, generation, population, values, state, params):
            return es.tell(jax.random.fold_in(key, 2 * generation + 1), population, values, state, params)[0]

        _CACHE[("evosax", n, pop_size)] = (es, jax.jit(es.init), jax.jit(ask), jax.jit(tell))
    return _CACHE[("evosax", n, pop_size)]


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--solvers", nargs="+", default=["bipop", "pycma-bipop"], choices=SOLVERS)
    parser.add_argument("--dimensions", nargs="+", type=int, default=[10, 20],
                        help="any of cocoex's 2 3 5 10 20 40")
    parser.add_argument("--functions", default="1-24", help="bbob function indices, e.g. 1-14,20")
    parser.add_argument("--instances", default="1-15", help="instance indices")
    parser.add_argument("--budget-multiplier", type=float, default=1e5, help="evaluations per dimension")
    parser.add_argument("--max-restarts", type=int, default=9)
    parser.add_argument("--output", default="bbob_output",
                        help="folder for exdata/ and results.jsonl; trials already in its results.jsonl are not "
                             "run again, so an interrupted run resumes")
    parser.add_argument("--workers", type=int, default=1, help="trials run in this many processes at once")
    parser.add_argument("--summarize", nargs="+", metavar="JSONL",
                        help="print the table of earlier runs' results.jsonl files and exit")
    args = parser.parse_args(argv)
    if args.summarize:
        records = [record for path in args.summarize for record in read_log(path, repair=False)]
        # A trial run twice (same solver, seed and problem: the same numbers) counts once.
        records = list({(r["solver"], r["dimension"], r["function"], r["instance"]): r
                        for r in reversed(records)}.values())
        print_table(records, [s for s in args.solvers if any(r["solver"] == s for r in records)])
        return 0

    for dimension in args.dimensions:
        if dimension not in DIMENSIONS:
            parser.error(f"--dimensions: cocoex's bbob suite has dimensions {DIMENSIONS}, got {dimension}")
    if args.workers < 1:
        parser.error(f"--workers must be >= 1, got {args.workers}")
    os.makedirs(args.output, exist_ok=True)
    log_path = os.path.join(args.output, "results.jsonl")
    done = {trial_key(record) for record in read_log(log_path)} if os.path.exists(log_path) else set()
    # solvers innermost: a run stopped part-way leaves the same trials done for every solver
    trials = [(solver_name, dimension, function, instance, int(args.budget_multiplier * dimension))
              for dimension in args.dimensions for function in index_list(args.functions)
              for instance in index_list(args.instances) for solver_name in args.solvers]
    todo = [t for t in trials if trial_key(dict(zip(("solver", "dimension", "function", "instance", "budget"),
                                                      t))) not in done]
    print(f"{len(trials)} trials, {len(trials) - len(todo)} already in {log_path}, {len(todo)} to run "
          f"on {args.workers} worker(s)", flush=True)
    jobs = [(*t, args.max_restarts, os.path.abspath(args.output)) for t in todo]
    with open(log_path, "a") as log:
        if args.workers == 1:
            results = map(run_trial, jobs)
        else:
            import multiprocessing

            pool = multiprocessing.get_context("spawn").Pool(args.workers, initializer=_worker_init)
            results = pool.imap_unordered(run_trial, jobs)
        for record in results:
            log.write(json.dumps(record) + "\n")
            log.flush()
            print(json.dumps(record), flush=True)
    records = read_log(log_path)
    keys = {trial_key(dict(zip(("solver", "dimension", "function", "instance", "budget"), t))) for t in trials}
    print_table([r for r in records if trial_key(r) in keys], args.solvers)
    return 0


DIMENSIONS = (2, 3, 5, 10, 20, 40)


def read_log(path: str, repair: bool = True) -> list:
    """The trial records of ``results.jsonl``, one JSON object a line. A last line cut off mid-write (the
    run was killed while writing it, or is writing it now: no newline at its end and not valid JSON) is
    skipped, and with ``repair`` also removed from the file so that its trial runs again; a malformed line
    anywhere else is an error naming the file and line."""
    with open(path) as file:
        text = file.read()
    lines = text.split("\n")
    records = []
    for number, line in enumerate(lines, 1):
        if not line.strip():
            continue
        try:
            records.append(json.loads(line))
        except json.JSONDecodeError as error:
            if number == len(lines):  # the last line, with no newline after it
                if repair:
                    with open(path, "r+") as file:
                        file.truncate(len(text.encode()) - len(line.encode()))
                    print(f"{path}: dropped its last line, cut off mid-write ({line[:60]!r}...); that trial "
                          "runs again", flush=True)
                break
            raise SystemExit(f"{path}, line {number}: not a JSON trial record ({error}); fix or remove the line")
    else:
        if repair and text and not text.endswith("\n"):  # a whole last record: the next one starts a new line
            with open(path, "a") as file:
                file.write("\n")
    return records


def runner_for(solver_name: str):
    """The trial function of a solver of SOLVERS: pycma's, evosax's or ours."""
    return (run_pycma if solver_name.startswith("pycma") else
            run_evosax if solver_name.startswith("evosax") else run_ours)


def trial_key(record: dict) -> tuple:
    return (record["solver"], record["dimension"], record["function"], record["instance"], record["budget"])


def _worker_init():
    # one trial per process and core: XLA's own thread pool would only contend with the other workers
    os.environ.setdefault("XLA_FLAGS", "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1")


def run_trial(job) -> dict:
    """One COCO trial in this process: its observer writes ``OUTPUT/exdata/SOLVER-DD/fFF-iII/`` (a trial that
    was interrupted is run again from scratch, its folder replaced), so that ``python -m cocopp
    OUTPUT/exdata/SOLVER-DD`` reads the solver's trials as one data set."""
    solver_name, dimension, function, instance, budget, max_restarts, output = job
    import shutil

    import jax

    jax.config.update("jax_enable_x64", True)
    import cocoex

    cocoex.log_level("warning")
    folder = f"{solver_name}-{dimension}D/f{function:02d}-i{instance:02d}"
    shutil.rmtree(os.path.join(output, "exdata", folder), ignore_errors=True)
    here = os.getcwd()
    os.chdir(output)
    try:
        suite = cocoex.Suite("bbob", "", f"dimensions:{dimension} function_indices:{function} "
                                         f"instance_indices:{instance}")
        observer = cocoex.Observer("bbob", f"result_folder: {folder} algorithm_name: {solver_name}")
        problem = next(iter(suite))
        problem.observe_with(observer)
        runner = runner_for(solver_name)
        began = time.perf_counter()
        record = runner(solver_name, problem, budget, seed=1000 * function + instance, max_restarts=max_restarts)
        record |= {"solver": solver_name, "dimension": dimension, "function": function, "instance": instance,
                   "budget": budget, "seconds": round(time.perf_counter() - began, 2)}
        problem.free()
        del observer
    finally:
        os.chdir(here)
    return record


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
        header += f" | ERT {solver_names[0]} / {solver_names[-1]} | 90% bootstrap interval"
    print(header + " |")
    print("|" + "---|" * (2 + 2 * len(solver_names) + 2 * (len(solver_names) > 1)))
    for dimension, function in keys:
        cells = [str(dimension), str(function)]
        erts, groups = [], []
        for s in solver_names:
            rows = [r for r in records if (r["dimension"], r["function"], r["solver"]) == (dimension, function, s)]
            erts.append(ert(rows))
            groups.append(rows)
            cells += [f"{sum(r['success'] for r in rows)}/{len(rows)}", f"{erts[-1]:.4g}"]
        if len(solver_names) > 1:
            if math.isfinite(erts[-1]) and math.isfinite(erts[0]):
                ratio, low, high = bootstrap_ratio(groups[0], groups[-1])
                cells += [f"{ratio:.2f}", f"{low:.2f}-{high:.2f}"]
            else:
                cells += ["nan", ""]
        print("| " + " | ".join(cells) + " |")


def bootstrap_ratio(first: list[dict], second: list[dict], *, draws: int = 2000, level: float = 0.9,
                    seed: int = 0) -> tuple[float, float, float]:
    """``(ERT(first) / ERT(second), low, high)``: the ratio and its ``level`` bootstrap percentile interval,
    resampling each side's trials with replacement (a draw without a success on a side gives ERT inf). The
    trials are put in a fixed order first, so the interval does not depend on the order a log holds them in."""
    rng = np.random.default_rng(seed)

    def draw_erts(rows):
        rows = sorted(rows, key=lambda r: (r.get("instance", 0), r.get("seed_index", -1), r["evaluations"],
                                           bool(r["success"])))
        evaluations = np.asarray([r["evaluations"] for r in rows], float)
        successes = np.asarray([r["success"] for r in rows], float)
        picks = rng.integers(0, len(rows), size=(draws, len(rows)))
        hits = successes[picks].sum(axis=1)
        with np.errstate(divide="ignore"):
            return np.where(hits > 0, evaluations[picks].sum(axis=1) / np.maximum(hits, 1), np.inf)

    with np.errstate(invalid="ignore"):
        ratios = draw_erts(first) / draw_erts(second)
    ratios = np.where(np.isnan(ratios), np.inf, ratios)   # inf / inf: neither side succeeded in the draw
    tail = (1 - level) / 2
    # percentiles without interpolation: between two infinite draws it would give nan
    low, high = (float(np.quantile(ratios, q, method="inverted_cdf")) for q in (tail, 1 - tail))
    return ert(first) / ert(second), low, high


if __name__ == "__main__":
    sys.exit(main())
