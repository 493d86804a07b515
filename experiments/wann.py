"""Weight agnostic networks: the WANN columns of Gaier & Ha (2019), table 1 (control) and its MNIST table.

    PYTHONPATH=. python experiments/wann.py [--task cartpole_swingup] [--seeds 0 1 2] [--pop 64] \\
        [--generations 64] [--tune-generations 40] [--out runs/wann-swingup]
    PYTHONPATH=. python experiments/wann.py --task classification:digits --out runs/wann-digits
    PYTHONPATH=. python experiments/wann.py --task gymnasium:BipedalWalker-v3 --workers 16 --out runs/wann-biped

``--task`` (default ``cartpole_swingup``) is a control task (any name of :func:`evojax_rl.tasks.make` with
continuous actions: ``cartpole_swingup``, ``gymnasium:BipedalWalker-v3`` through the host Gymnasium task) or
``classification:<dataset>`` (``digits`` here; ``mnist`` with ``--data-dir``, the source's MNIST row).

Per seed (all seeds' searches run vmapped in one compiled program):

1. Search: :func:`evojax_rl.solvers.wann` (the authors' settings, ``p/default_wan.json``, except the budget:
   ``--pop`` genomes for ``--generations`` generations, one episode per genome and shared weight (a control
   task: ``--episode-length`` steps, default the task's own; the authors ran 128 genomes for 2048 generations
   with 4 episodes each), or one minibatch of ``--batch-size`` training examples shared by the population
   (classification: fitness the minibatch's mean log-likelihood, softmax over the outputs)) through
   :func:`evojax_rl.evolve`, raw observations (the source normalises nothing), policy
   :func:`evojax_rl.policies.wann_network` (bias pin; ``tanh`` head for control, the source's output
   activation; identity logits for classification); hidden activations ``--activations wann`` (default: the
   authors' definitions, ``sin(pi z)``, ``exp(-z^2 / 2)``, ``tanh(z)``, ...) or ``neat-python`` (its steeper
   ``sin(5 z)``, ``exp(-5 z^2)``, ``tanh(2.5 z)``, ...).
2. Champion: the ``--finalists`` genomes of the last generation with the highest mean fitness, each scored
   again at the six shared weights (control: on ``--select-episodes`` episodes; classification: training
   accuracy, a full pass); the best mean wins (the source re-evaluates its elite over ``bestReps`` episodes).
3. The table's columns. Control, each on ``--eval-episodes`` fresh episodes (mean ± std over the episodes):
   *random shared weight*: one weight drawn from U(-2, 2) per episode; *tuned shared weight*: the best of
   ``--grid`` weights evenly spaced on [-2, 2] (each scored on ``--select-episodes`` common episodes,
   :func:`evojax_rl.solvers.wann.tune_shared_weight`); *tuned weights*: every enabled connection's weight
   tuned by CMA-ES from the tuned shared weight (``--tune-pop`` candidates, sigma ``--tune-sigma``,
   ``--tune-generations`` generations, ``--tune-episodes`` episodes each;
   :func:`evojax_rl.solvers.wann.tune_weights`; the source used population-based REINFORCE).
   Classification, all on the test split: *random weight* the accuracy at ``--eval-episodes`` weights drawn
   from U(-2, 2) (mean ± std over the weights); *ensemble of weights* the class with the highest mean softmax
   over the six search weights; *tuned weight* the grid's best weight by training accuracy; *trained
   weights* CMA-ES as above on training minibatches (fitness the log-likelihood).

Prints the table beside the source's; with ``--out`` writes ``result.json``, ``champion_seed<s>.png`` (the
champion's network with its activations, :mod:`evojax_rl.neat_draw`) and ``weight_sweep.png`` (the champions'
score against the shared weight, the six search weights marked). The fixed-topology baseline (``--no-fixed``
skips it) is the swing-up row's ``layers=[5, 5]`` of tanh nodes (the set's tanh); it runs for ``cartpole_swingup``
only.
"""

from __future__ import annotations

import argparse
import importlib
import json
import os
import time
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

import evojax_rl
from evojax_rl import datasets, normalize, policies, solvers, tasks
from evojax_rl.rollout import make_rollout
from evojax_rl.solvers import neat_genome as genes
from evojax_rl.tasks.classification import classification

