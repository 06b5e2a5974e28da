"""`drjax experiment one-step` (two-step vs one-step, Table 3) at tiny scale, and
config.train.init_from naming backbone weights (a weights folder or "shipped")."""

import contextlib
import io
import json
import math

import jax
import numpy as np
import pytest
from _tiny_backbone import TINY_MODEL, write_tiny_weights

from drjax import checkpoints, cli, loading
from drjax.backbones import learned
from drjax.demo import SMOKE_OVERRIDES
from drjax.errors import CheckpointError
from drjax.experiments import _common, onestep
from drjax.tasks import backbone as backbone_task
from drjax.train import train_and_evaluate

MAX_FINETUNE_STEPS = 4


def backbone_config(*overrides):
    model = [f"--config.model.{k}={tuple(v) if isinstance(v, list) else v}"
             for k, v in TINY_MODEL.items()]
    # Stage 1's network: the later stages add modules (context, edge) TINY_MODEL does not set.
    return _common.load_config(onestep.BACKBONE_CONFIG, model + list(overrides))


@pytest.fixture(scope="module")
def weights(tmp_path_factory):
    return write_tiny_weights(tmp_path_factory.mktemp("weights") / "tiny")


@pytest.fixture(scope="module")
def experiment(weights, tmp_path_factory):
    """The whole experiment through the command line: 10 synthetic 48x96 pairs, 4 refiner
    steps, a 3-step probe and at most 4 fine-tuning steps."""
    out = tmp_path_factory.mktemp("onestep")
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        code = cli.main(["experiment", "one-step", "--out", str(out), "--backbone-checkpoint",
                         str(weights), "--num-examples", "10", "--height", "48", "--width", "96",
                         "--steps", "4", "--probe-steps", "3",
                         "--max-finetune-steps", str(MAX_FINETUNE_STEPS),
                         "--config.eval.max_examples=0",
                         *(f"--config.{o}" for o in SMOKE_OVERRIDES)])
    assert code == 0
    return out, printed.getvalue()


@pytest.mark.slow
def test_the_table_has_four_rows_with_finite_numbers(experiment):
    out, printed = experiment
    report = json.loads((out / "onestep" / "onestep.json").read_text())
    assert tuple(report["rows"]) == onestep.ROWS
    for label, values in report["rows"].items():
        assert all(math.isfinite(values[name]) for name in ("depth_error", "epe", "d1_1px",
                                                            "d1_3px", "kitti_d1")), label
        assert f"| {label} |" in printed
        assert report["seconds"][label] >= 0
    # The two-step and one-step rows are scored on the same held-out scenes.
    assert (report["summaries"]["two_step"]["num_images"]
            == report["summaries"]["one_step"]["num_images"])
    table = (out / "onestep" / "onestep.md").read_text()
    assert table.count("\n| ") == 5 and "Extra training (s)" in table
    assert report["seconds"]["+ DR (two-step)"] > 0


@pytest.mark.slow
def test_the_one_step_backbone_was_fine_tuned_on_depth_from_the_weights(experiment, weights):
    out, _ = experiment
    workdir = out / "runs" / "onestep_backbone"
    saved = checkpoints.read_config(workdir)
    assert saved.task == "backbone" and saved.train.backbone_loss == "depth"
    assert saved.train.init_from == str(weights) and saved.train.learning_rate == 1e-4
    _, tuned, _ = loading.load_for_inference(workdir)
    _, initial, _ = learned.load(weights)
    change = max(float(np.max(np.abs(np.asarray(a) - np.asarray(b))))
                 for a, b in zip(jax.tree.leaves(tuned), jax.tree.leaves(initial), strict=True))
    # Moved, but only by a few small Adam steps: it started from the weights, not afresh.
    assert 0 < change < 1e-2
    marker = json.loads((out / "data" / "synthetic-onestep" / _common.PREPARED_MARKER)
                        .read_text())
    assert marker["options"]["backbone_options"] == {"checkpoint": str(workdir)}
    assert marker["options"]["seed"] == 0 and marker["options"]["num_examples"] == 10


