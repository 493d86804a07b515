"""Benchmark objectives for black-box optimisers (all to be MINIMISED).

Eight classic test functions, each written in pure ``jax.numpy``:

==================  =========================================================  ===================  ==========================
name                f(x), x in R^d                                             x* (each coordinate)  usual box per coordinate
==================  =========================================================  ===================  ==========================
``sphere``          sum x_i^2                                                  0                    [-5.12, 5.12]
``ellipsoid``       sum 10^(6 (i-1)/(d-1)) x_i^2                               0                    [-5.12, 5.12]
``rosenbrock``      sum_{i<d} 100 (x_{i+1} - x_i^2)^2 + (1 - x_i)^2            1                    [-5, 10]
``rastrigin``       10 d + sum x_i^2 - 10 cos(2 pi x_i)                        0                    [-5.12, 5.12]
``ackley``          -20 exp(-0.2 sqrt(mean x^2)) - exp(mean cos 2 pi x) + 20+e  0                    [-32.768, 32.768]
``griewank``        1 + sum x_i^2 / 4000 - prod cos(x_i / sqrt(i))             0                    [-600, 600]
``schwefel``        418.9828872724338 d - sum x_i sin(sqrt|x_i|)               420.9687462275036    [-500, 500]
``styblinski_tang`` 0.5 sum x_i^4 - 16 x_i^2 + 5 x_i                           -2.903534027771178   [-5, 5]
==================  =========================================================  ===================  ==========================

All minima are 0 except Styblinski-Tang (-39.16616570377142 d).

Two layers are provided:

* The raw functions (:func:`sphere`, :func:`ellipsoid`, ...) take ``x`` of
  shape ``[..., d]`` with any number of leading batch axes and return shape
  ``[...]``.  They keep the floating dtype of ``x`` (integer input is promoted
  to JAX's default float) and work unchanged under ``jax.jit`` / ``jax.vmap``.
* :func:`make` builds an :class:`Objective`: a raw function of a fixed
  dimension, optionally shifted and rotated following the BBOB convention
  ``g(x) = f(R (x - opt) + x*)``, together with its optimum, optimum value and
  search box.  :func:`as_fitness` turns an objective into a fitness to
  MAXIMISE over an arbitrary parameter pytree, as neuroevolution solvers expect.

References:
  N. Hansen, S. Finck, R. Ros, A. Auger. "Real-Parameter Black-Box
  Optimization Benchmarking 2009: Noiseless Functions Definitions."
  INRIA Research Report RR-6829, 2009.
  M. Jamil, X.-S. Yang. "A literature survey of benchmark functions for global
  optimisation problems." Int. J. Math. Modelling and Numerical Optimisation
  4(2), 2013.
  S. Surjanovic, D. Bingham. "Virtual Library of Simulation Experiments: Test
  Functions and Datasets." Simon Fraser University, https://www.sfu.ca/~ssurjano.
"""

from __future__ import annotations

import difflib
import numbers
import operator
from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.flatten_util import ravel_pytree

__all__ = [
    "NAMES",
    "Objective",
    "ackley",
    "as_fitness",
    "ellipsoid",
    "griewank",
    "make",
    "random_rotation",
    "rastrigin",
    "rosenbrock",
    "schwefel",
    "sphere",
    "styblinski_tang",
]

SCHWEFEL_CONSTANT = 418.9828872724338
SCHWEFEL_OPTIMUM = 420.9687462275036
STYBLINSKI_TANG_OPTIMUM = -2.903534027771178
STYBLINSKI_TANG_VALUE_PER_DIM = -39.16616570377142

# Orthogonality tolerance for user-supplied rotation matrices: loose enough for
# float32 matrices produced by a QR, tight enough to reject non-rotations.
_ORTHOGONALITY_TOL = 1e-4


# ---------------------------------------------------------------------------
# Implementations shared by jax.numpy and numpy.
#
# Each formula is written once against an array namespace ``xp`` so that the
# public jax functions and the float64 numpy reference used for
# ``Objective.optimum_value`` can never drift apart.
# ---------------------------------------------------------------------------


def _sphere(x, xp):
    return xp.sum(x * x, axis=-1)


def _ellipsoid(x, xp):
    d = x.shape[-1]
    # max(d - 1, 1) keeps d == 1 well defined (a single weight of 10^0 = 1).
    exponents = 6.0 * xp.arange(d, dtype=x.dtype) / max(d - 1, 1)
    return xp.sum((10.0**exponents) * x * x, axis=-1)


