"""`drjax export`: the serialised function reproduces live inference and loads without drjax."""

import json
import pathlib
import subprocess
import sys

import jax
import numpy as np
import pytest

from drjax import cli, export
from drjax.checkpoints import load_for_inference
from test_infer import save_checkpoint

REPO = pathlib.Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def artifact(tmp_path_factory):
    root = tmp_path_factory.mktemp("export")
    checkpoint = save_checkpoint(root / "ckpt", seed=3)
    out = root / "refiner.jax"
    assert cli.main(["export", "--checkpoint", str(checkpoint), "--out", str(out)]) == 0
    return checkpoint, out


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
    backbone = 0.3 * inputs["focal"][:, None, None] / (inputs["disparity"] + inputs["doffs"][:, None, None])
    assert np.abs(np.asarray(live) - backbone).max() > 1e-2  # a real refinement, not identity
    np.testing.assert_allclose(np.asarray(exported), np.asarray(live), rtol=1e-5, atol=1e-5)
    # A different batch size through the same artifact.
    one = refine(**{k: v[:1] for k, v in inputs.items()})
    np.testing.assert_allclose(np.asarray(one)[0], np.asarray(live)[0], rtol=1e-5, atol=1e-5)


def test_loader_runs_without_drjax(artifact, tmp_path):
    _, out = artifact
    refine = export.load_exported(out)
    height, width = _new_size(refine.manifest["size_multiple"])
    inputs = _inputs(2, height, width, seed=5)
    np.savez(tmp_path / "inputs.npz", **inputs)
    np.save(tmp_path / "expected.npy", np.asarray(refine(**inputs)))
    script = f"""
import importlib.abc, importlib.util, sys
class NoDrjax(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name == "drjax" or name.startswith("drjax."):
            raise ImportError("drjax must not be needed: " + name)
sys.meta_path.insert(0, NoDrjax())
spec = importlib.util.spec_from_file_location("standalone_export", {str(REPO / "drjax" / "export.py")!r})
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
