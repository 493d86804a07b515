"""float64 end to end: every solver keeps float64 params, state and fitness under ``jax_enable_x64``, and the
ranking solvers resolve a sphere with offset 1e3 down to 1e-10, which float32 cannot (its resolution at 1e3 is
6e-5). The float32 pitfall's warnings fire where it is detectable and stay silent where it is not there."""

from __future__ import annotations

import warnings

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from evojax_rl import solvers
from evojax_rl.optimize import optimize
from evojax_rl.solvers import base

OFFSET = 1e3
DIMENSION = 5


def offset_sphere(x):
    return -(OFFSET + jnp.sum(x**2))


# (factory options, generations): enough for float64 to pass 1e-10 with room to spare.
CONVERGING = {
    "cma_es": (dict(pop_size=10, sigma=0.5), 300),
    "sep_cma_es": (dict(pop_size=10, sigma=0.5), 300),
    "snes": (dict(pop_size=10, sigma=0.5), 500),
    "one_plus_one_es": (dict(sigma=0.5), 2500),
}
OTHERS = {
    "openai_es": dict(pop_size=8, sigma=0.1),
    "pepg": dict(pop_size=8),
    "ars": dict(pop_size=8),
    "simple_ga": dict(pop_size=8),
}


def center_distance(name, dtype):
    options, generations = CONVERGING[name]
    solver = solvers.get(name)(**options)
    result = optimize(solver, offset_sphere, jnp.full(DIMENSION, 1.0, dtype), generations=generations,
                      key=jax.random.PRNGKey(0))
    return float(jnp.sum(solver.center(result.state) ** 2)), result


@pytest.mark.parametrize("name", CONVERGING)
def test_float64_resolves_what_float32_cannot(name):
    with jax.enable_x64(True):
        distance64, result = center_distance(name, jnp.float64)
        leaves = [leaf for leaf in jax.tree_util.tree_leaves(result.state) if jnp.issubdtype(leaf.dtype, jnp.floating)]
        assert {leaf.dtype for leaf in leaves} == {jnp.dtype(jnp.float64)}
        assert result.metrics.best_fitness.dtype == jnp.float64
    assert distance64 < 1e-10, distance64
    # The same run in float32 stalls where 1e3 + |x|^2 stops changing in float32 (|x|^2 ~ 1e-4 .. 1e-5).
    distance32, _ = center_distance(name, jnp.float32)
    assert distance32 > 1e-8, distance32


@pytest.mark.parametrize("name", OTHERS)
def test_every_solver_keeps_float64(name):
    with jax.enable_x64(True):
        solver = solvers.get(name)(**OTHERS[name])
        result = optimize(solver, lambda p: offset_sphere(p["w"]), {"w": jnp.full(DIMENSION, 1.0, jnp.float64)},
                          generations=3,
                          key=jax.random.PRNGKey(1))
        population, _ = solver.ask(jax.random.PRNGKey(2), result.state)
        dtypes = {leaf.dtype for leaf in jax.tree_util.tree_leaves((result.state, population))
                  if jnp.issubdtype(leaf.dtype, jnp.floating)}
        assert dtypes == {jnp.dtype(jnp.float64)}, (name, dtypes)
        assert solver.best(result.state)[1].dtype == jnp.float64


@pytest.fixture
def fresh_warnings(monkeypatch):
    monkeypatch.setattr(base, "_PRECISION_WARNED", set())


def test_float32_fitness_for_float64_params_warns_once(fresh_warnings):
    with jax.enable_x64(True):
        solver = solvers.cma_es(pop_size=6, sigma=0.5)
        state = solver.init(jax.random.PRNGKey(0), jnp.zeros(3, jnp.float64))
        population, _ = solver.ask(jax.random.PRNGKey(1), state)
        fitness = jnp.zeros(6, jnp.float32)
        with pytest.warns(UserWarning, match="cma_es: tell received float32 fitness for float64 params"):
            jax.eval_shape(solver.tell, state, population, fitness)
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            jax.eval_shape(solver.tell, state, population, fitness)            # once per solver, not per trace
            jax.eval_shape(solver.tell, state, population, fitness.astype(jnp.float64))


def test_float64_numpy_fitness_merged_by_the_cast_warns(fresh_warnings):
    solver = solvers.snes(pop_size=6, sigma=0.5)
    state = solver.init(jax.random.PRNGKey(0), jnp.zeros(3, jnp.float32))
    population, _ = solver.ask(jax.random.PRNGKey(1), state)
    resolvable = -(79.48 + np.linspace(0, 1e-2, 6))             # BBOB f1's f_opt plus resolvable differences
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        base.check_fitness(resolvable, 6, solver="snes", params_dtype=jnp.float32)
    unresolvable = -(79.48 + np.linspace(0, 1e-7, 6))
    with pytest.warns(UserWarning, match=r"snes: tell received float64 fitness that becomes float32.*ties"):
        solver.tell(state, population, unresolvable)
