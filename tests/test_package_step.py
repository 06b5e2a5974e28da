"""`drjax backbone package` and `drjax refiner package`: --step packages a kept checkpoint other
than the latest, an unknown step is one clear error, and the manifest's init_from is the flat
list of earlier stages (stage 1 first) that the shipped manifests hold, naming no machine path."""

import json
import pathlib
import re
import shutil

import numpy as np
import pytest
from _tiny_backbone import random_params
from _train_fakes import FakeTrainIterator, fake_examples

from drjax import checkpoints, cli, lineage, weights_folder
from drjax.backbones import learned
from drjax.configuration import load_config
from drjax.data.prepare import prepare_dataset
from drjax.errors import InputError
from drjax.tasks.backbone import build_model
from drjax.train import train_and_evaluate

CONFIGS = pathlib.Path(__file__).resolve().parents[1] / "configs"
# What tests/test_no_machine_paths.py refuses in a record, plus the temporary folder of a test.
MACHINE = re.compile(r"(?<![\w.:/~-])/(?:work|root|home/[A-Za-z_][\w.-]*|Users/[\w.-]+|tmp)/")
STEPS = 4
BACKBONE_OVERRIDES = [
    "--config.model.max_disparity=32", "--config.model.feature_widths=(8,8)",
    "--config.model.hourglass_widths=(8,8,8,8)", "--config.model.refine_width=4",
    "--config.data.crop_size=(32,64)", "--config.train.batch_size=4",
    "--config.train.learning_rate=3e-3", "--config.train.warmup_steps=1",
    "--config.train.log_every=2", "--config.train.checkpoint_every=2",
    "--config.train.keep_checkpoints=3", "--config.eval.max_examples=1",
]


def _leaves(params):
    import jax

    return [np.asarray(leaf) for leaf in jax.tree.leaves(params)]


def _manifest(folder) -> dict:
    return json.loads((pathlib.Path(folder) / "manifest.json").read_text())


@pytest.fixture(scope="module")
def backbone_runs(tmp_path_factory):
    """A tiny backbone run from random init (stage1, checkpoints at steps 2 and 4) and, as if
    fine-tuned from it for 2 steps, stage2 (a copy of it whose config names stage1: one
    training only, on 2 cores)."""
    root = tmp_path_factory.mktemp("package_step")
    data = prepare_dataset("synthetic", data_dir=root / "data", num_examples=6, height=48,
                           width=96, seed=1, workers=1, backbone_options={"num_disparities": 32})
    base = f"{CONFIGS}/backbone_synthetic.py:stage=1"
    stage1 = root / "stage1"
    config = load_config(base, BACKBONE_OVERRIDES + [
        f"--config.data.dir={data}", f"--config.train.steps={STEPS}"])
    # The checkpoints a run would keep at steps 2 and 4, written without training (compiling
    # even a tiny DrStereo train step takes a minute on 2 cores): what package reads of them.
    checkpoints.write_config(stage1, config)
    saver = checkpoints.Checkpointer(stage1, keep=3, async_save=False)
    try:
        for step in (2, STEPS):
            saver.save(step, {"params": random_params(build_model(config.model), seed=step),
                              "step": np.int32(step)}, {})
    finally:
        saver.close()
    stage2 = shutil.copytree(stage1, root / "stage2")
    config = json.loads((stage2 / "config.json").read_text())
    config["train"].update(init_from=str(stage1), steps=2)
    (stage2 / "config.json").write_text(json.dumps(config))
    return root, stage1, stage2


def test_backbone_package_step_packages_that_checkpoint(backbone_runs, tmp_path):
    _, stage1, _ = backbone_runs
    assert checkpoints.kept_steps(stage1) == [2, 4]
    assert cli.main(["backbone", "package", "--workdir", str(stage1), "--out",
                     str(tmp_path / "at2"), "--step", "2"]) == 0
    assert cli.main(["backbone", "package", "--workdir", str(stage1), "--out",
                     str(tmp_path / "latest")]) == 0
    at2, latest = _manifest(tmp_path / "at2"), _manifest(tmp_path / "latest")
    assert at2["steps"] == 2 and latest["steps"] == STEPS
    assert at2["init_from"] is None and "total_steps" not in at2  # from random init
    _, params2, _ = learned.load(str(tmp_path / "at2"))
    _, params_latest, _ = learned.load(str(tmp_path / "latest"))
    restored2, _ = checkpoints.restore_params(stage1, step=2)
    for a, b in zip(_leaves(params2), _leaves(restored2), strict=True):
        np.testing.assert_array_equal(a, b)
    assert any(not np.array_equal(a, b)
               for a, b in zip(_leaves(params2), _leaves(params_latest), strict=True))
    for manifest in (at2, latest):
        assert not MACHINE.search(json.dumps(manifest)), manifest


def test_an_unknown_step_names_the_workdir_and_the_kept_steps(backbone_runs, tmp_path):
    _, stage1, _ = backbone_runs
    from drjax.commands.backbone import run_package

    with pytest.raises(InputError, match=r"no checkpoint of step 3 .*steps kept: 2, 4") as info:
        run_package(_args(stage1, tmp_path / "none", 3))
    assert info.value.path == str(stage1)
    assert not (tmp_path / "none").exists()
    with pytest.raises(InputError, match=r"steps kept: 2, 4"):
        learned.package_weights(stage1, tmp_path / "none", step=7)
    assert cli.main(["backbone", "package", "--workdir", str(stage1), "--out",
                     str(tmp_path / "none"), "--step", "3"]) != 0  # the CLI reports it


def _args(workdir, out, step):
    import argparse

    return argparse.Namespace(workdir=str(workdir), out=str(out), step=step, made_by=None,
                              wall_seconds=None, evaluation=None)


