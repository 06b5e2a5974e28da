"""drjax.pixel_regions: out-of-view, occluded, edge and interior pixels from the left disparity."""

import numpy as np
import pytest

from drjax import backbone_report as report
from drjax import pixel_regions
from drjax.pixel_regions import EDGE, INTERIOR, OCCLUDED, OUT_OF_VIEW, region_labels


def step_scene(height=5, width=64):
    """Background at 4 px, a foreground slab at 20 px over columns 30-49 of every row."""
    disparity = np.full((height, width), 4.0)
    disparity[:, 30:50] = 20.0
    return disparity


def test_a_foreground_slab_occludes_exactly_its_disparity_jump():
    labels = region_labels(step_scene())
    row = labels[2]
    # Background x maps to x - 4, the slab to 10..29: background 14..29 is hidden (20 - 4 px).
    assert np.flatnonzero(row == OCCLUDED).tolist() == list(range(14, 30))
    assert np.flatnonzero(row == OUT_OF_VIEW).tolist() == [0, 1, 2, 3]
    # Edges: within 3 px of the jumps at 29|30 and 49|50, occluded pixels keeping their label.
    assert np.flatnonzero(row == EDGE).tolist() == [30, 31, 32, 33] + list(range(46, 54))
    assert (labels == INTERIOR).sum() == 5 * (64 - 4 - 16 - 12)


def test_invalid_pixels_neither_occlude_nor_make_edges():
    disparity = step_scene()
    valid = np.ones(disparity.shape, bool)
    valid[:, 30:50] = False
    labels = region_labels(disparity, valid)
    assert not np.any(labels == OCCLUDED) and not np.any(labels == EDGE)
    assert np.flatnonzero(labels[0] == OUT_OF_VIEW).tolist() == [0, 1, 2, 3]


def test_a_slanted_surface_is_not_occluded_by_its_own_forward_warp():
    # Disparity growing 0.5 px per column stretches the right view; no pixel hides another.
    disparity = np.tile(10.0 + 0.5 * np.arange(48.0), (3, 1))
    labels = region_labels(disparity)
    assert not np.any(labels == OCCLUDED) and not np.any(labels == EDGE)
    assert (labels[0] == OUT_OF_VIEW).sum() == 20  # x < 10 + 0.5 x  <=>  x < 20


def test_region_labels_names_a_wrong_shape():
    with pytest.raises(ValueError, match=r"\(H, W\) disparity, got shape \(2, 3, 4\)"):
        region_labels(np.ones((2, 3, 4)))


def test_region_sums_pool_into_shares_of_pixels_and_of_bad_pixels():
    gt = step_scene()
    example = {"disparity_gt": gt, "depth_gt": 100.0 / gt, "doffs": 0.0}
    labels = region_labels(gt)
    predicted = np.where(labels == OUT_OF_VIEW, gt + 10.0, gt + 0.5)
    sums = pixel_regions.region_sums(predicted, example, np.ones(gt.shape, bool), labels)
    pooled = pixel_regions.pooled_regions([sums, sums])
    by_name = {row["region"]: row for row in pooled}
    assert [row["region"] for row in pooled] == list(pixel_regions.REGIONS)
    assert sum(row["pixel_share"] for row in pooled) == pytest.approx(1.0)
    assert by_name["out_of_view"]["pixel_share"] == pytest.approx(4 / 64)
    assert by_name["out_of_view"]["epe"] == pytest.approx(10.0)
    assert by_name["out_of_view"]["bad_3px_share"] == 1.0 and by_name["interior"]["d1_3px"] == 0
    assert by_name["occluded"]["epe"] == pytest.approx(0.5)
    assert pixel_regions.matchable_d1(pooled) == 0.0  # only out-of-view pixels erred > 3 px
    lines = pixel_regions.markdown_lines({"learned": pooled, "sgbm": pooled},
                                         (("learned", "learned"), ("sgbm", "sgbm")))
    assert "| out of view | 6.2 % | 10.00 / 100.0 % / 100 % | 10.00 / 100.0 % / 100 % |" in lines
    assert lines[-1] == ("D1-3px on the matchable pixels (interior and edges): learned 0.0 %, "
                         "sgbm 0.0 %.")


def test_region_panels_colour_the_regions_and_scale_the_errors():
    gt = step_scene()
    labels = region_labels(gt)
    mask = np.ones(gt.shape, bool)
    mask[0] = False
    example = {"disparity_gt": gt, "disparity_backbone": gt + 10.0,
               "left": np.zeros(gt.shape + (3,), np.uint8)}
    left, regions, learned, reference = report.region_panels(example, gt + 1.0, labels, mask)
    assert left.shape == regions.shape == (5, 64, 3)
    np.testing.assert_allclose(regions[1, 0], report.REGION_COLOURS[OUT_OF_VIEW])
    np.testing.assert_allclose(regions[1, 20], report.REGION_COLOURS[OCCLUDED])
    assert not regions[0].any()  # not scored: black
    np.testing.assert_allclose(learned[1:], 1.0 / report.ERROR_DISPLAY_MAX, rtol=1e-6)
    assert learned[0].max() == 0.0 and reference[1:].min() == 1.0  # 10 px clips to white


def test_error_sums_take_a_models_own_depth_where_given():
    gt = np.array([[4.0, 8.0]])
    example = {"disparity_gt": gt, "depth_gt": 100.0 / gt}
    everything = [np.ones(gt.shape, bool)]
    # A depth model's disparity of 0 (its depth was <= 0) is not a depth of f b / 1e-3 m.
    predicted_depth = np.array([[-1.0, 12.5]])
    own = pixel_regions.error_sums(np.array([[0.0, 8.0]]), example, everything, predicted_depth)
    assert own[0]["depth_abs_error"] == pytest.approx(26.0)
    derived = pixel_regions.error_sums(np.array([[5.0, 8.0]]), example, everything)
    assert derived[0]["depth_abs_error"] == pytest.approx(5.0)
    assert derived[0]["abs_error"] == pytest.approx(1.0) and derived[0]["bad_3px"] == 0


def test_a_learned_backbone_data_set_is_not_reused_after_its_weights_change(tmp_path):
    import json

    from _tiny_backbone import write_tiny_weights

    from drjax.backbones import learned
    from drjax.errors import InputError
    from drjax.experiments import _common

    weights = write_tiny_weights(tmp_path / "weights", seed=0)
    options = dict(num_examples=2, backbone="learned",
                   backbone_options={"checkpoint": str(weights)})
    # What `drjax prepare` leaves (index and metadata) and what prepare_once marks it with.
    prepared = tmp_path / "data" / "set"
    prepared.mkdir(parents=True)
    (prepared / "dataset_info.json").write_text(json.dumps({"splits": []}))
    (prepared / "metadata.json").write_text(json.dumps(
        {"backbone": "learned", "backbone_weights": learned.weights_fingerprint(str(weights))}))
    (tmp_path / "data" / _common.PREPARED_MARKER).write_text(json.dumps(
        {"options": {"source": "synthetic", **options}, "path": str(prepared)}))
    assert _common.prepare_once(tmp_path / "data", **options) == str(prepared)  # reused
    write_tiny_weights(weights, seed=1)  # other weights under the same name
    with pytest.raises(InputError, match="prepared with learned-backbone weights"):
        _common.prepare_once(tmp_path / "data", **options)
