"""Throughput of the compiled generation on brax, side by side with the physics ceiling and evosax.

For every (environment, backend, population) it runs, each in its own process so that peak device memory
is measured per program:

- ``ours``: one full generation of evojax_rl (OpenAI-ES ask, every 1000-step rollout of an MLP 64-64 tanh
  policy with observation normalisation, tell, statistics), fixed-length scan (``early_exit=False``, the
  same work as the baselines), timed per generation after compilation; on a CPU with the population
  sharded over the CPU split into devices (``--cpu-devices``, default 1; ``auto``: the most cores dividing
  the population, :mod:`evojax_rl.cpu`; ``--cpu-devices 1,auto`` measures both, side by side), and with
  the rollout's episodes in blocks (``--block-sizes none,256``: ``make_generation(block_size=...)``);
- ``raw``: ``bench_brax.py raw`` — brax stepping of the same batch with a cheap deterministic action
  pattern, nothing else: the physics ceiling on this device;
- ``evosax``: ``bench_brax.py evosax`` — evosax 0.3.2 Open_ES + BraxProblem (MLP 32-32) on the same
  settings, the nearest peer.

and prints a markdown table with env steps per second and the ratios ours/raw and ours/evosax.

``--early-exit ENV`` instead trains ENV for ``--gens`` generations twice, with the early-exit rollout and with
the fixed-length scan, and reports per generation the env steps actually simulated and the wall time.

Usage (CPU here, GPU through the device tool with ``. .whl/prelude.sh`` first; same command on both):

    python experiments/bench_throughput.py --envs ant --backends mjx --pops 256 --steps 1000 --gens 3
    python experiments/bench_throughput.py --early-exit hopper --pops 1024 --gens 30

``--baseline PATH`` points at bench_brax.py (default: ``.whl/bench_brax.py`` if present, else
``../shared/peers/bench_brax.py``).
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
sys.path.insert(0, ROOT)  # benchmark this checkout, installed or not


def default_baseline() -> str:
    for candidate in (os.path.join(ROOT, ".whl", "bench_brax.py"),
                      os.path.join(ROOT, "..", "shared", "peers", "bench_brax.py")):
        if os.path.exists(candidate):
            return os.path.abspath(candidate)
    return ""


def peak_gib():
    import jax
    stats = jax.devices()[0].memory_stats() or {}
    return round(stats["peak_bytes_in_use"] / 2**30, 2) if "peak_bytes_in_use" in stats else None


def timed_generations(chunk, carry, key, gens: int):
    """Compiles ``chunk`` (one generation) on its first call, then times ``gens`` calls one by one.

    Returns ``(compile_s, seconds [gens], metrics [gens])``; the first call's generation is not timed.
    """
    import jax

    began = time.perf_counter()
    carry, metrics = chunk(carry, key)
    jax.block_until_ready(metrics)
    compile_s = time.perf_counter() - began
    seconds, per_generation = [], []
    for _ in range(gens):
        began = time.perf_counter()
        carry, metrics = chunk(carry, key)
        jax.block_until_ready(metrics)
        seconds.append(time.perf_counter() - began)
        per_generation.append(jax.tree_util.tree_map(lambda leaf: leaf[0], metrics))
    return compile_s, seconds, per_generation


def worker(env: str, backend: str, pop: int, steps: int, gens: int, early_exit: bool,
           cpu_devices: str = "1", block_size: int | None = None) -> dict:
    """One configuration of ours, in this process: compile once, time ``gens`` generations.

    ``cpu_devices``: ``"auto"`` (the most cores dividing ``pop``) or a count; on a CPU the population is
    sharded over that many devices (:mod:`evojax_rl.cpu`), on a GPU it changes nothing. ``block_size``: the
    rollout's episodes per block (``make_generation(block_size=...)``), None for the whole population at once."""
    from evojax_rl import cpu
    cpu.split(cpu.devices_for(pop) if cpu_devices == "auto" else int(cpu_devices))

    import jax
    import numpy as np

    from evojax_rl import policies, solvers, tasks
    from evojax_rl.evolve import make_chunk, make_generation

    task = tasks.brax(env, backend=backend, episode_length=steps)
    policy = policies.mlp(hidden_sizes=(64, 64))
    solver = solvers.openai_es(pop, sigma=0.05, learning_rate=0.01)
    init, step = make_generation(task, policy, solver, early_exit=early_exit, block_size=block_size)
    chunk = make_chunk(step, 1)
    key = jax.random.PRNGKey(0)
    compile_s, times, per_generation = timed_generations(chunk, jax.jit(init)(key), key, gens)
    simulated = [float(m.steps_simulated) for m in per_generation]
    alive = [int(m.env_steps) for m in per_generation]
    best = [float(m.max_return) for m in per_generation]
    median = float(np.median(times))
    return {"mode": "ours", "env": env, "backend": backend, "pop": pop, "steps": steps,
            "device": str(jax.devices()[0].device_kind), "devices": len(jax.devices()), "block_size": block_size,
            "compile_s": round(compile_s, 2),
            "sec_per_gen": round(median, 4), "env_steps_per_s": round(pop * steps / median),
            "simulated_steps_per_gen": simulated, "alive_steps_per_gen": alive, "max_return": best,
            "times": [round(t, 4) for t in times], "peak_gib": peak_gib()}


