"""`drjax infer`: pairing, bucketing, every output format, and bad input pair by pair."""

import os
import pathlib
import signal
import subprocess
import sys
import time

import cv2
import jax
import numpy as np
import pytest

from drjax import cli, infer, writers
from drjax.data import formats
from drjax.geometry import Calibration
from drjax.models import DepthRefiner

REPO = pathlib.Path(__file__).resolve().parents[1]
from _paths import MIDDLEBURY_V2 as MIDDLEBURY  # noqa: E402

FOCAL, BASELINE = 100.0, 0.5


def perturbed_params(model, seed=0):
    """Random parameters with a non-zero head, so the refinement is not the identity.

    Built from eval_shape shapes with NumPy: compiling model.init takes ~20 s on a busy CPU.
    """
    ones = np.ones((1, 32, 64), np.float32)
    shapes = jax.eval_shape(
        model.init, jax.random.key(seed), ones[..., None].repeat(3, -1),
        ones[..., None].repeat(3, -1), 4 * ones, np.full(1, FOCAL, np.float32),
        np.full(1, BASELINE, np.float32), np.zeros(1, np.float32), ones,
    )["params"]
    rng = np.random.default_rng(seed)

    def draw(leaf):
        fan_in = int(np.prod(leaf.shape[:-1])) if len(leaf.shape) > 1 else 100
        return (rng.standard_normal(leaf.shape) / np.sqrt(fan_in)).astype(np.float32)

    return jax.tree.map(draw, shapes)


def save_checkpoint(workdir, *, seed=0):
    """A real drjax checkpoint (smoke config) holding perturbed parameters."""
    import functools

    from drjax import checkpoints, configuration, optim, train
    from drjax.models import build_model

    config = configuration.load_config(REPO / "configs" / "smoke.py")
    model, optimizer = build_model(config.model), optim.make_optimizer(config.train)
    init = functools.partial(train.init_train_state, model, optimizer, seed=seed,
                             batch=train.example_batch(config))
    state = jax.tree.map(lambda s: np.zeros(s.shape, s.dtype), jax.eval_shape(init))
    state = state.replace(params=perturbed_params(model, seed=seed))
    checkpoints.write_config(workdir, config)
    checkpointer = checkpoints.Checkpointer(workdir, async_save=False)
    checkpointer.save(1, state, {})
    checkpointer.close()
    return workdir


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory):
    return save_checkpoint(tmp_path_factory.mktemp("ckpt"))


def write_pair(folder, name, *, height=40, width=72, shift=4, seed=0, right_width=None):
    """A textured pair with constant disparity `shift` px, its disparity as PFM."""
    folder = pathlib.Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    texture = rng.integers(0, 255, (height, width + shift, 3), dtype=np.uint8)
    texture = cv2.GaussianBlur(texture, (3, 3), 0)
    left, right = texture[:, shift:], texture[:, :width]
    if right_width is not None:
        right = right[:, :right_width]
    formats.write_png(folder / f"{name}_left.png", left)
    formats.write_png(folder / f"{name}_right.png", right)
    formats.write_pfm(folder / f"{name}_disp.pfm", np.full((height, width), shift, np.float32))
    return folder


def run_cli(*argv):
    return cli.main(["infer", *map(str, argv)])


def test_pairs_match_by_wildcard_and_report_orphans(tmp_path):
    for name in ("a", "b", "c"):
        write_pair(tmp_path, name)
    (tmp_path / "c_right.png").unlink()
    formats.write_png(tmp_path / "d_right.png", np.zeros((4, 4, 3), np.uint8))
    pairs, skipped = infer.match_pairs(
        str(tmp_path / "*_left.png"), str(tmp_path / "*_right.png"),
        disparity=str(tmp_path / "*_disp.pfm"),
    )
    assert [(p.stem, p.right.name, p.disparity.name) for p in pairs] == [
        ("a_left", "a_right.png", "a_disp.pfm"), ("b_left", "b_right.png", "b_disp.pfm")]
    assert [s.name for s in skipped] == ["c_left", "d_right"]
    assert "left image without its right image" in skipped[0].reason
    assert "c_left.png" in skipped[0].reason


