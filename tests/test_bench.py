"""`drjax bench`: the JSON contract on a tiny run, and the PyTorch twin's size equals drjax's."""

import importlib.util
import json

import jax
import jax.numpy as jnp
import pytest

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
        torch=HAS_TORCH)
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