def early_exit_run(env: str, backend: str, pop: int, steps: int, gens: int) -> list[dict]:
    """Trains twice from the same seed (identical trajectories): early-exit rollout vs fixed-length scan."""
    import jax
    import numpy as np

    from evojax_rl import policies, solvers, tasks
    from evojax_rl.evolve import make_chunk, make_generation

    if env in ("cartpole",):
        task = tasks.make(env)
        policy = policies.mlp(hidden_sizes=(64, 64), head=policies.argmax())
    else:
        task = tasks.brax(env, backend=backend, episode_length=steps)
        policy = policies.mlp(hidden_sizes=(64, 64))
    solver = solvers.openai_es(pop, sigma=0.05, learning_rate=0.01)
    rows = []
    for early in (True, False):
        init, step = make_generation(task, policy, solver, early_exit=early)
        chunk = make_chunk(step, 1)
        key = jax.random.PRNGKey(0)
        compile_s, times, per_generation = timed_generations(chunk, jax.jit(init)(key), key, gens)
        per_gen = [{"seconds": round(t, 4), "simulated": float(m.steps_simulated), "alive": int(m.env_steps),
                    "mean_length": round(float(m.mean_length), 1), "max_return": round(float(m.max_return), 1)}
                   for t, m in zip(times, per_generation)]
        rows.append({"early_exit": early, "compile_s": round(compile_s, 2), "generations": per_gen,
                     "episode_length": task.episode_length,
                     "device": str(jax.devices()[0].device_kind), "total_seconds":
                     round(float(np.sum([g["seconds"] for g in per_gen])), 2)})
    return rows


def run_json(command: list[str], timeout: float) -> dict:
    """Runs a measurement in a fresh process; returns its last JSON line (or the error)."""
    try:
        done = subprocess.run(command, capture_output=True, text=True, timeout=timeout,
                              env=dict(os.environ, PYTHONPATH=ROOT + os.pathsep + os.environ.get("PYTHONPATH", "")))
    except subprocess.TimeoutExpired:
        return {"error": f"timed out after {timeout:.0f} s"}
    lines = [line for line in done.stdout.splitlines() if line.startswith("{")]
    if done.returncode != 0 or not lines:
        return {"error": (done.stderr or done.stdout)[-600:]}
    return json.loads(lines[-1])


