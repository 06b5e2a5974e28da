"""The rich synthetic world: exact ground truth on its floors, seamless textures, unequal
cameras over identical geometry, the classic world untouched, and the options that reach it
(texture folder, drjax prepare --world, drjax backbone evaluate --middlebury-scale)."""

import contextlib
import hashlib
import io
import json

import numpy as np
import pytest

from drjax import cli
from drjax.data import formats, readers, synthetic, textures, world_surfaces
from drjax.errors import InputError

RICH = synthetic.SyntheticConfig(height=64, width=128, world="rich")


def _ground_truth_hash(example) -> str:
    digest = hashlib.sha256()
    for key in ("left", "right", "disparity_gt", "depth_gt", "valid"):
        digest.update(getattr(example, key).tobytes())
    return digest.hexdigest()


def test_rendered_floor_disparity_is_the_analytic_planes():
    """Where the left view sees the ground plane, d = f b / Z with Z = h / (y cos p + sin p)
    for the camera height h and pitch p (y = (v - cy) / f), to float32 rounding."""
    checked = 0
    for seed in range(12):
        rendered = world_surfaces.render_world(np.random.default_rng(seed), RICH)
        floor = rendered.label_left == rendered.world.ground
        if floor.mean() < 0.1:
            continue
        example = synthetic.synthetic_example(seed, config=RICH)
        world = rendered.world
        rows = (np.arange(RICH.height)[:, None] - (RICH.height - 1) / 2) / RICH.focal
        rows = np.broadcast_to(rows, floor.shape)
        depth = world.camera_height / (rows * np.cos(world.pitch) + np.sin(world.pitch))
        expected = RICH.focal * RICH.baseline / depth
        np.testing.assert_allclose(example.disparity_gt[floor], expected[floor], rtol=2e-5)
        assert example.valid[floor].all()
        # The check can fail: a camera pitched a tenth of a degree more is far off.
        tilted = world.camera_height / (rows * np.cos(world.pitch + 1e-3)
                                        + np.sin(world.pitch + 1e-3))
        assert np.abs(RICH.focal * RICH.baseline / tilted - expected)[floor].max() > 0.05
        checked += 1
    assert checked >= 3  # floors are common: at least 3 of 12 scenes show one over 10 %


@pytest.mark.parametrize("seed", [0, 5])
def test_warping_the_right_view_with_ground_truth_reproduces_the_left(seed):
    """Equal cameras, no noise: on non-occluded pixels the right view warped by the ground
    truth is the left view within resampling error (under 1 grey level on average; the
    highlight is the only view-dependent term), and 1.5 px off is clearly worse."""
    from test_synthetic import _non_occluded

    from drjax.warp import warp_right_to_left

    config = synthetic.SyntheticConfig(height=96, width=192, world="rich", camera_mismatch=0.0,
                                       noise_std=0.0)
    scene = synthetic.render_scene(seed, config=config)
    example = synthetic.synthetic_example(seed, config=config)
    mask = _non_occluded(scene, example.disparity_gt) & (example.valid > 0)
    assert mask.mean() > 0.3
    left = scene.left.astype(np.float32)

    def errors(disparity):
        warped, _ = warp_right_to_left(scene.right.astype(np.float32), disparity)
        return np.abs(np.asarray(warped) - left).max(axis=-1)[mask]

    good = errors(example.disparity_gt)
    assert good.mean() < 1.0 and np.percentile(good, 95) < 3.0
    assert errors(example.disparity_gt + 1.5).mean() > 2 * good.mean()


def test_disparities_span_the_range_and_stay_below_the_cap():
    maxima, minima = [], []
    for seed in range(10):
        example = synthetic.synthetic_example((9, seed), config=RICH)
        valid = example.valid > 0
        assert valid.mean() > 0.5
        maxima.append(example.disparity_gt[valid].max())
        minima.append(example.disparity_gt[valid].min())
    cap = RICH.rich_max_disparity
    assert max(maxima) <= cap * (1 + 1e-5) and RICH.max_disparity == cap
    assert max(maxima) > 0.8 * cap and min(maxima) < 0.7 * cap  # near surfaces of every reach
    assert min(minima) < 0.15 * cap  # and far ones


