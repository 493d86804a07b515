"""Scaling of the sharded generation: env steps per second over 1..N devices, and over several processes.

Devices (``--devices 1,2,4,8``): for every (environment, population) and device count N, a fresh process builds
the generation with the population axis sharded over a mesh of its first N devices
(``evojax_rl.evolve.device_mesh``). Processes (``--processes 1,2``): P processes of ``--devices-per-process`` D
devices each join JAX's distributed runtime on 127.0.0.1 (``evojax_rl.distributed``; CPU collectives through
gloo) and shard the population over all P x D devices, against one process with the same P x D devices.
Either way a run times ``--gens`` generations after its compile (``bench_throughput.timed_calls``: a generation
that traced or compiled counts as compile, and the median of the clean ones is the generation time) and keeps
their metrics. The table gives env steps per second, the ratio to the reference (one device, or one process
with the same devices) and the largest relative difference of the per-generation mean return from it
(equal up to float reassociation).

GPU (device tool, a kind with several GPUs; ``. .whl/prelude.sh`` first):

    python experiments/bench_scaling.py --envs ant,humanoid --pops 4096,16384 --devices 1,2,4,8
    python experiments/bench_scaling.py --envs ant --pops 16384 --processes 1,2,4,8 --devices-per-process 1

CPU (``--cpu-devices`` forces host devices; forced devices share the cores, so the device rates say nothing
about scaling there, but processes on separate cores do):

    python experiments/bench_scaling.py --cpu-devices --envs ant --pops 64 --steps 100 --devices 1,2,4
    python experiments/bench_scaling.py --cpu-devices --envs inverted_pendulum --backend mjx --pops 256 --processes 1,2
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import subprocess
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, HERE)
from bench_throughput import generation_keys, steady_state, timed_calls  # noqa: E402  (one timing loop for all)


def worker(env: str, backend: str, pop: int, steps: int, gens: int, devices: int) -> dict:
    """One configuration in this process (which may be one of several: then it joins them first); the
    population is sharded over ``devices`` devices, the first of ``jax.devices()`` (every process's)."""
    if os.environ.get("JAX_NUM_PROCESSES"):
        from evojax_rl import distributed
        distributed.initialize()

    import jax
    import numpy as np

    from evojax_rl import policies, solvers, tasks
    from evojax_rl.config import is_brax_task
    from evojax_rl.evolve import device_mesh, make_chunk, make_generation

    if len(jax.devices()) < devices:
        return {"error": f"{devices} devices asked, {len(jax.devices())} visible"}
    brax = is_brax_task(env)
    task = tasks.brax(env, backend=backend, episode_length=steps) if brax else tasks.make(env)
    head = policies.argmax() if task.discrete else policies.continuous()
    solver = solvers.openai_es(pop, sigma=0.05, learning_rate=0.01)
    init, step = make_generation(task, policies.mlp(hidden_sizes=(64, 64), head=head), solver, early_exit=False,
                                 episode_length=steps, mesh=device_mesh(jax.devices()[:devices]))
    # numpy keys: a program over several processes takes host values as the same in every process
    keys = [np.asarray(key) for key in generation_keys(gens)]
    carry = jax.block_until_ready(jax.jit(init)(np.asarray(jax.random.PRNGKey(0))))
    first_s, times, compiled, outs = timed_calls(make_chunk(step, 1), carry, keys, "ours")
    steady = steady_state(first_s, times, compiled, "ours")
    return {"env": env, "backend": backend if brax else None, "pop": pop, "steps": steps, "devices": devices,
            "processes": jax.process_count(), "device": str(jax.devices()[0].device_kind), **steady,
            "env_steps_per_s": round(pop * steps / steady["sec_per_gen"]),
            "mean_return": [float(np.asarray(metrics.mean_return)[0]) for metrics in outs]}


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def run(args, env: str, pop: int, devices: int, processes: int = 1, per_process: int | None = None) -> dict:
    """One row: ``processes`` worker processes (each with ``per_process`` forced CPU devices when --cpu-devices)
    over ``devices`` devices in all; process 0's result."""
    base = dict(os.environ, PYTHONPATH=ROOT + os.pathsep + os.environ.get("PYTHONPATH", ""))
    if args.cpu_devices:
        base["XLA_FLAGS"] = f"--xla_force_host_platform_device_count={per_process or devices}"
        base["JAX_PLATFORMS"] = "cpu"
    port = free_port()
    command = [sys.executable, os.path.abspath(__file__), "--worker", env, args.backend, str(pop), str(args.steps),
               str(args.gens), str(devices)]
    environments = [base] if processes == 1 else [
        dict(base, JAX_COORDINATOR_ADDRESS=f"127.0.0.1:{port}", JAX_NUM_PROCESSES=str(processes),
             JAX_PROCESS_ID=str(index)) for index in range(processes)]
    quiet = subprocess.DEVNULL   # process 0 reports; the others' output is the same
    running = [subprocess.Popen(command, stdout=subprocess.PIPE if index == 0 else quiet,
                                stderr=subprocess.PIPE if index == 0 else quiet, text=True, env=environment)
               for index, environment in enumerate(environments)]
    try:
        out, err = running[0].communicate(timeout=args.timeout)
        for process in running[1:]:
            process.wait(timeout=60)
    except subprocess.TimeoutExpired:
        return {"error": "timed out", "env": env, "pop": pop, "devices": devices, "processes": processes}
    finally:
        for process in running:
            if process.poll() is None:
                process.kill()
    lines = [line for line in out.splitlines() if line.startswith("{")]
    row = json.loads(lines[-1]) if lines else {"error": err[-400:]}
    return {**row, "env": env, "pop": pop, "devices": devices, "processes": processes}


def compare(row: dict, reference: dict) -> tuple[float, float]:
    """(rate ratio, largest relative difference of the per-generation mean return)."""
    ratio = row["env_steps_per_s"] / reference["env_steps_per_s"]
    diff = max(abs(a - b) / max(abs(b), 1e-6) for a, b in zip(row["mean_return"], reference["mean_return"]))
    return ratio, diff


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--envs", default="ant,humanoid", help="brax environments, or any other task name")
    parser.add_argument("--backend", default="mjx")
    parser.add_argument("--pops", default="4096,16384")
    parser.add_argument("--steps", type=int, default=1000)
    parser.add_argument("--gens", type=int, default=3, help="timed generations after the compile (>= 2)")
    parser.add_argument("--devices", default="1,2,4,8", help="device counts of one process")
    parser.add_argument("--processes", default=None, metavar="P,...",
                        help="process counts instead (each with --devices-per-process devices), every one against "
                             "one process with the same total devices")
    parser.add_argument("--devices-per-process", type=int, default=1)
    parser.add_argument("--cpu-devices", action="store_true",
                        help="force the device counts as host (CPU) devices, for runs on a CPU")
    parser.add_argument("--timeout", type=float, default=1800)
    parser.add_argument("--json", metavar="PATH", default=None)
    parser.add_argument("--worker", nargs=6, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.worker:
        env, backend, pop, steps, gens, devices = args.worker
        print(json.dumps(worker(env, backend, int(pop), int(steps), int(gens), int(devices))), flush=True)
        return 0
    if args.gens < 2:
        parser.error(f"--gens must be >= 2 (one may be a retrace), got {args.gens}")

    print(f"# bench_scaling {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}")
    print("command: python " + " ".join(sys.argv))
    print(f"load: {' '.join(f'{x:.2f}' for x in os.getloadavg())} (1, 5, 15 min) at the start")
    rows = []
    if args.processes is None:
        print("\n| env | pop | devices | device | steps/s | efficiency | timed generations s | max rel. diff of mean "
              "return vs the first row |\n| --- | ---: | ---: | --- | ---: | ---: | --- | ---: |", flush=True)
    else:
        print("\n| env | pop | processes x devices | steps/s | one process, same devices: steps/s | ratio | timed "
              "generations s (processes; one process) | max rel. diff of mean return |"
              "\n| --- | ---: | --- | ---: | ---: | ---: | --- | ---: |", flush=True)
    for env in args.envs.split(","):
        for pop in [int(p) for p in args.pops.split(",")]:
            if args.processes is None:
                reference = None
                for count in [int(n) for n in args.devices.split(",")]:
                    row = run(args, env, pop, count, per_process=max(int(n) for n in args.devices.split(",")))
                    rows.append(row)
                    if "error" in row:
                        print(f"| {env} | {pop} | {count} | — | — | — | — | {row['error'][-80:]!r} |", flush=True)
                        continue
                    reference = reference or row
                    ratio, diff = compare(row, reference)
                    print(f"| {env} | {pop} | {count} | {row['device']} | {row['env_steps_per_s']:,} | "
                          f"{ratio * reference['devices'] / count:.2f} | {row['times']} | {diff:.1e} |", flush=True)
                continue
            per = args.devices_per_process
            for processes in [int(n) for n in args.processes.split(",")]:
                single = run(args, env, pop, processes * per)
                spread = single if processes == 1 else run(args, env, pop, processes * per, processes, per)
                rows += [single] if processes == 1 else [single, spread]
                if "error" in single or "error" in spread:
                    failed = single if "error" in single else spread
                    print(f"| {env} | {pop} | {processes} x {per} | — | — | — | — | {failed['error'][-80:]!r} |",
                          flush=True)
                    continue
                ratio, diff = compare(spread, single)
                print(f"| {env} | {pop} | {processes} x {per} | {spread['env_steps_per_s']:,} | "
                      f"{single['env_steps_per_s']:,} | {ratio:.2f} | {spread['times']}; {single['times']} | "
                      f"{diff:.1e} |", flush=True)
    if args.json:
        with open(args.json, "w") as file:
            json.dump(rows, file, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
