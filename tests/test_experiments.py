"""drjax.experiments: the analyses on known numbers, and the commands end to end on tiny data."""

import json

import numpy as np
import pytest

from drjax import evaluate
from drjax.errors import InputError
from drjax.experiments import ablation, analysis, crosscal, kfold, results


def summary(backbone, refined):
    return {"backbone": dict(zip(evaluate.METRIC_NAMES, backbone, strict=True)),
            "refined": dict(zip(evaluate.METRIC_NAMES, refined, strict=True)),
            "num_images": 2, "protocol": {"max_depth": 100.0, "max_disparity": 128.0}}


def test_quadratic_analysis_recovers_the_coefficients():
    rng = np.random.default_rng(0)
    depth_gt = rng.uniform(0.0, 60.0, 200_000)
    sign = rng.choice([-1.0, 1.0], depth_gt.size)
    backbone = depth_gt + sign * 0.01 * depth_gt**2
    refined = depth_gt + sign * (0.002 * depth_gt**2 + 0.1)
    result = analysis.quadratic_analysis(depth_gt, backbone, refined, max_depth=60.0)
    assert len(result["centres"]) == 60 and result["centres"][0] == 0.5
    assert sum(result["counts"]) == depth_gt.size
    assert result["coefficients"]["backbone"]["a"] == pytest.approx(0.01, rel=0.02)
    assert result["coefficients"]["refined"]["a"] == pytest.approx(0.002, rel=0.05)
    assert result["coefficients"]["refined"]["c"] == pytest.approx(0.1, abs=0.02)
    assert result["quadratic_ratio"] == pytest.approx(0.2, rel=0.06)
    # Bins centred at 50.5 ... 59.5 m: the refined error (0.002 z^2 + 0.1) is lower in all 10.
    assert result["far_bins"] == {"beyond_m": 50.0, "bins": 10, "bins_lower_after": 10}
    json.dumps(result, allow_nan=False)  # JSON-clean: no NaN anywhere


def test_quadratic_empty_bins_are_null_and_skipped(tmp_path):
    depth_gt = np.concatenate([np.full(50, 2.5), np.full(50, 5.5), np.full(50, 9.5)])
    backbone = depth_gt + 0.1 * depth_gt
    result = analysis.quadratic_analysis(depth_gt, backbone, depth_gt + 0.01, max_depth=10.0)
    assert result["median_error"]["backbone"][0] is None  # 0-1 m holds no pixel
    assert result["median_error"]["backbone"][2] == pytest.approx(0.25)
    paths = analysis.write_quadratic(result, tmp_path, label="SGBM")
    assert json.loads(paths["json"].read_text())["counts"][5] == 50
    assert paths["png"].read_bytes()[:4] == b"\x89PNG"
    with pytest.raises(ValueError, match="3 non-empty bins"):
        analysis.quadratic_analysis(depth_gt, backbone, backbone, max_depth=10.0, min_count=60)


def test_configs_are_found_in_a_checkout_and_in_a_wheel_install(tmp_path):
    from drjax.experiments import _common

    assert (_common.CONFIG_DIR / "synthetic.py").is_file()  # this checkout
    # A wheel: the package in site-packages, configs/ as data files under the prefix.
    module = tmp_path / "lib" / "site-packages" / "drjax" / "experiments" / "_common.py"
    module.parent.mkdir(parents=True)
    module.touch()
    found = _common.find_config_dir(module, prefix=str(tmp_path))
    assert found == tmp_path / "share" / "drjax" / "configs"
    # A checkout: configs/ beside the package wins.
    (tmp_path / "lib" / "site-packages" / "configs").mkdir()
    assert _common.find_config_dir(module, prefix=str(tmp_path)).parent == module.parents[2]


