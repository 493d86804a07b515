#!/usr/bin/env python
"""Solver benchmark: evojax_rl side by side with pycma and evosax 0.3.2, in one process.

Prints a markdown table, solver x function x dimension, with two measurements per row:

* **Throughput** (generations per second) at one population size (``--pop-size``, default 256) for every
  implementation. A generation is ask -> evaluate the whole population (``jax.vmap`` of the objective) -> tell.
  The JAX implementations (ours and evosax) run ``K`` generations inside one ``jax.lax.scan`` in one jit-compiled
  program per host call; compilation is excluded (AOT ``lower().compile()``, timed separately and written to the
  JSON), ``jax.block_until_ready`` ends each timing. pycma runs its generation loop in Python, as it is meant to
  be used: ``es.ask()``, the objective in vectorised float64 numpy, ``es.tell()``; that Python loop is what the
  comparison is about. Every timed repeat starts from the same state, the one an untimed first call of K
  generations reached from the initial state, and covers generations K..2K-1: the start-up is not what a
  generation costs (evosax's CMA-ES decomposes C before its first update, so a call timed from the start
  began with a decomposition of the identity, likely cheaper than one of an updated C; see RESULTS.md).
  The repeats of all implementations of a row are interleaved (ours, peer, peer, ours, ...), so that load from
  other processes hits all of them alike; the table shows the fastest of the repeats (``--repeats``, default
  5) and the ratio ``ours / peer`` (> 1: ours is faster). The fastest, not the median: on a shared machine
  the slow repeats measure the other processes (a busy moment can make a repeat several times slower), and
  the header prints the load average before and after the run. Every repeat's time is printed under the table
  and is in the JSON; ``--repeats`` must be >= 3. No timed call may contain a trace or a compilation on either
  side: the benchmark listens to JAX's compile events (:mod:`compile_watch`) during every timed call and stops
  with an error naming the cell, the implementation and the repeat if one happens.
* **Evaluations to target**: the number of evaluated candidates (population x generations) until the best
  objective value seen so far satisfies ``f - f* < target``, within ``--budget`` generations. Here every
  algorithm runs at its natural population (``4 + floor(3 ln d)`` for CMA-ES, sep-CMA-ES and SNES; 1 for the
  (1+1)-ES; ``--pop-size`` for OpenAI-ES, PEPG, ARS and the GA, which have no such formula), the same for us and
  the peers, with the same hyperparameters on both sides as far as the APIs allow (listed under the table).
  One seed per cell by default; ``--seeds N`` gives the median over seeds 0..N-1 (and ``k/N`` reached).
  The implementations of a cell run in lockstep, a chunk of generations each in turn, so that when the
  cell's time cap (``--target-seconds`` per seed, default 60 s) cuts the runs short, all unfinished ones have
  run the same number of generations. When the target is not reached the cell shows ``— [gap]``, the best
  ``f - f*`` reached, and ``@Ng`` when the run stopped before the budget after N generations (the time cap, or
  pycma's own termination criteria, e.g. tolfun on a local minimum).

Peers (``--peers``, default ``ours,pycma,evosax``):

* pycma (``cma``) for ``cma_es`` and, with ``CMA_diagonal=True``, for ``sep_cma_es``; options
  ``{'popsize': P, 'verbose': -9, 'seed': seed + 1, 'CMA_diagonal': ..., 'AdaptSigma': CMAAdaptSigmaCSA}``
  (pycma treats seed 0 as "from the clock"; and from d = 300 on it would use two-point step-size adaptation
  instead of the CSA that ours and evosax implement). pycma always runs on the host CPU in float64, whatever
  JAX's device is, with one BLAS thread unless ``OPENBLAS_NUM_THREADS`` says otherwise: on a 2-core machine
  pycma's multithreaded OpenBLAS and XLA's thread pool, spinning against each other in one process, made
  both 10-50x slower in about half of the runs. (Alone, pycma's d = 1000 CMA-ES is about 1.4x faster with
  two BLAS threads than with one on that machine.)
* evosax 0.3.2 (``evosax.algorithms``): Open_ES, PGPE, CMA_ES, Sep_CMA_ES, SimpleGA, ARS, SNES. evosax has no
  (1+1)-ES with the one-fifth rule; its HillClimbing (a (1+lambda) elitist search with a fixed step size) is
  timed as the nearest per-generation workload, and its evaluations to target are not compared ("n/a").
  evosax minimises, so it is told ``f``; ours maximises and is told ``-f``. evosax is imported only here.

Objectives are ``evojax_rl.functions.make(name, d)`` (no shift, no rotation), minimised, float32 on the JAX
side (evosax's default; x64 stays off). The start point of each seed is drawn uniformly in the function's
usual box (``numpy.random.default_rng(seed)``) and shared by every implementation. Default targets
(``f - f*``; ``--target X`` sets one value for all functions):

* 1e-6 for the sphere-like ones (sphere, ellipsoid, rosenbrock);
* rastrigin 0.5: every local minimum but the global one has ``f >= 0.995``, so ``f < 0.5`` means the global
  basin was found; 1e-6 would ask for float32 rounding luck, since ``10 d + sum(...)`` is quantised to the
  ulp of ``10 d`` (7.6e-6 at d = 10);
* styblinski_tang 7 and schwefel 50, half the gap to the second-best local minimum per coordinate (14.1 and
  118.4), for the same reason; ackley and griewank 1e-3.

Note that the best candidate, not the distribution's centre, is measured, so solvers whose step size has a
floor (OpenAI-ES, GA: sigma >= 0.01) or is fixed (ARS, nu = 0.03) cannot reach 1e-6 on the sphere: their
cells show the noise floor they reached instead.

Cost control: full CMA-ES does O(P d^2) work per generation and every implementation's eigendecomposition
is O(d^3), so at d >= 1000 the cma_es row is timed over ``--generations-large`` generations (default 5) instead
of ``--generations``; the row is marked with a dagger and the footer says so. The evaluations-to-target
runs are chunked (``--chunk`` generations per compiled call) and stop at the target, at the budget
(``--budget``, default 2000 generations), or at the cell's time cap, whichever comes first.

Usage (from the repository root; the script adds the checkout to ``sys.path`` if evojax_rl is not
installed)::

    python experiments/bench_solvers.py --quick                       # smoke run, under a minute
    python experiments/bench_solvers.py --dimensions 10,100 --functions sphere
    python experiments/bench_solvers.py                              # full default run
    python experiments/bench_solvers.py --solvers cma_es,snes --seeds 5 --json out.json

The same command runs on a GPU machine: nothing here assumes a CPU backend (only pycma, by nature, runs on
the host).

Notes from the runs on the 2-core development CPU (jax 0.10.2, load average about 3 from other users):

* ``--quick`` takes about 45 s; the moderate ``--dimensions 10,100 --functions sphere`` about 2 min; the
  full default run about 10 min, of which the two d = 1000 cma_es cells take about 85 s each (20 s of
  timing, then the 60 s time cap of the target runs, reached after 350 generations).
* Throughput, ours vs evosax: 0.8-1.3x, which is the run-to-run noise at d = 10 (one generation there takes
  about 100 us), and 0.9-1.1x from d = 100 on. Ours compiles 10-19 more kernels per generation than evosax (e.g.
  ARS 54 vs 41 in the scan body): ``base.shape_fitness`` runs ``finite_fitness`` (isfinite, any, min, max,
  select) before and after shaping, and best-so-far tracking is NaN-aware. That costs a few microseconds a
  generation, visible only at d = 10 (ARS was 0.8-0.9x there in 5 of 8 measurements, 1.0x in the others).
* Ours vs pycma: 4-12x at d <= 100 (pycma's Python generation loop), 2-2.5x at d = 1000 for full CMA-ES,
  where the O(d^3) eigendecomposition dominates every implementation.
* Evaluations to target agree within seed noise where the algorithm is the same; evosax's Sep_CMA_ES needs
  about 15 % more evaluations on the 100-D sphere (no (n + 2) / 3 learning-rate boost).
"""

