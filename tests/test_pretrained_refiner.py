"""The pretrained refiner: packaging a run as a weights folder, fine-tuning from it
(config.train.init_from), the shipped weights, and the errors for wrong or missing weights."""

import json
import shutil

import jax
import numpy as np
import pytest
from _train_fakes import FakeTrainIterator, fake_examples

from drjax import checkpoints, cli, lineage
from drjax.configuration import load_config
from drjax.errors import CheckpointError
from drjax.models import pretrained
from drjax.train import train_and_evaluate


def _train(workdir, *overrides):
    config = load_config("configs/smoke.py", ["--config.eval.max_examples=1", *overrides])
    train_and_evaluate(config, workdir, train_iterator=FakeTrainIterator(batch_size=4),
                       eval_examples=lambda: fake_examples(1))
    return config


@pytest.fixture(scope="module")
def weights(tmp_path_factory):
    root = tmp_path_factory.mktemp("pretrained")
    _train(root / "run")
    out = root / "weights"
    assert cli.main(["refiner", "package", "--workdir", str(root / "run"), "--out", str(out),
                     "--command", "made by the test", "--wall-seconds", "1.5"]) == 0
    return root / "run", out


def _head(params):
    return np.asarray(params["UNet_0"]["residual_head"]["kernel"])


def test_package_writes_the_latest_params_and_a_manifest(weights):
    run, out = weights
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["architecture"] == "DepthRefiner"
    assert manifest["model"]["features"] == [8, 16]
    assert manifest["steps"] == 6 and manifest["made_by"] == "made by the test"
    assert manifest["train_wall_seconds"] == 1.5
    assert manifest["data_seed"] == load_config("configs/smoke.py").seed  # no data set: config's
    trained, _ = checkpoints.restore_params(run)
    assert manifest["num_parameters"] == sum(np.size(v) for v in jax.tree.leaves(trained))
    config = load_config("configs/smoke.py")
    loaded = pretrained.load_params(out, config.model)
    np.testing.assert_array_equal(_head(loaded), _head(trained))


def test_the_backbone_record_names_no_folder_of_the_machine(weights, tmp_path):
    run, _ = weights
    copy = tmp_path / "run"
    shutil.copytree(run, copy)
    data = tmp_path / "elsewhere" / "refdata72"  # beside the run, outside the checkout
    (copy / checkpoints.BACKBONE_RECORD_NAME).write_text(json.dumps(
        {"checkpoint": None, "data_dir": str(data.absolute()), "name": "learned"}))
    assert cli.main(["refiner", "package", "--workdir", str(copy), "--out",
                     str(tmp_path / "out")]) == 0
    manifest = json.loads((tmp_path / "out" / "manifest.json").read_text())
    # Relative to the folder holding the run, as every other path of the manifest.
    assert manifest["backbone"] == {"checkpoint": None, "data_dir": "elsewhere/refdata72",
                                    "name": "learned"}


def test_fine_tuning_starts_from_the_weights_folder(weights, tmp_path):
    run, out = weights
    tiny = ("--config.train.steps=2", "--config.train.learning_rate=1e-12")
    config = _train(tmp_path / "tuned", f"--config.train.init_from={out}", *tiny)
    _train(tmp_path / "scratch", *tiny)
    tuned, _ = checkpoints.restore_params(tmp_path / "tuned")
    scratch, _ = checkpoints.restore_params(tmp_path / "scratch")
    start, _ = checkpoints.restore_params(run)
    # A vanishing learning rate: the fine-tuned run still holds the packaged weights, while
    # the run from random weights keeps its zero-initialised head.
    assert float(np.abs(_head(start)).max()) > 1e-4
    np.testing.assert_allclose(_head(tuned), _head(start), atol=1e-8)
    assert float(np.abs(_head(scratch)).max()) < 1e-8
    assert config.train.init_from == str(out)


