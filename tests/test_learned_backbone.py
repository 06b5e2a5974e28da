"""The learned stereo backbone: DrStereo's shapes and parts, its objectives, the "backbone" task,
a short training run, and loading its weights (workdir, weights folder, and the errors)."""

import json
import logging
import pathlib
import shutil

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from _tiny_backbone import random_params
from flax import serialization

from drjax import checkpoints, cli, lineage, loading, pixel_regions
from drjax.backbones import learned, make_backbone
from drjax.backbones.fill import MIN_DISPARITY
from drjax.backbones.objectives import (
    coarse_target,
    occluded,
    out_of_view,
    photometric_augment,
    reduce_loss,
    smooth_l1,
    stereo_loss,
    two_hot_cross_entropy,
)
from drjax.backbones.stereo_net import (
    DOWNSAMPLE,
    MIN_SIZE,
    UNSET_MEANS,
    DrStereo,
    convex_upsample,
    correlation_volume,
    in_view_bins,
    soft_argmin,
)
from drjax.configuration import load_config
from drjax.data.prepare import prepare_dataset
from drjax.errors import CheckpointError, ConfigError, DrjaxError, InputError
from drjax.metrics_writer import read_jsonl
from drjax.tasks import backbone as backbone_task
from drjax.train import train_and_evaluate

CONFIGS = pathlib.Path(__file__).resolve().parents[1] / "configs"
BACKBONE_CONFIG = CONFIGS / "backbone_synthetic.py"
TINY = dict(max_disparity=32, feature_widths=(8, 8), hourglass_widths=(8, 8, 8, 8),
            refine_width=4)


def tiny_model(**changes):
    """A tiny stage-1 DrStereo (the later additions off, as a config that omits them means)."""
    return DrStereo(**{**UNSET_MEANS, **TINY, **changes})


@pytest.fixture(scope="module")
def tiny_params():
    model = tiny_model()
    return model, random_params(model)


def shifted_pair(height, width, shift, seed=0):
    """uint8 (H, W, 3) views of a random texture: left pixel x is right pixel x - shift."""
    rng = np.random.default_rng(seed)
    texture = rng.integers(0, 256, (height, width + shift, 3), dtype=np.uint8)
    return texture[:, shift:].copy(), texture[:, :width].copy()


# --- the network and its parts ---------------------------------------------------------------