def _rosenbrock(x, xp):
    head, tail = x[..., :-1], x[..., 1:]
    return xp.sum(100.0 * (tail - head * head) ** 2 + (1.0 - head) ** 2, axis=-1)


def _rastrigin(x, xp):
    d = x.shape[-1]
    return 10.0 * d + xp.sum(x * x - 10.0 * xp.cos(2.0 * xp.pi * x), axis=-1)


def _ackley(x, xp):
    a, b, c = 20.0, 0.2, 2.0 * xp.pi
    term1 = -a * xp.exp(-b * xp.sqrt(xp.mean(x * x, axis=-1)))
    term2 = -xp.exp(xp.mean(xp.cos(c * x), axis=-1))
    return term1 + term2 + a + xp.e


def _griewank(x, xp):
    d = x.shape[-1]
    idx = xp.arange(1, d + 1, dtype=x.dtype)
    return 1.0 + xp.sum(x * x, axis=-1) / 4000.0 - xp.prod(xp.cos(x / xp.sqrt(idx)), axis=-1)


def _schwefel(x, xp):
    d = x.shape[-1]
    return SCHWEFEL_CONSTANT * d - xp.sum(x * xp.sin(xp.sqrt(xp.abs(x))), axis=-1)


def _styblinski_tang(x, xp):
    x2 = x * x
    return 0.5 * xp.sum(x2 * x2 - 16.0 * x2 + 5.0 * x, axis=-1)


def _as_float_jax(x, fname: str, min_dim: int = 1) -> jax.Array:
    x = jnp.asarray(x)
    if not jnp.issubdtype(x.dtype, jnp.floating):
        # Integer / bool input would make cos, exp, ... either fail or silently
        # truncate; promote to JAX's default float (float32 unless x64).
        x = x.astype(jnp.result_type(float))
    if x.ndim == 0:
        raise ValueError(f"{fname}: x must have shape [..., d] with d >= {min_dim}, got a scalar")
    if x.shape[-1] < min_dim:
        raise ValueError(
            f"{fname}: x must have shape [..., d] with d >= {min_dim}, got shape {tuple(x.shape)}"
        )
    return x


def _check_last_axis(x, fname: str, d: int) -> jax.Array:
    x = _as_float_jax(x, fname, min_dim=1)
    # A mismatched last axis would otherwise broadcast against the shift or
    # fail deep inside the matmul with an unhelpful message.
    if x.shape[-1] != d:
        raise ValueError(f"{fname}: x must have shape [..., {d}], got shape {tuple(x.shape)}")
    return x


# ---------------------------------------------------------------------------
# Public raw functions.
# ---------------------------------------------------------------------------


def sphere(x: jax.Array) -> jax.Array:
    """Sphere function ``f(x) = sum_i x_i^2``.

    Args:
      x: array of shape ``[..., d]``, ``d >= 1``.

    Returns:
      Array of shape ``[...]`` in the floating dtype of ``x``.

    Optimum ``x* = 0`` with ``f(x*) = 0``; usual box ``[-5.12, 5.12]^d``.
    Reference: De Jong (1975) F1; Hansen et al., BBOB 2009, f1.
    """
    return _sphere(_as_float_jax(x, "sphere"), jnp)


def ellipsoid(x: jax.Array) -> jax.Array:
    """Separable ellipsoid ``f(x) = sum_i 10^(6 (i-1)/(d-1)) x_i^2``, i = 1..d.

    The axis weights span six orders of magnitude, so the Hessian has
    condition number 1e6; for ``d == 1`` the single weight is 1 and
    ``f(x) = x^2``.

    Args:
      x: array of shape ``[..., d]``, ``d >= 1``.

    Returns:
      Array of shape ``[...]`` in the floating dtype of ``x``.

    Optimum ``x* = 0`` with ``f(x*) = 0``; usual box ``[-5.12, 5.12]^d``.
    Reference: Hansen et al., BBOB 2009, f2 (without the oscillation
    transform); Hansen & Ostermeier (2001), CMA-ES test suite.
    """
    return _ellipsoid(_as_float_jax(x, "ellipsoid"), jnp)


