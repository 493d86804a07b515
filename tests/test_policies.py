"""Policies: shapes and dtypes per policy x head, forward passes against numpy references, the heads' action
mappings, vmap over a population, jit, the flax adapter, and every validation message."""

from __future__ import annotations

import functools
import math
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from evojax_rl import policies as P
from evojax_rl.policies import heads

OBS, ACT = 5, 3
KEY = jax.random.key(0)


def _sigmoid(x):
    return 1.0 / (1.0 + np.exp(-x))


HIDDEN = 7   # one width for every hidden layer: init compiles once per weight shape, so tests share shapes


def _factories():
    return {
        "linear": lambda head: P.linear(head=head, init_scale=0.5),
        "mlp": lambda head: P.mlp((HIDDEN, HIDDEN), head=head),
        "gru": lambda head: P.gru(HIDDEN, head=head),
        "lstm": lambda head: P.lstm(HIDDEN, head=head),
    }


def _heads():
    return {
        "continuous": heads.continuous(),
        "argmax": heads.argmax(),
        "softmax_sample": heads.softmax_sample(),
        "single_value": heads.single_value(ACT),
    }


@functools.lru_cache(maxsize=None)
def _built(policy_name: str, head_name: str = "continuous"):
    """(policy, params, jitted apply), shared between tests to keep compilation (the slow part) down."""
    policy = _factories()[policy_name](_heads()[head_name])
    return policy, policy.init(KEY, OBS, ACT), jax.jit(policy.apply)


def _np_params(params, seed):
    """``params`` with every leaf replaced by numpy N(0, 0.5^2) draws (non-zero biases exercise every term)."""
    rng = np.random.default_rng(seed)
    return jax.tree_util.tree_map(lambda x: jnp.asarray(0.5 * rng.normal(size=x.shape), jnp.float32), params)


def _stack(trees):
    return jax.tree_util.tree_map(lambda *xs: jnp.stack(xs), *trees)


def _shapes(policy, obs_size, action_size):
    """The parameter shapes ``init`` would produce, traced but neither compiled nor run (sizes stay static)."""
    return jax.eval_shape(lambda key: policy.init(key, obs_size, action_size), KEY)


def _count(params) -> int:
    return sum(math.prod(leaf.shape) for leaf in jax.tree_util.tree_leaves(params))


# ---------------------------------------------------------------------------------------------------------
# Shapes, dtypes, ranges for every policy x head.
# ---------------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("head_name", list(_heads()))
@pytest.mark.parametrize("policy_name", list(_factories()))
def test_action_shape_dtype_range(policy_name, head_name):
    head = _heads()[head_name]
    policy, params, step = _built(policy_name, head_name)
    for leaf in jax.tree_util.tree_leaves(params):
        assert leaf.dtype == jnp.float32
    carry = policy.initial_carry(params)
    obs_batch = 3.0 * jax.random.normal(jax.random.key(1), (12, OBS))
    for t, obs in enumerate(obs_batch):
        action, carry = step(params, obs, carry, jax.random.key(t))
        if head.discrete:
            assert action.shape == () and action.dtype == jnp.int32
            assert 0 <= int(action) < ACT
        else:
            assert action.shape == (ACT,) and action.dtype == jnp.float32
            assert bool(jnp.all(jnp.abs(action) <= 1.0))
    assert jax.tree_util.tree_structure(carry) == jax.tree_util.tree_structure(policy.initial_carry(params))


def test_policy_names_and_registry():
    assert {name: f().name for name, f in P.POLICIES.items()} == {
        n: n for n in ("linear", "mlp", "gru", "lstm", "constant", "conv")}
    policy = P.make("mlp", hidden_sizes=(4,), head="argmax")
    params = _shapes(policy, OBS, ACT)
    assert [layer["w"].shape for layer in params["layers"]] == [(OBS, 4), (4, ACT)]