from __future__ import annotations

import argparse
import copy
import dataclasses
import datetime
import importlib.metadata
import json
import math
import os
import platform
import shlex
import statistics
import sys
import time
import warnings
from typing import Any, Callable, NamedTuple

# pycma's numpy calls OpenBLAS, whose worker threads spin while they wait for work. Sharing a few cores with
# XLA's own thread pool in one process, that made pycma and the JAX programs after it 10-50x slower in about
# half of the runs on a 2-core machine; one BLAS thread avoids it (set OPENBLAS_NUM_THREADS to give pycma
# more: it must be set before numpy is imported, hence here). The header prints the value used. Only when this
# file runs as the benchmark: a module importing it (train_to_target, profile_solvers, the tests) has its numpy
# already, and the variable would only pass on to its subprocesses, whose LAPACK then rounds differently
# (CMA-ES's eigendecomposition: another run than the parent's, tests/test_evolve.py).
if __name__ == "__main__":
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    os.environ.setdefault("MKL_NUM_THREADS", os.environ["OPENBLAS_NUM_THREADS"])

import numpy as np  # noqa: E402

# Running ``python experiments/bench_solvers.py`` from a checkout puts experiments/ (not the repository root)
# on sys.path; add the root so that the library is importable without installing it.
_REPO_ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if _REPO_ROOT not in sys.path:
    sys.path.insert(0, _REPO_ROOT)

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import optax  # noqa: E402

from evojax_rl import functions, solvers  # noqa: E402
from evojax_rl.solvers.cma_es import default_pop_size  # noqa: E402

# compile_watch lives beside this file; a module importing this one may have only the root on sys.path.
_HERE = os.path.dirname(os.path.abspath(__file__))
if _HERE not in sys.path:
    sys.path.insert(0, _HERE)
from compile_watch import no_compile  # noqa: E402

PEERS = ("ours", "pycma", "evosax")
DEFAULT_TARGETS = {
    "sphere": 1e-6, "ellipsoid": 1e-6, "rosenbrock": 1e-6,
    "rastrigin": 0.5, "styblinski_tang": 7.0, "schwefel": 50.0, "ackley": 1e-3, "griewank": 1e-3,
}
# Defaults and the values --quick substitutes; an explicit flag always wins over both.
DEFAULTS = dict(functions="sphere,rastrigin", dimensions="10,100,1000", pop_size=256, generations=50,
                generations_large=5, repeats=5, budget=2000, chunk=50, seeds=1, target_seconds=60.0)
# --quick: one small cell per solver; chunk == generations lets the target runs reuse the timed program.
QUICK = dict(functions="sphere", dimensions="10", pop_size=16, generations=10, generations_large=10, repeats=3,
             budget=40, chunk=10, seeds=1, target_seconds=5.0)
LARGE_DIMENSION = 1000
MIN_REPEATS = 3  # every timing is printed; one or two calls cannot show whether they agree


# ----------------------------------------------------------------------------------------------------------
# What is compared: per solver, our hyperparameters, the matching peer configuration and the natural population.


def exponential_sigma(initial: float, decay: float, floor: float):
    """estool's ``sigma <- max(sigma * decay, floor)`` as an optax schedule (evosax's ``std_schedule``).

    evosax reads ``std_schedule(generation_counter)`` in ``tell`` before it increments the counter, so its
    sigma follows ours one generation late; a schedule cannot remove that lag (``init`` also reads step 0).
    """
    return optax.exponential_decay(init_value=initial, transition_steps=1, decay_rate=decay, end_value=floor)


