"""Checkpoints: loading for inference, half-written and leftover checkpoints, the saved config."""

import json
import shutil

import jax
import numpy as np
import pytest
from _train_fakes import FakeTrainIterator, fake_examples

from drjax import checkpoints, loading
from drjax.configuration import load_config, to_json
from drjax.errors import CheckpointError
from drjax.models import DepthRefiner
from drjax.train import train_and_evaluate


def _train(workdir):
    config = load_config("configs/smoke.py", ["--config.eval.max_examples=1"])
    train_and_evaluate(config, workdir, train_iterator=FakeTrainIterator(batch_size=4),
                       eval_examples=lambda: fake_examples(1))
    return config


@pytest.fixture(scope="module")
def workdir(tmp_path_factory):
    path = tmp_path_factory.mktemp("ckpt") / "run"
    _train(path)
    return path


def test_load_for_inference_restores_latest_params_on_one_device(workdir):
    model, params, config = loading.load_for_inference(workdir)
    assert isinstance(model, DepthRefiner) and model.features == (8, 16)
    assert config.train.steps == 6
    leaves = jax.tree.leaves(params)
    assert all(leaf.sharding.device_set == {jax.local_devices()[0]} for leaf in leaves)
    # Trained: the zero-initialised head has moved.
    assert float(np.abs(np.asarray(params["UNet_0"]["residual_head"]["kernel"])).max()) > 0


def test_half_written_checkpoint_gives_a_clear_error(workdir, tmp_path):
    broken = tmp_path / "broken"
    shutil.copytree(workdir, broken)
    state_dir = broken / "checkpoints" / "6" / "state"
    for path in state_dir.rglob("*"):  # a copy that stopped half way: data files empty
        if path.is_file() and "metadata" not in path.name:
            path.write_bytes(b"")
    with pytest.raises(CheckpointError, match=r"checkpoints/6: checkpoint is incomplete, corrupt"):
        loading.load_for_inference(broken)
    with pytest.raises(CheckpointError, match="delete this step directory"):
        _train(broken)  # resuming says the same, before any step


def test_leftover_of_a_killed_save_is_ignored(workdir, tmp_path):
    copy = tmp_path / "copy"
    shutil.copytree(workdir, copy)
    leftover = copy / "checkpoints" / "8.orbax-checkpoint-tmp-1700000000"
    (leftover / "state").mkdir(parents=True)
    (leftover / "state" / "junk").write_bytes(b"\x00" * 10)
    checkpointer = checkpoints.Checkpointer(copy)
    try:
        assert checkpointer.latest_step() == 6
    finally:
        checkpointer.close()
    _, params, _ = loading.load_for_inference(copy)  # step 6, not the half-written 8
    assert len(jax.tree.leaves(params)) > 0


def test_saved_config_is_the_resolved_config(workdir, tmp_path):
    config = load_config("configs/smoke.py", ["--config.eval.max_examples=1"])
    assert json.loads((workdir / "config.json").read_text()) == json.loads(to_json(config))
    assert not list(workdir.glob("*.tmp"))
    with pytest.raises(CheckpointError, match="no saved config"):
        checkpoints.read_config(tmp_path)
    (tmp_path / "config.json").write_text("{not json")
    with pytest.raises(CheckpointError, match="config.json: saved config is not valid JSON"):
        loading.load_for_inference(tmp_path)


def test_workdir_without_checkpoint_is_refused(tmp_path):
    config = load_config("configs/smoke.py")
    checkpoints.write_config(tmp_path, config)
    with pytest.raises(CheckpointError, match="no complete checkpoint found"):
        loading.load_for_inference(tmp_path)


def test_model_key_added_later_reads_as_its_default_and_a_change_is_named():
    config = load_config("configs/smoke.py")
    older = config.to_dict()
    del older["model"]["residual_activation"]  # written before the key existed
    loading.require_same_model(load_config("configs/smoke.py"), config, where="old")
    from ml_collections import ConfigDict
    loading.require_same_model(ConfigDict(older), config, where="old")
    changed = load_config("configs/smoke.py", ["--config.model.residual_activation=expm1"])
    with pytest.raises(CheckpointError, match="old: .*model.residual_activation: saved 'linear' "
                                              "vs 'expm1'"):
        loading.require_same_model(ConfigDict(older), changed, where="old")


def test_same_backbone_weights_trusts_content_hashes_over_paths(tmp_path):
    from _tiny_backbone import write_tiny_weights

    from drjax.backbones import learned

    assert checkpoints.same_backbone_weights(None, None)
    assert not checkpoints.same_backbone_weights(None, "w")
    # New weights under the same name (new shipped weights, a retrained folder) differ.
    assert not checkpoints.same_backbone_weights(None, None, fingerprints=("aa", "bb"))
    assert checkpoints.same_backbone_weights("x/../w", "w", fingerprints=(None, "bb"))
    folder = write_tiny_weights(tmp_path / "w")
    record = {"checkpoint": str(folder), "weights": learned.weights_fingerprint(str(folder))}
    assert learned.recorded_on_weights(record, str(folder))
    assert not learned.recorded_on_weights({**record, "weights": "0" * 16}, str(folder))
    assert learned.recorded_on_weights({"checkpoint": None}, None)  # older records: paths
