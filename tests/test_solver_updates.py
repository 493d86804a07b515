"""One ask/tell of each solver against the paper's update computed by hand in numpy (float64 references)."""

from __future__ import annotations

import math

import cma
import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

from evojax_rl import shaping, solvers
from evojax_rl.solvers.cma_es import cma_constants, default_pop_size

KEY = jax.random.PRNGKey(7)
FITNESS = np.array([0.3, -1.2, 2.5, 0.0, 1.1, -0.4, 0.9, 1.7])


def one_generation(solver, params, fitness=FITNESS):
    state = solver.init(KEY, params)
    population, state = solver.ask(KEY, state)
    new_state = solver.tell(state, population, jnp.asarray(fitness, jnp.float32))
    return state, np.asarray(population, np.float64), new_state


def test_openai_es_step_is_the_papers_gradient():
    mean = jnp.array([0.5, -1.0, 2.0])
    solver = solvers.openai_es(8, sigma=0.5, sigma_decay=0.9, sigma_limit=0.1, optimizer=optax.sgd(1.0),
                               weight_decay=0.2, shaping=shaping.identity())
    _, population, state = one_generation(solver, mean)
    noise = (population - np.asarray(mean)) / 0.5
    np.testing.assert_allclose(noise[:4], -noise[4:], atol=1e-6)   # mirrored pairs
    gradient = noise.T @ FITNESS / (8 * 0.5)
    # sgd(1): mean - (-g + wd * mean) / sigma with g = eps^T F / n: the weight decay is OpenAI's l2coeff.
    expected = np.asarray(mean) + gradient - 0.2 / 0.5 * np.asarray(mean)
    np.testing.assert_allclose(state.mean, expected, rtol=1e-5, atol=1e-5)
    assert float(state.sigma) == pytest.approx(0.45)
    # The floor holds.
    state = solver.tell(state._replace(sigma=jnp.float32(0.105)), jnp.asarray(population, jnp.float32),
                        jnp.asarray(FITNESS, jnp.float32))
    assert float(state.sigma) == pytest.approx(0.1)


def test_openai_es_learning_rate_decays_to_its_floor_as_estool():
    """Adam (float64 by hand) with step sizes 0.01, 0.005, then the floor 0.003 (0.01 * 0.5^2 = 0.0025)."""
    solver = solvers.openai_es(8, sigma=0.5, sigma_decay=1.0, sigma_limit=0.5, learning_rate=0.01,
                               learning_rate_decay=0.5, learning_rate_limit=0.003, shaping=shaping.identity())
    mean = np.array([0.5, -1.0, 2.0])
    state = solver.init(KEY, jnp.asarray(mean, jnp.float32))
    m, v = np.zeros(3), np.zeros(3)
    for t, (key, step_size) in enumerate(zip(jax.random.split(KEY, 3), (0.01, 0.005, 0.003)), start=1):
        population, state = solver.ask(key, state)
        state = solver.tell(state, population, jnp.asarray(FITNESS, jnp.float32))
        update = -((np.asarray(population, np.float64) - mean) / 0.5).T @ FITNESS / (8 * 0.5)
        m, v = 0.9 * m + 0.1 * update, 0.999 * v + 0.001 * update ** 2
        mean = mean - step_size * (m / (1 - 0.9 ** t)) / (np.sqrt(v / (1 - 0.999 ** t)) + 1e-8)
        np.testing.assert_allclose(state.mean, mean, rtol=1e-5, atol=1e-6)
    # The state is optax.adam's own (no second counter), so constant- and decaying-step states load either way.
    constant = solvers.openai_es(8, sigma=0.5, learning_rate=0.01, shaping=shaping.identity())
    assert jax.tree_util.tree_structure(state) == jax.tree_util.tree_structure(
        constant.init(KEY, jnp.asarray(mean, jnp.float32)))


def test_pepg_mean_and_sigma_updates():
    mean = jnp.array([1.0, 0.0, -1.0])
    solver = solvers.pepg(8, sigma=0.3, sigma_alpha=0.2, sigma_max_change=0.2, sigma_decay=1.0,
                          optimizer=optax.sgd(1.0), shaping=shaping.identity())
    _, population, state = one_generation(solver, mean)
    eps = population[:4] - np.asarray(mean)
    np.testing.assert_allclose(population[4:] - np.asarray(mean), -eps, atol=1e-6)
    r_plus, r_minus = FITNESS[:4], FITNESS[4:]
    expected_mean = np.asarray(mean) + eps.T @ (r_plus - r_minus) / 8
    np.testing.assert_allclose(state.mean, expected_mean, rtol=1e-5, atol=1e-6)
    score = (eps**2 - 0.3**2) / 0.3
    # Raw (not rank) fitness: estool divides the sigma step by the rewards' standard deviation.
    delta = ((r_plus + r_minus) / 2 - FITNESS.mean()) @ score / (8 * FITNESS.std())
    expected_sigma = 0.3 + np.clip(0.2 * delta, -0.06, 0.06)
    np.testing.assert_allclose(state.sigma, expected_sigma, rtol=1e-5)


