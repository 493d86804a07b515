"""A pure-JAX Cholesky for MJX on several CPU devices, where jaxlib 0.10's LAPACK Cholesky can deadlock.

MJX factorises the mass matrix and its constraint solver's Hessian with ``jax.scipy.linalg.cho_factor`` /
``cho_solve``. Batched over a population on the CPU, jaxlib 0.10's LAPACK kernel (``lapack_spotrf_ffi``)
splits the batch over XLA's intra-op thread pool and waits for the pieces (``ParallelBatchMap``); when the
population is sharded over several CPU devices (:mod:`evojax_rl.cpu`) every pool thread can be running a
device's program that waits in such a call, and nothing is left to run the pieces: the process hangs at 0 %
CPU (seen with ant at 256 episodes per device and humanoid at 128). jaxlib 0.11 runs that loop inline.

:func:`routed` swaps the two functions for :func:`cho_factor` / :func:`cho_solve` below while an MJX step is
traced. They are plain JAX (a loop over the columns of the small matrices, vectorised over the batch), so
XLA compiles them like the rest of the step, with no custom call and no thread pool of their own. MJX's
matrices are small (``nv`` = 14 for ant, 23 for humanoid), where the O(n^3) loop costs little.
"""

from __future__ import annotations

import contextlib
import threading

import jax
import jax.numpy as jnp
import jax.scipy.linalg

_LOCK = threading.Lock()


def cholesky_lower(a: jax.Array) -> jax.Array:
    """``L`` with ``L L^T = a`` for a symmetric positive definite ``a`` ``[..., n, n]``; reads the lower triangle."""
    n = a.shape[-1]
    rows = jnp.arange(n)

    def column(j, factor):
        # With columns < j filled (the rest zero), factor @ factor[j] is sum_{k<j} L[:, k] L[j, k].
        remainder = a[..., :, j] - jnp.einsum("...ik,...k->...i", factor, factor[..., j, :])
        pivot = jnp.sqrt(remainder[..., j])
        values = jnp.where(rows >= j, remainder / pivot[..., None], 0.0)
        return factor.at[..., :, j].set(values)

    return jax.lax.fori_loop(0, n, column, jnp.zeros_like(a))


def solve_lower(factor: jax.Array, b: jax.Array) -> jax.Array:
    """``x`` with ``L x = b``: ``factor`` ``[..., n, n]`` lower triangular, ``b`` ``[..., n]`` or ``[..., n, k]``."""
    return _substitute(factor, b, reverse=False)


def solve_upper(factor: jax.Array, b: jax.Array) -> jax.Array:
    """``x`` with ``U x = b`` for an upper triangular ``factor``."""
    return _substitute(factor, b, reverse=True)


def _substitute(factor, b, *, reverse: bool):
    n = factor.shape[-1]
    vector = b.ndim == factor.ndim - 1
    rhs = b[..., None] if vector else b                                   # [..., n, k]

    def row(step, x):
        i = n - 1 - step if reverse else step
        # Unsolved entries of x are still zero, so the whole row's product is the sum over solved ones.
        factor_row = jnp.take(factor, i, axis=-2)                        # [..., n]
        known = jnp.einsum("...j,...jk->...k", factor_row, x)
        value = (jnp.take(rhs, i, axis=-2) - known) / jnp.take(factor_row, i, axis=-1)[..., None]
        return x.at[..., i, :].set(value)

    x = jax.lax.fori_loop(0, n, row, jnp.zeros_like(rhs))
    return x[..., 0] if vector else x


def cho_factor(a, lower: bool = False, overwrite_a: bool = False, check_finite: bool = True):
    """Like ``jax.scipy.linalg.cho_factor``: ``(c, lower)``, ``c`` the factor in the asked triangle, zeros elsewhere."""
    del overwrite_a, check_finite
    factor = cholesky_lower(jnp.asarray(a))
    return (factor if lower else jnp.swapaxes(factor, -1, -2)), lower


def cho_solve(c_and_lower, b, overwrite_b: bool = False, check_finite: bool = True):
    """Like ``jax.scipy.linalg.cho_solve``: ``x`` with ``a x = b`` from :func:`cho_factor`'s output."""
    del overwrite_b, check_finite
    c, lower = c_and_lower
    c = jnp.tril(c) if lower else jnp.swapaxes(jnp.triu(c), -1, -2)    # L, whichever triangle c holds
    return solve_upper(jnp.swapaxes(c, -1, -2), solve_lower(c, jnp.asarray(b)))


@contextlib.contextmanager
def routed():
    """While active, ``jax.scipy.linalg.cho_factor`` / ``cho_solve`` are this module's (for tracing MJX)."""
    with _LOCK:
        saved = jax.scipy.linalg.cho_factor, jax.scipy.linalg.cho_solve
        jax.scipy.linalg.cho_factor, jax.scipy.linalg.cho_solve = cho_factor, cho_solve
        try:
            yield
        finally:
            jax.scipy.linalg.cho_factor, jax.scipy.linalg.cho_solve = saved
