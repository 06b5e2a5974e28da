"""docs/YOUR_BACKBONE.md end to end: a foreign network's disparities on tiny files in the exact
KITTI 2015, SceneFlow and Middlebury 2014 layouts, through the commands of
examples/your_backbone.sh (prepare -> train from the shipped refiner -> kfold -> eval -> infer),
and examples/your_backbone.py (a backbone as Python). The commands are read from the script and
must appear in the guide, so guide, script and code cannot drift apart."""

import json
import pathlib
import re
import shlex
import shutil

import cv2
import numpy as np
import pytest

from drjax.backbones.files import FilesBackbone, rescale_disparity
from drjax.cli import main
from drjax.data import formats, pipeline
from drjax.errors import InputError

REPO = pathlib.Path(__file__).resolve().parents[1]
SCRIPT = REPO / "examples" / "your_backbone.sh"
GUIDE = REPO / "docs" / "YOUR_BACKBONE.md"
H, W = 48, 96
FOCAL, BASELINE = 100.0, 0.5  # KITTI and Middlebury files: f b = 50, depths 4 to 25 m
# Every command runs tiny: batch 4 (one per test device) of 32x64 crops, no held-out scoring
# inside training.
TINY = ("--config.train.batch_size=4 --config.data.crop_size=(32,64) --config.train.log_every=1 "
        "--config.train.warmup_steps=1 --config.train.checkpoint_every=2 "
        "--config.eval.max_examples=0")


# --- scenes and a stand-in foreign network --------------------------------------------------------


def _scene(seed, d_range):
    """(left, right, disparity): a tilted background, two nearer boxes; left(x) = right(x - d)."""
    rng = np.random.default_rng(seed)
    lo, hi = d_range
    rows = np.linspace(lo, lo + 0.3 * (hi - lo), H, dtype=np.float32)[:, None]
    disparity = np.repeat(rows, W, axis=1)  # varies top to bottom: an upside-down map shows
    for _ in range(2):
        y, x = rng.integers(0, H - 16), rng.integers(8, W - 32)
        disparity[y:y + 16, x:x + 24] = rng.uniform(0.6 * hi, hi)
    texture = cv2.GaussianBlur(rng.uniform(0, 255, (H, W + 64, 3)).astype(np.float32), (0, 0), 1.2)
    right = np.clip(texture[:, 32:32 + W], 0, 255).astype(np.uint8)
    xs = (np.arange(W, dtype=np.float32)[None, :] - disparity + 32).astype(np.float32)
    ys = np.repeat(np.arange(H, dtype=np.float32)[:, None], W, axis=1)
    left = np.clip(cv2.remap(texture, xs, ys, cv2.INTER_LINEAR), 0, 255).astype(np.uint8)
    return left, right, disparity


def foreign_network(disparity, seed):
    """A stand-in for the user's network: the truth off by a smooth bias up to 1.5 px, 3 % of
    pixels without an estimate (0)."""
    rng = np.random.default_rng(seed)
    x = np.arange(W)[None, :] / W
    estimate = disparity + 0.75 + 0.75 * np.sin(2 * np.pi * x + rng.uniform(0, 6))
    estimate[rng.random((H, W)) < 0.03] = 0
    return estimate.astype(np.float32)


