"""CMA-ES against pycma, the reference implementation: same population, same start, same target.

Median function evaluations to reach f - f* < 1e-8 over 10 seeds must be within 1.2x pycma's, on 10-D
Rosenbrock and on a 20-D rotated ellipsoid (condition 1e6). Our 10 seeds run vmapped in one compiled program.
"""

from __future__ import annotations

import cma
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from evojax_rl import functions, solvers

TARGET = 1e-8
SEEDS = 10
CASES = {
    "rosenbrock-10": (functions.make("rosenbrock", 10), np.zeros(10), 0.5, 2000),
    "rotated-ellipsoid-20": (functions.make("ellipsoid", 20, rotation=3), np.ones(20), 1.0, 2000),
}


def evaluations_ours(objective, start, sigma, generations):
    solver = solvers.cma_es(dimension=objective.dimension, sigma=sigma)

    def run(key):
        state = solver.init(key, jnp.asarray(start, jnp.float32))

        def step(state, generation):
            population, state = solver.ask(jax.random.fold_in(key, generation), state)
            state = solver.tell(state, population, -objective.fn(population))
            return state, -solver.best(state)[1]

        return jax.lax.scan(step, state, jnp.arange(generations))[1]

    best = np.asarray(jax.jit(jax.vmap(run))(jax.random.split(jax.random.PRNGKey(0), SEEDS)))
    evaluations = []
    for history in best - objective.optimum_value:
        reached = np.flatnonzero(history < TARGET)
        evaluations.append((reached[0] + 1) * solver.pop_size if reached.size else np.inf)
    return np.array(evaluations), solver.pop_size


def evaluations_pycma(objective, start, sigma, pop_size, max_evaluations):
    batch_fn = jax.jit(objective.fn)
    evaluations = []
    for seed in range(SEEDS):
        es = cma.CMAEvolutionStrategy(list(start), sigma, {
            "popsize": pop_size, "seed": seed + 1, "verbose": -9, "maxfevals": max_evaluations,
            "ftarget": objective.optimum_value + TARGET,
            # Only the target and the budget stop a run, as on our side.
            "tolfun": 0, "tolx": 0, "tolfunhist": 0, "tolflatfitness": 10**9, "tolstagnation": 10**9,
        })
        while not es.stop():
            candidates = es.ask()
            values = np.asarray(batch_fn(jnp.asarray(np.array(candidates), jnp.float32)), np.float64)
            es.tell(candidates, values.tolist())
        evaluations.append(es.countevals if es.best.f - objective.optimum_value < TARGET else np.inf)
    return np.array(evaluations)


@pytest.mark.parametrize("case", list(CASES))
def test_median_evaluations_within_1_2x_of_pycma(case):
    objective, start, sigma, generations = CASES[case]
    ours, pop_size = evaluations_ours(objective, start, sigma, generations)
    reference = evaluations_pycma(objective, start, sigma, pop_size, generations * pop_size)
    assert pop_size == 4 + int(3 * np.log(objective.dimension))
    ratio = np.median(ours) / np.median(reference)
    print(f"{case}: ours median {np.median(ours)}, pycma median {np.median(reference)}, ratio {ratio:.3f}")
    assert np.isfinite(np.median(ours)), f"{case}: fewer than half of our runs reached {TARGET}: {ours}"
    assert ratio <= 1.2, f"{case}: ours {sorted(ours)} vs pycma {sorted(reference)}"


@pytest.mark.slow   # a convergence run: 800 generations of 2,000 candidates in 100-D
def test_large_population_solves_shifted_rastrigin_100d():
    """The seeds' 100-D Rastrigin, shifted so that the optimum is the vector of 10s, started at 0.

    With lambda = 2000 (far above the default 17) CMA-ES reaches the global optimum's basin: every coordinate
    of the mean within 0.5 of 10 (Rastrigin's local minima sit at integer offsets).
    """
    objective = functions.make("rastrigin", 100, shift=10.0)
    solver = solvers.cma_es(2000, sigma=5.0)

    @jax.jit
    def run(key):
        state = solver.init(key, jnp.zeros(100))

        def step(state, generation):
            population, state = solver.ask(jax.random.fold_in(key, generation), state)
            return solver.tell(state, population, -objective.fn(population)), None

        return jax.lax.scan(step, state, jnp.arange(800))[0]

    mean = np.asarray(solver.center(run(jax.random.PRNGKey(0))))
    outside = np.sum(np.abs(mean - 10) >= 0.5)
    assert np.max(np.abs(mean - 10.0)) < 0.5, f"coordinates outside the global basin: {outside}"
    assert float(objective.fn(jnp.asarray(mean))) < 1e-2
