"""Iterative training (Ha & Schmidhuber 2018, sec. 5, "Iterative Training Procedure"): collect episodes with
the current controller, retrain M on every episode collected so far, evolve C again, evaluate; repeated.

Iteration 1 is the pipeline's single pass (:mod:`evojax_rl.world_models.pipeline`: random-policy episodes, V,
M, C, eval) in the run directory itself. Iteration ``k >= 2`` lives in ``RUN_DIR/iteration_<k>/``:

1. ``rollouts/``: ``collect_episodes`` real episodes of iteration ``k - 1``'s agent (its C through V and its
   M; seed ``seed + k``), in shards as the first collection's;
2. ``latents.npz``: the episodes of iterations 1..k encoded by V (V is trained once, in iteration 1, and
   copied here: the paper's procedure retrains M and C);
3. ``mdnrnn.msgpack``: M trained ``mdnrnn_epochs`` more epochs on them, starting from iteration ``k - 1``'s M;
4. ``controller.msgpack``, ``evolve.json``: C evolved afresh (``train_in``: in the real environment or in the
   new M's dream), with the pipeline's evolve stage;
5. ``eval.json``: C on the same fresh real episodes as every iteration's eval (the eval seed is the run's).

Each step is skipped where its output exists, so an interrupted iteration continues where it stopped;
``iterations.json`` in the run directory lists every iteration's evaluation.
"""

from __future__ import annotations

import os
import shutil
from typing import Callable

import jax
import numpy as np

from evojax_rl.tasks.base import Task
from evojax_rl.world_models import pipeline
from evojax_rl.world_models.agent import agent
from evojax_rl.world_models.mdnrnn import Sequences, train_mdnrnn


def iteration_dir(run_dir: str, iteration: int) -> str:
    """Where iteration ``iteration`` (1-based) keeps its outputs: the run directory for the first."""
    return run_dir if iteration == 1 else os.path.join(run_dir, f"iteration_{iteration}")


def _all_sequences(run_dir: str, iteration: int, vae_model, vae_params) -> Sequences:
    """The episodes of iterations 1..``iteration``, in order, encoded by V (padded to the longest of them)."""
    parts = [pipeline.load_episodes(os.path.join(iteration_dir(run_dir, k), "rollouts"))
             for k in range(1, iteration + 1)]
    episodes = pipeline.Episodes(*(np.concatenate([getattr(part, field) for part in parts])
                                   for field in pipeline.Episodes._fields))
    return pipeline.encode_episodes(vae_model, vae_params, episodes)


def run_iteration(run_dir: str, config, task: Task, iteration: int, log: Callable[[str], None]) -> dict:
    """Iteration ``iteration`` >= 2 (see the module docstring); returns its evaluation ``{"mean", "std",
    "episodes"}``."""
    if iteration < 2:
        raise ValueError(f"iteration must be >= 2 (iteration 1 is the pipeline's single pass), got {iteration}")
    here, before = iteration_dir(run_dir, iteration), iteration_dir(run_dir, iteration - 1)
    os.makedirs(here, exist_ok=True)
    vae_link = os.path.join(here, "vae.msgpack")
    if not os.path.exists(vae_link):     # the stages below read V from their directory: iteration 1's V
        shutil.copyfile(pipeline._output(run_dir, "vae.msgpack"), vae_link + ".tmp")
        os.replace(vae_link + ".tmp", vae_link)
    vae_model, vae_params = pipeline.trained_vae(run_dir, config, task)
    mdnrnn_model, mdnrnn_params = pipeline.trained_mdnrnn(before, config, task)
    latents = os.path.join(here, "latents.npz")
    if not os.path.exists(latents):
        controller_policy = pipeline.build_controller(config, task)
        acting = agent(vae_model, vae_params, mdnrnn_model, mdnrnn_params, controller_policy,
                       use_cell=config.use_cell)
        template = acting.init(jax.random.PRNGKey(0), task.obs_size, task.action_size)
        params = pipeline.load_params(pipeline._output(before, "controller.msgpack"), template)
        pipeline.collect(task, os.path.join(here, "rollouts"), episodes=config.collect_episodes,
                         episodes_per_shard=config.episodes_per_shard, seed=config.seed + iteration,
                         policy=acting, params=params, episode_length=config.episode_length,
                         log=lambda line: log(f"iteration {iteration}: {line}"))
        pipeline.save_sequences(latents, _all_sequences(run_dir, iteration, vae_model, vae_params))
    m_path = os.path.join(here, "mdnrnn.msgpack")
    if not os.path.exists(m_path):
        sequences = pipeline.load_sequences(latents)
        key = jax.random.fold_in(pipeline._key(config, "train-mdnrnn"), iteration)
        result = train_mdnrnn(mdnrnn_model, sequences, key, epochs=config.mdnrnn_epochs,
                              batch_size=config.mdnrnn_batch_size, learning_rate=config.mdnrnn_learning_rate,
                              params=mdnrnn_params, checkpoint=m_path + pipeline.PARTIAL,
                              on_epoch=lambda epoch, values: log(f"iteration {iteration}: train-mdnrnn: epoch "
                                                                 f"{epoch}: " + pipeline._show(values)))
        pipeline._write_json(os.path.join(here, "mdnrnn.json"), {"episodes": int(sequences.mean.shape[0]),
                                                                 "history": result.history})
        pipeline.save_params(m_path, result.params)
        pipeline.remove_partial(m_path)
    prefixed = lambda line: log(f"iteration {iteration}: {line}")  # noqa: E731
    pipeline.stage_evolve(here, config, task, prefixed)
    pipeline.stage_eval(here, config, task, prefixed)
    return pipeline._read_json(os.path.join(here, "eval.json"))


def stage_iterate(run_dir: str, config, task: Task, log: Callable[[str], None]) -> None:
    """The iterate stage: iterations 2..``config.iterations`` after the single pass, and ``iterations.json``."""
    if config.iterations < 2:
        return
    rows = []
    for iteration in range(1, config.iterations + 1):
        if iteration == 1:
            evaluation = pipeline._read_json(pipeline._output(run_dir, "eval.json"))
        else:
            evaluation = run_iteration(run_dir, config, task, iteration, log)
        episodes = pipeline._read_json(pipeline._output(iteration_dir(run_dir, iteration), "mdnrnn.json"))["episodes"]
        rows.append({"iteration": iteration, "mean": evaluation["mean"], "std": evaluation["std"],
                     "eval_episodes": evaluation["episodes"], "m_trained_on_episodes": episodes})
        log(f"iterate: iteration {iteration}: real {evaluation['mean']:.2f} +- {evaluation['std']:.2f} "
            f"(M trained on {episodes} episodes)")
    pipeline._write_json(os.path.join(run_dir, "iterations.json"), rows)


__all__ = ["iteration_dir", "run_iteration", "stage_iterate"]
