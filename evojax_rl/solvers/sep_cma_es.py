"""Separable CMA-ES: CMA-ES with a diagonal covariance matrix, for large dimensions.

Ros & Hansen (2008), "A Simple Modification in CMA-ES Achieving Linear Time and Space Complexity", PPSN X,
LNCS 5199, 296-305. The covariance is restricted to its diagonal, so sampling and the update cost O(n) per
candidate instead of O(n^2) and no eigendecomposition is needed. Because a diagonal has n instead of
n (n + 1) / 2 free parameters, the covariance learning rates ``c_1`` and ``c_mu`` are multiplied by
``(n + 2) / 3`` (section 3 of the paper; capped so that ``c_1 + c_mu <= 1``).

Everything else (weights, step-size adaptation, evolution paths, the numerical safeguards) is the full
CMA-ES of :mod:`evojax_rl.solvers.cma_es` (Hansen's tutorial, arXiv:1604.00772, Table 1) with positive
recombination weights only, as in the paper (active CMA's negative weights are defined for the full matrix).

Defaults: population ``4 + floor(3 ln n)``, sigma 1.0.
"""

from __future__ import annotations

from evojax_rl import shaping as shaping_lib
from evojax_rl.solvers import base
from evojax_rl.solvers.cma_es import CMAESState, _build, resolve_pop_size

__all__ = ["sep_cma_es", "CMAESState"]


def sep_cma_es(
    pop_size: int | None = None,
    *,
    dimension: int | None = None,
    sigma: float = 1.0,
    shaping: base.Shaping | None = None,
) -> base.Solver:
    """Builds a separable (diagonal) CMA-ES solver.

    Args:
      pop_size: lambda (>= 2). Default (None) ``4 + floor(3 ln dimension)``, which needs ``dimension``.
      dimension: number of scalars in params; needed only for the default population, checked by ``init``.
      sigma: initial step size (> 0). Default 1.0.
      shaping: fitness transform applied before ranking. Default :func:`evojax_rl.shaping.identity`.

    Returns:
      A :class:`~evojax_rl.solvers.base.Solver` whose state is a :class:`~evojax_rl.solvers.cma_es.CMAESState`
      with ``covariance`` and ``scales`` of shape ``[n]`` (the diagonal) and an empty ``eigenvectors``.
    """
    name = "sep_cma_es"
    pop_size = resolve_pop_size(pop_size, dimension, solver=name)
    sigma = base.check_positive(sigma, "sigma", solver=name)
    shaping = base.check_shaping(shaping_lib.identity() if shaping is None else shaping, solver=name)
    return _build(name, pop_size, dimension, sigma, shaping, active=False, diagonal=True)