def test_pixel_pool_and_shading_rows():
    depth = np.full((8, 12), 30.0, np.float32)
    depth[:, 6:] = 60.0
    example = {"id": b"scene", "left": np.zeros((8, 12, 3), np.uint8), "depth_gt": depth}
    prediction = {"depth_backbone": depth + 1.0, "depth": depth * 0.5}
    mask = np.zeros((8, 12), bool)
    mask[:2] = True
    pool = analysis.PixelPool()
    pool(example, prediction, mask)
    pool(example, prediction, mask)
    arrays = pool.arrays()
    assert arrays["gt"].shape == (48,) and arrays["refined"][0] == 15.0
    rows = analysis.ShadingRows(count=1)
    rows(example, prediction, mask)
    rows(example, prediction, mask)  # past `count`: ignored
    assert len(rows.rows) == 1
    name, panels = rows.rows[0]
    assert name == "scene" and len(panels) == 4 == len(rows.titles("SGBM"))
    backbone_shading = panels[1]
    assert backbone_shading.min() >= 0.0 and backbone_shading.max() <= 1.0
    assert backbone_shading[:, 0].mean() > backbone_shading[:, 6].mean()  # dark at the edge


def test_kfold_aggregate_mean_and_sample_std():
    folds = {0: summary([1.0] * 5, [0.5] * 5), 1: summary([3.0] * 5, [1.5] * 5)}
    result = kfold.aggregate(folds)
    assert result["mean"]["backbone"]["depth_error"] == 2.0
    assert result["std"]["refined"]["epe"] == pytest.approx(np.std([0.5, 1.5], ddof=1))
    assert kfold.aggregate({0: folds[0]})["std"]["backbone"]["epe"] == 0.0
    with pytest.raises(InputError, match="no fold"):
        kfold.aggregate({})


def test_kfold_markdown_reports_mean_std_and_folds():
    folds = {0: summary([1.0] * 5, [0.5] * 5), 1: summary([3.0] * 5, [1.5] * 5)}
    report = {"num_folds": 2, "num_images": 4, **kfold.aggregate(folds),
              "folds": [{"fold": k, "ids": [f"s{k}"], **s} for k, s in folds.items()]}
    text = kfold.kfold_markdown(report, label="SGBM")
    assert "| SGBM (2-fold) | 1.000 ± 0.707 | 2.000 ± 1.414 |" in text
    assert "| fold 1 (s1) | 1.500 | 3.000 |" in text


def test_ablation_improvement_and_table():
    report = {"improvement": {"multiplicative": ablation.improvement(summary([2.0] * 5,
                                                                             [1.5] * 5)),
                              "additive": ablation.improvement(summary([2.0] * 5, [2.2] * 5))},
              "summaries": {"multiplicative": summary([2.0] * 5, [1.5] * 5),
                            "additive": summary([2.0] * 5, [2.2] * 5)},
              "budget": {"multiplicative": {"steps": 7, "batch_size": 2, "learning_rate": 1e-3}}}
    assert report["improvement"]["multiplicative"] == pytest.approx(0.25)
    assert report["improvement"]["additive"] == pytest.approx(-0.1)
    text = ablation.ablation_markdown(report, label="SGBM")
    assert "| Multiplicative (paper) | 25.0 % |" in text
    assert "| Additive (rescaled per image) | -10.0 % |" in text
    assert "7 steps" in text
    assert "the multiplicative residual did better, by 35.0 points" in results._ablation_verdict(
        report["improvement"])
    tie = results._ablation_verdict({"multiplicative": 0.02515, "additive": 0.02479})
    assert "the two residuals did the same to a tenth of a point" in tie
    assert "additive residual did better, by 1.0 points" in results._ablation_verdict(
        {"multiplicative": 0.01, "additive": 0.02})


def test_results_name_the_backbone_weights_a_data_set_was_prepared_with():
    assert results._weights_text({"backbone": "sgbm"}) == ""
    shipped = {"backbone": "learned", "backbone_weights": "5c6d08e66c16d029",
               "backbone_checkpoint": None}
    assert results._weights_text(shipped) == " (weights 5c6d08e66c16d029, the shipped ones)"
    assert results._weights_text({**shipped, "backbone_checkpoint": "runs/bb"}) == (
        " (weights 5c6d08e66c16d029, from runs/bb)")


