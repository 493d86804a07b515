"""A ``lax.cond`` that stays a branch under ``vmap``.

Under ``jax.vmap``, a ``lax.cond`` whose predicate is batched becomes a ``select``: both branches run for every
element, every time. For CMA-ES's lazy eigendecomposition vmapped over seeds (``evolve(seeds=[...])``), that is
an ``n x n`` eigendecomposition in every generation instead of one per ``1 / (10 n (c_1 + c_mu))`` generations.

:func:`cond` batches differently: the costly branch runs (for all elements, each result then selected by the
element's own predicate) only in the steps where some element's predicate holds, and the other branch alone
otherwise. Elements in lockstep (seeds sharing the generation counter) pay for the branch exactly when one
unbatched run would; elements out of step pay at the union of their steps, never more than the ``select``.
The rule applies again under an outer ``vmap``, so nested batching keeps the branch too.
"""

from __future__ import annotations

from typing import Any, Callable

import jax
import jax.numpy as jnp
from jax import custom_batching

PyTree = Any


def cond(pred, true_fn: Callable[[PyTree], PyTree], false_fn: Callable[[PyTree], PyTree], operands: PyTree):
    """``true_fn(operands) if pred else false_fn(operands)``, as ``jax.lax.cond``; under ``vmap`` the module
    docstring's batching.

    Args:
      pred: a scalar bool.
      true_fn, false_fn: pure functions of ``operands`` alone (no closed-over traced values: the batching rule
        must see every input), returning pytrees of the same structure, shapes and dtypes.
      operands: a pytree of arrays.

    Returns:
      The chosen branch's output.
    """

    @custom_batching.custom_vmap
    def branch(pred, operands):
        return jax.lax.cond(pred, true_fn, false_fn, operands)

    @branch.def_vmap
    def rule(axis_size, in_batched, pred, operands):
        pred_batched, operands_batched = in_batched
        operands = jax.tree_util.tree_map(
            lambda leaf, batched: leaf if batched else jnp.broadcast_to(leaf, (axis_size, *jnp.shape(leaf))),
            operands, operands_batched)
        take, keep = jax.vmap(true_fn), jax.vmap(false_fn)
        if not pred_batched:
            out = cond(pred, take, keep, operands)
        else:
            def both(args):
                chosen, operands = args
                taken, kept = take(operands), keep(operands)
                return jax.tree_util.tree_map(
                    lambda a, b: jnp.where(jnp.reshape(chosen, (-1,) + (1,) * (jnp.ndim(a) - 1)), a, b), taken, kept)

            out = cond(jnp.any(pred), both, lambda args: keep(args[1]), (pred, operands))
        return out, jax.tree_util.tree_map(lambda _: True, out)

    return branch(jnp.asarray(pred, bool), operands)


__all__ = ["cond"]