def rosenbrock(x: jax.Array) -> jax.Array:
    """Rosenbrock function ``f(x) = sum_{i<d} 100 (x_{i+1} - x_i^2)^2 + (1 - x_i)^2``.

    Args:
      x: array of shape ``[..., d]``, ``d >= 2`` (for ``d == 1`` the sum is
        empty, so it is rejected with a ``ValueError``).

    Returns:
      Array of shape ``[...]`` in the floating dtype of ``x``.

    Optimum ``x* = (1, ..., 1)`` with ``f(x*) = 0``; usual box ``[-5, 10]^d``.
    Reference: H. H. Rosenbrock, "An automatic method for finding the greatest
    or least value of a function", The Computer Journal 3(3), 1960;
    Hansen et al., BBOB 2009, f8.
    """
    return _rosenbrock(_as_float_jax(x, "rosenbrock", min_dim=2), jnp)


def rastrigin(x: jax.Array) -> jax.Array:
    """Rastrigin function ``f(x) = 10 d + sum_i (x_i^2 - 10 cos(2 pi x_i))``.

    Args:
      x: array of shape ``[..., d]``, ``d >= 1``.

    Returns:
      Array of shape ``[...]`` in the floating dtype of ``x``.

    Optimum ``x* = 0`` with ``f(x*) = 0``; roughly 10^d local minima on the
    integer lattice; usual box ``[-5.12, 5.12]^d``.
    Reference: L. A. Rastrigin, "Systems of extremal control", 1974;
    Mühlenbein et al. (1991) for the d-dimensional form; Hansen et al.,
    BBOB 2009, f3/f15.
    """
    return _rastrigin(_as_float_jax(x, "rastrigin"), jnp)


def ackley(x: jax.Array) -> jax.Array:
    """Ackley function with the standard constants a = 20, b = 0.2, c = 2 pi.

    ``f(x) = -a exp(-b sqrt(mean_i x_i^2)) - exp(mean_i cos(c x_i)) + a + e``.

    Args:
      x: array of shape ``[..., d]``, ``d >= 1``.

    Returns:
      Array of shape ``[...]`` in the floating dtype of ``x``.

    Optimum ``x* = 0`` with ``f(x*) = 0`` (up to rounding of ``a + e``);
    usual box ``[-32.768, 32.768]^d``.
    Reference: D. H. Ackley, "A connectionist machine for genetic
    hillclimbing", 1987; T. Bäck, "Evolutionary Algorithms in Theory and
    Practice", 1996 (d-dimensional form).
    """
    return _ackley(_as_float_jax(x, "ackley"), jnp)


def griewank(x: jax.Array) -> jax.Array:
    """Griewank function ``f(x) = 1 + sum_i x_i^2 / 4000 - prod_i cos(x_i / sqrt(i))``, i = 1..d.

    Args:
      x: array of shape ``[..., d]``, ``d >= 1``.

    Returns:
      Array of shape ``[...]`` in the floating dtype of ``x``.

    Optimum ``x* = 0`` with ``f(x*) = 0``; usual box ``[-600, 600]^d``.
    Reference: A. O. Griewank, "Generalized descent for global optimization",
    Journal of Optimization Theory and Applications 34(1), 1981.
    """
    return _griewank(_as_float_jax(x, "griewank"), jnp)


def schwefel(x: jax.Array) -> jax.Array:
    """Schwefel function ``f(x) = 418.9828872724338 d - sum_i x_i sin(sqrt|x_i|)``.

    Args:
      x: array of shape ``[..., d]``, ``d >= 1``.

    Returns:
      Array of shape ``[...]`` in the floating dtype of ``x``.

    Optimum ``x* = (420.9687462275036, ...)`` with ``f(x*) ~= 0`` (within
    1e-11 in float64; in float32 the cancellation against ``418.98 d``
    leaves rounding errors of order 1e-7 * 419 d).  The minimum is global
    only inside the usual box ``[-500, 500]^d``: outside it the function is
    unbounded below, so optimisers must respect the bounds.
    Reference: H.-P. Schwefel, "Numerical Optimization of Computer Models",
    1981; Hansen et al., BBOB 2009, f20 (a variant).
    """
    return _schwefel(_as_float_jax(x, "schwefel"), jnp)


def styblinski_tang(x: jax.Array) -> jax.Array:
    """Styblinski-Tang function ``f(x) = 0.5 sum_i (x_i^4 - 16 x_i^2 + 5 x_i)``.

    Args:
      x: array of shape ``[..., d]``, ``d >= 1``.

    Returns:
      Array of shape ``[...]`` in the floating dtype of ``x``.

    Optimum ``x* = (-2.903534027771178, ...)`` with
    ``f(x*) = -39.16616570377142 d``; usual box ``[-5, 5]^d``.
    Reference: M. A. Styblinski, T.-S. Tang, "Experiments in nonconvex
    optimization: stochastic approximation with function smoothing and
    simulated annealing", Neural Networks 3(4), 1990.
    """
    return _styblinski_tang(_as_float_jax(x, "styblinski_tang"), jnp)