@pytest.mark.slow
def test_the_fine_tuning_steps_come_from_the_probe(experiment):
    out, _ = experiment
    plan = json.loads((out / "runs" / "onestep_backbone" / onestep.PLAN_NAME).read_text())
    assert plan["probe_steps"] == 3 and plan["seconds_per_step"] > 0
    assert plan["budget_seconds"] > 0 and plan["probe_seconds"] > 0
    left = plan["budget_seconds"] - plan["probe_seconds"] - plan["first_step_seconds"]
    assert plan["fitted_steps"] == 3 + int(left / plan["seconds_per_step"])
    assert plan["steps"] == max(3, min(plan["fitted_steps"], MAX_FINETUNE_STEPS)) > 0
    final = _common.finished(out / "runs" / "onestep_backbone", plan["steps"])
    assert final is not None and final["step"] == plan["steps"]


def test_one_step_refuses_sgbm_and_a_data_dir(tmp_path):
    from drjax.experiments.embedded import Setup

    assert cli.main(["experiment", "one-step", "--out", str(tmp_path), "--backbone",
                     "sgbm"]) != 0
    with pytest.raises(ValueError, match="drop --data-dir"):
        onestep.run_one_step(Setup(out=tmp_path, data_dir=str(tmp_path)))


# --- config.train.init_from with backbone weights ---------------------------------------------


def test_init_from_a_weights_folder_gives_its_params(weights, tmp_path):
    params = backbone_task.pretrained_params(str(weights), backbone_config().model)
    _, expected, _ = learned.load(weights)
    for got, want in zip(jax.tree.leaves(params), jax.tree.leaves(expected), strict=True):
        np.testing.assert_array_equal(got, want)
    # Anything else (a training workdir) is left to the trainer's checkpoint restore.
    assert backbone_task.pretrained_params(str(tmp_path), backbone_config().model) is None


def test_init_from_shipped_reads_the_packaged_weights(weights, monkeypatch):
    monkeypatch.setattr(learned, "WEIGHTS_DIR", weights)
    learned.load.cache_clear()
    try:
        params = backbone_task.pretrained_params("shipped", backbone_config().model)
    finally:
        learned.load.cache_clear()
    assert jax.tree.structure(params) == jax.tree.structure(learned.load(weights)[1])


def test_init_from_weights_of_another_model_is_refused_before_any_work(weights, tmp_path):
    config = backbone_config("--config.model.feature_widths=(8,16)",
                             f"--config.train.init_from={weights}")
    with pytest.raises(CheckpointError, match=r"model.feature_widths.*weights' model .*"
                       r"'feature_widths': \[8, 8\].* vs config.model .*\[8, 16\]"):
        train_and_evaluate(config, tmp_path / "run")
    # Nothing written (the folder lock may leave the folder itself, empty).
    assert not list((tmp_path / "run").rglob("*"))


def test_fine_tuning_resumes_from_the_probe_to_the_planned_steps(weights, tmp_path, monkeypatch):
    from drjax.experiments.embedded import Setup

    setup = Setup(out=tmp_path, config="synthetic_paper", backbone="learned",
                  backbone_checkpoint=str(weights))
    workdir = tmp_path / "runs" / "onestep_backbone"
    plan = {"probe_steps": 3, "steps": 50, "learning_rate": 3e-5}
    (workdir).mkdir(parents=True)
    (workdir / onestep.PLAN_NAME).write_text(json.dumps(plan))
    trained = []
    monkeypatch.setattr(_common, "train", lambda config, where: trained.append((config, where)))
    assert onestep.fine_tune(setup, "DATA", workdir, budget_seconds=1.0, probe_steps=3,
                             learning_rate=3e-5, max_steps=None) == plan
    (config, where), = trained  # the probe's checkpoint is resumed to the planned steps
    assert where == workdir and config.train.steps == 50 and config.train.warmup_steps == 5
    assert config.train.backbone_loss == "depth" and config.train.init_from == str(weights)
    assert config.data.dir == "DATA" and tuple(config.data.crop_size) == (128, 256)
    assert config.model.to_dict() == TINY_MODEL and config.eval.max_examples == 0
