"""One tell of every solver against its reference implementation's formula, written out here in NumPy.

Each test takes a fixed population (the solver's own ``ask``, so that the mirrored structure is the solver's)
and a fixed fitness vector, and recomputes the update the way the reference code does it -- estool's ``es.py``
for PEPG and its centred ranks, OpenAI's evolution-strategies-starter for OpenAI-ES, modestyachts/ARS for ARS,
Hansen's tutorial and pycma for (sep-)CMA-ES, Schaul et al. for SNES, Hansen, Arnold & Auger for the (1+1)-ES,
Such et al. for the GA -- independently of the library's code (no library function is called on the reference
side). A change to any update rule fails here loudly.
"""

from __future__ import annotations

import math

import cma
import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

from evojax_rl import shaping, solvers

KEY = jax.random.PRNGKey(33)
PARAMS = np.array([0.4, -0.7, 1.2, 0.05, -1.5])
# Returns of order 100: a scale at which an update that wrongly depends on it shows.
FITNESS = np.array([120.0, -35.0, 310.0, 48.0, 95.0, -120.0, 230.0, 12.0, 60.0, 180.0, -80.0, 5.0])


def ask_once(solver, params=PARAMS, key=KEY):
    """(state before tell, population [P, D] float64, the population as the solver returned it)."""
    state = solver.init(key, jnp.asarray(params, jnp.float32))
    population, state = solver.ask(key, state)
    return state, np.asarray(population, np.float64), population


def tell_once(solver, fitness=FITNESS, params=PARAMS, key=KEY):
    state, population, raw = ask_once(solver, params, key)
    return state, population, solver.tell(state, raw, jnp.asarray(fitness[: solver.pop_size], jnp.float32))


def estool_centered_ranks(x):
    """estool's compute_ranks / compute_centered_ranks (es.py), verbatim in NumPy."""
    ranks = np.empty(len(x), dtype=int)
    ranks[x.argsort()] = np.arange(len(x))
    return ranks.astype(np.float64) / (x.size - 1) - 0.5


# ----------------------------------------------------------------------------------------------------------
# PEPG: estool's PEPG.tell, average_baseline=True, sigma part.


def estool_pepg_sigma(mu, sigma, epsilon, reward, *, rank_fitness, sigma_alpha, sigma_max_change, sigma_decay,
                      sigma_limit):
    """estool es.py, PEPG.tell: the adaptive-sigma block (epsilon: the first half of the mirrored noise)."""
    batch = epsilon.shape[0]
    b = np.mean(reward)
    stdev_reward = 1.0 if rank_fitness else reward.std()
    S = (epsilon * epsilon - (sigma * sigma).reshape(1, -1)) / sigma.reshape(1, -1)
    reward_avg = (reward[:batch] + reward[batch:]) / 2.0
    delta_sigma = np.dot(reward_avg - b, S) / (2 * batch * stdev_reward)
    change = np.clip(sigma_alpha * delta_sigma, -sigma_max_change * sigma, sigma_max_change * sigma)
    sigma = sigma + change
    sigma[sigma > sigma_limit] *= sigma_decay
    return sigma


@pytest.mark.parametrize("ranked", [False, True], ids=["raw", "ranked"])
def test_pepg_sigma_step_is_estools(ranked):
    options = {"sigma_alpha": 0.2, "sigma_max_change": 0.2, "sigma_decay": 0.999, "sigma_limit": 0.01}
    solver = solvers.pepg(12, sigma=0.1, **options,
                          shaping=shaping.centered_rank() if ranked else shaping.identity())
    _, population, state = tell_once(solver)
    epsilon = population[:6] - PARAMS
    reward = estool_centered_ranks(FITNESS) if ranked else FITNESS
    expected = estool_pepg_sigma(PARAMS, np.full(5, 0.1), epsilon, reward, rank_fitness=ranked, **options)
    np.testing.assert_allclose(state.sigma, expected, rtol=1e-5)
    # At this scale the raw step stays inside the +-20 % clip only because it is divided by the std.
    assert np.all(np.abs(np.asarray(state.sigma) / 0.999 - 0.1) < 0.02 - 1e-6)


