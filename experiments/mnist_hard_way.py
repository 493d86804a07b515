"""MNIST "the hard way": the source's table of black-box solvers against back-propagation, re-made.

Every row trains the same network on the same task (:func:`evojax_rl.tasks.classification`: fitness the mean
log-likelihood of a minibatch shared by the whole population) and reports the centre's accuracy on the full
training and test splits, mean and spread over the seeds (vmapped in one compiled program), with the wall
time and the generations:

- ``adam``: the reference, optax's Adam on the gradient of the same minibatch loss, one step per generation;
- ``simple_ga``, ``cma_es`` (full covariance; skipped above ``--cma-max-dimension`` parameters, where its
  ``n x n`` eigendecomposition dominates, with the reason printed), ``sep_cma_es``, ``openai_es``, ``pepg``,
  ``snes``.

    python experiments/mnist_hard_way.py --dataset digits --generations 1000 --seeds 0 1 2 --out runs/digits
    python experiments/mnist_hard_way.py --dataset mnist_10k --data-dir ../shared/data/mnist --out runs/mnist10k
    python experiments/mnist_hard_way.py --dataset mnist --data-dir DIR     # the full 60k / 10k protocol

Writes ``table.json`` (every row, every seed, the learning curves) and, when matplotlib is installed,
``curves.png`` (test accuracy against generations) into ``--out``.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import optax

from evojax_rl import datasets, normalize, policies, solvers
from evojax_rl.evolve import evolve, make_evaluation
from evojax_rl.tasks.classification import classification, evaluation

ROWS = ("adam", "simple_ga", "cma_es", "sep_cma_es", "openai_es", "pepg", "snes")
# The source's table (Ha 2017, MNIST 60k / 10k, train / test %), for the comparison column
SOURCE = {"adam": (99.8, 98.9), "simple_ga": (82.1, 82.4), "cma_es": (98.4, 98.1), "openai_es": (96.0, 96.2),
          "pepg": (98.5, 98.0)}


def solver_for(name: str, pop_size: int, sigma: float, dimension: int):
    """The hyperparameters of every row, one place: a common initial sigma, each family's learning rates."""
    if name == "simple_ga":
        return solvers.simple_ga(pop_size=pop_size, sigma=sigma, sigma_decay=1.0, sigma_limit=sigma,
                                 elite_ratio=0.1, truncation_ratio=0.1)
    if name == "cma_es":
        return solvers.cma_es(pop_size=pop_size, sigma=sigma)
    if name == "sep_cma_es":
        return solvers.sep_cma_es(pop_size=pop_size, sigma=sigma)
    if name == "openai_es":
        return solvers.openai_es(pop_size=pop_size, sigma=sigma, sigma_decay=1.0, sigma_limit=sigma,
                                 learning_rate=0.01)
    if name == "pepg":
        return solvers.pepg(pop_size=pop_size, sigma=sigma, sigma_limit=0.001, learning_rate=0.01)
    if name == "snes":
        return solvers.snes(pop_size=pop_size, sigma=sigma)
    raise ValueError(f"unknown row {name!r}: choose from {', '.join(ROWS)}")


def network(name: str, data: datasets.Dataset, batch_size: int, hidden: tuple[int, ...]):
    if name == "conv":
        inner = policies.conv(input_shape=data.image_shape)
    else:
        inner = policies.mlp(hidden, activation="relu", head="identity")
    return policies.batched(inner, batch_size=batch_size)


def adam_row(task, policy, seeds, generations, eval_every, learning_rate, scorers):
    """Back-propagation through the same task: loss = -(the step's reward) on the minibatch of each key."""
    optimizer = optax.adam(learning_rate)

    def loss(params, key):
        state = task.reset(key)
        action, _ = policy.apply(params, state.obs, (), None)
        return -task.step(state, action).reward

    def train(seed):
        run_key = jax.random.PRNGKey(seed)
        params = policy.init(jax.random.fold_in(run_key, 1), task.obs_size, task.action_size)

        def body(carry, step):
            params, opt_state = carry
            grads = jax.grad(loss)(params, jax.random.fold_in(run_key, step))
            updates, opt_state = optimizer.update(grads, opt_state, params)
            return (optax.apply_updates(params, updates), opt_state), None

        def chunk(params_state, start):
            return jax.lax.scan(body, params_state, start + jnp.arange(eval_every))[0]

        return params, optimizer.init(params), chunk

    chunk_fn = jax.jit(jax.vmap(lambda c, s: train(0)[2](c, s), in_axes=(0, None)))
    starts = [train(s)[:2] for s in seeds]
    carry = jax.tree_util.tree_map(lambda *leaves: jnp.stack(leaves), *starts)
    curve, began = [], time.perf_counter()
    for done in range(eval_every, generations + 1, eval_every):
        carry = chunk_fn(carry, jnp.int32(done - eval_every))
        curve.append((done, *[np.asarray(score(carry[0])) for score in scorers]))
    jax.block_until_ready(carry)
    return curve, time.perf_counter() - began