wann_lib = importlib.import_module("evojax_rl.solvers.wann")   # (solvers.wann is the factory)

# Gaier & Ha (2019), table 1, cart-pole swing-up, WANN: random shared weight, tuned shared weight, tuned weights.
SOURCE = {"random_shared": (515, 58), "tuned_shared": (723, 16), "tuned_weights": (932, 6)}
# The same row's fixed topology (two hidden layers of 5, the source's layers=[5, 5]).
FIXED_SOURCE = {"random_shared": "7 ± 2", "tuned_shared": "8 ± 1", "tuned_weights": "918 ± 7"}
# Table 1's bipedal walker row, and the MNIST table (sec. 4.2: test accuracy %, 16 x 16 MNIST).
BIPED_SOURCE = {"random_shared": (51, 108), "tuned_shared": (261, 58), "tuned_weights": (332, 1)}
MNIST_SOURCE = {"random_shared": (82.0, 18.7), "ensemble": (91.6, None), "tuned_shared": (91.9, None),
                "tuned_weights": (94.2, None)}
CONTROL_COLUMNS = ("random_shared", "tuned_shared", "tuned_weights")
CLASSIFICATION_COLUMNS = ("random_shared", "ensemble", "tuned_shared", "tuned_weights")
INPUT_NAMES = ["x", "x_dot", "cos θ", "sin θ", "θ_dot", "bias"]
EPISODE_LENGTH = 1000


class Problem(NamedTuple):
    """What the search and the columns need of one ``--task``."""

    name: str
    task: Any                  # the search's task
    policy: Any                # the search's policy (classification: ``batched(inner)``)
    solver: Any
    inner: Any                 # the one-example WANN policy
    num_outputs: int
    episode_length: int        # control: steps per episode; classification: 1
    data: Any = None           # classification: the Dataset
    source: dict | None = None
    activations: tuple = genes.WANN_ACTIVATIONS   # the hidden activation set (ACTIVATION_SETS)


# --activations: the authors' definitions (their code's ann.py) or neat-python's steeper ones.
ACTIVATION_SETS = {"wann": genes.WANN_ACTIVATIONS, "neat-python": genes.WANN_ACTIVATIONS_NEAT_PYTHON}


def build(pop: int, *, max_hidden: int = 24, task_name: str = "cartpole_swingup", batch_size: int = 128,
          data_dir: str | None = None, workers: int | None = None, episode_length: int | None = None,
          activations: str = "wann"):
    """``(task, policy, solver)`` of the swing-up with room for ``max_hidden`` hidden nodes, three connections
    each; :func:`build_problem` for any ``--task``."""
    problem = build_problem(pop, max_hidden=max_hidden, task_name=task_name, batch_size=batch_size,
                            data_dir=data_dir, workers=workers, episode_length=episode_length,
                            activations=activations)
    return problem.task, problem.policy, problem.solver


def build_problem(pop: int, *, max_hidden: int = 24, task_name: str = "cartpole_swingup", batch_size: int = 128,
                  data_dir: str | None = None, workers: int | None = None,
                  episode_length: int | None = None, activations: str = "wann") -> Problem:
    if activations not in ACTIVATION_SETS:
        raise ValueError(f"activations must be one of {', '.join(map(repr, ACTIVATION_SETS))}, got {activations!r}")
    activation_set = ACTIVATION_SETS[activations]
    if task_name.startswith("classification:"):
        data = datasets.load(task_name.split(":", 1)[1], data_dir=data_dir)
        task = classification(data, batch_size=batch_size)
        inputs, outputs = task.obs_size // batch_size, int(data.num_classes)
        head = "identity"
    else:
        task = tasks.make(task_name, **({"workers": workers} if task_name.startswith("gymnasium:") and workers
                                        else {}))
        if task.discrete:
            raise ValueError(f"--task {task_name!r} has discrete actions; WANN's control rows take a continuous "
                             "task (cartpole_swingup, gymnasium:BipedalWalker-v3) or classification:<dataset>")
        inputs, outputs, head, data = task.obs_size, task.action_size, "continuous", None
    pins = inputs + 1
    max_nodes, max_conns = pins + outputs + max_hidden, pins * outputs + 3 * max_hidden
    inner = policies.wann_network(inputs, outputs, max_nodes, max_conns, head=head, activations=activation_set)
    policy = policies.batched(inner, batch_size) if data is not None else inner
    solver = solvers.wann(pop, inputs, outputs, max_nodes=max_nodes, max_conns=max_conns,
                          activation_options=activation_set)
    source = {"cartpole_swingup": SOURCE, "gymnasium:BipedalWalker-v3": BIPED_SOURCE}.get(task_name)
    if data is not None:
        source = MNIST_SOURCE
        length = 1
    else:
        length = int(episode_length or (EPISODE_LENGTH if task_name == "cartpole_swingup" else task.episode_length))
    return Problem(task_name, task, policy, solver, inner, outputs, length, data, source, activation_set)