def test_pepg_elite_moves_mean_to_elite_average():
    solver = solvers.pepg(8, elite_ratio=0.25, shaping=shaping.identity())
    _, population, state = one_generation(solver, jnp.zeros(3))
    elite = np.argsort(-FITNESS)[:2]
    np.testing.assert_allclose(state.mean, population[elite].mean(axis=0), rtol=1e-5, atol=1e-7)


def test_ars_v1_t_and_brs_steps():
    mean = jnp.array([0.2, 0.4])
    solver = solvers.ars(8, sigma=0.1, learning_rate=0.05, top_directions=2, variant="V1-t")
    _, population, state = one_generation(solver, mean)
    delta = (population[:4] - np.asarray(mean)) / 0.1
    r_plus, r_minus = FITNESS[:4], FITNESS[4:]
    top = np.argsort(-np.maximum(r_plus, r_minus))[:2]
    sigma_r = np.std(np.concatenate([r_plus[top], r_minus[top]]))
    expected = np.asarray(mean) + 0.05 / (2 * sigma_r) * (r_plus[top] - r_minus[top]) @ delta[top]
    np.testing.assert_allclose(state.mean, expected, rtol=1e-4)
    brs = solvers.ars(8, sigma=0.1, learning_rate=0.05, variant="BRS")
    _, population, state = one_generation(brs, mean)
    delta = (population[:4] - np.asarray(mean)) / 0.1
    expected = np.asarray(mean) + 0.05 / 4 * (r_plus - r_minus) @ delta
    np.testing.assert_allclose(state.mean, expected, rtol=1e-4)


def test_snes_natural_gradient_step():
    mean = jnp.array([1.0, -2.0, 0.5])
    solver = solvers.snes(8, sigma=0.7)
    _, population, state = one_generation(solver, mean)
    s = (population - np.asarray(mean)) / 0.7
    utilities = np.asarray(shaping.nes_utilities()(jnp.asarray(FITNESS, jnp.float32)), np.float64)
    eta_sigma = (3 + math.log(3)) / (5 * math.sqrt(3))
    np.testing.assert_allclose(state.mean, np.asarray(mean) + 0.7 * utilities @ s, rtol=1e-5)
    np.testing.assert_allclose(state.sigma, 0.7 * np.exp(eta_sigma / 2 * utilities @ (s**2 - 1)), rtol=1e-5)


def test_one_plus_one_es_success_rule():
    solver = solvers.one_plus_one_es(sigma=0.5)
    n = 4
    state = solver.init(KEY, jnp.zeros(n))
    damping = math.sqrt(n + 1)
    # Algorithm 3 scores x_0 first: the first generation is the parent itself, and sigma does not move.
    population, state = solver.ask(KEY, state)
    np.testing.assert_array_equal(population[0], np.zeros(n))
    state = solver.tell(state, population, jnp.array([-4.0]))
    assert float(state.parent_fitness) == -4.0 and float(state.sigma) == 0.5
    np.testing.assert_array_equal(state.mean, np.zeros(n))
    population, state = solver.ask(jax.random.PRNGKey(9), state)
    assert np.all(np.asarray(population[0]) != 0)                      # an offspring from now on
    state = solver.tell(state, population, jnp.array([-3.0]))          # better than the parent: a success
    assert float(state.sigma) == pytest.approx(0.5 * math.exp(0.8 / damping), rel=1e-6)
    np.testing.assert_array_equal(state.mean, population[0])
    parent = state.mean
    population, state = solver.ask(jax.random.PRNGKey(8), state)
    state = solver.tell(state, population, jnp.array([-5.0]))          # worse: a failure
    assert float(state.sigma) == pytest.approx(0.5 * math.exp(0.8 / damping) * math.exp(-0.2 / damping), rel=1e-6)
    np.testing.assert_array_equal(state.mean, parent)
    state = solver.tell(state, population, jnp.array([jnp.nan]))       # failure with NaN: nothing changes
    np.testing.assert_array_equal(state.mean, parent)
    assert float(state.parent_fitness) == -3.0