def test_pepg_sigma_step_does_not_depend_on_the_fitness_scale():
    solver = solvers.pepg(12, sigma=0.1, shaping=shaping.identity())
    small = tell_once(solver, FITNESS / 100)[2].sigma
    np.testing.assert_allclose(tell_once(solver)[2].sigma, small, rtol=1e-5)


def test_pepg_ranks_with_weight_decay_stay_unnormalised_as_estools_rank_fitness():
    chained = shaping.chain(shaping.centered_rank(), shaping.weight_decay(0.01))
    assert shaping.is_rank_based(chained) and not shaping.is_rank_based(shaping.z_score())
    solver = solvers.pepg(12, sigma=0.1, sigma_decay=1.0, shaping=chained)
    _, population, state = tell_once(solver)
    reward = estool_centered_ranks(FITNESS) - 0.01 * np.mean(population**2, axis=1)   # compute_weight_decay
    expected = estool_pepg_sigma(PARAMS, np.full(5, 0.1), population[:6] - PARAMS, reward, rank_fitness=True,
                                 sigma_alpha=0.2, sigma_max_change=0.2, sigma_decay=1.0, sigma_limit=0.01)
    np.testing.assert_allclose(state.sigma, expected, rtol=1e-5)


def test_pepg_elite_count_is_floored_as_estool():
    # 0.45 * 8 = 3.6: estool's int(popsize * elite_ratio) keeps 3 candidates, where rounding kept 4.
    solver = solvers.pepg(8, elite_ratio=0.45, shaping=shaping.identity())
    _, population, state = tell_once(solver)
    elite = np.argsort(FITNESS[:8])[::-1][:3]                    # estool: idx = argsort(reward)[::-1][:elite]
    np.testing.assert_allclose(state.mean, population[elite].mean(axis=0), rtol=1e-5, atol=1e-6)
    with pytest.raises(ValueError, match=r"pepg: elite_ratio \* pop_size = 0.8 selects no elite"):
        solvers.pepg(8, elite_ratio=0.1)


def test_pepg_mean_step_is_the_symmetric_gradient():
    solver = solvers.pepg(12, sigma=0.1, optimizer=optax.sgd(1.0))
    _, population, state = tell_once(solver)
    reward = estool_centered_ranks(FITNESS)
    epsilon = population[:6] - PARAMS
    # estool's change_mu = rT . epsilon, here divided by the 2 * pairs candidates (eq. 10 of the paper).
    expected = PARAMS + (reward[:6] - reward[6:]) @ epsilon / 12
    np.testing.assert_allclose(state.mean, expected, rtol=1e-5, atol=1e-6)


# ----------------------------------------------------------------------------------------------------------
# OpenAI-ES: evolution-strategies-starter, es_distributed/es.py (the master's update) and optimizers.py (Adam).


class StarterAdam:
    """es_distributed/optimizers.py, Adam._compute_step, in float64."""

    def __init__(self, dim, stepsize, beta1=0.9, beta2=0.999, epsilon=1e-08):
        self.stepsize, self.beta1, self.beta2, self.epsilon = stepsize, beta1, beta2, epsilon
        self.m, self.v, self.t = np.zeros(dim), np.zeros(dim), 0

    def update(self, theta, globalg):
        self.t += 1
        a = self.stepsize * np.sqrt(1 - self.beta2**self.t) / (1 - self.beta1**self.t)
        self.m = self.beta1 * self.m + (1 - self.beta1) * globalg
        self.v = self.beta2 * self.v + (1 - self.beta2) * (globalg * globalg)
        return theta - a * self.m / (np.sqrt(self.v) + self.epsilon)


