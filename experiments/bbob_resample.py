"""Is an ERT ratio on one BBOB function a difference or the spread of 15 trials? More trials, and an interval.

The issue's protocol gives each (function, dimension) 15 trials, one per instance, one seed each; the ERT of a
function that needs restarts varies a lot between such sets of 15. This script runs the same solvers on the
same function with further seeds (instances × ``--seeds``, each trial seeded apart from
``experiments/bbob.py``'s), prints each solver's ERT and the ratio of the first to the second with a
bootstrap interval (trials resampled with replacement within each solver), and with ``--include LOG`` does
the same for that log's trials of the function and for all trials pooled.

    python experiments/bbob_resample.py --function 13 --dimension 20 --instances 1-5 --seeds 8 \
        --include experiments/bbob_1e5/results.jsonl

``--max-restarts 0`` compares single runs (our restart wrapper with no restart: pycma's termination criteria;
pycma's ``fmin`` with ``restarts=0``) and ``--pop-size`` sets the first run's population (default CMA-ES's
4 + floor(3 ln n)), e.g. the population of BIPOP's first large restart.
"""

from __future__ import annotations

import argparse
import collections
import json
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import bbob  # noqa: E402  (the trial runners and the log reader of experiments/bbob.py)

# A trial's seed here: far from bbob.py's 1000 * function + instance, distinct per (seed index, instance).
SEED_OFFSET = 10**6


# The ratio and its interval, as bbob.py's table prints them.
bootstrap_ratio = bbob.bootstrap_ratio


def describe(label: str, rows_by_solver: dict[str, list[dict]], solvers: list[str]) -> str:
    parts = []
    for name in solvers:
        rows = rows_by_solver[name]
        parts.append(f"{name} ERT {bbob.ert(rows):.4g} ({sum(r['success'] for r in rows)}/{len(rows)} hits)")
    ratio, low, high = bootstrap_ratio(rows_by_solver[solvers[0]], rows_by_solver[solvers[1]])
    parts.append(f"ratio {ratio:.2f} (90% bootstrap interval {low:.2f}-{high:.2f})")
    return f"{label}: " + "; ".join(parts)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--function", type=int, required=True, help="bbob function 1-24")
    parser.add_argument("--dimension", type=int, required=True, help=f"one of {bbob.DIMENSIONS}")
    parser.add_argument("--instances", default="1-5", help="instances, e.g. 1-5 or 1,3 (default 1-5)")
    parser.add_argument("--seeds", type=int, default=8, help="seeds per instance (default 8)")
    parser.add_argument("--solvers", nargs=2, default=["bipop", "pycma-bipop"], choices=bbob.SOLVERS,
                        help="the two solvers; the ratio is the first's ERT over the second's "
                             "(default bipop pycma-bipop)")
    parser.add_argument("--budget-multiplier", type=float, default=1e5, help="evaluations per dimension (1e5)")
    parser.add_argument("--max-restarts", type=int, default=9, help="restarts per trial (default 9)")
    parser.add_argument("--pop-size", type=int, help="the first run's population (default 4 + floor(3 ln n))")
    parser.add_argument("--include", help="a results.jsonl of experiments/bbob.py whose trials of this function "
                                          "and dimension are reported too, alone and pooled")
    parser.add_argument("--json", help="write every new trial's record here")
    args = parser.parse_args(argv)
    if not 1 <= args.function <= 24:
        parser.error(f"--function must be a bbob function 1-24, got {args.function}")
    if args.dimension not in bbob.DIMENSIONS:
        parser.error(f"--dimension: cocoex's bbob suite has dimensions {bbob.DIMENSIONS}, got {args.dimension}")
    for name, value, low in (("--seeds", args.seeds, 1), ("--max-restarts", args.max_restarts, 0),
                             ("--pop-size", args.pop_size, 2)):
        if value is not None and value < low:
            parser.error(f"{name} must be >= {low}, got {value}")
    if args.include and not os.path.exists(args.include):
        parser.error(f"--include: no such file {args.include}")

    import jax

    jax.config.update("jax_enable_x64", True)
    import cocoex

    cocoex.log_level("warning")
    budget = int(args.budget_multiplier * args.dimension)
    new = collections.defaultdict(list)
    for instance in bbob.index_list(args.instances):
        for k in range(args.seeds):
            for name in args.solvers:
                runner = bbob.runner_for(name)
                problem = next(iter(cocoex.Suite("bbob", "", f"dimensions:{args.dimension} function_indices:"
                                                             f"{args.function} instance_indices:{instance}")))
                record = runner(name, problem, budget, seed=SEED_OFFSET + 1000 * k + instance,
                                max_restarts=args.max_restarts, pop_size=args.pop_size)
                problem.free()
                new[name].append({**record, "solver": name, "instance": instance, "seed_index": k})
                print(json.dumps(new[name][-1]), flush=True)
    lines = [describe(f"f{args.function} {args.dimension}-D, {len(new[args.solvers[0]])} new trials each", new,
                      args.solvers)]
    if args.include:
        logged = collections.defaultdict(list)
        for record in bbob.read_log(args.include, repair=False):
            if (record["function"], record["dimension"]) == (args.function, args.dimension) and \
                    record["solver"] in args.solvers and record["budget"] == budget:
                logged[record["solver"]].append(record)
        if all(logged[name] for name in args.solvers):
            lines.append(describe(f"{args.include}'s trials", logged, args.solvers))
            lines.append(describe("pooled", {name: logged[name] + new[name] for name in args.solvers}, args.solvers))
        else:
            lines.append(f"{args.include} has no trials of f{args.function} {args.dimension}-D at budget {budget} "
                         f"for both {' and '.join(args.solvers)}")
    print("\n".join(lines))
    if args.json:
        with open(args.json, "w") as handle:
            json.dump(new, handle)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
