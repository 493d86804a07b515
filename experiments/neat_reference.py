"""neat-python as the behavioural reference of our NEAT: the same config file and task on both sides, seed by seed.

    python experiments/neat_reference.py xor [--config experiments/configs/xor_neat_python.ini] [--seeds 20]
    python experiments/neat_reference.py cartpole [--config experiments/configs/cartpole_neat.ini] [--seeds 20]

``xor``: generations until the population's best genome has output error < 0.1 on all four cases (the
criterion of ``experiments/neat_xor_sweep.py``; generation 1 is the initial population), fitness ``4 - sum
squared error`` on both sides, and the species count of generation 51 (index 50). neat-python runs every
seed for all ``--generations`` (``no_fitness_termination``), ours vmaps the seeds in one program.

``cartpole``: generations until a genome's episode return reaches ``--target`` (default 475; one episode per
genome and generation, 500 steps): neat-python on Gymnasium's ``CartPole-v1``, ours on evojax_rl's
``cartpole`` (the same dynamics, 500 steps, observation normalisation off so that both networks see raw
observations), argmax over the two output nodes on both sides.

Prints one JSON line per side with every seed's generation (-1: not within ``--generations``), the solved
count, the median, and the species counts; then a Markdown table of both sides.
"""

from __future__ import annotations

import argparse
import json
import os
import random
import statistics
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
XOR_INPUTS = ((0.0, 0.0), (0.0, 1.0), (1.0, 0.0), (1.0, 1.0))
XOR_TARGETS = (0.0, 1.0, 1.0, 0.0)


def neat_python_config(path: str, *, no_termination: bool, pop_size: int | None = None):
    """``neat.Config`` of the file at ``path``, run to its generation limit when ``no_termination``, with
    ``pop_size`` replaced when given."""
    import configparser
    import tempfile

    import neat

    parser = configparser.ConfigParser()
    parser.read(path)
    if no_termination:
        parser.set("NEAT", "no_fitness_termination", "True")
    if pop_size is not None:
        parser.set("NEAT", "pop_size", str(pop_size))
    with tempfile.TemporaryDirectory() as folder:
        copy = os.path.join(folder, "config.ini")
        with open(copy, "w") as handle:
            parser.write(handle)
        return neat.Config(neat.DefaultGenome, neat.DefaultReproduction, neat.DefaultSpeciesSet,
                           neat.DefaultStagnation, copy)


class _Species:
    """A neat-python reporter that keeps the species count of every evaluated generation."""

    def __init__(self):
        self.counts: list[int] = []

    def post_evaluate(self, config, population, species, best_genome):
        self.counts.append(len(species.species))

    def __getattr__(self, name):          # every other reporter hook: nothing to do
        return lambda *args, **kwargs: None


def neat_python_xor(path: str, seeds: int, generations: int) -> dict:
    import neat

    config = neat_python_config(path, no_termination=True)
    first, species_at_50, began = [], [], time.perf_counter()
    for seed in range(seeds):
        solved_at = [-1]
        generation = [0]

        def evaluate(genomes, config):
            generation[0] += 1
            for _, genome in genomes:
                network = neat.nn.FeedForwardNetwork.create(genome, config)
                outputs = [network.activate(x)[0] for x in XOR_INPUTS]
                genome.fitness = 4.0 - sum((o - t) ** 2 for o, t in zip(outputs, XOR_TARGETS))
                if solved_at[0] < 0 and max(abs(o - t) for o, t in zip(outputs, XOR_TARGETS)) < 0.1:
                    solved_at[0] = generation[0]

        population = neat.Population(config, seed=seed)
        counts = _Species()
        population.add_reporter(counts)
        try:
            population.run(evaluate, generations)
        except neat.CompleteExtinctionException:
            pass
        first.append(solved_at[0])
        species_at_50.append(counts.counts[50] if len(counts.counts) > 50 else 0)
    return _summary("neat-python " + neat.__version__, first, species_at_50, time.perf_counter() - began)