def starter_globalg(theta, noise, returns, l2coeff):
    """es.py: centred ranks over all 2 * pairs returns, g = sum (F+ - F-) eps / returns.size, -g + l2 theta."""
    pairs = noise.shape[0]
    returns_n2 = np.stack([returns[:pairs], returns[pairs:]], axis=1)
    proc = estool_centered_ranks(returns_n2.ravel()).reshape(returns_n2.shape)   # compute_centered_ranks
    g = (proc[:, 0] - proc[:, 1]) @ noise / returns_n2.size
    return -g + l2coeff * theta


def test_openai_es_with_adam_takes_the_starters_steps_with_l2coeff():
    """The ant/humanoid settings (sigma 0.02 constant, Adam 0.01, l2coeff 0.005): three updates, step for step."""
    solver = solvers.openai_es(12, sigma=0.02, sigma_decay=1.0, sigma_limit=0.02, learning_rate=0.01,
                               weight_decay=0.005)
    state = solver.init(KEY, jnp.asarray(PARAMS, jnp.float32))
    theta, adam = PARAMS.copy(), StarterAdam(5, 0.01)
    for generation in range(3):
        population, state_asked = solver.ask(jax.random.fold_in(KEY, generation), state)
        fitness = np.roll(FITNESS, generation)
        noise = (np.asarray(population, np.float64)[:6] - theta) / 0.02
        theta = adam.update(theta, starter_globalg(theta, noise, fitness, 0.005))
        state = solver.tell(state_asked, population, jnp.asarray(fitness, jnp.float32))
        np.testing.assert_allclose(state.mean, theta, rtol=1e-5, atol=1e-6)


def test_openai_es_weight_decay_is_l2coeff_before_the_division_by_sigma():
    """With plain SGD the optimiser's input is visible: the starter's -g + l2coeff * theta, divided by sigma."""
    for sigma in (0.1, 0.01):
        solver = solvers.openai_es(12, sigma=sigma, sigma_limit=sigma, optimizer=optax.sgd(1.0),
                                   weight_decay=0.005)
        _, population, state = tell_once(solver)
        noise = (population[:6] - PARAMS) / sigma
        np.testing.assert_allclose(state.mean, PARAMS - starter_globalg(PARAMS, noise, FITNESS, 0.005) / sigma,
                                   rtol=1e-5, atol=1e-6)


def test_openai_es_learning_rate_takes_an_optax_schedule():
    """A schedule as learning_rate gives the numbers of the keywords that build estool's schedule, bitwise, with
    the state of optax.adam(float)."""
    from evojax_rl.solvers.openai_es import estool_schedule

    keywords = solvers.openai_es(12, learning_rate=0.02, learning_rate_decay=0.9, learning_rate_limit=0.01)
    scheduled = solvers.openai_es(12, learning_rate=estool_schedule(0.02, 0.9, 0.01))
    decayed_by_optax = solvers.openai_es(12, learning_rate=optax.exponential_decay(0.02, 1, 0.9, end_value=0.01))
    states = [s.init(KEY, jnp.asarray(PARAMS, jnp.float32)) for s in (keywords, scheduled, decayed_by_optax)]
    for generation in range(8):
        key = jax.random.fold_in(KEY, generation)
        for index, solver in enumerate((keywords, scheduled, decayed_by_optax)):
            population, asked = solver.ask(key, states[index])
            states[index] = solver.tell(asked, population, jnp.asarray(np.roll(FITNESS, generation), jnp.float32))
    np.testing.assert_array_equal(states[1].mean, states[0].mean)
    np.testing.assert_allclose(states[2].mean, states[0].mean, rtol=1e-6)
    constant = solvers.openai_es(12).init(KEY, jnp.asarray(PARAMS, jnp.float32))
    for state in states:
        assert jax.tree_util.tree_structure(state) == jax.tree_util.tree_structure(constant)
    with pytest.raises(ValueError, match="openai_es: learning_rate_decay and learning_rate_limit build a schedule "
                                         "from a float learning_rate"):
        solvers.openai_es(12, learning_rate=estool_schedule(0.02, 0.9), learning_rate_decay=0.9)