# ---------------------------------------------------------------------------
# Registry.
# ---------------------------------------------------------------------------


class _Spec(NamedTuple):
    public: Callable[[jax.Array], jax.Array]
    impl: Callable[[Any, Any], Any]
    optimum_coord: float  # every raw optimum here is a constant vector
    bounds: tuple[float, float]
    min_dimension: int


_SPECS: dict[str, _Spec] = {
    "sphere": _Spec(sphere, _sphere, 0.0, (-5.12, 5.12), 1),
    "ellipsoid": _Spec(ellipsoid, _ellipsoid, 0.0, (-5.12, 5.12), 1),
    "rosenbrock": _Spec(rosenbrock, _rosenbrock, 1.0, (-5.0, 10.0), 2),
    "rastrigin": _Spec(rastrigin, _rastrigin, 0.0, (-5.12, 5.12), 1),
    "ackley": _Spec(ackley, _ackley, 0.0, (-32.768, 32.768), 1),
    "griewank": _Spec(griewank, _griewank, 0.0, (-600.0, 600.0), 1),
    "schwefel": _Spec(schwefel, _schwefel, SCHWEFEL_OPTIMUM, (-500.0, 500.0), 1),
    "styblinski_tang": _Spec(
        styblinski_tang, _styblinski_tang, STYBLINSKI_TANG_OPTIMUM, (-5.0, 5.0), 1
    ),
}

NAMES: tuple[str, ...] = tuple(_SPECS)


class Objective(NamedTuple):
    """A benchmark objective of fixed dimension, to be MINIMISED.

    Attributes:
      name: one of :data:`NAMES`.
      dimension: ``d``, the length of the last axis ``fn`` expects.
      fn: ``x [..., d] -> [...]``, the (shifted / rotated) function.
      optimum: ``[d]`` location of the global minimum of ``fn``.
      optimum_value: ``fn(optimum)``, computed in float64 numpy.
      bounds: ``(low, high)``, the conventional search box per coordinate of
        the raw function.  It is not moved by ``shift``, so a shifted
        optimum may lie outside it (as with the shift=10 Rastrigin).
    """

    name: str
    dimension: int
    fn: Callable[[jax.Array], jax.Array]
    optimum: jax.Array
    optimum_value: float
    bounds: tuple[float, float]


# ---------------------------------------------------------------------------
# Validation helpers (plain Python / numpy so errors surface before tracing).
# ---------------------------------------------------------------------------


def _check_name(name: Any) -> str:
    if not isinstance(name, str):
        raise TypeError(f"name must be a str, one of {list(NAMES)}; got {type(name).__name__}")
    if name not in _SPECS:
        close = difflib.get_close_matches(name, NAMES, n=1)
        hint = f" Did you mean {close[0]!r}?" if close else ""
        raise ValueError(f"Unknown objective name {name!r}; allowed names: {list(NAMES)}.{hint}")
    return name


def _check_dimension(dimension: Any, name: str = "", min_dimension: int = 1) -> int:
    # bool is an int subclass but dimension=True is certainly a bug.
    if isinstance(dimension, bool):
        raise ValueError(f"dimension must be a positive int, got {dimension!r}")
    try:
        d = operator.index(dimension)
    except TypeError:
        raise ValueError(
            f"dimension must be a positive int, got {dimension!r} ({type(dimension).__name__})"
        ) from None
    if d < 1:
        raise ValueError(f"dimension must be a positive int, got {d}")
    if d < min_dimension:
        raise ValueError(f"dimension must be >= {min_dimension} for {name}, got {d}")
    return d


def _check_shift(shift: Any, dimension: int, default: np.ndarray) -> np.ndarray:
    if shift is None:
        return default
    if isinstance(shift, bool):
        raise TypeError(f"shift must be None, a float or an array of shape ({dimension},); got a bool")
    try:
        arr = np.asarray(shift, dtype=np.float64)
    except (TypeError, ValueError, jax.errors.TracerArrayConversionError) as err:
        raise TypeError(
            f"shift must be None, a float or a concrete array of shape ({dimension},); "
            f"got {type(shift).__name__}: {err}"
        ) from None
    if arr.ndim == 0:
        arr = np.full((dimension,), float(arr))
    if arr.shape != (dimension,):
        raise ValueError(
            f"shift must be a float or an array of shape ({dimension},), got shape {arr.shape}"
        )
    if not np.all(np.isfinite(arr)):
        raise ValueError("shift must be finite")
    return arr