def make_returns(task, policy, episode_length: int = EPISODE_LENGTH):
    """``returns(members, reset_keys) -> [M]``: one episode of each member (raw observations), jitted where the
    task is JAX (a host task's episodes run in its worker processes)."""
    run = make_rollout(task, policy, normalize_obs=False, episode_length=episode_length)
    obs_stats, reward_stats = normalize.init((task.obs_size,)), normalize.init(())

    def returns(members, reset_keys):
        return run(members, reset_keys, reset_keys, obs_stats, reward_stats).total_return

    return returns if task.host_rollout is not None else jax.jit(returns)


def common_score(returns, episodes: int):
    """``score(members, key) -> [M]``: each member's mean return over the same ``episodes`` episodes."""

    def score(members, key):
        count = jax.tree_util.tree_leaves(members)[0].shape[0]
        keys = jnp.tile(jax.random.split(key, episodes), (count, 1))
        batch = jax.tree_util.tree_map(lambda leaf: jnp.repeat(leaf, episodes, axis=0), members)
        return returns(batch, keys).reshape(count, episodes).mean(axis=1)

    return score


class Split(NamedTuple):
    """One split of a classification data set as arrays: ``images [N, D]`` in [0, 1], ``labels [N]``."""

    images: jax.Array
    labels: jax.Array


def split_of(data, name: str) -> Split:
    images = getattr(data, f"{name}_images")
    pixels = np.asarray(images, np.float32).reshape(images.shape[0], -1) / float(data.pixel_max)
    return Split(jnp.asarray(pixels), jnp.asarray(np.asarray(getattr(data, f"{name}_labels"), np.int32)))


def make_logits(inner):
    """``logits(members, images [N, D]) -> [M, N, classes]``: every member on every image, jitted."""
    key = jax.random.PRNGKey(0)   # the identity head draws nothing

    @jax.jit
    def logits(members, images):
        def one(genome):
            phenotype = inner.initial_carry(genome)
            return jax.vmap(lambda x: inner.apply(genome, x, phenotype, key)[0])(images)

        return jax.lax.map(one, members)

    return logits


def accuracy_score(logits, split: Split):
    """``score(members) -> [M]``: accuracy of each member on the whole ``split``."""
    return lambda members: jnp.mean(jnp.argmax(logits(members, split.images), -1) == split.labels, axis=-1)


def minibatch_log_likelihood(logits, split: Split, batch_size: int):
    """``score(members, key) -> [M]``: mean log-likelihood of a minibatch drawn with ``key`` (common to all)."""

    def score(members, key):
        index = jax.random.choice(key, split.labels.shape[0], (batch_size,), replace=False)
        log_p = jax.nn.log_softmax(logits(members, split.images[index]), axis=-1)
        return jnp.mean(jnp.take_along_axis(log_p, split.labels[index][None, :, None], axis=-1)[..., 0], axis=-1)

    return score


def one_genome(tree, index):
    return jax.tree_util.tree_map(lambda leaf: leaf[index], tree)


