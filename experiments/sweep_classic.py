"""Every solver on cartpole, pendulum and inverted_pendulum (or the strongest on the locomotion tasks),
several seeds each, and the report over them.

For each config ``experiments/configs/<task>_<solver>.toml`` matching ``--tasks`` and ``--solvers`` it runs the
seeds vmapped in one compiled program (``evojax_rl.runner.train`` with ``seeds``), one run directory per
config under ``--out``, then writes ``evojax-rl report`` over every seed directory into ``--out/report_<task>``
(markdown table and learning curves). ``--generations`` and ``--time-limit`` bound each config's run (the
time limit stops it like Ctrl-C, after the running chunk's checkpoint: the report then covers what ran and
``--resume`` continues it). With ``--resume``, a config whose run directory already holds a checkpoint
continues from it (``--generations`` then extends it to that total) and one without starts; a finished run
is only reported. So a long sweep can be run in time-boxed calls, e.g. one per GPU session, the ``--out``
folder carried from one to the next, and its metrics equal one uninterrupted sweep's.

    python experiments/sweep_classic.py --tasks cartpole --seeds 0-4 --out /tmp/sweep
    python experiments/sweep_classic.py --tasks ant,humanoid --solvers openai_es --seeds 0-2 --time-limit 600 \
        --out /tmp/loco
    python experiments/sweep_classic.py --tasks ant,humanoid --solvers openai_es --seeds 0-2 --time-limit 600 \
        --out /tmp/loco --resume
"""

from __future__ import annotations

import argparse
import glob
import json
import math
import os
import signal
import sys
import threading
import time
import tomllib

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))  # this checkout, installed or not

from evojax_rl import checkpoint, cpu, rundir, runner  # noqa: E402
from evojax_rl import config as config_lib  # noqa: E402
from evojax_rl.report import write_report  # noqa: E402

# Returns counted as solved: Gymnasium's for the classic tasks; for the locomotion tasks the 6000 for ant
# and humanoid, and the ARS paper's MuJoCo thresholds for the others (Mania et al. 2018, Table 1).
THRESHOLDS = {"cartpole": 475.0, "pendulum": -200.0, "inverted_pendulum": 950.0, "ant": 6000.0, "humanoid": 6000.0,
              "halfcheetah": 3430.0, "hopper": 3120.0, "walker2d": 4390.0}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--tasks", default="cartpole,pendulum,inverted_pendulum")
    parser.add_argument("--solvers", default="all")
    parser.add_argument("--seeds", default="0-4")
    parser.add_argument("--out", required=True)
    parser.add_argument("--generations", type=int, default=None, help="override every config's generations")
    parser.add_argument("--eval-every", type=int, default=None, metavar="N",
                        help="override every config's eval_every (generations per compiled chunk: a time limit "
                             "stops a run after the running chunk, so short chunks keep it close to the limit)")
    parser.add_argument("--time-limit", type=float, default=None, metavar="SECONDS",
                        help="stop each config's run after the chunk running at this wall time")
    parser.add_argument("--resume", action="store_true",
                        help="continue the configs whose run directory under --out holds a checkpoint (with "
                             "--generations: extend them to that total); start the others")
    parser.add_argument("--cpu-devices", type=int, default=1, metavar="N",
                        help="split a CPU into N devices, N dividing every population (evojax_rl.cpu; mind its "
                             "opt-in note); default 1; no effect on a GPU")
    args = parser.parse_args(argv)
    seeds = runner.parse_seeds(args.seeds)
    runs = []
    for task in args.tasks.split(","):
        for path in sorted(glob.glob(os.path.join(HERE, "configs", f"{task}_*.toml"))):
            name = os.path.basename(path)[:-5]
            solver = name[len(task) + 1:]
            if args.solvers != "all" and solver not in args.solvers.split(","):
                continue
            with open(path, "rb") as file:
                config = tomllib.load(file)
            if config.get("task") == task:
                runs.append((task, name, config))
    # One split for the whole process, before JAX starts; it must divide every population.
    pops = [config.get("pop_size", config_lib.DEFAULTS["pop_size"]) for _, _, config in runs] or [1]
    if math.gcd(*pops) % args.cpu_devices:
        raise SystemExit(f"sweep_classic: --cpu-devices {args.cpu_devices} does not divide every population {pops}")
    devices = cpu.split(args.cpu_devices)
    seed_dirs: dict[str, list[str]] = {}
    command = " ".join(sys.argv if argv is None else [__file__, *argv])
    print(f"# sweep_classic {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}\ncommand: python {command}"
          f"\nCPU devices (if on a CPU): {devices}")
    for task, name, config in runs:
        config["seeds"] = seeds
        if args.generations is not None:
            config["generations"] = args.generations
        if args.eval_every is not None:
            config["eval_every"] = args.eval_every
        run_dir = os.path.join(args.out, name)
        resume = os.path.exists(os.path.join(run_dir, rundir.CHECKPOINT))
        if resume and not args.resume:
            raise SystemExit(f"sweep_classic: {run_dir} already holds a run; continue the sweep with --resume "
                             "or choose another --out")
        if resume:
            with open(os.path.join(run_dir, rundir.CONFIG)) as file:
                recorded = json.load(file)["config"]
            if recorded["seeds"] != seeds:
                raise SystemExit(f"sweep_classic: {run_dir} ran seeds {recorded['seeds']}, not --seeds "
                                 f"{args.seeds}; resume it with the same seeds")
            done = checkpoint.read_metadata(os.path.join(run_dir, rundir.CHECKPOINT))["generation"]
            if done >= (args.generations or recorded["generations"]):
                print(f"{name}: finished ({done} generations), reported as it is", flush=True)
                seed_dirs.setdefault(task, []).extend(os.path.join(run_dir, f"seed_{k}") for k in seeds)
                continue
        began = time.perf_counter()
        timer = None
        if args.time_limit is not None:   # a SIGINT to ourselves: the runner stops after the next checkpoint
            timer = threading.Timer(args.time_limit, signal.raise_signal, (signal.SIGINT,))
            timer.start()
        stopped, trained = "", True
        try:
            if resume:
                runner.train(None, run_dir, resume=True, generations=args.generations, log=lambda line: None)
            else:
                runner.train(config, run_dir, log=lambda line: None)
        except runner.Interrupted as error:
            stopped = f" (time limit: {error})"
            if error.generation is None:
                # The limit fell during the runner's start-up (building the task): nothing was trained, and the
                # next config still runs. A resumed run keeps what its earlier calls trained.
                stopped = " (time limit: before the first chunk" + ("; reported as it was)" if resume else
                                                                     "; nothing to report)")
                trained = resume
        finally:
            if timer is not None:
                timer.cancel()
        print(f"{name}: {len(seeds)} seeds in {time.perf_counter() - began:.0f} s{stopped}"
              + (" (resumed)" if resume else ""), flush=True)
        if trained:
            seed_dirs.setdefault(task, []).extend(os.path.join(run_dir, f"seed_{k}") for k in seeds)
    for task, dirs in seed_dirs.items():
        print(write_report(dirs, os.path.join(args.out, f"report_{task}"), threshold=THRESHOLDS.get(task)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