def test_textures_repeat_without_seams():
    """A mirrored photograph and the procedural textures are periodic: the step across a tile
    edge is no larger than the largest step between two columns (rows) inside the tile."""
    rng = np.random.default_rng(0)
    photos = textures.photographs(None)
    made = [textures.photo_texture(rng, photos, contrast=1.0)]
    made += [textures.procedural_texture(rng, kind, contrast=0.2)
             for kind in textures.PROCEDURAL_KINDS]

    def seam(image, axis):
        """(step across the tile edge, largest step inside), mean over the other axis."""
        image = np.moveaxis(image, axis, 0)
        inside = np.abs(np.diff(image, axis=0)).mean(axis=tuple(range(1, image.ndim))).max()
        return np.abs(image[0] - image[-1]).mean(), inside

    for texture in made:
        for axis in (0, 1):
            across, inside = seam(texture.levels[0], axis)
            assert across <= inside * 1.001 + 1e-6, (across, inside)
    # A photograph tiled without mirroring has a seam: the check can fail.
    raw = textures._as_rgb_float(photos[textures.SKIMAGE_PHOTOS.index("astronaut")])
    across, inside = seam(raw, 1)
    assert across > 1.5 * inside


def test_texture_lookup_does_not_depend_on_where_the_image_border_falls():
    """Rendering a crop equals cropping the render (no seam or blur at the image border), and
    a lookup crossing a tile edge (u = S) is as smooth as inside one."""
    texture = textures.photo_texture(np.random.default_rng(1), textures.photographs(None),
                                     contrast=1.0)
    size = texture.levels[0].shape[0]
    v, u = np.mgrid[0:40, 0:80].astype(np.float32)
    u, v = u * 0.7 + size - 30.0, v * 0.7 + 5.0  # magnified, straddling the tile edge
    full = textures.sample(texture, u, v, 1.0)
    crop = textures.sample(texture, u[3:30, 5:60], v[3:30, 5:60], 1.0)
    np.testing.assert_allclose(crop, full[3:30, 5:60], atol=1e-6)
    steps = np.abs(np.diff(full, axis=1)).max(axis=(0, 2))
    edge = int(np.argmin(np.abs(u[0] - size)))
    assert steps[edge - 1:edge + 1].max() <= 3 * np.median(steps) + 0.05
    # Minified (a floor far away): the mip pyramid averages, it does not alias.
    far = textures.sample(texture, u * 40.0, v * 40.0, 1.0)
    assert far.std(axis=(0, 1)).max() < 0.5 * full.std(axis=(0, 1)).max()


def test_cameras_differ_but_the_geometry_is_identical():
    same = synthetic.SyntheticConfig(height=64, width=128, world="rich", camera_mismatch=0.0,
                                     noise_std=0.0)
    unequal = synthetic.SyntheticConfig(height=64, width=128, world="rich", noise_std=0.0)
    ratios = []
    for seed in (2, 3, 4):
        a = synthetic.render_scene(seed, config=same)
        b = synthetic.render_scene(seed, config=unequal)
        np.testing.assert_array_equal(a.depth_left, b.depth_left)
        np.testing.assert_array_equal(a.depth_right, b.depth_right)
        np.testing.assert_array_equal(a.left.shape, b.left.shape)
        balance = [b.right[..., c].mean() / max(b.left[..., c].mean(), 1.0) for c in range(3)]
        equal = [a.right[..., c].mean() / max(a.left[..., c].mean(), 1.0) for c in range(3)]
        ratios.append(np.abs(np.subtract(balance, equal)).max())
        assert not np.array_equal(a.left, b.left)  # exposure, colour balance, blur
    assert max(ratios) > 0.01  # the right camera's gain and colour differ from the left's