def test_results_describe_an_absent_depth_clamp_in_words():
    assert results._describe_clamp(None) == "none"
    assert results._describe_clamp(100.0) == "100 m"


def test_crosscal_markdown_names_both_cameras():
    camera = {"focal": 720.0, "baseline": 0.54, "focal_baseline": 388.8, "improvement": 0.1,
              **summary([2.0] * 5, [1.8] * 5)}
    other = {**camera, "focal": 1000.0, "baseline": 0.25, "focal_baseline": 250.0,
             "improvement": -0.05}
    text = crosscal.crosscal_markdown({"cameras": {"A": camera, "B": other}})
    assert "A (training camera: f 720 px, b 0.54 m, f·b 388.8)" in text
    assert "B (other camera: f 1000 px" in text and "B -5.0 %" in text


def test_verdict_is_derived_from_the_numbers():
    better = results._verdict(summary([2.0, 1.0, 0.2, 0.1, 0.1], [1.5, 1.2, 0.2, 0.1, 0.05]))
    assert better == ("Refinement lowered the depth error by 25.0 %; it made EPE (px) worse "
                      "and improved KITTI D1.")
    worse = results._verdict(summary([2.0, 1.0, 0.2, 0.1, 0.1], [2.2, 0.9, 0.2, 0.1, 0.1]))
    assert worse == "Refinement raised the depth error by 10.0 %; improved EPE (px)."
    same = results._verdict(summary([2.0, 1.0, 0.2, 0.1, 0.1], [2.0004, 1.1, 0.2, 0.1, 0.1]))
    assert same == ("Refinement left the depth error unchanged (within 0.05 %); it made "
                    "EPE (px) worse.")


# --- end to end: a tiny prepared data set, 2-step trainings, the real commands -----------------

TINY = ["--config", "smoke", "--steps", "2", "--height", "32", "--width", "64",
        "--config.model.features=(4,)", "--config.data.crop_size=(32,64)",
        "--config.train.batch_size=4"]


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    from drjax import cli
    from drjax.data.prepare import prepare_dataset

    root = tmp_path_factory.mktemp("tiny")
    data = prepare_dataset("synthetic", data_dir=root / "data", num_examples=6, height=32,
                           width=64, num_folds=2, test_fraction=0.34, seed=3, workers=1)
    out = root / "results"
    code = cli.main(["experiment", "results", "--out", str(out), "--data-dir", str(data), *TINY])
    return {"root": root, "data": str(data), "out": out, "code": code}


def read_json(path):
    return json.loads(path.read_text())


def test_results_command_writes_every_experiment(tiny):
    out = tiny["out"]
    assert tiny["code"] == 0
    metrics = read_json(out / "eval" / "metrics.json")
    assert set(metrics) == {"backbone", "refined", "num_images", "protocol"}
    assert metrics["num_images"] == 2 and metrics["protocol"]["max_depth"] == 100.0
    report = read_json(out / "ablation" / "ablation.json")
    assert report["budget"]["multiplicative"] == report["budget"]["additive"]
    assert report["budget"]["additive"]["steps"] == 2
    # Same data, same backbone: the w/o-DR numbers of both arms agree exactly.
    assert report["summaries"]["additive"]["backbone"] == metrics["backbone"]
    assert report["summaries"]["multiplicative"] == metrics
    cross = read_json(out / "crosscal" / "crosscal.json")["cameras"]
    assert [round(c["focal_baseline"], 1) for c in cross.values()] == [388.8, 250.0]
    quadratic = read_json(out / "quadratic" / "quadratic.json")
    assert set(quadratic["coefficients"]["refined"]) == {"a", "b", "c"}
    text = (out / "RESULTS.md").read_text()
    for heading in ("## Synthetic held-out split", "## Ablation", "## Quadratic error analysis",
                    "## Shading images", "## Cross-calibration", "Not run (pass --middlebury"):
        assert heading in text
    assert f"{metrics['backbone']['depth_error']:.3f}" in text
    assert sorted(p.name for p in (out / "results").iterdir()) == [
        "ablation.png", "quadratic.png", "shading.png"]


