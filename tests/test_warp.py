import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.test_util import check_grads

from drjax.warp import warp_right_to_left


def _image(h=5, w=9, c=3, seed=0):
    return jax.random.uniform(jax.random.PRNGKey(seed), (h, w, c))


def test_integer_shift_reproduces_shifted_image_exactly():
    right = _image()
    warped, valid = warp_right_to_left(right, jnp.full((5, 9), 2.0))
    np.testing.assert_array_equal(warped[:, 2:], right[:, :-2])
    np.testing.assert_array_equal(valid[:, :2], 0.0)
    np.testing.assert_array_equal(valid[:, 2:], 1.0)
    np.testing.assert_array_equal(warped[:, :2], 0.0)


def test_fractional_shift_is_the_hand_computed_bilinear_blend():
    right = jnp.arange(6.0).reshape(1, 6, 1) ** 2  # 0 1 4 9 16 25
    warped, valid = warp_right_to_left(right, jnp.full((1, 6), 1.25))
    # x = 3 samples at 1.75: 0.25 * 1 + 0.75 * 4 = 3.25
    assert float(warped[0, 3, 0]) == pytest.approx(3.25)
    assert float(warped[0, 5, 0]) == pytest.approx(0.25 * 9 + 0.75 * 16)
    assert float(valid[0, 0]) == 0.0 and float(valid[0, 2]) == 1.0


def test_gradients_wrt_image_and_disparity_pass_numerical_check():
    right = _image(4, 8, 2, seed=1)
    disparity = 1.3 + 0.4 * jax.random.uniform(jax.random.PRNGKey(2), (4, 8))
    check_grads(lambda r: warp_right_to_left(r, disparity)[0], (right,), order=1, eps=1e-3)
    inner = disparity.at[:, :2].set(0.7)  # away from the integer kinks and the border
    check_grads(
        lambda d: warp_right_to_left(right, d)[0][:, 3:], (inner,), order=1, eps=1e-3,
        atol=2e-2, rtol=2e-2,
    )
    grad = jax.grad(lambda d: warp_right_to_left(right, d)[0].sum())(inner)
    assert float(jnp.abs(grad).sum()) > 0


def test_leading_batch_dims_jit_and_vmap_match_eager():
    right = jax.random.uniform(jax.random.PRNGKey(3), (2, 3, 4, 7, 3))
    disparity = 3.0 * jax.random.uniform(jax.random.PRNGKey(4), (2, 3, 4, 7))
    batched, _ = warp_right_to_left(right, disparity)
    single, _ = warp_right_to_left(right[1, 2], disparity[1, 2])
    np.testing.assert_allclose(batched[1, 2], single, rtol=1e-6)
    jitted, _ = jax.jit(warp_right_to_left)(right, disparity)
    np.testing.assert_allclose(jitted, batched, rtol=1e-6)
    vmapped, _ = jax.vmap(warp_right_to_left)(right, disparity)
    np.testing.assert_allclose(vmapped, batched, rtol=1e-6)


def test_bad_shapes_name_the_argument():
    with pytest.raises(ValueError, match="disparity shape"):
        warp_right_to_left(jnp.zeros((4, 5, 3)), jnp.zeros((4, 6)))
    with pytest.raises(ValueError, match="right must have at least 3"):
        warp_right_to_left(jnp.zeros((4, 5)), jnp.zeros((4, 5)))