def evolution_row(task, policy, solver, seeds, generations, eval_every, scorers):
    """The row's seeds vmapped in one program (CMA-ES too: its lazy eigendecomposition stays a branch under
    ``vmap``, see :mod:`evojax_rl.solvers.branch`)."""
    settings = dict(generations=generations, eval_every=eval_every, eval_episodes=1, common_random_numbers=True,
                    normalize_obs=False)
    curve = []

    def record(report):
        center = jax.vmap(solver.center)(report["carry"].solver_state)
        curve.append((report["generation"], *[np.asarray(score(center)) for score in scorers]))

    result = evolve(task, policy, solver, seeds=list(seeds), callback=record, **settings)
    return curve, result.wall_seconds


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--dataset", default="digits", choices=datasets.NAMES)
    parser.add_argument("--data-dir", default=None)
    parser.add_argument("--network", default="conv", choices=("conv", "mlp"))
    parser.add_argument("--hidden", type=int, nargs="*", default=[32], help="MLP hidden sizes")
    parser.add_argument("--rows", nargs="*", default=list(ROWS), choices=ROWS)
    parser.add_argument("--generations", type=int, default=1000)
    parser.add_argument("--eval-every", type=int, default=100)
    parser.add_argument("--pop-size", type=int, default=128)
    parser.add_argument("--batch-size", type=int, default=256)
    parser.add_argument("--sigma", type=float, default=0.05)
    parser.add_argument("--adam-learning-rate", type=float, default=1e-3)
    parser.add_argument("--cma-max-dimension", type=int, default=5000)
    parser.add_argument("--seeds", type=int, nargs="*", default=[0, 1, 2])
    parser.add_argument("--out", default="runs/mnist_hard_way")
    args = parser.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)

    data = datasets.load(args.dataset, data_dir=args.data_dir)
    task = classification(data, batch_size=args.batch_size)
    policy = network(args.network, data, args.batch_size, tuple(args.hidden))
    dimension = sum(leaf.size for leaf in jax.tree_util.tree_leaves(
        policy.init(jax.random.PRNGKey(0), task.obs_size, task.action_size)))
    stats = normalize.init((task.obs_size,))
    scorers = []
    for split in ("train", "test"):
        full_pass = make_evaluation(evaluation(data, batch_size=args.batch_size, split=split), policy, episodes=1,
                                    normalize_obs=False)
        scorers.append(jax.jit(jax.vmap(lambda params, f=full_pass: f(params, stats, jax.random.PRNGKey(0))[0])))
    header = {"dataset": data.name, "train_examples": int(data.train_labels.size),
              "test_examples": int(data.test_labels.size), "network": args.network, "parameters": int(dimension),
              "pop_size": args.pop_size, "batch_size": args.batch_size, "generations": args.generations,
              "sigma": args.sigma, "seeds": args.seeds, "device": str(jax.devices()[0].device_kind),
              "jax": jax.__version__, "command": " ".join(sys.argv)}
    print(json.dumps(header), flush=True)
    rows = {}
    for name in args.rows:
        if name == "cma_es" and dimension > args.cma_max_dimension:
            print(f"{name}: skipped, {dimension} parameters > --cma-max-dimension {args.cma_max_dimension} (a full "
                  f"{dimension}x{dimension} covariance and its eigendecomposition; sep_cma_es is the row)", flush=True)
            continue
        if name == "adam":
            curve, wall = adam_row(task, policy, args.seeds, args.generations, args.eval_every,
                                   args.adam_learning_rate, scorers)
        else:
            solver = solver_for(name, args.pop_size, args.sigma, dimension)
            curve, wall = evolution_row(task, policy, solver, args.seeds, args.generations, args.eval_every, scorers)
        train, test = 100 * curve[-1][1], 100 * curve[-1][2]
        rows[name] = {"train": train.tolist(), "test": test.tolist(), "wall_seconds": wall,
                      "curve": [[g, (100 * a).tolist(), (100 * b).tolist()] for g, a, b in curve]}
        print(f"{name:10s} train {train.mean():5.1f} +- {train.std():4.1f}  test {test.mean():5.1f} +- "
              f"{test.std():4.1f}  wall {wall:7.1f} s ({len(args.seeds)} seeds vmapped, compile included)",
              flush=True)
        # after every row, so that a run stopped part-way keeps the rows it finished
        (out / "table.json").write_text(json.dumps({"header": header, "rows": rows}, indent=1))
    print("| row | train % | test % | source (60k/10k) train / test % | wall s |")
    print("| --- | --- | --- | --- | --- |")
    for name, row in rows.items():
        source = "/".join(f"{v:.1f}" for v in SOURCE.get(name, ())) or "-"
        train, test = np.array(row["train"]), np.array(row["test"])
        print(f"| {name} | {train.mean():.1f} ± {train.std():.1f} | {test.mean():.1f} ± {test.std():.1f} | "
              f"{source} | {row['wall_seconds']:.0f} |")
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        print("matplotlib is not installed: no curves.png")
        return
    figure, axis = plt.subplots(figsize=(7, 4.5))
    for name, row in rows.items():
        generations = [point[0] for point in row["curve"]]
        axis.plot(generations, [np.mean(point[2]) for point in row["curve"]], label=name)
    axis.set(xlabel="generation (Adam: step)", ylabel="test accuracy of the centre, %",
             title=f"{data.name}, {args.network} ({dimension} weights), mean of {len(args.seeds)} seeds")
    axis.set_ylim(max(0, math.floor(min(np.mean(r["curve"][0][2]) for r in rows.values()) / 10) * 10), 100)
    axis.legend()
    axis.grid(alpha=0.3)
    figure.tight_layout()
    figure.savefig(out / "curves.png", dpi=120)


if __name__ == "__main__":
    main()
