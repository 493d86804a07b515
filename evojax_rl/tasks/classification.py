"""Supervised classification as a one-step task: "MNIST the hard way" for black-box solvers.

The training task's episode is one step:

- ``reset(key)`` draws ``batch_size`` distinct training examples with the key (the data set lives on the
  device, in the compiled program); the observation is their pixels, scaled to [0, 1] and concatenated into
  one vector ``[batch_size * example_size]``; the labels stay in the state.
- ``step(state, action)`` takes the network's logits for every example, concatenated likewise
  (``[batch_size * num_classes]``), pays the reward and ends the episode. Reward ``"log_likelihood"``:
  ``mean_b log softmax(logits_b)[y_b]``, the mean log-probability of the true labels (Ha 2017's fitness;
  EvoJAX's ``-loss``); ``"accuracy"``: the fraction of examples whose largest logit is the label.

The policy is any per-example network mapped over the minibatch by :func:`evojax_rl.policies.batched` with
the identity head (logits, unbounded)::

    task = classification(datasets.digits(), batch_size=256)
    policy = policies.batched(policies.mlp((32,), activation="relu", head="identity"), batch_size=256)
    evolve(task, policy, solver, generations=..., common_random_numbers=True, normalize_obs=False,
           eval_episodes=1)

Common random numbers: the minibatch comes from the reset key, so the whole population is scored on the same
minibatch in a generation exactly when every candidate gets the same reset key, the rollout setting
``common_random_numbers=True`` (with ``episodes_per_candidate=1``: one minibatch per generation). Without it
each candidate sees its own minibatch (a noisier ranking). Observation normalisation is best off: the
pixels are already scaled, and running statistics over ``batch_size * example_size`` positions cost memory
for nothing.

Evaluation (``task.evaluation``, see :func:`evojax_rl.tasks.base.evaluation_task`): an episode of
``ceil(n / batch_size)`` steps that walks through the test set in order, ``batch_size`` examples a step (the
last chunk padded and masked); each step pays its examples' summed ``eval_reward`` divided by ``n``, so the
return is exactly the test-set accuracy (or mean log-likelihood). It ignores the key: every evaluation
episode is the same full pass, so one episode (``eval_episodes=1``) suffices. The same construction on the
training split, :func:`evaluation`, gives the centre's training accuracy: the task's ``scores``
(``train_accuracy``, ``test_accuracy``) are these two passes, which :func:`evojax_rl.evolve` reports at every
evaluation.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from evojax_rl import checks
from evojax_rl import datasets as datasets_lib
from evojax_rl.tasks.base import Task, TaskState

F32 = jnp.float32
REWARDS = ("log_likelihood", "accuracy")
SPLITS = ("test", "train")


class MinibatchState(NamedTuple):
    labels: jax.Array     # [batch_size] int32 labels of the examples in the observation


class PassState(NamedTuple):
    chunk: jax.Array      # () int32 index of the chunk in the observation
    labels: jax.Array     # [batch_size] int32 labels of that chunk (padding rows: -1)


def per_example_reward(logits: jax.Array, labels: jax.Array, reward: str) -> jax.Array:
    """``[batch]`` per-example reward of ``logits`` ``[batch, num_classes]`` for int ``labels`` ``[batch]``:
    ``log softmax(logits)[label]`` or ``1.0`` where ``argmax(logits) == label`` (ties to the lowest index)."""
    if reward == "log_likelihood":
        log_probs = jax.nn.log_softmax(logits.astype(F32), axis=-1)
        return jnp.take_along_axis(log_probs, jnp.maximum(labels, 0)[:, None], axis=-1)[:, 0]
    return (jnp.argmax(logits, axis=-1) == labels).astype(F32)


def _dataset(dataset) -> datasets_lib.Dataset:
    if isinstance(dataset, str):
        return datasets_lib.load(dataset)
    if not isinstance(dataset, datasets_lib.Dataset):
        raise TypeError(f"dataset must be an evojax_rl.datasets.Dataset or a name from "
                        f"{', '.join(datasets_lib.NAMES)}, got {dataset!r}")
    return dataset


def _flat_pixels(images: np.ndarray) -> np.ndarray:
    # uint8 on the device (a quarter of float32's memory); scaled to [0, 1] as each minibatch is gathered
    return np.ascontiguousarray(np.asarray(images, np.uint8).reshape(images.shape[0], -1))


def evaluation(dataset: datasets_lib.Dataset | str, *, batch_size: int, split: str = "test",
               reward: str = "accuracy") -> Task:
    """A full pass over one split of ``dataset`` as a ``ceil(n / batch_size)``-step task whose return is the
    split's accuracy (or mean log-likelihood), with the observation and action layout of
    :func:`classification` for the same ``batch_size``.

    Args:
      dataset: a :class:`~evojax_rl.datasets.Dataset` or a name (``"digits"``).
      batch_size: examples per step, a positive int (the training task's).
      split: ``"test"`` (default) or ``"train"``.
      reward: ``"accuracy"`` (default) or ``"log_likelihood"``.

    Returns:
      A continuous :class:`Task` named ``"classification:<dataset>:<split>"``; ``reset`` ignores its key.
    """
    dataset = _dataset(dataset)
    batch_size = checks.positive_int(batch_size, "batch_size")
    split = checks.choice(split, "split", SPLITS)
    reward = checks.choice(reward, "reward", REWARDS)
    images = dataset.test_images if split == "test" else dataset.train_images
    labels = dataset.test_labels if split == "test" else dataset.train_labels
    count, num_classes = int(labels.shape[0]), int(dataset.num_classes)
    if count == 0:
        raise ValueError(f"dataset {dataset.name!r} has no {split} examples to evaluate on")
    chunks = math.ceil(count / batch_size)
    pad = chunks * batch_size - count
    pixels = _flat_pixels(images)
    example_size = pixels.shape[1]
    pixels = jnp.asarray(np.concatenate([pixels, np.zeros((pad, example_size), np.uint8)]))
    padded_labels = jnp.asarray(np.concatenate([labels.astype(np.int32), np.full(pad, -1, np.int32)]))
    scale = F32(1.0 / dataset.pixel_max)

    def observe(chunk):
        rows = jax.lax.dynamic_slice_in_dim(pixels, chunk * batch_size, batch_size)
        return (rows.astype(F32) * scale).reshape(-1), jax.lax.dynamic_slice_in_dim(padded_labels,
                                                                                      chunk * batch_size, batch_size)

    def reset(key: jax.Array) -> TaskState:
        del key  # a full pass in a fixed order: every evaluation episode is the same
        chunk = jnp.zeros((), jnp.int32)
        obs, chunk_labels = observe(chunk)
        return TaskState(env=PassState(chunk, chunk_labels), obs=obs, reward=jnp.zeros((), F32),
                         done=jnp.zeros((), bool))

    def step(state: TaskState, action: jax.Array) -> TaskState:
        chunk, chunk_labels = state.env
        values = per_example_reward(jnp.reshape(action, (batch_size, num_classes)), chunk_labels, reward)
        paid = jnp.sum(jnp.where(chunk_labels >= 0, values, 0.0)) / count
        following = jnp.minimum(chunk + 1, chunks - 1)
        obs, next_labels = observe(following)
        return TaskState(env=PassState(chunk + 1, next_labels), obs=obs, reward=paid.astype(F32),
                         done=chunk + 1 >= chunks)

    return Task(f"classification:{dataset.name}:{split}", reset, step, obs_size=batch_size * example_size,
                action_size=batch_size * num_classes, discrete=False, episode_length=chunks)


def classification(dataset: datasets_lib.Dataset | str = "digits", *, batch_size: int = 256,
                   reward: str = "log_likelihood", eval_reward: str = "accuracy") -> Task:
    """A classification data set as a one-step :class:`Task` scored on a minibatch (see the module docstring).

    Args:
      dataset: a :class:`~evojax_rl.datasets.Dataset` or a name from :data:`evojax_rl.datasets.NAMES` that
        needs no directory (``"digits"``, the default).
      batch_size: training examples per minibatch, drawn without replacement; a positive int no larger than
        the training split. Default 256.
      reward: what a training step pays: ``"log_likelihood"`` (default) or ``"accuracy"``.
      eval_reward: what the evaluation (a full pass over the test split) pays: ``"accuracy"`` (default) or
        ``"log_likelihood"``.

    Returns:
      A continuous :class:`Task` named ``"classification:<dataset>"`` with ``obs_size = batch_size *
      example_size`` (pixels in [0, 1]), ``action_size = batch_size * num_classes`` (logits),
      ``episode_length = 1``, ``evaluation`` the test-split pass of :func:`evaluation` and ``scores``
      ``train_accuracy`` and ``test_accuracy``, full passes over each split (reported at every evaluation).
    """
    dataset = _dataset(dataset)
    batch_size = checks.positive_int(batch_size, "batch_size")
    reward = checks.choice(reward, "reward", REWARDS)
    eval_reward = checks.choice(eval_reward, "eval_reward", REWARDS)
    count, num_classes = int(dataset.train_labels.shape[0]), int(dataset.num_classes)
    if batch_size > count:
        raise ValueError(f"batch_size {batch_size} exceeds the {count} training examples of {dataset.name!r}")
    pixels = _flat_pixels(dataset.train_images)
    example_size = pixels.shape[1]
    pixels, labels = jnp.asarray(pixels), jnp.asarray(dataset.train_labels.astype(np.int32))
    scale = F32(1.0 / dataset.pixel_max)

    def reset(key: jax.Array) -> TaskState:
        # Without replacement, as EvoJAX's MNIST task: a minibatch holds batch_size distinct examples.
        index = jax.random.choice(key, count, (batch_size,), replace=False)
        obs = (pixels[index].astype(F32) * scale).reshape(-1)
        return TaskState(env=MinibatchState(labels[index]), obs=obs, reward=jnp.zeros((), F32),
                         done=jnp.zeros((), bool))

    def step(state: TaskState, action: jax.Array) -> TaskState:
        logits = jnp.reshape(action, (batch_size, num_classes))
        paid = jnp.mean(per_example_reward(logits, state.env.labels, reward))
        return TaskState(env=state.env, obs=state.obs, reward=paid.astype(F32), done=jnp.ones((), bool))

    test_accuracy = evaluation(dataset, batch_size=batch_size, split="test", reward="accuracy")
    held_out = test_accuracy if eval_reward == "accuracy" else evaluation(dataset, batch_size=batch_size,
                                                                          split="test", reward=eval_reward)
    scores = (("train_accuracy", evaluation(dataset, batch_size=batch_size, split="train", reward="accuracy")),
              ("test_accuracy", test_accuracy))
    return Task(f"classification:{dataset.name}", reset, step, obs_size=batch_size * example_size,
                action_size=batch_size * num_classes, discrete=False, episode_length=1, evaluation=held_out,
                scores=scores)
