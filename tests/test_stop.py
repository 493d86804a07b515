"""Termination criteria against pycma, the reference: the history criteria on pycma's own f-values, the state
criteria on pycma's own distribution, and our CMA-ES stopping on a sphere when and why pycma's does."""

from __future__ import annotations

import math
import warnings

import cma
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from evojax_rl import solvers
import importlib

from evojax_rl.solvers import termination
from evojax_rl.solvers.cma_es import CMAESState
from evojax_rl.solvers.base import BestSoFar

# The package re-exports the factories under the modules' names; the modules hold stop_conditions.
cma_es, sep_cma_es, snes, one_plus_one_es = (importlib.import_module(f"evojax_rl.solvers.{name}")
                                             for name in ("cma_es", "sep_cma_es", "snes", "one_plus_one_es"))
HISTORY = ("tolfun", "tolfunhist", "tolstagnation", "tolflatfitness")


def pycma_run(fn, dimension, pop_size, iterations, seed=3):
    """pycma's f-values per iteration and the history criteria its stop() reports after each tell."""
    es = cma.CMAEvolutionStrategy(dimension * [1.0], 0.5, {"seed": seed, "verbose": -9, "popsize": pop_size})
    values, fired = [], []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for _ in range(iterations):
            candidates = es.ask()
            f = fn(np.array(candidates))
            es.tell(candidates, list(f))
            values.append(f)
            stop = es.stop()
            fired.append(tuple(name for name in HISTORY if name in stop))
    return np.array(values), fired


def ours(values, dimension, pop_size):
    history = termination.init_history(termination.recent_length(dimension, pop_size),
                                       termination.records_capacity(dimension, pop_size), jnp.float64)

    @jax.jit
    def step(history, f):
        history = termination.update_history(history, -f, dimension=dimension, pop_size=pop_size)
        conditions = termination.history_conditions(history, dimension=dimension, pop_size=pop_size)
        return history, jnp.stack([conditions[name] for name in HISTORY])

    _, flags = jax.lax.scan(step, history, jnp.asarray(values))
    return [tuple(name for name, on in zip(HISTORY, row) if on) for row in np.asarray(flags)]


@pytest.mark.parametrize("case", ["noise", "sphere", "plateau"])
def test_history_criteria_match_pycma_iteration_by_iteration(case):
    rng = np.random.default_rng(0)
    fns = {
        "noise": (lambda x: rng.random(len(x)), 2, 6, 700),                     # tolstagnation near 500
        "sphere": (lambda x: 1e3 + np.sum(x**2, axis=1), 5, 8, 150),             # tolfun, tolfunhist
        "plateau": (lambda x: np.floor(np.sum(x**2, axis=1) * 4), 3, 7, 60),     # tolflatfitness
    }
    fn, dimension, pop_size, iterations = fns[case]
    with jax.enable_x64(True):
        values, expected = pycma_run(fn, dimension, pop_size, iterations)
        got = ours(values, dimension, pop_size)
    assert any(expected), "the case must make pycma stop"
    mismatches = [(i + 1, e, g) for i, (e, g) in enumerate(zip(expected, got)) if e != g]
    assert not mismatches, mismatches[:5]


def test_state_criteria_match_pycma_on_its_own_distribution():
    es = cma.CMAEvolutionStrategy(6 * [1.0], 0.5, {"seed": 5, "verbose": -9})
    scales = 10.0 ** np.arange(6)
    for _ in range(60):
        candidates = es.ask()
        es.tell(candidates, [float(np.sum((scales * x) ** 2)) for x in candidates])
    with jax.enable_x64(True):
        state = CMAESState(
            mean=jnp.asarray(es.mean), sigma=jnp.asarray(es.sigma), covariance=jnp.asarray(es.sm.C),
            eigenvectors=jnp.asarray(es.sm.B), scales=jnp.asarray(es.sm.D), path_sigma=jnp.zeros(6),
            path_c=jnp.asarray(es.pc), best=BestSoFar(jnp.zeros(6), jnp.asarray(0.0)),
            generation=jnp.asarray(es.countiter, jnp.int32), decomposed_at=jnp.asarray(0, jnp.int32))
        deviation = es.sigma * np.sqrt(np.diag(es.sm.C))
        condition = (es.sm.D.max() / es.sm.D.min()) ** 2
        for factor in (0.5, 2.0):
            tolerances = {"tolx": factor * max(deviation.max(), es.sigma * np.abs(es.pc).max()),
                          "tolfacupx": factor * deviation.max() / es.sigma0,
                          "tolconditioncov": factor * condition}
            for name, value in tolerances.items():
                es.opts[name] = value
            expected = es.stop(check_in_same_iteration=True)
            got = cma_es.stop_conditions(state, sigma0=es.sigma0,
                                         tolerances=termination.Tolerances(**tolerances))
            for name in ("tolx", "tolfacupx", "tolconditioncov", "noeffectcoord", "noeffectaxis", "tolupsigma"):
                assert bool(got[name]) == (name in expected), (factor, name, dict(expected))


