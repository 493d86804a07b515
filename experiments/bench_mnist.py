#!/usr/bin/env python
"""Wall time of the MNIST-the-hard-way rows beside evosax 0.3.2's same algorithms, on the same network and data.

    PYTHONPATH=. python experiments/bench_mnist.py --dataset digits --network mlp --hidden 32 --pop-size 64 \\
        --batch-size 128 --solvers openai_es,pepg,snes,sep_cma_es,simple_ga,cma_es --json runs/bench_mnist.json
    PYTHONPATH=. python experiments/bench_mnist.py --dataset mnist_10k --data-dir .mnist --network conv \\
        --solvers openai_es,pepg,snes,sep_cma_es,simple_ga --generations 5

evosax's own MNIST example reads the data through torchvision (a download) and builds its own network, so it
cannot run offline beside ours; what is comparable is the solver on the same fitness. Both sides here
evaluate one function of a flat parameter vector: the network of ``experiments/mnist_hard_way.py``
(``--network``, the same ``policies`` code on both sides, unravelled with ``jax.flatten_util.ravel_pytree``)
on one minibatch of ``--batch-size`` training examples held on the device, fitness the minibatch's mean
negative log-likelihood (minimised; ours is told its negation). A generation is ask, ``jax.vmap`` of that
function over the population, tell; ``--generations`` of them run in one ``lax.scan`` per compiled call. The
timing machinery is ``bench_solvers``' (AOT compile outside the timed region, every repeat from the same warmed
state, repeats of the two sides interleaved, no trace or compile allowed inside a timed call, every repeat
printed). Hyperparameters: ours the table's (``mnist_hard_way.solver_for``, sigma ``--sigma``); evosax's class
and settings those of ``bench_solvers.SPECS`` (what a generation costs does not depend on the values).
The table's own runs draw a fresh minibatch per generation inside the compiled generation; that gather is the
same for every row and is not in this benchmark.

Prints one line per repeat and a table: milliseconds per generation (fastest repeat), evosax / ours (> 1: ours
is faster). ``--json`` writes every repeat.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import jax
import jax.numpy as jnp
from jax.flatten_util import ravel_pytree

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import bench_solvers  # noqa: E402
import mnist_hard_way  # noqa: E402

from evojax_rl import datasets  # noqa: E402
from evojax_rl.tasks.classification import classification  # noqa: E402

def minibatch_objective(dataset, network: str, hidden: tuple[int, ...], batch_size: int):
    """``(fn(x [n]) -> negative log-likelihood, x0 [n])`` of the table's network on one fixed minibatch."""
    task = classification(dataset, batch_size=batch_size)
    policy = mnist_hard_way.network(network, dataset, batch_size, hidden)
    params = policy.init(jax.random.PRNGKey(0), task.obs_size, task.action_size)
    x0, unravel = ravel_pytree(params)
    state = task.reset(jax.random.PRNGKey(1))

    def fn(x):
        network_params = unravel(x)
        action, _ = policy.apply(network_params, state.obs, policy.initial_carry(network_params), None)
        return -task.step(state, action).reward

    return fn, x0


def ours(name: str, pop: int, sigma: float, fn, dimension: int) -> bench_solvers.JaxProgram:
    solver = mnist_hard_way.solver_for(name, pop, sigma, dimension)

    def step(state, key):
        population, state = solver.ask(key, state)
        f = jax.vmap(fn)(population)
        return solver.tell(state, population, -f), jnp.min(f)

    return bench_solvers.JaxProgram(solver.init, step)