def fixed_topology(num_inputs: int, max_nodes: int, max_conns: int, hidden=(5, 5), activation: str = "wann_tanh"):
    """The baseline's genome: inputs (and the bias pin) fully connected to ``hidden`` layers of ``activation``
    nodes, fully connected to the output (the source's ``layers=[5, 5]`` of tanh for swing-up)."""
    pins = [-(i + 1) for i in range(num_inputs)]
    layers, key = [], 1
    for size in hidden:
        layers.append(list(range(key, key + size)))
        key += size
    nodes = [(0, 0.0, 1.0, "identity", "sum")] + [(k, 0.0, 1.0, activation, "sum") for layer in layers for k in layer]
    conns, innovation = [], 0
    for sources, targets in zip([pins] + layers, layers + [[0]]):
        for a in sources:
            for b in targets:
                conns.append((innovation, a, b, 1.0, True))
                innovation += 1
    genome = genes.from_genes(num_inputs, nodes, conns, max_nodes=max_nodes, max_conns=max_conns)
    return jax.tree_util.tree_map(jnp.asarray, genome)


def columns(genome, returns, key, args, host: bool = False) -> dict:
    """The table's three columns for one genome: random shared weight, tuned shared weight, tuned weights
    (``host``: ``returns`` runs host episodes, so the weight tuning loops on the host instead of one scan)."""
    random_key, grid_key, tune_key, eval_key, eval_key2 = jax.random.split(key, 5)
    # Random shared weight: one weight from U(-2, 2) per fresh episode.
    weights = jax.random.uniform(random_key, (args.eval_episodes,), minval=-2.0, maxval=2.0)
    batch = jax.vmap(lambda w: wann_lib.with_shared_weight(genome, w))(weights)
    random_returns = np.asarray(returns(batch, jax.random.split(eval_key, args.eval_episodes)))
    # Tuned shared weight: a grid on [-2, 2] scored on common episodes, then fresh episodes at the best.
    select = common_score(returns, args.select_episodes)
    best_weight, grid, grid_scores = wann_lib.tune_shared_weight(lambda m: select(m, grid_key), genome,
                                                                 points=args.grid)
    tuned_shared = wann_lib.with_shared_weight(genome, best_weight)
    fresh = jax.random.split(eval_key2, args.eval_episodes)
    repeat = lambda g: jax.tree_util.tree_map(   # noqa: E731
        lambda leaf: jnp.broadcast_to(leaf, (args.eval_episodes, *leaf.shape)), g)
    shared_returns = np.asarray(returns(repeat(tuned_shared), fresh))
    # Every weight tuned by CMA-ES from the tuned shared weight.
    began = time.perf_counter()
    tuned, _, tune_history = wann_lib.tune_weights(
        common_score(returns, args.tune_episodes), tuned_shared,
        solvers.cma_es(args.tune_pop, sigma=args.tune_sigma), tune_key, generations=args.tune_generations,
        compiled=not host)
    tune_seconds = time.perf_counter() - began
    tuned_returns = np.asarray(returns(repeat(tuned), fresh))
    return {
        "random_shared": [float(random_returns.mean()), float(random_returns.std())],
        "tuned_shared_weight": best_weight,
        "tuned_shared": [float(shared_returns.mean()), float(shared_returns.std())],
        "tuned_weights": [float(tuned_returns.mean()), float(tuned_returns.std())],
        "tune_history": tune_history.tolist(), "tune_seconds": round(tune_seconds, 1),
        "grid": grid.tolist(), "grid_scores": grid_scores.tolist(),
    }


