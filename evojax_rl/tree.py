"""Flat views of pytrees: a parameter pytree as one vector, a population pytree as one matrix.

Distribution-based solvers (ES, CMA-ES) need one vector per candidate; users hand in any pytree of float
arrays (a single array, a dict, flax params). These helpers convert between the two without copying more
than a concatenation.
"""

from __future__ import annotations

from typing import Any, Callable

import jax
import jax.numpy as jnp
from jax.flatten_util import ravel_pytree

PyTree = Any


def flatten(params: PyTree) -> tuple[jax.Array, Callable[[jax.Array], PyTree]]:
    """``params`` -> (flat vector [D], function mapping a [D] vector back to the structure of ``params``)."""
    return ravel_pytree(params)


def flatten_population(population: PyTree) -> jax.Array:
    """A population pytree with leading axis P -> matrix [P, D], in :func:`flatten`'s order."""
    leaves = jax.tree_util.tree_leaves(population)
    pop_size = leaves[0].shape[0]
    return jnp.concatenate([jnp.reshape(leaf, (pop_size, -1)) for leaf in leaves], axis=1)


def unflatten_population(unravel: Callable[[jax.Array], PyTree], flat: jax.Array) -> PyTree:
    """Matrix [P, D] -> population pytree with leading axis P (the inverse of :func:`flatten_population`)."""
    return jax.vmap(unravel)(flat)


def param_count(params: PyTree) -> int:
    """Number of scalars in ``params`` (a static Python int)."""
    return int(sum(jnp.size(leaf) for leaf in jax.tree_util.tree_leaves(params)))
