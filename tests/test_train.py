"""Training: metrics files, exact resume, determinism, fine-tuning and the errors before step 1."""

import json
import os
import signal
import subprocess
import sys
import time

import jax
import numpy as np
import pytest
from _train_fakes import FakeTrainIterator, fake_examples, make_batch
from tensorboardX.proto import event_pb2

from drjax import checkpoints, cli, loading, train, train_metrics
from drjax.configuration import load_config
from drjax.errors import CheckpointError, ConfigError, DrjaxError, InputError
from drjax.metrics_writer import MetricsWriter, read_jsonl
from drjax.train import train_and_evaluate

CONFIG = "configs/smoke.py"


def smoke_config(*overrides):
    return load_config(CONFIG, list(overrides))


def run(config, workdir, iterator=None):
    iterator = iterator or FakeTrainIterator(batch_size=config.train.batch_size,
                                             crop_size=config.data.crop_size, seed=config.seed)
    return train_and_evaluate(config, workdir, train_iterator=iterator,
                              eval_examples=lambda: fake_examples(2))


def final_params(workdir):
    params, _ = checkpoints.restore_params(workdir)
    return jax.tree.map(np.asarray, params)


def assert_identical(a, b):
    leaves_a, leaves_b = jax.tree.leaves(a), jax.tree.leaves(b)
    assert len(leaves_a) == len(leaves_b)
    for x, y in zip(leaves_a, leaves_b, strict=True):
        np.testing.assert_array_equal(x, y)


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    workdir = tmp_path_factory.mktemp("run") / "a"
    result = run(smoke_config(), workdir)
    return workdir, result


def test_run_writes_metrics_config_checkpoints_and_scores(trained):
    workdir, result = trained
    records = read_jsonl(workdir)
    assert [r["step"] for r in records if "train/loss" in r] == [2, 4, 6]
    assert all(np.isfinite(r["train/loss"]) and r["train/epe"] >= 0 for r in records
               if "train/loss" in r)
    assert records[-1]["heldout/num_examples"] == 2
    assert any(name.startswith("events.out.tfevents") for name in
               os.listdir(workdir / "tensorboard"))
    saved = json.loads((workdir / "config.json").read_text())
    assert saved["train"]["steps"] == 6 and saved["model"]["features"] == [8, 16]
    assert sorted(os.listdir(workdir / "checkpoints")) == ["4", "6"]  # keep_checkpoints = 2
    assert result["step"] == 6
    assert 0 < result["heldout/loss"] < 1 and result["heldout/loss_backbone"] > 0
    assert json.loads((workdir / "final_metrics.json").read_text())["step"] == 6


def test_same_seed_and_config_give_bit_identical_parameters(trained, tmp_path):
    run(smoke_config(), tmp_path / "b")
    assert_identical(final_params(trained[0]), final_params(tmp_path / "b"))
    run(smoke_config("--config.seed=1"), tmp_path / "c")
    assert not np.array_equal(jax.tree.leaves(final_params(tmp_path / "b"))[0],
                              jax.tree.leaves(final_params(tmp_path / "c"))[0])


class _Crash(Exception):
    pass


class CrashingIterator(FakeTrainIterator):
    def __init__(self, *args, crash_at, **kwargs):
        super().__init__(*args, **kwargs)
        self.crash_at = crash_at

    def __next__(self):
        if self.position == self.crash_at:
            raise _Crash(f"simulated fault before batch {self.position}")
        return super().__next__()


def test_interrupted_run_resumes_to_identical_parameters(trained, tmp_path):
    config = smoke_config()
    with pytest.raises(_Crash):
        run(config, tmp_path, CrashingIterator(batch_size=4, crop_size=(32, 64), crash_at=5))
    assert checkpoints.Checkpointer(tmp_path).latest_step() == 4
    result = run(config, tmp_path)  # a fresh iterator: its position comes from the checkpoint
    assert result["step"] == 6
    assert_identical(final_params(trained[0]), final_params(tmp_path))
    steps = [r["step"] for r in read_jsonl(tmp_path) if "train/loss" in r]
    assert steps == [2, 4, 6]  # records after the checkpoint were dropped, not duplicated