def classification_columns(genome, logits, splits: dict, key, args) -> dict:
    """The MNIST table's four columns for one genome, test accuracy in %: random weight, ensemble of the
    search's weights, tuned weight (chosen on the training split), trained weights (CMA-ES on minibatches)."""
    random_key, tune_key = jax.random.split(key)
    test = accuracy_score(logits, splits["test"])
    at = lambda weights: jax.vmap(lambda w: wann_lib.with_shared_weight(genome, w))(jnp.asarray(weights))  # noqa: E731
    weights = jax.random.uniform(random_key, (args.eval_episodes,), minval=-2.0, maxval=2.0)
    random_accuracy = 100 * np.asarray(test(at(weights)))
    # The ensemble: each weight's softmax over the classes, averaged over the six weights, then the argmax.
    probabilities = jax.nn.softmax(logits(at(wann_lib.WEIGHTS), splits["test"].images), axis=-1).mean(axis=0)
    ensemble = 100 * float(jnp.mean(jnp.argmax(probabilities, -1) == splits["test"].labels))
    best_weight, grid, grid_scores = wann_lib.tune_shared_weight(accuracy_score(logits, splits["train"]), genome,
                                                                 points=args.grid)
    tuned_shared = wann_lib.with_shared_weight(genome, best_weight)
    one = lambda g: jax.tree_util.tree_map(lambda leaf: leaf[None], g)   # noqa: E731
    shared_accuracy = 100 * float(test(one(tuned_shared))[0])
    began = time.perf_counter()
    tuned, _, tune_history = wann_lib.tune_weights(
        minibatch_log_likelihood(logits, splits["train"], args.batch_size), tuned_shared,
        solvers.cma_es(args.tune_pop, sigma=args.tune_sigma), tune_key, generations=args.tune_generations)
    tune_seconds = time.perf_counter() - began
    tuned_accuracy = 100 * float(test(one(tuned))[0])
    return {
        "random_shared": [float(random_accuracy.mean()), float(random_accuracy.std())],
        "ensemble": [ensemble, 0.0],
        "tuned_shared_weight": best_weight,
        "tuned_shared": [shared_accuracy, 0.0],
        "tuned_weights": [tuned_accuracy, 0.0],
        "tuned_weights_train": 100 * float(accuracy_score(logits, splits["train"])(one(tuned))[0]),
        "tune_history": tune_history.tolist(), "tune_seconds": round(tune_seconds, 1),
        "grid": grid.tolist(), "grid_scores": (100 * grid_scores).tolist(),
    }


def evaluate_seed(seed: int, state, problem: Problem, scorer, args) -> dict:
    """The champion of one seed's last generation and its columns. ``scorer``: control, the jitted
    ``returns``; classification, ``(logits, splits)``."""
    key = jax.random.PRNGKey(10_000 + seed)
    select_key, champion_key, fixed_key = jax.random.split(key, 3)
    # The champion among the finalists, scored again at the search's weights.
    mean, _ = wann_lib.genome_fitness(state)
    finalists = np.argsort(-np.asarray(mean))[:args.finalists]
    population = one_genome(state.population, jnp.asarray(finalists))
    members = wann_lib.expand(population, wann_lib.WEIGHTS)
    if problem.data is None:
        rescored = common_score(scorer, args.select_episodes)(members, select_key)
    else:
        rescored = 100 * accuracy_score(scorer[0], scorer[1]["train"])(members)
    rescored = np.asarray(rescored).reshape(len(finalists), len(wann_lib.WEIGHTS))
    champion_index = int(np.argmax(rescored.mean(axis=1)))
    champion = one_genome(population, champion_index)
    inputs = problem.task.obs_size if problem.data is None else problem.task.obs_size // args.batch_size
    pins = inputs + 1   # the bias pin
    entry = {
        "seed": seed, "finalist_means": rescored.mean(axis=1).tolist(),
        "champion": {k: np.asarray(v).tolist() for k, v in champion.items()},
        "champion_connections": int(wann_lib.enabled_connections(champion)),
        "champion_hidden": int(np.sum(~np.isnan(np.asarray(champion["nodes"])[:, 0])) - pins - problem.num_outputs),
        "champion_search_weights": rescored[champion_index].tolist(),
    }
    if problem.data is None:
        entry.update(columns(champion, scorer, champion_key, args, host=problem.task.host_rollout is not None))
    else:
        entry.update(classification_columns(champion, *scorer, champion_key, args))
    if args.fixed and problem.name == "cartpole_swingup":
        rows = champion["nodes"].shape[0], champion["conns"].shape[0]
        tanh = "wann_tanh" if "wann_tanh" in problem.activations else "tanh"
        entry["fixed"] = columns(fixed_topology(problem.task.obs_size + 1, *rows, activation=tanh), scorer, fixed_key,
                                 args)
    return entry