def _evosax_openai_es(ev, pop, x0):
    es = ev.Open_ES(pop, x0, use_antithetic_sampling=True, optimizer=optax.adam(0.01),
                    std_schedule=exponential_sigma(0.1, 0.999, 0.01))
    return es, es.default_params


def _evosax_pepg(ev, pop, x0):
    es = ev.PGPE(pop, x0, optimizer=optax.adam(0.01))
    # evosax's std gradient is (r+ + r- - 2b) . s / P, twice estool's ((r+ + r-)/2 - b) . s / (2 pairs) that
    # ours uses, so its std_lr 0.1 is our sigma_alpha 0.2.
    return es, es.default_params.replace(std_init=0.1, std_lr=0.1, std_max_change=0.2)


def _evosax_cma_es(ev, pop, x0):
    es = ev.CMA_ES(pop, x0)
    return es, es.default_params.replace(std_init=jnp.asarray(1.0))


def _evosax_sep_cma_es(ev, pop, x0):
    es = ev.Sep_CMA_ES(pop, x0)
    return es, es.default_params.replace(std_init=jnp.asarray(1.0))


def _evosax_simple_ga(ev, pop, x0):
    es = ev.SimpleGA(pop, x0, std_schedule=exponential_sigma(0.1, 0.999, 0.01))
    # Parents are drawn from the best elite_ratio of the population: 10%, our truncation_ratio.
    es.elite_ratio = 0.1
    return es, es.default_params


def _evosax_ars(ev, pop, x0):
    es = ev.ARS(pop, x0, optimizer=optax.sgd(0.02), std_schedule=optax.constant_schedule(0.03))
    # num_elites = elite_ratio * pop // 2 directions: 1.0 uses all of them, our top_directions=None.
    es.elite_ratio = 1.0
    return es, es.default_params


def _evosax_snes(ev, pop, x0):
    es = ev.SNES(pop, x0)
    return es, es.default_params.replace(std_init=jnp.asarray(1.0))


def _evosax_hill_climbing(ev, pop, x0):
    es = ev.HillClimbing(pop, x0, std_schedule=optax.constant_schedule(1.0))
    return es, es.default_params


def _natural_cma_pop(dimension: int, pop_size: int) -> int:
    del pop_size
    return default_pop_size(dimension)


def _given_pop(dimension: int, pop_size: int) -> int:
    del dimension
    return pop_size


@dataclasses.dataclass(frozen=True)
class SolverSpec:
    """How one of our solvers is configured and which peers run the same algorithm.

    Attributes:
      name: our registry name.
      hyper: keyword hyperparameters for ``solvers.get(name)(pop_size=..., **hyper)``.
      target_pop: ``(dimension, --pop-size) -> population`` for the evaluations-to-target runs.
      evosax_class: the evosax class shown in the table; None when evosax has nothing close.
      evosax_build: ``(evosax.algorithms, pop, x0) -> (es, params)``.
      evosax_same_algorithm: False when the evosax class is only the nearest workload (no evals compared).
      pycma_diagonal: None for no pycma peer; else the ``CMA_diagonal`` option.
      pycma_sigma: pycma's ``sigma0``.
      population_based: evosax's population-based API (init takes an evaluated population).
      note: the hyperparameter alignment, printed under the table.
    """

    name: str
    hyper: dict
    target_pop: Callable[[int, int], int]
    evosax_class: str | None
    evosax_build: Callable | None
    evosax_same_algorithm: bool = True
    pycma_diagonal: bool | None = None
    pycma_sigma: float = 1.0
    population_based: bool = False
    note: str = ""


SPECS = {
    spec.name: spec for spec in (
        SolverSpec("openai_es", dict(sigma=0.1, sigma_decay=0.999, sigma_limit=0.01, learning_rate=0.01),
                   _given_pop, "Open_ES", _evosax_openai_es,
                   note="sigma 0.1 x0.999/gen >= 0.01, Adam 1e-2, antithetic, centered ranks on both sides "
                        "(evosax applies the sigma schedule one generation late)."),
        SolverSpec("pepg", dict(sigma=0.1, sigma_alpha=0.2, sigma_max_change=0.2, sigma_decay=1.0,
                                learning_rate=0.01),
                   _given_pop, "PGPE", _evosax_pepg,
                   note="sigma 0.1, sigma lr 0.2 (= evosax std_lr 0.1, whose std gradient is twice estool's), "
                        "max change 0.2, Adam 1e-2, centered ranks; ours with sigma_decay=1 (PGPE has no decay)."),
        SolverSpec("cma_es", dict(sigma=1.0), _natural_cma_pop, "CMA_ES", _evosax_cma_es, pycma_diagonal=False,
                   note="sigma 1, default (active) weights and learning rates on all three; evosax "
                        "eigendecomposes C every generation, ours and pycma every 1/(10 n (c1 + cmu)) generations."),
        SolverSpec("sep_cma_es", dict(sigma=1.0), _natural_cma_pop, "Sep_CMA_ES", _evosax_sep_cma_es,
                   pycma_diagonal=True,
                   note="sigma 1; pycma with CMA_diagonal=True; evosax's Sep_CMA_ES keeps full CMA-ES's c1 and "
                        "cmu (no (n + 2) / 3 speed-up), so it adapts its variances more slowly."),
        SolverSpec("simple_ga", dict(sigma=0.1, sigma_decay=0.999, sigma_limit=0.01, elite_ratio=0.1,
                                     truncation_ratio=0.1),
                   _given_pop, "SimpleGA", _evosax_simple_ga, population_based=True,
                   note="sigma 0.1 x0.999/gen >= 0.01, parents uniform from the best 10%, no crossover; ours also "
                        "keeps the best 10% unchanged (elitism), evosax mutates every child."),
        SolverSpec("ars", dict(sigma=0.03, learning_rate=0.02), _given_pop, "ARS", _evosax_ars,
                   note="V1: nu 0.03, step 0.02 / (b sigma_R), all b = P/2 directions (evosax: SGD 0.02, "
                        "elite_ratio 1), raw rewards."),
        SolverSpec("one_plus_one_es", dict(sigma=1.0), lambda dimension, pop: 1, "HillClimbing",
                   _evosax_hill_climbing, evosax_same_algorithm=False,
                   note="ours: (1+lambda)-ES with the 1/5 success rule, sigma 1 (lambda = 1 for evaluations to "
                        "target). evosax has no such ES: its HillClimbing ((1+lambda), fixed std 1) is timed as "
                        "the nearest workload only."),
        SolverSpec("snes", dict(sigma=1.0), _natural_cma_pop, "SNES", _evosax_snes,
                   note="sigma 1, eta_mu 1, eta_sigma (3 + ln d) / (5 sqrt d), NES utilities on both sides."),
    )
}