def test_scene_folders_name_the_outputs(tmp_path):
    for scene in ("cones", "teddy"):
        (tmp_path / scene).mkdir()
        for side in ("imL", "imR"):
            formats.write_png(tmp_path / scene / f"{side}.png", np.zeros((4, 4, 3), np.uint8))
    pairs, skipped = infer.match_pairs(str(tmp_path / "*/imL.png"), str(tmp_path / "*/imR.png"))
    assert [p.stem for p in pairs] == ["cones", "teddy"] and not skipped
    assert pairs[1].right == tmp_path / "teddy" / "imR.png"


def test_bucket_sizes_are_few_and_tight():
    sizes = range(100, 1300)
    buckets = {infer.bucket_size(n, multiple=8) for n in sizes}
    assert len(buckets) <= 20  # instead of 1200 compilations
    for n in sizes:
        b = infer.bucket_size(n, multiple=8)
        assert b >= n and b % 8 == 0 and b <= 1.26 * n + 8
    assert infer.bucket_size(375, multiple=8) == 384


def test_bucketed_batch_matches_unpadded_network():
    model = DepthRefiner(features=(8, 16), extra_inputs=("backbone_valid",))
    params = perturbed_params(model)
    refiner = infer.BatchRefiner(model, params, batch_size=3)
    assert refiner.batch_size % len(jax.local_devices()) == 0
    rng = np.random.default_rng(1)
    camera = infer.CameraInfo(Calibration(FOCAL, BASELINE))
    pairs = []
    for i, (h, w) in enumerate([(37, 70), (40, 66)]):  # both pad to the 40 x 72 bucket
        disparity = rng.uniform(2, 8, (h, w)).astype(np.float32)
        pairs.append(infer.PreparedPair(
            f"p{i}", rng.integers(0, 255, (h, w, 3), dtype=np.uint8),
            rng.integers(0, 255, (h, w, 3), dtype=np.uint8), disparity,
            (rng.uniform(size=(h, w)) > 0.3).astype(np.uint8), camera))
    results = refiner(pairs)
    apply = jax.jit(model.apply)
    for pair, (depth, backbone_depth) in zip(pairs, results, strict=True):
        h, w = pair.left.shape[:2]
        direct = apply(
            {"params": params}, pair.left[None] / 255.0, pair.right[None] / 255.0,
            pair.disparity[None], np.full(1, FOCAL), np.full(1, BASELINE), np.zeros(1),
            backbone_valid=pair.backbone_valid[None].astype(np.float32),
        )
        assert depth.shape == (h, w)
        np.testing.assert_allclose(backbone_depth, FOCAL * BASELINE / pair.disparity, rtol=1e-5)
        reference = np.asarray(direct["depth"][0])
        assert np.abs(reference - backbone_depth).max() > 0.1  # not the identity
        # Away from the padded bottom/right border the receptive field sees no padding.
        np.testing.assert_allclose(depth[: h - 12, : w - 12], reference[: h - 12, : w - 12],
                                   rtol=1e-4)


