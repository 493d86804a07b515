"""Every solver on cartpole, pendulum and inverted_pendulum, several seeds each, and the report over them.

For each config ``experiments/configs/<task>_<solver>.toml`` matching ``--tasks`` and ``--solvers`` it runs the
seeds vmapped in one compiled program (``evojax_rl.runner.train`` with ``seeds``), one run directory per
config under ``--out``, then writes ``evojax-rl report`` over every seed directory into ``--out/report``
(markdown table and learning curves).

    python experiments/sweep_classic.py --tasks cartpole --seeds 0-4 --out /tmp/sweep
"""

from __future__ import annotations

import argparse
import glob
import os
import sys
import time
import tomllib

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))  # this checkout, installed or not

from evojax_rl import runner  # noqa: E402
from evojax_rl.report import write_report  # noqa: E402

THRESHOLDS = {"cartpole": 475.0, "pendulum": -200.0, "inverted_pendulum": 950.0}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--tasks", default="cartpole,pendulum,inverted_pendulum")
    parser.add_argument("--solvers", default="all")
    parser.add_argument("--seeds", default="0-4")
    parser.add_argument("--out", required=True)
    args = parser.parse_args()
    seeds = runner.parse_seeds(args.seeds)
    seed_dirs: dict[str, list[str]] = {}
    print(f"# sweep_classic {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}\ncommand: python {' '.join(sys.argv)}")
    for task in args.tasks.split(","):
        for path in sorted(glob.glob(os.path.join(HERE, "configs", f"{task}_*.toml"))):
            name = os.path.basename(path)[:-5]
            solver = name[len(task) + 1:]
            if args.solvers != "all" and solver not in args.solvers.split(","):
                continue
            with open(path, "rb") as file:
                config = tomllib.load(file)
            if config.get("task") != task:
                continue
            config["seeds"] = seeds
            run_dir = os.path.join(args.out, name)
            began = time.perf_counter()
            runner.train(config, run_dir, log=lambda line: None)
            print(f"{name}: {len(seeds)} seeds in {time.perf_counter() - began:.0f} s", flush=True)
            seed_dirs.setdefault(task, []).extend(os.path.join(run_dir, f"seed_{k}") for k in seeds)
    for task, dirs in seed_dirs.items():
        print(write_report(dirs, os.path.join(args.out, f"report_{task}"), threshold=THRESHOLDS.get(task)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