def test_eval_command_matches_the_experiment(tiny, capsys):
    from drjax import cli

    out = tiny["root"] / "eval"
    code = cli.main(["eval", "--checkpoint", str(tiny["out"] / "runs" / "multiplicative"),
                     "--data-dir", tiny["data"], "--split", "test", "--out", str(out)])
    assert code == 0
    assert read_json(out / "metrics.json") == read_json(tiny["out"] / "eval" / "metrics.json")
    assert (out / "per_image.csv").read_text().count("\n") == 3  # header + 2 images
    assert "D1-3px with DR" in capsys.readouterr().out
    code = cli.main(["eval", "--checkpoint", str(tiny["root"] / "missing"), "--data-dir",
                     tiny["data"], "--out", str(out / "x")])
    assert code == 2 and "drjax eval: error:" in capsys.readouterr().err


def test_ripple_command_scores_backbone_dr_and_the_oracle(tiny, capsys):
    from drjax import cli

    out = tiny["root"] / "ripple"
    code = cli.main(["experiment", "ripple", "--checkpoint",
                     str(tiny["out"] / "runs" / "multiplicative"), "--data-dir", tiny["data"],
                     "--split", "all", "--images", "4", "--out", str(out)])
    assert code == 0
    report = read_json(out / "ripple" / "ripple.json")
    assert report["images"] + report["skipped_images"] == 4 and report["split"] == "all"
    assert report["images"] >= 1 and report["planar_pixels"] > 0
    for name in ("DR", "backbone, ripple filtered (oracle)"):
        assert np.isfinite(report["against backbone"][f"{name} surface"]["difference"])
    printed = capsys.readouterr().out
    assert printed == (out / "ripple" / "ripple.md").read_text() and "| DR |" in printed
    code = cli.main(["experiment", "ripple", "--checkpoint",
                     str(tiny["out"] / "runs" / "multiplicative"), "--data-dir", tiny["data"],
                     "--images", "0", "--out", str(out / "zero")])
    assert code == 2 and "--images must be >= 1" in capsys.readouterr().err


def test_kfold_command_fine_tunes_every_fold(tiny):
    from drjax import checkpoints, cli

    pretrained = str(tiny["out"] / "runs" / "multiplicative")
    out = tiny["root"] / "kfold"
    code = cli.main(["kfold", "--checkpoint", pretrained, "--data-dir", tiny["data"],
                     "--split", "train", "--steps", "1", "--out", str(out)])
    assert code == 0
    report = read_json(out / "kfold.json")
    assert report["num_folds"] == 2 and report["num_images"] == 4
    ids = [set(fold["ids"]) for fold in report["folds"]]
    assert not ids[0] & ids[1] and len(ids[0] | ids[1]) == 4
    for fold in report["folds"]:
        saved = checkpoints.read_config(out / f"fold_{fold['fold']}")
        assert saved.train.init_from == pretrained
        assert list(saved.data.folds) == [1 - fold["fold"]]
    depth = [fold["refined"]["depth_error"] for fold in report["folds"]]
    assert report["mean"]["refined"]["depth_error"] == pytest.approx(np.mean(depth))
    assert report["std"]["refined"]["depth_error"] == pytest.approx(np.std(depth, ddof=1))
    assert "± " in (out / "kfold.md").read_text()