def test_cli_writes_every_format_and_skips_bad_pairs(tmp_path, checkpoint, capsys):
    inputs = tmp_path / "in"
    write_pair(inputs, "good", seed=1)
    write_pair(inputs, "mismatch", right_width=64)
    write_pair(inputs, "broken")
    (inputs / "broken_left.png").write_bytes((inputs / "broken_left.png").read_bytes()[:100])
    write_pair(inputs, "wrongdisp")
    formats.write_pfm(inputs / "wrongdisp_disp.pfm", np.ones((8, 8), np.float32))
    write_pair(inputs, "alone")
    (inputs / "alone_right.png").unlink()
    out = tmp_path / "out"
    rc = run_cli("--checkpoint", checkpoint, "--left", inputs / "*_left.png",
                 "--right", inputs / "*_right.png", "--disparity", inputs / "*_disp.pfm",
                 "--focal", FOCAL, "--baseline", BASELINE, "--out", out, "--save-backbone")
    err = capsys.readouterr().err
    assert rc == 1
    for stem, problem in [("mismatch", "size"), ("broken", "truncated"),
                          ("wrongdisp", "disparity is 8x8"), ("alone", "without its right")]:
        assert f"skipped {stem}_left: " in err
        assert problem in err.split(f"skipped {stem}_left: ")[1].splitlines()[0]
    names = sorted(p.name for p in out.iterdir())
    assert names == sorted(f"good_left{s}" for s in
                           [".npy", ".png", ".pfm", ".ply", "_preview.png", ".backbone.npy"])
    depth, backbone = np.load(out / "good_left.npy"), np.load(out / "good_left.backbone.npy")
    np.testing.assert_allclose(backbone, FOCAL * BASELINE / 4, rtol=1e-5)
    assert depth.dtype == np.float32 and depth.shape == (40, 72) and np.all(depth > 0)
    assert np.abs(depth - backbone).max() > 0.01  # the network changed something
    png = cv2.imread(str(out / "good_left.png"), cv2.IMREAD_UNCHANGED)
    np.testing.assert_array_equal(png, writers.depth_to_png16(depth))
    np.testing.assert_array_equal(formats.read_pfm(out / "good_left.pfm"), depth)
    assert b"element vertex 2880" in (out / "good_left.ply").read_bytes()[:300]


def test_fail_fast_stops_with_one_line_naming_the_file(tmp_path, checkpoint, capsys):
    write_pair(tmp_path, "a", right_width=60)
    rc = run_cli("--checkpoint", checkpoint, "--left", tmp_path / "*_left.png", "--right",
                 tmp_path / "*_right.png", "--disparity", tmp_path / "*_disp.pfm", "--focal",
                 FOCAL, "--baseline", BASELINE, "--out", tmp_path / "out", "--fail-fast")
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1
    assert (err[0].startswith("drjax infer: error: ") and "a_left.png" in err[0]
            and "60x40" in err[0])
    assert list((tmp_path / "out").iterdir()) == []


def test_calibration_files_unicode_paths_and_bad_calibration(tmp_path, checkpoint, capsys):
    inputs = tmp_path / "Bilder ü 深度"
    write_pair(inputs, "x")
    kitti = inputs / "calib_cam_to_cam.txt"
    kitti.write_text("P_rect_02: 100 0 36 50 0 100 20 0 0 0 1 0\n"
                     "P_rect_03: 100 0 36 0 0 100 20 0 0 0 1 0\n")
    out = tmp_path / "Ausgabe mit Leerzeichen"
    rc = run_cli("--checkpoint", checkpoint, "--left", inputs / "*_left.png", "--right",
                 inputs / "*_right.png", "--disparity", inputs / "*_disp.pfm", "--calib", kitti,
                 "--out", out, "--format", "npy")
    assert rc == 0
    np.testing.assert_allclose(np.load(out / "x_left.npy").mean(), 100 * 0.5 / 4, rtol=0.5)
    middlebury = inputs / "mb" / "calib.txt"
    middlebury.parent.mkdir()
    middlebury.write_text("cam0=[100 0 30; 0 100 18; 0 0 1]\ncam1=[100 0 32; 0 100 18; 0 0 1]\n"
                          "doffs=2\nbaseline=500\nwidth=72\nheight=40\nndisp=16\n")
    rc = run_cli("--checkpoint", checkpoint, "--left", inputs / "*_left.png", "--right",
                 inputs / "*_right.png", "--disparity", inputs / "*_disp.pfm", "--calib",
                 middlebury, "--out", out, "--format", "npy", "--save-backbone")
    assert rc == 0  # baseline in mm, depth = b f / (d + doffs) = 0.5 * 100 / (4 + 2)
    np.testing.assert_allclose(np.load(out / "x_left.backbone.npy"), 0.5 * 100 / 6, rtol=1e-5)
    middlebury.write_text(middlebury.read_text().replace("width=72", "width=144"))
    rc = run_cli("--checkpoint", checkpoint, "--left", inputs / "*_left.png", "--right",
                 inputs / "*_right.png", "--calib", middlebury.parent / "*.txt", "--out", out)
    assert rc == 1 and ("calibration is for 144x40 images, the pair is 72x40"
                        in capsys.readouterr().err)
    rc = run_cli("--checkpoint", checkpoint, "--left", inputs / "*_left.png", "--right",
                 inputs / "*_right.png", "--calib", inputs / "nowhere.txt", "--out", out)
    assert rc == 2 and "nowhere.txt: file not found" in capsys.readouterr().err
    bad = inputs / "calib.txt"
    bad.write_text("cam0=[100 0 36; 0 100 20; 0 0 1]\ncam1=[100 0 36; 0 100 20; 0 0 1]\n"
                   "doffs=0\nwidth=72\n")  # no baseline
    rc = run_cli("--checkpoint", checkpoint, "--left", inputs / "*_left.png", "--right",
                 inputs / "*_right.png", "--calib", bad, "--out", out)
    err = capsys.readouterr().err
    assert rc == 2 and "calib.txt" in err and "'baseline' is missing" in err