@pytest.mark.parametrize("height, width", [(64, 96), (45, 70)])
def test_drstereo_output_shapes_for_any_size(tiny_params, height, width):
    model, params = tiny_params
    rng = np.random.default_rng(1)
    left = rng.uniform(0, 1, (2, height, width, 3)).astype(np.float32)
    right = np.roll(left, -3, axis=2)
    out = model.apply({"params": params}, left, right)  # eager: the second size reuses kernels
    coarse = (-(-height // DOWNSAMPLE), -(-width // DOWNSAMPLE))
    assert out["disparity"].shape == (2, height, width)
    assert out["cost_logits"].shape == (2, *coarse, TINY["max_disparity"] // DOWNSAMPLE)
    assert out["disparity_coarse"].shape == (2, *coarse)
    for value in out.values():
        assert np.all(np.isfinite(np.asarray(value)))
    assert np.all(np.asarray(out["disparity"]) >= 0)
    # The coarse disparity is the soft-argmin of the logits, in input pixels.
    np.testing.assert_allclose(out["disparity_coarse"],
                               DOWNSAMPLE * soft_argmin(out["cost_logits"]), rtol=1e-5, atol=1e-5)
    assert np.all(np.asarray(out["disparity_coarse"]) <= TINY["max_disparity"] - DOWNSAMPLE)


def test_drstereo_refuses_small_inputs_and_bad_max_disparity(tiny_params):
    model, params = tiny_params
    small = jnp.zeros((1, 20, 64, 3))
    with pytest.raises(ValueError, match=f"at least {MIN_SIZE}x{MIN_SIZE} pixels, got 20x64"):
        model.apply({"params": params}, small, small)
    zeros = jnp.zeros((1, 32, 32, 3))
    with pytest.raises(ValueError, match="positive multiple of 4, got 30"):
        tiny_model(max_disparity=30).init(jax.random.key(0), zeros, zeros)


def test_drstereo_without_refinement_has_fewer_parameters(tiny_params):
    _, params = tiny_params
    zeros = jnp.zeros((1, 32, 32, 3))
    plain = jax.eval_shape(
        lambda: tiny_model(refine=False).init(jax.random.key(0), zeros, zeros)["params"])
    count = lambda tree: sum(np.size(v) for v in jax.tree.leaves(tree))  # noqa: E731
    assert 0 < count(plain) < count(params)


def test_in_view_channels_mark_the_bins_whose_match_is_inside_the_image(tiny_params):
    marks = np.asarray(in_view_bins(jnp.zeros((2, 1, 5, 3))))
    assert marks.shape == (2, 1, 5, 3)
    np.testing.assert_array_equal(marks[1, 0], [[1, 0, 0], [1, 1, 0], [1, 1, 1], [1, 1, 1],
                                                 [1, 1, 1]])
    _, params = tiny_params
    zeros = jnp.zeros((1, 32, 64, 3))
    model = tiny_model(in_view_channels=True)
    grown = jax.eval_shape(lambda: model.init(jax.random.key(0), zeros, zeros))
    count = lambda tree: sum(int(np.prod(v.shape)) for v in jax.tree.leaves(tree))  # noqa: E731
    # One more input channel per disparity bin into the aggregation's first block, nothing else.
    bins = model.max_disparity // DOWNSAMPLE
    assert count(grown["params"]) - count(params) == bins * model.hourglass_widths[0] * (9 + 1)
    output = jax.eval_shape(model.apply, grown, zeros, zeros)
    assert output["disparity"].shape == (1, 32, 64)


@pytest.mark.parametrize("shift", [0, 3, 5])
def test_correlation_volume_peaks_at_the_true_shift(shift):
    rng = np.random.default_rng(shift)
    left = rng.normal(size=(2, 6, 24, 16)).astype(np.float32)
    right = np.roll(left, -shift, axis=2)  # right[x - shift] == left[x]
    volume = np.asarray(correlation_volume(jnp.asarray(left), jnp.asarray(right), 8))
    assert volume.shape == (2, 6, 24, 8)
    interior = volume[:, :, shift:]
    np.testing.assert_array_equal(np.argmax(interior, axis=-1), shift)
    np.testing.assert_allclose(interior[..., shift], 1.0, atol=1e-4)  # cosine of equal vectors
    assert np.all(np.abs(volume) <= 1.0 + 1e-5)
    for d in range(8):
        np.testing.assert_array_equal(volume[:, :, :d, d], 0.0)
    assert np.all(volume[:, :, 8:, 7] != 0.0)


def test_correlation_volume_wider_than_the_image_is_zero_beyond_it():
    features = jnp.ones((1, 2, 3, 4))
    volume = np.asarray(correlation_volume(features, features, 5))
    assert volume.shape == (1, 2, 3, 5)
    np.testing.assert_array_equal(volume[..., 3:], 0.0)
    np.testing.assert_allclose(volume[0, 0, 2, :3], 1.0, atol=1e-4)


def test_convex_upsample_of_a_constant_is_the_scaled_constant():
    rng = np.random.default_rng(0)
    coarse = jnp.full((2, 5, 7), 2.5)
    mask = jnp.asarray(rng.normal(size=(2, 5, 7, 9 * 4 * 4)), jnp.float32)
    fine = np.asarray(convex_upsample(coarse, mask, 4))
    assert fine.shape == (2, 20, 28)
    np.testing.assert_allclose(fine, 10.0, rtol=1e-5)
    # A ramp stays within its neighbours' range (a convex mix, scaled).
    ramp = jnp.broadcast_to(jnp.arange(7.0), (2, 5, 7))
    fine = np.asarray(convex_upsample(ramp, mask, 4))
    assert fine.min() >= 0.0 and fine.max() <= 4 * 6.0 + 1e-4


def test_soft_argmin_of_a_sharp_peak_is_its_index():
    logits = jnp.asarray([[0.0, 0.0, 100.0, 0.0], [0.0, 0.0, 0.0, 0.0]])
    np.testing.assert_allclose(soft_argmin(logits), [2.0, 1.5], atol=1e-4)


def test_soft_argmin_window_keeps_the_likelier_mode():
    # Two modes, at bins 1 and 6, the second likelier: the plain expectation lands between
    # them (on neither surface); the windowed one stays at the likelier mode.
    logits = jnp.log(jnp.asarray([[0.01, 0.4, 0.01, 0.01, 0.01, 0.06, 0.44, 0.06]]))
    plain = float(soft_argmin(logits)[0])
    assert 3.0 < plain < 4.5
    np.testing.assert_allclose(soft_argmin(logits, window=1), [6.0], atol=1e-5)
    np.testing.assert_allclose(soft_argmin(logits, window=100), [plain], atol=1e-5)
    # A window spanning only part of a symmetric peak keeps its centre.
    peak = jnp.asarray([[0.0, 1.0, 3.0, 1.0, 0.0]])
    np.testing.assert_allclose(soft_argmin(peak, window=1), [2.0], atol=1e-5)
    # With a threshold the windowed estimate replaces the full one only where they differ
    # by more than it: the bimodal pixel switches, a unimodal one with a far tail does not.
    tail = jnp.log(jnp.asarray([[0.02, 0.3, 0.6, 0.03, 0.01, 0.01, 0.01, 0.02]]))
    both = jnp.concatenate([logits, tail])
    full, windowed = soft_argmin(both), soft_argmin(both, window=1)
    assert 0.05 < float(full[1] - windowed[1]) < 1.0
    np.testing.assert_allclose(soft_argmin(both, window=1, threshold=1.0),
                               [windowed[0], full[1]], atol=1e-5)
    np.testing.assert_allclose(soft_argmin(both, window=1, threshold=0.0), windowed, atol=1e-5)
    with pytest.raises(ValueError, match="must be >= 0 bins, got -1 and 0"):
        soft_argmin(logits, window=-1)
    with pytest.raises(ValueError, match="must be >= 0 bins, got 1 and -0.5"):
        soft_argmin(logits, window=1, threshold=-0.5)


# --- the objectives ----------------------------------------------------------------------------


def test_smooth_l1_is_quadratic_then_linear():
    np.testing.assert_allclose(smooth_l1(jnp.asarray([0.0, 0.5, -0.5, 2.0, -3.0])),
                               [0.0, 0.125, 0.125, 1.5, 2.5])


def test_two_hot_cross_entropy_prefers_the_two_neighbouring_bins():
    bins, shape = 8, (2, 3, 4)
    target = jnp.full(shape, 2.3)
    valid = jnp.ones(shape)
    two_hot = np.full(bins, 1e-6)
    two_hot[2], two_hot[3] = 0.7, 0.3
    good = jnp.broadcast_to(jnp.log(jnp.asarray(two_hot / two_hot.sum())), shape + (bins,))
    uniform = jnp.zeros(shape + (bins,))
    wrong = jnp.broadcast_to(jnp.log(jnp.asarray(np.roll(two_hot, 4))), shape + (bins,))
    loss_good = float(two_hot_cross_entropy(good, target, valid))
    loss_uniform = float(two_hot_cross_entropy(uniform, target, valid))
    assert loss_uniform == pytest.approx(np.log(bins), rel=1e-5)
    assert loss_good == pytest.approx(-(0.7 * np.log(0.7) + 0.3 * np.log(0.3)), abs=1e-3)
    assert loss_good < loss_uniform < float(two_hot_cross_entropy(wrong, target, valid))

    for k in (0, 3, bins - 1):  # exactly on a bin, the last one included
        one_hot = 50.0 * jax.nn.one_hot(jnp.full(shape, k), bins)
        assert float(two_hot_cross_entropy(one_hot, jnp.full(shape, float(k)), valid)) < 1e-6


def test_two_hot_cross_entropy_drops_invalid_and_out_of_range_pixels():
    logits = jnp.zeros((1, 1, 3, 4)).at[0, 0, 0, 1].set(50.0)
    target = jnp.asarray([[[1.0, 9.0, -1.0]]])  # only the first pixel is in [0, 3]
    assert float(two_hot_cross_entropy(logits, target, jnp.ones((1, 1, 3)))) < 1e-6
    valid = jnp.asarray([[[0.0, 1.0, 1.0]]])
    assert float(two_hot_cross_entropy(logits, target, valid)) == 0.0  # nothing scored


def test_coarse_target_samples_centres_and_pads():
    disparity = jnp.arange(8 * 12, dtype=jnp.float32).reshape(1, 8, 12)
    target, valid = coarse_target(disparity, jnp.ones((1, 8, 12)), 4, (3, 4))
    assert target.shape == valid.shape == (1, 3, 4)
    np.testing.assert_allclose(target[0, :2, :3], disparity[0, 2::4, 2::4] / 4)
    np.testing.assert_array_equal(valid[0, 2], 0.0)
    np.testing.assert_array_equal(valid[0, :, 3], 0.0)
    np.testing.assert_array_equal(valid[0, :2, :3], 1.0)


def _loss_batch(height=16, width=24, doffs=2.0):
    rng = np.random.default_rng(3)
    disparity = rng.uniform(2.0, 20.0, (2, height, width)).astype(np.float32)
    focal, baseline = np.array([100.0, 120.0], np.float32), np.array([0.5, 0.4], np.float32)
    doffs = np.full((2,), doffs, np.float32)
    depth = (focal * baseline)[:, None, None] / (disparity + doffs[:, None, None])
    return dict(disparity_gt=jnp.asarray(disparity), depth_gt=jnp.asarray(depth),
                focal=jnp.asarray(focal), baseline=jnp.asarray(baseline),
                doffs=jnp.asarray(doffs))


@pytest.mark.parametrize("loss_type", ["disparity", "depth"])
def test_stereo_loss_is_zero_for_the_truth_and_positive_otherwise(loss_type):
    batch = _loss_batch()
    mask = jnp.ones((2, 16, 24), bool)
    logits = jnp.zeros((2, 4, 6, 8))
    exact = {"disparity": batch["disparity_gt"], "cost_logits": logits}
    off = {"disparity": batch["disparity_gt"] + 3.0, "cost_logits": logits}
    zero = float(stereo_loss(exact, batch, mask, loss_type=loss_type, ce_weight=0.0))
    assert zero == pytest.approx(0.0, abs=1e-6)
    main_off = float(stereo_loss(off, batch, mask, loss_type=loss_type, ce_weight=0.0))
    assert main_off > 1e-3 and np.isfinite(main_off)
    if loss_type == "disparity":
        assert main_off == pytest.approx(2.5)  # smooth L1 of a 3 px error
    with_ce = float(stereo_loss(exact, batch, mask, loss_type=loss_type))
    # Uniform logits: the cross-entropy term is 0.1 * log(8).
    assert with_ce == pytest.approx(0.1 * np.log(8), rel=1e-4)
    # Masked-out errors do not count.
    masked = float(stereo_loss(off, batch, jnp.zeros_like(mask), loss_type=loss_type))
    assert masked == 0.0


def test_depth_and_disparity_losses_differ_and_bad_loss_type_is_refused():
    batch = _loss_batch()
    mask = jnp.ones((2, 16, 24), bool)
    off = {"disparity": batch["disparity_gt"] * 1.5, "cost_logits": jnp.zeros((2, 4, 6, 8))}
    in_px = float(stereo_loss(off, batch, mask, loss_type="disparity", ce_weight=0.0))
    in_m = float(stereo_loss(off, batch, mask, loss_type="depth", ce_weight=0.0))
    assert in_px > 0 and in_m > 0 and abs(in_px - in_m) > 1e-3
    with pytest.raises(ValueError, match="loss_type must be one of"):
        stereo_loss(off, batch, mask, loss_type="inverse_depth")


def test_out_of_view_pixels_weigh_as_the_config_says():
    np.testing.assert_array_equal(out_of_view(jnp.full((1, 6), 2.5)),
                                  [[True, True, True, False, False, False]])
    batch = _loss_batch(height=4, width=24)
    batch["disparity_gt"] = jnp.full((2, 4, 24), 6.0)  # columns 0-5 out of view
    mask = jnp.ones((2, 4, 24), bool)
    error = jnp.where(jnp.arange(24) < 6, 3.0, 1.5)  # smooth L1: 2.5 out of view, 1.0 in view
    outputs = {"disparity": batch["disparity_gt"] + error, "cost_logits": jnp.zeros((2, 1, 6, 8))}
    plain = float(stereo_loss(outputs, batch, mask, ce_weight=0.0))
    assert plain == pytest.approx((6 * 2.5 + 18 * 1.0) / 24)
    tripled = float(stereo_loss(outputs, batch, mask, ce_weight=0.0, out_of_view_weight=3.0))
    assert tripled == pytest.approx((3 * 6 * 2.5 + 18 * 1.0) / (3 * 6 + 18))
    config = load_config(f"{BACKBONE_CONFIG}:stage=1")
    assert backbone_task.make_objective(config).out_of_view_weight == 1.0
    assert backbone_task.make_objective(
        load_config(f"{BACKBONE_CONFIG}:stage=11")).out_of_view_weight == 3.0
    with pytest.raises(ConfigError, match="out_of_view_weight must be > 0"):
        backbone_task.make_objective(load_config(f"{BACKBONE_CONFIG}:stage=1",
                                                 ["--config.train.out_of_view_weight=0"]))


def test_the_jax_occlusion_is_the_scored_occluded_region():
    rng = np.random.default_rng(7)
    images, valids = [], []
    for _ in range(3):
        disparity = np.full((40, 80), 4.0) + rng.uniform(0.0, 1.0, (40, 80))
        for _ in range(4):  # near boxes that hide the background to their left in the right view
            y, x = rng.integers(0, 32), rng.integers(0, 70)
            disparity[y:y + 10, x:x + 16] = rng.uniform(10.0, 30.0)
        images.append(disparity)
        valids.append(rng.uniform(size=disparity.shape) > 0.05)
    got = np.asarray(occluded(jnp.asarray(np.stack(images), jnp.float32),
                              jnp.asarray(np.stack(valids))))
    assert got.shape == (3, 40, 80)
    for hidden, disparity, valid in zip(got, images, valids, strict=True):
        expected = pixel_regions.region_labels(disparity, valid) == pixel_regions.OCCLUDED
        assert expected.sum() > 50
        np.testing.assert_array_equal(hidden, expected)
    # A near box at columns 10-13 (d = 8) lands on right columns 2-5, where the background
    # (d = 2) of left columns 4-7 would be: those are hidden.
    row = np.full((1, 1, 30), 2.0, np.float32)
    row[..., 10:14] = 8.0
    np.testing.assert_array_equal(np.flatnonzero(np.asarray(occluded(row))), np.arange(4, 8))


def test_occluded_pixels_weigh_as_the_config_says():
    batch = _loss_batch(height=2, width=30)
    row = np.full((30,), 2.0, np.float32)
    row[10:14] = 8.0  # hides left columns 4-7 (above)
    batch["disparity_gt"] = jnp.broadcast_to(jnp.asarray(row), (2, 2, 30))
    batch["valid"] = jnp.ones((2, 2, 30))
    mask = jnp.ones((2, 2, 30), bool)
    hidden = (jnp.arange(30) >= 4) & (jnp.arange(30) < 8)
    error = jnp.where(hidden, 3.0, 1.5)  # smooth L1: 2.5 where hidden, 1.0 elsewhere
    outputs = {"disparity": batch["disparity_gt"] + error, "cost_logits": jnp.zeros((2, 1, 8, 8))}
    plain = float(stereo_loss(outputs, batch, mask, ce_weight=0.0))
    assert plain == pytest.approx((4 * 2.5 + 26 * 1.0) / 30)
    tripled = float(stereo_loss(outputs, batch, mask, ce_weight=0.0, occluded_weight=3.0))
    assert tripled == pytest.approx((3 * 4 * 2.5 + 26 * 1.0) / (3 * 4 + 26))
    assert backbone_task.make_objective(
        load_config(f"{BACKBONE_CONFIG}:stage=1")).occluded_weight == 1.0
    assert backbone_task.make_objective(
        load_config(f"{BACKBONE_CONFIG}:stage=occluded")).occluded_weight == 3.0
    with pytest.raises(ConfigError, match="occluded_weight must be > 0"):
        backbone_task.make_objective(load_config(f"{BACKBONE_CONFIG}:stage=1",
                                                 ["--config.train.occluded_weight=-1"]))


def test_an_image_mean_loss_weighs_each_image_alike():
    values = jnp.stack([jnp.full((2, 4), 1.0), jnp.full((2, 4), 4.0), jnp.full((2, 4), 9.0)])
    weights = jnp.zeros((3, 2, 4)).at[0].set(1.0).at[1, 0, 0].set(1.0)  # 8, 1 and 0 pixels
    assert float(reduce_loss(values, weights, "pixel")) == pytest.approx((8 * 1 + 4) / 9)
    assert float(reduce_loss(values, weights, "image")) == pytest.approx((1 + 4) / 2)
    assert float(reduce_loss(values, jnp.zeros_like(weights), "image")) == 0.0
    with pytest.raises(ValueError, match="reduction must be one of"):
        reduce_loss(values, weights, "batch")
    assert backbone_task.make_objective(
        load_config(f"{BACKBONE_CONFIG}:stage=per_image")).loss_reduction == "image"
    with pytest.raises(ConfigError, match="loss_reduction must be one of"):
        backbone_task.make_objective(load_config(f"{BACKBONE_CONFIG}:stage=1",
                                                 ["--config.train.loss_reduction=batch"]))


def test_photometric_augment():
    rng = np.random.default_rng(0)
    left = jnp.asarray(rng.uniform(0, 1, (2, 16, 24, 3)), jnp.float32)
    right = jnp.asarray(rng.uniform(0, 1, (2, 16, 24, 3)), jnp.float32)
    same_l, same_r = photometric_augment(jax.random.key(0), left, right, strength=0.0)
    np.testing.assert_allclose(same_l, left, atol=1e-6)
    np.testing.assert_allclose(same_r, right, atol=1e-6)
    a_l, a_r = photometric_augment(jax.random.key(0), left, right, strength=1.0)
    b_l, b_r = photometric_augment(jax.random.key(1), left, right, strength=1.0)
    again_l, _ = photometric_augment(jax.random.key(0), left, right, strength=1.0)
    for out in (a_l, a_r, b_l, b_r):
        assert out.shape == left.shape
        assert float(out.min()) >= 0.0 and float(out.max()) <= 1.0
    assert float(jnp.mean(jnp.abs(a_l - left))) > 1e-2
    assert float(jnp.mean(jnp.abs(a_r - right))) > 1e-2
    assert float(jnp.mean(jnp.abs(a_l - b_l))) > 1e-2
    np.testing.assert_array_equal(a_l, again_l)  # pure: same key, same output
    # Each image of each view draws its own gain: the views do not get identical changes.
    assert float(jnp.mean(jnp.abs((a_l - left) - (a_r - right)))) > 1e-3


# --- the "backbone" task -----------------------------------------------------------------------


def test_build_model_from_config_and_its_errors():
    model = backbone_task.build_model(dict(TINY, refine=False))
    assert isinstance(model, DrStereo)
    assert (model.max_disparity, model.feature_widths, model.hourglass_widths) == (
        32, (8, 8), (8, 8, 8, 8))
    assert model.refine is False and model.refine_width == 4
    with pytest.raises(ConfigError, match=r"unknown keys \['features'\] for task 'backbone'"):
        backbone_task.build_model(dict(TINY, features=(8, 16)))
    for bad in (30, 0, -4, 31.5, "32"):
        with pytest.raises(ConfigError, match="max_disparity must be a positive multiple of 4"):
            backbone_task.build_model(dict(TINY, max_disparity=bad))
    with pytest.raises(ConfigError, match="feature_widths needs 2"):
        backbone_task.build_model(dict(TINY, feature_widths=(8, 8, 8)))
    with pytest.raises(ConfigError, match="refine_width must be > 0"):
        backbone_task.build_model(dict(TINY, refine_width=0))
    assert backbone_task.build_model(TINY).mode_window == 0
    assert backbone_task.build_model(dict(TINY, mode_window=2)).mode_window == 2
    for bad in (-1, 1.5, "2", True):
        with pytest.raises(ConfigError, match="mode_window must be an integer >= 0"):
            backbone_task.build_model(dict(TINY, mode_window=bad))
    assert backbone_task.build_model(dict(TINY, mode_window=2, mode_threshold=1)
                                     ).mode_threshold == 1.0
    for bad in (-0.5, "1", None, float("nan")):
        with pytest.raises(ConfigError, match="mode_threshold must be a number >= 0"):
            backbone_task.build_model(dict(TINY, mode_threshold=bad))


def test_mode_window_needs_no_weights_and_windows_only_the_soft_argmin():
    left, right = np.random.default_rng(0).random((2, 1, 32, 64, 3), np.float32)
    plain, windowed = tiny_model(), tiny_model(mode_window=1)
    params = plain.init(jax.random.key(0), left, right)["params"]
    assert jax.tree_util.tree_structure(params) == jax.tree_util.tree_structure(
        windowed.init(jax.random.key(0), left, right)["params"])
    out_plain = plain.apply({"params": params}, left, right)
    out_windowed = windowed.apply({"params": params}, left, right)
    np.testing.assert_allclose(out_windowed["cost_logits"], out_plain["cost_logits"])
    np.testing.assert_allclose(out_windowed["disparity_coarse"],
                               DOWNSAMPLE * soft_argmin(out_plain["cost_logits"], 1), atol=1e-4)


def test_scored_mask_keeps_known_in_range_pixels():
    batch = {"disparity_gt": jnp.asarray([[1.0, 0.0, 40.0, jnp.nan, 5.0, 5.0]]),
             "valid": jnp.asarray([[1, 1, 1, 1, 0, 1]]),
             "depth_gt": jnp.asarray([[10.0, 0.0, 1.0, 1.0, 2.0, 150.0]])}
    np.testing.assert_array_equal(backbone_task.scored_mask(batch, max_disparity=32),
                                  [[True, False, False, False, False, True]])
    np.testing.assert_array_equal(
        backbone_task.scored_mask(batch, max_disparity=32, max_depth=100.0),
        [[True, False, False, False, False, False]])


def test_make_objective_refuses_unknown_loss():
    config = load_config(f"{BACKBONE_CONFIG}:stage=1",
                         ["--config.train.backbone_loss=inverse"])
    with pytest.raises(ConfigError, match="backbone_loss must be one of"):
        backbone_task.make_objective(config)


# --- training and the weights ------------------------------------------------------------------

STEPS = 24
TRAIN_OVERRIDES = [
    "--config.model.max_disparity=32", "--config.model.feature_widths=(8,8)",
    "--config.model.hourglass_widths=(8,8,8,8)", "--config.model.refine_width=4",
    "--config.data.crop_size=(32,64)",
    f"--config.train.steps={STEPS}", "--config.train.batch_size=4",
    "--config.train.learning_rate=3e-3", "--config.train.warmup_steps=2",
    "--config.train.log_every=2", f"--config.train.checkpoint_every={STEPS}",
    "--config.eval.max_examples=2",
]


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """A tiny DrStereo trained for STEPS steps on 8 synthetic 48x96 pairs (6 train, 2 test)."""
    root = tmp_path_factory.mktemp("backbone")
    # In-process (workers=1): worker processes would each import jax on a 2-core machine.
    data = prepare_dataset("synthetic", data_dir=root / "data", num_examples=8, height=48,
                           width=96, seed=1, workers=1, backbone_options={"num_disparities": 32})
    config = load_config(f"{BACKBONE_CONFIG}:stage=1",
                         TRAIN_OVERRIDES + [f"--config.data.dir={data}"])
    result = train_and_evaluate(config, root / "run")
    return root / "run", result


def test_short_training_lowers_the_loss(trained):
    workdir, result = trained
    records = [r for r in read_jsonl(workdir) if "train/loss" in r]
    assert [r["step"] for r in records] == list(range(2, STEPS + 1, 2))
    losses = [r["train/loss"] for r in records]
    assert all(np.isfinite(losses))
    first, last = np.mean(losses[:3]), np.mean(losses[-3:])
    assert last < 0.9 * first, losses
    assert result["step"] == STEPS
    assert result["heldout/num_examples"] == 2
    for name in ("epe", "d1_1px", "d1_3px", "depth_error", "epe_backbone"):
        assert np.isfinite(result[f"heldout/{name}"]) and result[f"heldout/{name}"] >= 0
    assert 0 <= result["heldout/d1_3px"] <= result["heldout/d1_1px"] <= 1
    saved = json.loads((workdir / "config.json").read_text())
    assert saved["task"] == "backbone" and saved["model"]["feature_widths"] == [8, 8]


@pytest.fixture(scope="module")
def weights_dir(trained, tmp_path_factory):
    return learned.package_weights(trained[0], tmp_path_factory.mktemp("weights") / "w",
                                   extra={"note": "test"})


def test_package_weights_writes_manifest_and_params(trained, weights_dir):
    assert sorted(p.name for p in weights_dir.iterdir()) == ["manifest.json", "params.msgpack"]
    manifest = json.loads((weights_dir / "manifest.json").read_text())
    assert manifest["architecture"] == "DrStereo" and manifest["note"] == "test"
    assert manifest["model"]["max_disparity"] == 32
    assert manifest["model"]["hourglass_widths"] == [8, 8, 8, 8]
    assert manifest["config"]["task"] == "backbone"
    _, params, _ = loading.load_for_inference(trained[0])
    assert manifest["num_parameters"] == sum(np.size(v) for v in jax.tree.leaves(params))


def test_workdir_and_weights_folder_give_the_same_disparity(trained, weights_dir):
    left, right = shifted_pair(48, 80, 6)
    from_workdir = learned.LearnedBackbone(checkpoint=trained[0])
    from_folder = make_backbone("learned", checkpoint=weights_dir)
    assert isinstance(from_folder, learned.LearnedBackbone)
    assert from_workdir.max_disparity == from_folder.max_disparity == 32.0
    described = from_folder.describe()
    assert described == {"name": "learned", "checkpoint": str(weights_dir),
                         "max_disparity": 32.0, "weights": described["weights"]}
    # The content hash is the weights', not the path's: both routes to them give it.
    assert len(described["weights"]) == 16 and described["weights"] == from_workdir.fingerprint
    assert from_folder.fingerprint != learned.weights_fingerprint(None)
    disparity_a, valid_a = from_workdir(left, right)
    disparity_b, valid_b = from_folder(left, right)
    np.testing.assert_array_equal(disparity_a, disparity_b)
    np.testing.assert_array_equal(valid_a, valid_b)
    assert disparity_a.shape == valid_a.shape == (48, 80)
    assert disparity_a.dtype == np.float32 and valid_a.dtype == np.uint8
    assert np.all(np.isfinite(disparity_a)) and np.all(disparity_a >= MIN_DISPARITY)
    assert np.all(disparity_a > 0)
    assert set(np.unique(valid_a)) <= {0, 1}
    # valid: the match x - d lies inside the right image and d is below max_disparity.
    columns = np.arange(80)[None, :]
    raw = learned.predict_disparity(from_folder.model, from_folder.params, left[None],
                                    right[None])[0]
    np.testing.assert_array_equal(valid_a, ((columns - raw >= 0) & (raw < 32)).astype(np.uint8))
    # uint8 and [0, 1] float images give the same prediction.
    as_float = learned.predict_disparity(from_folder.model, from_folder.params,
                                         left[None] / 255.0, right[None] / 255.0)[0]
    np.testing.assert_allclose(as_float, raw, rtol=1e-5, atol=1e-4)


def test_many_backbones_in_turn_compile_once_each(weights_dir, tmp_path, caplog):
    # `drjax backbone compare` runs every candidate on each pair in turn: more models than
    # the shared cache of compiled functions holds must not recompile on every pair.
    folders = []
    for window in range(learned._predict_fn.cache_info().maxsize + 2):
        folder = tmp_path / f"window{window}"
        folder.mkdir()
        (folder / "params.msgpack").write_bytes((weights_dir / "params.msgpack").read_bytes())
        manifest = json.loads((weights_dir / "manifest.json").read_text())
        manifest["model"]["mode_window"] = window
        (folder / "manifest.json").write_text(json.dumps(manifest))
        folders.append(folder)
    backbones = [learned.LearnedBackbone(checkpoint=folder) for folder in folders]
    assert len({backbone.model for backbone in backbones}) == len(folders)
    left, right = shifted_pair(48, 80, 6)
    first = [backbone(left, right)[0] for backbone in backbones]  # each compiles at most once
    with caplog.at_level(logging.WARNING), jax.log_compiles():
        for _ in range(2):
            for backbone, disparity in zip(backbones, first, strict=True):
                np.testing.assert_array_equal(backbone(left, right)[0], disparity)
    compiled = [r for r in caplog.records if "Compiling jit(predict)" in r.getMessage()]
    assert compiled == []


def test_learned_backbone_refuses_bad_images(weights_dir):
    backbone = learned.LearnedBackbone(checkpoint=weights_dir)
    left, right = shifted_pair(48, 80, 2)
    with pytest.raises(ValueError, match="one size"):
        backbone(left, right[:, :64])
    with pytest.raises(ValueError, match="one size"):
        backbone(left[..., 0], right[..., 0])
    with pytest.raises(ValueError, match=f"at least {MIN_SIZE}x{MIN_SIZE}.*got 20x80"):
        backbone(left[:20], right[:20])
    with pytest.raises(ValueError, match="takes no options"):
        make_backbone("learned", checkpoint=weights_dir, num_disparities=64)


def test_checkpoint_of_a_refiner_is_refused(tmp_path):
    workdir = tmp_path / "refiner"
    checkpoints.write_config(workdir, load_config(CONFIGS / "smoke.py"))
    with pytest.raises(CheckpointError, match="task 'refiner', not a learned stereo backbone"):
        learned.load(str(workdir))
    with pytest.raises(CheckpointError, match="'refiner'"):
        learned.package_weights(workdir, tmp_path / "out")
    assert not (tmp_path / "out").exists()


def test_missing_and_foreign_checkpoints_are_refused(tmp_path):
    with pytest.raises(InputError, match="backbone checkpoint not found") as info:
        learned.LearnedBackbone(checkpoint=tmp_path / "nowhere")
    assert info.value.path == str(tmp_path / "nowhere")
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "notes.txt").write_text("hello")
    with pytest.raises(CheckpointError, match="neither a backbone weights folder"):
        learned.LearnedBackbone(checkpoint=tmp_path / "other")
    (tmp_path / "broken").mkdir()
    (tmp_path / "broken" / "manifest.json").write_text("{not json")
    with pytest.raises(CheckpointError, match="unreadable backbone manifest"):
        learned.LearnedBackbone(checkpoint=tmp_path / "broken")


def test_backbone_workdir_without_a_checkpoint_is_refused(tmp_path):
    workdir = tmp_path / "fresh"
    checkpoints.write_config(workdir, load_config(f"{BACKBONE_CONFIG}:stage=1",
                                                  TRAIN_OVERRIDES))
    with pytest.raises(CheckpointError, match="no complete checkpoint"):
        learned.LearnedBackbone(checkpoint=workdir)


def test_manifest_that_is_not_an_object_is_a_checkpoint_error(tmp_path):
    (tmp_path / "manifest.json").write_text("[]")
    with pytest.raises(CheckpointError, match="DrStereo"):
        learned.load(str(tmp_path))


def _copy(weights_dir, target):
    shutil.copytree(weights_dir, target)
    return target


def test_weights_of_another_architecture_or_size_are_refused(weights_dir, tmp_path):
    other = _copy(weights_dir, tmp_path / "psm")
    manifest = json.loads((other / "manifest.json").read_text())
    (other / "manifest.json").write_text(json.dumps(dict(manifest, architecture="PSMNet")))
    with pytest.raises(CheckpointError, match="not a DrStereo backbone .*'PSMNet'"):
        learned.load(str(other))

    resized = _copy(weights_dir, tmp_path / "wider")
    params = random_params(tiny_model(feature_widths=(8, 16)))
    (resized / "params.msgpack").write_bytes(serialization.msgpack_serialize(
        serialization.to_state_dict(params)))
    with pytest.raises(CheckpointError, match="other shapes|do not fit"):
        learned.load(str(resized))

    no_refine = _copy(weights_dir, tmp_path / "no_refine")
    params = random_params(tiny_model(refine=False))
    (no_refine / "params.msgpack").write_bytes(serialization.msgpack_serialize(
        serialization.to_state_dict(params)))
    with pytest.raises(CheckpointError, match="do not fit|other shapes"):
        learned.load(str(no_refine))

    damaged = _copy(weights_dir, tmp_path / "damaged")
    (damaged / "params.msgpack").write_bytes(b"\x00not msgpack")
    with pytest.raises(CheckpointError, match="do not fit"):
        learned.load(str(damaged))

    no_params = _copy(weights_dir, tmp_path / "no_params")
    (no_params / "params.msgpack").unlink()
    with pytest.raises(CheckpointError, match="cannot read the backbone weights"):
        learned.load(str(no_params))

    bad_model = _copy(weights_dir, tmp_path / "bad_model")
    (bad_model / "manifest.json").write_text(json.dumps(
        dict(manifest, model=dict(manifest["model"], max_disparity=30))))
    with pytest.raises(DrjaxError, match="max_disparity"):  # ConfigError today, see the report
        learned.load(str(bad_model))


def test_missing_shipped_weights_say_reinstall(tmp_path, monkeypatch):
    monkeypatch.setattr(learned, "WEIGHTS_DIR", tmp_path)
    learned.load.cache_clear()
    try:
        with pytest.raises(CheckpointError, match="shipped learned-backbone weights are "
                                                  "missing.*reinstall"):
            learned.LearnedBackbone()
        with pytest.raises(CheckpointError, match="reinstall"):
            make_backbone("learned")
    finally:
        learned.load.cache_clear()


def test_shipped_weights_load_and_their_manifest_says_how_they_were_made():
    import json

    import numpy as np

    learned.load.cache_clear()
    manifest = json.loads((learned.WEIGHTS_DIR / learned.MANIFEST_NAME).read_text())
    for key in ("made_by", "config", "steps", "train_wall_seconds", "machine", "data_seed",
                "heldout", "model", "num_parameters"):
        assert key in manifest, key
    assert manifest["config"]["task"] == "backbone" and manifest["data_seed"] != 0
    stages = manifest.get("init_from")
    if stages:  # fine-tuned: no earlier stage was trained on the demo's scenes either
        assert all(stage["data_seed"] != 0 for stage in stages)
        assert manifest["total_steps"] == manifest["steps"] + stages[-1]["total_steps"]
    synthetic = manifest["heldout"]["synthetic"]
    assert synthetic["data"]["seed"] == 0  # the demo's scenes: none was trained on
    assert synthetic["learned"]["epe"] < synthetic["sgbm"]["epe"]
    assert (learned.WEIGHTS_DIR / learned.PARAMS_NAME).stat().st_size < 20 * 2**20
    backbone = make_backbone("learned")
    assert backbone.max_disparity == 192.0
    import jax

    count = sum(int(np.size(leaf)) for leaf in jax.tree.leaves(backbone.params))
    assert count == manifest["num_parameters"]
    # A textured fronto-parallel pair, left(x) = right(x - 20): the shipped network finds 20 px.
    rng = np.random.default_rng(0)
    texture = rng.integers(0, 255, (64, 160, 3), dtype=np.uint8)
    left, right = texture[:, :128], texture[:, 20:148]
    disparity, valid = backbone(left, right, None)
    assert disparity.shape == (64, 128) and np.isfinite(disparity).all()
    assert float(np.median(disparity[8:-8, 32:-8])) == pytest.approx(20.0, abs=0.5)
    columns = np.arange(128)[None, :]
    np.testing.assert_array_equal(valid.astype(bool), columns - disparity >= 0)  # x - d in view
    assert valid[:, :16].mean() < 0.05 and valid[:, 40:].mean() > 0.9


def test_the_last_stage_config_trains_the_shipped_architecture():
    from drjax.configuration import split_config_arg

    manifest = json.loads((learned.WEIGHTS_DIR / learned.MANIFEST_NAME).read_text())
    table = load_config(BACKBONE_CONFIG)  # its default row: the shipped stage
    stage_file, stage_arg = split_config_arg(manifest["stage_config"])
    assert stage_file == pathlib.Path("configs/backbone_synthetic.py")
    last_stage = load_config(f"{BACKBONE_CONFIG}:{stage_arg}")
    assert last_stage.to_dict() == table.to_dict()
    assert last_stage.task == "backbone" and last_stage.model.in_view_channels
    assert last_stage.model.context_refine and last_stage.model.stacked_aggregation
    assert last_stage.model.edge_refine
    assert last_stage.train.out_of_view_weight == 3.0
    assert manifest["model"] == json.loads(json.dumps(last_stage.model.to_dict()))
    assert manifest["steps"] == last_stage.train.steps
    assert manifest["config"]["seed"] == last_stage.seed
    assert manifest["config"]["train"]["out_of_view_weight"] == 3.0
    # Stage 21 (seed 74, mixed with rich_long's seed 71 as the soup's start) follows stage 20.
    # Stages 20 and 19 train with the windowed soft-argmin on new scenes (seeds 53 and 47), from
    # stage 18, which trained with it on stage 17's scenes (seed 20, reshuffled); stage 17
    # trained on whole images of them, from stage 16 (seed 17).
    assert last_stage.model.mode_window == manifest["model"]["mode_window"] == 3
    assert last_stage.data.crop_size == (192, 384)
    assert manifest["config"]["data"]["crop_size"] == [192, 384]
    stages = manifest["init_from"]  # a flat list, stage 1 first
    seeds = [manifest["data_seed"]] + [stage["data_seed"] for stage in reversed(stages)]
    assert seeds[:5] == [74, 53, 47, 20, 20]
    assert all(seed != 0 for seed in seeds)  # no stage saw the demo's scenes
    # One entry per earlier shipped row of the table, in order, each naming its row.
    from_table = [f"configs/backbone_synthetic.py:stage={name}"
                  for name in learned_table().shipped_stages()]
    assert [stage["stage_config"] for stage in stages] + [manifest["stage_config"]] == from_table
    total = 0
    for stage in stages:
        total += stage["steps"]
        assert stage["total_steps"] == total
        row = load_config(f"{BACKBONE_CONFIG}:stage={stage['stage']}")
        assert stage["steps"] == row.train.steps
    assert manifest["total_steps"] == total + manifest["steps"]


def learned_table():
    """configs/backbone_synthetic.py as a module (its STAGES table), imported from its file."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("_backbone_table", BACKBONE_CONFIG)
    module = importlib.util.module_from_spec(spec)
    import sys

    sys.path.insert(0, str(CONFIGS))
    try:
        spec.loader.exec_module(module)
    finally:
        sys.path.remove(str(CONFIGS))
    return module


def test_package_records_the_stage_it_fine_tuned_from(trained, weights_dir, tmp_path):
    from drjax.commands.backbone import _previous_stage

    assert _previous_stage("") is None
    from_workdir = _previous_stage(str(trained[0]))
    assert from_workdir["workdir"] == str(trained[0])
    assert from_workdir["steps"] == from_workdir["total_steps"] == STEPS
    stage1 = tmp_path / "stage1"
    stage1.mkdir()
    manifest = json.loads((weights_dir / "manifest.json").read_text())
    manifest.update(made_by="bash launch/train_backbone.sh X", steps=9000,
                    train_wall_seconds=4400.0)
    (stage1 / "manifest.json").write_text(json.dumps(manifest))
    from_weights = _previous_stage(str(stage1))
    assert from_weights["weights"] == str(stage1)
    assert from_weights["made_by"] == "bash launch/train_backbone.sh X"
    assert from_weights["steps"] == from_weights["total_steps"] == 9000
    assert from_weights["train_wall_seconds"] == 4400.0
    # A chain of training runs (workdir -> workdir -> weights) is followed back to its start.
    saved = json.loads((trained[0] / "config.json").read_text())
    for name, parent, steps in (("stage2", stage1, 5), ("stage3", tmp_path / "stage2", 7)):
        (tmp_path / name).mkdir()
        saved["train"].update(init_from=str(parent), steps=steps)
        (tmp_path / name / "config.json").write_text(json.dumps(saved))
    chain = _previous_stage(str(tmp_path / "stage3"))
    assert chain["steps"] == 7 and chain["total_steps"] == 7 + 5 + 9000
    assert chain["init_from"]["workdir"] == str(tmp_path / "stage2")
    assert chain["init_from"]["init_from"]["made_by"] == "bash launch/train_backbone.sh X"
    assert chain["data"] == saved["data"]["dir"] and chain["data_seed"] == saved["seed"]
    saved["train"].update(init_from=str(tmp_path / "stage3"))  # stage2 <- stage3 <- stage2
    (tmp_path / "stage2" / "config.json").write_text(json.dumps(saved))
    with pytest.raises(CheckpointError, match="runs in a loop"):
        _previous_stage(str(tmp_path / "stage3"))
    # A run from "shipped" saved the manifest it started from: the chain reads that one, not
    # whatever is shipped by the time it is packaged (perhaps that run's own weights).
    for name, parent, steps in (("stage4", "shipped", 3), ("stage5", tmp_path / "stage4", 2)):
        (tmp_path / name).mkdir()
        saved["train"].update(init_from=str(parent), steps=steps)
        (tmp_path / name / "config.json").write_text(json.dumps(saved))
    lineage.record_start(tmp_path / "stage4", {**manifest, "made_by": "the stage before",
                                               "total_steps": 40})
    chain = _previous_stage(str(tmp_path / "stage5"))
    assert chain["init_from"]["init_from"]["made_by"] == "the stage before"
    assert chain["total_steps"] == 2 + 3 + 40
    assert _previous_stage("shipped", tmp_path / "stage4")["made_by"] == "the stage before"
    lineage.record_start(tmp_path / "stage4", None)
    assert lineage.started_from(tmp_path / "stage4") is None
    # The CLI: a run from random init records no previous stage.
    assert cli.main(["backbone", "package", "--workdir", str(trained[0]), "--out",
                     str(tmp_path / "packed"), "--wall-seconds", "12"]) == 0
    packed = json.loads((tmp_path / "packed" / "manifest.json").read_text())
    assert packed["init_from"] is None and "total_steps" not in packed
    assert packed["steps"] == STEPS and packed["train_wall_seconds"] == 12.0


def test_weights_without_in_view_channels_grow_into_a_model_with_them(tmp_path):
    from _tiny_backbone import TINY_MODEL, write_tiny_weights

    folder = write_tiny_weights(tmp_path / "plain")
    plain_model, plain_params, _ = learned.load(str(folder))
    wanted = {**TINY_MODEL, "in_view_channels": True}
    grown = backbone_task.pretrained_params(str(folder), wanted)
    model = backbone_task.build_model(wanted)
    rng = np.random.default_rng(0)
    left, right = (jnp.asarray(rng.uniform(size=(1, 32, 32, 3)), jnp.float32) for _ in range(2))
    np.testing.assert_allclose(
        model.apply({"params": grown}, left, right)["disparity"],
        plain_model.apply({"params": plain_params}, left, right)["disparity"], atol=1e-4)
    # The other way round drops inputs: refused, naming the key.
    folder = write_tiny_weights(tmp_path / "grown", model=wanted)
    with pytest.raises(CheckpointError, match="model.in_view_channels"):
        backbone_task.pretrained_params(str(folder), TINY_MODEL)


def test_weights_fine_tune_into_another_mode_window_as_they_are(tmp_path):
    from _tiny_backbone import TINY_MODEL, write_tiny_weights

    folder = write_tiny_weights(tmp_path / "plain")
    _, plain_params, _ = learned.load(str(folder))
    wanted = {**TINY_MODEL, "mode_window": 3, "mode_threshold": 0.5}
    params = backbone_task.pretrained_params(str(folder), wanted)
    assert jax.tree_util.tree_structure(params) == jax.tree_util.tree_structure(plain_params)
    for got, saved in zip(jax.tree.leaves(params), jax.tree.leaves(plain_params),
                          strict=True):
        np.testing.assert_array_equal(got, saved)
    # A parameter-free key beside one that changes the parameters is still refused.
    with pytest.raises(CheckpointError, match="differing model.refine_width\\)"):
        backbone_task.pretrained_params(str(folder), {**wanted, "refine_width": 8})


def _grow(tmp_path, addition, seed, base=None):
    """Tiny weights without `addition` (model keys), grown into a model with it: the plain
    model and params, the grown model and params, and a random pair to run them on."""
    from _tiny_backbone import TINY_MODEL, write_tiny_weights

    folder = write_tiny_weights(tmp_path / "plain", model={**TINY_MODEL, **(base or {})})
    plain_model, plain_params, manifest = learned.load(str(folder))
    wanted = {**manifest["model"], **addition}
    grown = backbone_task.pretrained_params(str(folder), wanted)
    rng = np.random.default_rng(seed)
    pair = tuple(jnp.asarray(rng.uniform(size=(1, 40, 72, 3)), jnp.float32) for _ in range(2))
    return (plain_model, plain_params), (backbone_task.build_model(wanted), grown, wanted), pair


def test_weights_without_the_context_refinement_grow_into_a_model_with_it(tmp_path):
    from _tiny_backbone import TINY_MODEL, write_tiny_weights

    (plain_model, plain_params), (model, grown, wanted), (left, right) = _grow(
        tmp_path, {"context_refine": True, "context_widths": [4, 4, 8, 8]}, seed=1)
    assert set(grown) - set(plain_params) == {"context"}
    grown_disparity = model.apply({"params": grown}, left, right)["disparity"]
    assert grown_disparity.shape == (1, 40, 72)
    # Its output layer starts at zero: the grown network computes the old one's disparity.
    np.testing.assert_allclose(
        grown_disparity, plain_model.apply({"params": plain_params}, left, right)["disparity"],
        atol=1e-4)
    # Once trained (any non-zero output layer) it changes the disparity.
    nudged = jax.tree.map(lambda v: v, grown)
    nudged["context"]["Conv_0"]["bias"] = np.full((1,), 0.5, np.float32)
    moved = model.apply({"params": nudged}, left, right)["disparity"] - grown_disparity
    assert float(jnp.abs(moved).mean()) > 0.5
    # Dropping it, or reshaping a context module the weights already have, is refused.
    folder = write_tiny_weights(tmp_path / "context", model=wanted)
    with pytest.raises(CheckpointError, match="model.context_refine"):
        backbone_task.pretrained_params(str(folder), TINY_MODEL)
    with pytest.raises(CheckpointError, match="model.context_widths"):
        backbone_task.pretrained_params(str(folder), {**wanted, "context_widths": [4, 4, 4, 4]})
    with pytest.raises(ConfigError, match="context_widths needs 4 positive"):
        backbone_task.build_model({**wanted, "context_widths": [4, 4]})


def test_weights_grow_a_stacked_aggregation_that_starts_from_their_own_output(tmp_path):
    from _tiny_backbone import write_tiny_weights

    (plain_model, plain_params), (model, grown, wanted), (left, right) = _grow(
        tmp_path, {"stacked_aggregation": True}, seed=3,
        base={"context_refine": True, "context_widths": [4, 4, 8, 8]})
    assert set(grown) - set(plain_params) == {"stacked"}
    grown_out = model.apply({"params": grown}, left, right)
    plain_out = plain_model.apply({"params": plain_params}, left, right)
    np.testing.assert_allclose(grown_out["cost_logits"], plain_out["cost_logits"], atol=1e-4)
    np.testing.assert_allclose(grown_out["disparity"], plain_out["disparity"], atol=1e-4)
    # A non-zero output layer moves the cost distribution, and with it the disparity.
    nudged = jax.tree.map(lambda v: v, grown)
    bias = np.zeros(grown["stacked"]["Conv_0"]["bias"].shape, np.float32)
    bias[-1] = 20.0  # all the mass on the largest disparity bin
    nudged["stacked"]["Conv_0"]["bias"] = bias
    moved = model.apply({"params": nudged}, left, right)["disparity_coarse"]
    assert float(moved.mean()) > float(grown_out["disparity_coarse"].mean()) + 5.0
    # Weights that have it do not shrink back into a model without it.
    folder = write_tiny_weights(tmp_path / "stacked", model=wanted)
    with pytest.raises(CheckpointError, match="model.stacked_aggregation"):
        backbone_task.pretrained_params(str(folder), {**wanted, "stacked_aggregation": False})


def test_weights_grow_an_edge_refinement_that_starts_from_their_own_output(tmp_path):
    (plain_model, plain_params), (model, grown, wanted), (left, right) = _grow(
        tmp_path, {"edge_refine": True, "edge_refine_width": 4}, seed=4)
    assert set(grown) - set(plain_params) == {"edge"}
    grown_out = model.apply({"params": grown}, left, right)["disparity"]
    plain_out = plain_model.apply({"params": plain_params}, left, right)["disparity"]
    np.testing.assert_allclose(grown_out, plain_out, atol=1e-5)
    # The refinement acts at full resolution: its output bias moves every pixel by 2x itself.
    nudged = jax.tree.map(lambda v: v, grown)
    nudged["edge"]["Conv_5"]["bias"] = np.full((1,), 1.5, np.float32)
    moved = model.apply({"params": nudged}, left, right)["disparity"]
    np.testing.assert_allclose(moved, jnp.maximum(plain_out + 3.0, 0.0), atol=1e-4)
    with pytest.raises(ConfigError, match="edge_refine_width"):
        backbone_task.build_model({**wanted, "edge_refine_width": 0})


def test_a_training_workdir_grows_into_a_larger_model_as_the_launch_script_asks(trained):
    # launch/train_backbone.sh grows stage 3's workdir into the in-view model, and stage 8's
    # into the context-refined one: config.train.init_from naming a workdir, not weights.
    workdir, _ = trained
    old_model, old_params, old_config = loading.load_for_inference(workdir)
    wanted = {**old_config.model.to_dict(), "in_view_channels": True, "context_refine": True,
              "context_widths": (4, 4, 8, 8)}
    grown = backbone_task.pretrained_params(str(workdir), wanted)
    rng = np.random.default_rng(2)
    left, right = (jnp.asarray(rng.uniform(size=(1, 32, 64, 3)), jnp.float32) for _ in range(2))
    np.testing.assert_allclose(
        backbone_task.build_model(wanted).apply({"params": grown}, left, right)["disparity"],
        old_model.apply({"params": old_params}, left, right)["disparity"], atol=1e-4)
    # The same model: the trainer restores it itself; a smaller one: refused, naming the key.
    assert backbone_task.pretrained_params(str(workdir), old_config.model) is None
    with pytest.raises(CheckpointError, match=r"a checkpoint of another model \(differing "
                                              r"model.refine_width"):
        backbone_task.pretrained_params(str(workdir), {**old_config.model.to_dict(),
                                                       "refine_width": 2})


def test_the_manifest_names_the_seed_the_scenes_were_rendered_with(tmp_path):
    from drjax.commands.backbone import data_seed

    config = load_config(f"{BACKBONE_CONFIG}:stage=10")
    assert data_seed(config) == 9  # auto-prepared data: rendered with config.seed
    (tmp_path / "dataset_info.json").write_text(json.dumps({"splits": []}))
    (tmp_path / "metadata.json").write_text(json.dumps({"source": "synthetic", "seed": 8}))
    config.data.dir = str(tmp_path)
    assert data_seed(config) == 8  # a reused data set: its own seed, not the new shuffle's
