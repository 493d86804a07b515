"""Behaviour every solver promises: convergence on 10-D sphere, NaN robustness, determinism, jit/vmap/scan.

Each solver's compiled run (4 seeds vmapped, a lax.scan over generations) is built once per module and
shared by the tests that read it.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from evojax_rl import solvers
from evojax_rl.optimize import generation_step, optimize

DIMENSION = 10
START = 3.0  # every run starts at 3 * ones(10): sphere value 90
SEEDS = 4
NAN_RATE = 0.1

# Hyperparameters, generation budget and the threshold on sphere(center) that every one of 4 seeds must reach.
# These are the documented guarantees (docs/solvers.md, "What the tests guarantee"): a solver that regresses fails
# here.
SPHERE = {
    "openai_es": (dict(pop_size=32, sigma=0.5, sigma_decay=0.99, sigma_limit=0.01, learning_rate=0.1), 300, 1e-1),
    "pepg": (dict(pop_size=32, sigma=0.5, learning_rate=0.1, sigma_limit=0.001), 300, 1e-2),
    "cma_es": (dict(dimension=DIMENSION, sigma=1.0), 300, 1e-8),
    "sep_cma_es": (dict(dimension=DIMENSION, sigma=1.0), 300, 1e-8),
    "simple_ga": (dict(pop_size=32, sigma=0.3, sigma_decay=0.99, sigma_limit=0.001), 300, 1e-2),
    "ars": (dict(pop_size=32, sigma=0.05, learning_rate=0.1, top_directions=8), 300, 1e-1),
    "one_plus_one_es": (dict(sigma=1.0), 1000, 1e-6),
    "snes": (dict(dimension=DIMENSION, sigma=1.0), 300, 1e-8),
}


def sphere(x):
    return jnp.sum(x**2)


def build(name):
    kwargs, _, _ = SPHERE[name]
    return solvers.get(name)(**kwargs)


def make_run(solver, generations):
    """Compiled: (keys [S], nan_rate) -> (final states, (best [S, G], sphere(center) [S, G])); a fraction nan_rate
    of the fitness values is replaced by NaN. The rate is an argument, so one program serves both runs."""
    params = jnp.full(DIMENSION, START)

    def fitness_fn(x):
        return -sphere(x)

    def one_seed(key, nan_rate):
        state = solver.init(key, params)

        def step(state, generation):
            gen_key = jax.random.fold_in(key, generation)
            population, state = solver.ask(gen_key, state)
            fitness = jax.vmap(fitness_fn)(population)
            failed = jax.random.bernoulli(jax.random.fold_in(gen_key, 1), nan_rate, fitness.shape)
            fitness = jnp.where(failed, jnp.nan, fitness)
            state = solver.tell(state, population, fitness)
            return state, (solver.best(state)[1], sphere(solver.center(state)))

        return jax.lax.scan(step, state, jnp.arange(generations))

    return jax.jit(jax.vmap(one_seed, in_axes=(0, None)))


def seed_keys():
    return jax.random.split(jax.random.PRNGKey(2024), SEEDS)


@pytest.fixture(scope="module")
def programs():
    """name -> that solver's compiled run (make_run), built on first use."""
    cache = {}

    def get(name):
        if name not in cache:
            cache[name] = make_run(build(name), SPHERE[name][1])
        return cache[name]

    return get


@pytest.fixture(scope="module")
def runs(programs):
    """name -> {nan_rate: (states, best_history [S, G], center_sphere [S, G])}, computed on first use."""
    cache = {}

    def get(name, nan_rate=0.0):
        if (name, nan_rate) not in cache:
            states, (best, center) = programs(name)(seed_keys(), nan_rate)
            cache[name, nan_rate] = (states, np.asarray(best), np.asarray(center))
        return cache[name, nan_rate]

    return get


@pytest.mark.parametrize("name", solvers.NAMES)
def test_reaches_threshold_on_sphere(runs, name):
    _, _, threshold = SPHERE[name]
    _, _, center = runs(name)
    assert center.shape[0] == SEEDS
    assert np.all(center[:, -1] < threshold), f"{name}: final sphere(center) per seed {center[:, -1]}"
    assert np.all(center[:, 0] > threshold), "the threshold must not be met at the start"


@pytest.mark.parametrize("name", solvers.NAMES)
def test_best_never_gets_worse(runs, name):
    _, best, _ = runs(name)
    assert np.all(np.diff(best, axis=1) >= 0)
    _, best_nan, _ = runs(name, NAN_RATE)
    assert np.all(np.isfinite(best_nan[:, -1]))
    assert np.all(np.diff(best_nan, axis=1) >= 0)


@pytest.mark.parametrize("name", solvers.NAMES)
def test_ten_percent_nan_fitness(runs, name):
    _, _, threshold = SPHERE[name]
    states, _, center = runs(name, NAN_RATE)
    for leaf in jax.tree_util.tree_leaves(states):
        if jnp.issubdtype(leaf.dtype, jnp.floating):
            # -inf is the legitimate "no fitness yet" marker; NaN must never appear.
            assert not np.any(np.isnan(np.asarray(leaf))), f"{name}: NaN in the state"
    # Failures cost evaluations, so allow a looser threshold (one order of magnitude).
    assert np.all(center[:, -1] < 10 * threshold), f"{name}: {center[:, -1]}"


