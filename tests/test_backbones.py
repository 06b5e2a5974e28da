"""Backbones: SGBM with padding and filling, disparities from files, the plug-in protocol."""

import numpy as np
import pytest

from drjax.backbones import MIN_DISPARITY, fill_invalid_along_rows, make_backbone, run_backbone
from drjax.backbones.files import FilesBackbone
from drjax.backbones.sgbm import SGBMBackbone
from drjax.data import formats, synthetic
from drjax.data.example import StereoExample
from drjax.errors import InputError
from drjax.geometry import Calibration

CALIB = Calibration(720.0, 0.54)
SCENE = synthetic.SyntheticConfig(height=96, width=192, focal=300.0, noise_std=1.0)


def test_fill_takes_the_smaller_neighbour_and_floors_empty_rows():
    disparity = np.array([[0, 5, 0, 0, 3, 0], [9, 9, 9, 9, 9, 9], [1, 1, 1, 1, 1, 1]], np.float32)
    valid = np.array([[0, 1, 0, 0, 1, 0], [1, 0, 0, 0, 0, 1], [0, 0, 0, 0, 0, 0]], bool)
    disparity[1, 5] = 4.0
    filled = fill_invalid_along_rows(disparity, valid)
    np.testing.assert_array_equal(filled[0], [5, 5, 3, 3, 3, 3])
    np.testing.assert_array_equal(filled[1], [9, 4, 4, 4, 4, 4])
    np.testing.assert_array_equal(filled[2], [MIN_DISPARITY] * 6)
    # NaN and negative values count as holes even when flagged valid.
    bad = np.array([[np.nan, 2.0, -1.0, 0.1]], np.float32)
    out = fill_invalid_along_rows(bad, np.ones_like(bad, bool))
    np.testing.assert_array_equal(out, [[2.0, 2.0, 0.5, 0.5]])


def test_sgbm_on_the_synthetic_world():
    ex = synthetic.synthetic_example(1, config=SCENE)
    backbone = SGBMBackbone(num_disparities=64)
    disparity, valid = run_backbone(backbone, ex)
    assert backbone.max_disparity == 64.0
    assert disparity.dtype == np.float32 and valid.dtype == np.uint8
    assert disparity.min() >= MIN_DISPARITY
    assert valid.mean() > 0.6
    # Padding the left border: the left third is matched too (unpadded SGBM leaves 64 columns,
    # a third of this image, invalid).
    assert valid[:, :64].mean() > 0.4
    error = np.abs(disparity - ex.disparity_gt)[valid > 0]
    assert np.median(error) < 0.5
    np.testing.assert_array_equal(
        disparity[valid > 0], backbone.raw(ex.left, ex.right)[0][valid > 0]
    )


def test_sgbm_parameters_are_checked():
    with pytest.raises(ValueError, match="multiple of 16"):
        SGBMBackbone(num_disparities=100)
    with pytest.raises(ValueError, match="block_size"):
        SGBMBackbone(block_size=4)
    with pytest.raises(ValueError, match="same|one size"):
        SGBMBackbone()(np.zeros((8, 8, 3), np.uint8), np.zeros((8, 9, 3), np.uint8))
    with pytest.raises(ValueError, match="unknown backbone"):
        make_backbone("raft")


def _example(name, shape=(6, 8)):
    image = np.zeros(shape + (3,), np.uint8)
    return StereoExample(id=name, left=image, right=image, calibration=CALIB)


def test_files_backbone_reads_npy_pfm_and_kitti_png_by_name(tmp_path):
    truth = np.linspace(1.0, 40.0, 48, dtype=np.float32).reshape(6, 8)
    np.save(tmp_path / "a.npy", truth)
    formats.write_pfm(tmp_path / "b.pfm", truth, little_endian=False)
    formats.write_kitti_disparity(tmp_path / "c.png", truth)
    backbone = make_backbone("files", backbone_dir=tmp_path, max_disparity=64)
    assert backbone.max_disparity == 64.0
    for name, tolerance in (("a", 0), ("b", 0), ("scene/c", 1 / 512)):
        disparity, valid = run_backbone(backbone, _example(name))
        np.testing.assert_allclose(disparity, truth, atol=tolerance)
        assert valid.all()


def test_files_backbone_fills_zero_and_inf_and_refuses_nan_and_negative(tmp_path):
    values = np.full((6, 8), 7.0, np.float32)
    values[0, 0], values[2, 5] = 0.0, np.inf
    np.save(tmp_path / "x.npy", values)
    disparity, valid = run_backbone(FilesBackbone(tmp_path), _example("x"))
    assert valid.sum() == 48 - 2 and valid[0, 0] == valid[2, 5] == 0
    np.testing.assert_array_equal(disparity, np.full((6, 8), 7.0))
    for bad, message in [(np.nan, "1 NaN pixel"), (-2.0, "1 negative pixel")]:
        values[1, 3] = bad
        np.save(tmp_path / "x.npy", values)
        with pytest.raises(InputError, match=rf"x\.npy: disparity has {message}"):
            run_backbone(FilesBackbone(tmp_path), _example("x"))


def test_files_backbone_errors_name_the_file_and_problem(tmp_path):
    backbone = FilesBackbone(tmp_path)
    with pytest.raises(InputError, match=r"no disparity file for example 'missing'.*missing\.npy"):
        run_backbone(backbone, _example("missing"))
    np.save(tmp_path / "small.npy", np.ones((3, 4), np.float32))
    with pytest.raises(InputError, match=r"small\.npy: disparity map is 4x3 but the image is 8x6"):
        run_backbone(backbone, _example("small"))
    with pytest.raises(InputError, match="does not exist"):
        FilesBackbone(tmp_path / "nope")
    with pytest.raises(ValueError, match="--backbone-dir"):
        make_backbone("files")


def test_a_user_backbone_plugs_in_and_its_output_is_checked():
    class Constant:
        max_disparity = 10.0

        def __init__(self, value):
            self.value = value

        def __call__(self, left, right, calibration):
            shape = left.shape[:2]
            return np.full(shape, self.value, np.float32), np.ones(shape, np.uint8)

    disparity, _ = run_backbone(Constant(2.0), _example("u"))
    assert disparity.mean() == 2.0
    with pytest.raises(ValueError, match="not > 0 everywhere"):
        run_backbone(Constant(0.0), _example("u"))
