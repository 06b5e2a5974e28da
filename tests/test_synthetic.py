"""The synthetic world: exact geometry, photo-consistency and determinism."""

import numpy as np
import pytest

from drjax.data import synthetic
from drjax.warp import warp_right_to_left

SMALL = synthetic.SyntheticConfig(height=64, width=128)
CLEAN = synthetic.SyntheticConfig(height=64, width=128, noise_std=0.0, photometric=0.0, doffs=2.0)


def test_shapes_dtypes_and_calibration():
    ex = synthetic.synthetic_example(3, config=SMALL)
    assert ex.left.shape == ex.right.shape == (64, 128, 3)
    assert ex.left.dtype == ex.right.dtype == np.uint8
    assert ex.disparity_gt.shape == ex.depth_gt.shape == ex.valid.shape == (64, 128)
    assert ex.disparity_gt.dtype == ex.depth_gt.dtype == np.float32
    assert (ex.calibration.focal, ex.calibration.baseline) == (720.0, 0.54)
    assert ex.valid.all()  # the background plane covers every pixel
    # Objects at 4-80 m, background up to 150 m (a tilt can push it a little beyond).
    assert 2.0 < ex.depth_gt.min() and ex.depth_gt.max() < 200.0
    assert ex.disparity_gt.max() <= ex.max_disparity


@pytest.mark.parametrize("seed", [0, 7])
def test_depth_times_disparity_plus_doffs_is_focal_baseline(seed):
    ex = synthetic.synthetic_example(seed, config=CLEAN)
    valid = ex.valid.astype(bool)
    product = ex.depth_gt[valid].astype(np.float64) * (ex.disparity_gt[valid] + CLEAN.doffs)
    np.testing.assert_allclose(product, 720.0 * 0.54, rtol=1e-5)


def _non_occluded(scene, disparity):
    """Left pixels whose right-view match sees the same surface (both bilinear neighbours)."""
    height, width = disparity.shape
    source = np.arange(width)[None, :] - disparity
    x0 = np.floor(source).astype(int)
    inside = (x0 >= 0) & (x0 + 1 <= width - 1)
    x0 = np.clip(x0, 0, width - 2)
    rows = np.arange(height)[:, None]
    z = scene.depth_left
    same0 = np.abs(scene.depth_right[rows, x0] - z) < 0.01 * z
    same1 = np.abs(scene.depth_right[rows, x0 + 1] - z) < 0.01 * z
    return inside & same0 & same1


@pytest.mark.parametrize("seed", [1, 2])
def test_warping_right_with_ground_truth_reproduces_left(seed):
    """Tolerance: on non-occluded, noise-free pixels the mean absolute error is below 1.5 grey
    levels and 95 % of pixels are within 4 (the residual is bilinear resampling of texture)."""
    scene = synthetic.render_scene(seed, config=CLEAN)
    disparity = synthetic.synthetic_example(seed, config=CLEAN).disparity_gt
    mask = _non_occluded(scene, disparity)
    assert mask.mean() > 0.3
    left = scene.left.astype(np.float32)

    def errors(d):
        warped, _ = warp_right_to_left(scene.right.astype(np.float32), d)
        return np.abs(np.asarray(warped) - left).max(axis=-1)[mask]

    good = errors(disparity)
    assert good.mean() < 1.5, good.mean()
    assert np.percentile(good, 95) < 4.0
    # The check can fail: a disparity off by 1.5 px is far worse.
    assert errors(disparity + 1.5).mean() > 2 * good.mean()


def test_same_seed_same_bytes_and_different_seed_differs():
    a = synthetic.synthetic_example(11, config=SMALL)
    b = synthetic.synthetic_example(11, config=SMALL)
    c = synthetic.synthetic_example(12, config=SMALL)
    for key in ("left", "right", "disparity_gt", "depth_gt", "valid"):
        assert getattr(a, key).tobytes() == getattr(b, key).tobytes(), key
    assert a.left.tobytes() != c.left.tobytes()
    # A tuple seed (data-set seed, index) is deterministic too.
    np.testing.assert_array_equal(
        synthetic.synthetic_example((5, 1), config=SMALL).left,
        synthetic.synthetic_example((5, 1), config=SMALL).left,
    )


def test_photometric_difference_and_noise_are_applied():
    noisy = synthetic.SyntheticConfig(height=64, width=128, noise_std=4.0, photometric=0.05)
    clean = synthetic.SyntheticConfig(height=64, width=128, noise_std=0.0, photometric=0.0)
    a = synthetic.render_scene(4, config=noisy)
    b = synthetic.render_scene(4, config=clean)
    np.testing.assert_array_equal(a.depth_left, b.depth_left)  # same geometry
    diff = a.left.astype(float) - b.left.astype(float)
    assert 2.0 < diff.std() < 8.0  # about 4 grey levels of noise (exposure differs: std only)


def test_texture_kinds_are_periodic_and_in_range():
    rng = np.random.default_rng(0)
    for kind in ("noise", "blobs", "stripes", "checker", "flat"):
        tex = synthetic.make_texture(rng, kind)
        assert tex.shape == (synthetic.TEXTURE_SIZE, synthetic.TEXTURE_SIZE, 3)
        assert 0.0 <= tex.min() and tex.max() <= 1.0
    flat = synthetic.make_texture(rng, "flat")
    assert flat.std(axis=(0, 1)).max() < 0.02  # low texture on purpose
    with pytest.raises(ValueError, match="unknown texture kind"):
        synthetic.make_texture(rng, "plaid")


def test_bad_config_is_refused():
    with pytest.raises(ValueError, match="focal"):
        synthetic.SyntheticConfig(focal=-1.0)
    with pytest.raises(ValueError, match="object_depth"):
        synthetic.SyntheticConfig(object_depth=(0.1, 5.0))


def test_sky_is_invalid_and_identical_in_both_views():
    config = synthetic.SyntheticConfig(height=64, width=128, sky=True, noise_std=0, photometric=0)
    ex = synthetic.synthetic_example(5, config=config)
    sky = ex.valid == 0
    assert 0.05 < sky.mean() < 0.45 and sky[0].mean() > sky[-1].mean()
    assert (ex.depth_gt[sky] == 0).all() and (ex.disparity_gt[sky] == 0).all()
    assert np.isfinite(ex.depth_gt).all() and ex.depth_gt[~sky].min() > 0
    scene = synthetic.render_scene(5, config=config)
    both = ~np.isfinite(scene.depth_left) & ~np.isfinite(scene.depth_right)
    np.testing.assert_array_equal(scene.left[both], scene.right[both])  # disparity 0 at infinity
    # The default world has no sky: every pixel has ground truth.
    assert synthetic.synthetic_example(5, config=SMALL).valid.all()