def test_simple_ga_keeps_elites_and_selects_from_the_top():
    pop = 20
    solver = solvers.simple_ga(pop, sigma=1e-4, sigma_limit=1e-4, elite_ratio=0.1, truncation_ratio=0.2)
    state = solver.init(KEY, jnp.zeros(3))
    parents = jax.random.normal(KEY, (pop, 3)) * 10
    fitness = jnp.arange(pop, dtype=jnp.float32)      # candidate 19 best
    state = solver.tell(state, parents, fitness)
    children, _ = solver.ask(jax.random.PRNGKey(1), state)
    np.testing.assert_array_equal(children[:2], parents[jnp.array([19, 18])])   # 2 elites, unchanged
    distance = np.linalg.norm(np.asarray(children[2:])[:, None] - np.asarray(parents)[None], axis=2)
    nearest = distance.argmin(axis=1)
    assert set(nearest.tolist()) <= {16, 17, 18, 19}                          # truncation: top 20%
    np.testing.assert_array_equal(solver.center(state), parents[19])


def test_simple_ga_roulette_tournament_and_crossover():
    pop = 16
    parents = jax.random.normal(KEY, (pop, 6)) * 10
    # One candidate has all the (shifted) fitness mass: roulette must pick it every time.
    fitness = jnp.zeros(pop).at[5].set(10.0)
    roulette = solvers.simple_ga(pop, sigma=1e-4, sigma_limit=1e-4, selection="roulette")
    state = roulette.tell(roulette.init(KEY, jnp.zeros(6)), parents, fitness)
    children, _ = roulette.ask(KEY, state)
    np.testing.assert_array_equal(children[0], parents[5])                   # the elite
    np.testing.assert_allclose(children[2:], np.broadcast_to(parents[5], children[2:].shape), atol=1e-2)
    # A tournament of the whole population (size = pop, drawn with replacement) is won by a top candidate.
    tournament = solvers.simple_ga(pop, sigma=1e-4, sigma_limit=1e-4, selection="tournament", tournament_size=64)
    state = tournament.tell(tournament.init(KEY, jnp.zeros(6)), parents, jnp.arange(pop, dtype=jnp.float32))
    children, _ = tournament.ask(KEY, state)
    np.testing.assert_allclose(children[2:], np.broadcast_to(parents[-1], children[2:].shape), atol=1e-2)
    # Uniform crossover: every gene of a child comes from one of the parents at that position.
    uniform = solvers.simple_ga(pop, sigma=1e-4, sigma_limit=1e-4, crossover="uniform", truncation_ratio=1.0)
    state = uniform.tell(uniform.init(KEY, jnp.zeros(6)), parents, jnp.arange(pop, dtype=jnp.float32))
    children, _ = uniform.ask(KEY, state)
    gene_distance = np.abs(np.asarray(children)[:, None, :] - np.asarray(parents)[None, :, :]).min(axis=1)
    assert np.all(gene_distance < 1e-2)
    mixed = [len({int(np.abs(parents[:, g] - c[g]).argmin()) for g in range(6)}) for c in np.asarray(children[2:])]
    assert max(mixed) >= 2, "uniform crossover never mixed two parents"


def test_cma_constants_match_pycma_and_the_tutorial():
    for n, lam in [(10, 10), (20, 12), (100, 400), (5, 8)]:
        c = cma_constants(n, lam)
        es = cma.CMAEvolutionStrategy(n * [0.0], 1.0, {"popsize": lam, "verbose": -9, "seed": 1})
        np.testing.assert_allclose(c.weights, np.asarray(es.sp.weights), rtol=1e-12, atol=1e-15)
        assert c.mueff == pytest.approx(es.sp.weights.mueff, rel=1e-12)
        assert c.c_1 == pytest.approx(es.sp.c1, rel=1e-12)
        assert c.c_mu == pytest.approx(es.sp.cmu, rel=1e-12)
        assert c.c_c == pytest.approx(es.sp.cc, rel=1e-12)
        assert c.decomposition_gap == pytest.approx(es.sm.lazy_update_gap, rel=1e-12)
        # pycma's step-size constants differ slightly from the tutorial's (eq. 55), which we follow.
        assert c.c_sigma == pytest.approx((c.mueff + 2) / (n + c.mueff + 5), rel=1e-12)
        expected_d = 1 + 2 * max(0, math.sqrt((c.mueff - 1) / (n + 1)) - 1) + c.c_sigma
        assert c.d_sigma == pytest.approx(expected_d, rel=1e-12)
    assert default_pop_size(10) == 10 and default_pop_size(100) == 17 and default_pop_size(1000) == 24


