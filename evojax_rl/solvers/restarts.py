"""Restart strategies: IPOP and BIPOP as pure wrappers around a solver factory.

IPOP (Auger & Hansen 2005, "A Restart CMA Evolution Strategy With Increasing Population Size", CEC): when a
run meets a termination criterion (:mod:`evojax_rl.solvers.termination`: the solver's ``stop`` and the
history criteria), a new run starts from a fresh start point with the population multiplied by ``increase``
(2), up to ``max_restarts`` (9) restarts.

BIPOP (Hansen 2009, "Benchmarking a BI-Population CMA-ES on the BBOB-2009 Function Testbed", GECCO workshop;
as pycma's ``cma.fmin(..., restarts=9, bipop=True)``): two interleaved regimes. The first run (population
``pop_size``) is booked as small. Before each restart, the regime that has used fewer evaluations runs next
(small while ``small < max(1, large)``). With ``e`` the number of earlier runs that were not interleaved small
ones, a large run has population ``pop_size * increase^e`` and the factory's sigma; a small run has population
``pop_size * (increase^e)^(u^2)``, sigma scaled by ``0.01^v`` (``u, v ~ U(0, 1)``) and at most
``0.5 * large / population`` generations. Large runs keep the first run's ``maxiter``. The strategy ends
after ``max_restarts`` large restarts (small ones do not count).

Design: a population that changes size inside one compiled program. The solver states of CMA-ES,
sep-CMA-ES and SNES do not depend on the population size, only their ``ask``/``tell`` programs do, so the
wrapper builds one solver per population rung ``pop_size * increase^k`` (k = 0 .. max_restarts), keeps one run
state, and picks the rung's ``ask``/``tell`` with ``lax.switch``: each generation costs what its population
costs, and nothing is recompiled at a restart. The alternative, one maximal population with a mask, would
evaluate and sort ``pop_size * 2^9`` candidates in every generation of every run (512 times the work of the
first run). The price is that a population must be a rung: BIPOP's small population is rounded down to the
rung below pycma's ``int(pop_size * (increase^e)^(u^2))`` (same sigma, same budget rule). The wrapper's
``ask`` returns ``pop_size * increase^max_restarts`` candidates of which the first ``active_pop_size(state)``
belong to the run (the rest repeat its first candidate; their fitness is ignored), so it is a Solver for
any ask/tell loop; :func:`optimize` runs the wrapper in one ``lax.scan`` evaluating only the active
candidates.

Restarts draw their start from ``start(key) -> params`` when given (BBOB's uniform start in [-4, 4]^n),
else restart from the initial params. The termination history is the wrapper's (the solver states keep their
fields); ``state.stop_bits`` names the history criteria of the last stop
(:func:`~evojax_rl.solvers.termination.criteria_names`), while a stop by the solver's own ``stop`` alone sets
no bit. The solver's sigma-relative criteria (tolfacupx, tolupsigma) refer to the factory's sigma, also in
BIPOP's small runs, whose sigma is up to 100 times smaller (pycma refers them to the run's sigma0). After the
last allowed restart the strategy keeps restarting at the largest population, so a scan
of any length stays well defined; ``state.restarts`` and ``state.finished`` tell where the strategy ended.
"""

from __future__ import annotations

import functools
import numbers
from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp

from evojax_rl.solvers import base, termination

PyTree = Any


class RestartState(NamedTuple):
    run: Any                       # the current run's solver state (the same structure on every rung)
    history: termination.FitnessHistory  # the current run's history, for the history criteria
    rung: jax.Array                # int32: the run's population is populations[rung]
    max_generations: jax.Array     # float: the run's maxiter
    stopped: jax.Array             # bool: the run met a criterion; the next ask restarts
    stop_bits: jax.Array           # int32: the criteria of the last stop (termination.condition_bits)
    runs: jax.Array                # int32: runs started so far (1 after init)
    small_runs: jax.Array          # int32: BIPOP's interleaved small runs so far
    small: jax.Array               # bool: the current run is a small one (the first run is booked as small)
    small_evaluations: jax.Array   # int32: evaluations booked as small (BIPOP)
    large_evaluations: jax.Array   # int32: evaluations booked as large
    evaluations: jax.Array         # int32: evaluations over all runs
    best: base.BestSoFar           # the best over all runs
    start: Any                     # params of the first run (restarts use them without ``start``)

    @property
    def restarts(self):
        """Restarts counted as pycma counts them (the large ones for BIPOP)."""
        return self.runs - 1 - self.small_runs