@pytest.mark.parametrize("name", solvers.NAMES)
def test_seeds_differ_and_runs_repeat(runs, programs, name):
    states, best, center = runs(name)
    # vmap over 4 seeds: independent runs, so their trajectories differ.
    assert len({float(c) for c in center[:, 10]}) == SEEDS
    # Running the compiled program again on the same keys is bitwise identical, and the NaN run differs.
    _, (best_again, center_again) = programs(name)(seed_keys(), 0.0)
    np.testing.assert_array_equal(np.asarray(center_again), center)
    np.testing.assert_array_equal(np.asarray(best_again), best)
    assert not np.array_equal(runs(name, NAN_RATE)[2], center)


@pytest.mark.parametrize("name", solvers.NAMES)
def test_each_function_jits_and_matches_eager(name):
    solver = build(name)
    params = {"w": jnp.full((2, 3), 0.5), "b": jnp.arange(4, dtype=jnp.float32)}
    key = jax.random.PRNGKey(3)
    state = solver.init(key, params)
    state_jit = jax.jit(solver.init)(key, params)
    for a, b in zip(jax.tree_util.tree_leaves(state), jax.tree_util.tree_leaves(state_jit)):
        np.testing.assert_array_equal(a, b)
    population, state = solver.ask(key, state)
    population_jit, _ = jax.jit(solver.ask)(key, state_jit)
    assert population["w"].shape == (solver.pop_size, 2, 3)
    assert population["b"].shape == (solver.pop_size, 4)
    np.testing.assert_allclose(population["w"], population_jit["w"], rtol=1e-6, atol=1e-6)
    fitness = -jnp.sum(population["w"] ** 2, axis=(1, 2)) - jnp.sum(population["b"] ** 2, axis=1)
    told = solver.tell(state, population, fitness)
    told_jit = jax.jit(solver.tell)(state, population, fitness)
    # Eigenvectors of (nearly) equal eigenvalues are not unique: compare B D^2 B^T instead of B itself.
    eigen = {"eigenvectors", "scales"}
    for field in set(told._fields) - eigen:
        for a, b in zip(jax.tree_util.tree_leaves(getattr(told, field)),
                        jax.tree_util.tree_leaves(getattr(told_jit, field))):
            np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-6, err_msg=field)
    if "eigenvectors" in told._fields and told.eigenvectors.ndim == 2:
        rebuilt = [s.eigenvectors * s.scales**2 @ s.eigenvectors.T for s in (told, told_jit)]
        np.testing.assert_allclose(rebuilt[0], rebuilt[1], rtol=1e-4, atol=1e-5)
    center = jax.jit(solver.center)(told)
    assert jax.tree_util.tree_structure(center) == jax.tree_util.tree_structure(params)
    best_params, best_fitness = jax.jit(solver.best)(told)
    assert float(best_fitness) == pytest.approx(float(jnp.max(fitness)))
    index = int(jnp.argmax(fitness))
    np.testing.assert_array_equal(best_params["w"], population["w"][index])


@pytest.mark.parametrize("name", solvers.NAMES)
def test_best_is_minus_inf_before_any_tell(name):
    solver = build(name)
    state = solver.init(jax.random.PRNGKey(0), jnp.zeros(DIMENSION))
    _, fitness = solver.best(state)
    assert float(fitness) == -np.inf


def test_optimize_resumes_bitwise():
    """Two chunks of 30 generations (start=30 for the second) equal one run of 60."""
    solver = build("cma_es")
    key = jax.random.PRNGKey(11)
    params = jnp.full(DIMENSION, START)
    whole = optimize(solver, lambda x: -sphere(x), params, generations=60, key=key)
    first = optimize(solver, lambda x: -sphere(x), params, generations=30, key=key)
    second = optimize(solver, lambda x: -sphere(x), None, generations=30, key=key, state=first.state, start=30)
    joined = np.concatenate([first.metrics.center_fitness, second.metrics.center_fitness])
    np.testing.assert_array_equal(joined, whole.metrics.center_fitness)
    np.testing.assert_array_equal(second.state.covariance, whole.state.covariance)


def test_generation_step_is_scannable_and_vmappable_over_states():
    solver = build("openai_es")
    params = jnp.full(DIMENSION, START)
    keys = jax.random.split(jax.random.PRNGKey(5), 3)
    states = jax.vmap(solver.init)(keys, jnp.broadcast_to(params, (3, DIMENSION)))

    def run(state, key):
        step = generation_step(solver, lambda x: -sphere(x), key)
        return jax.lax.scan(step, state, jnp.arange(5))

    states, metrics = jax.jit(jax.vmap(run))(states, keys)
    assert metrics.best_fitness.shape == (3, 5)
    assert states.mean.shape == (3, DIMENSION)
    assert np.all(np.asarray(metrics.max_fitness) <= np.asarray(metrics.best_fitness) + 1e-6)


def test_optimize_rejects_bad_generations():
    with pytest.raises(ValueError, match="generations must be an int >= 1, got 0"):
        optimize(build("snes"), lambda x: -sphere(x), jnp.zeros(3), generations=0, key=jax.random.PRNGKey(0))