def test_param_counts():
    # eval_shape: the shapes without running (or compiling) the initializers.
    def count(policy, obs_size, action_size):
        return _count(_shapes(policy, obs_size, action_size))

    assert count(P.mlp(), 27, 8) == 27 * 64 + 64 + 64 * 64 + 64 + 64 * 8 + 8 == 6472
    assert count(P.linear(), 27, 8) == 27 * 8 + 8
    assert count(P.linear(bias=False), 27, 8) == 27 * 8
    assert count(P.gru(32), 27, 8) == 3 * 32 * (27 + 32 + 1) + 32 * 8 + 8
    assert count(P.lstm(32), 27, 8) == 4 * 32 * (27 + 32 + 1) + 32 * 8 + 8
    # single_value needs one output unit whatever the number of actions.
    shapes = _shapes(P.mlp((4,), head=heads.single_value(6)), 3, 6)
    assert shapes["layers"][-1]["w"].shape == (4, 1)


# ---------------------------------------------------------------------------------------------------------
# Linear and MLP forward passes.
# ---------------------------------------------------------------------------------------------------------


def test_linear_zero_init_outputs_zero():
    policy = P.linear()
    params = policy.init(KEY, OBS, ACT)
    assert all(bool(jnp.all(leaf == 0)) for leaf in jax.tree_util.tree_leaves(params))
    action, carry = policy.apply(params, jnp.arange(OBS, dtype=jnp.float32), (), KEY)
    np.testing.assert_array_equal(np.asarray(action), np.zeros(ACT, np.float32))
    assert carry == ()