# ----------------------------------------------------------------------------------------------------------
# ARS: modestyachts/ARS, code/ars.py (ARSLearner.aggregate_rollouts and train_step) with its SGD optimiser.


def modestyachts_ars_step(w, deltas, rollout_rewards, *, deltas_used, step_size, scale_by_std=True):
    """ars.py: top deltas by np.percentile of the max rewards, rewards / their std, g_hat / deltas used."""
    num_deltas = deltas.shape[0]
    max_rewards = np.max(rollout_rewards, axis=1)
    idx = np.arange(max_rewards.size)[max_rewards >= np.percentile(max_rewards, 100 * (1 - deltas_used / num_deltas))]
    rewards = rollout_rewards[idx, :]
    if scale_by_std:
        rewards = rewards / np.std(rewards)
    g_hat = (rewards[:, 0] - rewards[:, 1]) @ deltas[idx] / idx.size
    return w + step_size * g_hat                     # optimizers.SGD: step = -stepsize * (-g_hat)


@pytest.mark.parametrize("variant,top", [("V2", None), ("V1-t", 2), ("V2-t", 4), ("BRS", None)])
def test_ars_step_is_modestyachts(variant, top):
    solver = solvers.ars(12, sigma=0.03, learning_rate=0.02, variant=variant, top_directions=top)
    _, population, state = tell_once(solver)
    deltas = (population[:6] - PARAMS) / 0.03
    np.testing.assert_allclose(population[6:] - PARAMS, -0.03 * deltas, atol=1e-6)   # theta -+ nu delta
    rollout_rewards = np.stack([FITNESS[:6], FITNESS[6:]], axis=1)
    expected = modestyachts_ars_step(PARAMS, deltas, rollout_rewards, deltas_used=top or 6, step_size=0.02,
                                     scale_by_std=variant != "BRS")
    np.testing.assert_allclose(state.mean, expected, rtol=1e-5, atol=1e-6)
    assert solver.normalize_obs is variant.startswith("V2")


# ----------------------------------------------------------------------------------------------------------
# CMA-ES and sep-CMA-ES: the tutorial's first generation (C = I, p = 0), constants from pycma or written out.


def tutorial_constants(n, lam):
    """Hansen's tutorial, Table 1, written out (no library code)."""
    raw = np.log((lam + 1) / 2) - np.log(np.arange(1, lam + 1))
    mu = lam // 2
    mueff = raw[:mu].sum() ** 2 / (raw[:mu] ** 2).sum()
    c_sigma = (mueff + 2) / (n + mueff + 5)
    d_sigma = 1 + 2 * max(0, math.sqrt((mueff - 1) / (n + 1)) - 1) + c_sigma
    c_c = (4 + mueff / n) / (n + 4 + 2 * mueff / n)
    c_1 = 2 / ((n + 1.3) ** 2 + mueff)
    c_mu = min(1 - c_1, 2 * (0.25 + mueff + 1 / mueff - 2) / ((n + 2) ** 2 + mueff))
    weights = np.where(np.arange(lam) < mu, raw / raw[:mu].sum(), 0.0)
    return {"weights": weights, "mu": mu, "mueff": mueff, "c_sigma": c_sigma, "d_sigma": d_sigma, "c_c": c_c,
            "c_1": c_1, "c_mu": c_mu}


