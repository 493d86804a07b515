"""Tests for evojax_rl.policies.conv: parameter count of the source's network, outputs against flax's layers
with the same weights, batching over a minibatch, and argument errors."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from evojax_rl import policies


def count(params):
    return sum(leaf.size for leaf in jax.tree_util.tree_leaves(params))


def test_parameter_counts_of_the_source_network():
    # EvoJAX's MNIST ConvNet (Ha's 11k-weight network): 208 + 3,216 + 7,850 weights on 28x28 images
    params = policies.conv().init(jax.random.PRNGKey(0), 784, 10)
    assert count(params) == 11274
    assert [layer["w"].shape for layer in params["convs"]] == [(5, 5, 1, 8), (5, 5, 8, 16)]
    assert params["out"]["w"].shape == (7 * 7 * 16, 10)
    assert count(policies.conv(input_shape=(8, 8, 1)).init(jax.random.PRNGKey(0), 64, 10)) == 208 + 3216 + 650


def test_outputs_equal_flax_layers_with_the_same_weights():
    nn = pytest.importorskip("flax.linen")

    class Reference(nn.Module):
        @nn.compact
        def __call__(self, x):
            x = x.reshape(1, 12, 10, 2)
            for features in (4, 6):
                x = nn.max_pool(nn.relu(nn.Conv(features, (3, 3), padding="SAME")(x)), (2, 2), strides=(2, 2))
            return nn.Dense(7)(x.reshape(-1))

    policy = policies.conv(input_shape=(12, 10, 2), channels=(4, 6), kernel_size=3)
    params = policy.init(jax.random.PRNGKey(1), 240, 7)
    # non-zero biases, so that a misplaced bias shows
    params = jax.tree_util.tree_map(lambda x: x + 0.1 * jnp.arange(x.size).reshape(x.shape) / x.size, params)
    variables = {"params": {
        "Conv_0": {"kernel": params["convs"][0]["w"], "bias": params["convs"][0]["b"]},
        "Conv_1": {"kernel": params["convs"][1]["w"], "bias": params["convs"][1]["b"]},
        "Dense_0": {"kernel": params["out"]["w"], "bias": params["out"]["b"]},
    }}
    obs = jax.random.normal(jax.random.PRNGKey(2), (240,))
    expected = Reference().apply(variables, obs)
    action, carry = jax.jit(policy.apply)(params, obs, (), None)
    assert carry == () and action.shape == (7,)
    np.testing.assert_allclose(action, expected, rtol=1e-5, atol=1e-5)


def test_batched_conv_maps_each_image_of_a_minibatch():
    policy = policies.conv(input_shape=(8, 8, 1))
    wrapped = policies.batched(policy, batch_size=5)
    params = wrapped.init(jax.random.PRNGKey(0), 5 * 64, 5 * 10)
    images = jax.random.uniform(jax.random.PRNGKey(1), (5, 64))
    action, _ = jax.jit(wrapped.apply)(params, images.reshape(-1), (), None)
    rows = jnp.stack([policy.apply(params, image, (), None)[0] for image in images])
    np.testing.assert_allclose(action.reshape(5, 10), rows, rtol=1e-5, atol=1e-6)


def test_errors_name_the_argument():
    with pytest.raises(ValueError, match=r"input_shape must be \(height, width, channels\)"):
        policies.conv(input_shape=(28, 28))
    with pytest.raises(ValueError, match="pooling after conv block 3 leaves no pixels of a 8x8 image"):
        policies.conv(input_shape=(8, 8, 1), channels=(4, 4, 4, 4))
    with pytest.raises(ValueError, match="channels must be a non-empty sequence"):
        policies.conv(channels=())
    with pytest.raises(ValueError, match=r"obs_size 64 is not one image of input_shape \(28, 28, 1\) \(784 values\)"):
        policies.conv().init(jax.random.PRNGKey(0), 64, 10)
