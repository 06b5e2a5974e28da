"""`drjax demo`: the main job end to end at a tiny size, and its time planning."""

import json
import pathlib
import re

import cv2
import numpy as np
import pytest
from _tiny_backbone import write_tiny_weights

from drjax import cli, demo
from drjax.backbones import learned
from drjax.errors import ConfigError
from drjax.experiments import _common


def test_smoke_demo_writes_everything_and_prints_the_table(tmp_path, capsys):
    out = tmp_path / "demo out"
    assert cli.main(["demo", "--out", str(out), "--smoke", "--minutes", "0.3",
                     "--backbone", "sgbm"]) == 0
    printed = capsys.readouterr().out

    row = next(line for line in printed.splitlines() if line.startswith("| SGBM |"))
    cells = [c.strip() for c in row.strip("|").split("|")[1:]]
    values = [float(c.rstrip(" %")) for c in cells]
    assert len(values) == 10 and all(np.isfinite(values))
    assert "Depth error (m) with DR" in printed and "D1-3px w/o DR" in printed
    assert re.search(r"Change with DR \(relative\): Depth error \(m\) [+-]\d+\.\d %", printed)

    # The ablation row: the same refiner with its network output zeroed (the input clamp only).
    from drjax import configuration

    clamp = configuration.load_config(
        pathlib.Path(__file__).parents[1] / "configs" / "synthetic.py").model.max_input_depth
    clamp_row = next(line for line in printed.splitlines()
                     if f"clamp at {clamp:g} m only" in line)
    clamp_only = json.loads((out / "eval" / "clamp_only.json").read_text())
    assert f"{clamp_only['refined']['depth_error']:.3f}" == clamp_row.split("|")[2].strip()
    assert clamp_only["backbone"] == pytest.approx(
        json.loads((out / "eval" / "metrics.json").read_text())["backbone"])

    metrics = json.loads((out / "eval" / "metrics.json").read_text())
    assert metrics["network_off"] == pytest.approx(clamp_only["refined"])
    assert "before_fine_tuning" not in metrics and "Refiner: trained from random weights" in printed
    assert f"{metrics['backbone']['depth_error']:.3f}" == cells[1]  # the table is metrics.json
    assert f"{metrics['refined']['epe']:.3f}" == cells[2]
    assert metrics["num_images"] >= 1

    assert (out / "runs" / "multiplicative" / "config.json").is_file()
    assert any((out / "runs" / "multiplicative" / "checkpoints").iterdir())
    assert (out / "data" / "synthetic" / _common.PREPARED_MARKER).is_file()
    for figure in (out / "quadratic" / "quadratic.png", out / "shading" / "shading.png"):
        assert cv2.imread(str(figure)).shape[0] > 50
    stems = sorted(p.stem for p in (out / "infer" / "input" / "left").iterdir())
    assert len(stems) == 2
    for stem in stems:
        depth = np.load(out / "infer" / "output" / f"{stem}.npy")
        assert depth.shape == (48, 96) and np.isfinite(depth).all()
        for suffix in (".png", ".pfm", ".ply", "_preview.png", ".backbone.npy"):
            assert (out / "infer" / "output" / f"{stem}{suffix}").is_file()
    timings = json.loads((out / "timings.json").read_text())
    assert set(timings) == {"prepare", "train", "evaluate", "infer"}
    plan = json.loads((out / "runs" / "multiplicative" / "demo_plan.json").read_text())
    assert plan["steps"] >= plan["probe_steps"] and plan["seconds_per_step"] > 0
    assert f"Everything is under {out}" in printed
    assert str(out / "runs" / "multiplicative") in printed

    # A second run on the same folder reuses the data set and the finished training run.
    steps = sorted(p.name for p in (out / "runs" / "multiplicative" / "checkpoints").iterdir())
    assert cli.main(["demo", "--out", str(out), "--smoke", "--minutes", "0.3",
                     "--backbone", "sgbm"]) == 0
    captured = capsys.readouterr()
    assert "reusing the training run" in captured.err
    assert sorted(
        p.name for p in (out / "runs" / "multiplicative" / "checkpoints").iterdir()) == steps
    assert row in captured.out  # same model, same data: the same table


def test_plan_trades_minutes_for_data_and_keeps_a_reserve():
    config = _common.load_config("synthetic")
    short, full = (demo.make_plan(2, smoke=False, config=config),
                   demo.make_plan(9, smoke=False, config=config))
    assert short.num_examples < full.num_examples == config.data.auto_prepare.num_examples
    assert short.num_examples >= 40
    assert full.reserve_seconds == pytest.approx(0.12 * 9 * 60)
    assert full.probe_steps == config.train.warmup_steps < full.min_steps
    with pytest.raises(ConfigError, match="--minutes must be positive"):
        demo.make_plan(0, smoke=False, config=config)


