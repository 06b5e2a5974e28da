"""`drjax export`: the serialised function reproduces live inference and loads without drjax."""

import json
import pathlib
import subprocess
import sys

import jax
import numpy as np
import pytest
from _tiny_backbone import TINY_MODEL, write_tiny_weights
from test_infer import save_checkpoint

from drjax import cli, export
from drjax.loading import load_for_inference

REPO = pathlib.Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def artifact(tmp_path_factory):
    root = tmp_path_factory.mktemp("export")
    checkpoint = save_checkpoint(root / "ckpt", seed=3)
    out = root / "refiner.jax"
    assert cli.main(["export", "--checkpoint", str(checkpoint), "--out", str(out)]) == 0
    return checkpoint, out


@pytest.fixture(scope="module")
def backbone_artifact(artifact, tmp_path_factory):
    checkpoint, _ = artifact
    root = tmp_path_factory.mktemp("export_backbone")
    weights = write_tiny_weights(root / "weights", seed=1)
    out = root / "pair_to_depth.jax"
    assert cli.main(["export", "--checkpoint", str(checkpoint), "--out", str(out),
                     "--platforms", "cpu", "--with-backbone",
                     "--backbone-checkpoint", str(weights)]) == 0
    return checkpoint, weights, out


def _pair_inputs(batch, height, width, seed=0):
    """A textured uint8 pair (the right view shifted by 6 px) and per-image calibration."""
    rng = np.random.default_rng(seed)
    texture = rng.integers(0, 256, (batch, height, width + 6, 3), dtype=np.uint8)
    return dict(left=texture[:, :, 6:], right=np.ascontiguousarray(texture[:, :, :-6]),
                focal=np.linspace(500, 800, batch).astype(np.float32),
                baseline=np.full(batch, 0.3, np.float32),
                doffs=np.linspace(0, 2, batch).astype(np.float32))


def _live_backbone_then_refiner(checkpoint, weights, inputs):
    """What drjax infer does with the learned backbone: LearnedBackbone per pair, then the
    refiner on the pair scaled to [0, 1]."""
    from drjax.backbones import make_backbone

    backbone = make_backbone("learned", checkpoint=weights)
    pairs = [backbone(left, right) for left, right in zip(inputs["left"], inputs["right"],
                                                          strict=True)]
    disparity = np.stack([d for d, _ in pairs])
    valid = np.stack([v for _, v in pairs]).astype(np.float32)
    model, params, _ = load_for_inference(checkpoint)
    depth = jax.jit(model.apply)(
        {"params": params}, inputs["left"] / np.float32(255), inputs["right"] / np.float32(255),
        disparity, inputs["focal"], inputs["baseline"], inputs["doffs"],
        backbone_valid=valid)["depth"]
    return np.asarray(depth), disparity, valid


def _inputs(batch, height, width, seed=0):
    rng = np.random.default_rng(seed)
    return dict(
        left=rng.uniform(0, 1, (batch, height, width, 3)).astype(np.float32),
        right=rng.uniform(0, 1, (batch, height, width, 3)).astype(np.float32),
        disparity=rng.uniform(1, 30, (batch, height, width)).astype(np.float32),
        focal=np.linspace(500, 800, batch).astype(np.float32),
        baseline=np.full(batch, 0.3, np.float32),
        doffs=np.linspace(0, 2, batch).astype(np.float32),
        backbone_valid=(rng.uniform(size=(batch, height, width)) > 0.2).astype(np.float32),
    )