def test_fine_tuning_starts_from_the_other_workdirs_parameters(trained, tmp_path):
    config = smoke_config(f"--config.train.init_from={trained[0]}", "--config.train.log_every=1")
    run(config, tmp_path / "tuned")
    first_loss = read_jsonl(tmp_path / "tuned")[0]["train/loss"]  # before step 1's update
    model, params, _ = loading.load_for_inference(trained[0])
    batch = make_batch(config.seed, 0, batch_size=4, height=32, width=64)
    outputs = jax.jit(model.apply)({"params": params}, **train_metrics.model_inputs(batch))
    expected = train_metrics.score(outputs, batch, mode="multiplicative", max_depth=100.0)["loss"]
    identity = train_metrics.score(dict(outputs, residual=0 * outputs["residual"]), batch,
                                   mode="multiplicative", max_depth=100.0)["loss"]
    assert first_loss == pytest.approx(float(expected), rel=1e-5)
    assert abs(float(expected) - float(identity)) > 1e-5  # a fresh model would score this
    other = smoke_config(f"--config.train.init_from={trained[0]}", "--config.model.features=(8,8)")
    with pytest.raises(CheckpointError, match=r"model.features: saved \[8, 16\] vs \[8, 8\]"):
        run(other, tmp_path / "other")


def test_workdir_of_another_model_is_refused(trained):
    config = smoke_config("--config.model.extra_inputs=backbone_valid")
    with pytest.raises(CheckpointError, match="different model.*model.extra_inputs"):
        run(config, trained[0])


def test_non_finite_loss_stops_with_the_step(tmp_path):
    class PoisonedIterator(FakeTrainIterator):
        def __next__(self):
            batch = super().__next__()
            if self.position == 3:
                batch["left"][:] = np.nan
            return batch

    config = smoke_config()
    with pytest.raises(DrjaxError, match="non-finite loss .* at step 3"):
        run(config, tmp_path, PoisonedIterator(batch_size=4, crop_size=(32, 64)))


def test_errors_before_training(tmp_path):
    with pytest.raises(ConfigError, match="batch_size=6 is not divisible by the 4 devices"):
        run(smoke_config("--config.train.batch_size=6"), tmp_path)

    class NoValidity(FakeTrainIterator):
        def __next__(self):
            batch = super().__next__()
            del batch["backbone_valid"]
            return batch

    config = smoke_config("--config.model.extra_inputs=backbone_valid")
    with pytest.raises(InputError, match=r"lacks features \['backbone_valid'\]"):
        run(config, tmp_path, NoValidity(batch_size=4, crop_size=(32, 64)))
    assert checkpoints.Checkpointer(tmp_path).latest_step() is None


def test_metrics_writer_writes_jsonl_and_tensorboard_scalars(tmp_path):
    with MetricsWriter(tmp_path) as writer:
        writer.write(3, {"train/loss": 0.25, "train/epe": float("nan")})
    assert read_jsonl(tmp_path) == [{"step": 3, "train/loss": 0.25, "train/epe": "nan"}]
    (events,) = (tmp_path / "tensorboard").iterdir()
    scalars = {}
    data = events.read_bytes()
    while data:  # TFRecord framing: u64 length, u32 crc, payload, u32 crc
        length = int.from_bytes(data[:8], "little")
        event = event_pb2.Event.FromString(data[12:12 + length])
        for value in event.summary.value:
            scalars[(value.tag, event.step)] = value.simple_value
        data = data[16 + length:]
    assert scalars[("train/loss", 3)] == pytest.approx(0.25)
    assert MetricsWriter(tmp_path / "quiet", enabled=False).write(1, {"a": 1.0}) is None
    assert not (tmp_path / "quiet").exists()  # processes other than 0 write nothing


def test_cli_rejects_unknown_config_key(tmp_path, capsys):
    code = cli.main(["train", "--config", CONFIG, "--workdir", str(tmp_path),
                     "--config.train.stepz=3"])
    assert code == 2
    err = capsys.readouterr().err.strip()
    assert err == ("drjax train: error: unknown config key 'train.stepz'; did you mean "
                   "train.steps, train.warmup_steps, train?")


STEPS = ("--config.train.steps=24", "--config.train.checkpoint_every=4",
         "--config.train.log_every=4", "--config.eval.max_examples=0")


