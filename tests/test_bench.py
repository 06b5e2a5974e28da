"""`drjax bench`: the JSON contract on a tiny run, and the PyTorch twin's size equals drjax's;
the backbone section (SGBM beside the learned backbone) on tiny pairs."""

import importlib.util
import json

import jax
import jax.numpy as jnp
import pytest
from _tiny_backbone import TINY_MODEL, write_tiny_weights

from drjax.benchmarks import harness, workload
from drjax.commands import bench as bench_command
from drjax.errors import ConfigError
from drjax.models import UNet

HAS_TORCH = importlib.util.find_spec("torch") is not None


def test_parameter_count_formula_matches_drjax_unet():
    shapes = jax.eval_shape(UNet(workload.FEATURES).init, jax.random.key(0),
                            jnp.zeros((1, 8, 8, workload.IN_CHANNELS)))
    count = sum(leaf.size for leaf in jax.tree.leaves(shapes))
    assert count == workload.unet_parameter_count() == 1_926_753


@pytest.mark.skipif(not HAS_TORCH, reason="torch is only in the bench extra")
def test_torch_twin_has_drjax_parameter_count():
    from drjax.benchmarks import torch_twin

    for features in (workload.FEATURES, (8, 16)):
        twin = torch_twin.TwinUNet(features)
        assert torch_twin.parameter_count(twin) == workload.unet_parameter_count(features)


def test_tiny_benchmark_json_has_contract_keys(tmp_path):
    # One real run, as small as it gets (each worker is a fresh process: ~3 s to import JAX).
    config = harness.BenchConfig(
        train_shape=(1, 16, 32), infer_shape=(1, 13, 30), scaling_shapes=(),
        matmul_size=64, rounds=2, calls_per_round=1, features=(8, 16),
        torch=HAS_TORCH, backbone=False)  # the backbone section: test_backbone_section_*
    result = harness.run_benchmark(config, progress=False)
    out = tmp_path / "bench.json"
    harness.write_json(result, out)
    loaded = json.loads(out.read_text())
    frameworks = ("drjax", "pytorch") if HAS_TORCH else ("drjax",)
    if HAS_TORCH:
        assert loaded["speedup_train"] == pytest.approx(
            loaded["train"]["pytorch"]["median_s"] / loaded["train"]["drjax"]["median_s"])
        assert loaded["speedup_infer"] > 0
        assert len(loaded["train"]["ratio_per_round"]) == 2
    else:
        assert loaded["speedup_train"] is None and loaded["speedup_infer"] is None
    assert loaded["infer"]["padded_shape"] == [16, 32]
    for framework in frameworks:
        train = loaded["train"][framework]
        assert len(train["times_s"]) == 2
        assert train["examples_per_s"] == pytest.approx(1 / train["median_s"])
        assert train["peak_rss_bytes"] > train["rss_before_setup_bytes"] > 0
        # The step's own peak (counter reset after set-up): positive, within the lifetime peak.
        assert 0 < train["steady_peak_rss_bytes"] <= train["peak_rss_bytes"]
        assert train["parameters"] == workload.unet_parameter_count((8, 16))
    assert loaded["train"]["drjax"]["compile_s"] > 0
    assert loaded["train"]["drjax"]["flops"] > 0
    assert loaded["scaling"] == {"points": [], "fit": None}  # scaling: test_linear_fit_*
    points = loaded["roofline"]["points"]
    assert {(p["workload"], p["framework"]) for p in points} >= {("train", "drjax")}
    assert loaded["roofline"]["peak_gflops_per_s"] == max(
        loaded["matmul_peak"]["gflops_per_s"].values())
    assert loaded["matmul_peak"]["gflops_per_s"]["drjax"] == pytest.approx(
        2 * 64**3 / loaded["matmul_peak"]["drjax"]["min_s"] / 1e9)
    assert "| train 1x16x32 | drjax |" in harness.format_table(loaded)
    assert "backbone" not in loaded