def test_output_folder_that_cannot_be_created(tmp_path, checkpoint, capsys):
    write_pair(tmp_path, "a")
    blocker = tmp_path / "a file"
    blocker.write_text("not a folder")
    rc = run_cli("--checkpoint", checkpoint, "--left", tmp_path / "*_left.png", "--right",
                 tmp_path / "*_right.png", "--focal", FOCAL, "--baseline", BASELINE,
                 "--out", blocker / "out")
    err = capsys.readouterr().err
    assert rc == 2 and "output folder is not writable" in err and "a file/out" in err


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only folders")
def test_read_only_output_folder(tmp_path, checkpoint, capsys):
    write_pair(tmp_path, "a")
    out = tmp_path / "ro"
    out.mkdir(mode=0o555)
    rc = run_cli("--checkpoint", checkpoint, "--left", tmp_path / "*_left.png", "--right",
                 tmp_path / "*_right.png", "--focal", FOCAL, "--baseline", BASELINE, "--out", out)
    assert rc == 2 and "output folder is not writable" in capsys.readouterr().err


@pytest.mark.skipif(not (MIDDLEBURY / "tsukuba" / "imL.png").exists(),
                    reason="shared Middlebury scenes not present")
def test_middlebury_scene_with_sgbm_writes_every_format(tmp_path, checkpoint):
    out = tmp_path / "out"
    rc = run_cli("--checkpoint", checkpoint, "--left", MIDDLEBURY / "tsuk*" / "imL.png",
                 "--right", MIDDLEBURY / "tsuk*" / "imR.png", "--backbone", "sgbm",
                 "--focal", 720, "--baseline", 0.54, "--max-disparity", 16, "--out", out)
    assert rc == 0
    assert sorted(p.name for p in out.iterdir()) == sorted(
        f"tsukuba{s}" for s in [".npy", ".png", ".pfm", ".ply", "_preview.png"])
    depth = np.load(out / "tsukuba.npy")
    assert depth.shape == (288, 384) and np.isfinite(depth).all() and (depth > 0).mean() > 0.99
    # SGBM disparities of 5-15 px at f b = 389 m px: depths of roughly 25-80 m.
    assert 15 < np.median(depth) < 120
    preview = cv2.imread(str(out / "tsukuba_preview.png"))
    assert preview.shape == (288, 768, 3)


def _check_complete(path):
    """Raises unless `path` is a whole output file of a 48 x 96 pair."""
    name = path.name
    if name.endswith("_preview.png"):
        assert cv2.imread(str(path)).shape == (48, 192, 3)
    elif name.endswith(".npy"):
        assert np.load(path).shape == (48, 96)
    elif name.endswith(".png"):
        assert cv2.imread(str(path), cv2.IMREAD_UNCHANGED).shape == (48, 96)
    elif name.endswith(".pfm"):
        assert formats.read_pfm(path).shape == (48, 96)
    elif name.endswith(".ply"):
        header, body = path.read_bytes().split(b"end_header\n")
        assert len(body) == 15 * int(header.split(b"element vertex ")[1].split(b"\n")[0])
    else:
        raise AssertionError(f"unexpected output {name}")