def test_sigkill_during_drjax_train_then_rerun_ends_identical(tmp_path):
    """`drjax train` killed with SIGKILL after its first checkpoint, then the same command again,
    ends with the parameters of an uninterrupted run."""
    # Later runs load the first run's compiled step instead of compiling it again.
    env = dict(os.environ, JAX_COMPILATION_CACHE_DIR=str(tmp_path / "jax_cache"),
               JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS="0")

    def command(workdir, *extra):
        return [sys.executable, "-m", "drjax", "train", "--config", CONFIG,
                "--workdir", str(tmp_path / workdir), *STEPS, *extra]

    # From nothing: the smoke config prepares its own synthetic data set.
    uninterrupted = subprocess.run(command("uninterrupted"), capture_output=True, text=True,
                                   timeout=300, env=env)
    assert uninterrupted.returncode == 0, uninterrupted.stderr
    assert "step=24" in uninterrupted.stdout
    killed = command("killed", f"--config.data.dir={tmp_path / 'uninterrupted' / 'data'}")
    first_checkpoint = tmp_path / "killed" / "checkpoints" / "4"
    process = subprocess.Popen(killed, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=env)
    deadline = time.monotonic() + 120
    while not first_checkpoint.is_dir() and process.poll() is None:
        assert time.monotonic() < deadline, "no checkpoint appeared"
        time.sleep(0.005)
    process.send_signal(signal.SIGKILL)
    stderr = process.communicate(timeout=60)[1].decode()
    assert process.returncode == -signal.SIGKILL, stderr
    killed_at = checkpoints.Checkpointer(tmp_path / "killed").latest_step()
    assert killed_at is not None and 4 <= killed_at < 24

    rerun = subprocess.run(killed, capture_output=True, text=True, timeout=300, env=env)
    assert rerun.returncode == 0, rerun.stderr
    assert "step=24" in rerun.stdout
    assert_identical(final_params(tmp_path / "uninterrupted"), final_params(tmp_path / "killed"))


def test_depth_weighted_loss_is_depth_error_in_units_of_mean_depth():
    batch = make_batch(0, 0, batch_size=2, height=8, width=16)
    depth_backbone = batch["focal"][:, None, None] * batch["baseline"][:, None, None] / (
        batch["disparity_backbone"])
    residual = np.linspace(-0.2, 0.2, depth_backbone.size, dtype=np.float32).reshape(
        depth_backbone.shape)

    def loss(scale):
        scaled = dict(batch, depth_gt=batch["depth_gt"] * scale)
        outputs = {"depth": scale * depth_backbone * (1 + residual), "residual": residual,
                   "depth_backbone": scale * depth_backbone}
        return float(train_metrics.score(outputs, scaled, mode="multiplicative", max_depth=1e4,
                                         loss_weighting="depth")["loss"])

    mask = np.asarray(train_metrics.training_mask(batch, max_depth=1e4))
    error = np.abs(batch["depth_gt"] - depth_backbone * (1 + residual))
    mean_depth = np.array([depth_backbone[i][mask[i]].mean() for i in range(2)])[:, None, None]
    expected = (error / mean_depth)[mask].mean()
    assert loss(1.0) == pytest.approx(expected, rel=1e-4)
    assert loss(7.0) == pytest.approx(expected, rel=1e-4)  # calibration-invariant
    with pytest.raises(ConfigError, match="loss_weighting must be one of"):
        train.compiled_train_step(smoke_config("--config.train.loss_weighting=inverse"), None)
    with pytest.raises(ConfigError, match="'depth' needs model.mode='multiplicative'"):
        train.compiled_train_step(smoke_config("--config.train.loss_weighting=depth",
                                               "--config.model.mode=additive"), None)


def test_tasks_are_looked_up_by_name_and_old_config_form_still_works():
    from drjax import tasks
    from drjax.tasks import backbone, refiner

    assert tasks.get_task("backbone") is backbone and tasks.get_task("refiner") is refiner
    assert tasks.get_task() is refiner  # a config without config.task trains the refiner
    assert tasks.get_task({"task": "backbone"}) is backbone and tasks.get_task({}) is refiner
    with pytest.raises(ConfigError, match="config.task must be one of"):
        tasks.get_task("segmenter")
