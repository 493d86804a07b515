"""Scaling of the sharded generation over devices: env steps per second on 1, 2, 4, 8 devices.

For every (environment, population) and device count N, a fresh process builds the generation with the
population axis sharded over a mesh of the first N devices (``evojax_rl.evolve.device_mesh``), times
``--gens`` generations after compilation, and records the metrics of those generations. The table gives env
steps per second, the scaling efficiency ``rate_N / (N * rate_1)``, and the largest relative difference of
the per-generation mean return from the 1-device run (equal up to float reassociation).

GPU (device tool, a kind with several GPUs; ``. .whl/prelude.sh`` first):

    python experiments/bench_scaling.py --envs ant,humanoid --pops 4096,16384 --devices 1,2,4,8

CPU, for correctness of the sharded program (forced host devices share the same cores, so the rates say
nothing about scaling there):

    python experiments/bench_scaling.py --cpu-devices --envs ant --pops 64 --steps 100 --devices 1,2,4
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, HERE)
from bench_throughput import timed_generations  # noqa: E402  (the same timing loop for both benchmarks)


def worker(env: str, backend: str, pop: int, steps: int, gens: int, devices: int) -> dict:
    import jax
    import numpy as np

    from evojax_rl import policies, solvers, tasks
    from evojax_rl.evolve import device_mesh, make_chunk, make_generation

    if len(jax.devices()) < devices:
        return {"error": f"{devices} devices asked, {len(jax.devices())} visible"}
    task = tasks.brax(env, backend=backend, episode_length=steps)
    solver = solvers.openai_es(pop, sigma=0.05, learning_rate=0.01)
    init, step = make_generation(task, policies.mlp(hidden_sizes=(64, 64)), solver, early_exit=False,
                                 mesh=device_mesh(jax.devices()[:devices]))
    key = jax.random.PRNGKey(0)
    compile_s, times, per_generation = timed_generations(make_chunk(step, 1), jax.jit(init)(key), key, gens)
    returns = [float(m.mean_return) for m in per_generation]
    median = float(np.median(times))
    return {"env": env, "backend": backend, "pop": pop, "steps": steps, "devices": devices,
            "device": str(jax.devices()[0].device_kind), "compile_s": round(compile_s, 2),
            "sec_per_gen": round(median, 4), "env_steps_per_s": round(pop * steps / median),
            "mean_return": returns}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--envs", default="ant,humanoid")
    parser.add_argument("--backend", default="mjx")
    parser.add_argument("--pops", default="4096,16384")
    parser.add_argument("--steps", type=int, default=1000)
    parser.add_argument("--gens", type=int, default=3)
    parser.add_argument("--devices", default="1,2,4,8")
    parser.add_argument("--cpu-devices", action="store_true",
                        help="force that many host (CPU) devices in each worker, for a correctness run on CPU")
    parser.add_argument("--timeout", type=float, default=1800)
    parser.add_argument("--json", metavar="PATH", default=None)
    parser.add_argument("--worker", nargs=6, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.worker:
        env, backend, pop, steps, gens, devices = args.worker
        print(json.dumps(worker(env, backend, int(pop), int(steps), int(gens), int(devices))), flush=True)
        return 0

    counts = [int(n) for n in args.devices.split(",")]
    print(f"# bench_scaling {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}")
    print("command: python " + " ".join(sys.argv))
    print("\n| env | pop | devices | device | steps/s | efficiency | max rel. diff of mean return vs 1 device |"
          "\n| --- | ---: | ---: | --- | ---: | ---: | ---: |", flush=True)
    rows = []
    for env in args.envs.split(","):
        for pop in [int(p) for p in args.pops.split(",")]:
            reference = None
            for count in counts:
                environment = dict(os.environ, PYTHONPATH=ROOT + os.pathsep + os.environ.get("PYTHONPATH", ""))
                if args.cpu_devices:
                    environment["XLA_FLAGS"] = f"--xla_force_host_platform_device_count={max(counts)}"
                    environment["JAX_PLATFORMS"] = "cpu"
                command = [sys.executable, os.path.abspath(__file__), "--worker", env, args.backend, str(pop),
                           str(args.steps), str(args.gens), str(count)]
                try:
                    done = subprocess.run(command, capture_output=True, text=True, timeout=args.timeout,
                                          env=environment)
                    lines = [line for line in done.stdout.splitlines() if line.startswith("{")]
                    row = json.loads(lines[-1]) if lines else {"error": done.stderr[-400:]}
                except subprocess.TimeoutExpired:
                    row = {"error": "timed out"}
                row.update(env=env, pop=pop, devices=count)
                rows.append(row)
                if "error" in row:
                    print(f"| {env} | {pop} | {count} | — | — | — | {row['error'][-80:]!r} |", flush=True)
                    continue
                if count == 1 or reference is None:
                    reference = row
                efficiency = row["env_steps_per_s"] / (count / reference["devices"] * reference["env_steps_per_s"])
                diff = max(abs(a - b) / max(abs(b), 1e-6) for a, b in zip(row["mean_return"], reference["mean_return"]))
                print(f"| {env} | {pop} | {count} | {row['device']} | {row['env_steps_per_s']:,} | "
                      f"{efficiency:.2f} | {diff:.1e} |", flush=True)
    if args.json:
        with open(args.json, "w") as file:
            json.dump(rows, file, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
