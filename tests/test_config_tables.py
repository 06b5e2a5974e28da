"""The stage tables of configs/backbone_synthetic.py and configs/refiner_pretrain.py: `FILE.py:ARG`
loading, and each row against the config the shipped weights' manifests recorded for it."""

import json
import pathlib

import pytest

from drjax.configuration import load_config, split_config_arg
from drjax.errors import ConfigError

REPO = pathlib.Path(__file__).resolve().parents[1]
CONFIGS = REPO / "configs"
BACKBONE = REPO / "drjax" / "backbones" / "weights" / "manifest.json"
REFINER = REPO / "drjax" / "models" / "weights" / "manifest.json"


def _comparable(config: dict) -> dict:
    """A config as JSON, without what names the machine's folders (data.dir, train.init_from)."""
    config = json.loads(json.dumps(config))
    config["data"].pop("dir")
    config["train"].pop("init_from")
    return config


def test_a_config_argument_picks_a_row_and_bad_ones_are_named():
    assert split_config_arg("configs/x.py:stage=3") == (pathlib.Path("configs/x.py"), "stage=3")
    assert split_config_arg("configs/x.py") == (pathlib.Path("configs/x.py"), None)
    first = load_config(f"{CONFIGS}/backbone_synthetic.py:stage=1", ["--config.train.steps=7"])
    assert first.train.steps == 7 and first.seed == 1 and not first.model.in_view_channels
    with pytest.raises(ConfigError, match=r"backbone_synthetic.py: get_config\('stage=99'\): no "
                                          "stage '99'"):
        load_config(f"{CONFIGS}/backbone_synthetic.py:stage=99")
    with pytest.raises(ConfigError, match="unknown argument"):
        load_config(f"{CONFIGS}/refiner_pretrain.py:steps=3")
    with pytest.raises(ConfigError, match=r"smoke.py: get_config\('stage=1'\)"):
        load_config(f"{CONFIGS}/smoke.py:stage=1")  # a config without a table takes no argument


def test_each_refiner_row_is_the_config_its_shipped_stage_recorded():
    manifest = json.loads(REFINER.read_text())
    stages = [*manifest["init_from"], manifest]
    assert [int(stage["stage"]) for stage in stages] == list(range(1, 18))
    for stage in stages:
        row = load_config(f"{CONFIGS}/{stage['stage_config'].removeprefix('configs/')}")
        assert _comparable(row.to_dict()) == _comparable(stage["config"]), stage["stage"]
        assert stage["steps"] == row.train.steps
    assert load_config(CONFIGS / "refiner_pretrain.py").to_dict() == load_config(
        CONFIGS / "refiner_pretrain.py:stage=17").to_dict()  # the default row is the last


def test_the_default_backbone_row_is_the_shipped_stage_and_candidates_are_not_shipped():
    manifest = json.loads(BACKBONE.read_text())
    shipped = load_config(CONFIGS / "backbone_synthetic.py")
    recorded = _comparable(manifest["config"])
    assert _comparable(shipped.to_dict()) == recorded
    assert manifest["stage_config"] == "configs/backbone_synthetic.py:stage=21"
    named = {stage["stage"] for stage in manifest["init_from"]}
    assert named == {str(n) for n in range(1, 21)}
    occluded = load_config(CONFIGS / "backbone_synthetic.py:stage=occluded")
    per_image = load_config(CONFIGS / "backbone_synthetic.py:stage=per_image")
    assert occluded.train.occluded_weight == 3.0 and shipped.train.occluded_weight == 1.0
    assert per_image.train.loss_reduction == "image"


def test_drstereo_with_no_arguments_is_the_shipped_network():
    from drjax.backbones.learned import build_model
    from drjax.backbones.stereo_net import UNSET_MEANS, DrStereo

    manifest = json.loads(BACKBONE.read_text())
    assert build_model(manifest["model"]) == DrStereo()
    # A config.model that leaves the later additions out still means the stage-1 network.
    first = build_model(load_config(CONFIGS / "backbone_synthetic.py:stage=1").model)
    assert not (first.in_view_channels or first.context_refine or first.stacked_aggregation
                or first.edge_refine) and first.mode_window == UNSET_MEANS["mode_window"] == 0


def test_the_flat_shipped_manifests_name_every_stage_and_its_scenes():
    from drjax.backbones import paired

    manifest = json.loads(BACKBONE.read_text())
    assert paired.training_seeds(manifest) == {1, 5, 6, 7, 8, 10, 12, 14, 17, 20, 47, 53, 71, 74}
    nested = {"data_seed": 53, "init_from": {"data_seed": 47, "init_from": [{"data_seed": 1}]}}
    assert paired.training_seeds(nested) == {53, 47, 1}  # packaged on top of a flat manifest
    for path in (BACKBONE, REFINER):
        manifest = json.loads(path.read_text())
        for stage in manifest["init_from"]:
            assert "init_from" not in stage  # flat: one entry per stage, none nested
            assert {"stage", "stage_config", "steps", "total_steps", "data_seed",
                    "weights_hash"} <= set(stage)
        hashes = [s["weights_hash"] for s in manifest["init_from"] if s["weights_hash"]]
        assert len(set(hashes)) == len(hashes)
