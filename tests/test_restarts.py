"""IPOP and BIPOP restarts: restarts happen exactly when a run stops, IPOP doubles the population, BIPOP
follows pycma's budget rule between its regimes, the padded ask/tell protocol reproduces the compiled
restart scan, and restarts solve a multimodal function that a single run does not."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from evojax_rl import solvers
from evojax_rl.solvers import restarts

DIMENSION = 3
BASE_POP = 6


def rastrigin(x):
    return -(10 * x.shape[0] + jnp.sum(x**2 - 10 * jnp.cos(2 * np.pi * x)))


def uniform_start(key):
    return jax.random.uniform(key, (DIMENSION,), minval=-4.0, maxval=4.0)


def factory(pop_size):
    return solvers.cma_es(pop_size, sigma=2.0)


# The two long runs compile one CMA-ES per population rung; on a loaded 2-core machine that passes 30 s.
@pytest.fixture(scope="module")
def ipop_run():
    solver = restarts.ipop(factory, pop_size=BASE_POP, max_restarts=4, start=uniform_start)
    state, metrics = restarts.optimize(solver, rastrigin, jnp.full(DIMENSION, 3.0), generations=1500,
                                       key=jax.random.PRNGKey(0))
    return solver, state, jax.tree_util.tree_map(np.asarray, metrics)


@pytest.fixture(scope="module")
def bipop_run():
    solver = restarts.bipop(factory, pop_size=BASE_POP, max_restarts=4, start=uniform_start)
    state, metrics = restarts.optimize(solver, rastrigin, jnp.full(DIMENSION, 3.0), generations=2500,
                                       key=jax.random.PRNGKey(1))
    return solver, state, jax.tree_util.tree_map(np.asarray, metrics)


@pytest.mark.slow
def test_ipop_restarts_when_stop_fires_and_doubles_the_population(ipop_run):
    solver, state, metrics = ipop_run
    runs = metrics.runs
    assert runs[-1] >= 4, "3-D Rastrigin from [-4, 4]^3 should need several restarts in 1500 generations"
    new_run = np.flatnonzero(np.diff(runs)) + 1
    # A run starts exactly in the generation after one that stopped, and only then.
    np.testing.assert_array_equal(np.flatnonzero(metrics.stopped[:-1]) + 1, new_run)
    np.testing.assert_array_equal(np.diff(runs)[np.diff(runs) != 0], 1)
    expected_pop = BASE_POP * 2 ** np.minimum(runs - 1, 4)
    np.testing.assert_array_equal(metrics.pop_size, expected_pop)
    np.testing.assert_array_equal(metrics.evaluations, np.cumsum(metrics.pop_size))
    assert solver.populations == (6, 12, 24, 48, 96) and solver.pop_size == 96
    # The best never gets worse across restarts.
    assert np.all(np.diff(metrics.best_fitness) >= 0)


@pytest.mark.slow
def test_bipop_follows_pycmas_budget_rule(bipop_run):
    _, state, metrics = bipop_run
    starts = np.concatenate([[0], np.flatnonzero(np.diff(metrics.runs)) + 1])
    assert len(starts) >= 4
    small_budget = large_budget = 0
    small_runs = 0
    for index, begin in enumerate(starts):
        end = starts[index + 1] if index + 1 < len(starts) else len(metrics.runs)
        is_small = bool(metrics.small[begin])
        pop = int(metrics.pop_size[begin])
        assert np.all(metrics.pop_size[begin:end] == pop) and np.all(metrics.small[begin:end] == is_small)
        if index == 0:
            assert is_small and pop == BASE_POP                     # the first run is booked as small
        else:
            assert is_small == (small_budget < max(1, large_budget)), index
            small_runs += is_small
            exponent = index - small_runs
            if is_small:
                assert BASE_POP <= pop <= BASE_POP * 2**exponent
                # A small run gets at most half the large budget in generations (pycma's maxiter rule).
                if end < len(metrics.runs):
                    assert (end - begin) <= 0.5 * large_budget / pop + 1
            else:
                assert pop == BASE_POP * 2 ** min(exponent, 4)
        spent = int(metrics.pop_size[begin]) * (end - begin)
        small_budget, large_budget = (small_budget + spent, large_budget) if is_small else (
            small_budget, large_budget + spent)
    assert int(state.small_evaluations) == small_budget and int(state.large_evaluations) == large_budget
    assert int(state.evaluations) == small_budget + large_budget


@pytest.mark.slow
def test_padded_ask_tell_reproduces_the_compiled_scan():
    solver = restarts.bipop(factory, pop_size=BASE_POP, max_restarts=2, start=uniform_start)
    key = jax.random.PRNGKey(2)
    generations = 600
    _, metrics = restarts.optimize(solver, rastrigin, jnp.full(DIMENSION, 3.0), generations=generations, key=key)

    @jax.jit
    def loop(state):
        def body(state, generation):
            population, state = solver.ask(jax.random.fold_in(key, generation), state)
            # A host loop would evaluate only the first active_pop_size(state); the padding gets -inf here.
            active = jnp.arange(solver.pop_size) < solver.active_pop_size(state)
            fitness = jnp.where(active, jax.vmap(rastrigin)(population), -jnp.inf)
            state = solver.tell(state, population, fitness)
            return state, (state.best.fitness, state.runs)
        return jax.lax.scan(body, state, jnp.arange(generations))[1]

    best, runs = loop(solver.init(key, jnp.full(DIMENSION, 3.0)))
    assert int(runs[-1]) >= 2
    np.testing.assert_array_equal(np.asarray(best), np.asarray(metrics.best_fitness))
    np.testing.assert_array_equal(np.asarray(runs), np.asarray(metrics.runs))


@pytest.mark.slow
def test_restarts_solve_rastrigin_where_one_run_does_not(ipop_run, bipop_run):
    # One CMA-ES run of the same length from the same start stays in a local optimum.
    single = solvers.cma_es(BASE_POP, sigma=2.0)
    from evojax_rl.optimize import optimize
    result = optimize(single, rastrigin, jnp.full(DIMENSION, 3.0), generations=1500, key=jax.random.PRNGKey(0))
    assert -float(result.metrics.best_fitness[-1]) > 0.5
    for _, _, metrics in (ipop_run, bipop_run):
        assert -metrics.best_fitness[-1] < 1e-6, -metrics.best_fitness[-1]


def test_errors_name_the_argument():
    with pytest.raises(ValueError, match="ipop: max_restarts must be an int >= 0"):
        restarts.ipop(factory, pop_size=6, max_restarts=-1)
    with pytest.raises(ValueError, match="bipop: increase must be an int >= 2"):
        restarts.bipop(factory, pop_size=6, increase=1)
    with pytest.raises(ValueError, match=r"ipop: factory\(12\) must return a Solver with pop_size 12"):
        restarts.ipop(lambda p: solvers.cma_es(6), pop_size=6, max_restarts=1)
    with pytest.raises(ValueError, match="tolerances has unknown keys"):
        restarts.ipop(factory, pop_size=6, tolerances={"tolxx": 1.0})
    with pytest.raises(ValueError, match="must not depend on the population"):
        restarts.ipop(lambda p: solvers.simple_ga(p), pop_size=6, max_restarts=1).init(
            jax.random.PRNGKey(0), jnp.zeros(3))


def test_maxiter_restarts_double_the_population_fast():
    """The default suite's check: with maxiter 20 every run stops after 20 generations, and IPOP's next run has
    twice the population (then stays at the largest rung), from a fresh history."""
    solver = restarts.ipop(lambda p: solvers.sep_cma_es(p, sigma=1.0), pop_size=4, max_restarts=1,
                           tolerances={"maxiter": 20})
    state, metrics = restarts.optimize(solver, rastrigin, jnp.full(DIMENSION, 3.0), generations=50,
                                       key=jax.random.PRNGKey(3))
    np.testing.assert_array_equal(np.asarray(metrics.pop_size), [4] * 20 + [8] * 20 + [8] * 10)
    np.testing.assert_array_equal(np.flatnonzero(np.asarray(metrics.stopped)), [19, 39])
    assert int(state.history.generation) == 10 and int(state.evaluations) == 20 * 4 + 30 * 8
    assert "maxiter" in restarts.termination.criteria_names(state.stop_bits)
    assert bool(solver.finished(state)) is False
