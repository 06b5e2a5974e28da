"""Property tests of the pure core: random shapes and extreme values give finite results or a
clear error, never NaN in a loss, a metric or a gradient."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from drjax import geometry, losses, metrics, warp

FOCAL, BASELINE = 720.0, 0.54

# Few distinct shapes: every new shape costs an XLA compile.
shapes = st.sampled_from([(1, 1), (3, 5), (2, 3, 4)])


def float32s(low: float, high: float):
    """Floats in [low, high] that a float32 array holds exactly (no subnormals: XLA on CPU
    flushes them to zero, and hypothesis refuses elements that change when stored)."""
    return st.floats(float(np.float32(low)), float(np.float32(high)), width=32,
                     allow_subnormal=False)


# Disparities from exactly 0 to near zero to beyond any backbone's range, and negative ones.
extreme_disparity = st.one_of(
    st.just(0.0), float32s(-1e3, 0.0), float32s(1e-6, 1e-2), float32s(0.01, 2e3)
)
extreme_depth = st.one_of(st.just(0.0), float32s(1e-4, 1e-1), float32s(0.1, 100.0),
                          float32s(100.0, 1e6))


@settings(max_examples=20)
@given(hnp.arrays(np.float32, shapes, elements=extreme_disparity))
def test_triangulation_is_finite_with_finite_gradients(disparity):
    depth = geometry.disparity_to_depth(disparity, focal=FOCAL, baseline=BASELINE)
    assert depth.shape == disparity.shape
    assert np.all(np.isfinite(depth)) and np.all(depth >= 0)
    assert np.all((depth > 0) == (disparity > 0))
    grad = jax.grad(
        lambda d: jnp.sum(geometry.disparity_to_depth(d, focal=FOCAL, baseline=BASELINE) * 1e-9)
    )(jnp.asarray(disparity))
    assert np.all(np.isfinite(grad))
    back = geometry.depth_to_disparity(depth, focal=FOCAL, baseline=BASELINE)
    assert np.all(np.isfinite(back))


@settings(max_examples=20)
@given(
    data=st.data(),
    shape=st.sampled_from([(1, 1), (4, 6)]),
)
def test_losses_and_their_gradients_stay_finite_at_extremes(data, shape):
    arrays = lambda elements: data.draw(  # noqa: E731
        hnp.arrays(np.float32, shape, elements=elements))
    depth_backbone = arrays(extreme_depth)
    depth_gt = arrays(extreme_depth)
    residual = arrays(float32s(-10.0, 10.0))
    disparity_gt = geometry.depth_to_disparity(depth_gt, focal=FOCAL, baseline=BASELINE)
    valid = losses.evaluation_mask(depth_gt, disparity_gt, max_depth=100.0, max_disparity=192.0)
    assert not np.any(np.asarray(valid) & (np.asarray(depth_gt) > 100.0))
    for loss in (losses.relative_depth_loss, losses.additive_depth_loss):
        value, grads = jax.value_and_grad(loss, argnums=(0, 1))(
            residual, depth_backbone, depth_gt, valid)
        assert np.isfinite(float(value)) and float(value) >= 0
        assert all(np.all(np.isfinite(g)) for g in grads)


@settings(max_examples=20)
@given(
    width=st.sampled_from([1, 2, 7]),
    # XLA on CPU flushes subnormal floats to zero, so a disparity of 1e-45 px samples x itself;
    # the map is float32, so float32's subnormals (1.9e-39 is one) are left out, not float64's.
    disparity=st.one_of(st.floats(-50.0, 50.0, width=32, allow_subnormal=False), st.just(0.0),
                        st.floats(1e3, 1e6, width=32)),
)
def test_warp_is_finite_and_valid_marks_in_range_samples(width, disparity):
    right = jnp.linspace(0.0, 1.0, 3 * width * 2).reshape(3, width, 2)
    disparity_map = jnp.full((3, width), disparity, jnp.float32)
    warped, valid = warp.warp_right_to_left(right, disparity_map)
    assert warped.shape == right.shape and valid.shape == (3, width)
    assert np.all(np.isfinite(warped))
    source = np.arange(width, dtype=np.float32) - np.float32(disparity)  # in float32, as the warp
    np.testing.assert_array_equal(valid[0], ((source >= 0) & (source <= width - 1)).astype(float))
    grad = jax.grad(lambda d: warp.warp_right_to_left(right, d)[0].sum())(disparity_map)
    assert np.all(np.isfinite(grad))


@settings(max_examples=20)
@given(
    pred=hnp.arrays(np.float32, (2, 3, 4), elements=st.floats(-1e6, 1e6, width=32)),
    gt=hnp.arrays(np.float32, (2, 3, 4), elements=st.one_of(
        st.floats(0.0, 1e4, width=32), st.just(np.float32(np.nan)), st.just(np.float32(np.inf)))),
)
def test_metrics_are_finite_fractions_or_nonnegative(pred, gt):
    valid = np.isfinite(gt) & (gt > 0)
    for metric in (metrics.depth_error, metrics.end_point_error):
        value = metric(pred, gt, valid)
        assert value.shape == (2,) and np.all(np.isfinite(value)) and np.all(value >= 0)
    for value in (metrics.bad_pixel_rate(pred, gt, valid, threshold=3.0),
                  metrics.kitti_d1(pred, gt, valid)):
        assert np.all((value >= 0) & (value <= 1))


@pytest.mark.parametrize("bad", [np.zeros((3,)), np.zeros(())])
def test_wrong_ranks_are_refused_with_the_argument_name(bad):
    with pytest.raises(ValueError, match="pred must have at least 2 dimensions"):
        metrics.depth_error(bad, bad, bad)
    with pytest.raises(ValueError, match="disparity must have at least 2"):
        warp.warp_right_to_left(np.zeros((3, 4, 1)), bad)