# ----------------------------------------------------------------------------------------------------------
# The programs: one generation of each implementation, and the compiled K-generation scan around it.


class JaxProgram(NamedTuple):
    """A JAX implementation reduced to what the benchmark needs.

    ``init(key, x0) -> carry`` builds the initial state (outside the timed program); ``step(carry, key) ->
    (carry, min_f)`` is one full generation and returns the population's smallest objective value, which the
    evaluations-to-target runs read and which keeps both sides' outputs alike.
    """

    init: Callable[[jax.Array, jax.Array], Any]
    step: Callable[[Any, jax.Array], tuple[Any, jax.Array]]


def ours_program(spec: SolverSpec, pop: int, fn: Callable) -> JaxProgram:
    """Our solver: ask, evaluate with ``jax.vmap(fn)``, tell ``-f`` (we maximise)."""
    solver = solvers.get(spec.name)(pop_size=pop, **spec.hyper)

    def init(key, x0):
        return solver.init(key, x0)

    def step(state, key):
        population, state = solver.ask(key, state)
        f = jax.vmap(fn)(population)
        state = solver.tell(state, population, -f)
        return state, jnp.min(f)

    return JaxProgram(init, step)


def evosax_program(spec: SolverSpec, pop: int, fn: Callable, x0: jax.Array) -> JaxProgram:
    """evosax's algorithm: ask, evaluate with ``jax.vmap(fn)``, tell ``f`` (evosax minimises).

    ``x0`` fixes the solution's shape at construction; ``init`` takes each seed's start point.
    """
    import evosax.algorithms as ev

    es, params = spec.evosax_build(ev, pop, x0)

    def init(key, start):
        if spec.population_based:
            # evosax's GA starts from an evaluated population; copies of the start point make its first
            # generation, like ours, the start point plus mutations.
            population = jnp.broadcast_to(start, (pop, start.size))
            return es.init(key, population, jax.vmap(fn)(population), params)
        return es.init(key, start, params)

    def step(state, key):
        ask_key, tell_key = jax.random.split(key)
        population, state = es.ask(ask_key, state, params)
        f = jax.vmap(fn)(population)
        state, _ = es.tell(tell_key, population, f, state, params)
        return state, jnp.min(f)

    return JaxProgram(init, step)


def compile_scan(program: JaxProgram, carry, key: jax.Array, length: int):
    """AOT-compiles ``length`` generations as one ``lax.scan``; returns (compiled, compile seconds).

    Generation ``g`` draws from ``fold_in(key, g)`` with ``g = start + i``, so chunked calls continue one run.
    """

    def run(carry, key, start):
        def body(carry, generation):
            return program.step(carry, jax.random.fold_in(key, generation))

        return jax.lax.scan(body, carry, start + jnp.arange(length, dtype=jnp.int32))

    began = time.perf_counter()
    compiled = jax.jit(run).lower(carry, key, jnp.asarray(0, jnp.int32)).compile()
    return compiled, time.perf_counter() - began


def numpy_objective(name: str, objective: functions.Objective) -> Callable[[np.ndarray], np.ndarray]:
    """The same formula in float64 numpy, for pycma's side.

    evojax_rl.functions writes each formula once against an array namespace (``impl(x, xp)``) so that the
    jax function and its float64 numpy reference cannot drift apart; we use that shared implementation and
    check it against the jax objective once.
    """
    impl = functions._SPECS[name].impl  # the namespace-generic formula behind functions.make

    def fn(x: np.ndarray) -> np.ndarray:
        return impl(np.asarray(x, np.float64), np)

    probe = np.random.default_rng(123).uniform(*objective.bounds, size=(3, objective.dimension))
    expected = np.asarray(objective.fn(jnp.asarray(probe, jnp.float32)), np.float64)
    if not np.allclose(fn(probe), expected, rtol=1e-4, atol=1e-3):
        raise RuntimeError(f"numpy {name} disagrees with evojax_rl.functions: {fn(probe)} vs {expected}")
    return fn


def pycma_strategy(spec: SolverSpec, pop: int, x0: np.ndarray, seed: int):
    """A fresh ``cma.CMAEvolutionStrategy`` for ``spec`` (pycma's seed 0 means "from the clock": use seed + 1).

    pycma switches from cumulative step-size adaptation (CSA) to two-point adaptation (TPA) at d >= 300;
    ours and evosax's CMA-ES use CSA (Hansen's tutorial), so CSA is asked for explicitly to compare one
    algorithm. (With TPA pycma shrinks sigma faster on the 1000-D sphere: about 7x smaller f after 600
    generations at lambda = 24; with CSA it tracks ours.)
    """
    import cma
    from cma.sigma_adaptation import CMAAdaptSigmaCSA

    options = {"popsize": pop, "verbose": -9, "seed": seed + 1, "CMA_diagonal": spec.pycma_diagonal,
               "AdaptSigma": CMAAdaptSigmaCSA}
    return cma.CMAEvolutionStrategy(np.asarray(x0, np.float64), spec.pycma_sigma, options)