def first_cma_generation(mean, sigma, population, fitness, k, *, diagonal):
    """Eq. 41-47 from C = I and zero paths; k: the constants. Returns (mean, sigma, C or diag(C), p_sigma, p_c)."""
    n = mean.size
    chi_n = math.sqrt(n) * (1 - 1 / (4 * n) + 1 / (21 * n**2))
    y = (population[np.argsort(-fitness, kind="stable")] - mean) / sigma
    y_w = k["weights"][: k["mu"]] @ y[: k["mu"]]
    p_sigma = math.sqrt(k["c_sigma"] * (2 - k["c_sigma"]) * k["mueff"]) * y_w
    new_sigma = sigma * math.exp(np.clip(k["c_sigma"] / k["d_sigma"] * (np.linalg.norm(p_sigma) / chi_n - 1), -1, 1))
    h_sigma = float(np.linalg.norm(p_sigma) / math.sqrt(1 - (1 - k["c_sigma"]) ** 2) < (1.4 + 2 / (n + 1)) * chi_n)
    p_c = h_sigma * math.sqrt(k["c_c"] * (2 - k["c_c"]) * k["mueff"]) * y_w
    delta_h = (1 - h_sigma) * k["c_c"] * (2 - k["c_c"])
    w = k["weights"]
    w_circ = np.where(w >= 0, w, w * n / np.sum(y**2, axis=1))
    decay = 1 + k["c_1"] * delta_h - k["c_1"] - k["c_mu"] * w.sum()
    if diagonal:
        covariance = decay + k["c_1"] * p_c**2 + k["c_mu"] * w_circ @ y**2
    else:
        covariance = decay * np.eye(n) + k["c_1"] * np.outer(p_c, p_c) + k["c_mu"] * (y.T * w_circ) @ y
    return mean + sigma * y_w, new_sigma, covariance, p_sigma, p_c


@pytest.mark.parametrize("constants", ["tutorial", "pycma"])
def test_cma_es_first_generation_with_either_constant_set(constants):
    es = cma.CMAEvolutionStrategy(5 * [0.0], 1.0, {"popsize": 12, "verbose": -9, "seed": 1})
    if constants == "pycma":   # every constant read from pycma's own objects
        k = {"weights": np.asarray(es.sp.weights), "mu": es.sp.weights.mu, "mueff": es.sp.weights.mueff,
             "c_sigma": es.adapt_sigma.cs, "d_sigma": es.adapt_sigma.damps, "c_c": es.sp.cc, "c_1": es.sp.c1,
             "c_mu": es.sp.cmu}
    else:
        k = tutorial_constants(5, 12)
        raw = np.log(6.5) - np.log(np.arange(1, 13))   # active weights, eq. 53, written out
        alpha = min(1 + k["c_1"] / k["c_mu"], 1 + 2 * (raw[6:].sum() ** 2 / (raw[6:] ** 2).sum()) / (k["mueff"] + 2),
                    (1 - k["c_1"] - k["c_mu"]) / (5 * k["c_mu"]))
        k["weights"] = np.concatenate([k["weights"][:6], alpha * raw[6:] / np.abs(raw[6:]).sum()])
    solver = solvers.cma_es(12, sigma=0.5, constants=constants)
    _, population, state = tell_once(solver)
    mean, sigma, covariance, p_sigma, p_c = first_cma_generation(PARAMS, 0.5, population, FITNESS, k, diagonal=False)
    np.testing.assert_allclose(state.mean, mean, rtol=1e-5, atol=1e-6)
    assert float(state.sigma) == pytest.approx(sigma, rel=1e-5)
    np.testing.assert_allclose(state.path_sigma, p_sigma, rtol=1e-4, atol=1e-6)
    np.testing.assert_allclose(state.path_c, p_c, rtol=1e-4, atol=1e-6)
    np.testing.assert_allclose(state.covariance, covariance, rtol=1e-4, atol=1e-6)


