"""Tests for evojax_rl.functions: values, batching, transforms, fitness, errors."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from evojax_rl import functions as F

RAW = {
    "sphere": F.sphere,
    "ellipsoid": F.ellipsoid,
    "rosenbrock": F.rosenbrock,
    "rastrigin": F.rastrigin,
    "ackley": F.ackley,
    "griewank": F.griewank,
    "schwefel": F.schwefel,
    "styblinski_tang": F.styblinski_tang,
}

# Per-coordinate location of each raw optimum and the value per dimension.
RAW_OPTIMUM = {
    "sphere": 0.0,
    "ellipsoid": 0.0,
    "rosenbrock": 1.0,
    "rastrigin": 0.0,
    "ackley": 0.0,
    "griewank": 0.0,
    "schwefel": 420.9687462275036,
    "styblinski_tang": -2.903534027771178,
}


# Eager mode compiles every primitive per new shape, which is several times
# slower than one jit compile; tests not about eager evaluation go through jit.
JIT = {name: jax.jit(fn) for name, fn in RAW.items()}


def expected_optimum_value(name, d):
    return -39.16616570377142 * d if name == "styblinski_tang" else 0.0


# float32 rounding at the optimum: Schwefel cancels 418.98 d against a sum of
# the same size, Ackley subtracts 20 + e from about 20 + e.
def f32_atol(name, d):
    return {"schwefel": 2e-4 * d, "ackley": 1e-5, "styblinski_tang": 1e-5 * d}.get(name, 1e-6)


# Hand-computed (x, f(x)) pairs; the right-hand sides are closed forms.
HAND_VALUES = {
    "sphere": [([1.0, 2.0, 3.0], 14.0)],
    "ellipsoid": [([1.0, 2.0, 3.0], 1.0 + 1e3 * 4.0 + 1e6 * 9.0), ([3.0], 9.0)],
    "rosenbrock": [([1.0, 2.0], 100.0), ([-1.0, 1.0, 0.0], 4.0 + 100.0), ([0.0] * 5, 4.0)],
    "rastrigin": [([1.0, 2.0], 5.0), ([0.5], 20.25)],
    "ackley": [([1.0, 1.0], 20.0 * (1.0 - math.exp(-0.2)))],
    "griewank": [([0.0, math.sqrt(2.0) * math.pi], 2.0 + 2.0 * math.pi**2 / 4000.0)],
    "schwefel": [
        ([0.0, 0.0, 0.0], 3 * 418.9828872724338),
        ([math.pi**2 / 4.0], 418.9828872724338 - math.pi**2 / 4.0),
    ],
    "styblinski_tang": [([1.0, -1.0], -15.0), ([0.0, 0.0], 0.0)],
}


@pytest.fixture(scope="module")
def rng():
    return np.random.default_rng(0)


@pytest.fixture(scope="module")
def batch(rng):
    return rng.uniform(-3.0, 3.0, size=(2, 3, 5)).astype(np.float32)


def test_names_and_registry():
    assert set(F.NAMES) == set(RAW)
    assert len(F.NAMES) == 8
    assert F.make("rastrigin", 4).bounds == (-5.12, 5.12)
    assert F.make("schwefel", 4).bounds == (-500.0, 500.0)
    for name in F.NAMES:
        low, high = F.make(name, 3).bounds
        assert low < high


@pytest.mark.parametrize("name", F.NAMES)
def test_value_at_optimum(name):
    d = 6
    obj = F.make(name, d)
    assert obj.name == name and obj.dimension == d
    assert obj.optimum.shape == (d,)
    np.testing.assert_allclose(np.asarray(obj.optimum), RAW_OPTIMUM[name], rtol=1e-7)
    assert isinstance(obj.optimum_value, float)
    assert obj.optimum_value == pytest.approx(expected_optimum_value(name, d), abs=1e-9)
    value = jax.jit(obj.fn)(obj.optimum)
    assert value.shape == ()
    np.testing.assert_allclose(float(value), obj.optimum_value, atol=f32_atol(name, d))
    # The raw function agrees at its own optimum.
    np.testing.assert_allclose(
        float(JIT[name](jnp.full((d,), RAW_OPTIMUM[name]))), obj.optimum_value, atol=f32_atol(name, d)
    )


@pytest.mark.parametrize("name", F.NAMES)
def test_value_at_optimum_float64(name):
    with jax.enable_x64(True):
        d = 6
        obj = F.make(name, d, shift=0.25, rotation=3)
        assert obj.optimum.dtype == jnp.float64
        value = jax.jit(obj.fn)(obj.optimum)
        assert value.dtype == jnp.float64
        np.testing.assert_allclose(float(value), obj.optimum_value, atol=1e-9)


@pytest.mark.parametrize("name", F.NAMES)
def test_hand_computed_values(name):
    for x, expected in HAND_VALUES[name]:
        got = JIT[name](jnp.asarray(x, dtype=jnp.float32))
        np.testing.assert_allclose(float(got), expected, rtol=1e-6, atol=1e-5)
        with jax.enable_x64(True):
            got64 = JIT[name](jnp.asarray(x, dtype=jnp.float64))
            np.testing.assert_allclose(float(got64), expected, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("name", F.NAMES)
def test_batching_matches_python_loop(name, batch):
    out = RAW[name](batch)
    assert out.shape == batch.shape[:2]
    loop = np.array(
        [[float(JIT[name](batch[i, j])) for j in range(batch.shape[1])] for i in range(batch.shape[0])]
    )
    np.testing.assert_allclose(np.asarray(out), loop, rtol=1e-6, atol=f32_atol(name, batch.shape[-1]))


@pytest.mark.parametrize("name", F.NAMES)
def test_transformed_batching_matches_python_loop(name, batch):
    obj = F.make(name, batch.shape[-1], shift=0.5, rotation=1)
    out = obj.fn(batch)
    assert out.shape == batch.shape[:2]
    single = jax.jit(obj.fn)
    loop = np.array(
        [[float(single(batch[i, j])) for j in range(batch.shape[1])] for i in range(batch.shape[0])]
    )
    np.testing.assert_allclose(np.asarray(out), loop, rtol=1e-5, atol=f32_atol(name, batch.shape[-1]))


@pytest.mark.parametrize("name", F.NAMES)
def test_jit_and_vmap_agree(name, batch):
    eager = RAW[name](batch)
    jitted = JIT[name](batch)
    vmapped = jax.jit(jax.vmap(jax.vmap(RAW[name])))(batch)
    # XLA may fuse / reorder float32 reductions differently under jit, so
    # compare to rounding; Schwefel's cancellation makes that absolute.
    atol = max(f32_atol(name, batch.shape[-1]), 1e-5)
    for other in (jitted, vmapped):
        assert other.shape == eager.shape and other.dtype == eager.dtype
        np.testing.assert_allclose(np.asarray(other), np.asarray(eager), rtol=1e-6, atol=atol)
    obj = F.make(name, batch.shape[-1], shift=-0.3, rotation=2)
    np.testing.assert_allclose(
        np.asarray(jax.jit(jax.vmap(jax.vmap(obj.fn)))(batch)),
        np.asarray(jax.jit(obj.fn)(batch)),
        rtol=1e-6,
        atol=atol,
    )


@pytest.mark.parametrize("name", F.NAMES)
def test_dtype_is_preserved(name):
    # eval_shape traces exactly as jit does, so dtypes are checked without compiling.
    def out_dtype(fn, x):
        return jax.eval_shape(fn, x).dtype

    x32 = jax.ShapeDtypeStruct((2, 3), jnp.float32)
    assert out_dtype(RAW[name], x32) == jnp.float32
    assert out_dtype(F.make(name, 3, shift=1.0, rotation=0).fn, x32) == jnp.float32
    # Integer input is promoted to the default float rather than truncated.
    assert out_dtype(RAW[name], jax.ShapeDtypeStruct((3,), jnp.int32)) == jnp.float32
    with jax.enable_x64(True):
        x64 = jax.ShapeDtypeStruct((2, 3), jnp.float64)
        assert out_dtype(RAW[name], x64) == jnp.float64
        # An objective built without x64 still returns float64 for float64 input.
        assert out_dtype(F.make(name, 3, shift=1.0, rotation=0).fn, x64) == jnp.float64


def test_ellipsoid_condition_and_single_dimension():
    d = 4
    unit = np.eye(d, dtype=np.float32)
    values = np.asarray(F.ellipsoid(unit))
    np.testing.assert_allclose(values, 10.0 ** (6.0 * np.arange(d) / (d - 1)), rtol=1e-5)
    assert values[-1] / values[0] == pytest.approx(1e6, rel=1e-5)
    np.testing.assert_allclose(np.asarray(F.ellipsoid(jnp.array([[2.0], [-3.0]]))), [4.0, 9.0])


@pytest.mark.parametrize("name", F.NAMES)
def test_shift_moves_optimum(name):
    d = 5
    # Schwefel is unbounded below outside [-500, 500], so keep the unshifted
    # test point (which maps to x - shift + 420.97) inside the box.
    shift = 1.5 if name != "schwefel" else 400.0
    obj = F.make(name, d, shift=shift)
    np.testing.assert_allclose(np.asarray(obj.optimum), np.full(d, shift), rtol=1e-7)
    fn = jax.jit(obj.fn)
    np.testing.assert_allclose(float(fn(obj.optimum)), obj.optimum_value, atol=f32_atol(name, d))
    unshifted = jnp.full((d,), RAW_OPTIMUM[name])
    assert float(fn(unshifted)) > obj.optimum_value + 1e-2


def test_shift_convention_matches_formula(rng):
    d = 4
    shift = rng.normal(size=d)
    x = rng.normal(size=(7, d)).astype(np.float32)
    obj = F.make("rosenbrock", d, shift=shift)
    # g(x) = f(x - opt + x*) with x* = ones for Rosenbrock.
    np.testing.assert_allclose(
        np.asarray(obj.fn(x)), np.asarray(F.rosenbrock(x - shift + 1.0)), rtol=1e-5
    )
    np.testing.assert_allclose(np.asarray(obj.optimum), shift, rtol=1e-6)


def test_seed_style_shifted_rastrigin():
    obj = F.make("rastrigin", 100, shift=10.0)
    np.testing.assert_array_equal(np.asarray(obj.optimum), np.full(100, 10.0))
    assert float(obj.fn(obj.optimum)) == pytest.approx(0.0, abs=1e-4)
    # At the origin every coordinate sits 10 away: sum of 100 * (10^2 - 10 cos(20 pi)) + 10 d.
    assert float(obj.fn(jnp.zeros(100))) == pytest.approx(100 * 100.0, rel=1e-6)


def test_random_rotation_orthogonal_and_deterministic():
    d = 7
    r = F.random_rotation(3, d)
    assert r.shape == (d, d)
    rn = np.asarray(r, dtype=np.float64)
    np.testing.assert_allclose(rn.T @ rn, np.eye(d), atol=1e-6)
    np.testing.assert_allclose(rn @ rn.T, np.eye(d), atol=1e-6)
    assert abs(abs(np.linalg.det(rn)) - 1.0) < 1e-5
    np.testing.assert_array_equal(np.asarray(F.random_rotation(3, d)), rn)
    assert not np.allclose(np.asarray(F.random_rotation(4, d)), rn)
    # The seed picks the same matrix with x64 on (up to the final float32 cast).
    with jax.enable_x64(True):
        r64 = np.asarray(F.random_rotation(3, d))
    np.testing.assert_allclose(r64, rn, atol=1e-7)


def test_rotation_seed_equals_explicit_matrix(rng):
    d = 5
    x = rng.normal(size=(6, d)).astype(np.float32)
    by_seed = F.make("ellipsoid", d, shift=0.5, rotation=11)
    by_matrix = F.make("ellipsoid", d, shift=0.5, rotation=np.asarray(F.random_rotation(11, d)))
    np.testing.assert_allclose(np.asarray(by_seed.fn(x)), np.asarray(by_matrix.fn(x)), rtol=1e-6)
    again = F.make("ellipsoid", d, shift=0.5, rotation=11)
    np.testing.assert_array_equal(np.asarray(by_seed.fn(x)), np.asarray(again.fn(x)))


def test_rotation_keeps_sphere_and_changes_ellipsoid(rng):
    d = 6
    x = rng.normal(size=(10, d)).astype(np.float32)
    rot_sphere = F.make("sphere", d, rotation=5)
    np.testing.assert_allclose(
        np.asarray(jax.jit(rot_sphere.fn)(x)), np.asarray(JIT["sphere"](x)), rtol=1e-5
    )
    rot_ell = F.make("ellipsoid", d, rotation=5)
    plain = np.asarray(JIT["ellipsoid"](x))
    rotated = np.asarray(jax.jit(rot_ell.fn)(x))
    assert np.max(np.abs(rotated - plain) / plain) > 0.1
    # And it is exactly f(R x) with the seeded matrix.
    r = np.asarray(F.random_rotation(5, d), dtype=np.float64)
    np.testing.assert_allclose(rotated, np.asarray(JIT["ellipsoid"]((x @ r.T).astype(np.float32))), rtol=1e-5)
    np.testing.assert_allclose(float(rot_ell.fn(rot_ell.optimum)), 0.0, atol=1e-6)


@pytest.mark.parametrize("name", ["rosenbrock", "schwefel", "styblinski_tang"])
def test_rotation_keeps_optimum_for_noncentred_functions(name):
    d = 4
    obj = F.make(name, d, rotation=9)
    np.testing.assert_allclose(np.asarray(obj.optimum), RAW_OPTIMUM[name], rtol=1e-7)
    fn = jax.jit(obj.fn)
    np.testing.assert_allclose(float(fn(obj.optimum)), obj.optimum_value, atol=f32_atol(name, d))
    assert float(fn(obj.optimum + 0.3)) > obj.optimum_value


def test_as_fitness_negates_objective(rng):
    obj = F.make("rastrigin", 4, shift=1.0, rotation=2)
    fitness = F.as_fitness(obj)
    x = jnp.asarray(rng.normal(size=4), dtype=jnp.float32)
    assert float(fitness(x)) == pytest.approx(-float(obj.fn(x)), rel=1e-6)
    assert float(fitness(obj.optimum)) == pytest.approx(-obj.optimum_value, abs=1e-5)
    plain = F.as_fitness(F.sphere)
    assert float(plain({"a": jnp.array([1.0, 2.0]), "b": jnp.array(3.0)})) == pytest.approx(-14.0)


def test_as_fitness_dict_pytree_under_vmap(rng):
    obj = F.make("ellipsoid", 9, shift=0.2, rotation=1)
    fitness = F.as_fitness(obj)
    pop = {
        "w": jnp.asarray(rng.normal(size=(5, 2, 3)), dtype=jnp.float32),
        "b": jnp.asarray(rng.normal(size=(5, 3)), dtype=jnp.float32),
    }
    scores = jax.vmap(fitness)(pop)
    assert scores.shape == (5,)
    # ravel_pytree orders dict leaves by sorted key: "b" then "w".
    flat = jnp.concatenate([pop["b"], pop["w"].reshape(5, 6)], axis=1)
    np.testing.assert_allclose(np.asarray(scores), -np.asarray(jax.jit(obj.fn)(flat)), rtol=1e-6)
    np.testing.assert_allclose(
        np.asarray(jax.jit(jax.vmap(fitness))(pop)), np.asarray(scores), rtol=1e-6
    )


# ---------------------------------------------------------------------------
# Error messages.
# ---------------------------------------------------------------------------


def test_unknown_name_lists_allowed_and_suggests():
    with pytest.raises(ValueError, match=r"Unknown objective name 'rastrigen'") as info:
        F.make("rastrigen", 3)
    msg = str(info.value)
    assert "allowed names" in msg
    for name in F.NAMES:
        assert repr(name) in msg
    assert "Did you mean 'rastrigin'?" in msg
    with pytest.raises(ValueError, match=r"allowed names: \['sphere'") as info:
        F.make("zzzz", 3)
    assert "Did you mean" not in str(info.value)
    with pytest.raises(TypeError, match=r"name must be a str"):
        F.make(3, 3)


@pytest.mark.parametrize("dimension", [0, -2, 2.5, True, "3", None])
def test_bad_dimension(dimension):
    with pytest.raises(ValueError, match=r"dimension must be a positive int"):
        F.make("sphere", dimension)


def test_dimension_accepts_numpy_int_and_rosenbrock_needs_two():
    assert F.make("sphere", np.int64(3)).dimension == 3
    with pytest.raises(ValueError, match=r"dimension must be >= 2 for rosenbrock, got 1"):
        F.make("rosenbrock", 1)
    with pytest.raises(ValueError, match=r"rosenbrock: x must have shape \[\.\.\., d\] with d >= 2"):
        F.rosenbrock(jnp.ones((4, 1)))


def test_bad_shift():
    with pytest.raises(ValueError, match=r"shift must be a float or an array of shape \(3,\), got shape \(2,\)"):
        F.make("sphere", 3, shift=np.zeros(2))
    with pytest.raises(ValueError, match=r"shift must be a float or an array of shape \(3,\), got shape \(3, 1\)"):
        F.make("sphere", 3, shift=np.zeros((3, 1)))
    with pytest.raises(ValueError, match=r"shift must be finite"):
        F.make("sphere", 3, shift=float("nan"))
    with pytest.raises(TypeError, match=r"shift must be None, a float"):
        F.make("sphere", 3, shift="abc")
    with pytest.raises(TypeError, match=r"shift must be None, a float"):
        F.make("sphere", 3, shift=True)
    with pytest.raises(TypeError, match=r"shift must be None, a float or a concrete array"):
        jax.jit(lambda s: F.make("sphere", 3, shift=s).fn(jnp.zeros(3)))(jnp.zeros(3))


def test_bad_rotation():
    with pytest.raises(ValueError, match=r"rotation must have shape \(3, 3\), got shape \(2, 2\)"):
        F.make("ellipsoid", 3, rotation=np.eye(2))
    with pytest.raises(ValueError, match=r"rotation must be orthogonal"):
        F.make("ellipsoid", 3, rotation=2.0 * np.eye(3))
    with pytest.raises(ValueError, match=r"rotation must be finite"):
        F.make("ellipsoid", 3, rotation=np.full((3, 3), np.nan))
    with pytest.raises(TypeError, match=r"rotation must be None, an int seed or a \[3, 3\] orthogonal array"):
        F.make("ellipsoid", 3, rotation=1.5)
    with pytest.raises(TypeError, match=r"rotation must be None, an int seed"):
        F.make("ellipsoid", 3, rotation="identity")
    with pytest.raises(TypeError, match=r"rotation must be None, an int seed"):
        F.make("ellipsoid", 3, rotation=True)
    # Nearly orthogonal (within 1e-4) is accepted.
    F.make("ellipsoid", 3, rotation=np.eye(3) + 1e-6)
    with pytest.raises(TypeError, match=r"rotation seed must be an int"):
        F.random_rotation(1.5, 3)


def test_bad_inputs_to_functions_and_fitness():
    with pytest.raises(ValueError, match=r"sphere: x must have shape \[\.\.\., d\]"):
        F.sphere(jnp.float32(1.0))
    obj = F.make("sphere", 3)
    with pytest.raises(ValueError, match=r"sphere: x must have shape \[\.\.\., 3\], got shape \(2, 4\)"):
        obj.fn(jnp.zeros((2, 4)))
    with pytest.raises(ValueError, match=r"params flatten to 4 values but the objective has dimension 3"):
        F.as_fitness(obj)({"a": jnp.zeros(4)})
    with pytest.raises(TypeError, match=r"objective_or_fn must be an Objective or a callable"):
        F.as_fitness(3)