def test_step_time_ignores_the_compiling_first_step():
    timed = demo._TimedIterator(iter(range(10)))
    assert list(timed) == list(range(10))
    # 30 s compile, two slow warm-up steps, then 1 s per step.
    timed.times = [0.0, 30.0, 33.0, 36.0, 37.0, 38.0, 39.0, 40.0]
    assert timed.seconds_per_step() == pytest.approx(1.0)


def test_smoke_demo_on_the_learned_backbone_reports_network_off(tmp_path, capsys):
    from _tiny_backbone import write_tiny_weights
    from _tiny_refiner import write_tiny_refiner

    weights = write_tiny_weights(tmp_path / "weights")
    refiner = write_tiny_refiner(tmp_path / "refiner")
    out = tmp_path / "demo"
    assert cli.main(["demo", "--out", str(out), "--smoke", "--minutes", "0.3",
                     "--backbone-checkpoint", str(weights),
                     "--override", f"train.init_from={refiner}"]) == 0
    printed = capsys.readouterr().out
    assert "| learned (DrStereo) |" in printed
    off_row = next(line for line in printed.splitlines()
                   if line.startswith("| learned (DrStereo), network off |"))
    metrics = json.loads((out / "eval" / "metrics.json").read_text())
    # The paper's refiner has no clamp: with its network zeroed it is the backbone itself.
    assert metrics["network_off"] == pytest.approx(metrics["backbone"], rel=1e-5)
    assert f"{metrics['network_off']['depth_error']:.3f}" == off_row.split("|")[2].strip()
    assert set(metrics["network_off"]) == set(metrics["refined"])
    assert "the network itself changes depth error by" in printed
    record = json.loads((out / "runs" / "multiplicative" / "backbone.json").read_text())
    assert record["name"] == "learned" and record["checkpoint"] == str(weights.absolute())
    info = json.loads(next((out / "data").glob("synthetic-learned/**/metadata.json")).read_text())
    assert info["backbone"] == "learned" and info["max_disparity"] == 32.0
    config = json.loads((out / "runs" / "multiplicative" / "config.json").read_text())
    assert config["model"]["extra_inputs"] == [] and config["model"]["max_input_depth"] is None
    # Fine-tuned from a weights folder: the pretrained refiner is scored before fine-tuning.
    assert config["train"]["init_from"] == str(refiner)
    assert (f"Refiner: fine-tuned from {refiner} "
            "(0 steps on 0 synthetic scenes of seed 5)") in printed
    before_row = next(line for line in printed.splitlines() if line.startswith(
        "| learned (DrStereo), pretrained refiner before fine-tuning |"))
    before = json.loads((out / "eval" / "before_fine_tuning.json").read_text())
    assert metrics["before_fine_tuning"] == pytest.approx(before["refined"], rel=1e-6)
    assert f"{before['refined']['depth_error']:.3f}" == before_row.split("|")[2].strip()
    assert "Third row: the pretrained refiner before this run's fine-tuning" in printed

    # Fine-tuning a pretrained refiner holds out the training split's last fold and keeps, of
    # the pretrained weights (step 0) and the run's checkpoints, the best on that fold.
    workdir = out / "runs" / "multiplicative"
    assert config["data"]["folds"] == [0, 1, 2, 3]
    chosen = json.loads((workdir / "selection.json").read_text())
    steps = [c["step"] for c in chosen["candidates"]]
    assert chosen["fold"] == 4 and steps[0] == 0 and len(steps) >= 3
    assert steps[1:] == sorted(steps[1:]) and steps[-1] == json.loads(
        (workdir / "final_metrics.json").read_text())["step"]
    assert chosen["chosen"]["depth_error"] == min(c["depth_error"] for c in chosen["candidates"])
    chosen_label = ("pretrained" if chosen["chosen"]["step"] == 0
                    else f"step {chosen['chosen']['step']}")
    assert f"chosen: {chosen_label}" in printed
    if chosen["chosen"]["step"] == 0:
        assert chosen["refiner"] == str(refiner)
        assert before["refined"] == pytest.approx(metrics["refined"], rel=1e-6)
    else:
        assert before["refined"] != pytest.approx(metrics["refined"], rel=1e-6)  # it was trained
    assert f"checkpoint      {chosen['refiner']}" in printed
    # The chosen refiner, scored again on the validation fold, gives the recorded number.
    rescored = _common.evaluate_checkpoint(chosen["refiner"], chosen_data(out), split="train",
                                           folds=(4,), progress=False)
    assert rescored.summary["refined"]["depth_error"] == pytest.approx(
        chosen["chosen"]["depth_error"], rel=1e-5)
    # A checkpoint between the first and the last is written as a weights folder of its step.
    from drjax import checkpoints, loading, selection

    middle = steps[2] if len(steps) > 3 else steps[1]
    folder = selection.selected_refiner(workdir, {"step": middle}, pretrained=refiner,
                                        out_dir=tmp_path / "selected")
    params, _ = checkpoints.restore_params(workdir, step=middle)
    _, loaded, _ = loading.load_for_inference(folder)
    assert np.allclose(np.asarray(loaded["UNet_0"]["residual_head"]["kernel"]),
                       np.asarray(params["UNet_0"]["residual_head"]["kernel"]))
    assert json.loads((folder / "manifest.json").read_text())["steps"] == middle
    # A run that trained on the validation fold cannot be chosen on it.
    with pytest.raises(ConfigError, match="trained on fold 3"):
        selection.score_candidates(workdir, chosen_data(out), fold=3, pretrained=None)
    for depth in (out / "infer" / "output").glob("*.backbone.npy"):
        assert np.isfinite(np.load(depth)).all()


