"""drjax.evaluate on in-memory examples with a tiny DepthRefiner."""

import csv
import io
import json

import jax
import numpy as np
import pytest

from drjax import evaluate
from drjax.errors import InputError
from drjax.models import DepthRefiner

FOCAL, BASELINE = 50.0, 0.5  # f*b = 25 m px: disparities 0.5-10 px cover 2.5-50 m


def make_example(seed, *, height=16, width=32, max_disparity=12.0, fold=0):
    rng = np.random.default_rng(seed)
    disparity_gt = rng.uniform(0.5, 10.0, (height, width)).astype(np.float32)
    noise = rng.normal(0.0, 1.0, (height, width)).astype(np.float32)
    disparity_backbone = np.maximum(disparity_gt + noise, 0.25).astype(np.float32)
    valid = np.ones((height, width), np.uint8)
    valid[0] = 0
    return {
        "id": f"pair{seed}",
        "fold": np.int64(fold),
        "left": rng.integers(0, 256, (height, width, 3), dtype=np.uint8),
        "right": rng.integers(0, 256, (height, width, 3), dtype=np.uint8),
        "disparity_backbone": disparity_backbone,
        "backbone_valid": np.ones((height, width), np.uint8),
        "disparity_gt": disparity_gt,
        "depth_gt": (FOCAL * BASELINE / disparity_gt).astype(np.float32),
        "valid": valid,
        "focal": np.float32(FOCAL),
        "baseline": np.float32(BASELINE),
        "doffs": np.float32(0.0),
        "max_disparity": np.float32(max_disparity),
    }


@pytest.fixture(scope="module")
def model_and_params():
    model = DepthRefiner(features=(4,))  # one level: the evaluation is under test, not the U-Net
    example = make_example(0)
    params = model.init(
        jax.random.key(0), example["left"][None] / 255.0, example["right"][None] / 255.0,
        example["disparity_backbone"][None], np.array([FOCAL]), np.array([BASELINE]),
    )["params"]
    return model, params


def with_head_bias(params, bias):
    """Parameters whose residual is `bias` everywhere: refined depth = (1 + bias) * Z_a."""
    params = jax.tree_util.tree_map(lambda x: x, params)
    head = dict(params["UNet_0"]["residual_head"])
    head["bias"] = np.full_like(head["bias"], bias)
    unet = dict(params["UNet_0"])
    unet["residual_head"] = head
    return {**params, "UNet_0": unet}


def numpy_reference(example, depth, disparity, mask):
    depth_gt, disparity_gt = example["depth_gt"][mask], example["disparity_gt"][mask]
    error = np.abs(disparity[mask] - disparity_gt)
    return {
        "depth_error": np.abs(depth[mask] - depth_gt).mean(),
        "epe": error.mean(),
        "d1_1px": (error > 1).mean(),
        "d1_3px": (error > 3).mean(),
        "kitti_d1": ((error > 3) & (error > 0.05 * disparity_gt)).mean(),
    }


def test_image_metrics_on_known_numbers():
    disparity_gt = np.full((1, 4), 10.0)
    disparity = np.array([[10.0, 12.0, 14.0, 10.5]])  # errors 0, 2, 4, 0.5
    depth_gt = 100.0 / disparity_gt
    values = evaluate.image_metrics(depth=100.0 / disparity, disparity=disparity,
                                    depth_gt=depth_gt, disparity_gt=disparity_gt,
                                    mask=np.ones((1, 4), bool))
    assert float(values["epe"]) == pytest.approx(1.625)
    assert float(values["d1_1px"]) == pytest.approx(0.5)
    assert float(values["d1_3px"]) == pytest.approx(0.25)
    assert float(values["kitti_d1"]) == pytest.approx(0.25)
    expected_depth = np.mean(np.abs(100.0 / disparity - 10.0))
    assert float(values["depth_error"]) == pytest.approx(expected_depth, rel=1e-5)


def test_untrained_model_is_the_identity(model_and_params):
    model, params = model_and_params
    result = evaluate.evaluate(model, params, [make_example(1), make_example(2)], progress=False)
    assert result.summary["num_images"] == 2
    assert result.summary["protocol"] == {"max_depth": 100.0, "max_disparity": 12.0}
    for name in evaluate.METRIC_NAMES:
        assert result.summary["refined"][name] == pytest.approx(result.summary["backbone"][name])
    assert result.summary["backbone"]["epe"] > 0.5  # the noise of the fake backbone


def test_refined_metrics_match_a_numpy_reference(model_and_params):
    model, params = model_and_params
    bias = 0.1
    examples = [make_example(3), make_example(4)]
    result = evaluate.evaluate(model, with_head_bias(params, bias), examples, max_depth=30.0,
                               max_disparity=9.0, progress=False)
    per_image = []
    for example in examples:
        depth_backbone = FOCAL * BASELINE / example["disparity_backbone"]
        depth = (1 + bias) * depth_backbone
        mask = ((example["valid"] > 0) & (example["depth_gt"] <= 30.0)
                & (example["disparity_gt"] < 9.0))
        per_image.append((numpy_reference(example, depth, FOCAL * BASELINE / depth, mask),
                          numpy_reference(example, depth_backbone,
                                          example["disparity_backbone"], mask), mask.sum()))
    for name in evaluate.METRIC_NAMES:
        refined = np.mean([ref[name] for ref, _, _ in per_image])
        backbone = np.mean([ref[name] for _, ref, _ in per_image])
        assert result.summary["refined"][name] == pytest.approx(refined, rel=1e-4, abs=1e-6)
        assert result.summary["backbone"][name] == pytest.approx(backbone, rel=1e-4, abs=1e-6)
    assert [row["num_pixels"] for row in result.rows] == [int(n) for _, _, n in per_image]
    assert result.summary["protocol"] == {"max_depth": 30.0, "max_disparity": 9.0}