def test_linear_matches_numpy():
    policy = P.linear(init_scale=0.3)
    params = policy.init(KEY, OBS, ACT)
    assert float(jnp.std(params["w"])) > 0.05
    params = {**params, "b": jnp.array([0.1, -0.2, 0.3], jnp.float32)}
    obs = np.linspace(-1, 1, OBS).astype(np.float32)
    expected = np.tanh(obs @ np.asarray(params["w"]) + np.asarray(params["b"]))
    np.testing.assert_allclose(policy.apply(params, obs, (), KEY)[0], expected, rtol=1e-5, atol=1e-6)
    no_bias = P.linear(bias=False, init_scale=0.3)
    p2 = no_bias.init(KEY, OBS, ACT)
    assert set(p2) == {"w"}
    expected = np.tanh(obs @ np.asarray(p2["w"]))
    np.testing.assert_allclose(no_bias.apply(p2, obs, (), KEY)[0], expected, rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize(
    "activation,np_fn",
    [
        ("tanh", np.tanh),
        ("relu", lambda x: np.maximum(x, 0.0)),
        ("elu", lambda x: np.where(x > 0, x, np.expm1(x))),
        ("sigmoid", _sigmoid),
        ("identity", lambda x: x),
        ("gelu", lambda x: 0.5 * x * (1 + np.tanh(np.sqrt(2 / np.pi) * (x + 0.044715 * x**3)))),
    ],
)
def test_mlp_matches_numpy_forward(activation, np_fn):
    policy = P.mlp((4, 3), activation=activation)
    rng = np.random.default_rng(0)
    sizes = [OBS, 4, 3, ACT]
    layers = [
        {"w": rng.normal(size=(a, b)).astype(np.float32), "b": rng.normal(size=(b,)).astype(np.float32)}
        for a, b in zip(sizes[:-1], sizes[1:])
    ]
    params = {"layers": [{k: jnp.asarray(v) for k, v in layer.items()} for layer in layers]}
    obs = rng.normal(size=OBS).astype(np.float32)
    h = obs.astype(np.float64)
    for layer in layers[:-1]:
        h = np_fn(h @ layer["w"] + layer["b"])
    expected = np.tanh(h @ layers[-1]["w"] + layers[-1]["b"])
    action, _ = jax.jit(policy.apply)(params, obs, (), KEY)
    np.testing.assert_allclose(np.asarray(action), expected, rtol=1e-4, atol=1e-5)


def test_mlp_init_lecun_normal_zero_bias():
    # Exactly jax's lecun_normal (which flax's nn.Dense uses by default) with one split key per layer.
    _, params, _ = _built("mlp")
    keys = jax.random.split(KEY, 3)
    for key, layer, shape in zip(keys, params["layers"], [(OBS, HIDDEN), (HIDDEN, HIDDEN), (HIDDEN, ACT)]):
        ref = jax.nn.initializers.lecun_normal()(key, shape, jnp.float32)
        np.testing.assert_array_equal(np.asarray(layer["w"]), np.asarray(ref))
        np.testing.assert_array_equal(np.asarray(layer["b"]), np.zeros(shape[1]))


def test_mlp_output_init_scale_scales_only_the_output_layer():
    # The same draw as the default, the output layer's weights times the scale; 0 gives the zero policy.
    _, default, _ = _built("mlp")
    for scale in (0.0, 0.5):
        params = P.mlp((HIDDEN, HIDDEN), output_init_scale=scale).init(KEY, OBS, ACT)
        for k, (layer, ref) in enumerate(zip(params["layers"], default["layers"])):
            factor = scale if k == len(default["layers"]) - 1 else 1.0
            np.testing.assert_array_equal(np.asarray(layer["w"]), factor * np.asarray(ref["w"]))
            np.testing.assert_array_equal(np.asarray(layer["b"]), np.asarray(ref["b"]))
    zero = P.mlp((HIDDEN, HIDDEN), output_init_scale=0)
    obs = jax.random.normal(KEY, (OBS,)) * 3.0
    action, _ = zero.apply(zero.init(KEY, OBS, ACT), obs, (), None)
    np.testing.assert_array_equal(np.asarray(action), np.zeros(ACT))


def test_mlp_empty_hidden_is_affine():
    params = _shapes(P.mlp(()), OBS, ACT)
    assert len(params["layers"]) == 1 and params["layers"][0]["w"].shape == (OBS, ACT)


def test_mlp_callable_activation():
    policy = P.mlp((HIDDEN, HIDDEN), activation=jnp.sin)
    params = policy.init(KEY, OBS, ACT)
    obs = jnp.ones(OBS)
    h = obs
    for layer in params["layers"][:-1]:
        h = jnp.sin(h @ layer["w"] + layer["b"])
    expected = jnp.tanh(h @ params["layers"][-1]["w"] + params["layers"][-1]["b"])
    np.testing.assert_allclose(policy.apply(params, obs, (), None)[0], expected, rtol=1e-6)


# ---------------------------------------------------------------------------------------------------------
# Heads.
# ---------------------------------------------------------------------------------------------------------


def test_single_value_intervals():
    values = jnp.array([-1.0, -0.9, -0.34, -0.32, 0.0, 0.32, 0.34, 0.5, 0.999, 1.0])
    np.testing.assert_array_equal(np.asarray(heads.interval_index(values, 3)), [0, 0, 0, 1, 1, 1, 2, 2, 2, 2])
    np.testing.assert_array_equal(np.asarray(heads.interval_index(jnp.array([-1.0, -0.01, 0.0, 1.0]), 2)), [0, 0, 1, 1])
    np.testing.assert_array_equal(np.asarray(heads.interval_index(jnp.array([-5.0, 5.0]), 4)), [0, 3])
    # Through the head: raw = arctanh(value), so tanh(raw) lands on the hand-picked values.
    head = heads.single_value(3)
    assert head.units(3) == 1 and head.discrete
    for value, action in [(-0.9, 0), (0.0, 1), (0.5, 2), (1.0, 2), (-1.0, 0)]:
        raw = jnp.array([np.arctanh(value) if abs(value) < 1 else np.copysign(np.inf, value)], jnp.float32)
        out = head.act(raw, None)
        assert out.dtype == jnp.int32 and int(out) == action, (value, int(out))


def test_argmax_picks_largest_logit():
    head = heads.argmax()
    assert head.units(4) == 4
    for logits, expected in [([0.1, 2.0, -1.0, 1.9], 1), ([-3.0, -2.0, -5.0, -1.0], 3), ([7.0, 7.0, 0.0, 0.0], 0)]:
        out = head.act(jnp.array(logits), None)
        assert out.dtype == jnp.int32 and int(out) == expected


@pytest.mark.parametrize("temperature", [1.0, 0.5])
def test_softmax_sample_frequencies(temperature):
    head = heads.softmax_sample(temperature)
    logits = jnp.array([1.0, 0.0, -1.0, 0.5])
    n = 20000
    samples = jax.jit(jax.vmap(head.act, in_axes=(None, 0)))(logits, jax.random.split(jax.random.key(42), n))
    assert samples.dtype == jnp.int32
    counts = np.bincount(np.asarray(samples), minlength=4)
    probs = np.asarray(jax.nn.softmax(logits / temperature), np.float64)
    chi2 = float(np.sum((counts - n * probs) ** 2 / (n * probs)))
    # 3 degrees of freedom: P(chi2 > 16.27) = 0.001.
    assert chi2 < 16.27, (counts, n * probs)


def test_continuous_head_is_tanh():
    head = heads.continuous()
    raw = jnp.array([-100.0, -1.0, 0.0, 0.5, 100.0])
    np.testing.assert_allclose(head.act(raw, None), np.tanh(np.asarray(raw)), rtol=1e-6)
    assert head.units(5) == 5 and not head.discrete and not head.needs_key


def test_head_by_name():
    assert heads.get("argmax").name == "argmax"
    assert _shapes(P.mlp(head="softmax_sample"), OBS, ACT)["layers"][-1]["w"].shape == (64, ACT)


# ---------------------------------------------------------------------------------------------------------
# Recurrent cells against numpy references.
# ---------------------------------------------------------------------------------------------------------


def _np_gru(cell, x, h):
    H = h.shape[0]
    wx, wh, b = (np.asarray(cell[k], np.float64) for k in ("wx", "wh", "b"))
    z = _sigmoid(x @ wx[:, :H] + h @ wh[:, :H] + b[:H])
    r = _sigmoid(x @ wx[:, H:2 * H] + h @ wh[:, H:2 * H] + b[H:2 * H])
    n = np.tanh(x @ wx[:, 2 * H:] + (r * h) @ wh[:, 2 * H:] + b[2 * H:])
    return z * h + (1 - z) * n


def _np_lstm(cell, x, h, c):
    H = h.shape[0]
    wx, wh, b = (np.asarray(cell[k], np.float64) for k in ("wx", "wh", "b"))
    pre = x @ wx + h @ wh + b
    i, f, g, o = _sigmoid(pre[:H]), _sigmoid(pre[H:2 * H]), np.tanh(pre[2 * H:3 * H]), _sigmoid(pre[3 * H:])
    c = f * c + i * g
    return o * np.tanh(c), c


def test_gru_matches_numpy_reference():
    policy, params, step = _built("gru")
    params = _np_params(params, 3)
    carry = policy.initial_carry(params)
    assert carry.shape == (HIDDEN,) and carry.dtype == jnp.float32
    np.testing.assert_array_equal(np.asarray(carry), 0.0)
    h_ref = np.zeros(HIDDEN)
    previous = np.asarray(carry)
    for obs in np.random.default_rng(1).normal(size=(4, OBS)):
        action, carry = step(params, jnp.asarray(obs, jnp.float32), carry, KEY)
        h_ref = _np_gru(params["cell"], obs, h_ref)
        np.testing.assert_allclose(np.asarray(carry), h_ref, rtol=1e-4, atol=1e-5)
        out = params["out"]
        expected = np.tanh(h_ref @ np.asarray(out["w"]) + np.asarray(out["b"]))
        np.testing.assert_allclose(np.asarray(action), expected, rtol=1e-4, atol=1e-5)
        assert np.max(np.abs(np.asarray(carry) - previous)) > 1e-3   # the state moves
        previous = np.asarray(carry)


def test_lstm_matches_numpy_reference():
    H = HIDDEN
    policy, params, step = _built("lstm")
    b = np.asarray(params["cell"]["b"])
    np.testing.assert_array_equal(b[H:2 * H], 1.0)                      # forget bias
    np.testing.assert_array_equal(np.concatenate([b[:H], b[2 * H:]]), 0.0)
    params = _np_params(params, 4)
    h, c = policy.initial_carry(params)
    assert h.shape == c.shape == (H,)
    np.testing.assert_array_equal(np.asarray(h), 0.0)
    np.testing.assert_array_equal(np.asarray(c), 0.0)
    carry = (h, c)
    h_ref, c_ref = np.zeros(H), np.zeros(H)
    previous = np.zeros(2 * H)
    for obs in np.random.default_rng(2).normal(size=(4, OBS)):
        action, carry = step(params, jnp.asarray(obs, jnp.float32), carry, KEY)
        h_ref, c_ref = _np_lstm(params["cell"], obs, h_ref, c_ref)
        np.testing.assert_allclose(np.asarray(carry[0]), h_ref, rtol=1e-4, atol=1e-5)
        np.testing.assert_allclose(np.asarray(carry[1]), c_ref, rtol=1e-4, atol=1e-5)
        out = params["out"]
        np.testing.assert_allclose(
            np.asarray(action), np.tanh(h_ref @ np.asarray(out["w"]) + np.asarray(out["b"])), rtol=1e-4, atol=1e-5
        )
        now = np.concatenate([np.asarray(carry[0]), np.asarray(carry[1])])
        assert np.max(np.abs(now - previous)) > 1e-3
        previous = now


@pytest.mark.parametrize("policy_name,gates", [("gru", 3), ("lstm", 4)])
def test_recurrent_init_orthogonal_recurrent_weights(policy_name, gates):
    wh = np.asarray(_built(policy_name)[1]["cell"]["wh"])
    assert wh.shape == (HIDDEN, gates * HIDDEN)
    for g in range(gates):
        block = wh[:, g * HIDDEN:(g + 1) * HIDDEN]
        np.testing.assert_allclose(block.T @ block, np.eye(HIDDEN), atol=1e-5)


def test_recurrent_under_scan():
    policy, params, step = _built("lstm", "argmax")
    obs_seq = jax.random.normal(jax.random.key(7), (10, OBS))

    def body(carry, obs):
        action, carry = policy.apply(params, obs, carry, KEY)
        return carry, action

    _, actions = jax.jit(lambda: jax.lax.scan(body, policy.initial_carry(params), obs_seq))()
    carry = policy.initial_carry(params)
    for t in range(10):
        action, carry = step(params, obs_seq[t], carry, KEY)
        assert int(action) == int(actions[t])


# ---------------------------------------------------------------------------------------------------------
# vmap over a population, jit.
# ---------------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("policy_name", list(_factories()))
def test_vmap_population_equals_loop(policy_name):
    policy, _, step = _built(policy_name)
    pop = 4
    # Eager inits of the cached shapes, stacked: the population axis leads every leaf.
    population = _stack([policy.init(k, OBS, ACT) for k in jax.random.split(KEY, pop)])
    for leaf in jax.tree_util.tree_leaves(population):
        assert leaf.shape[0] == pop
    carries = jax.vmap(policy.initial_carry)(population)
    obs = jax.random.normal(jax.random.key(5), (pop, OBS))
    actions, new_carries = jax.jit(jax.vmap(policy.apply, in_axes=(0, 0, 0, None)))(population, obs, carries, KEY)
    assert actions.shape == (pop, ACT)
    for i in range(pop):
        member = jax.tree_util.tree_map(lambda x: x[i], population)
        action, carry = step(member, obs[i], policy.initial_carry(member), KEY)
        np.testing.assert_allclose(np.asarray(actions[i]), np.asarray(action), rtol=1e-5, atol=1e-6)
        for a, b in zip(jax.tree_util.tree_leaves(carry), jax.tree_util.tree_leaves(new_carries)):
            np.testing.assert_allclose(np.asarray(a), np.asarray(b[i]), rtol=1e-5, atol=1e-6)
    # Members differ: each candidate has its own parameters (linear: init_scale > 0).
    assert float(jnp.max(jnp.abs(actions[0] - actions[1]))) > 1e-4


def test_jit_vmap_init_and_vmap_over_observations():
    # init under jit and vmap at once (sizes static via the closure) equals eager inits one key at a time.
    # (The linear policy: the MLP's initializers take seconds to compile, and the mechanism is the same.)
    linear = _built("linear")[0]
    keys = jax.random.split(KEY, 3)
    population = jax.jit(jax.vmap(lambda k: linear.init(k, OBS, ACT)))(keys)
    for i, k in enumerate(keys):
        for a, b in zip(jax.tree_util.tree_leaves(population), jax.tree_util.tree_leaves(linear.init(k, OBS, ACT))):
            np.testing.assert_allclose(np.asarray(a[i]), np.asarray(b), rtol=1e-6)
    policy, eager, _ = _built("mlp", "softmax_sample")
    obs = jax.random.normal(jax.random.key(1), (64, OBS))
    keys = jax.random.split(jax.random.key(2), 64)
    actions, _ = jax.jit(jax.vmap(policy.apply, in_axes=(None, 0, None, 0)))(eager, obs, (), keys)
    assert actions.shape == (64,) and actions.dtype == jnp.int32
    step = _built("mlp", "softmax_sample")[2]
    for i in (0, 17, 63):
        assert int(step(eager, obs[i], (), keys[i])[0]) == int(actions[i])


# ---------------------------------------------------------------------------------------------------------
# flax adapter.
# ---------------------------------------------------------------------------------------------------------


def test_from_flax_dense_end_to_end():
    nn = pytest.importorskip("flax.linen")
    policy = P.from_flax(nn.Dense(ACT))
    assert policy.name == "flax"
    params = policy.init(KEY, OBS, ACT)
    kernel, bias = params["params"]["kernel"], params["params"]["bias"]
    assert kernel.shape == (OBS, ACT) and bias.shape == (ACT,)
    assert policy.initial_carry(params) == ()
    obs = jnp.linspace(-1.0, 1.0, OBS)
    action, carry = jax.jit(policy.apply)(params, obs, (), KEY)
    np.testing.assert_allclose(action, jnp.tanh(obs @ kernel + bias), rtol=1e-5)
    assert carry == ()
    # vmap over a population of variables dicts equals a loop.
    pop = 3
    population = _stack([policy.init(k, OBS, ACT) for k in jax.random.split(KEY, pop)])
    actions, _ = jax.jit(jax.vmap(policy.apply, in_axes=(0, None, None, None)))(population, obs, (), KEY)
    for i in range(pop):
        member = jax.tree_util.tree_map(lambda x: x[i], population)
        np.testing.assert_allclose(actions[i], policy.apply(member, obs, (), KEY)[0], rtol=1e-5)
    assert float(jnp.max(jnp.abs(actions[0] - actions[1]))) > 1e-4


def test_from_flax_discrete_and_recurrent():
    nn = pytest.importorskip("flax.linen")

    class Recurrent(nn.Module):
        @nn.compact
        def __call__(self, carry, obs):
            carry, h = nn.GRUCell(features=4)(carry, obs)
            return carry, nn.Dense(ACT)(h)

    policy = P.from_flax(Recurrent(), head=heads.argmax(), carry=jnp.zeros(4))
    params = policy.init(KEY, OBS, ACT)
    carry = policy.initial_carry(params)
    np.testing.assert_array_equal(np.asarray(carry), np.zeros(4))
    obs = jnp.ones(OBS)
    action, carry1 = jax.jit(policy.apply)(params, obs, carry, KEY)
    assert action.dtype == jnp.int32 and action.shape == () and 0 <= int(action) < ACT
    _, carry2 = policy.apply(params, obs, carry1, KEY)
    assert float(jnp.max(jnp.abs(carry1))) > 1e-4 and float(jnp.max(jnp.abs(carry2 - carry1))) > 1e-5


def test_from_flax_errors(monkeypatch):
    nn = pytest.importorskip("flax.linen")
    with pytest.raises(ValueError, match=r"from_flax: Dense must output shape \(3,\) for the continuous head "
                                         r"with action_size=3, got \(4,\)"):
        P.from_flax(nn.Dense(4)).init(KEY, OBS, ACT)
    with pytest.raises(ValueError, match=r"from_flax: Dense must output shape \(1,\) for the single_value"):
        P.from_flax(nn.Dense(ACT), head=heads.single_value(ACT)).init(KEY, OBS, ACT)
    with pytest.raises(TypeError, match="from_flax: module must be a flax.linen.Module, got function"):
        P.from_flax(lambda x: x)
    policy = P.from_flax(nn.Dense(ACT))
    params = policy.init(KEY, OBS, ACT)
    with pytest.raises(ValueError, match=r"from_flax: obs must have shape \(obs_size,\).*got shape \(2, 5\)"):
        policy.apply(params, jnp.ones((2, OBS)), (), KEY)
    with pytest.raises(ValueError, match="from_flax: obs_size must be a positive int, got 0"):
        policy.init(KEY, 0, ACT)

    class BadCarry(nn.Module):
        @nn.compact
        def __call__(self, carry, obs):
            return jnp.zeros(2), nn.Dense(ACT)(obs)

    with pytest.raises(ValueError, match=r"from_flax: BadCarry returns a carry shaped .*\(2,\).*initial carry is "
                                         r"shaped .*\(4,\)"):
        P.from_flax(BadCarry(), carry=jnp.zeros(4)).init(KEY, OBS, ACT)
    monkeypatch.setitem(sys.modules, "flax", None)
    monkeypatch.setitem(sys.modules, "flax.linen", None)
    with pytest.raises(ImportError, match=r"from_flax needs flax, an optional dependency .*pip install flax"):
        P.from_flax(object())


# ---------------------------------------------------------------------------------------------------------
# Validation messages.
# ---------------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("policy_name", list(_factories()))
def test_init_size_errors(policy_name):
    policy = _factories()[policy_name](heads.continuous())
    for bad in (0, -2, 2.5, True, "3"):
        with pytest.raises(ValueError, match=rf"{policy_name}: obs_size must be a positive int, got {bad!r}"):
            policy.init(KEY, bad, ACT)
        with pytest.raises(ValueError, match=r"action_size must be a positive int"):
            policy.init(KEY, OBS, bad)


@pytest.mark.parametrize("policy_name", list(_factories()))
def test_obs_shape_error_also_under_jit_and_vmap(policy_name):
    policy, params, _ = _built(policy_name)
    carry = policy.initial_carry(params)
    msg = rf"{policy_name}: obs must have shape \(5,\), one observation .*got shape"
    with pytest.raises(ValueError, match=msg + r" \(4,\)"):
        policy.apply(params, jnp.ones(4), carry, KEY)
    with pytest.raises(ValueError, match=msg + r" \(2, 5\)"):
        jax.jit(policy.apply)(params, jnp.ones((2, OBS)), carry, KEY)
    with pytest.raises(ValueError, match=msg + r" \(6,\)"):
        jax.vmap(policy.apply, in_axes=(None, 0, None, None))(params, jnp.ones((3, 6)), carry, KEY)


def test_carry_errors():
    gru, params, _ = _built("gru")
    with pytest.raises(ValueError, match=r"gru: carry must have shape \(7,\) .*initial_carry.*got shape \(3,\)"):
        gru.apply(params, jnp.ones(OBS), jnp.zeros(3), KEY)
    lstm, params, _ = _built("lstm")
    with pytest.raises(ValueError, match=r"lstm: carry must be the pair \(h, c\)"):
        lstm.apply(params, jnp.ones(OBS), jnp.zeros(HIDDEN), KEY)
    with pytest.raises(ValueError, match=r"lstm: carry c must have shape \(7,\)"):
        lstm.apply(params, jnp.ones(OBS), (jnp.zeros(HIDDEN), jnp.zeros(5)), KEY)


def test_factory_argument_errors():
    with pytest.raises(ValueError, match=r"mlp: hidden_sizes\[1\] must be a positive int, got 0"):
        P.mlp((8, 0))
    with pytest.raises(ValueError, match=r"mlp: hidden_sizes must be a sequence of positive ints such as \(64, 64\)"):
        P.mlp(64)
    with pytest.raises(ValueError, match=r"mlp: unknown activation 'tanhh': choose one of tanh, relu, elu, gelu, "
                                         r"sigmoid, identity; did you mean 'tanh'\?"):
        P.mlp(activation="tanhh")
    with pytest.raises(ValueError, match=r"mlp: output_init_scale must be a finite number >= 0, got -1"):
        P.mlp(output_init_scale=-1)
    with pytest.raises(ValueError, match=r"mlp: output_init_scale must be a finite number >= 0, got nan"):
        P.mlp(output_init_scale=float("nan"))
    with pytest.raises(ValueError, match=r"gru: hidden_size must be a positive int, got -1"):
        P.gru(-1)
    with pytest.raises(ValueError, match=r"lstm: hidden_size must be a positive int, got 1.5"):
        P.lstm(1.5)
    with pytest.raises(ValueError, match=r"lstm: forget_bias must be a finite number, got inf"):
        P.lstm(forget_bias=float("inf"))
    with pytest.raises(ValueError, match=r"linear: init_scale must be a finite number >= 0, got -0.1"):
        P.linear(init_scale=-0.1)
    with pytest.raises(ValueError, match=r"linear: bias must be a bool, got 1"):
        P.linear(bias=1)


def test_head_errors():
    with pytest.raises(ValueError, match=r"softmax_sample head: action_size must be >= 2 to sample from, got 1"):
        P.mlp(head=heads.softmax_sample()).init(KEY, OBS, 1)
    with pytest.raises(ValueError, match=r"softmax_sample head: temperature must be a finite number > 0, got 0"):
        heads.softmax_sample(0)
    with pytest.raises(ValueError, match=r"single_value head: num_actions must be >= 2, got 1"):
        heads.single_value(1)
    with pytest.raises(ValueError, match=r"single_value head: num_actions must be a positive int, got 0"):
        heads.single_value(0)
    with pytest.raises(ValueError, match=r"single_value head: action_size must equal the head's num_actions=3, "
                                         r"got 4; build the head with single_value\(4\)"):
        P.linear(head=heads.single_value(3)).init(KEY, OBS, 4)
    with pytest.raises(ValueError, match=r"mlp: unknown head 'argmx': choose one of continuous, argmax, "
                                         r"softmax_sample, identity, single_value; did you mean 'argmax'\?"):
        P.mlp(head="argmx")
    with pytest.raises(ValueError, match=r"gru: the single_value head needs the action count: "
                                         r"pass single_value\(num_actions\)"):
        P.gru(head="single_value")
    with pytest.raises(TypeError, match=r"linear: head must be a Head"):
        P.linear(head=3)
    shapes = _shapes(P.mlp((4,), head=heads.argmax()), OBS, 1)
    assert shapes["layers"][-1]["w"].shape == (4, 1)   # argmax allows a single action
    sampler, params, _ = _built("mlp", "softmax_sample")
    with pytest.raises(ValueError, match=r"mlp: head 'softmax_sample' samples its action and needs a PRNG key, "
                                         r"got key=None"):
        sampler.apply(params, jnp.ones(OBS), (), None)


def test_make_errors():
    with pytest.raises(ValueError, match=r"unknown policy 'mpl': choose one of linear, mlp, gru, lstm, constant, conv; "
                                         r"did you mean 'mlp'\?"):
        P.make("mpl")
    with pytest.raises(ValueError,
                       match=r"unknown policy 'transformer': choose one of linear, mlp, gru, lstm, constant, conv$"):
        P.make("transformer")


def test_constant_policy_returns_its_parameters():
    policy = P.constant(init_value=1.5)
    params = policy.init(jax.random.PRNGKey(0), 3, 4)
    np.testing.assert_array_equal(params["action"], np.full(4, 1.5, np.float32))
    action, carry = policy.apply({"action": jnp.arange(4.0)}, jnp.ones(3), policy.initial_carry(params),
                                 jax.random.PRNGKey(1))
    np.testing.assert_array_equal(action, np.arange(4.0))
    assert carry == ()
    with pytest.raises(ValueError, match="constant: action_size must be a positive int, got 0"):
        policy.init(jax.random.PRNGKey(0), 3, 0)