def test_the_classic_world_renders_the_bytes_it_did():
    """Hashes computed from the renderer as committed before the rich world existed
    (`git show HEAD:drjax/data/synthetic.py`, commit 342ea46, run with this module's config),
    so every earlier config and data set reproduces."""
    small = dict(height=48, width=96)
    cases = [((3, 1), {}, "0f944a4c770e850cae2e92de6375a8485d51458a144598f694e70968892168e4"),
             (5, {"sky": True},
              "79387f4291013f7aa9bf886fefbd6b97e8f50f2cce492e76a443a0eb7f9ef1ee")]
    for seed, extra, expected in cases:
        for world in ({}, {"world": "classic"}):
            config = synthetic.SyntheticConfig(**small, **extra, **world)
            assert _ground_truth_hash(synthetic.synthetic_example(seed, config=config)) == expected


def test_a_mixed_scene_is_the_classic_or_the_rich_scene_of_its_seed():
    mixed = synthetic.SyntheticConfig(height=32, width=64, world="mixed")
    kinds = set()
    for index in range(8):
        seed = (4, index)
        rich = synthetic.is_rich(seed, mixed)
        kinds.add(rich)
        world = "rich" if rich else "classic"
        alone = synthetic.SyntheticConfig(height=32, width=64, world=world)
        assert _ground_truth_hash(synthetic.synthetic_example(seed, config=mixed)) == \
            _ground_truth_hash(synthetic.synthetic_example(seed, config=alone))
    assert kinds == {True, False}
    assert mixed.max_disparity == max(synthetic.SyntheticConfig().max_disparity, 184.0)
    with pytest.raises(ValueError, match="world must be one of"):
        synthetic.SyntheticConfig(world="lunar")


def test_a_texture_folder_without_a_readable_image_is_refused(tmp_path):
    folder = tmp_path / "textures"
    folder.mkdir()
    (folder / "notes.txt").write_text("not an image")
    (folder / "broken.png").write_bytes(b"\x89PNG not really")
    with pytest.raises(InputError, match=r"textures: texture folder holds no readable image"):
        readers.open_reader("synthetic", num_examples=2, height=32, width=64, world="rich",
                            texture_dir=str(folder))
    with pytest.raises(InputError, match="does not exist"):
        textures.photographs(str(tmp_path / "missing"))
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        code = cli.main(["prepare", "--source", "synthetic", "--world", "rich", "--texture-dir",
                         str(folder), "--data-dir", str(tmp_path / "data"), "--num-examples",
                         "2", "--height", "32", "--width", "64"])
    assert code == 2 and "texture folder holds no readable image" in err.getvalue()
    # One readable image is enough: the rich world textures with it.
    formats.write_png(folder / "wall.png",
                      np.random.default_rng(0).integers(0, 256, (40, 50, 3), dtype=np.uint8))
    reader = readers.open_reader("synthetic", num_examples=1, height=32, width=64, world="rich",
                                 texture_dir=str(folder))
    assert reader.load("synthetic-000000").left.shape == (32, 64, 3)


def test_prepare_renders_the_rich_world_and_records_it(tmp_path):
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        code = cli.main(["prepare", "--source", "synthetic", "--world", "mixed",
                         "--data-dir", str(tmp_path / "data"), "--num-examples", "3",
                         "--height", "32", "--width", "64", "--workers", "1",
                         "--num-disparities", "16", "--seed", "5"])
    assert code == 0, out.getvalue()
    metadata = json.loads(next((tmp_path / "data").rglob("metadata.json")).read_text())
    assert metadata["world"] == "mixed" and metadata["scene_options"] == {"world": "mixed"}
    from drjax.data import pipeline

    config = synthetic.SyntheticConfig(height=32, width=64, world="mixed")
    for example in pipeline.iterate_examples(tmp_path / "data", split="all"):
        index = int(str(example["id"]).rsplit("-", 1)[1])
        expected = synthetic.synthetic_example((5, index), config=config)
        np.testing.assert_array_equal(example["disparity_gt"], expected.disparity_gt)


