"""Data-set readers on tiny files written in each exact layout, and on the shared scenes."""

import pathlib

import numpy as np
import pytest
from _paths import MIDDLEBURY_V2  # noqa: E402

from drjax.data import formats
from drjax.data.example import StereoExample
from drjax.data.readers import open_reader
from drjax.errors import ConfigError, InputError
from drjax.geometry import Calibration

H, W = 6, 8


def _images(rng=None):
    rng = rng or np.random.default_rng(0)
    return rng.integers(0, 256, (H, W, 3), dtype=np.uint8), rng.integers(
        0, 256, (H, W, 3), dtype=np.uint8
    )


def _disparity():
    return np.linspace(1.0, 30.0, H * W, dtype=np.float32).reshape(H, W)


# --- the four shared Middlebury 2001/2003 scenes -------------------------------------------------


@pytest.mark.skipif(not MIDDLEBURY_V2.is_dir(), reason="shared Middlebury scenes not present")
def test_shared_middlebury_v2_scenes_load_with_known_ranges():
    reader = open_reader("middlebury-v2", root=MIDDLEBURY_V2)
    assert reader.ids() == ["cones", "teddy", "tsukuba", "venus"]
    expected = {
        "tsukuba": ((288, 384), 15),
        "venus": ((383, 434), 19),
        "teddy": ((375, 450), 59),
        "cones": ((375, 450), 59),
    }
    for scene, (shape, max_disparity) in expected.items():
        ex = reader.load(scene)
        assert ex.shape == shape and ex.max_disparity == max_disparity
        assert ex.calibration == Calibration(720.0, 0.54)
        d = ex.disparity_gt[ex.valid > 0]
        assert 0.6 * max_disparity < d.max() <= max_disparity + 1, scene
        assert d.min() > 0 and ex.valid.mean() > 0.75
        np.testing.assert_allclose(ex.depth_gt[ex.valid > 0] * d, 720 * 0.54, rtol=1e-5)
    tsukuba = reader.load("tsukuba")
    # groundtruth.png / 16: tsukuba's disparities are whole pixels, 5 to 14.
    values = set(np.unique(tsukuba.disparity_gt[tsukuba.valid > 0]).tolist())
    assert values <= set(range(5, 15)) and {5.0, 14.0} <= values
    nonocc = open_reader("middlebury-v2", root=MIDDLEBURY_V2, mask="nonocc").load("cones")
    assert nonocc.valid.sum() < reader.load("cones").valid.sum()


def test_middlebury_v2_layout(tmp_path):
    scene = tmp_path / "toy"
    scene.mkdir()
    left, right = _images()
    formats.write_png(scene / "imL.png", left)
    formats.write_png(scene / "imR.png", right)
    raw = np.zeros((H, W), np.uint8)
    raw[2:, :] = 40  # 10 px at scale 4; the top rows unknown
    formats.write_png(scene / "groundtruth.png", raw)
    formats.write_png(scene / "nonocc.png", np.full((H, W), 255, np.uint8))
    (scene / "info.txt").write_text("4\n12\n")
    ex = open_reader("middlebury-v2", root=tmp_path, focal=500.0, baseline=0.1).load("toy")
    np.testing.assert_array_equal(ex.left, left)
    assert ex.max_disparity == 12 and ex.calibration == Calibration(500.0, 0.1)
    np.testing.assert_array_equal(ex.valid[:2], 0)
    np.testing.assert_allclose(ex.disparity_gt[2:], 10.0)
    np.testing.assert_allclose(ex.depth_gt[2:], 500 * 0.1 / 10.0)
    (scene / "info.txt").write_text("four\n")
    with pytest.raises(InputError, match=r"info\.txt: info.txt must hold two numbers"):
        open_reader("middlebury-v2", root=tmp_path).load("toy")


# --- Middlebury 2014 ------------------------------------------------------------------------------


def _middlebury2014_scene(folder: pathlib.Path, *, width=W, height=H):
    folder.mkdir(parents=True)
    left, right = _images()
    formats.write_png(folder / "im0.png", left)
    formats.write_png(folder / "im1.png", right)
    disparity = _disparity()
    disparity[0, 0] = np.inf  # unknown
    formats.write_pfm(folder / "disp0GT.pfm", disparity, little_endian=True)
    mask = np.full((H, W), 255, np.uint8)
    mask[1, :] = 128  # occluded
    formats.write_png(folder / "mask0nocc.png", mask)
    (folder / "calib.txt").write_text(
        "cam0=[1000 0 3; 0 1000 2; 0 0 1]\ncam1=[1000 0 5.5; 0 1000 2; 0 0 1]\ndoffs=2.5\n"
        f"baseline=200\nwidth={width}\nheight={height}\nndisp=40\nisint=0\nvmin=1\nvmax=30\n"
        "dyavg=0\ndymax=0\n"
    )
    return disparity