def test_noeffect_criteria_fire_at_float64_resolution():
    with jax.enable_x64(True):
        solver = solvers.cma_es(pop_size=6, sigma=1.0)
        state = solver.init(None, jnp.full(3, 1e3))
        assert not bool(solver.stop(state))
        tiny = state._replace(sigma=jnp.asarray(1e-14), generation=jnp.asarray(1, jnp.int32))
        got = cma_es.stop_conditions(tiny, sigma0=1.0)
        # 0.2e-14 added to 1e3 is below its ulp (1.1e-13): no effect on any coordinate or along any axis.
        assert bool(got["noeffectcoord"]) and bool(got["noeffectaxis"]) and bool(got["tolx"])
        assert bool(solver.stop(tiny))


@pytest.mark.parametrize("module,factory", [(sep_cma_es, solvers.sep_cma_es), (snes, solvers.snes),
                                            (one_plus_one_es, solvers.one_plus_one_es)])
def test_other_solvers_stop_on_tolx_and_tolfacupx(module, factory):
    solver = factory(pop_size=6, sigma=0.5)
    state = solver.init(jax.random.PRNGKey(0), jnp.ones(4))
    assert not bool(solver.stop(state))
    for scale, criterion in ((1e-12, "tolx"), (1e4, "tolfacupx")):
        shrunk = state._replace(sigma=state.sigma * scale)
        conditions = module.stop_conditions(shrunk, sigma0=0.5)
        assert bool(conditions[criterion]), (criterion, conditions)
        assert bool(solver.stop(shrunk))


def test_cma_es_stops_on_a_sphere_when_pycma_does():
    """10 seeds each on the 5-D sphere with offset 1e3, float64: pycma stops by tolfun (after ~135
    iterations); ours, with the same history and its own state criteria, must stop by tolfun as well, at a
    median iteration within 15% of pycma's."""
    dimension, seeds = 5, 10
    pycma_iterations, pycma_reasons = [], set()
    for seed in range(1, seeds + 1):
        es = cma.CMAEvolutionStrategy(dimension * [1.0], 0.5, {"seed": seed, "verbose": -9})
        while not es.stop():
            candidates = es.ask()
            es.tell(candidates, [1e3 + float(np.sum(np.square(x))) for x in candidates])
        pycma_iterations.append(es.countiter)
        pycma_reasons |= set(es.stop())
    with jax.enable_x64(True):
        solver = solvers.cma_es(dimension=dimension, sigma=0.5, constants="pycma")
        pop_size = solver.pop_size

        def run(key):
            history = termination.init_history(termination.recent_length(dimension, pop_size),
                                               termination.records_capacity(dimension, pop_size), jnp.float64)

            def step(carry, generation):
                state, history = carry
                population, state = solver.ask(jax.random.fold_in(key, generation), state)
                fitness = -(1e3 + jnp.sum(population**2, axis=1))
                state = solver.tell(state, population, fitness)
                history = termination.update_history(history, fitness, dimension=dimension, pop_size=pop_size)
                conditions = termination.history_conditions(history, dimension=dimension, pop_size=pop_size)
                conditions |= cma_es.stop_conditions(state, sigma0=0.5)
                return (state, history), termination.condition_bits(conditions)

            state = solver.init(key, jnp.ones(dimension))
            return jax.lax.scan(step, (state, history), jnp.arange(250))[1]

        bits = np.asarray(jax.jit(jax.vmap(run))(jax.random.split(jax.random.PRNGKey(0), seeds)))
    iterations, reasons = [], []
    for row in bits:
        first = int(np.flatnonzero(row)[0])
        iterations.append(first + 1)
        reasons.append(set(termination.criteria_names(row[first])))
    # Every seed stops by tolfun; at float64's resolution of 1e3 the values may also tie in that generation
    # (tolflatfitness: without the tutorial's widening on ties, as pycma 4.x).
    assert pycma_reasons == {"tolfun"} and all("tolfun" in r and r <= {"tolfun", "tolflatfitness"}
                                               for r in reasons), (reasons, pycma_reasons)
    ratio = np.median(iterations) / np.median(pycma_iterations)
    assert 0.85 < ratio < 1.15, (iterations, pycma_iterations)