def chosen_data(out):
    return json.loads(next((out / "data").glob("synthetic-learned/" + _common.PREPARED_MARKER)
                           ).read_text())["path"]


def test_choosing_on_the_validation_fold():
    from drjax import selection

    assert selection.validation_split(5) == ((0, 1, 2, 3), 4)
    with pytest.raises(ConfigError, match="needs >= 2 folds, the data set has 1"):
        selection.validation_split(1)
    scores = [{"step": 0, "depth_error": 2.0, "num_images": 32},
              {"step": 100, "depth_error": 1.9, "num_images": 32},
              {"step": 200, "depth_error": float("nan"), "num_images": 32},
              {"step": 300, "depth_error": 1.9, "num_images": 32}]
    assert selection.choose(scores)["step"] == 100  # a tie goes to the fewer steps
    assert selection.choose(scores[:1])["step"] == 0
    with pytest.raises(ConfigError, match="no candidate has a finite"):
        selection.choose(scores[2:3])
    line = selection.describe(scores[:2], scores[1], fold=4)
    assert line.startswith("validation fold 4 of the training split (32 pairs")
    assert "pretrained 2.000 m, step 100 1.900 m; chosen: step 100" in line


def test_demo_refuses_an_unknown_backbone_and_a_checkpoint_for_sgbm(tmp_path):
    with pytest.raises(ConfigError, match="--backbone must be one of"):
        demo.run_demo(tmp_path, smoke=True, backbone="psmnet")
    with pytest.raises(ConfigError, match="--backbone-checkpoint applies to --backbone learned"):
        demo.run_demo(tmp_path, smoke=True, backbone="sgbm", backbone_checkpoint="x")


def test_the_demo_fine_tunes_the_shipped_refiner_and_says_so(tmp_path):
    from drjax.experiments import _common
    from drjax.models import pretrained

    assert demo.default_config("learned") == "synthetic_paper_finetune"
    assert demo.default_config("learned", from_scratch=True) == "synthetic_paper"
    assert demo.default_config("sgbm", from_scratch=True) == "synthetic"
    config = _common.load_config(demo.default_config("learned"))
    notes = []
    said = demo._refiner_start(config, say=notes.append)
    steps = pretrained.training_steps(pretrained.read_manifest(pretrained.WEIGHTS_DIR))
    assert said.startswith(f"fine-tuned from the shipped pretrained refiner ({steps} steps on ")
    assert notes == []
    other = write_tiny_weights(tmp_path / "other")
    demo._refiner_start(config, say=notes.append, backbone_checkpoint=str(other))
    assert len(notes) == 1 and str(other) in notes[0] and "fine-tuning adapts it" in notes[0]
    # The shipped refiner records the shipped backbone's content hash, which matches today.
    made_on = pretrained.read_manifest(pretrained.WEIGHTS_DIR)["backbone"]
    assert made_on["weights"] == learned.weights_fingerprint(None)
    config.train.init_from = ""
    assert demo._refiner_start(config, say=notes.append) == "trained from random weights"
