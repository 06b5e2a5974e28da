"""The fast U-Net layers compute exactly what the standard Flax layers compute."""

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from drjax.models.layers import Upsample2x, max_pool_2x2

RNG = np.random.default_rng(0)


def _random(*shape):
    return RNG.standard_normal(shape).astype(np.float32)


def test_upsample2x_equals_conv_transpose_values_and_gradients():
    cin, cout = 6, 5
    x = _random(2, 5, 7, cin)
    params = {"params": {"kernel": _random(2, 2, cin, cout), "bias": _random(cout)}}
    reference = nn.ConvTranspose(cout, kernel_size=(2, 2), strides=(2, 2))
    ours = Upsample2x(cout)
    shapes = jax.eval_shape(ours.init, jax.random.key(0), x)
    assert jax.tree.map(lambda s: s.shape, shapes) == jax.tree.map(np.shape, params)
    cotangent = _random(2, 10, 14, cout)

    @jax.jit
    def outputs_and_grads(p, inputs):
        def loss(module, p, inputs):
            return jnp.sum(module.apply(p, inputs) * cotangent)

        return [(m.apply(p, inputs), jax.grad(loss, argnums=(1, 2))(m, p, inputs))
                for m in (ours, reference)]

    (y_ours, g_ours), (y_ref, g_ref) = outputs_and_grads(params, x)
    np.testing.assert_allclose(y_ours, y_ref, atol=1e-5)
    for got, want in zip(jax.tree.leaves(g_ours), jax.tree.leaves(g_ref), strict=True):
        np.testing.assert_allclose(got, want, atol=1e-5, rtol=1e-5)


def test_max_pool_equals_flax_with_ties():
    # After a ReLU many windows tie at 0: the gradient must go to the first maximum only.
    x = np.maximum(_random(2, 6, 8, 3), 0.0)
    x[0, 0, 0, 0] = x[0, 0, 1, 0] = 1.0  # a tie between non-zero values in one window
    cotangent = _random(2, 3, 4, 3)

    @jax.jit
    def values_and_grads(v):
        ours = lambda u: jnp.sum(max_pool_2x2(u) * cotangent)  # noqa: E731
        ref = lambda u: jnp.sum(nn.max_pool(u, (2, 2), strides=(2, 2)) * cotangent)  # noqa: E731
        return (max_pool_2x2(v), nn.max_pool(v, (2, 2), strides=(2, 2)),
                jax.grad(ours)(v), jax.grad(ref)(v))

    pooled, pooled_ref, grad_ours, grad_ref = values_and_grads(x)
    np.testing.assert_array_equal(pooled, pooled_ref)
    np.testing.assert_array_equal(grad_ours, grad_ref)
    assert float(grad_ours[0, 0, 1, 0]) == 0.0  # the second of the tied pair gets nothing
    assert int(np.sum(np.asarray(grad_ours) != 0)) == np.count_nonzero(cotangent)


def test_max_pool_rejects_odd_sizes():
    with pytest.raises(ValueError, match="even height and width"):
        max_pool_2x2(jnp.zeros((1, 5, 4, 2)))
