"""The DR network: identity at init, calibration-equivariance, the extensions, build_model."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from drjax.errors import ConfigError
from drjax.models import build_model

H, W = 24, 40
# XLA RngBitGenerator keys compile far faster on CPU than threefry ones.
KEY = jax.random.key(0, impl="rbg")


def _scene(seed=0, batch=2):
    rng = np.random.default_rng(seed)
    left = rng.uniform(0, 1, (batch, H, W, 3)).astype(np.float32)
    disparity = rng.uniform(3.0, 20.0, (batch, H, W)).astype(np.float32)
    valid = (rng.uniform(size=(batch, H, W)) > 0.3).astype(np.float32)
    return dict(left=left, right=np.roll(left, -2, axis=2), disparity_backbone=disparity,
                focal=np.full((batch,), 700.0, np.float32),
                baseline=np.full((batch,), 0.5, np.float32),
                doffs=np.zeros((batch,), np.float32), backbone_valid=valid)


def _perturbed_params(model, inputs, seed=1):
    """Random non-zero parameters everywhere (the head too), like a trained network."""
    shapes = jax.eval_shape(model.init, KEY, **inputs)["params"]
    rng = np.random.default_rng(seed)
    return jax.tree.map(lambda s: rng.normal(0, 0.15, s.shape).astype(np.float32), shapes)


@pytest.mark.parametrize("extra, size", [
    ({}, (H, W)),
    # Every extension at once, at a size the 3-level U-Net must pad.
    ({"extra_inputs": ("backbone_valid", "disparity"), "gate_residual": True,
      "max_input_depth": 150.0, "mode": "additive", "features": (4, 8, 8)}, (21, 37)),
])
def test_untrained_model_returns_backbone_depth(extra, size):
    model = build_model({"features": (4, 8), **extra})
    inputs = {k: (v[:, : size[0], : size[1]] if np.ndim(v) >= 3 else v)
              for k, v in _scene().items()}
    out = jax.jit(model.apply)(jax.jit(model.init)(KEY, **inputs), **inputs)
    assert out["depth"].shape == (2, *size)
    np.testing.assert_array_equal(out["residual"], 0.0)
    np.testing.assert_array_equal(out["depth"], out["depth_backbone"])


@pytest.mark.parametrize("mode", ["multiplicative", "additive"])
@pytest.mark.parametrize("k", [0.25, 3.0])
def test_refined_depth_scales_exactly_with_focal_times_baseline(mode, k):
    model = build_model({"features": (4, 8), "mode": mode, "extra_inputs": ("backbone_valid",),
                         "gate_residual": True})
    inputs = _scene()
    params = _perturbed_params(model, inputs)
    base = jax.jit(model.apply)({"params": params}, **inputs)
    # Same images and disparities; baseline (so focal * baseline) times k: every depth times k.
    scaled = jax.jit(model.apply)({"params": params},
                                  **dict(inputs, baseline=inputs["baseline"] * k))
    assert float(jnp.max(jnp.abs(base["residual"]))) > 1e-3  # the network really acts
    np.testing.assert_allclose(scaled["depth"], k * base["depth"], rtol=2e-5, atol=1e-6)
    assert not np.allclose(base["depth"], base["depth_backbone"], rtol=1e-3)


def test_clamp_limits_backbone_depth_and_gate_bounds_residual():
    inputs = _scene()
    inputs["disparity_backbone"][:, :4] = 0.5  # 700 m at f 700 px, b 0.5 m
    model = build_model({"features": (4, 8), "max_input_depth": 150.0, "gate_residual": True})
    params = _perturbed_params(model, inputs)
    out = jax.jit(model.apply)({"params": params}, **inputs)
    assert float(out["depth_backbone"].max()) == pytest.approx(150.0)
    assert float(out["depth_backbone"][:, 4:].max()) < 150.0
    plain = build_model({"features": (4, 8), "gate_residual": True})
    far = jax.jit(plain.apply)({"params": params}, **inputs)["depth_backbone"]
    assert float(far.max()) == pytest.approx(700.0, rel=1e-5)


def test_log_ratio_output_is_identity_at_init_positive_and_equivariant():
    inputs = _scene()
    model = build_model({"features": (4, 8), "residual_activation": "expm1"})
    out = jax.jit(model.apply)(jax.jit(model.init)(KEY, **inputs), **inputs)
    np.testing.assert_array_equal(out["depth"], out["depth_backbone"])
    # A head bias that makes a linear head give f < -1 (negative depth) somewhere.
    params = _perturbed_params(model, inputs)
    params["UNet_0"]["residual_head"]["bias"] = np.full((1,), -3.0, np.float32)
    linear = build_model({"features": (4, 8)})
    f_linear = jax.jit(linear.apply)({"params": params}, **inputs)["residual"]
    assert float(f_linear.min()) < -1.0
    out = jax.jit(model.apply)({"params": params}, **inputs)
    assert float(out["depth"].min()) > 0.0 and bool(jnp.isfinite(out["depth"]).all())
    # Z = Z_a (1 + f) with f = exp(g) - 1, g the same network output squashed to |g| <= 5.
    from drjax.models.refiner import MAX_LOG_RATIO
    expected = jnp.expm1(MAX_LOG_RATIO * jnp.tanh(f_linear / MAX_LOG_RATIO))
    np.testing.assert_allclose(out["residual"], expected, rtol=1e-5, atol=1e-6)
    ratio = out["depth"] / out["depth_backbone"]
    assert float(ratio.max()) <= np.exp(MAX_LOG_RATIO) * 1.0001
    scaled = jax.jit(model.apply)({"params": params},
                                  **dict(inputs, baseline=inputs["baseline"] * 3))
    np.testing.assert_allclose(scaled["depth"], 3 * out["depth"], rtol=2e-5)


def test_backbone_valid_input_is_used():
    model = build_model({"features": (4, 8), "extra_inputs": ("backbone_valid",)})
    inputs = _scene()
    params = _perturbed_params(model, inputs)
    a = jax.jit(model.apply)({"params": params}, **inputs)["depth"]
    b = jax.jit(model.apply)(
        {"params": params}, **dict(inputs, backbone_valid=1 - inputs["backbone_valid"]))["depth"]
    assert float(jnp.max(jnp.abs(a - b))) > 1e-4


@pytest.mark.parametrize("config, message", [
    ({"features": (4,), "bogus": 1}, "unknown keys ['bogus']"),
    ({"extra_inputs": ("confidence",)}, "extra_inputs ['confidence'] unknown"),
    ({"mode": "exponential"}, "config.model.mode must be one of"),
    ({"max_input_depth": -1.0}, "max_input_depth must be > 0"),
    ({"normalization": "batch"}, "normalization must be one of"),
    ({"residual_activation": "softplus"}, "residual_activation must be one of"),
    ({"residual_activation": "expm1", "mode": "additive"},
     "needs config.model.mode='multiplicative'"),
])
def test_build_model_rejects_bad_config(config, message):
    with pytest.raises(ConfigError, match=message.replace("[", r"\[").replace("]", r"\]")):
        build_model(config)


@pytest.mark.parametrize("name", ["default", "smoke", "synthetic", "synthetic_paper", "sceneflow",
                                  "kitti2015", "middlebury", "ablation_additive",
                                  "synthetic_paper_finetune", "refiner_pretrain",
                                  "refiner_pretrain:stage=2"])
def test_every_config_builds_its_model(name):
    from drjax.configuration import load_config

    file, _, arg = name.partition(":")  # "NAME:ARG": a row of a config's stage table
    config = load_config(f"configs/{file}.py" + (f":{arg}" if arg else ""),
                         ["--config.train.steps=100"])
    assert config.train.steps == 100
    model = build_model(config.model)
    assert model.mode == ("additive" if name == "ablation_additive" else "multiplicative")
    if name == "synthetic":  # the demo's configuration: the measured best (see its docstring)
        assert "backbone_valid" in model.extra_inputs and model.max_input_depth == 100.0
    if name in ("default", "synthetic_paper", "synthetic_paper_finetune", "refiner_pretrain",
                "refiner_pretrain:stage=2"):
        assert model.extra_inputs == () and model.max_input_depth is None
        assert not model.gate_residual


@pytest.mark.parametrize("mode", ["multiplicative", "additive"])
def test_refined_depth_stays_in_front_of_the_camera(mode):
    from drjax.models.refiner import MIN_DEPTH_RATIO

    model = build_model({"features": (4, 8), "mode": mode})
    inputs = _scene()
    params = jax.eval_shape(model.init, KEY, **inputs)["params"]
    params = jax.tree.map(lambda s: np.zeros(s.shape, np.float32), params)
    # Head biases that put every refined depth behind the camera: Z_a (1 - 3), Z_a - 1000 c.
    bias = -3.0 if mode == "multiplicative" else -1000.0
    head = params["UNet_0"]["residual_head"]
    head["bias"] = np.full_like(head["bias"], bias)
    out = jax.jit(model.apply)({"params": params}, **inputs)
    assert float(jnp.max(out["residual"])) < 0
    raw = np.asarray(out["depth_backbone"]) + np.asarray(out["residual"]) * (
        np.asarray(out["depth_backbone"]) if mode == "multiplicative" else 1.0)
    assert np.all(raw < 0)
    np.testing.assert_allclose(out["depth"], MIN_DEPTH_RATIO * out["depth_backbone"], rtol=1e-6)
