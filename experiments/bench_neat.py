"""Seconds per NEAT generation on CartPole: evojax_rl's compiled generation against neat-python 2.0.

Both sides read one neat-python config file (default ``experiments/configs/cartpole_neat.ini``, its
``pop_size`` replaced by each ``--pops`` entry), score every genome on one 500-step CartPole episode (argmax of
the two outputs, raw observations) and run the same generations from the same start: generations 1 .. G of a
fresh population, so that both time populations of the same age (a CartPole generation costs more as its
episodes get longer).

Ours: ``make_generation`` + ``make_chunk`` (ask, every episode with early exit, tell: one XLA program per
chunk of G generations), compiled ahead of the clock (``lower().compile()``); the timed calls run under
``compile_watch.no_compile``, so a trace or compilation inside them fails the row. Two chunks are timed,
generations 1 .. G and G + 1 .. 2G. neat-python: ``neat.Population.run`` with each genome's
``FeedForwardNetwork`` on gymnasium's ``CartPole-v1``, generations 1 .. G, timed as a whole.

    python experiments/bench_neat.py --pops 150,1000,10000 --generations 10 --neat-python-pops 150,1000

``--task swimmer`` times ours on brax's swimmer instead (8 observations, 2 continuous actions through a tanh
head, 1000-step episodes on brax's ``generalized`` pipeline, the only one brax's swimmer runs on and
TensorNEAT's) with
``experiments/configs/swimmer_neat.ini`` (TensorNEAT's brax examples' settings): the issue's TensorNEAT anchor,
brax Swimmer at pop 10,000 (its paper: 215.7 s on an RTX 4090 for its run), set beside ours' seconds per
generation. neat-python has no brax, so that task has no neat-python row.

Per row: seconds per generation, alive env steps per generation and per second, and (where both sides ran at
that population) neat-python's seconds per generation over ours. Ours' JSON rows also give the steps it
simulated (the batch runs in lockstep until its last episode ends, dead episodes included) and
``solver_seconds_per_generation``: ask and tell alone, scanned with a fitness that costs nothing, the share of a
generation that is not the episodes. Figures go into
experiments/RESULTS.md (NEAT section) with the device, versions and this command.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import jax
import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)

import compile_watch  # noqa: E402
from neat_reference import neat_python_config, neat_python_episode  # noqa: E402

from evojax_rl import policies, tasks  # noqa: E402
from evojax_rl.evolve import make_chunk, make_generation  # noqa: E402
from evojax_rl.solvers.neat_config import from_neat_python_config  # noqa: E402

CONFIG = os.path.join(HERE, "configs", "cartpole_neat.ini")
SWIMMER_CONFIG = os.path.join(HERE, "configs", "swimmer_neat.ini")
MAX_NODES, MAX_CONNS = 16, 40
# Per task: the padded genome's rows (inputs + outputs + room for hidden nodes; connections), the head, the
# episode length.
TASKS = {"cartpole": dict(max_nodes=MAX_NODES, max_conns=MAX_CONNS, head="argmax", episode_length=500),
         "swimmer": dict(max_nodes=8 + 2 + 20, max_conns=80, head="continuous", episode_length=1000)}


def make_task(name: str, backend: str):
    return tasks.make("cartpole") if name == "cartpole" else tasks.brax(name, backend=backend,
                                                                          episode_length=TASKS[name]["episode_length"])


def ours(config_path: str, pop_size: int, generations: int, block_size: int | None = None,
         rollout_mode: str = "batch", slots: int | None = None, task_name: str = "cartpole",
         backend: str = "generalized") -> dict:
    config = from_neat_python_config(config_path)
    task, sizes = make_task(task_name, backend), TASKS[task_name]
    rows_of = {"max_nodes": sizes["max_nodes"], "max_conns": sizes["max_conns"]}
    policy = policies.neat_network(**config.policy_kwargs(), **rows_of, head=sizes["head"])
    solver = config._replace(pop_size=pop_size).solver(**rows_of)
    init, step = make_generation(task, policy, solver, normalize_obs=False, episode_length=sizes["episode_length"],
                                 block_size=block_size, rollout_mode=rollout_mode, slots=slots)
    chunk = make_chunk(step, generations)
    key = jax.random.PRNGKey(0)
    began = time.perf_counter()
    carry = jax.block_until_ready(jax.jit(init)(key))
    compiled = chunk.lower(carry, key).compile()
    compile_s = time.perf_counter() - began
    rows = []
    for index in range(2):
        with compile_watch.no_compile(f"ours, pop {pop_size}, chunk {index + 1}"):
            began = time.perf_counter()
            carry, metrics = compiled(carry, key)
            jax.block_until_ready(metrics)
            seconds = time.perf_counter() - began
        steps = float(np.sum(np.asarray(metrics.env_steps)))
        simulated = float(np.sum(np.asarray(metrics.steps_simulated)))
        rows.append({"generations": f"{index * generations + 1}-{(index + 1) * generations}",
                     "seconds_per_generation": seconds / generations, "env_steps_per_generation": steps / generations,
                     "simulated_steps_per_generation": simulated / generations,
                     "steps_per_second": steps / seconds,
                     "max_return_last": float(np.asarray(metrics.max_return)[-1])})
    return {"impl": "evojax_rl", "task": task_name, "backend": backend if task_name != "cartpole" else "jax",
            "pop_size": pop_size, "block_size": block_size, "rollout_mode": rollout_mode,
            "slots": slots, "compile_s": round(compile_s, 1), "solver_seconds_per_generation":
            solver_seconds(solver, policy.init(key, task.obs_size, task.action_size), generations),
            "chunks": rows, "device": str(jax.devices()[0])}


def solver_seconds(solver, template, generations: int) -> float:
    """Seconds per generation of the solver alone: ``ask`` and ``tell`` scanned over ``generations`` with a
    fitness that costs nothing (the genome's summed connection weights), i.e. the generation's share that is
    not the episodes. The timed call is the second of two (the first from a fresh population, like ``ours``)."""
    def generation(state, key):
        population, state = solver.ask(key, state)
        fitness = jax.numpy.nansum(population["conns"][..., 3], axis=-1)
        return solver.tell(state, population, fitness), None

    def chunk(state, key):
        return jax.lax.scan(generation, state, jax.random.split(key, generations))[0]

    key = jax.random.PRNGKey(1)
    state = jax.block_until_ready(jax.jit(solver.init)(key, template))
    compiled = jax.jit(chunk).lower(state, key).compile()
    state = jax.block_until_ready(compiled(state, key))
    with compile_watch.no_compile("ours, solver alone"):
        began = time.perf_counter()
        jax.block_until_ready(compiled(state, key))
    return (time.perf_counter() - began) / generations


def neat_python(config_path: str, pop_size: int, generations: int) -> dict:
    import gymnasium
    import neat

    config = neat_python_config(config_path, no_termination=True, pop_size=pop_size)
    env = gymnasium.make("CartPole-v1")
    episode, steps = [0], [0]
    best = []

    def evaluate(genomes, config):
        top = -np.inf
        for _, genome in genomes:
            total, length = neat_python_episode(env, neat.nn.FeedForwardNetwork.create(genome, config), episode[0])
            episode[0] += 1
            steps[0] += length
            genome.fitness = total
            top = max(top, total)
        best.append(top)

    population = neat.Population(config, seed=0)
    began = time.perf_counter()
    population.run(evaluate, generations)
    seconds = time.perf_counter() - began
    return {"impl": "neat-python " + neat.__version__, "pop_size": pop_size,
            "chunks": [{"generations": f"1-{generations}", "seconds_per_generation": seconds / generations,
                        "env_steps_per_generation": steps[0] / generations, "steps_per_second": steps[0] / seconds,
                        "max_return_last": float(best[-1])}]}


def table(rows: list[dict]) -> str:
    reference = {row["pop_size"]: row["chunks"][0]["seconds_per_generation"]
                 for row in rows if row["impl"].startswith("neat-python")}
    lines = ["| side | pop | generations | s per generation | alive env steps per generation | simulated per alive | "
             "env steps/s | max return (last generation) | neat-python s / ours s | compile s | ask + tell alone s |",
             "| --- | ---: | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
    for row in rows:
        for chunk in row["chunks"]:
            ratio = ""
            if not row["impl"].startswith("neat-python") and row["pop_size"] in reference:
                ratio = f"{reference[row['pop_size']] / chunk['seconds_per_generation']:.1f}"
            side = row["impl"] + (f" ({row['rollout_mode']})" if row.get("rollout_mode", "batch") != "batch" else "")
            simulated = chunk.get("simulated_steps_per_generation")
            per_alive = f"{simulated / chunk['env_steps_per_generation']:.2f}" if simulated else ""
            alone = f"{row['solver_seconds_per_generation']:.4g}" if "solver_seconds_per_generation" in row else ""
            lines.append(f"| {side} | {row['pop_size']:,} | {chunk['generations']} | "
                         f"{chunk['seconds_per_generation']:.4g} | {chunk['env_steps_per_generation']:,.0f} | "
                         f"{per_alive} | {chunk['steps_per_second']:,.0f} | {chunk['max_return_last']:.0f} | {ratio} | "
                         f"{row.get('compile_s', '')} | {alone} |")
    return "\n".join(lines)


def _pops(text: str, flag: str, parser) -> list[int]:
    try:
        pops = [int(p) for p in text.split(",") if p.strip()]
    except ValueError:
        parser.error(f"{flag} must be a comma list of population sizes, got {text!r}")
    if any(p < 2 for p in pops):
        parser.error(f"{flag}: every population size must be >= 2, got {text!r}")
    return pops


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--pops", default="150,1000", help="ours: comma list of population sizes (default 150,1000)")
    parser.add_argument("--neat-python-pops", default="", help="neat-python: comma list of population sizes "
                        "(default none; e.g. 150,1000)")
    parser.add_argument("--generations", type=int, default=10, help="generations per timed chunk (default 10)")
    parser.add_argument("--config", default=None, help="neat-python config file both sides read (default "
                        "experiments/configs/cartpole_neat.ini; with --task swimmer, swimmer_neat.ini)")
    parser.add_argument("--task", default="cartpole", choices=tuple(TASKS), help="cartpole (default; against "
                        "neat-python) or swimmer (brax; ours only, the TensorNEAT anchor)")
    parser.add_argument("--block-size", type=int, default=None, help="ours: simulate the population in blocks of "
                        "this many episodes, each ending when its own episodes have (default: all at once)")
    parser.add_argument("--rollout-mode", default="batch", choices=("batch", "stream"),
                        help="ours: the rollout (stream: a pool of slots works through the episodes, so the steps "
                        "simulated track the alive ones; default batch)")
    parser.add_argument("--slots", type=int, default=None, help="ours, with --rollout-mode stream: the pool's size "
                        "(default: the streaming rollout's own rule)")
    parser.add_argument("--json", help="also write the rows here")
    args = parser.parse_args(argv)
    if args.generations < 1:
        parser.error(f"--generations must be >= 1, got {args.generations}")
    if args.task != "cartpole" and args.neat_python_pops:
        parser.error(f"--neat-python-pops: neat-python has no brax, so --task {args.task} has no neat-python row")
    config = args.config or (CONFIG if args.task == "cartpole" else SWIMMER_CONFIG)
    rows = []
    for pop_size in _pops(args.pops, "--pops", parser):
        rows.append(ours(config, pop_size, args.generations, args.block_size, args.rollout_mode, args.slots,
                         args.task))
        print(json.dumps(rows[-1]), flush=True)
    for pop_size in _pops(args.neat_python_pops, "--neat-python-pops", parser):
        rows.append(neat_python(config, pop_size, args.generations))
        print(json.dumps(rows[-1]), flush=True)
    print(table(rows))
    if args.json:
        with open(args.json, "w") as handle:
            json.dump(rows, handle, indent=1)


if __name__ == "__main__":
    main()