def versions() -> str:
    import importlib.metadata as md
    names = ["jax", "jaxlib", "brax", "mujoco", "mujoco-mjx", "evosax", "numpy"]
    found = []
    for name in names:
        try:
            found.append(f"{name} {md.version(name)}")
        except md.PackageNotFoundError:
            found.append(f"{name} -")
    return ", ".join(found)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--envs", default="ant,humanoid,hopper,halfcheetah")
    parser.add_argument("--backends", default="mjx,spring")
    parser.add_argument("--pops", default="256,1024,4096")
    parser.add_argument("--steps", type=int, default=1000, help="episode length (default 1000)")
    parser.add_argument("--gens", type=int, default=3, help="timed generations after compilation (default 3)")
    parser.add_argument("--peers", default="ours,raw,evosax")
    parser.add_argument("--baseline", default=default_baseline(), help="path of bench_brax.py")
    parser.add_argument("--timeout", type=float, default=1800, help="seconds per measurement process")
    parser.add_argument("--early-exit", metavar="ENV", default=None,
                        help="instead: per-generation simulated steps and wall time, early exit vs fixed length")
    parser.add_argument("--json", metavar="PATH", default=None, help="also write every raw row here")
    parser.add_argument("--cpu-devices", default="1",
                        help="comma list of CPU splits to measure ours with: 'auto' (the most cores dividing "
                             "the population, evojax_rl.cpu) and/or counts, e.g. 1,auto; raw and evosax always "
                             "run as they come (one device). No effect on a GPU (default: 1)")
    parser.add_argument("--block-sizes", default="none",
                        help="comma list of rollout block sizes to measure ours with (make_generation's "
                             "block_size): 'none' (the whole population at once) and/or ints, e.g. none,256; "
                             "each must divide the population (default: none)")
    parser.add_argument("--worker", nargs=8,
                        metavar=("ENV", "BACKEND", "POP", "STEPS", "GENS", "EARLY", "CPUS", "BLOCK"),
                        help=argparse.SUPPRESS)
    args = parser.parse_args()

    if args.worker:
        env, backend, pop, steps, gens, early, cpus, block = args.worker
        print(json.dumps(worker(env, backend, int(pop), int(steps), int(gens), early == "1", cpus,
                                None if block == "none" else int(block))), flush=True)
        return 0
    splits = [part.strip() for part in args.cpu_devices.split(",") if part.strip()]
    for part in splits:
        if part != "auto" and not (part.isdigit() and int(part) >= 1):
            raise SystemExit(f"bench_throughput: --cpu-devices takes 'auto' or ints >= 1, got {part!r}")
    blocks = [part.strip() for part in args.block_sizes.split(",") if part.strip()]
    for part in blocks:
        if part != "none" and not (part.isdigit() and int(part) >= 1):
            raise SystemExit(f"bench_throughput: --block-sizes takes 'none' or ints >= 1, got {part!r}")
    variants = [(split, block) for split in splits for block in blocks]

    import jax
    device = jax.devices()[0]
    print(f"# bench_throughput {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}")
    print(f"device: {device.platform} / {device.device_kind} x{len(jax.devices())}; {versions()}")
    print("command: python " + " ".join(sys.argv))

    if args.early_exit:
        backend = args.backends.split(",")[0]
        pop = int(args.pops.split(",")[0])
        rows = early_exit_run(args.early_exit, backend, pop, args.steps, args.gens)
        if args.json:
            with open(args.json, "w") as f:
                json.dump(rows, f, indent=1)
        early, fixed = rows
        where = backend if args.early_exit != "cartpole" else "pure JAX"
        print(f"\n{args.early_exit} ({where}), pop {pop}, {early['episode_length']}-step limit, {args.gens} generations; "
              f"compile early {early['compile_s']} s, fixed {fixed['compile_s']} s\n")
        print("| gen | mean length | steps simulated (early) | steps simulated (fixed) | s/gen early | s/gen fixed | speed-up |")
        print("| ---: | ---: | ---: | ---: | ---: | ---: | ---: |")
        for g, (a, b) in enumerate(zip(early["generations"], fixed["generations"])):
            print(f"| {g} | {a['mean_length']} | {a['simulated']:.0f} | {b['simulated']:.0f} | {a['seconds']} | "
                  f"{b['seconds']} | {b['seconds'] / a['seconds']:.1f}x |")
        print(f"\ntotal wall time: early {early['total_seconds']} s, fixed {fixed['total_seconds']} s "
              f"({fixed['total_seconds'] / early['total_seconds']:.2f}x)")
        return 0

    peers = args.peers.split(",")
    if ("raw" in peers or "evosax" in peers) and not args.baseline:
        raise SystemExit("bench_throughput: bench_brax.py not found; pass --baseline PATH or --peers ours")
    rows = []
    print("\n| env | backend | pop | ours devices | ours block | ours steps/s | raw steps/s | evosax steps/s | "
          "ours/raw | ours/evosax | ours peak GiB | evosax peak GiB | ours compile s |")
    print("| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |", flush=True)

    def cell(value, fmt="{:,}"):
        return "—" if value is None else fmt.format(value)

    for env in args.envs.split(","):
        for backend in args.backends.split(","):
            for pop in [int(p) for p in args.pops.split(",")]:
                found = {}
                # The peers first, then ours for each CPU split: every row of one (env, backend, pop)
                # compares against the same raw and evosax measurement.
                runs = [(peer, None) for peer in peers if peer != "ours"]
                runs += [("ours", variant) for variant in variants] if "ours" in peers else []
                for peer, variant in runs:
                    if peer == "ours":
                        command = [sys.executable, os.path.abspath(__file__), "--worker", env, backend, str(pop),
                                   str(args.steps), str(args.gens), "0", *variant]
                    else:
                        command = [sys.executable, args.baseline, peer, env, backend, str(pop), str(args.steps),
                                   str(args.gens)]
                    label = peer if variant is None else f"ours@{variant}"
                    found[label] = run_json(command, args.timeout)
                    found[label].setdefault("mode", peer)
                    if variant is not None:
                        found[label].setdefault("cpu_devices", variant[0])
                    rows.append(found[label])
                    if args.json:   # after every measurement: a run cut short keeps what it measured
                        with open(args.json, "w") as f:
                            json.dump(rows, f, indent=1)

                raw = found.get("raw", {}).get("env_steps_per_s")
                evo = found.get("evosax", {}).get("env_steps_per_s")
                for variant in (variants if "ours" in peers else [None]):
                    mine = found.get(f"ours@{variant}", {})
                    ours = mine.get("env_steps_per_s")
                    block = "—" if variant is None else variant[1]
                    print(f"| {env} | {backend} | {pop} | {cell(mine.get('devices'), '{}')} | {block} | {cell(ours)} | "
                          f"{cell(raw)} | {cell(evo)} | {cell(ours / raw if ours and raw else None, '{:.2f}')} | "
                          f"{cell(ours / evo if ours and evo else None, '{:.2f}')} | "
                          f"{cell(mine.get('peak_gib'), '{}')} | "
                          f"{cell(found.get('evosax', {}).get('peak_gib'), '{}')} | "
                          f"{cell(mine.get('compile_s'), '{}')} |", flush=True)
                for label, result in found.items():
                    if "error" in result:
                        print(f"<!-- {env} {backend} {pop} {label} failed: {result['error'][-120:]!r} -->", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