def test_a_fine_tuned_backbone_records_a_flat_init_from_without_machine_paths(backbone_runs,
                                                                                tmp_path):
    _, stage1, stage2 = backbone_runs
    assert cli.main(["backbone", "package", "--workdir", str(stage2), "--out",
                     str(tmp_path / "w2"), "--step", "2", "--stage", "2",
                     "--stage-config", "configs/backbone_synthetic.py:stage=2"]) == 0
    manifest = _manifest(tmp_path / "w2")
    assert manifest["stage"] == "2"
    assert manifest["stage_config"] == "configs/backbone_synthetic.py:stage=2"
    stages = manifest["init_from"]
    assert isinstance(stages, list) and len(stages) == 1
    (first,) = stages
    assert "init_from" not in first and first["stage"] == "1"
    assert first["steps"] == first["total_steps"] == STEPS and first["data_seed"] == 1
    assert first["weights_hash"] == learned.weights_fingerprint(stage1)
    assert first["workdir"] == stage1.name  # relative to the run area, not an absolute path
    assert manifest["steps"] == 2 and manifest["total_steps"] == 2 + STEPS
    assert not MACHINE.search(json.dumps(manifest)), manifest
    # Packaged on top of those weights, the chain stays flat: stage 1 first.
    stage3 = tmp_path / "stage3"
    config = checkpoints.read_config(stage2).to_dict()
    config["train"].update(init_from=str(tmp_path / "w2"), steps=5)
    stage3.mkdir()
    (stage3 / "config.json").write_text(json.dumps(config))
    from drjax.commands.backbone import _previous_stage

    flat = lineage.flatten(_previous_stage(str(tmp_path / "w2")))
    assert [s["stage"] for s in flat] == ["1", "2"] and all("init_from" not in s for s in flat)
    assert [s["total_steps"] for s in flat] == [STEPS, STEPS + 2]
    assert flat[0]["workdir"] == stage1.name and flat[1]["weights"] == str(tmp_path / "w2")


def test_flatten_keeps_a_shipped_flat_list_in_front():
    nested = {"steps": 3, "total_steps": 13, "init_from": {
        "steps": 5, "total_steps": 10, "init_from": [
            {"stage": "1", "steps": 2, "total_steps": 2},
            {"stage": "2", "steps": 3, "total_steps": 5}]}}
    flat = lineage.flatten(nested)
    assert [s["stage"] for s in flat] == ["1", "2", "3", "4"]
    assert [s["total_steps"] for s in flat] == [2, 5, 10, 13]
    assert lineage.flatten(None) is None
    assert lineage.previous_total_steps(flat) == 13
    assert lineage.previous_total_steps({"total_steps": 4}) == 4


def test_portable_makes_absolute_paths_relative(tmp_path, monkeypatch):
    checkout, area = tmp_path / "checkout", tmp_path / "elsewhere"
    checkout.mkdir()
    monkeypatch.chdir(checkout)
    manifest = {"data": str(checkout / "runs" / "d"), "n": 3, "url": "https://x.org/docs/a",
                "cmd": f"drjax train --workdir {area / 'w'} --config.data.dir={checkout}/runs/d",
                "other": ["/" + "work/far/away/name"]}
    assert weights_folder.portable(manifest, run_area=area) == {
        "data": "runs/d", "n": 3, "url": "https://x.org/docs/a",
        "cmd": "drjax train --workdir w --config.data.dir=runs/d", "other": ["name"]}


def _train_refiner(workdir, *overrides):
    config = load_config(f"{CONFIGS}/smoke.py", ["--config.eval.max_examples=1", *overrides])
    train_and_evaluate(config, workdir, train_iterator=FakeTrainIterator(batch_size=4),
                       eval_examples=lambda: fake_examples(1))


def test_refiner_package_step_and_a_flat_init_from(tmp_path):
    run = tmp_path / "run"
    _train_refiner(run)  # 6 steps, checkpoints kept at 4 and 6
    assert checkpoints.kept_steps(run) == [4, 6]
    assert cli.main(["refiner", "package", "--workdir", str(run), "--out",
                     str(tmp_path / "at4"), "--step", "4"]) == 0
    at4 = _manifest(tmp_path / "at4")
    assert at4["steps"] == 4 and "init_from" not in at4
    from drjax.models import pretrained

    params4 = pretrained.load_params(tmp_path / "at4", load_config(f"{CONFIGS}/smoke.py").model)
    restored4, _ = checkpoints.restore_params(run, step=4)
    latest, _ = checkpoints.restore_params(run)
    for a, b in zip(_leaves(params4), _leaves(restored4), strict=True):
        np.testing.assert_array_equal(a, b)
    assert any(not np.array_equal(a, b)
               for a, b in zip(_leaves(params4), _leaves(latest), strict=True))
    with pytest.raises(InputError, match=r"no checkpoint of step 5 .*steps kept: 4, 6"):
        pretrained.package(run, tmp_path / "none", step=5)
    # Fine-tuned from the run: a flat list naming it relative to the run area.
    _train_refiner(tmp_path / "tuned", f"--config.train.init_from={run}",
                   "--config.train.steps=2")
    assert cli.main(["refiner", "package", "--workdir", str(tmp_path / "tuned"),
                     "--out", str(tmp_path / "tuned_weights")]) == 0
    tuned = _manifest(tmp_path / "tuned_weights")
    assert isinstance(tuned["init_from"], list) and len(tuned["init_from"]) == 1
    (first,) = tuned["init_from"]
    assert first["from"] == "run" and first["stage"] == "1" and first["steps"] == 6
    assert first["weights_hash"] == weights_folder.fingerprint(latest)
    assert tuned["total_steps"] == 2 + 6
    assert not MACHINE.search(json.dumps(tuned)), tuned
