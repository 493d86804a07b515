"""solvers.branch.cond: lax.cond's values, and under vmap the costly branch runs only where some element takes it."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from evojax_rl import solvers
from evojax_rl.solvers import branch


def counted(calls):
    """A costly branch that records (through a callback inside it) the step of every time it actually runs
    (under vmap the callback runs once per element: the steps are what count)."""
    def true_fn(ops):
        x, step = ops
        jax.debug.callback(lambda s: calls.append(np.asarray(s).tolist()), step)
        return 2.0 * x + 1.0, step

    return true_fn


def steps(true_fn, x, due_at):
    """Ten steps of ``x <- cond(step in due_at, true_fn, identity)``."""
    def body(x, step):
        due = jnp.any(step == due_at)
        x, _ = branch.cond(due, true_fn, lambda ops: ops, (x, step))
        return x, None

    return jax.lax.scan(body, x, jnp.arange(10))[0]


def test_values_are_lax_conds():
    calls = []
    x = jnp.arange(3.0)
    out = jax.jit(steps, static_argnums=0)(counted(calls), x, jnp.asarray([3, 7]))
    np.testing.assert_array_equal(out, 4 * x + 3)          # twice x -> 2x + 1
    assert calls == [3, 7]


@pytest.mark.parametrize("due_at", [(3, 7), (99,)])
def test_under_vmap_the_branch_runs_only_when_due(due_at):
    calls = []
    xs = jnp.arange(12.0).reshape(4, 3)
    due = jnp.broadcast_to(jnp.asarray(due_at), (4, len(due_at)))   # batched, in lockstep (as seeds)
    out = jax.jit(jax.vmap(lambda x, d: steps(counted(calls), x, d)))(xs, due)
    np.testing.assert_array_equal(out, xs * 4 + 3 if due_at != (99,) else xs)
    # a lax.cond with a batched predicate is a select: its branch (and callback) would run in all 10 steps
    assert sorted(set(calls)) == [step for step in due_at if step < 10]


def test_elements_out_of_step_each_take_their_own_branch():
    calls = []
    due = jnp.asarray([[3, 7], [5, 5], [99, 99]])          # element 2 is never due
    xs = jnp.ones((3, 2))
    out = jax.jit(jax.vmap(lambda x, d: steps(counted(calls), x, d)))(xs, due)
    np.testing.assert_array_equal(out, jnp.stack([xs[0] * 4 + 3, xs[1] * 2 + 1, xs[2]]))
    assert sorted(set(calls)) == [3, 5, 7]                  # the union of the elements' steps, not all 10


def test_nested_vmap_keeps_the_branch():
    calls = []
    xs = jnp.ones((2, 3, 4))
    due = jnp.full((2, 3, 1), 4)
    out = jax.jit(jax.vmap(jax.vmap(lambda x, d: steps(counted(calls), x, d))))(xs, due)
    np.testing.assert_array_equal(out, xs * 2 + 1)
    assert sorted(set(calls)) == [4]


def eigh_places(jaxpr, inside_cond=False):
    """``inside_cond`` for every eigh of a jaxpr, through every nested jaxpr (scan bodies, cond branches...)."""
    places = []
    for eqn in jaxpr.eqns:
        if eqn.primitive.name == "eigh":
            places.append(inside_cond)
        nested = inside_cond or eqn.primitive.name == "cond"
        for value in eqn.params.values():
            for item in value if isinstance(value, (tuple, list)) else (value,):
                inner = getattr(item, "jaxpr", item)
                if hasattr(inner, "eqns"):
                    places.extend(eigh_places(inner, nested))
    return places


def test_cma_es_vmapped_over_seeds_decomposes_only_when_due():
    """Vmapped over seeds, CMA-ES's eigendecomposition stays inside a conditional (a select would run it in
    every generation), and the seeds decompose in the generations a single run does (n = 200, pop 8: every
    5th generation)."""
    solver = solvers.cma_es(8, sigma=0.5)

    def run(key):
        state = solver.init(key, jnp.zeros(200))

        def body(state, k):
            population, state = solver.ask(k, state)
            state = solver.tell(state, population, -jnp.sum(population**2, axis=1))
            return state, state.decomposed_at

        return jax.lax.scan(body, state, jax.random.split(key, 12))[1]

    keys = jax.random.split(jax.random.PRNGKey(0), 3)
    places = eigh_places(jax.make_jaxpr(jax.vmap(run))(keys).jaxpr)
    assert places and all(places), places
    decomposed_at = np.asarray(jax.jit(jax.vmap(run))(keys))
    single = np.asarray(jax.jit(run)(keys[0]))
    np.testing.assert_array_equal(single, [0, 0, 0, 0, 5, 5, 5, 5, 5, 10, 10, 10])
    np.testing.assert_array_equal(decomposed_at, np.broadcast_to(single, decomposed_at.shape))
