"""Bad input fails in Python with a message that names the argument and what is allowed."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import optax
import pytest

from evojax_rl import solvers

KEY = jax.random.PRNGKey(0)
POPULATION_BASED = ["openai_es", "pepg", "cma_es", "sep_cma_es", "simple_ga", "ars", "snes"]


@pytest.mark.parametrize("name", POPULATION_BASED)
def test_pop_size_below_two(name):
    with pytest.raises(ValueError, match=rf"{name}: pop_size must be >= 2, got 1"):
        solvers.get(name)(pop_size=1)


def test_one_plus_one_es_allows_one_offspring_but_not_zero():
    assert solvers.one_plus_one_es().pop_size == 1
    with pytest.raises(ValueError, match="one_plus_one_es: pop_size must be >= 1, got 0"):
        solvers.one_plus_one_es(0)


@pytest.mark.parametrize("name", ["openai_es", "pepg", "ars"])
def test_odd_pop_size_with_mirrored_sampling(name):
    with pytest.raises(ValueError,
                       match=rf"{name}: pop_size must be even with antithetic \(mirrored\) sampling, got 7"):
        solvers.get(name)(pop_size=7)


def test_openai_es_odd_pop_size_is_fine_without_antithetic():
    assert solvers.openai_es(7, antithetic=False).pop_size == 7


@pytest.mark.parametrize("name", solvers.NAMES)
@pytest.mark.parametrize("sigma", [0.0, -0.1, float("nan")])
def test_sigma_must_be_positive(name, sigma):
    with pytest.raises(ValueError, match=rf"{name}: sigma must be finite and > 0, got"):
        solvers.get(name)(pop_size=8, sigma=sigma)


def test_non_number_hyperparameter():
    with pytest.raises(TypeError, match="openai_es: sigma must be a number, got '0.1'"):
        solvers.openai_es(8, sigma="0.1")
    with pytest.raises(TypeError, match="pop_size must be an int >= 2, got 8.0"):
        solvers.cma_es(8.0)


@pytest.mark.parametrize("name", solvers.NAMES)
def test_non_float_leaves(name):
    solver = solvers.get(name)(pop_size=8)
    with pytest.raises(TypeError,
                       match=r"every leaf of params must be a float array; \['layer'\]\['w'\] has dtype int32"):
        solver.init(KEY, {"layer": {"w": jnp.zeros(3, jnp.int32), "b": jnp.zeros(2)}})
    # A list of Python floats is a pytree of Python scalars, not of arrays: say so, with the leaf's path.
    with pytest.raises(TypeError, match=r"every leaf of params must be a float array; \[0\] has type float"):
        solver.init(KEY, [1.0, 2.0])


@pytest.mark.parametrize("name", solvers.NAMES)
def test_fitness_shape_and_dtype(name):
    solver = solvers.get(name)(pop_size=8)
    state = solver.init(KEY, jnp.zeros(3))
    population, state = solver.ask(KEY, state)
    pop = solver.pop_size
    wrong = rf"{name}: fitness must have shape \({pop},\) \(one value per candidate\), got \({pop + 1},\)"
    with pytest.raises(ValueError, match=wrong):
        solver.tell(state, population, jnp.zeros(pop + 1))
    with pytest.raises(ValueError, match=rf"fitness must have shape \({pop},\)"):
        jax.jit(solver.tell)(state, population, jnp.zeros((pop, 1)))
    with pytest.raises(TypeError, match=rf"{name}: fitness must be a float array of shape \({pop},\), got dtype int32"):
        solver.tell(state, population, jnp.zeros(pop, jnp.int32))


@pytest.mark.parametrize("name", solvers.NAMES)
def test_population_of_the_wrong_structure(name):
    solver = solvers.get(name)(pop_size=8)
    state = solver.init(KEY, {"w": jnp.zeros(3)})
    population, state = solver.ask(KEY, state)
    fitness = jnp.zeros(solver.pop_size)
    with pytest.raises(ValueError, match="population must have the structure of params"):
        solver.tell(state, population["w"], fitness)
    with pytest.raises(ValueError, match=r"population leaves must have shape \(pop_size, \*param_shape\)"):
        solver.tell(state, {"w": population["w"][:, :2]}, fitness)


def test_choice_arguments_suggest_the_closest_name():
    with pytest.raises(ValueError, match=r"simple_ga: selection must be one of \('truncation', 'roulette', "
                                         r"'tournament'\), got 'tournement'; did you mean 'tournament'\?"):
        solvers.simple_ga(8, selection="tournement")
    with pytest.raises(ValueError, match=r"simple_ga: crossover must be one of \('none', 'uniform', 'one_point'\)"):
        solvers.simple_ga(8, crossover="two_point")
    with pytest.raises(ValueError, match=r"ars: step_rule must be one of \('v1', 'v2', 'brs'\), got 'v3'"):
        solvers.ars(8, step_rule="v3")
    with pytest.raises(ValueError, match=r"ars: variant must be one of \('V1', 'V1-t', 'V2', 'V2-t', 'BRS'\), "
                                         r"got 'v2-t'; did you mean 'V2-t'\?"):
        solvers.ars(8, variant="v2-t", top_directions=2)
    with pytest.raises(ValueError, match=r"unknown solver 'cmaes': choose one of .*cma_es.*; did you mean 'cma_es'\?"):
        solvers.get("cmaes")


def test_other_hyperparameter_ranges():
    with pytest.raises(ValueError, match=r"openai_es: sigma_decay must lie in \(0.0, 1.0\], got 1.5"):
        solvers.openai_es(8, sigma_decay=1.5)
    with pytest.raises(ValueError, match=r"openai_es: sigma_limit \(0.5\) must not exceed sigma \(0.1\)"):
        solvers.openai_es(8, sigma_limit=0.5)
    with pytest.raises(TypeError, match="openai_es: optimizer must be an optax.GradientTransformation"):
        solvers.openai_es(8, optimizer="adam")
    with pytest.raises(ValueError, match=r"openai_es: learning_rate_decay must lie in \(0.0, 1.0\], got 0.0"):
        solvers.openai_es(8, learning_rate_decay=0.0)
    with pytest.raises(ValueError, match=r"openai_es: learning_rate_limit \(0.05\) must not exceed learning_rate "
                                         r"\(0.01\)"):
        solvers.openai_es(8, learning_rate_limit=0.05)
    with pytest.raises(ValueError, match="openai_es: learning_rate, learning_rate_decay and learning_rate_limit set "
                                         "the default Adam; with an optimizer of your own give it the step size"):
        solvers.openai_es(8, optimizer=optax.sgd(0.1), learning_rate_decay=0.99)
    with pytest.raises(ValueError, match=r"pepg: sigma_max_change must lie in \(0.0, 1.0\), got 1.0"):
        solvers.pepg(8, sigma_max_change=1.0)
    with pytest.raises(ValueError, match=r"simple_ga: elite_ratio must lie in \[0.0, 1.0\), got 1.0"):
        solvers.simple_ga(8, elite_ratio=1.0)
    with pytest.raises(ValueError, match=r"ars: top_directions must be an int in \[1, pop_size / 2 = 4\], got 5"):
        solvers.ars(8, top_directions=5)
    with pytest.raises(ValueError, match=r"ars: variant 'V2-t' keeps the top b directions: pass top_directions, "
                                         r"an int in \[1, pop_size / 2 = 4\]"):
        solvers.ars(8, variant="V2-t")
    with pytest.raises(ValueError, match=r"ars: variant 'V1' uses all 4 directions, but top_directions=2; use "
                                         r"variant V1-t or V2-t"):
        solvers.ars(8, variant="V1", top_directions=2)
    with pytest.raises(ValueError, match="ars: give variant or step_rule, not both"):
        solvers.ars(8, variant="V2", step_rule="v2")
    with pytest.raises(ValueError, match="cma_es: pass pop_size, or dimension so that the default"):
        solvers.cma_es()
    with pytest.raises(ValueError, match="cma_es: params has 3 scalars but dimension=4 was given"):
        solvers.cma_es(dimension=4).init(KEY, jnp.zeros(3))
    with pytest.raises(TypeError, match="shaping must be a callable"):
        solvers.snes(8, shaping="centered_rank")


def test_resolve_normalize_obs_follows_the_solver_and_refuses_a_contradiction():
    from evojax_rl.solvers.base import resolve_normalize_obs

    v1, v2 = solvers.ars(8, variant="V1"), solvers.ars(8, variant="V2")
    assert resolve_normalize_obs(v2, None) is True and resolve_normalize_obs(v1, None) is False
    assert resolve_normalize_obs(v1, False) is False and resolve_normalize_obs(v2, True) is True
    cma = solvers.cma_es(8)                                  # no requirement: the setting, else the default
    assert resolve_normalize_obs(cma, None) is True and resolve_normalize_obs(cma, False) is False
    assert resolve_normalize_obs(cma, None, default=False) is False
    with pytest.raises(ValueError, match=r"ars: this solver requires normalize_obs=False \(its algorithm's "
                                         r"observation normalisation\), but normalize_obs=True was given; leave "
                                         r"normalize_obs unset"):
        resolve_normalize_obs(v1, True)
