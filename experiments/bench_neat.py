"""Seconds per NEAT generation on CartPole: evojax_rl's compiled generation against neat-python 2.0.

Ours: ``make_generation`` + ``make_chunk`` (ask, every 500-step episode, tell in one XLA program), timed on a
second call after compilation, per population size. neat-python: the same settings written as its config
file, each genome's ``FeedForwardNetwork`` run on gymnasium's ``CartPole-v1`` for one episode, timed over
the same number of generations. Both use one episode per genome and argmax of the two outputs.

    python experiments/bench_neat.py --pops 150,1000 --generations 10 --neat-python

Figures go into experiments/RESULTS.md (NEAT section) with the device, versions and this command.
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time

import jax
import numpy as np

from evojax_rl import policies, solvers, tasks
from evojax_rl.evolve import make_chunk, make_generation

SETTINGS = dict(elitism=2, species_elitism=2, max_stagnation=20, conn_delete_prob=0.05, node_delete_prob=0.05,
                node_add_prob=0.2, conn_add_prob=0.3, initial_connection="full_direct")
MAX_NODES, MAX_CONNS = 16, 40


def ours(pop_size: int, generations: int) -> dict:
    task = tasks.make("cartpole")
    policy = policies.neat_network(task.obs_size, task.action_size, MAX_NODES, MAX_CONNS, head="argmax")
    solver = solvers.neat(pop_size, task.obs_size, task.action_size, max_nodes=MAX_NODES, max_conns=MAX_CONNS,
                          **SETTINGS)
    init, step = make_generation(task, policy, solver, normalize_obs=False)
    chunk = make_chunk(step, generations)
    key = jax.random.PRNGKey(0)
    carry = jax.jit(init)(key)
    began = time.perf_counter()
    carry, metrics = chunk(carry, key)
    jax.block_until_ready(metrics)
    first = time.perf_counter() - began
    began = time.perf_counter()
    carry, metrics = chunk(carry, key)
    jax.block_until_ready(metrics)
    seconds = time.perf_counter() - began
    return {"impl": "evojax_rl", "pop_size": pop_size, "generations": generations,
            "seconds_per_generation": seconds / generations, "compile_and_first_chunk_s": first,
            "max_return_last": float(np.asarray(metrics.max_return)[-1]), "device": str(jax.devices()[0])}


NEAT_PYTHON_CONFIG = """
[NEAT]
fitness_criterion = max
fitness_threshold = 1000000
no_fitness_termination = True
pop_size = {pop_size}
reset_on_extinction = True

[DefaultGenome]
activation_default = sigmoid
activation_mutate_rate = 0.0
activation_options = sigmoid
aggregation_default = sum
aggregation_mutate_rate = 0.0
aggregation_options = sum
bias_init_mean = 0.0
bias_init_stdev = 1.0
bias_max_value = 30.0
bias_min_value = -30.0
bias_mutate_power = 0.5
bias_mutate_rate = 0.7
bias_replace_rate = 0.1
compatibility_disjoint_coefficient = 1.0
compatibility_weight_coefficient = 0.5
conn_add_prob = 0.3
conn_delete_prob = 0.05
enabled_default = True
enabled_mutate_rate = 0.01
feed_forward = True
initial_connection = full_direct
node_add_prob = 0.2
node_delete_prob = 0.05
num_hidden = 0
num_inputs = 4
num_outputs = 2
response_init_mean = 1.0
response_init_stdev = 0.0
response_max_value = 30.0
response_min_value = -30.0
response_mutate_power = 0.0
response_mutate_rate = 0.0
response_replace_rate = 0.0
weight_init_mean = 0.0
weight_init_stdev = 1.0
weight_max_value = 30
weight_min_value = -30
weight_mutate_power = 0.5
weight_mutate_rate = 0.8
weight_replace_rate = 0.1

[DefaultSpeciesSet]
compatibility_threshold = 3.0

[DefaultStagnation]
species_fitness_func = max
max_stagnation = 20
species_elitism = 2

[DefaultReproduction]
elitism = 2
survival_threshold = 0.2
"""


def neat_python(pop_size: int, generations: int) -> dict:
    import gymnasium
    import neat

    with tempfile.TemporaryDirectory() as folder:
        path = os.path.join(folder, "cartpole.ini")
        with open(path, "w") as handle:
            handle.write(NEAT_PYTHON_CONFIG.format(pop_size=pop_size))
        config = neat.Config(neat.DefaultGenome, neat.DefaultReproduction, neat.DefaultSpeciesSet,
                             neat.DefaultStagnation, path)
    env = gymnasium.make("CartPole-v1")
    episode = [0]

    def evaluate(genomes, config):
        for _, genome in genomes:
            network = neat.nn.FeedForwardNetwork.create(genome, config)
            obs, _ = env.reset(seed=episode[0])
            episode[0] += 1
            total, done = 0.0, False
            while not done:
                action = int(np.argmax(network.activate(obs)))
                obs, reward, terminated, truncated, _ = env.step(action)
                total += reward
                done = terminated or truncated
            genome.fitness = total

    population = neat.Population(config)
    began = time.perf_counter()
    winner = population.run(evaluate, generations)
    seconds = time.perf_counter() - began
    return {"impl": "neat-python " + getattr(neat, "__version__", "?"), "pop_size": pop_size,
            "generations": generations, "seconds_per_generation": seconds / generations,
            "max_return_last": float(winner.fitness)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--pops", default="150,1000", help="comma-separated population sizes (default 150,1000)")
    parser.add_argument("--generations", type=int, default=10, help="generations timed (default 10)")
    parser.add_argument("--neat-python", action="store_true", help="also time neat-python at the first pop size")
    args = parser.parse_args()
    pops = [int(p) for p in args.pops.split(",")]
    for pop_size in pops:
        print(json.dumps(ours(pop_size, args.generations)), flush=True)
    if args.neat_python:
        print(json.dumps(neat_python(pops[0], args.generations)), flush=True)


if __name__ == "__main__":
    main()
