"""The DR network: a U-Net and the refiner that wraps it with warping and normalisation."""

from __future__ import annotations

from collections.abc import Mapping

from drjax.errors import ConfigError
from drjax.losses import REFINEMENT_MODES
from drjax.models.refiner import EXTRA_INPUTS, RESIDUAL_ACTIVATIONS, DepthRefiner
from drjax.models.unet import NORMALIZATIONS, UNet

MODEL_KEYS = (
    "features", "mode", "extra_inputs", "disparity_scale", "normalization",
    "max_input_depth", "gate_residual", "residual_activation",
)


def model_defaults() -> dict:
    """The value DepthRefiner takes for each MODEL_KEYS key that a config leaves out."""
    return {k: getattr(DepthRefiner, k) for k in MODEL_KEYS}


def build_model(model_config: Mapping) -> DepthRefiner:
    """The DepthRefiner that `config.model` describes (a ConfigDict or a plain dict).

    Unknown keys and impossible values raise ConfigError before anything is traced.
    """
    values = dict(model_config.to_dict() if hasattr(model_config, "to_dict") else model_config)
    unknown = sorted(set(values) - set(MODEL_KEYS))
    if unknown:
        raise ConfigError(f"config.model has unknown keys {unknown}; known keys: {MODEL_KEYS}")
    features = tuple(int(f) for f in values.get("features", DepthRefiner.features))
    if not features or any(f <= 0 for f in features):
        raise ConfigError(f"config.model.features must be positive channel widths, got {features}")
    mode = values.get("mode", DepthRefiner.mode)
    if mode not in REFINEMENT_MODES:
        raise ConfigError(f"config.model.mode must be one of {REFINEMENT_MODES}, got {mode!r}")
    extra = tuple(values.get("extra_inputs", ()) or ())
    bad = sorted(set(extra) - set(EXTRA_INPUTS))
    if bad:
        raise ConfigError(f"config.model.extra_inputs {bad} unknown; choose from {EXTRA_INPUTS}")
    normalization = values.get("normalization", "none")
    if normalization not in NORMALIZATIONS:
        raise ConfigError(
            f"config.model.normalization must be one of {NORMALIZATIONS}, got {normalization!r}"
        )
    max_input_depth = values.get("max_input_depth")
    if max_input_depth is not None and not float(max_input_depth) > 0:
        raise ConfigError(
            f"config.model.max_input_depth must be > 0 or None, got {max_input_depth}")
    activation = values.get("residual_activation", "linear")
    if activation not in RESIDUAL_ACTIVATIONS:
        raise ConfigError(f"config.model.residual_activation must be one of "
                          f"{RESIDUAL_ACTIVATIONS}, got {activation!r}")
    if activation == "expm1" and mode != "multiplicative":
        raise ConfigError("config.model.residual_activation='expm1' needs "
                          "config.model.mode='multiplicative' (f is a ratio)")
    return DepthRefiner(
        features=features,
        mode=mode,
        extra_inputs=extra,
        disparity_scale=float(values.get("disparity_scale", DepthRefiner.disparity_scale)),
        normalization=normalization,
        max_input_depth=None if max_input_depth is None else float(max_input_depth),
        gate_residual=bool(values.get("gate_residual", False)),
        residual_activation=activation,
    )


__all__ = ["EXTRA_INPUTS", "MODEL_KEYS", "DepthRefiner", "UNet", "build_model"]