@pytest.mark.parametrize("factory", [solvers.cma_es, solvers.sep_cma_es])
def test_flat_fitness_widens_with_the_tutorials_rule_and_not_with_pycmas(factory):
    """A generation of equal fitness: "widen" multiplies sigma by exp(0.2 + c_sigma / d_sigma) on top of the
    path's change, "keep" (pycma 4.x, the default with constants="pycma") leaves the path's change alone."""
    from evojax_rl.solvers.cma_es import cma_constants
    from evojax_rl.solvers.sep_cma_es import sep_cma_constants

    with jax.enable_x64(True):
        sigmas = {}
        for constants, rule in (("pycma", None), ("pycma", "widen"), ("pycma", "keep"), ("tutorial", None)):
            solver = factory(8, sigma=0.5, constants=constants, flat_fitness=rule)
            state = solver.init(jax.random.PRNGKey(0), jnp.zeros(5))
            population, state = solver.ask(jax.random.PRNGKey(1), state)
            sigmas[constants, rule] = float(solver.tell(state, population, jnp.zeros(8)).sigma)
        c = (cma_constants if factory is solvers.cma_es else sep_cma_constants)(5, 8, constants="pycma")
        assert sigmas["pycma", None] == sigmas["pycma", "keep"]
        widening = math.exp(0.2 + c.c_sigma / c.d_sigma)
        assert sigmas["pycma", "widen"] / sigmas["pycma", "keep"] == pytest.approx(widening, rel=1e-12)
        assert sigmas["tutorial", None] > sigmas["pycma", "keep"]
    with pytest.raises(ValueError, match=r"flat_fitness must be one of \('widen', 'keep'\), got 'grow'"):
        factory(8, flat_fitness="grow")


def test_bipop_with_pycmas_rule_ends_a_run_on_flat_fitness_as_pycma_does():
    """On a plateau (the floor of the sphere), pycma's run ends by tolflatfitness; so does BIPOP's first run of
    our CMA-ES with constants="pycma" (with the tutorial's widening, flat fitness never lasts two generations)."""
    from evojax_rl.solvers import restarts

    def plateau(x):
        return -jnp.floor(jnp.sum(x**2) * 4)

    stops = {}
    with jax.enable_x64(True):
        for constants in ("pycma", "tutorial"):
            solver = restarts.bipop(lambda p: solvers.cma_es(p, sigma=0.5, constants=constants), pop_size=7,
                                    max_restarts=1)
            state, metrics = restarts.optimize(solver, plateau, jnp.full(3, 2.0), generations=300,
                                               key=jax.random.PRNGKey(0))
            first = int(np.flatnonzero(np.asarray(metrics.stopped))[0]) if np.any(metrics.stopped) else None
            stops[constants] = first
            if constants == "pycma":
                assert first is not None and first < 100
                flat_bit = 1 << termination.CRITERIA.index("tolflatfitness")
                state_first, _ = restarts.optimize(solver, plateau, jnp.full(3, 2.0), generations=first + 1,
                                                   key=jax.random.PRNGKey(0))
                assert int(state_first.stop_bits) & flat_bit
    assert stops["tutorial"] is None or stops["tutorial"] > stops["pycma"]