def _kitti(root, disp):
    """KITTI 2015: training/{image_2,image_3}/NNNNNN_1{0,1}.png, disp_occ_0/NNNNNN_10.png (sparse
    uint16, value / 256), calib_cam_to_cam/NNNNNN.txt; testing/ without ground truth."""
    calib = (f"P_rect_02: {FOCAL} 0 48 0 0 {FOCAL} 24 0 0 0 1 0\n"
             f"P_rect_03: {FOCAL} 0 48 {-FOCAL * BASELINE} 0 {FOCAL} 24 0 0 0 1 0\n")
    for split, count in (("training", 8), ("testing", 2)):
        for name in ("image_2", "image_3", "calib_cam_to_cam"):
            (root / split / name).mkdir(parents=True)
        (disp / split).mkdir(parents=True)
        for i in range(count):
            frame = f"{i:06d}"
            left, right, truth = _scene(100 * (split == "testing") + i, (2.0, 12.0))
            for t in ("10", "11"):  # _11 is the next frame: KITTI ships it, drjax skips it
                formats.write_png(root / split / "image_2" / f"{frame}_{t}.png", left)
                formats.write_png(root / split / "image_3" / f"{frame}_{t}.png", right)
            (root / split / "calib_cam_to_cam" / f"{frame}.txt").write_text(calib)
            formats.write_kitti_disparity(disp / split / f"{frame}_10.png",
                                          foreign_network(truth, i))
            if split == "training":  # LiDAR-like: about a third of the pixels known
                sparse = np.where(np.random.default_rng(i).random((H, W)) < 0.35, truth, 0)
                (root / split / "disp_occ_0").mkdir(exist_ok=True)
                formats.write_kitti_disparity(root / split / "disp_occ_0" / f"{frame}_10.png",
                                              sparse)


def _sceneflow(root, disp):
    """FlyingThings3D: frames_cleanpass/TRAIN/A/000N/{left,right}/000F.png and
    disparity/TRAIN/A/000N/left/000F.pfm; two sequences with the same frame numbers."""
    for sequence in ("0000", "0001"):
        for frame in ("0006", "0007"):
            base = pathlib.Path("TRAIN", "A", sequence)
            left, right, truth = _scene(int(sequence + frame), (12.0, 30.0))
            for side, image in (("left", left), ("right", right)):
                (root / "frames_cleanpass" / base / side).mkdir(parents=True, exist_ok=True)
                formats.write_png(root / "frames_cleanpass" / base / side / f"{frame}.png", image)
            (root / "disparity" / base / "left").mkdir(parents=True, exist_ok=True)
            formats.write_pfm(root / "disparity" / base / "left" / f"{frame}.pfm", truth)
            out = disp / "frames_cleanpass" / base / "left"
            out.mkdir(parents=True, exist_ok=True)
            formats.write_pfm(out / f"{frame}.pfm", foreign_network(truth, int(frame)))


def _middlebury(root, disp):
    """Middlebury 2014 (MiddEval3): trainingQ/<Scene>/{im0,im1}.png, calib.txt, disp0GT.pfm
    (inf = unknown)."""
    (disp / "trainingQ").mkdir(parents=True)
    for i, scene in enumerate(("Adirondack", "Motorcycle", "Piano", "Playtable")):
        folder = root / "trainingQ" / scene
        folder.mkdir(parents=True)
        left, right, truth = _scene(50 + i, (2.0, 12.0))
        formats.write_png(folder / "im0.png", left)
        formats.write_png(folder / "im1.png", right)
        (folder / "calib.txt").write_text(
            f"cam0=[{FOCAL} 0 48; 0 {FOCAL} 24; 0 0 1]\ncam1=[{FOCAL} 0 48; 0 {FOCAL} 24; 0 0 1]\n"
            f"doffs=0\nbaseline={1000 * BASELINE}\nwidth={W}\nheight={H}\nndisp=32\n")
        gt = truth.copy()
        gt[:3] = np.inf
        formats.write_pfm(folder / "disp0GT.pfm", gt)
        formats.write_pfm(disp / "trainingQ" / f"{scene}.pfm", foreign_network(truth, i))


@pytest.fixture(scope="module", autouse=True)
def _cv2_without_threads():
    """This module runs many commands in one process, and `drjax prepare` forks its workers:
    OpenCV's thread pool, once started by an earlier command (or by the scenes drawn here),
    hangs them. One command per process, as on the command line, never meets it."""
    threads = cv2.getNumThreads()
    cv2.setNumThreads(1)
    yield
    cv2.setNumThreads(threads)


@pytest.fixture(scope="module")
def files(tmp_path_factory, _cv2_without_threads):
    """A working folder laid out as the guide's commands expect (they use relative paths)."""
    top = tmp_path_factory.mktemp("yours")
    _kitti(top / "data_scene_flow", top / "my_net" / "kitti")
    _sceneflow(top / "flyingthings3d", top / "my_net" / "sceneflow")
    _middlebury(top / "MiddEval3", top / "my_net" / "middlebury")
    (top / "configs").symlink_to(REPO / "configs")
    return top


