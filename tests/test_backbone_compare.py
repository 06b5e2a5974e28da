"""`drjax backbone compare`: paired per-image differences between backbone weights."""

import contextlib
import io
import json
import shutil

import numpy as np
import pytest
from _tiny_backbone import write_tiny_weights

from drjax import backbone_compare as paired
from drjax import cli


def _rows(values, metric="d1_3px"):
    return [{metric: float(v)} for v in values]


def test_paired_differences_reports_the_mean_difference_and_its_standard_error():
    base = [0.10, 0.05, 0.20, 0.08, 0.02, 0.12]
    better = [v - 0.01 * (1 + (i % 2)) for i, v in enumerate(base)]  # 0.01 or 0.02 lower
    noisy = [v + (0.03 if i % 2 else -0.03) for i, v in enumerate(base)]
    result = paired.paired_differences(
        {"base": _rows(base), "better": _rows(better), "noisy": _rows(noisy)}, "base",
        metrics=("d1_3px",))
    assert result["num_images"] == 6 and result["baseline"] == "base"
    assert result["means"]["base"]["d1_3px"] == pytest.approx(np.mean(base))
    gain = result["differences"]["better"]["d1_3px"]
    assert gain["mean"] == pytest.approx(-0.015)
    assert gain["standard_error"] == pytest.approx(np.std([-.01, -.02] * 3, ddof=1) / np.sqrt(6))
    assert gain["verdict"] == "lower" and gain["lower_in"] == 6 and gain["higher_in"] == 0
    noise = result["differences"]["noisy"]["d1_3px"]
    assert noise["mean"] == pytest.approx(0.0, abs=1e-12) and noise["verdict"] == "within noise"
    assert noise["lower_in"] == 3 and noise["higher_in"] == 3
    worse = paired.paired_differences({"a": _rows(base), "b": _rows(np.add(base, 0.01))}, "a",
                                      metrics=("d1_3px",))
    assert worse["differences"]["b"]["d1_3px"]["verdict"] == "higher"
    assert "base" not in result["differences"]


def test_paired_differences_refuses_what_it_cannot_pair():
    with pytest.raises(ValueError, match="baseline 'x' is not among the scored weights"):
        paired.paired_differences({"a": _rows([1, 2])}, "x", metrics=("d1_3px",))
    with pytest.raises(ValueError, match="different numbers of images"):
        paired.paired_differences({"a": _rows([1, 2]), "b": _rows([1, 2, 3])}, "a",
                                  metrics=("d1_3px",))
    with pytest.raises(ValueError, match="at least 2 scored images, got 1"):
        paired.paired_differences({"a": _rows([1])}, "a", metrics=("d1_3px",))


def test_training_seeds_follow_the_manifest_back_to_random_weights():
    manifest = {"data_seed": 10, "init_from": {"data_seed": 8, "init_from": {
        "data_seed": 1, "init_from": None}}}
    assert paired.training_seeds(manifest) == {1, 8, 10}
    assert paired.training_seeds({"model": {}}) == set()


def test_compare_scores_every_weights_on_the_same_fresh_pairs(tmp_path):
    baseline = write_tiny_weights(tmp_path / "base", seed=0)
    manifest = json.loads((baseline / "manifest.json").read_text())
    (baseline / "manifest.json").write_text(json.dumps({**manifest, "data_seed": 6}))
    same = shutil.copytree(baseline, tmp_path / "same")
    other = write_tiny_weights(tmp_path / "other", seed=1)
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        code = cli.main(["backbone", "compare", "--out", str(tmp_path / "cmp"),
                         "--baseline", str(baseline), "--candidate", str(same),
                         "--candidate", str(other), "--seed", "5", "--seed", "6",
                         "--num-examples", "3", "--height", "48", "--width", "96"])
    assert code == 0, out.getvalue()
    result = json.loads((tmp_path / "cmp" / "compare.json").read_text())
    assert list(result["weights"]) == ["base", "same", "other"]
    assert result["warnings"] == ["base was trained on scenes of seed 6",
                                  "same was trained on scenes of seed 6"]
    for seed in ("5", "6"):
        part = result["seeds"][seed]
        assert part["num_images"] == len(part["rows"]["ids"]) >= 2
        assert part["differences"]["same"]["epe"] == {
            "mean": 0.0, "standard_error": 0.0, "lower_in": 0, "higher_in": 0,
            "verdict": "within noise"}
    assert result["all"]["num_images"] == sum(result["seeds"][s]["num_images"] for s in "56")
    assert result["all"]["differences"]["other"]["epe"]["mean"] != 0.0
    text = (tmp_path / "cmp" / "compare.md").read_text()
    assert "### seed 5" in text and "### all seeds" in text
    assert "| base |" in text and "baseline |" in text and "(within noise) |" in text
    assert "warning: base was trained on scenes of seed 6" in out.getvalue()


def test_compare_refuses_two_weights_of_one_name(tmp_path):
    weights = write_tiny_weights(tmp_path / "a" / "weights")
    twin = write_tiny_weights(tmp_path / "b" / "weights", seed=1)
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        code = cli.main(["backbone", "compare", "--out", str(tmp_path / "cmp"),
                         "--baseline", str(weights), "--candidate", str(twin), "--seed", "5"])
    assert code != 0
    assert "two weights are both called 'weights'" in err.getvalue()
    assert not (tmp_path / "cmp").exists()


def test_compare_says_which_seed_had_too_few_scored_pairs(tmp_path):
    weights = write_tiny_weights(tmp_path / "base")
    other = write_tiny_weights(tmp_path / "other", seed=1)
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        code = cli.main(["backbone", "compare", "--out", str(tmp_path / "cmp"),
                         "--baseline", str(weights), "--candidate", str(other), "--seed", "5",
                         "--num-examples", "2", "--height", "48", "--width", "96",
                         "--max-depth", "0.001"])  # no pixel is that near: nothing is scored
    assert code != 0
    assert "seed 5: a paired comparison needs at least 2 scored images, got 0" in err.getvalue()
    assert not (tmp_path / "cmp" / "compare.json").exists()


def test_the_old_import_path_is_the_same_module():
    from drjax.backbones import paired as old

    assert old is paired and old.synthetic_examples is paired.synthetic_examples