def plot(out: str, per_seed: list[dict], problem: Problem) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from evojax_rl import neat_draw

    if problem.name == "cartpole_swingup":
        input_names, output_names = INPUT_NAMES, ["force"]
    elif problem.data is not None:
        input_names, output_names = None, [str(c) for c in range(problem.num_outputs)]
    else:
        input_names = output_names = None
    for entry in per_seed:
        genome = {k: np.asarray(v, np.float32) for k, v in entry["champion"].items()}
        neat_draw.draw(genome, os.path.join(out, f"champion_seed{entry['seed']}.png"),
                       num_outputs=problem.num_outputs, input_names=input_names, output_names=output_names,
                       activations=True,
                       title=f"WANN champion, {problem.name}, seed {entry['seed']}: "
                             f"{neat_draw.describe(genome, problem.num_outputs)}")
    figure, axis = plt.subplots(figsize=(6.4, 4.0), constrained_layout=True)
    for entry in per_seed:
        axis.plot(entry["grid"], entry["grid_scores"], marker=".", label=f"seed {entry['seed']}")
    for w in wann_lib.WEIGHTS:
        axis.axvline(w, color="grey", linewidth=0.6, linestyle=":")
    axis.set_xlabel("shared weight")
    axis.set_ylabel("training accuracy, %" if problem.data is not None else "mean return")
    axis.set_title(f"WANN champions on {problem.name}: score against the shared weight (dotted: the search's "
                   "weights)", fontsize=9)
    axis.legend(fontsize=8)
    figure.savefig(os.path.join(out, "weight_sweep.png"), dpi=110)
    plt.close(figure)