# --- the script's commands ------------------------------------------------------------------------


def script_commands(text):
    """The drjax command lines of a shell script (continuations joined), in order."""
    joined = re.sub(r"\\\n\s*", " ", text)
    return [line.strip() for line in joined.splitlines() if line.strip().startswith("drjax ")]


def expand(command, variables):
    """$VAR and "$VAR" as bash expands them for these commands (unquoted $EXTRA splits)."""
    return shlex.split(re.sub(r"\$\{?(\w+)\}?", lambda m: variables[m.group(1)], command))


def guide_block(heading):
    """The first ```bash block after `heading` in the guide."""
    text = GUIDE.read_text()
    return text[text.index(heading):].split("```bash\n", 1)[1].split("```", 1)[0]


def test_the_guide_shows_the_script_s_commands():
    guide = " ".join(GUIDE.read_text().split())
    commands = script_commands(SCRIPT.read_text())
    assert [c.split()[1] for c in commands] == ["prepare", "train", "kfold", "eval", "infer"]
    for command in commands:
        assert " ".join(command.split()) in guide, f"not in {GUIDE.name}: {command}"
    assert script_commands(guide_block("## The worked sequence")) == commands


def _tiny(argv):
    """A guide command made tiny: a few training steps on small crops, at the KITTI config's
    rate (the rate schedule is compiled in: the same one reuses the compiled train step)."""
    if argv[0] == "train":
        return [*argv, "--config.train.steps=2", "--config.train.learning_rate=2e-5",
                *TINY.split()]
    return argv


def test_the_worked_sequence_runs_on_each_layout(files, capsys, monkeypatch):
    monkeypatch.chdir(files)
    variables = {"KITTI": "data_scene_flow", "DISP": "my_net/kitti", "OUT": "runs/your_backbone",
                 "CONFIGS": "configs", "FOLDS": "2", "STEPS": "2", "TRAIN_STEPS": "2",
                 "MAX_DISPARITY": "32", "EXTRA": TINY}
    for command in script_commands(SCRIPT.read_text()):
        argv = expand(command, variables)[1:]
        capsys.readouterr()
        assert main(argv) == 0, command
        printed = capsys.readouterr().out
        if argv[0] == "prepare":
            assert re.search(r"kitti2015 in data_scene_flow: 8 examples \(train 6, test 2; 2 "
                             r"folds\); backbone files: 8 disparity files matched in "
                             r"my_net/kitti/training \(8 \.png\)", printed), printed
    out = files / "runs" / "your_backbone"
    info = pipeline.dataset_info(out / "data")
    assert info["backbone"] == "files" and info["max_disparity"] == 32.0
    example = next(pipeline.iterate_examples(str(out / "data"), split="all"))
    assert re.fullmatch(r"\d{6}_10", example["id"]) and 0.2 < example["valid"].mean() < 0.5
    report = json.loads((out / "kfold" / "kfold.json").read_text())
    assert report["num_folds"] == 2 and report["num_images"] == 6
    assert report["fine_tuning"]["pretrained"] == "shipped"
    assert set(report["std"]["refined"]) >= {"depth_error", "epe"}
    assert "± " in (out / "kfold" / "kfold.md").read_text()
    capsys.readouterr()
    assert main(["kfold", "--checkpoint", "shipped", "--data-dir", str(out / "data"), "--split",
                 "train", "--folds", "10", "--out", str(out / "kfold10")]) == 2
    assert "--folds 10: split 'train' has examples in 2 folds; prepare the data set with " \
        "--num-folds 10" in capsys.readouterr().err
    metrics = json.loads((out / "eval" / "metrics.json").read_text())
    assert metrics["num_images"] == 2 and metrics["backbone"]["depth_error"] > 0
    depth = np.load(out / "depth" / "000000_10.npy")
    assert depth.shape == (H, W) and np.isfinite(depth).all() and 2 < np.median(depth) < 30

    # SceneFlow and Middlebury 2014: the guide's commands as they are (made tiny).
    for command in script_commands(guide_block("### SceneFlow and Middlebury")):
        assert main(_tiny(shlex.split(command)[1:])) == 0, command
    runs = files / "runs"
    ids = {e["id"] for e in pipeline.iterate_examples(str(runs / "sf-data"), split="all")}
    assert "frames_cleanpass/TRAIN/A/0001/left/0007" in ids and len(ids) == 4
    ids = {e["id"] for e in pipeline.iterate_examples(str(runs / "mb-data"), split="all")}
    assert ids == {"trainingQ/Adirondack", "trainingQ/Motorcycle", "trainingQ/Piano",
                   "trainingQ/Playtable"}
    assert (runs / "sceneflow" / "config.json").is_file()
    assert json.loads((runs / "mb-eval" / "metrics.json").read_text())["num_images"] == 1
    assert sorted(p.name for p in (runs / "mb-depth").glob("*.npy")) == [
        "Adirondack.npy", "Motorcycle.npy", "Piano.npy", "Playtable.npy"]