def pycma_generation(es, np_fn) -> float:
    """One pycma generation: ask, vectorised numpy evaluation, tell; returns the population's smallest f."""
    candidates = es.ask()
    values = np_fn(np.asarray(candidates))
    es.tell(candidates, values)
    return float(values.min())


# ----------------------------------------------------------------------------------------------------------
# Measurements.


def start_point(objective: functions.Objective, seed: int) -> np.ndarray:
    """Seed ``seed``'s start point, uniform in the function's usual box, shared by every implementation."""
    low, high = objective.bounds
    return np.random.default_rng(seed).uniform(low, high, size=objective.dimension)


def warmed_carry(compiled, carry, key: jax.Array):
    """The carry after one untimed call of the compiled scan from ``carry`` (also the first execution, which
    pays for allocation): where every timed call starts."""
    warmed, _ = compiled(carry, key, jnp.asarray(0, jnp.int32))
    return jax.block_until_ready(warmed)


def jax_timer(compiled, carry, key: jax.Array, length: int) -> Callable[[], float]:
    """Returns ``once() -> seconds`` for generations ``length .. 2 length - 1``, each call from the same carry,
    the one :func:`warmed_carry` reaches from the initial ``carry``."""
    warmed = warmed_carry(compiled, carry, key)
    start = jnp.asarray(length, jnp.int32)

    def once() -> float:
        began = time.perf_counter()
        jax.block_until_ready(compiled(warmed, key, start))
        return time.perf_counter() - began

    return once


def pycma_timer(spec: SolverSpec, pop: int, x0: np.ndarray, np_fn, length: int) -> Callable[[], float]:
    """Returns ``once() -> seconds`` for pycma's generations ``length .. 2 length - 1``, each from a copy of the
    same strategy run ``length`` untimed generations (which also pay for imports and lazily built attributes)."""
    warmed = pycma_strategy(spec, pop, x0, 0)
    for _ in range(length):
        pycma_generation(warmed, np_fn)

    def once() -> float:
        es = copy.deepcopy(warmed)
        began = time.perf_counter()
        for _ in range(length):
            pycma_generation(es, np_fn)
        return time.perf_counter() - began

    return once


def interleaved(timers: dict[str, Callable[[], float]], repeats: int, cell: str = "") -> dict[str, list[float]]:
    """Runs every timer ``repeats`` times, alternating the order, so that background load hits all alike.

    Raises :class:`compile_watch.CompiledInTimedRegion` (naming ``cell``, the implementation and the repeat)
    if JAX traces or compiles anything during a timed call: that timing would include a compile.
    """
    seconds = {label: [] for label in timers}
    order = list(timers)
    for repeat in range(repeats):
        for label in (order if repeat % 2 == 0 else order[::-1]):
            with no_compile(f"{cell}{': ' if cell else ''}{label}, timed repeat {repeat}"):
                seconds[label].append(timers[label]())
    return seconds


class Outcome(NamedTuple):
    """One evaluations-to-target run."""

    reached: bool
    generations: int        # generations run (until the target, or all that ran)
    evals: int | None       # candidates evaluated until the target; None if not reached
    best_gap: float         # smallest f - f* seen
    stopped: str | None     # why the run ended before the budget without reaching the target


class TargetRun:
    """One evaluations-to-target run, advanced a chunk at a time so that the peers of a cell run in lockstep.

    ``advance(start, count) -> (min_f [<= count], stop)`` runs generations ``start .. start + count - 1`` and
    returns each one's smallest objective value, and a reason if the implementation stopped by itself.
    """

    def __init__(self, advance: Callable[[int, int], tuple[np.ndarray, str | None]], pop: int, optimum: float,
                 target: float, budget: int):
        self.advance, self.pop, self.optimum, self.target, self.budget = advance, pop, optimum, target, budget
        self.generation, self.best = 0, math.inf
        self.outcome: Outcome | None = None

    def step(self, count: int) -> None:
        """Runs ``count`` more generations (fewer at the budget) and settles the outcome when done."""
        values, stop = self.advance(self.generation, min(count, self.budget - self.generation))
        gaps = np.asarray(values, np.float64) - self.optimum
        finite = gaps[np.isfinite(gaps)]
        if finite.size:
            self.best = min(self.best, float(finite.min()))
        hits = np.flatnonzero(gaps < self.target)  # NaN compares False: a failed generation never counts
        if hits.size:
            done = self.generation + int(hits[0]) + 1
            self.outcome = Outcome(True, done, done * self.pop, float(gaps[hits[0]]), None)
            return
        self.generation += gaps.size
        if stop or self.generation >= self.budget:
            self.outcome = Outcome(False, self.generation, None, self.best, stop)

    def stop(self, reason: str) -> None:
        """Ends an unfinished run (the cell's time cap)."""
        self.outcome = Outcome(False, self.generation, None, self.best, reason)


def jax_advance(compiled, chunk: int, carry, key: jax.Array):
    """``advance`` for a compiled ``chunk``-generation scan; the carry lives in the closure."""
    state = {"carry": carry}

    def advance(start: int, count: int):
        state["carry"], min_f = compiled(state["carry"], key, jnp.asarray(start, jnp.int32))
        # A last, partial chunk still runs ``chunk`` generations; the ones past the budget are not read.
        return np.asarray(min_f)[:count], None

    return advance


def pycma_advance(es, np_fn):
    """``advance`` for pycma, which also reports its own termination criteria (tolfun on a local minimum...)."""

    def advance(start: int, count: int):
        values = []
        for _ in range(count):
            values.append(pycma_generation(es, np_fn))
            stop = es.stop()
            if stop:
                return np.asarray(values), "pycma:" + ",".join(stop)
        return np.asarray(values), None

    return advance