class RestartSolver(NamedTuple):
    """A restart strategy: :class:`~evojax_rl.solvers.base.Solver`'s fields (``pop_size`` is the largest
    population, the length of ``ask``'s output) and ``populations`` (the rungs), ``active_pop_size(state)``
    (how many of ``ask``'s candidates the run uses) and ``generation(fitness_fn)`` (a compiled-scan step that
    evaluates only those)."""

    init: Callable
    ask: Callable
    tell: Callable
    best: Callable
    center: Callable
    pop_size: int
    name: str
    normalize_obs: bool | None
    stop: Callable | None
    populations: tuple[int, ...]
    active_pop_size: Callable
    generation: Callable
    finished: Callable


class Metrics(NamedTuple):
    """Per generation of :func:`optimize`: leading axis ``generations``."""

    best_fitness: jax.Array
    evaluations: jax.Array
    pop_size: jax.Array
    restarts: jax.Array
    runs: jax.Array
    stopped: jax.Array             # the run met a criterion in this generation (the next one restarts)
    small: jax.Array               # the run is booked as small (BIPOP)


def ipop(factory: Callable[[int], base.Solver], *, pop_size: int, max_restarts: int = 9, increase: int = 2,
         start: Callable[[jax.Array], PyTree] | None = None,
         tolerances: dict | termination.Tolerances | None = None) -> RestartSolver:
    """IPOP restarts of ``factory(pop_size) -> Solver`` (module docstring).

    Args:
      factory: builds the solver for a population, e.g. ``lambda p: solvers.cma_es(p, sigma=2.0)``; its
        solvers must have ``stop`` (or None: only the history criteria stop a run) and state shapes that do not
        depend on the population (CMA-ES, sep-CMA-ES, SNES).
      pop_size: the first run's population (>= 2).
      max_restarts: restarts with a larger population (>= 0). Default 9.
      increase: the population factor per restart (int >= 2). Default 2.
      start: ``start(key) -> params`` for each restart's start point. Default: the initial params.
      tolerances: the history criteria's thresholds (:class:`~evojax_rl.solvers.termination.Tolerances`).

    Returns:
      A :class:`RestartSolver` whose state is :class:`RestartState`.
    """
    return _restarts("ipop", factory, pop_size, max_restarts, increase, start, tolerances)


def bipop(factory: Callable[[int], base.Solver], *, pop_size: int, max_restarts: int = 9, increase: int = 2,
          start: Callable[[jax.Array], PyTree] | None = None,
          tolerances: dict | termination.Tolerances | None = None) -> RestartSolver:
    """BIPOP restarts of ``factory`` (module docstring); the arguments are :func:`ipop`'s. The solver states
    need a ``sigma`` field (small runs scale it)."""
    return _restarts("bipop", factory, pop_size, max_restarts, increase, start, tolerances)