def test_a_backbone_as_python(files, capsys, monkeypatch):
    monkeypatch.chdir(files)
    monkeypatch.syspath_prepend(str(REPO / "examples"))
    import your_backbone

    assert your_backbone.main(["--kitti", "data_scene_flow"]) == 0
    assert "8 examples (train 6, test 2; 10 folds)" in capsys.readouterr().out
    out = files / "runs" / "your_backbone_py"
    info = pipeline.dataset_info(out / "data")
    assert info["backbone"] == "my_network" and info["max_disparity"] == 32.0
    example = next(pipeline.iterate_examples(str(out / "data"), split="all"))
    left, right, truth = _scene(int(example["id"][:6]), (2.0, 12.0))
    matched = example["backbone_valid"] > 0
    # the block matcher finds the scene's disparity on most pixels it matched
    assert np.mean(np.abs(example["disparity_backbone"] - truth)[matched] < 1.5) > 0.6
    assert sorted(p.name for p in (out / "depth").glob("*.npy")) == ["000000_10.npy",
                                                                      "000001_10.npy"]


# --- bad input: one clear error, nothing written --------------------------------------------------


def _prepare(files, disp, target, *extra):
    return main(["prepare", "--source", "kitti2015", "--root", str(files / "data_scene_flow"),
                 "--backbone",
                 "files", "--backbone-dir", str(disp), "--max-disparity", "32",
                 "--data-dir", str(target), "--workers", "1", *extra])


def _one_error(capsys):
    err = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert len(err) == 1, err
    return err[0]


