import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from drjax import geometry


@given(
    disparity=st.floats(0.5, 400.0),
    focal=st.floats(100.0, 3000.0),
    baseline=st.floats(0.05, 1.0),
    doffs=st.floats(-50.0, 150.0),
)
def test_round_trip_disparity_depth_disparity(disparity, focal, baseline, doffs):
    if disparity + doffs <= 0.1:
        return
    depth = geometry.disparity_to_depth(disparity, focal=focal, baseline=baseline, doffs=doffs)
    back = geometry.depth_to_disparity(depth, focal=focal, baseline=baseline, doffs=doffs)
    np.testing.assert_allclose(float(back), disparity, rtol=1e-4, atol=1e-3)
    np.testing.assert_allclose(float(depth) * (disparity + doffs), focal * baseline, rtol=1e-5)


def test_invalid_disparity_gives_zero_depth_and_finite_gradient():
    disparity = jnp.array([-3.0, 0.0, 2.0])
    depth = geometry.disparity_to_depth(disparity, focal=720.0, baseline=0.54)
    np.testing.assert_allclose(depth, [0.0, 0.0, 720 * 0.54 / 2])
    grad = jax.grad(lambda d: geometry.disparity_to_depth(d, focal=720.0, baseline=0.54).sum())(
        disparity
    )
    assert np.all(np.isfinite(grad))
    np.testing.assert_allclose(grad[:2], 0.0)
    np.testing.assert_allclose(grad[2], -720 * 0.54 / 4, rtol=1e-6)


def test_zero_depth_gives_zero_disparity():
    out = geometry.depth_to_disparity(jnp.array([0.0, 10.0]), focal=720.0, baseline=0.54, doffs=5)
    np.testing.assert_allclose(out, [0.0, 720 * 0.54 / 10 - 5], rtol=1e-6)


@pytest.mark.parametrize("eps", [0.01, 0.05, -0.05])
def test_eq2_matches_exact_difference_for_small_error(eps):
    focal, baseline = 720.0, 0.54
    depth_gt = jnp.array([5.0, 20.0, 60.0])
    d_gt = geometry.depth_to_disparity(depth_gt, focal=focal, baseline=baseline)
    exact = depth_gt - geometry.disparity_to_depth(d_gt + eps, focal=focal, baseline=baseline)
    approx = geometry.depth_error_from_disparity_error(
        eps, depth_gt, focal=focal, baseline=baseline
    )
    np.testing.assert_allclose(approx, exact, rtol=0.05)
    # The quadratic law itself: tripling the range multiplies the error by nine.
    np.testing.assert_allclose(approx[2] / approx[1], 9.0, rtol=1e-5)


def test_jit_and_vmap_agree_with_eager():
    disparity = jnp.linspace(-1.0, 50.0, 24).reshape(2, 3, 4)
    focal = jnp.array([700.0, 1050.0])
    fn = lambda d, f: geometry.disparity_to_depth(d, focal=f, baseline=0.3)  # noqa: E731
    eager = jnp.stack([fn(disparity[i], focal[i]) for i in range(2)])
    np.testing.assert_allclose(jax.jit(jax.vmap(fn))(disparity, focal), eager, rtol=1e-6)


@pytest.mark.parametrize(
    "kwargs, name",
    [
        (dict(focal=0.0, baseline=0.5), "focal"),
        (dict(focal=-1.0, baseline=0.5), "focal"),
        (dict(focal=700.0, baseline=0.0), "baseline"),
        (dict(focal=700.0, baseline=float("nan")), "baseline"),
        (dict(focal=700.0, baseline=0.5, doffs=float("inf")), "doffs"),
    ],
)
def test_bad_calibration_names_the_argument(kwargs, name):
    with pytest.raises(ValueError, match=name):
        geometry.disparity_to_depth(jnp.ones(3), **kwargs)
    with pytest.raises(ValueError, match=name):
        geometry.depth_to_disparity(jnp.ones(3), **kwargs)


def test_calibration_dataclass_validates_and_scales():
    calib = geometry.Calibration(focal=720.0, baseline=0.54, doffs=2.0)
    assert calib.focal_baseline == pytest.approx(388.8)
    half = calib.scaled(0.5)
    assert (half.focal, half.baseline, half.doffs) == (360.0, 0.54, 1.0)
    with pytest.raises(ValueError, match="baseline"):
        geometry.Calibration(focal=720.0, baseline=-0.1)
