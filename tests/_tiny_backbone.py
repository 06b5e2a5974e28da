"""A tiny, randomly initialised DrStereo weights folder for tests (no training needed)."""

import json
import pathlib

import jax
import jax.numpy as jnp
from flax import serialization

TINY_MODEL = {"max_disparity": 32, "feature_widths": [8, 8], "hourglass_widths": [8, 8, 8, 8],
              "refine": True, "refine_width": 4}


def random_params(model, seed=0):
    """LeCun-normal kernels and zero biases (Flax's defaults) shaped like `model`'s parameters,
    without compiling model.init (seconds on a busy CPU)."""
    import numpy as np

    from drjax.backbones.stereo_net import MIN_SIZE

    zeros = jnp.zeros((1, MIN_SIZE, MIN_SIZE, 3))
    shapes = jax.eval_shape(lambda: model.init(jax.random.key(0), zeros, zeros)["params"])
    rng = np.random.default_rng(seed)

    def draw(shape):
        if len(shape.shape) < 2:
            return np.zeros(shape.shape, np.float32)
        fan_in = int(np.prod(shape.shape[:-1]))
        return (rng.normal(size=shape.shape) / np.sqrt(fan_in)).astype(np.float32)

    return jax.tree.map(draw, shapes)


def write_tiny_weights(folder, *, seed: int = 0, model: dict | None = None) -> pathlib.Path:
    """Writes manifest.json + params.msgpack of a tiny DrStereo into `folder`; returns it."""
    from drjax.backbones.learned import ARCHITECTURE, MANIFEST_NAME, PARAMS_NAME
    from drjax.tasks.backbone import build_model

    model_config = dict(model or TINY_MODEL)
    params = random_params(build_model(model_config), seed)
    folder = pathlib.Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    (folder / PARAMS_NAME).write_bytes(
        serialization.msgpack_serialize(serialization.to_state_dict(params)))
    (folder / MANIFEST_NAME).write_text(json.dumps({"architecture": ARCHITECTURE,
                                                    "model": model_config}))
    return folder