def test_missing_extra_and_mis_sized_files_are_named(files, tmp_path, capsys):
    disp = tmp_path / "disp"
    shutil.copytree(files / "my_net" / "kitti" / "training", disp)
    target = tmp_path / "data"
    (disp / "000003_10.png").rename(tmp_path / "000003_10.png")
    assert _prepare(files, disp, target) == 2
    line = _one_error(capsys)
    assert "no disparity file for 1 of 8 examples; example '000003_10' expects" in line
    assert f"{disp}/000003_10{{.npy|.pfm|.png}}" in line
    (tmp_path / "000003_10.png").rename(disp / "000003_10.png")
    np.save(disp / "000099_10.npy", np.ones((H, W), np.float32))
    assert _prepare(files, disp, target) == 2
    assert "1 disparity file(s) belong to no example of the source, first 000099_10.npy" in (
        _one_error(capsys))
    (disp / "000099_10.npy").unlink()
    truth = formats.read_kitti_disparity(disp / "000000_10.png")[0]
    half = cv2.resize(truth, (W // 2, H // 2), interpolation=cv2.INTER_NEAREST) / 2
    formats.write_kitti_disparity(disp / "000000_10.png", half)
    assert _prepare(files, disp, target) == 2
    line = _one_error(capsys)
    assert "000000_10.png: disparity map is 48x24 but the image is 96x48 (W x H)" in line
    assert "example '000000_10'" in line and "--disparity-scale auto" in line
    assert not target.exists() and not [p for p in tmp_path.iterdir() if "incomplete" in p.name]
    assert _prepare(files, disp, target, "--disparity-scale", "auto") == 0
    capsys.readouterr()
    example = next(e for e in pipeline.iterate_examples(str(target), split="all")
                   if e["id"] == "000000_10")
    inside = example["backbone_valid"][2:-2, 2:-2] > 0
    error = np.abs(example["disparity_backbone"] - truth)[2:-2, 2:-2][inside]
    assert np.median(error) < 0.3  # rescaled: the values doubled with the width
    formats.write_png(disp / "000000_10.png", np.full((H, W), 9, np.uint8))
    assert _prepare(files, disp, tmp_path / "other") == 2
    line = _one_error(capsys)
    assert "example '000000_10'" in line and "is an 8-bit image, expected a 16-bit" in line
    assert not (tmp_path / "other").exists()


def test_an_upside_down_pfm_is_named_and_read_with_the_flag(tmp_path):
    left, right, truth = _scene(7, (2.0, 12.0))
    formats.write_pfm(tmp_path / "a.pfm", np.flipud(truth))  # written top row first
    backbone = FilesBackbone(tmp_path, max_disparity=32)
    with pytest.raises(InputError, match=r"a\.pfm: example 'a': this PFM looks upside down.*"
                                         r"--pfm-rows top-down"):
        backbone(left, right, example_id="a")
    disparity, _ = FilesBackbone(tmp_path, max_disparity=32, pfm_rows="top-down")(
        left, right, example_id="a")
    np.testing.assert_allclose(disparity, truth, atol=1e-5)
    formats.write_pfm(tmp_path / "a.pfm", truth)
    np.testing.assert_allclose(backbone(left, right, example_id="a")[0], truth, atol=1e-5)


def test_ids_ending_alike_need_whole_id_file_names(tmp_path):
    (tmp_path / "x").mkdir()
    np.save(tmp_path / "0006.npy", np.ones((H, W), np.float32))
    backbone = FilesBackbone(tmp_path)
    with pytest.raises(InputError, match="examples 'a/left/0006' and 'b/left/0006' both find"):
        backbone.match(["a/left/0006", "b/left/0006"])
    assert backbone.match(["a/left/0006"]) == {"a/left/0006": tmp_path / "0006.npy"}


def test_rescale_scales_values_with_the_width():
    small = np.full((24, 48), 5.0, np.float32)
    small[0, 0] = 0
    big = rescale_disparity(small, (48, 96))
    assert big.shape == (48, 96) and np.allclose(big[10:, 10:], 10.0)
    assert big[0, 0] == 0
    with pytest.raises(ValueError, match="other aspect ratio"):
        rescale_disparity(small, (48, 60))


def test_from_callable_takes_a_network_s_output_as_it_comes():
    from drjax.backbones.custom import from_callable
    from drjax.geometry import Calibration

    left, right, truth = _scene(3, (2.0, 12.0))
    seen = []

    def with_calibration(left, right, calibration):
        seen.append(calibration)
        out = truth.copy()
        out[0, :4] = np.inf  # no estimate
        return out[None], np.ones((H, W))  # (1, H, W) as a network returns, and a valid mask

    backbone = from_callable(with_calibration, max_disparity=64)
    disparity, valid = backbone(left, right, Calibration(FOCAL, BASELINE))
    assert seen == [Calibration(FOCAL, BASELINE)] and backbone.__name__ == "with_calibration"
    assert valid[0, :4].sum() == 0 and valid.sum() == H * W - 4
    np.testing.assert_array_equal(disparity[1:], truth[1:])
    assert np.isfinite(disparity).all() and backbone.max_disparity == 64.0
    half = from_callable(lambda a, b: truth[::2, ::2], max_disparity=64)
    with pytest.raises(ValueError, match=r"returned a disparity of \(24, 48\) for an image of "
                                         r"\(48, 96\)"):
        half(left, right)
    with pytest.raises(InputError, match="NaN"):
        from_callable(lambda a, b: np.full((H, W), np.nan), max_disparity=64)(left, right)