def _restarts(kind, factory, pop_size, max_restarts, increase, start, tolerances) -> RestartSolver:
    name = kind
    if not callable(factory):
        raise TypeError(f"{name}: factory must be a callable pop_size -> Solver, e.g. "
                        f"lambda p: solvers.cma_es(p, sigma=2.0); got {factory!r}")
    pop_size = base.check_pop_size(pop_size, solver=name)
    for value, label, minimum in ((max_restarts, "max_restarts", 0), (increase, "increase", 2)):
        if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < minimum:
            raise ValueError(f"{name}: {label} must be an int >= {minimum}, got {value!r}")
    if start is not None and not callable(start):
        raise TypeError(f"{name}: start must be a callable key -> params or None, got {start!r}")
    tolerances = termination.check_tolerances(tolerances, solver=name)
    populations = tuple(pop_size * increase**k for k in range(max_restarts + 1))
    rungs = tuple(factory(p) for p in populations)
    for p, solver in zip(populations, rungs):
        if getattr(solver, "pop_size", None) != p:
            raise ValueError(f"{name}: factory({p}) must return a Solver with pop_size {p}, got "
                             f"{getattr(solver, 'pop_size', None)!r}")
    largest = populations[-1]
    bipop_mode = kind == "bipop"

    def dimension_of(params):
        return base.flatten(params)[0].size

    def first_max_generations(n):
        return termination.max_generations(n, pop_size, tolerances)

    def init(key, params) -> RestartState:
        run = rungs[0].init(key, params)
        for p, solver in zip(populations[1:], rungs[1:]):
            other = jax.eval_shape(solver.init, key, params)
            if jax.tree_util.tree_structure(other) != jax.tree_util.tree_structure(run) or any(
                    a.shape != b.shape for a, b in zip(jax.tree_util.tree_leaves(other),
                                                       jax.tree_util.tree_leaves(run))):
                raise ValueError(f"{name}: the solver state must not depend on the population, but "
                                 f"{solver.name}'s differs between pop_size {pop_size} and {p}")
        if bipop_mode and not hasattr(run, "sigma"):
            raise ValueError(f"{name}: BIPOP scales the state's sigma; {rungs[0].name}'s state has no sigma")
        flat, _ = base.flatten(params)
        n, dtype = flat.size, flat.dtype
        zero = jnp.zeros((), jnp.int32)
        return RestartState(
            run=run,
            history=termination.init_history(termination.recent_length(n, pop_size),
                                             termination.records_capacity(n, pop_size, tolerances), dtype),
            rung=zero, max_generations=jnp.asarray(first_max_generations(n), jnp.float32),
            stopped=jnp.zeros((), bool), stop_bits=zero, runs=jnp.ones((), jnp.int32), small_runs=zero,
            small=jnp.asarray(bipop_mode), small_evaluations=zero, large_evaluations=zero, evaluations=zero,
            best=base.init_best(params, dtype), start=params)

    def restart(key, state: RestartState) -> RestartState:
        n = dimension_of(state.start)
        key_init, key_start, key_size, key_sigma = jax.random.split(key, 4)
        params = state.start if start is None else start(key_start)
        run = rungs[0].init(key_init, params)
        runs = state.runs + 1
        if bipop_mode:
            go_small = state.small_evaluations < jnp.maximum(1, state.large_evaluations)
            small_runs = state.small_runs + go_small.astype(jnp.int32)
            exponent = state.runs - small_runs             # pycma's irun - runs_with_small
            u = jax.random.uniform(key_size, dtype=jnp.float32)
            small_rung = jnp.floor(exponent * u**2 + 1e-6).astype(jnp.int32)
            rung = jnp.where(go_small, small_rung, exponent)
            factor = jnp.where(go_small, 0.01 ** jax.random.uniform(key_sigma, dtype=jnp.float32), 1.0)
            run = run._replace(sigma=(run.sigma * factor).astype(run.sigma.dtype))
            rung = jnp.clip(rung, 0, max_restarts)
            population = jnp.asarray(populations, jnp.float32)[rung]
            max_generations = jnp.where(
                go_small, jnp.minimum(first_max_generations(n), 0.5 * state.large_evaluations / population),
                first_max_generations(n))
        else:
            go_small = jnp.zeros((), bool)
            small_runs = state.small_runs
            rung = jnp.minimum(state.rung + 1, max_restarts)
            maxima = jnp.asarray([termination.max_generations(n, p, tolerances) for p in populations], jnp.float32)
            max_generations = maxima[rung]
        history = termination.init_history(state.history.recent_best.shape[0], state.history.record_best.shape[0],
                                           state.history.run_best.dtype)
        return state._replace(run=run, history=history, rung=rung.astype(jnp.int32),
                              max_generations=max_generations.astype(jnp.float32), stopped=jnp.zeros((), bool),
                              runs=runs, small_runs=small_runs, small=go_small)

    def maybe_restart(key, state):
        return jax.lax.cond(state.stopped, lambda: restart(key, state), lambda: state)

    def rung_tell(k, state: RestartState, population, fitness) -> RestartState:
        solver, p = rungs[k], populations[k]
        n = dimension_of(state.start)
        run = solver.tell(state.run, population, fitness)
        history = termination.update_history(state.history, fitness.astype(state.history.run_best.dtype),
                                             dimension=n, pop_size=p, tolerances=tolerances)
        conditions = termination.history_conditions(history, dimension=n, pop_size=p, tolerances=tolerances)
        conditions["maxiter"] = history.generation >= state.max_generations
        if solver.stop is not None:
            conditions["solver"] = solver.stop(run)
        bits = termination.condition_bits({k_: v for k_, v in conditions.items() if k_ != "solver"})
        stopped = termination.any_condition(conditions)
        small = state.small
        return state._replace(
            run=run, history=history, stopped=stopped, stop_bits=jnp.where(stopped, bits, state.stop_bits),
            small_evaluations=state.small_evaluations + jnp.where(small, p, 0),
            large_evaluations=state.large_evaluations + jnp.where(small, 0, p),
            evaluations=state.evaluations + p,
            best=base.update_best(state.best, population, fitness))

    def padded(population, p):
        def pad(leaf):
            filler = jnp.broadcast_to(leaf[:1], (largest - p, *leaf.shape[1:]))
            return jnp.concatenate([leaf, filler], axis=0)
        return jax.tree_util.tree_map(pad, population)

    def ask(key, state: RestartState):
        key_restart, key_sample = jax.random.split(key)
        state = maybe_restart(key_restart, state)

        def branch(k):
            def go(run):
                population, run = rungs[k].ask(key_sample, run)
                return padded(population, populations[k]), run
            return go

        population, run = jax.lax.switch(state.rung, [branch(k) for k in range(len(rungs))], state.run)
        return population, state._replace(run=run)

    def tell(state: RestartState, population, fitness) -> RestartState:
        fitness = base.check_fitness(fitness, largest, solver=name)

        def branch(k):
            p = populations[k]
            return lambda: rung_tell(k, state, jax.tree_util.tree_map(lambda leaf: leaf[:p], population),
                                     fitness[:p])

        return jax.lax.switch(state.rung, [branch(k) for k in range(len(rungs))])

    def generation(fitness_fn):
        """``step(state, key) -> (state, Metrics)``: restart if due, then ask, evaluate and tell on the run's
        population only."""

        def step(state, key):
            key_restart, key_sample = jax.random.split(key)
            state = maybe_restart(key_restart, state)

            def branch(k):
                def go():
                    population, run = rungs[k].ask(key_sample, state.run)
                    fitness = jax.vmap(fitness_fn)(population)
                    return rung_tell(k, state._replace(run=run), population, fitness)
                return go

            state = jax.lax.switch(state.rung, [branch(k) for k in range(len(rungs))])
            return state, Metrics(best_fitness=state.best.fitness, evaluations=state.evaluations,
                                  pop_size=active_pop_size(state), restarts=state.restarts, runs=state.runs,
                                  stopped=state.stopped, small=state.small)

        return step

    def active_pop_size(state):
        return jnp.asarray(populations, jnp.int32)[state.rung]

    def finished(state):
        """Whether the strategy has used its restarts and its last run has stopped (pycma would end here)."""
        return state.stopped & (state.restarts >= max_restarts)

    return RestartSolver(init=init, ask=ask, tell=tell, best=base.best_of, center=lambda s: rungs[0].center(s.run),
                         pop_size=largest, name=f"{kind}({rungs[0].name})", normalize_obs=None, stop=None,
                         populations=populations, active_pop_size=active_pop_size, generation=generation,
                         finished=finished)


