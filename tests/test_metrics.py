import jax
import jax.numpy as jnp
import numpy as np
import pytest

from drjax import metrics


def test_kitti_d1_on_a_hand_built_case():
    gt = jnp.array([[100.0, 100.0, 10.0, 10.0, 50.0]])
    pred = jnp.array([[104.0, 106.0, 13.5, 12.0, 0.0]])
    valid = jnp.array([[1, 1, 1, 1, 0]])
    # errors 4 (> 3 px but < 5 % of 100), 6 (both), 3.5 (both), 2 (neither); last pixel masked.
    assert float(metrics.kitti_d1(pred, gt, valid)) == pytest.approx(2 / 4)
    assert float(metrics.bad_pixel_rate(pred, gt, valid, threshold=3.0)) == pytest.approx(3 / 4)
    assert float(metrics.bad_pixel_rate(pred, gt, valid, threshold=1.0)) == pytest.approx(1.0)
    assert float(metrics.end_point_error(pred, gt, valid)) == pytest.approx((4 + 6 + 3.5 + 2) / 4)


def test_metrics_are_per_image_and_match_under_jit_and_vmap():
    pred = jnp.stack([jnp.full((3, 4), 11.0), jnp.full((3, 4), 14.0)])
    gt = jnp.full((2, 3, 4), 10.0)
    valid = jnp.ones((2, 3, 4)).at[1, :2].set(0)
    np.testing.assert_allclose(metrics.depth_error(pred, gt, valid), [1.0, 4.0])
    np.testing.assert_allclose(jax.jit(metrics.depth_error)(pred, gt, valid), [1.0, 4.0])
    np.testing.assert_allclose(jax.vmap(metrics.depth_error)(pred, gt, valid), [1.0, 4.0])
    empty = metrics.depth_error(pred, gt, jnp.zeros_like(valid))
    np.testing.assert_array_equal(empty, [0.0, 0.0])


def test_nan_ground_truth_is_ignored():
    gt = jnp.array([[1.0, jnp.nan]])
    assert float(metrics.end_point_error(jnp.array([[2.0, 5.0]]), gt, jnp.ones((1, 2)))) == 1.0


def test_binned_depth_error_and_quadratic_fit_recover_the_law():
    gt = np.linspace(1.0, 60.0, 6000)
    pred = gt + 0.002 * gt**2 * np.where(np.arange(gt.size) % 2, 1.0, -1.0)
    centres, medians, counts = metrics.binned_depth_error(pred, gt, np.ones_like(gt), bin_width=1.0)
    assert centres.shape == medians.shape == counts.shape == (60,)
    assert counts.sum() == 6000
    a, b, c = metrics.fit_quadratic(centres, medians, counts)
    assert a == pytest.approx(0.002, rel=0.05)
    assert abs(b) < 0.01 and abs(c) < 0.05
    with pytest.raises(ValueError, match="3 non-empty bins"):
        metrics.fit_quadratic([1.0, 2.0], [0.1, 0.2])


def test_mismatched_shapes_name_the_arguments():
    with pytest.raises(ValueError, match="shape mismatch: pred"):
        metrics.depth_error(jnp.ones((2, 3)), jnp.ones((2, 4)), jnp.ones((2, 3)))
    with pytest.raises(ValueError, match="threshold"):
        metrics.bad_pixel_rate(jnp.ones((2, 3)), jnp.ones((2, 3)), jnp.ones((2, 3)), threshold=0)