def test_sep_cma_es_first_generation():
    n = 5
    k = tutorial_constants(n, 12)
    k["c_1"] = k["c_1"] * (n + 2) / 3                       # Ros & Hansen (2008), section 3
    k["c_mu"] = min(1 - k["c_1"], k["c_mu"] * (n + 2) / 3)
    solver = solvers.sep_cma_es(12, sigma=0.5)
    _, population, state = tell_once(solver)
    mean, sigma, diagonal, p_sigma, p_c = first_cma_generation(PARAMS, 0.5, population, FITNESS, k, diagonal=True)
    np.testing.assert_allclose(state.path_sigma, p_sigma, rtol=1e-4, atol=1e-6)
    np.testing.assert_allclose(state.mean, mean, rtol=1e-5, atol=1e-6)
    assert float(state.sigma) == pytest.approx(sigma, rel=1e-5)
    np.testing.assert_allclose(state.covariance, diagonal, rtol=1e-4, atol=1e-6)
    np.testing.assert_allclose(state.scales, np.sqrt(diagonal), rtol=1e-4, atol=1e-6)
    np.testing.assert_allclose(state.path_c, p_c, rtol=1e-4, atol=1e-6)


# ----------------------------------------------------------------------------------------------------------
# SNES (Schaul et al. 2011, Algorithm 2), the (1+1)-ES (Hansen, Arnold & Auger 2015, Algorithm 3), the GA.


def test_snes_step_is_the_papers():
    solver = solvers.snes(12, sigma=0.7)
    _, population, state = tell_once(solver)
    s = (population - PARAMS) / 0.7
    rank = np.empty(12, int)
    rank[np.argsort(-FITNESS)] = np.arange(1, 13)                      # 1 = best
    raw = np.maximum(0, math.log(12 / 2 + 1) - np.log(rank))
    u = raw / raw.sum() - 1 / 12
    eta_sigma = (3 + math.log(5)) / (5 * math.sqrt(5))
    np.testing.assert_allclose(state.mean, PARAMS + 0.7 * u @ s, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(state.sigma, 0.7 * np.exp(eta_sigma / 2 * u @ (s**2 - 1)), rtol=1e-5)


def test_one_plus_lambda_es_scores_the_parent_then_applies_the_one_fifth_rule():
    solver = solvers.one_plus_one_es(4, sigma=0.5)
    d = math.sqrt(5 + 1)
    _, population, state = tell_once(solver, fitness=np.array([10.0, 12.0, 3.0, 10.0]))
    np.testing.assert_array_equal(population[0], np.float32(PARAMS))  # slot 0 was the parent
    # Offspring 1 (12 >= 10) replaces the parent; 2 of the 3 offspring succeeded.
    np.testing.assert_allclose(state.mean, population[1], rtol=0, atol=0)
    assert float(state.parent_fitness) == 12.0
    assert float(state.sigma) == pytest.approx(0.5 * math.exp((2 / 3 - 0.2) / d), rel=1e-6)
    population, asked = solver.ask(jax.random.PRNGKey(1), state)
    state = solver.tell(asked, population, jnp.array([11.0, 13.0, 1.0, 2.0]))
    np.testing.assert_array_equal(state.mean, population[1])          # all four slots are offspring now
    assert float(state.sigma) == pytest.approx(0.5 * math.exp((2 / 3 - 0.2) / d) * math.exp((1 / 4 - 0.2) / d),
                                               rel=1e-6)


def test_simple_ga_tell_keeps_the_generation_and_the_next_ask_copies_its_elite():
    solver = solvers.simple_ga(12, sigma=0.1, sigma_decay=0.9, sigma_limit=0.01, elite_ratio=0.25)
    _, population, state = tell_once(solver)
    np.testing.assert_array_equal(state.population, np.float32(population))
    np.testing.assert_array_equal(state.fitness, np.float32(FITNESS))
    assert float(state.sigma) == pytest.approx(0.09)
    children, _ = solver.ask(jax.random.PRNGKey(5), state)
    elite = np.argsort(-FITNESS, kind="stable")[:3]                    # Such et al.: the elite is kept unchanged
    np.testing.assert_array_equal(children[:3], np.float32(population[elite]))
    # Truncation selection from the best 10 % (at least one): every child descends from the best candidate.
    np.testing.assert_allclose(children[3:], np.broadcast_to(population[elite[0]], (9, 5)), atol=0.5)