def ours_xor(path: str, seeds: int, generations: int) -> dict:
    sys.path.insert(0, HERE)
    import neat_xor_sweep

    from evojax_rl.solvers.neat_config import from_neat_python_config

    config = from_neat_python_config(path)
    if (config.pop_size, config.num_inputs, config.num_outputs) != (150, 2, 1):
        raise SystemExit(f"{path}: the XOR comparison runs pop 150 with 2 inputs and 1 output")
    row = neat_xor_sweep.run_variant("ours", config.settings, seeds=seeds, generations=generations)
    return _summary("evojax_rl", row["generations"], row["species_at_50"], row["wall_s"])


def neat_python_cartpole(path: str, seeds: int, generations: int, target: float) -> dict:
    import gymnasium
    import neat

    config = neat_python_config(path, no_termination=True)
    env = gymnasium.make("CartPole-v1")
    first, species_now, began = [], [], time.perf_counter()
    for seed in range(seeds):
        solved_at, generation, episode = [-1], [0], [seed * 1_000_000]

        def evaluate(genomes, config):
            generation[0] += 1
            for _, genome in genomes:
                total, _ = neat_python_episode(env, neat.nn.FeedForwardNetwork.create(genome, config), episode[0])
                episode[0] += 1
                genome.fitness = total
                if solved_at[0] < 0 and total >= target:
                    solved_at[0] = generation[0]
            if solved_at[0] > 0:
                raise _Solved

        population = neat.Population(config, seed=seed)
        try:
            population.run(evaluate, generations)
        except (_Solved, neat.CompleteExtinctionException):
            pass
        first.append(solved_at[0])
        # The species of the population evaluated last (a solve ends the run inside its evaluation, before the
        # reporter hears of it).
        species_now.append(len(population.species.species))
    return _summary("neat-python " + neat.__version__, first, species_now, time.perf_counter() - began,
                    species_label="species when solved or at the end")


def neat_python_episode(env, network, seed: int) -> tuple[float, int]:
    """``(return, steps)`` of one episode of a Gymnasium ``env`` reset with ``seed``, acting with the argmax of
    a neat-python network's outputs."""
    obs, _ = env.reset(seed=seed)
    total, steps, done = 0.0, 0, False
    while not done:
        obs, reward, terminated, truncated, _ = env.step(int(np.argmax(network.activate(obs))))
        total += reward
        steps += 1
        done = terminated or truncated
    return total, steps


class _Solved(Exception):
    pass


def ours_cartpole(path: str, seeds: int, generations: int, target: float, max_nodes: int, max_conns: int) -> dict:
    import jax
    import jax.numpy as jnp

    from evojax_rl import normalize, policies, tasks
    from evojax_rl.rollout import make_rollout
    from evojax_rl.solvers.neat_config import from_neat_python_config

    config = from_neat_python_config(path)
    task = tasks.make("cartpole")
    policy = policies.neat_network(**config.policy_kwargs(), max_nodes=max_nodes, max_conns=max_conns,
                                   head="argmax")
    solver = config.solver(max_nodes=max_nodes, max_conns=max_conns)
    episodes = make_rollout(task, policy, normalize_obs=False, episode_length=500)
    obs_norm, reward_norm = normalize.init((task.obs_size,)), normalize.init(())

    def evaluate(population, key):
        reset_keys, policy_keys = jnp.split(jax.random.split(key, 2 * solver.pop_size), 2)
        return episodes(population, reset_keys, policy_keys, obs_norm, reward_norm).total_return

    def generation(state, key):
        ask_key, eval_key = jax.random.split(key)
        population, state = solver.ask(ask_key, state)
        returns = evaluate(population, eval_key)
        state = solver.tell(state, population, returns)
        return state, (jnp.max(returns), jnp.sum(state.species_alive))

    def run(key):
        state = solver.init(key, policy.init(key, task.obs_size, task.action_size))
        keys = jax.vmap(lambda g: jax.random.fold_in(key, g))(jnp.arange(generations))
        return jax.lax.scan(generation, state, keys)[1]

    began = time.perf_counter()
    best, species = jax.jit(jax.vmap(run))(jax.vmap(jax.random.PRNGKey)(jnp.arange(seeds)))
    best, species = np.asarray(best), np.asarray(species)
    solved = best >= target
    first = np.where(solved.any(axis=1), solved.argmax(axis=1) + 1, -1)
    at = np.where(first > 0, first - 1, generations - 1)
    return _summary("evojax_rl", first.tolist(), species[np.arange(seeds), at].tolist(),
                    time.perf_counter() - began, species_label="species when solved or at the end")