def evosax(name: str, pop: int, fn, x0) -> bench_solvers.JaxProgram:
    return bench_solvers.evosax_program(bench_solvers.SPECS[name], pop, fn, x0)


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--dataset", default="digits", choices=datasets.NAMES)
    parser.add_argument("--data-dir", default=None)
    parser.add_argument("--network", default="mlp", choices=("conv", "mlp"))
    parser.add_argument("--hidden", type=int, nargs="*", default=[32], help="MLP hidden sizes (default 32)")
    parser.add_argument("--solvers", default="openai_es,pepg,snes,sep_cma_es,simple_ga,cma_es")
    parser.add_argument("--pop-size", type=int, default=64)
    parser.add_argument("--batch-size", type=int, default=128)
    parser.add_argument("--sigma", type=float, default=0.05)
    parser.add_argument("--generations", type=int, default=20, help="generations per timed call (default 20)")
    parser.add_argument("--repeats", type=int, default=3, help="timed calls per side, >= 3 (default 3)")
    parser.add_argument("--json", help="write every repeat here")
    args = parser.parse_args(argv)
    names = [n for n in args.solvers.split(",") if n]
    unknown = [n for n in names if n not in mnist_hard_way.ROWS or n == "adam"]
    if unknown:
        parser.error(f"--solvers: unknown {', '.join(unknown)}; choose from "
                     f"{', '.join(r for r in mnist_hard_way.ROWS if r != 'adam')}")
    if args.repeats < bench_solvers.MIN_REPEATS:
        parser.error(f"--repeats must be >= {bench_solvers.MIN_REPEATS}, got {args.repeats}")
    dataset = datasets.load(args.dataset, data_dir=args.data_dir)
    fn, x0 = minibatch_objective(dataset, args.network, tuple(args.hidden), args.batch_size)
    header = {"dataset": dataset.name, "network": args.network, "parameters": int(x0.size),
              "pop_size": args.pop_size, "batch_size": args.batch_size, "generations_per_call": args.generations,
              "device": str(jax.devices()[0].device_kind), "jax": jax.__version__,
              "load_before": os.getloadavg(), "command": " ".join(sys.argv)}
    print(json.dumps(header), flush=True)
    key = jax.random.PRNGKey(0)
    rows = {}

    def write_json():
        # after every row, so that a run cut short (a device call's time limit) keeps the rows it finished
        if args.json:
            os.makedirs(os.path.dirname(os.path.abspath(args.json)), exist_ok=True)
            with open(args.json + ".tmp", "w") as handle:
                json.dump({"header": header, "rows": rows}, handle, indent=1)
            os.replace(args.json + ".tmp", args.json)

    for name in names:
        timers, compile_seconds = {}, {}
        for label, program in (("ours", ours(name, args.pop_size, args.sigma, fn, x0.size)),
                               ("evosax", evosax(name, args.pop_size, fn, x0))):
            carry = program.init(jax.random.PRNGKey(2), x0)
            compiled, compile_seconds[label] = bench_solvers.compile_scan(program, carry, key, args.generations)
            timers[label] = bench_solvers.jax_timer(compiled, carry, key, args.generations)
        seconds = bench_solvers.interleaved(timers, args.repeats, cell=name)
        per_generation = {label: min(values) / args.generations for label, values in seconds.items()}
        rows[name] = {"seconds": seconds, "compile_seconds": compile_seconds,
                      "ms_per_generation": {k: 1e3 * v for k, v in per_generation.items()},
                      "evosax_over_ours": per_generation["evosax"] / per_generation["ours"]}
        for label, values in seconds.items():
            print(f"{name} {label}: " + ", ".join(f"{v:.3f}" for v in values)
                  + f" s per {args.generations} generations (compile {compile_seconds[label]:.1f} s)", flush=True)
        write_json()
    header["load_after"] = os.getloadavg()
    print(f"| solver | ours ms/gen | evosax ms/gen | evosax / ours |  ({dataset.name}, {args.network}, "
          f"{x0.size} weights, pop {args.pop_size}, batch {args.batch_size})")
    print("| --- | ---: | ---: | ---: |")
    for name, row in rows.items():
        ms = row["ms_per_generation"]
        print(f"| {name} | {ms['ours']:.2f} | {ms['evosax']:.2f} | {row['evosax_over_ours']:.2f} |")
    print(f"load average before {header['load_before']}, after {header['load_after']}")
    write_json()
    return {"header": header, "rows": rows}


if __name__ == "__main__":
    began = time.perf_counter()
    main()
    print(f"total {time.perf_counter() - began:.0f} s")