def _check_rotation(rotation: Any, dimension: int) -> np.ndarray | None:
    if rotation is None:
        return None
    if isinstance(rotation, numbers.Integral) and not isinstance(rotation, bool):
        return _random_rotation_np(int(rotation), dimension)
    if isinstance(rotation, (bool, numbers.Number, str, bytes)):
        raise TypeError(
            f"rotation must be None, an int seed or a [{dimension}, {dimension}] orthogonal "
            f"array; got {type(rotation).__name__}"
        )
    try:
        arr = np.asarray(rotation, dtype=np.float64)
    except (TypeError, ValueError, jax.errors.TracerArrayConversionError) as err:
        raise TypeError(
            f"rotation must be None, an int seed or a concrete [{dimension}, {dimension}] "
            f"orthogonal array; got {type(rotation).__name__}: {err}"
        ) from None
    if arr.shape != (dimension, dimension):
        raise ValueError(
            f"rotation must have shape ({dimension}, {dimension}), got shape {arr.shape}"
        )
    if not np.all(np.isfinite(arr)):
        raise ValueError("rotation must be finite")
    err = float(np.max(np.abs(arr.T @ arr - np.eye(dimension))))
    if err > _ORTHOGONALITY_TOL:
        raise ValueError(
            f"rotation must be orthogonal (max |R^T R - I| <= {_ORTHOGONALITY_TOL}), "
            f"got max deviation {err:.3g}"
        )
    return arr


# ---------------------------------------------------------------------------
# Factory and fitness adapter.
# ---------------------------------------------------------------------------


def random_rotation(seed: int, dimension: int) -> jax.Array:
    """Haar-distributed random orthogonal matrix of shape ``[dimension, dimension]``.

    Draws a standard float32 Gaussian matrix ``A`` with ``jax.random`` (key
    ``jax.random.key(seed)``), takes ``A = Q R`` and returns
    ``Q diag(sign(diag(R)))``; without the sign fix QR output is not uniformly
    distributed over the orthogonal group.  The factorisation runs in float64
    numpy so the result is orthogonal to ~1e-15 before the cast to JAX's
    default float, and does not depend on the backend's QR.

    Args:
      seed: Python int seed; equal seeds give equal matrices.
      dimension: positive int ``d``.

    Returns:
      ``[d, d]`` array in JAX's default float dtype.

    Reference: F. Mezzadri, "How to generate random matrices from the
    classical compact groups", Notices of the AMS 54(5), 2007.
    """
    return jnp.asarray(_random_rotation_np(seed, dimension))


def _random_rotation_np(seed: int, dimension: int) -> np.ndarray:
    # make() keeps this float64 matrix, so x64 evaluation gets a rotation that
    # is orthogonal to float64 precision rather than a float32 round trip.
    if isinstance(seed, bool) or not isinstance(seed, numbers.Integral):
        raise TypeError(f"rotation seed must be an int, got {type(seed).__name__}")
    d = _check_dimension(dimension)
    # Drawn explicitly in float32 so a seed gives the same matrix whether or
    # not x64 is enabled (the default dtype would change the random stream).
    gauss = jax.random.normal(jax.random.key(int(seed)), (d, d), dtype=jnp.float32)
    q, r = np.linalg.qr(np.asarray(gauss, dtype=np.float64))
    signs = np.sign(np.diag(r))
    # A zero pivot has probability zero; map it to +1 rather than zeroing a column.
    signs[signs == 0] = 1.0
    return q * signs[None, :]