def optimize(solver: RestartSolver, fitness_fn: Callable[[PyTree], jax.Array], params: PyTree, *,
             generations: int, key: jax.Array, state: RestartState | None = None, start: int = 0):
    """Runs a restart strategy for ``generations`` generations in one compiled ``lax.scan``, evaluating only
    the active population (``fitness_fn`` maps one candidate to a scalar; higher is better). Generation g
    draws from ``fold_in(key, g)``. Returns ``(state, Metrics)`` with Metrics of leading axis ``generations``."""
    if not isinstance(solver, RestartSolver):
        raise TypeError(f"restarts.optimize: solver must come from restarts.ipop or restarts.bipop, got {solver!r}")
    if isinstance(generations, bool) or not isinstance(generations, numbers.Integral) or generations < 1:
        raise ValueError(f"restarts.optimize: generations must be an int >= 1, got {generations!r}")
    if state is None:
        state = solver.init(key, params)
    return _compiled(solver, fitness_fn, int(generations))(state, key, jnp.asarray(start, jnp.int32))


@functools.lru_cache(maxsize=32)
def _compiled(solver, fitness_fn, generations):
    step = solver.generation(fitness_fn)

    @jax.jit
    def run(state, key, start):
        def body(state, generation):
            return step(state, jax.random.fold_in(key, generation))
        return jax.lax.scan(body, state, start + jnp.arange(generations, dtype=jnp.int32))

    return run


__all__ = ["RestartSolver", "RestartState", "Metrics", "ipop", "bipop", "optimize"]