def test_middlebury2014_layout(tmp_path):
    disparity = _middlebury2014_scene(tmp_path / "trainingQ" / "Toy")
    reader = open_reader("middlebury2014", root=tmp_path)
    assert reader.ids() == ["trainingQ/Toy"]
    ex = reader.load("trainingQ/Toy")
    assert ex.calibration == Calibration(1000.0, 0.2, 2.5) and ex.max_disparity == 40
    assert ex.valid[0, 0] == 0 and ex.disparity_gt[0, 0] == 0 and ex.depth_gt[0, 0] == 0
    known = ex.valid > 0
    assert known.sum() == H * W - 1
    # depth = baseline f / (d + doffs), baseline in metres.
    np.testing.assert_allclose(ex.depth_gt[known], 0.2 * 1000 / (disparity[known] + 2.5), rtol=1e-6)
    nonocc = open_reader("middlebury2014", root=tmp_path, mask="nonocc").load("trainingQ/Toy")
    assert nonocc.valid[1].sum() == 0 and nonocc.valid.sum() == H * W - 1 - W


def test_middlebury2014_size_disagreeing_with_calib(tmp_path):
    _middlebury2014_scene(tmp_path / "Toy", width=W + 1)
    with pytest.raises(InputError, match=r"calib\.txt: calib.txt says 9x6 but im0.png is 8x6"):
        open_reader("middlebury2014", root=tmp_path).load("Toy")


# --- KITTI 2015 -----------------------------------------------------------------------------------


def _kitti(tmp_path, calib_text=None):
    from test_formats import KITTI_CALIB

    base = tmp_path / "training"
    for folder in ("image_2", "image_3", "disp_occ_0", "calib_cam_to_cam"):
        (base / folder).mkdir(parents=True)
    left, right = _images()
    formats.write_png(base / "image_2" / "000000_10.png", left)
    formats.write_png(base / "image_3" / "000000_10.png", right)
    raw = np.zeros((H, W), np.uint16)
    raw[3:, :] = 256 * 20 + 64  # 20.25 px
    formats.write_png(base / "disp_occ_0" / "000000_10.png", raw)
    (base / "calib_cam_to_cam" / "000000.txt").write_text(calib_text or KITTI_CALIB)
    return left


def test_kitti2015_layout(tmp_path):
    left = _kitti(tmp_path)
    reader = open_reader("kitti2015", root=tmp_path)
    assert reader.ids() == ["000000_10"]
    ex = reader.load("000000_10")
    np.testing.assert_array_equal(ex.left, left)
    assert ex.calibration.focal == pytest.approx(721.5377)
    assert ex.calibration.baseline == pytest.approx(0.53272, abs=1e-4)
    np.testing.assert_array_equal(ex.valid[:3], 0)
    np.testing.assert_allclose(ex.disparity_gt[3:], 20.25)
    np.testing.assert_allclose(ex.depth_gt[3:], ex.calibration.focal_baseline / 20.25, rtol=1e-6)


def test_kitti2015_calib_missing_field(tmp_path):
    from test_formats import KITTI_CALIB

    _kitti(tmp_path, KITTI_CALIB.replace("P_rect_02", "P_rect_2x"))
    with pytest.raises(InputError, match=r"000000\.txt: calibration field 'P_rect_02' is missing"):
        open_reader("kitti2015", root=tmp_path).load("000000_10")


# --- SceneFlow ------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "relative, focal",
    [("TRAIN/A/0000", 1050.0), ("15mm_focallength/scene_forwards/fast", 450.0)],
)
def test_sceneflow_layouts(tmp_path, relative, focal):
    left, right = _images()
    frames = tmp_path / "frames_cleanpass" / relative
    disp_dir = tmp_path / "disparity" / relative / "left"
    for side, image in (("left", left), ("right", right)):
        (frames / side).mkdir(parents=True)
        formats.write_png(frames / side / "0006.png", image)
    disp_dir.mkdir(parents=True)
    formats.write_pfm(disp_dir / "0006.pfm", _disparity(), little_endian=False)
    reader = open_reader("sceneflow", root=tmp_path)
    (example_id,) = reader.ids()
    assert example_id == f"frames_cleanpass/{relative}/left/0006"
    ex = reader.load(example_id)
    np.testing.assert_array_equal(ex.right, right)
    assert ex.calibration == Calibration(focal, 1.0)
    np.testing.assert_allclose(ex.disparity_gt, _disparity())
    np.testing.assert_allclose(ex.depth_gt, focal / _disparity(), rtol=1e-6)