def make(
    name: str,
    dimension: int,
    *,
    shift: float | jax.Array | np.ndarray | None = None,
    rotation: int | jax.Array | np.ndarray | None = None,
) -> Objective:
    """Build a (possibly shifted and rotated) benchmark :class:`Objective`.

    With ``f`` the raw function, ``x*`` its optimum, ``opt = shift`` if given
    else ``x*``, and ``R`` the rotation (identity if ``None``), the objective
    is ``g(x) = f(R (x - opt) + x*)``; it attains its minimum ``f(x*)`` at
    ``x = opt`` (BBOB convention, Hansen et al. 2009).  With neither shift nor
    rotation ``g`` computes exactly the raw function, restricted to inputs
    whose last axis is ``d``.

    Args:
      name: one of :data:`NAMES`.
      dimension: positive int ``d`` (``>= 2`` for ``rosenbrock``).
      shift: ``None``, a float broadcast to every coordinate, or an array of
        shape ``[d]``: the location of the optimum of ``g``.
      rotation: ``None``; an int seed for :func:`random_rotation`; or a
        ``[d, d]`` orthogonal array (``max |R^T R - I| <= 1e-4``).

    Returns:
      An :class:`Objective` whose ``fn`` maps ``[..., d] -> [...]``, keeps the
      floating dtype of its input and is jit / vmap compatible.

    Raises:
      ValueError: unknown ``name`` (lists the allowed names and suggests the
        closest), bad ``dimension``, ``shift`` of the wrong shape, or a
        ``rotation`` of the wrong shape or not orthogonal.
      TypeError: ``name`` not a str, or ``shift`` / ``rotation`` of an
        unsupported type.
    """
    name = _check_name(name)
    spec = _SPECS[name]
    d = _check_dimension(dimension, name, spec.min_dimension)
    x_star = np.full((d,), spec.optimum_coord, dtype=np.float64)
    opt = _check_shift(shift, d, x_star)
    rot = _check_rotation(rotation, d)

    # g(opt) = f(x*) exactly, so the float64 reference needs no transform.
    optimum_value = float(spec.impl(x_star, np))
    raw = spec.public

    # Constants stay float64 numpy and are cast per call, so float64 inputs
    # (x64 enabled) keep full precision and float32 inputs stay float32.
    if rot is None and shift is None:

        def fn(x: jax.Array) -> jax.Array:
            return raw(_check_last_axis(x, name, d))

    elif rot is None:
        offset = x_star - opt

        def fn(x: jax.Array) -> jax.Array:
            x = _check_last_axis(x, name, d)
            return raw(x + jnp.asarray(offset, dtype=x.dtype))

    else:
        rot_t = rot.T

        def fn(x: jax.Array) -> jax.Array:
            x = _check_last_axis(x, name, d)
            # Row-vector form of R (x - opt) so leading batch axes pass through.
            z = (x - jnp.asarray(opt, dtype=x.dtype)) @ jnp.asarray(rot_t, dtype=x.dtype)
            return raw(z + jnp.asarray(x_star, dtype=x.dtype))

    fn.__name__ = fn.__qualname__ = f"{name}_{d}d"
    fn.__doc__ = (
        f"{name} in {d} dimensions, g(x) = f(R (x - opt) + x*): x [..., {d}] -> [...]; "
        f"minimum {optimum_value!r} at opt. Built by evojax_rl.functions.make."
    )

    return Objective(
        name=name,
        dimension=d,
        fn=fn,
        optimum=jnp.asarray(opt),
        optimum_value=optimum_value,
        bounds=spec.bounds,
    )


def as_fitness(objective_or_fn: Objective | Callable[[jax.Array], jax.Array]) -> Callable[[Any], jax.Array]:
    """Turn an objective to minimise into a fitness to MAXIMISE over a pytree.

    ``fitness(params) = -fn(ravel_pytree(params)[0])``: the leaves of
    ``params`` are flattened (in ``jax.tree_util`` order) into one vector of
    length ``d``.  One call scores one candidate; score a population by
    ``jax.vmap(fitness)(batched_params)``, where every leaf carries a leading
    population axis.

    Args:
      objective_or_fn: an :class:`Objective` (its ``fn`` is used and the
        flattened size is checked against its ``dimension``) or any callable
        ``x [d] -> scalar``.

    Returns:
      ``fitness(params) -> scalar`` array; jit / vmap compatible.

    Raises:
      TypeError: the argument is neither an Objective nor callable.
      ValueError (when the fitness is called): the flattened ``params`` size
        differs from the objective's ``dimension``.
    """
    if isinstance(objective_or_fn, Objective):
        fn, dimension = objective_or_fn.fn, objective_or_fn.dimension
    elif callable(objective_or_fn):
        fn, dimension = objective_or_fn, None
    else:
        raise TypeError(
            "objective_or_fn must be an Objective or a callable x [d] -> scalar, "
            f"got {type(objective_or_fn).__name__}"
        )

    def fitness(params: Any) -> jax.Array:
        flat, _ = ravel_pytree(params)
        # Shapes are static, so this check costs nothing at run time and
        # catches a network whose parameter count does not match the objective.
        if dimension is not None and flat.shape[-1] != dimension:
            raise ValueError(
                f"params flatten to {flat.shape[-1]} values but the objective has "
                f"dimension {dimension}"
            )
        return -fn(flat)

    return fitness
