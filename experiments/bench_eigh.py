"""CMA-ES's eigendecomposition alone: from scratch against warm-started from the previous eigenbasis.

One CMA-ES-like covariance update of a known C = B diag(d^2) B^T (rank-one plus rank-mu, learning rates of
cma_es at this n and population), then the time of each way to get the new B and D, and how exact they are:
the residual max |C B - B D^2| / max |C| and the loss of orthogonality max |B^T B - I|. ``--repeat`` chains
that many warm decompositions (each starting from the last) to show that the error does not build up.

    python experiments/bench_eigh.py --dimensions 100,1000 --pop-size 256
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
import time

import jax
import jax.numpy as jnp

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

# The module, not the function of the same name that evojax_rl.solvers exports.
cma = importlib.import_module("evojax_rl.solvers.cma_es")


def updated_covariance(key, n: int, pop: int):
    """A C with spread-out eigenvalues, its eigenbasis, and C after one generation's update."""
    c = cma.cma_constants(n, pop)
    k_basis, k_z = jax.random.split(key)
    basis, _ = jnp.linalg.qr(jax.random.normal(k_basis, (n, n)))
    scales = jnp.logspace(0, 1.5, n)
    covariance = (basis * scales**2) @ basis.T
    y = (jax.random.normal(k_z, (c.mu, n)) * scales) @ basis.T
    weights = jnp.asarray(c.weights[: c.mu])
    new = (1 - c.c_1 - c.c_mu) * covariance + c.c_1 * jnp.outer(y[0], y[0]) + c.c_mu * (y.T * weights) @ y
    return (new + new.T) / 2, basis


def timed(fn, *args, repeats: int = 5) -> float:
    jax.block_until_ready(fn(*args))
    best = float("inf")
    for _ in range(repeats):
        began = time.perf_counter()
        jax.block_until_ready(fn(*args))
        best = min(best, time.perf_counter() - began)
    return best


def errors(covariance, basis, eigenvalues) -> tuple[float, float]:
    hi = jax.lax.Precision.HIGHEST
    residual = jnp.abs(jnp.matmul(covariance, basis, precision=hi) - basis * eigenvalues).max()
    orthogonality = jnp.abs(jnp.matmul(basis.T, basis, precision=hi) - jnp.eye(basis.shape[0])).max()
    return float(residual / jnp.abs(covariance).max()), float(orthogonality)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--dimensions", default="100,1000")
    parser.add_argument("--pop-size", type=int, default=256)
    parser.add_argument("--repeat", type=int, default=200, help="chained warm decompositions (default 200)")
    args = parser.parse_args()
    print(f"# bench_eigh {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}; jax {jax.__version__}; "
          f"device {jax.devices()[0].device_kind}\ncommand: python {' '.join(sys.argv)}\n")
    print("| n | method | ms per decomposition | residual | orthogonality loss |\n|---:|---|---:|---:|---:|")
    for n in (int(d) for d in args.dimensions.split(",")):
        covariance, basis = updated_covariance(jax.random.key(0), n, args.pop_size)
        full = jax.jit(lambda c: jnp.linalg.eigh(c))
        warm = jax.jit(cma._warm_eigh)
        w, b = full(covariance)
        print(f"| {n} | full (eigh of C) | {1e3 * timed(full, covariance):.2f} | "
              "{:.1e} | {:.1e} |".format(*errors(covariance, b, w)))
        if jax.default_backend() == "gpu":   # cuSOLVER's Jacobi on C itself, no warm start
            jacobi = jax.jit(lambda c: cma._eigh(c, jax.lax.linalg.EighImplementation.JACOBI))
            w, b = jacobi(covariance)
            print(f"| {n} | Jacobi of C (syevj) | {1e3 * timed(jacobi, covariance):.2f} | "
                  "{:.1e} | {:.1e} |".format(*errors(covariance, b, w)))
        w, b = warm(covariance, basis)
        print(f"| {n} | warm (B^T C B, then rotate) | {1e3 * timed(warm, covariance, basis):.2f} | "
              "{:.1e} | {:.1e} |".format(*errors(covariance, b, w)))

        def chained(c, b):
            def body(b, _):
                return cma._warm_eigh(c, b)[1], None
            return jax.lax.scan(body, b, None, length=args.repeat)[0]

        b = jax.jit(chained)(covariance, basis)
        w = jnp.diag(b.T @ covariance @ b)
        print(f"| {n} | warm, {args.repeat} chained | — | " + "{:.1e} | {:.1e} |".format(*errors(covariance, b, w)))


if __name__ == "__main__":
    main()
