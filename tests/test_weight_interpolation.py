"""`drjax backbone interpolate`: weights between two copies of one network
(drjax.weights_folder.interpolate and the command that writes them as a weights folder)."""

import json

import jax
import numpy as np
import pytest
from _tiny_backbone import TINY_MODEL, write_tiny_weights

from drjax import backbone_compare as paired
from drjax import cli, weights_folder
from drjax.backbones import learned


def test_interpolate_is_each_leaf_between_the_two():
    start = {"a": np.zeros((2, 3), np.float32), "b": {"c": np.full(4, 2.0, np.float32)}}
    end = {"a": np.ones((2, 3), np.float32), "b": {"c": np.full(4, 6.0, np.float32)}}
    mid = weights_folder.interpolate(start, end, 0.25)
    np.testing.assert_allclose(mid["a"], 0.25)
    np.testing.assert_allclose(mid["b"]["c"], 3.0)
    assert mid["a"].dtype == np.float32
    for alpha, expected in ((0.0, start), (1.0, end)):
        got = weights_folder.interpolate(start, end, alpha)
        assert all(np.array_equal(x, y) for x, y in zip(jax.tree.leaves(got),
                                                         jax.tree.leaves(expected), strict=True))
    with pytest.raises(ValueError, match="alpha"):
        weights_folder.interpolate(start, end, 1.5)
    with pytest.raises(ValueError, match="shapes"):
        weights_folder.interpolate(start, {"a": np.ones((3, 2)), "b": {"c": np.ones(4)}}, 0.5)
    with pytest.raises(ValueError, match="structures"):
        weights_folder.interpolate(start, {"a": np.ones((2, 3))}, 0.5)


def test_the_command_writes_weights_that_load_and_name_both_ends(tmp_path, capsys):
    start = write_tiny_weights(tmp_path / "start", seed=0)
    end = write_tiny_weights(tmp_path / "end", seed=1)
    out = tmp_path / "mid"
    assert cli.main(["backbone", "interpolate", "--start", str(start), "--end", str(end),
                     "--alpha", "0.75", "--out", str(out), "--stage", "7"]) == 0
    _, a, _ = learned.load(start)
    _, b, _ = learned.load(end)
    _, mid, manifest = learned.load(out)
    for x, y, z in zip(jax.tree.leaves(a), jax.tree.leaves(b), jax.tree.leaves(mid),
                       strict=True):
        np.testing.assert_allclose(z, 0.25 * np.asarray(x) + 0.75 * np.asarray(y), atol=1e-6)
    record = json.loads((out / learned.MANIFEST_NAME).read_text())
    assert record["interpolation"]["alpha"] == 0.75 and record["stage"] == "7"
    assert record["interpolation"]["start"]["weights_hash"] == learned.weights_fingerprint(start)
    assert record["interpolation"]["end"]["weights_hash"] == learned.weights_fingerprint(end)
    assert manifest["model"] == record["model"]
    # A soup of two fine-tunings trained on both ends' scenes: the comparisons refuse them all.
    for folder, data_seed in ((start, 71), (end, 74)):
        written = json.loads((folder / learned.MANIFEST_NAME).read_text())
        written.update(data_seed=data_seed, init_from=[{"data_seed": 53}])
        (folder / learned.MANIFEST_NAME).write_text(json.dumps(written))
    assert cli.main(["backbone", "interpolate", "--start", str(start), "--end", str(end),
                     "--alpha", "0.5", "--out", str(tmp_path / "soup")]) == 0
    soup = json.loads((tmp_path / "soup" / learned.MANIFEST_NAME).read_text())
    assert soup["interpolation"]["start"]["training_seeds"] == [53, 71]
    assert paired.training_seeds(soup) == {53, 71, 74}
    # Another network, or an alpha outside [0, 1]: one line naming the problem.
    other = write_tiny_weights(tmp_path / "other", model={**TINY_MODEL, "refine_width": 8})
    assert cli.main(["backbone", "interpolate", "--start", str(start), "--end", str(other),
                     "--alpha", "0.5", "--out", str(tmp_path / "bad")]) == 2
    assert "not the same network" in capsys.readouterr().err
    assert cli.main(["backbone", "interpolate", "--start", str(start), "--end", str(end),
                     "--alpha", "2", "--out", str(tmp_path / "bad")]) == 2
    assert "--alpha must be in [0, 1]" in capsys.readouterr().err
    assert not (tmp_path / "bad").exists()