def test_cma_first_generation_matches_the_tutorial_by_hand():
    n, lam = 4, 8
    solver = solvers.cma_es(lam, sigma=0.5)
    mean = np.array([1.0, -1.0, 0.5, 0.0])
    _, population, state = one_generation(solver, jnp.asarray(mean, jnp.float32))
    c = cma_constants(n, lam)
    order = np.argsort(-FITNESS)
    y = (population[order] - mean) / 0.5
    y_w = c.weights[: c.mu] @ y[: c.mu]
    np.testing.assert_allclose(state.mean, mean + 0.5 * y_w, rtol=1e-5, atol=1e-6)
    p_sigma = math.sqrt(c.c_sigma * (2 - c.c_sigma) * c.mueff) * y_w            # C = I at the start
    np.testing.assert_allclose(state.path_sigma, p_sigma, rtol=1e-4, atol=1e-6)
    sigma = 0.5 * math.exp(np.clip(c.c_sigma / c.d_sigma * (np.linalg.norm(p_sigma) / c.chi_n - 1), -1, 1))
    assert float(state.sigma) == pytest.approx(sigma, rel=1e-5)
    h_sigma = float(np.linalg.norm(p_sigma) / math.sqrt(1 - (1 - c.c_sigma) ** 2) < (1.4 + 2 / (n + 1)) * c.chi_n)
    p_c = h_sigma * math.sqrt(c.c_c * (2 - c.c_c) * c.mueff) * y_w
    np.testing.assert_allclose(state.path_c, p_c, rtol=1e-4, atol=1e-6)
    w_circ = np.where(c.weights >= 0, c.weights, c.weights * n / np.sum(y**2, axis=1))
    delta_h = (1 - h_sigma) * c.c_c * (2 - c.c_c)
    covariance = ((1 + c.c_1 * delta_h - c.c_1 - c.c_mu * c.weights.sum()) * np.eye(n)
                  + c.c_1 * np.outer(p_c, p_c) + c.c_mu * (y.T * w_circ) @ y)
    np.testing.assert_allclose(state.covariance, covariance, rtol=1e-4, atol=1e-6)
    # n = 4 decomposes every generation: B D^2 B^T is C.
    rebuilt = np.asarray(state.eigenvectors * state.scales**2 @ state.eigenvectors.T)
    np.testing.assert_allclose(rebuilt, covariance, rtol=1e-4, atol=1e-5)


def test_sep_cma_es_uses_the_faster_diagonal_learning_rates():
    n, lam = 6, 8
    solver = solvers.sep_cma_es(lam, sigma=1.0)
    mean = np.zeros(n)
    _, population, state = one_generation(solver, jnp.zeros(n))
    c = cma_constants(n, lam, active=False)
    c_1, c_mu = c.c_1 * (n + 2) / 3, min(1 - c.c_1 * (n + 2) / 3, c.c_mu * (n + 2) / 3)
    y = population[np.argsort(-FITNESS)] - mean
    y_w = c.weights[: c.mu] @ y[: c.mu]
    h = float(np.linalg.norm(math.sqrt(c.c_sigma * (2 - c.c_sigma) * c.mueff) * y_w)
              / math.sqrt(1 - (1 - c.c_sigma) ** 2) < (1.4 + 2 / (n + 1)) * c.chi_n)
    p_c = h * math.sqrt(c.c_c * (2 - c.c_c) * c.mueff) * y_w
    delta_h = (1 - h) * c.c_c * (2 - c.c_c)
    diagonal = (1 + c_1 * delta_h - c_1 - c_mu) * np.ones(n) + c_1 * p_c**2 + c_mu * c.weights[: c.mu] @ y[: c.mu] ** 2
    assert np.all(c.weights[c.mu:] == 0)
    np.testing.assert_allclose(state.covariance, diagonal, rtol=1e-4)
    np.testing.assert_allclose(state.scales, np.sqrt(diagonal), rtol=1e-4)