def _format(value, spread) -> str:
    return f"{value:.1f}" if spread is None else f"{value:.1f} ± {spread:.1f}"


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="cartpole_swingup",
                        help="cartpole_swingup (default), another continuous task of tasks.make such as "
                             "gymnasium:BipedalWalker-v3, or classification:<dataset> (digits; mnist with --data-dir)")
    parser.add_argument("--data-dir", help="classification: the directory of the data set's IDX files")
    parser.add_argument("--batch-size", type=int, default=128,
                        help="classification: training examples per minibatch (default 128)")
    parser.add_argument("--workers", type=int, help="gymnasium tasks: worker processes (default: the task's)")
    parser.add_argument("--episode-length", type=int,
                        help="control: steps per episode (default 1000 for swing-up, else the task's own)")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2], help="run seeds (default 0 1 2)")
    parser.add_argument("--pop", type=int, default=64, help="genomes per generation (default 64)")
    parser.add_argument("--generations", type=int, default=64, help="search generations (default 64)")
    parser.add_argument("--finalists", type=int, default=8, help="genomes re-scored for the champion (default 8)")
    parser.add_argument("--select-episodes", type=int, default=8,
                        help="episodes per genome and weight in the re-scoring and the grid (default 8)")
    parser.add_argument("--grid", type=int, default=41, help="shared weights on [-2, 2] for the tuning (default 41)")
    parser.add_argument("--tune-pop", type=int, default=16, help="CMA-ES population for the weights (default 16)")
    parser.add_argument("--tune-sigma", type=float, default=0.25, help="CMA-ES initial step size (default 0.25)")
    parser.add_argument("--tune-generations", type=int, default=40, help="CMA-ES generations (default 40)")
    parser.add_argument("--tune-episodes", type=int, default=4, help="episodes per CMA-ES candidate (default 4)")
    parser.add_argument("--eval-episodes", type=int, default=100,
                        help="fresh episodes per column (classification: random weights) (default 100)")
    parser.add_argument("--no-fixed", dest="fixed", action="store_false",
                        help="skip the swing-up's fixed-topology baseline (default: run it)")
    parser.add_argument("--max-hidden", type=int, default=24, help="hidden node rows per genome (default 24)")
    parser.add_argument("--activations", choices=tuple(ACTIVATION_SETS), default="wann",
                        help="the hidden activation set: the authors' definitions (sin(pi z), exp(-z^2/2), tanh(z), "
                             "...) or neat-python's steeper ones (sin(5 z), exp(-5 z^2), tanh(2.5 z), ...) "
                             "(default wann)")
    parser.add_argument("--out", help="output folder for result.json and the PNGs (default: none)")
    args = parser.parse_args(argv)

    fixed_rows = 1 + 5 + 5, 6 * 5 + 5 * 5 + 5      # the layers=[5, 5] genome of swing-up's 5 inputs and bias
    if args.fixed and args.task == "cartpole_swingup" and (
            1 + args.max_hidden < fixed_rows[0] or 3 * args.max_hidden < fixed_rows[1] - 6):
        raise SystemExit(f"--max-hidden {args.max_hidden} leaves no room for the fixed topology's 10 hidden nodes "
                         "and 60 connections: pass --max-hidden 18 or more, or --no-fixed")
    problem = build_problem(args.pop, max_hidden=args.max_hidden, task_name=args.task, batch_size=args.batch_size,
                            data_dir=args.data_dir, workers=args.workers, episode_length=args.episode_length,
                            activations=args.activations)
    settings = dict(generations=args.generations, normalize_obs=False, episode_length=problem.episode_length)
    if problem.data is not None:
        # One minibatch per generation for the whole population (common random numbers), the centre scored once.
        settings.update(common_random_numbers=True, eval_every=args.generations, eval_episodes=1)
    began = time.perf_counter()
    if problem.task.host_rollout is None:    # every seed's search in one compiled program
        result = evojax_rl.evolve(problem.task, problem.policy, problem.solver, seeds=args.seeds, **settings)
        searches = [(one_genome(result.carry.solver_state, index),
                     {k: np.asarray(result.history[k])[index] for k in ("max_return", "mean_return")})
                    for index in range(len(args.seeds))]
    else:                                    # host episodes: one seed after another
        searches = []
        for seed in args.seeds:
            result = evojax_rl.evolve(problem.task, problem.policy, problem.solver, seed=seed, **settings)
            searches.append((result.carry.solver_state,
                             {k: np.asarray(result.history[k]) for k in ("max_return", "mean_return")}))
    search_seconds = time.perf_counter() - began
    if problem.data is None:
        scorer = make_returns(problem.task, problem.inner, problem.episode_length)
        names = CONTROL_COLUMNS
    else:
        scorer = (make_logits(problem.inner), {name: split_of(problem.data, name) for name in ("train", "test")})
        names = CLASSIFICATION_COLUMNS
    per_seed = []
    for seed, (state, history) in zip(args.seeds, searches):
        entry = evaluate_seed(seed, state, problem, scorer, args)
        entry["search_max_return"] = history["max_return"].tolist()
        entry["search_mean_return"] = history["mean_return"].tolist()
        per_seed.append(entry)
        print(f"seed {seed}: champion {entry['champion_hidden']} hidden, {entry['champion_connections']} "
              f"connections; " + ", ".join(f"{c} {_format(*entry[c])}" for c in names)
              + f" (tuned shared weight {entry['tuned_shared_weight']:+.1f})", flush=True)
    total_seconds = time.perf_counter() - began
    table, fixed = {}, args.fixed and problem.name == "cartpole_swingup"
    for column in names:
        means = np.asarray([entry[column][0] for entry in per_seed])
        table[column] = [float(means.mean()), float(means.std())]
        line = f"{column:14s} WANN ours {means.mean():6.1f} ± {means.std():4.1f} (over seeds' means)"
        if problem.source:
            line += f", source {_format(*problem.source[column])}"
        if fixed:
            fixed_means = np.asarray([entry["fixed"][column][0] for entry in per_seed])
            table[f"fixed_{column}"] = [float(fixed_means.mean()), float(fixed_means.std())]
            line += (f"; fixed topology ours {fixed_means.mean():6.0f} ± {fixed_means.std():4.0f}, source "
                     f"{FIXED_SOURCE[column]}")
        print(line)
    print(f"search {search_seconds:.0f} s for {len(args.seeds)} seeds, total {total_seconds:.0f} s "
          "(compilation included)")
    summary = {"task": problem.name, "device": str(jax.devices()[0]), "jax": jax.__version__,
               "settings": vars(args), "search_seconds": round(search_seconds, 1),
               "total_seconds": round(total_seconds, 1), "columns": table, "source": problem.source,
               "fixed_source": FIXED_SOURCE if fixed else None, "seeds": per_seed}
    if args.out:
        os.makedirs(args.out, exist_ok=True)
        with open(os.path.join(args.out, "result.json"), "w") as handle:
            json.dump(summary, handle, indent=1)
        plot(args.out, per_seed, problem)
    return summary


if __name__ == "__main__":
    main()