def test_a_packaged_fine_tuned_run_records_the_stage_it_started_from(weights, tmp_path):
    run, out = weights
    copy = shutil.copytree(out, tmp_path / "copy")
    _train(tmp_path / "stage2", f"--config.train.init_from={copy}", "--config.train.steps=2")
    # The run saved the manifest it started from; weights replaced later do not rewrite it.
    assert lineage.started_from(tmp_path / "stage2") == json.loads((out / "manifest.json")
                                                                     .read_text())
    replaced = json.loads((copy / "manifest.json").read_text())
    (copy / "manifest.json").write_text(json.dumps({**replaced, "made_by": "replaced later"}))
    _train(tmp_path / "from_run", f"--config.train.init_from={run}", "--config.train.steps=2")
    for workdir in ("stage2", "from_run"):
        assert cli.main(["refiner", "package", "--workdir", str(tmp_path / workdir),
                         "--out", str(tmp_path / f"{workdir}_weights")]) == 0
    stage2 = json.loads((tmp_path / "stage2_weights" / "manifest.json").read_text())
    assert stage2["steps"] == 2
    # init_from: a flat list, stage 1 first, folders named relative to the run area.
    (previous,) = stage2["init_from"]
    assert previous["from"] == copy.name
    assert previous["made_by"] == "made by the test"
    assert previous["steps"] == 6
    assert previous["data_seed"] == load_config("configs/smoke.py").seed  # the stage's scenes
    assert stage2["total_steps"] == 8 == pretrained.training_steps(stage2)
    from_run = json.loads((tmp_path / "from_run_weights" / "manifest.json").read_text())
    (previous,) = from_run["init_from"]
    assert previous["from"] == run.name
    assert previous["planned_steps"] == 6 == previous["steps"]
    assert from_run["total_steps"] == 8
    first = json.loads((out / "manifest.json").read_text())
    assert "init_from" not in first and pretrained.training_steps(first) == 6
    # A run from a run from a run: every stage stays on record, back to random init.
    _train(tmp_path / "stage3", f"--config.train.init_from={tmp_path / 'from_run'}",
           "--config.train.steps=3")
    assert cli.main(["refiner", "package", "--workdir", str(tmp_path / "stage3"),
                     "--out", str(tmp_path / "stage3_weights")]) == 0
    stage3 = json.loads((tmp_path / "stage3_weights" / "manifest.json").read_text())
    first, second = stage3["init_from"]
    assert first["from"] == run.name and second["from"] == "from_run"
    assert "init_from" not in first and "init_from" not in second
    assert [first["stage"], second["stage"]] == ["1", "2"]
    assert second["total_steps"] == 8
    assert stage3["total_steps"] == 3 + 2 + 6 == pretrained.training_steps(stage3)


def test_packaging_a_loop_of_fine_tuned_runs_names_the_run(weights, tmp_path):
    from drjax.commands.refiner import _init_from_record

    run, _ = weights
    saved = json.loads((run / "config.json").read_text())
    for name, parent in (("a", tmp_path / "b"), ("b", tmp_path / "a")):  # a <- b <- a
        (tmp_path / name).mkdir()
        saved["train"]["init_from"] = str(parent)
        (tmp_path / name / "config.json").write_text(json.dumps(saved))
    with pytest.raises(CheckpointError, match=r"/b: config.train.init_from runs in a loop"):
        _init_from_record(str(tmp_path / "b"))


def test_weights_of_another_model_are_refused_naming_the_keys(weights, tmp_path):
    _, out = weights
    with pytest.raises(CheckpointError, match=r"model.features: saved \[8, 16\] vs \[8, 32\]"):
        _train(tmp_path / "other", f"--config.train.init_from={out}",
               "--config.model.features=(8, 32)")
    assert not (tmp_path / "other" / "checkpoints").exists() or not any(
        (tmp_path / "other" / "checkpoints").iterdir())


def test_damaged_or_foreign_weights_name_the_file(weights, tmp_path):
    _, out = weights
    broken = tmp_path / "broken"
    broken.mkdir()
    (broken / "manifest.json").write_text((out / "manifest.json").read_text())
    (broken / "params.msgpack").write_bytes(b"\x00\x01garbage")
    config = load_config("configs/smoke.py")
    with pytest.raises(CheckpointError, match=r"params.msgpack: .*(do not fit|cannot read)"):
        pretrained.load_params(broken, config.model)
    manifest = json.loads((out / "manifest.json").read_text())
    (broken / "manifest.json").write_text(json.dumps({**manifest, "architecture": "DrStereo"}))
    with pytest.raises(CheckpointError, match="not a DepthRefiner refiner .*'DrStereo'"):
        pretrained.load_params(broken, config.model)


def test_shipped_refiner_fits_the_demo_config_and_says_what_made_it():
    from drjax.experiments import _common

    folder = pretrained.resolve(pretrained.SHIPPED)
    assert folder == pretrained.WEIGHTS_DIR
    manifest = pretrained.read_manifest(folder)
    for key in ("made_by", "steps", "machine", "train_wall_seconds", "data", "backbone"):
        assert manifest.get(key), key
    assert manifest["backbone"]["name"] == "learned"
    assert manifest["data"]["seed"] not in (0, 1)  # not the demo's scenes nor the backbone's
    config = _common.load_config("synthetic_paper_finetune")
    assert config.train.init_from == pretrained.SHIPPED
    params = pretrained.load_params(folder, config.model)
    assert float(np.abs(_head(params)).max()) > 0  # trained: the zero-initialised head moved
    assert (folder / "params.msgpack").stat().st_size < 20e6


def test_missing_shipped_refiner_says_how_to_reinstall(monkeypatch, tmp_path):
    monkeypatch.setattr(pretrained, "WEIGHTS_DIR", tmp_path / "gone")
    with pytest.raises(CheckpointError, match="shipped refiner weights are missing.*reinstall"):
        pretrained.resolve(pretrained.SHIPPED)
    assert pretrained.resolve(tmp_path) is None  # a folder without a manifest: a workdir

