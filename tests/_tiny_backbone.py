"""A tiny, randomly initialised DrStereo weights folder for tests (no training needed)."""

import json
import pathlib

import jax
import jax.numpy as jnp
from flax import serialization

TINY_MODEL = {"max_disparity": 32, "feature_widths": [8, 8], "hourglass_widths": [8, 8, 8, 8],
              "refine": True, "refine_width": 4}


def write_tiny_weights(folder, *, seed: int = 0, model: dict | None = None) -> pathlib.Path:
    """Writes manifest.json + params.msgpack of a tiny DrStereo into `folder`; returns it."""
    from drjax.backbones.learned import ARCHITECTURE, MANIFEST_NAME, PARAMS_NAME
    from drjax.tasks.backbone import build_model

    model_config = dict(model or TINY_MODEL)
    module = build_model(model_config)
    zeros = jnp.zeros((1, 32, 32, 3))
    params = module.init(jax.random.key(seed), zeros, zeros)["params"]
    folder = pathlib.Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    (folder / PARAMS_NAME).write_bytes(
        serialization.msgpack_serialize(serialization.to_state_dict(jax.device_get(params))))
    (folder / MANIFEST_NAME).write_text(json.dumps({"architecture": ARCHITECTURE,
                                                    "model": model_config}))
    return folder