# --- a plain folder -------------------------------------------------------------------------------


def _folder(root: pathlib.Path, count=2, right_shape=(H, W, 3)):
    (root / "left").mkdir(parents=True)
    (root / "right").mkdir()
    rng = np.random.default_rng(3)
    for i in range(count):
        formats.write_png(
            root / "left" / f"pair {i}.png", rng.integers(0, 256, (H, W, 3), dtype=np.uint8)
        )
        formats.write_png(
            root / "right" / f"pair {i}.png", rng.integers(0, 256, right_shape, dtype=np.uint8)
        )


def test_folder_with_globs_unicode_paths_and_flags(tmp_path):
    root = tmp_path / "my pairs ü"
    _folder(root)
    reader = open_reader("folder", root=root, focal=700.0, baseline=0.3)
    assert reader.ids() == ["left/pair 0", "left/pair 1"]
    ex = reader.load("left/pair 1")
    assert ex.calibration == Calibration(700.0, 0.3) and ex.valid.sum() == 0  # no ground truth
    assert ex.disparity_gt.shape == (H, W)


def test_folder_with_list_file_calib_file_and_ground_truth(tmp_path):
    from test_formats import MIDDLEBURY_CALIB

    _folder(tmp_path)
    gt = _disparity()
    gt[0, :2] = [np.nan, -3.0]  # a network's "no value": unknown, not an error
    np.save(tmp_path / "gt0.npy", gt)
    (tmp_path / "pairs.txt").write_text(
        "# left right disparity\nleft/pair 0.png\tright/pair 0.png\tgt0.npy\n"
    )
    (tmp_path / "calib.txt").write_text(MIDDLEBURY_CALIB)
    reader = open_reader("folder", root=tmp_path, list_file="pairs.txt", calib="calib.txt")
    ex = reader.load(reader.ids()[0])
    assert ex.calibration.baseline == pytest.approx(0.176252)
    np.testing.assert_array_equal(ex.valid[0, :2], 0)
    assert np.isfinite(ex.depth_gt).all() and (ex.depth_gt >= 0).all()
    np.testing.assert_allclose(ex.disparity_gt[1:], gt[1:])


def test_folder_bad_inputs_name_the_file(tmp_path):
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(InputError, match=r"empty: no stereo pairs found.*is the folder empty"):
        open_reader("folder", root=empty, focal=1.0, baseline=1.0).ids()
    mismatch = tmp_path / "mismatch"
    _folder(mismatch, right_shape=(H, W + 2, 3))
    with pytest.raises(
        InputError, match=r"pair 0\.png: left/right size mismatch: left 8x6, right 10x6"
    ):
        open_reader("folder", root=mismatch, focal=1.0, baseline=1.0).load("left/pair 0")
    with pytest.raises(ConfigError, match="needs --focal and --baseline, or --calib"):
        open_reader("folder", root=mismatch).load("left/pair 0")
    with pytest.raises(ConfigError, match="focal must be positive"):
        open_reader("folder", root=mismatch, focal=-5.0, baseline=1.0).load("left/pair 0")
    uneven = tmp_path / "uneven"
    _folder(uneven)
    (uneven / "right" / "pair 1.png").unlink()
    with pytest.raises(InputError, match="2 left images .* but 1 right images"):
        open_reader("folder", root=uneven, focal=1.0, baseline=1.0).ids()
    gray = tmp_path / "gray"
    _folder(gray)
    formats.write_png(gray / "left" / "pair 0.png", np.zeros((H, W), np.uint8))
    with pytest.raises(InputError, match=r"pair 0\.png: is a grayscale image, expected RGB"):
        open_reader("folder", root=gray, focal=1.0, baseline=1.0).load("left/pair 0")
    with pytest.raises(ConfigError, match="needs --root"):
        open_reader("kitti2015")
    with pytest.raises(ConfigError, match="does not take option"):
        open_reader("middlebury2014", root=tmp_path, focal=3.0)


def test_example_check_refuses_nan_and_negative_ground_truth():
    left, right = _images()
    bad = _disparity()
    bad[2, 2] = np.nan
    example = StereoExample(
        "x", left, right, Calibration(1.0, 1.0), disparity_gt=bad, source="a.pfm"
    )
    with pytest.raises(InputError, match=r"a\.pfm: disparity_gt contains NaN or inf"):
        example.check()
    bad[2, 2] = -1.0
    with pytest.raises(InputError, match="disparity_gt contains negative values"):
        example.check()
    with pytest.raises(InputError, match=r"valid has shape \(2, 2\)"):
        StereoExample("x", left, right, Calibration(1.0, 1.0), valid=np.ones((2, 2))).check()