def test_sigkill_mid_run_then_rerun_completes(tmp_path, checkpoint):
    inputs = tmp_path / "in"
    stems = [f"p{i:02d}" for i in range(24)]
    for i, stem in enumerate(stems):
        write_pair(inputs, stem, height=48, width=96, seed=i)
    out = tmp_path / "out"
    argv = [sys.executable, "-m", "drjax", "infer", "--checkpoint", str(checkpoint), "--left",
            str(inputs / "*_left.png"), "--right", str(inputs / "*_right.png"),
            "--backbone", "sgbm", "--max-disparity", "16", "--focal", str(FOCAL),
            "--baseline", str(BASELINE), "--out", str(out), "--batch-size", "4"]
    process = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 60
    while time.time() < deadline and not (out.exists() and any(out.glob("*_preview.png"))):
        time.sleep(0.005)
    process.send_signal(signal.SIGKILL)
    process.wait()
    finished = {p.name[: -len("_preview.png")] for p in out.glob("*_preview.png")}
    assert 0 < len(finished) < len(stems), "the kill should land mid-run"
    for path in out.iterdir():  # every file under a final name is complete
        if not path.name.startswith("."):
            _check_complete(path)
    result = subprocess.run(argv + ["--skip-existing"], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    assert f"kept {len(finished)} finished earlier" in result.stdout
    names = sorted(p.name for p in out.iterdir())
    assert names == sorted(f"{s}_left{x}" for s in stems
                           for x in [".npy", ".png", ".pfm", ".ply", "_preview.png"])
    for path in out.iterdir():
        _check_complete(path)


def test_disparity_files_in_every_format(tmp_path):
    disparity = np.array([[0.0, 1.5], [20.25, 64.0]], np.float32)
    np.save(tmp_path / "d.npy", disparity)
    formats.write_kitti_disparity(tmp_path / "d.png", disparity)
    formats.write_pfm(tmp_path / "d.pfm", disparity)
    for suffix in ("npy", "png", "pfm"):
        np.testing.assert_array_equal(infer.read_disparity(tmp_path / f"d.{suffix}"), disparity)
    (tmp_path / "d.tiff").write_bytes(b"II*")
    with pytest.raises(ValueError, match="d.tiff: unsupported disparity file type"):
        infer.read_disparity(tmp_path / "d.tiff")
    np.save(tmp_path / "zero.npy", np.zeros((2, 2), np.float32))
    with pytest.raises(ValueError, match="zero.npy: disparity has no positive finite value"):
        infer.read_disparity(tmp_path / "zero.npy")


def test_character_classes_and_empty_globs(tmp_path):
    for name in ("a1", "a2", "b1"):
        write_pair(tmp_path, name, height=8, width=8)
    pairs, _ = infer.match_pairs(str(tmp_path / "a[12]_left.png"),
                                 str(tmp_path / "a[!3]_right.png"))
    assert [p.stem for p in pairs] == ["a1_left", "a2_left"]
    with pytest.raises(ValueError, match="no left image files match"):
        infer.match_pairs(str(tmp_path / "nothing*/x.png"), str(tmp_path / "*_right.png"))


def _infer_args(checkpoint, **overrides):
    import argparse

    values = dict(checkpoint=str(checkpoint), backbone=None, backbone_checkpoint=None,
                  disparity=None, max_disparity=None)
    values.update(overrides)
    return argparse.Namespace(**values)


def _record(workdir, name, checkpoint=None):
    import json

    from drjax import checkpoints

    (pathlib.Path(workdir) / checkpoints.BACKBONE_RECORD_NAME).write_text(json.dumps(
        {"name": name, "checkpoint": checkpoint, "max_disparity": 32.0}))


def test_infer_uses_the_recorded_learned_backbone_and_warns_once_on_another(tmp_path):
    from _tiny_backbone import write_tiny_weights

    from drjax.backbones.learned import LearnedBackbone
    from drjax.commands.infer import choose_backbone

    weights = write_tiny_weights(tmp_path / "weights")
    workdir = save_checkpoint(tmp_path / "ckpt")
    _record(workdir, "learned", str(weights))
    warnings = []
    backbone = choose_backbone(_infer_args(workdir), warn=warnings.append)
    assert isinstance(backbone, LearnedBackbone) and backbone.checkpoint == str(weights)
    assert warnings == []  # the recorded backbone: nothing to warn about

    assert choose_backbone(_infer_args(workdir, backbone="sgbm"), warn=warnings.append) is None
    assert len(warnings) == 1
    assert "'learned'" in warnings[0] and "'sgbm'" in warnings[0] and str(workdir) in warnings[0]

    other = write_tiny_weights(tmp_path / "other", seed=1)
    choose_backbone(_infer_args(workdir, backbone="learned", backbone_checkpoint=str(other)),
                    warn=warnings.append)
    assert len(warnings) == 2 and str(other) in warnings[1] and str(weights) in warnings[1]


def test_infer_without_a_record_defaults_to_sgbm_and_rejects_bad_backbone_flags(tmp_path, capsys):
    from drjax.commands.infer import choose_backbone

    workdir = save_checkpoint(tmp_path / "ckpt")
    warnings = []
    assert choose_backbone(_infer_args(workdir), warn=warnings.append) is None  # SGBM per pair
    assert warnings == []
    with pytest.raises(ValueError, match="--backbone-checkpoint only applies"):
        choose_backbone(_infer_args(workdir, backbone="sgbm", backbone_checkpoint="w"))
    with pytest.raises(SystemExit) as exited:
        cli.main(["infer", "--checkpoint", str(workdir), "--left", "a", "--right", "b",
                  "--focal", "1", "--baseline", "1", "--out", str(tmp_path / "o"),
                  "--backbone", "psmnet"])
    assert exited.value.code == 2
    assert "invalid choice: 'psmnet'" in capsys.readouterr().err


def test_infer_on_the_learned_backbone_writes_depth(tmp_path, checkpoint):
    from _tiny_backbone import write_tiny_weights

    weights = write_tiny_weights(tmp_path / "weights")
    write_pair(tmp_path / "in", "p", height=40, width=72)
    code = cli.main(["infer", "--checkpoint", str(checkpoint), "--left",
                     str(tmp_path / "in" / "*_left.png"), "--right",
                     str(tmp_path / "in" / "*_right.png"), "--focal", str(FOCAL), "--baseline",
                     str(BASELINE), "--out", str(tmp_path / "out"), "--format", "npy",
                     "--backbone", "learned", "--backbone-checkpoint", str(weights)])
    assert code == 0
    depth = np.load(next((tmp_path / "out").glob("*.npy")))
    assert depth.shape == (40, 72) and np.isfinite(depth).all() and (depth > 0).all()


def test_infer_with_the_shipped_refiner_needs_no_training(tmp_path, capsys):
    from drjax import loading
    from drjax.models import pretrained

    model, _, config = loading.load_for_inference(pretrained.SHIPPED)
    assert model.features == tuple(config.model.features) and model.mode == "multiplicative"
    assert loading.read_backbone_record(pretrained.SHIPPED)["name"] == "learned"
    write_pair(tmp_path / "in", "p", height=64, width=128, shift=6)
    code = cli.main(["infer", "--checkpoint", "shipped", "--left",
                     str(tmp_path / "in" / "*_left.png"), "--right",
                     str(tmp_path / "in" / "*_right.png"), "--focal", str(FOCAL), "--baseline",
                     str(BASELINE), "--out", str(tmp_path / "out"), "--format", "npy",
                     "--save-backbone"])
    assert code == 0
    assert "warning" not in capsys.readouterr().err  # the recorded backbone: the shipped one
    depth = np.load(tmp_path / "out" / "p_left.npy")
    backbone = np.load(tmp_path / "out" / "p_left.backbone.npy")
    assert depth.shape == (64, 128) and np.isfinite(depth).all() and (depth > 0).all()
    assert not np.allclose(depth, backbone)  # the pretrained network changes the depth
