"""The training loop V and M share: epochs of shuffled minibatches through one jitted update.

Each epoch draws its order from ``fold_in(key, epoch)`` and each minibatch its noise key from
``fold_in(epoch_key, index + 1)``, so a training run is a function of its key; the rows of a minibatch are
taken in sorted order (a contiguous read where the data are memory-mapped shards).

With ``checkpoint``, the parameters, the optimiser state and the history so far are written (atomically,
:mod:`evojax_rl.checkpoint`) after every epoch, and a run that finds the file continues after its last epoch:
since every draw folds from the epoch index, the resumed run ends with the parameters of an uninterrupted one.
"""

from __future__ import annotations

import math
import os
from typing import Any, Callable, Sequence

import jax
import numpy as np


def train_epochs(update: Callable, params: Any, opt_state: Any, *, count: int, batch_size: int, epochs: int,
                 key: jax.Array, batch_of: Callable[[np.ndarray], tuple], names: Sequence[str], owner: str,
                 advice: str, on_epoch: Callable | None = None, checkpoint: str | None = None,
                 settings: dict | None = None, on_batch: Callable[[int, int, int], None] | None = None
                 ) -> tuple[Any, dict[str, list[float]]]:
    """Runs ``epochs`` passes of ``count // batch_size`` minibatches.

    ``update(params, opt_state, *batch_of(rows), noise_key) -> (params, opt_state, values [len(names)])``;
    ``batch_of(rows [batch_size] int)`` returns the update's data arguments. Returns the final parameters and
    the epoch means of each named value (``{name: [epochs]}``). Raises FloatingPointError naming ``owner`` and
    ``advice`` when an epoch's mean loss (the first value) is not finite; ``on_epoch(epoch, {name: mean})`` is
    called after every epoch, ``on_batch(epoch, batches done in it, batches per epoch)`` after every Adam step
    (a progress bar's feed). ``checkpoint``: the file of the epoch checkpoints (module docstring), valid for
    the same data size, batch size, key and ``settings`` (a resumed run with others raises
    :class:`~evojax_rl.checkpoint.CheckpointError` naming the file); its epochs may be fewer than ``epochs``.
    """
    from evojax_rl import checkpoint as checkpoint_lib

    batches = count // batch_size
    history: dict[str, list[float]] = {name: [] for name in names}
    identity = {"owner": owner, "count": int(count), "batch_size": int(batch_size),
                "key": np.asarray(jax.random.key_data(key) if jax.dtypes.issubdtype(key.dtype, jax.dtypes.prng_key)
                                  else key).tolist(), **(settings or {})}
    first = 0
    if checkpoint is not None and os.path.exists(checkpoint):
        (params, opt_state), meta = checkpoint_lib.load(checkpoint, (params, opt_state), config=identity)
        first, history = meta["generation"], meta["extra"]["history"]
    for epoch in range(first, epochs):
        epoch_key = jax.random.fold_in(key, epoch)
        order = np.asarray(jax.random.permutation(jax.random.fold_in(epoch_key, 0), count))
        totals = np.zeros(len(names))
        for index in range(batches):
            rows = np.sort(order[index * batch_size:(index + 1) * batch_size])
            params, opt_state, values = update(params, opt_state, *batch_of(rows),
                                               jax.random.fold_in(epoch_key, index + 1))
            totals += np.asarray(values)
            if on_batch is not None:
                on_batch(epoch, index + 1, batches)
        means = totals / batches
        for name, value in zip(history, means):
            history[name].append(float(value))
        if not all(math.isfinite(value) for value in means):
            raise FloatingPointError(f"{owner}: the loss became {means[0]} in epoch {epoch}; {advice}")
        if checkpoint is not None:
            checkpoint_lib.save(checkpoint, (params, opt_state), generation=epoch + 1, config=identity,
                                extra={"history": history})
        if on_epoch is not None:
            on_epoch(epoch, {name: values[-1] for name, values in history.items()})
    return params, history