def run_lockstep(runs: dict[str, TargetRun], chunk: int, seconds: float) -> dict[str, Outcome]:
    """Advances every unfinished run by one chunk per round until all are done or ``seconds`` have passed.

    At the time cap the unfinished runs have all run the same number of generations, so their best gaps can
    be compared.
    """
    began = time.perf_counter()
    while active := [run for run in runs.values() if run.outcome is None]:
        for run in active:
            run.step(chunk)
        if time.perf_counter() - began > seconds:
            for run in runs.values():
                if run.outcome is None:
                    run.stop("time")
    return {label: run.outcome for label, run in runs.items()}


def timed_generations(spec: SolverSpec, dimension: int, args) -> int:
    """Generations per timed call: fewer for full CMA-ES at d >= 1000, whose O(d^3) peers take seconds each."""
    if spec.name == "cma_es" and dimension >= LARGE_DIMENSION:
        return args.generations_large
    return args.generations


def bench_cell(spec: SolverSpec, function: str, dimension: int, args, cache: dict) -> list[dict]:
    """All measurements of one (solver, function, dimension): throughput, then evaluations to target."""
    objective = functions.make(function, dimension)
    fn = objective.fn
    np_fn = numpy_objective(function, objective) if "pycma" in args.peers else None
    target = args.target if args.target is not None else DEFAULT_TARGETS[function]
    impls = [label for label in args.peers if label == "ours"
             or (label == "evosax" and spec.evosax_class is not None)
             or (label == "pycma" and spec.pycma_diagonal is not None)]
    x_first = jnp.asarray(start_point(objective, 0), jnp.float32)

    def program(label: str, pop: int) -> JaxProgram:
        """Programs are built once per (implementation, population) so that compiled scans can be reused."""
        cache_key = ("program", label, pop)
        if cache_key not in cache:
            cache[cache_key] = (ours_program(spec, pop, fn) if label == "ours"
                                else evosax_program(spec, pop, fn, x_first))
        return cache[cache_key]

    def compiled_scan(label: str, pop: int, length: int, carry, key):
        cache_key = ("scan", label, pop, length)
        if cache_key not in cache:
            cache[cache_key] = compile_scan(program(label, pop), carry, key, length)
        return cache[cache_key]

    rows = {label: dict(solver=spec.name, function=function, dim=dimension, impl=label,
                        algorithm=(spec.name if label == "ours" else
                                   f"evosax {spec.evosax_class}" if label == "evosax" else
                                   "pycma" + (" CMA_diagonal" if spec.pycma_diagonal else "")),
                        target=target) for label in impls}

    # Throughput at --pop-size.
    pop, length = args.pop_size, timed_generations(spec, dimension, args)
    key = jax.random.key(0)
    timers = {}
    for label in impls:
        if label == "pycma":
            timers[label] = pycma_timer(spec, pop, start_point(objective, 0), np_fn, length)
            rows[label]["compile_s"] = 0.0
        else:
            carry = program(label, pop).init(key, x_first)
            compiled, compile_s = compiled_scan(label, pop, length, carry, key)
            rows[label]["compile_s"] = round(compile_s, 3)
            timers[label] = jax_timer(compiled, carry, key, length)
    seconds = interleaved(timers, args.repeats, f"{spec.name} {function} d={dimension}")
    for label in impls:
        rows[label].update(pop=pop, timed_generations=length, seconds=[round(s, 6) for s in seconds[label]],
                           gens_per_s=length / min(seconds[label]))

    # Evaluations to target at the natural population, all implementations in lockstep (see run_lockstep).
    target_pop = spec.target_pop(dimension, args.pop_size)
    compared = [label for label in impls if label != "evosax" or spec.evosax_same_algorithm]
    for label in impls:
        rows[label].update(target_pop=target_pop, comparable=label in compared, outcomes=[])
    for seed in range(args.seeds):
        x0 = start_point(objective, seed)
        runs = {}
        for label in compared:
            if label == "pycma":
                advance = pycma_advance(pycma_strategy(spec, target_pop, x0, seed), np_fn)
            else:
                run_key = jax.random.key(seed)
                carry = program(label, target_pop).init(run_key, jnp.asarray(x0, jnp.float32))
                compiled, _ = compiled_scan(label, target_pop, args.chunk, carry, run_key)
                advance = jax_advance(compiled, args.chunk, carry, run_key)
            runs[label] = TargetRun(advance, target_pop, objective.optimum_value, target, args.budget)
        for label, outcome in run_lockstep(runs, args.chunk, args.target_seconds).items():
            rows[label]["outcomes"].append(outcome._asdict())
    return [rows[label] for label in impls]


# ----------------------------------------------------------------------------------------------------------
# Output.


def format_rate(value: float | None) -> str:
    """Generations per second with three significant figures or so."""
    if value is None:
        return "—"
    if value >= 100:
        return f"{value:,.0f}"
    if value >= 10:
        return f"{value:.1f}"
    return f"{value:.2f}"


def format_evals(row: dict | None) -> str:
    """Median evaluations to target over seeds, or ``— [best gap]`` (``@Ng`` if a run stopped early)."""
    if row is None:
        return "—"
    if not row["comparable"]:
        return "n/a"
    outcomes = row["outcomes"]
    evals = [o["evals"] if o["reached"] else math.inf for o in outcomes]
    median = statistics.median(evals)
    reached = sum(o["reached"] for o in outcomes)
    suffix = f" ({reached}/{len(outcomes)})" if len(outcomes) > 1 else ""
    if math.isfinite(median):
        return f"{median:,.0f}{suffix}"
    gap = statistics.median(o["best_gap"] for o in outcomes)
    early = [o["generations"] for o in outcomes if o["stopped"]]
    where = f" @{min(early)}g" if early else ""
    return f"— [{gap:.1e}{where}]{suffix}"