def test_images_without_counted_pixels_are_left_out(model_and_params):
    model, params = model_and_params
    empty = make_example(5)
    empty["valid"][:] = 0
    result = evaluate.evaluate(model, params, [make_example(6), empty], progress=False)
    assert result.summary["num_images"] == 1
    assert [row["num_pixels"] for row in result.rows][1] == 0
    with pytest.raises(InputError, match="no image has a pixel"):
        evaluate.evaluate(model, params, [empty], progress=False)


def test_per_image_max_disparity_is_recorded(model_and_params):
    model, params = model_and_params
    examples = [make_example(7, max_disparity=5.0), make_example(8, max_disparity=11.0)]
    result = evaluate.evaluate(model, params, examples, progress=False)
    assert result.summary["protocol"]["max_disparity"] == [5.0, 11.0]
    assert result.rows[0]["num_pixels"] < result.rows[1]["num_pixels"]


def test_missing_feature_is_named(model_and_params):
    model, params = model_and_params
    example = make_example(9)
    del example["depth_gt"]
    with pytest.raises(InputError, match=r"pair9.*depth_gt"):
        evaluate.evaluate(model, params, [example], progress=False)


def test_write_evaluation_files(model_and_params, tmp_path):
    model, params = model_and_params
    result = evaluate.evaluate(model, with_head_bias(params, -0.05),
                               [make_example(10), make_example(11)], progress=False)
    paths = evaluate.write_evaluation(result, tmp_path, label="SGBM")
    summary = json.loads(paths["metrics"].read_text())
    assert set(summary) == {"backbone", "refined", "num_images", "protocol"}
    assert set(summary["refined"]) == set(evaluate.METRIC_NAMES)
    assert set(summary["protocol"]) == {"max_depth", "max_disparity"}
    assert 0.0 <= summary["refined"]["d1_1px"] <= 1.0
    rows = list(csv.DictReader(io.StringIO(paths["per_image"].read_text())))
    assert [row["id"] for row in rows] == ["pair10", "pair11"]
    assert float(rows[0]["refined_epe"]) == pytest.approx(result.rows[0]["refined_epe"])
    table = paths["table"].read_text()
    assert "| SGBM |" in table and "D1-1px with DR" in table and "D1-1px w/o DR" in table
    depth_cell = evaluate.format_value("depth_error", summary["refined"]["depth_error"])
    assert depth_cell in table
    assert sorted(p.name for p in tmp_path.iterdir()) == ["metrics.json", "per_image.csv",
                                                          "regions.json", "table.md"]
    regions = json.loads(paths["regions"].read_text())
    assert [part["region"] for part in regions["refined"]] == ["interior", "edge", "occluded",
                                                               "out_of_view"]
    assert sum(part["pixel_share"] for part in regions["backbone"]) == pytest.approx(1.0)
    assert "| region | share of pixels | w/o DR | with DR |" in table


def test_markdown_table_with_spread_and_percent():
    summary = {"backbone": dict.fromkeys(evaluate.METRIC_NAMES, 0.5),
               "refined": dict.fromkeys(evaluate.METRIC_NAMES, 0.25)}
    std = {"backbone": dict.fromkeys(evaluate.METRIC_NAMES, 0.01),
           "refined": dict.fromkeys(evaluate.METRIC_NAMES, 0.02)}
    table = evaluate.markdown_table({"X": summary}, {"X": std})
    row = table.strip().splitlines()[-1]
    assert row.startswith("| X | 0.250 ± 0.020 | 0.500 ± 0.010 |")
    assert "25.0 ± 2.0 %" in row and "50.0 ± 1.0 %" in row
    assert "Depth error (m) -50.0 %" in evaluate.change_line(summary)


def test_clamped_backbone_caps_depth_and_keeps_disparity_consistent():
    example = make_example(12)
    example["disparity_backbone"][0, :4] = 0.1  # 250 m
    prediction = evaluate.clamped_backbone(example, max_input_depth=100.0)
    assert prediction["depth_backbone"][0, 0] == pytest.approx(250.0, rel=1e-5)
    assert prediction["depth"][0, 0] == pytest.approx(100.0)
    assert prediction["disparity"][0, 0] == pytest.approx(0.25, rel=1e-5)
    near = example["disparity_backbone"] > 1.0
    np.testing.assert_allclose(prediction["disparity"][near],
                               example["disparity_backbone"][near], rtol=1e-5)
    result = evaluate.evaluate_predictions([(example, prediction)], progress=False)
    assert result.summary["refined"]["epe"] <= result.summary["backbone"]["epe"]