@pytest.mark.parametrize("pop_size", [1, 4])
def test_one_plus_one_es_started_at_the_optimum_never_leaves_it(pop_size):
    """Hansen, Arnold & Auger (2015), Algorithm 3 evaluates f(x_0) first: no offspring can beat the optimum."""
    solver = solvers.one_plus_one_es(pop_size, sigma=1.0)
    optimum = jnp.array([1.0, -2.0, 0.5])

    def step(state, key):
        population, state = solver.ask(key, state)
        state = solver.tell(state, population, -jnp.sum((population - optimum) ** 2, axis=1))
        return state, (state.mean, state.sigma)

    state, (means, sigmas) = jax.jit(lambda s: jax.lax.scan(step, s, jax.random.split(KEY, 30)))(
        solver.init(KEY, optimum))
    np.testing.assert_array_equal(means, np.broadcast_to(optimum, means.shape))
    assert float(state.parent_fitness) == 0.0
    # Every offspring fails, so sigma shrinks by exp(-0.2 / d) per generation after the first.
    damping = math.sqrt(3 + 1)
    first = 1.0 if pop_size == 1 else math.exp(-0.2 / damping)   # pop 4: three offspring in the first generation
    np.testing.assert_allclose(sigmas[-1], first * math.exp(-0.2 / damping) ** 29, rtol=1e-5)


def test_ars_variants_state_their_observation_normalisation():
    expected = {"V1": False, "V1-t": False, "V2": True, "V2-t": True, "BRS": False}
    for variant, normalize_obs in expected.items():
        top = {"top_directions": 2} if variant.endswith("-t") else {}
        assert solvers.ars(8, variant=variant, **top).normalize_obs is normalize_obs, variant
    assert solvers.ars(8).normalize_obs is True                          # the default is V2 ...
    assert solvers.ars(8, top_directions=2).normalize_obs is True        # ... and V2-t with top directions
    assert solvers.openai_es(8).normalize_obs is None                    # no requirement from the others


def test_ars_step_rule_still_runs_the_same_step_without_a_normalisation_requirement():
    mean = jnp.array([0.2, 0.4])
    for step_rule, variant in (("v2", "V2-t"), ("v1", "V1-t")):
        with pytest.warns(DeprecationWarning, match=r"ars: step_rule='v\d' chooses the step alone; give "
                                                    r"variant=V1-t or V2-t"):
            old = solvers.ars(8, sigma=0.1, top_directions=2, step_rule=step_rule)
        assert old.normalize_obs is None
        np.testing.assert_array_equal(one_generation(old, mean)[2].mean,
                                      one_generation(solvers.ars(8, sigma=0.1, top_directions=2, variant=variant),
                                                     mean)[2].mean)
    with pytest.warns(DeprecationWarning, match="give variant=BRS"):
        brs = solvers.ars(8, step_rule="brs")
    np.testing.assert_array_equal(one_generation(brs, mean)[2].mean,
                                  one_generation(solvers.ars(8, variant="BRS"), mean)[2].mean)


@pytest.mark.parametrize("n", [10, 100])
@pytest.mark.parametrize("lam", [None, 64], ids=["default_lambda", "lambda_64"])
def test_cma_pycma_constants_are_pycmas(n, lam):
    """constants="pycma": c_sigma and d_sigma of pycma's CSA (es.adapt_sigma), the rest of es.sp."""
    lam = lam or default_pop_size(n)
    es = cma.CMAEvolutionStrategy(n * [0.0], 1.0, {"popsize": lam, "verbose": -9, "seed": 1})
    c = cma_constants(n, lam, constants="pycma")
    assert c.c_sigma == pytest.approx(es.adapt_sigma.cs, rel=1e-12)
    assert c.d_sigma == pytest.approx(es.adapt_sigma.damps, rel=1e-12)
    assert c.c_c == pytest.approx(es.sp.cc, rel=1e-12)
    assert c.c_1 == pytest.approx(es.sp.c1, rel=1e-12)
    assert c.c_mu == pytest.approx(es.sp.cmu, rel=1e-12)
    assert c.mueff == pytest.approx(es.sp.weights.mueff, rel=1e-12)
    np.testing.assert_allclose(c.weights, np.asarray(es.sp.weights), rtol=1e-12, atol=1e-15)
    tutorial = cma_constants(n, lam)
    assert c.c_sigma != pytest.approx(tutorial.c_sigma, rel=1e-3)    # the two sets do differ
    for field in ("mu", "mueff", "c_c", "c_1", "c_mu", "chi_n", "decomposition_gap"):   # only c_sigma, d_sigma
        assert getattr(c, field) == getattr(tutorial, field), field


def test_cma_constants_choice_is_checked():
    with pytest.raises(ValueError, match=r"cma_es: constants must be one of \('tutorial', 'pycma'\), got 'cma'"):
        solvers.cma_es(8, constants="cma")
    with pytest.raises(ValueError, match=r"sep_cma_es: constants must be one of \('tutorial', 'pycma'\)"):
        solvers.sep_cma_es(8, constants="hansen")