def test_backbone_section_times_sgbm_and_the_learned_backbone(tmp_path):
    # Tiny pairs and a tiny DrStereo: four worker processes (backbone x size), ~3 s each.
    weights = write_tiny_weights(tmp_path / "weights")
    config = harness.BenchConfig(backbone_sizes=((32, 64), (48, 96)), backbone_rounds=2,
                                 backbone_calls=1, sgbm_disparities=16,
                                 backbone_checkpoint=str(weights))
    result = harness.run_backbone_only(config, progress=False)
    out = tmp_path / "bench.json"
    harness.write_json(result, out)
    loaded = json.loads(out.read_text())
    section = loaded["backbone"]
    assert loaded["cpu"] and loaded["config"]["backbone_sizes"] == [[32, 64], [48, 96]]
    assert section["sizes"] == [[32, 64], [48, 96]] and section["largest"] == "48x96"
    for name in ("sgbm", "learned"):
        for key in ("32x64", "48x96"):
            assert section[name][f"{key}_s"] > 0
            assert len(section[name]["times_s"][key]) == 2
            assert section[name][f"{key}_s"] == pytest.approx(
                sorted(section[name]["times_s"][key])[0] / 2
                + sorted(section[name]["times_s"][key])[1] / 2)
    learned = section["learned"]
    assert learned["weights"] == str(weights.absolute())
    assert learned["model"]["feature_widths"] == TINY_MODEL["feature_widths"]
    assert learned["max_disparity"] == 32.0 and learned["parameters"] > 0
    assert learned["peak_rss_mib_48x96"] > 50  # a process with JAX in it
    assert 0 < learned["steady_peak_rss_mib_48x96"] <= learned["peak_rss_mib_48x96"]
    assert "peak_rss_mib_32x64" not in learned and "note" not in learned
    assert section["sgbm"]["num_disparities"] == 16
    assert set(section["learned_over_sgbm"]) == {"32x64", "48x96"}
    assert all(v > 0 for v in section["learned_over_sgbm"].values())
    assert section["targets"] == {"192x384_s": 0.25, "375x1242_s": 2.0, "peak_rss_mib": 2048}
    assert section["meets_targets"] == {}  # none of the target sizes was measured
    table = harness.format_backbone_table(section)
    assert "| SGBM (16 disparities) | - |" in table
    assert f"| learned DrStereo (32 disparities) | {weights.absolute()} |" in table


def test_backbone_section_falls_back_to_a_random_init_without_shipped_weights(
        tmp_path, monkeypatch):
    from drjax.backbones import learned
    from drjax.benchmarks import backbone_side
    from drjax.tasks.backbone import build_model

    monkeypatch.setattr(learned, "WEIGHTS_DIR", tmp_path / "no_weights")
    assert not backbone_side.shipped_weights_present()
    backbone, weights = backbone_side.learned_backbone(None)
    assert weights == backbone_side.RANDOM_INIT == "random init"
    assert backbone.model == build_model({})  # DrStereo's default config
    shapes = jax.tree.map(lambda leaf: leaf.shape, backbone.params)
    assert shapes == jax.tree.map(lambda leaf: leaf.shape,
                                  learned.parameter_template(backbone.model))
    assert backbone.max_disparity == 192.0


def test_bench_command_checks_backbone_options(tmp_path):
    import argparse

    parser = argparse.ArgumentParser()
    bench_command.configure(parser)
    out = str(tmp_path / "x.json")
    args = parser.parse_args(["--out", out, "--only", "backbone", "--no-backbone"])
    with pytest.raises(ConfigError, match="contradict"):
        bench_command.run(args)
    args = parser.parse_args(["--out", out, "--only", "backbone",
                              "--backbone-checkpoint", str(tmp_path / "missing")])
    with pytest.raises(ConfigError, match="does not exist"):
        bench_command.run(args)


def test_peak_rss_counter_resets_to_current_use():
    from drjax.benchmarks import worker

    block = bytearray(256 * 2**20)  # touched: 256 MiB resident
    block[:: 4096] = b"x" * len(block[:: 4096])
    del block
    before = worker.peak_rss_since_reset_bytes()
    assert before >= 256 * 2**20
    assert worker.reset_peak_rss()
    after = worker.peak_rss_since_reset_bytes()
    assert after < before - 200 * 2**20


def test_linear_fit_recovers_a_line():
    fit = harness.linear_fit([(1.0, 2.5), (2.0, 4.5), (4.0, 8.5)])
    assert fit["seconds_per_megapixel"] == pytest.approx(2.0)
    assert fit["intercept_s"] == pytest.approx(0.5)
    assert fit["r_squared"] == pytest.approx(1.0)


def test_bench_command_rejects_non_json_out(tmp_path):
    import argparse

    parser = argparse.ArgumentParser()
    bench_command.configure(parser)
    args = parser.parse_args(["--out", str(tmp_path / "x.txt")])
    with pytest.raises(ConfigError, match="--out must name a .json file"):
        bench_command.run(args)


def test_fast_xla_flags_append_and_respect_the_user():
    from drjax import xla_flags

    ynn = "--xla_cpu_experimental_ynn_fusion_type"
    env = {"XLA_FLAGS": "--xla_force_host_platform_device_count=4"}
    xla_flags.apply_fast_cpu_flags(env)
    assert env["XLA_FLAGS"] == f"--xla_force_host_platform_device_count=4 {ynn}="
    xla_flags.apply_fast_cpu_flags(env)  # idempotent
    assert env["XLA_FLAGS"].count(ynn) == 1
    user = {"XLA_FLAGS": f"{ynn}=individual_convolution"}
    xla_flags.apply_fast_cpu_flags(user)
    assert user["XLA_FLAGS"] == f"{ynn}=individual_convolution"
    opted_out = {"DRJAX_NO_XLA_FLAGS": "1"}
    assert xla_flags.apply_fast_cpu_flags(opted_out) is False
    assert "XLA_FLAGS" not in opted_out