def _toy_middlebury(root, height=32, width=64):
    rng = np.random.default_rng(0)
    scene = root / "toy"
    scene.mkdir(parents=True)
    right = rng.integers(0, 256, (height, width + 8, 3), dtype=np.uint8)
    # left(x) = right(x - 4): a disparity of 4 px everywhere.
    formats.write_png(scene / "imL.png", np.ascontiguousarray(right[:, :width]))
    formats.write_png(scene / "imR.png", np.ascontiguousarray(right[:, 4:width + 4]))
    raw = np.full((height, width), 16, np.uint8)  # 4 px at scale 4
    formats.write_png(scene / "groundtruth.png", raw)
    formats.write_png(scene / "nonocc.png", np.full((height, width), 255, np.uint8))
    (scene / "info.txt").write_text("4\n8\n")
    return root


def test_middlebury_scenes_enlarged_twice_double_their_disparities(tmp_path):
    root = _toy_middlebury(tmp_path / "mb")
    once = readers.open_reader("middlebury-v2", root=root).load("toy")
    twice = readers.open_reader("middlebury-v2", root=root, upsample=2).load("toy")
    assert twice.left.shape == (64, 128, 3) and twice.max_disparity == 2 * once.max_disparity
    np.testing.assert_allclose(twice.disparity_gt, 8.0)
    np.testing.assert_allclose(twice.depth_gt, once.depth_gt[0, 0])  # depths unchanged
    assert twice.calibration.focal == 2 * once.calibration.focal
    # The enlarged right view shifted by the doubled disparity is the enlarged left view.
    def shifted(by):
        return np.abs(twice.left[4:-4, 12:-12].astype(int)
                      - twice.right[4:-4, 12 - by:128 - 12 - by].astype(int)).mean()

    assert shifted(8) < 1.0 and shifted(7) > 10.0
    with pytest.raises(ValueError, match="upsample must be an integer >= 1"):
        readers.open_reader("middlebury-v2", root=root, upsample=0)


def test_evaluate_scores_middlebury_at_both_scales(tmp_path, monkeypatch):
    """The network is a stand-in (a constant 4 px): what is tested is that both scales are
    prepared, scored and reported, not the weights."""
    from drjax import backbones

    real = backbones.make_backbone

    def constant(left, right, calibration):
        return np.full(np.shape(left)[:2], 4.0, np.float32), np.ones(np.shape(left)[:2], bool)

    constant.max_disparity = 192.0
    monkeypatch.setattr(backbones, "make_backbone", lambda name, **kw: constant
                        if name == "learned" else real(name, **kw))
    root = _toy_middlebury(tmp_path / "mb")
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        code = cli.main(["backbone", "evaluate", "--out", str(tmp_path / "eval"),
                         "--num-examples", "3", "--height", "32", "--width", "64",
                         "--middlebury", str(root), "--middlebury-scale", "1",
                         "--middlebury-scale", "2"])
    assert code == 0, out.getvalue()
    scores = json.loads((tmp_path / "eval" / "backbone_eval.json").read_text())
    assert scores["middlebury"]["num_images"] == scores["middlebury_x2"]["num_images"] == 1
    # 4 px is right at the scenes' own size and half the truth enlarged x2.
    assert scores["middlebury"]["learned"]["epe"] == pytest.approx(0.0, abs=1e-6)
    assert scores["middlebury_x2"]["learned"]["epe"] == pytest.approx(4.0, abs=1e-6)
    assert "enlarged x2" in (tmp_path / "eval" / "backbone_eval.md").read_text()
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        code = cli.main(["backbone", "evaluate", "--out", str(tmp_path / "eval2"),
                         "--middlebury-scale", "2"])
    assert code == 2 and "--middlebury-scale only applies with --middlebury" in err.getvalue()
    assert not (tmp_path / "eval2").exists()