def _new_size(multiple):
    # Sizes the export never saw; odd ones when the export takes any size.
    return tuple(-(-n // multiple) * multiple for n in (37, 53))


def test_manifest_describes_the_function(artifact):
    _, out = artifact
    manifest = json.loads(export.manifest_path(out).read_text())
    assert manifest["input_order"] == list(export.INPUT_NAMES)
    assert manifest["includes_backbone"] is False and "backbone" not in manifest
    assert manifest["platforms"] == ["cpu", "cuda", "tpu"]
    assert manifest["model"]["features"] == [8, 16]
    assert manifest["size_multiple"] in (1, 2)
    assert "metres" in manifest["output"]


def test_exported_function_matches_live_inference_at_a_new_size(artifact):
    checkpoint, out = artifact
    refine = export.load_exported(out)
    height, width = _new_size(refine.manifest["size_multiple"])
    inputs = _inputs(3, height, width)
    model, params, _ = load_for_inference(checkpoint)
    live = jax.jit(model.apply)({"params": params}, *[inputs[k] for k in export.INPUT_NAMES[:6]],
                                backbone_valid=inputs["backbone_valid"])["depth"]
    exported = refine(**inputs)
    assert exported.shape == (3, height, width)
    backbone = 0.3 * inputs["focal"][:, None, None] / (
        inputs["disparity"] + inputs["doffs"][:, None, None])
    assert np.abs(np.asarray(live) - backbone).max() > 1e-2  # a real refinement, not identity
    np.testing.assert_allclose(np.asarray(exported), np.asarray(live), rtol=1e-5, atol=1e-5)
    # A different batch size through the same artifact.
    one = refine(**{k: v[:1] for k, v in inputs.items()})
    np.testing.assert_allclose(np.asarray(one)[0], np.asarray(live)[0], rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize("which", ["artifact", "backbone_artifact"])
def test_loader_runs_without_drjax(which, request, tmp_path):
    out = request.getfixturevalue(which)[-1]
    refine = export.load_exported(out)
    height, width = _new_size(refine.manifest["size_multiple"])
    inputs = (_pair_inputs(2, height, width, seed=5) if which == "backbone_artifact"
              else _inputs(2, height, width, seed=5))
    np.savez(tmp_path / "inputs.npz", **inputs)
    np.save(tmp_path / "expected.npy", np.asarray(refine(**inputs)))
    export_py = str(REPO / "drjax" / "export.py")
    script = f"""
import importlib.abc, importlib.util, sys
class NoDrjax(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name == "drjax" or name.startswith("drjax."):
            raise ImportError("drjax must not be needed: " + name)
sys.meta_path.insert(0, NoDrjax())
spec = importlib.util.spec_from_file_location("standalone_export", {export_py!r})
module = importlib.util.module_from_spec(spec); spec.loader.exec_module(module)
import numpy as np
inputs = dict(np.load({str(tmp_path / "inputs.npz")!r}))
depth = np.asarray(module.load_exported({str(out)!r})(**inputs))
expected = np.load({str(tmp_path / "expected.npy")!r})
assert "drjax" not in sys.modules and "flax" not in sys.modules
print("max difference", float(np.abs(depth - expected).max()))
"""
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                            timeout=120, cwd=tmp_path)
    assert result.returncode == 0, result.stderr[-2000:]
    assert "max difference 0.0" in result.stdout


def test_truncated_artifact_and_bad_destination(artifact, tmp_path, capsys):
    _, out = artifact
    cut = tmp_path / "cut.jax"
    cut.write_bytes(out.read_bytes()[:200])
    with pytest.raises(ValueError, match="cut.jax: not a jax.export artifact"):
        export.load_exported(cut)
    checkpoint, _ = artifact
    rc = cli.main(["export", "--checkpoint", str(checkpoint), "--out",
                   str(tmp_path / "missing" / "f.jax")])
    assert rc == 2 and "does not exist" in capsys.readouterr().err


def test_manifest_records_the_backbone(backbone_artifact):
    checkpoint, weights, out = backbone_artifact
    manifest = json.loads(export.manifest_path(out).read_text())
    assert manifest["includes_backbone"] is True
    assert manifest["input_order"] == list(export.PAIR_INPUT_NAMES) == list(manifest["inputs"])
    assert manifest["platforms"] == ["cpu"]
    backbone = manifest["backbone"]
    assert backbone["architecture"] == "DrStereo"
    assert backbone["model"] == TINY_MODEL
    assert backbone["checkpoint"] == backbone["weights"] == str(weights.absolute())
    assert backbone["max_disparity"] == 32.0
    assert manifest["model"]["features"] == [8, 16]  # the refiner's, as without the backbone
    assert manifest["checkpoint"] == str(checkpoint.absolute())
    assert manifest["min_size"] == [32, 32] and manifest["size_multiple"] in (1, 32)
    assert "refiner_trained_on_backbone" in manifest


@pytest.mark.parametrize("batch, size", [(2, (37, 53)), (1, (64, 100))])
def test_with_backbone_matches_live_backbone_then_refiner(backbone_artifact, batch, size):
    checkpoint, weights, out = backbone_artifact
    refine = export.load_exported(out)
    multiple = refine.manifest["size_multiple"]
    height, width = (-(-n // multiple) * multiple for n in size)  # sizes the export never saw
    inputs = _pair_inputs(batch, height, width, seed=batch)
    live, disparity, valid = _live_backbone_then_refiner(checkpoint, weights, inputs)
    assert np.ptp(disparity) > 1.0 and 0 < valid.mean() < 1  # the backbone really varies
    exported = np.asarray(refine(**inputs))
    assert exported.shape == (batch, height, width)
    np.testing.assert_allclose(exported, live, rtol=1e-4, atol=1e-4)
    as_float = {**inputs, "left": inputs["left"] / np.float32(255),
                "right": inputs["right"] / np.float32(255)}
    np.testing.assert_allclose(np.asarray(refine(**as_float)), exported, rtol=1e-6, atol=1e-6)


def test_with_backbone_refuses_small_images_and_stray_options(backbone_artifact, tmp_path,
                                                              capsys, monkeypatch):
    checkpoint, weights, out = backbone_artifact
    refine = export.load_exported(out)
    small = _pair_inputs(1, 32, 64)
    small["left"], small["right"] = small["left"][:, :20], small["right"][:, :20]
    with pytest.raises(ValueError, match="at least 32x32"):
        refine(**small)
    rc = cli.main(["export", "--checkpoint", str(checkpoint), "--out", str(tmp_path / "f.jax"),
                   "--backbone-checkpoint", str(weights)])
    assert rc == 2 and "only with --with-backbone" in capsys.readouterr().err
    from drjax.backbones import learned

    monkeypatch.setattr(learned, "WEIGHTS_DIR", tmp_path / "no_weights")
    learned.load.cache_clear()
    rc = cli.main(["export", "--checkpoint", str(checkpoint), "--out", str(tmp_path / "f.jax"),
                   "--with-backbone"])
    assert rc == 2 and "--backbone-checkpoint DIR" in capsys.readouterr().err
    assert not (tmp_path / "f.jax").exists()


def test_backbone_min_size_keeps_the_search_inside_the_padded_width():
    from drjax.backbones.stereo_net import DrStereo

    assert export.backbone_min_size(DrStereo(max_disparity=32)) == (32, 32)
    # 48 shifts at 1/4: the padded width 32 * ceil(W / 32) must reach 192, so W > 160.
    assert export.backbone_min_size(DrStereo(max_disparity=192)) == (32, 161)