def table(rows: list[dict], args) -> str:
    """The markdown table: one line per (cell, peer); ours is repeated on each of its peers' lines."""
    header = ["solver", "function", "dim", "pop", "ours gen/s", "peer", "peer gen/s", "ours/peer",
              "λ (target)", "ours evals", "peer evals"]
    lines = []
    cells: dict[tuple, dict[str, dict]] = {}
    for row in rows:
        cells.setdefault((row["solver"], row["function"], row["dim"]), {})[row["impl"]] = row
    for (solver, function, dim), by_impl in cells.items():
        ours = by_impl.get("ours")
        peers = [label for label in ("pycma", "evosax") if label in by_impl] or [None]
        for label in peers:
            peer = by_impl.get(label) if label else None
            first = ours or peer
            dagger = "†" if first["timed_generations"] != args.generations else ""
            ratio = (f"{ours['gens_per_s'] / peer['gens_per_s']:.2f}×" if ours and peer else "—")
            lines.append([
                solver, function, str(dim), str(first["pop"]),
                format_rate(ours["gens_per_s"]) + dagger if ours else "—",
                peer["algorithm"] if peer else "—",
                format_rate(peer["gens_per_s"]) + dagger if peer else "—",
                ratio, str(first["target_pop"]), format_evals(ours), format_evals(peer),
            ])
    widths = [max(len(header[i]), *(len(line[i]) for line in lines)) for i in range(len(header))]
    right = {2, 3, 4, 6, 7, 8, 9, 10}

    def render(cells_):
        return "| " + " | ".join(c.rjust(w) if i in right else c.ljust(w)
                                 for i, (c, w) in enumerate(zip(cells_, widths))) + " |"

    rule = "|" + "|".join(("-" * (w + 1) + ":") if i in right else ("-" * (w + 2))
                          for i, w in enumerate(widths)) + "|"
    return "\n".join([render(header), rule, *(render(line) for line in lines)])


def versions() -> dict[str, str]:
    """Versions of everything measured; a package that is not installed reads 'not installed'."""
    found = {"python": platform.python_version()}
    for package in ("jax", "jaxlib", "evosax", "cma", "numpy", "optax"):
        try:
            found[package] = importlib.metadata.version(package)
        except importlib.metadata.PackageNotFoundError:
            found[package] = "not installed"
    return found


def header(args) -> dict:
    """Date, device, versions and the exact command line, as printed above the table and stored in the JSON."""
    device = jax.devices()[0]
    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        cores = os.cpu_count()
    return dict(
        date=datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        device=f"{device.device_kind} ({device.platform}, {jax.device_count()} device(s))",
        host=f"{platform.machine()} {platform.processor() or ''}".strip() + f", {cores} usable CPU core(s)",
        versions=versions(),
        command=shlex.join([sys.executable, *sys.argv]),
        load_average=load_average(),
        blas_threads=os.environ.get("OPENBLAS_NUM_THREADS", "OpenBLAS's default number of"),
    )


def load_average() -> str:
    """The host's load averages: other processes on the machine slow every implementation's timings."""
    try:
        return ", ".join(f"{value:.2f}" for value in os.getloadavg())
    except OSError:  # not available on this platform
        return "unknown"


def print_header(info: dict, args, targets: dict[str, float]) -> None:
    """The lines above the table (what ran where, with what)."""
    print("# evojax_rl solver benchmark\n")
    print(f"- date: {info['date']}")
    print(f"- JAX device: {info['device']}; float32")
    print(f"- host: {info['host']}; pycma always runs here, on the host CPU (float64, Python generation loop, "
          f"{info['blas_threads']} BLAS thread(s): OPENBLAS_NUM_THREADS)")
    print(f"- load average (1, 5, 15 min) at start: {info['load_average']}")
    print("- versions: " + ", ".join(f"{k} {v}" for k, v in info["versions"].items()))
    print(f"- command: `{info['command']}`")
    print(f"- throughput: pop {args.pop_size}, fastest of {args.repeats} interleaved repeats of "
          f"{args.generations} generations per compiled call (compile excluded), each from the state "
          f"after an untimed first call")
    if args.quick:
        print("- --quick: a smoke run; with so few, so short generations the timings are mostly per-call "
              "overhead and noise")
    print(f"- evaluations to target: budget {args.budget} generations, {args.seeds} seed(s), chunks of "
          f"{args.chunk}, time cap {args.target_seconds:g} s per cell and seed; target f - f* < "
          + ", ".join(f"{name} {value:g}" for name, value in targets.items()))
    print(flush=True)


def print_repeats(rows: list[dict]) -> None:
    """Every timed call's seconds, per cell and implementation (the table shows the fastest)."""
    print("\nEvery timed call (seconds per call of the timed generations, in the order run; none traced or "
          "compiled: the benchmark checks it):")
    for row in rows:
        print(f"- {row['solver']} {row['function']} d={row['dim']} {row['impl']}: "
              + ", ".join(f"{value:.6g}" for value in row["seconds"]))


def print_footer(rows: list[dict], args) -> None:
    """Legend, the per-solver hyperparameter alignment and the rows timed over fewer generations."""
    print()
    print("gen/s: generations per second (ask + evaluate + tell), fastest repeat; ours/peer > 1: ours faster. "
          "evals: median candidates evaluated until f - f* < target; "
          "— [g]: not reached, best gap g; @Ng: stopped after N generations (the cell's time cap, which stops all "
          "its peers at the same generation, or pycma's termination criteria); "
          "n/a: not the same algorithm.")
    shortened = sorted({(row["solver"], row["dim"], row["timed_generations"]) for row in rows
                        if row["timed_generations"] != args.generations})
    for solver, dim, length in shortened:
        print(f"† {solver} at d={dim}: timed over {length} generations per call instead of {args.generations} "
              "(O(P d^2) updates and O(d^3) eigendecompositions make each generation slow).")
    print("\nHyperparameters (same on both sides unless said):")
    for name in dict.fromkeys(row["solver"] for row in rows):
        print(f"- {name}: {SPECS[name].note}")