def _summary(side: str, first: list[int], species: list[int], wall_s: float, *,
             species_label: str = "species at generation 51") -> dict:
    done = [g for g in first if g > 0]
    return {"side": side, "solved": len(done), "seeds": len(first),
            "median": statistics.median(done) if done else None,
            "mean": round(statistics.fmean(done), 1) if done else None,
            "generations": first, "species": species, "species_label": species_label,
            "species_median": statistics.median(species) if species else None, "wall_s": round(wall_s, 1)}


def table(rows: list[dict], generations: int) -> str:
    lines = [f"| side | solved <= {generations} gen | median generations | mean | {rows[0]['species_label']} "
             "(median, range) | wall s |", "| --- | ---: | ---: | ---: | --- | ---: |"]
    for row in rows:
        species = row["species"]
        lines.append(f"| {row['side']} | {row['solved']} / {row['seeds']} | {row['median']} | {row['mean']} | "
                     f"{row['species_median']} ({min(species)}-{max(species)}) | {row['wall_s']} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("task", choices=("xor", "cartpole"))
    parser.add_argument("--config", help="neat-python config file (default: experiments/configs/"
                        "xor_neat_python.ini or cartpole_neat.ini)")
    parser.add_argument("--seeds", type=int, default=20, help="seeds 0 .. N-1 (default 20)")
    parser.add_argument("--generations", type=int, default=None,
                        help="generations per seed (default 100 for xor, 50 for cartpole)")
    parser.add_argument("--target", type=float, default=475.0, help="cartpole: the return that counts as "
                        "solved (default 475)")
    parser.add_argument("--sides", default="neat-python,ours", help="comma list of neat-python, ours")
    parser.add_argument("--max-nodes", type=int, default=16, help="cartpole, ours: node rows (default 16)")
    parser.add_argument("--max-conns", type=int, default=40, help="cartpole, ours: connection rows (default 40)")
    parser.add_argument("--json", help="also write the rows here")
    args = parser.parse_args(argv)
    sides = [s.strip() for s in args.sides.split(",") if s.strip()]
    unknown = [s for s in sides if s not in ("neat-python", "ours")]
    if unknown or not sides:
        parser.error(f"--sides: unknown side(s) {unknown}: choose from neat-python, ours")
    if args.seeds < 1:
        parser.error(f"--seeds must be >= 1, got {args.seeds}")
    config = args.config or os.path.join(HERE, "configs", "xor_neat_python.ini" if args.task == "xor"
                                         else "cartpole_neat.ini")
    generations = args.generations or (100 if args.task == "xor" else 50)
    random.seed(0)
    rows = []
    for side in sides:
        if args.task == "xor":
            row = (neat_python_xor if side == "neat-python" else ours_xor)(config, args.seeds, generations)
        elif side == "neat-python":
            row = neat_python_cartpole(config, args.seeds, generations, args.target)
        else:
            row = ours_cartpole(config, args.seeds, generations, args.target, args.max_nodes, args.max_conns)
        print(json.dumps(row), flush=True)
        rows.append(row)
    print(table(rows, generations))
    if args.json:
        with open(args.json, "w") as handle:
            json.dump(rows, handle, indent=1)


if __name__ == "__main__":
    main()