def test_results_command_shows_paths_relative_to_the_repository(tmp_path):
    from drjax.experiments.results import shown_command

    root = tmp_path / "repo"
    (root / "runs").mkdir(parents=True)
    (tmp_path / "shared" / "data").mkdir(parents=True)
    argv = ["experiment", "results", "--out", str(root / "runs" / "r"),
            f"--middlebury={tmp_path / 'shared' / 'data'}", "--steps", "5", "/etc/hosts"]
    shown = shown_command(argv, root=root)
    assert shown == ("experiment results --out runs/r --middlebury=../shared/data --steps 5 "
                     "/etc/hosts")
    assert str(tmp_path) not in shown


def test_the_shipped_pretrained_refiner_is_scored_only_on_its_own_backbone(monkeypatch):
    from drjax.configuration import load_config
    from drjax.data import pipeline
    from drjax.experiments import embedded

    paper = load_config("configs/synthetic_paper.py").model
    datasets = {"learned": {"backbone": "learned", "backbone_checkpoint": None},
                "sgbm": {"backbone": "sgbm"},
                "other": {"backbone": "learned", "backbone_checkpoint": "/elsewhere/weights"}}
    monkeypatch.setattr(pipeline, "dataset_info", lambda data_dir: datasets[data_dir])
    assert embedded.pretrained_fits("learned", paper)
    assert not embedded.pretrained_fits("sgbm", paper)
    assert not embedded.pretrained_fits("other", paper)
    assert not embedded.pretrained_fits("learned", load_config("configs/smoke.py").model)


def test_the_pretrained_section_reports_its_numbers():
    quadratic = {"coefficients": {"backbone": {"a": -7e-4}, "refined": {"a": -5e-4}},
                 "far_bins": {"beyond_m": 50.0, "bins": 47, "bins_lower_after": 46}}
    pretrained = {"summary": summary([4.0, 1.8, 0.24, 0.10, 0.1], [3.0, 1.7, 0.22, 0.098, 0.09]),
                  "quadratic": quadratic,
                  "manifest": {"steps": 9000, "data": {"num_examples": 2400, "seed": 2}}}
    text = "\n".join(results._pretrained_section(pretrained, "learned (DrStereo)"))
    assert "learned (DrStereo), shipped pretrained refiner (9000 steps on 2400 scenes of seed 2)" \
        in text
    assert "| 3.000 | 4.000 |" in text
    assert "lowered the depth error by 25.0 %" in text
    assert "from -7.000e-04 to -5.000e-04" in text and "lower in 46 of 47 bins" in text
    assert results._pretrained_section(None, "SGBM") == []


def test_the_results_include_table_3_only_where_they_can_fine_tune_the_learned_backbone(
        tmp_path):
    from drjax.experiments import embedded

    def setup(**options):
        return embedded.Setup(out=tmp_path, config="synthetic_paper", **options)

    assert results.runs_one_step(setup(backbone="learned"))
    assert not results.runs_one_step(setup(backbone="sgbm"))
    assert not results.runs_one_step(setup(backbone="learned", data_dir=str(tmp_path)))
    assert not results.runs_one_step(setup(backbone="learned", checkpoint=str(tmp_path)))


def test_a_prepared_folder_named_by_another_path_is_the_same_data_set(tmp_path, monkeypatch):
    from drjax.experiments import _common

    (tmp_path / "runs" / "bb").mkdir(parents=True)
    monkeypatch.chdir(tmp_path)
    recorded = {"source": "synthetic", "backbone": "learned", "seed": 0,
                "backbone_options": {"checkpoint": str(tmp_path / "runs" / "bb")}}
    relative = {**recorded, "backbone_options": {"checkpoint": "runs/bb"}}
    assert _common.same_options(recorded, relative)
    assert _common.same_options({**recorded, "root": "runs"},
                                {**recorded, "root": str(tmp_path / "runs")})
    assert not _common.same_options(recorded, {**relative, "seed": 1})
    assert not _common.same_options(recorded,
                                    {**recorded, "backbone_options": {"checkpoint": "runs"}})