# ----------------------------------------------------------------------------------------------------------
# Command line.


def parse_args(argv: list[str] | None = None):
    """Parses the flags; ``--quick`` changes the defaults, explicit flags still win."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--solvers", default=",".join(solvers.NAMES),
                        help="comma-separated solver names (default: all)")
    parser.add_argument("--functions", help=f"comma-separated objectives (default: {DEFAULTS['functions']})")
    parser.add_argument("--dimensions", help=f"comma-separated dimensions (default: {DEFAULTS['dimensions']})")
    parser.add_argument("--pop-size", type=int, help="population for throughput, and for the evaluations to "
                        "target of OpenAI-ES, PEPG, ARS and the GA (default: 256)")
    parser.add_argument("--generations", type=int, help="generations per timed call (default: 50)")
    parser.add_argument("--generations-large", type=int,
                        help="generations per timed call for cma_es at d >= 1000 (default: 5)")
    parser.add_argument("--repeats", type=int,
                        help="interleaved timed repeats; the fastest is reported (default: 5)")
    parser.add_argument("--budget", type=int, help="max generations for evaluations to target (default: 2000)")
    parser.add_argument("--chunk", type=int, help="generations per compiled call in target runs (default: 50)")
    parser.add_argument("--target", type=float, help="f - f* threshold for every function (default: 1e-6 for "
                        "unimodal functions, rastrigin 0.5, ...; see the module docstring)")
    parser.add_argument("--target-seconds", type=float,
                        help="wall-time cap per cell and seed for the target runs of all peers together (default: 60)")
    parser.add_argument("--seeds", type=int, help="seeds per target cell, median reported (default: 1)")
    parser.add_argument("--peers", default=",".join(PEERS), help="comma list of ours,pycma,evosax")
    parser.add_argument("--json", metavar="OUT", help="also write the header and raw rows to this JSON file")
    parser.add_argument("--quick", action="store_true",
                        help="smoke run: sphere, d=10, pop 16, 10 timed generations, budget 40")
    args = parser.parse_args(argv)

    base = QUICK if args.quick else DEFAULTS
    for name, value in base.items():
        if getattr(args, name) is None:
            setattr(args, name, value)
    args.solvers = [s for s in args.solvers.split(",") if s]
    args.functions = [f for f in args.functions.split(",") if f]
    args.dimensions = [int(d) for d in args.dimensions.split(",") if d]
    args.peers = [p for p in args.peers.split(",") if p]
    for name in args.solvers:
        try:
            solvers.get(name)
        except ValueError as error:  # its message lists the names and suggests the closest
            parser.error(str(error))
    for name in args.functions:
        if name not in functions.NAMES:
            parser.error(f"unknown function {name!r}; choose from {', '.join(functions.NAMES)}")
    for peer in args.peers:
        if peer not in PEERS:
            parser.error(f"unknown peer {peer!r}; choose from {', '.join(PEERS)}")
    needs_even = {"openai_es", "pepg", "ars"} & set(args.solvers)
    if needs_even and args.pop_size % 2:
        parser.error(f"--pop-size must be even for {', '.join(sorted(needs_even))} (mirrored sampling)")
    for name in ("pop_size", "generations", "generations_large", "repeats", "budget", "chunk", "seeds"):
        if getattr(args, name) < 1:
            parser.error(f"--{name.replace('_', '-')} must be >= 1")
    if args.repeats < MIN_REPEATS:
        parser.error(f"--repeats must be >= {MIN_REPEATS}, got {args.repeats}: every timed call is printed, and "
                     "fewer cannot show whether the calls agree")
    return args


def main(argv: list[str] | None = None) -> None:
    """Runs every cell, prints header, table and footer, and optionally writes the JSON."""
    args = parse_args(argv)
    # pycma warns about e.g. flat fitness or a large popsize; the warnings do not change what is measured.
    warnings.filterwarnings("ignore", module="cma")
    info = header(args)
    targets = {f: (args.target if args.target is not None else DEFAULT_TARGETS[f]) for f in args.functions}
    print_header(info, args, targets)

    rows, began = [], time.perf_counter()
    cells = [(s, f, d) for s in args.solvers for f in args.functions for d in args.dimensions]
    for index, (solver, function, dimension) in enumerate(cells, 1):
        cell_began = time.perf_counter()
        # Compiled programs close over the objective, so the cache lives for one cell only.
        cell_rows = bench_cell(SPECS[solver], function, dimension, args, cache={})
        rows.extend(cell_rows)
        summary = ", ".join(f"{r['impl']} {format_rate(r['gens_per_s'])} gen/s" for r in cell_rows)
        print(f"[{index}/{len(cells)}] {solver} {function} d={dimension}: {summary} "
              f"({time.perf_counter() - cell_began:.1f} s)", file=sys.stderr, flush=True)

    print(table(rows, args))
    print_repeats(rows)
    print_footer(rows, args)
    total = time.perf_counter() - began
    print(f"\nTotal benchmark time: {total:.0f} s; load average (1, 5, 15 min) at the end: {load_average()}")
    if args.json:
        with open(args.json, "w") as handle:
            json.dump(dict(header=info, args=vars(args), targets=targets, total_seconds=total, rows=rows),
                      handle, indent=1, default=float)


if __name__ == "__main__":
    main()
