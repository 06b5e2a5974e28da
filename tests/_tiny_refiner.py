"""A refiner weights folder of the smoke config's network (configs/smoke.py), randomly
initialised with a non-zero residual head, for tests (no training needed)."""

import pathlib

import jax
import numpy as np

SMOKE_CONFIG = pathlib.Path(__file__).parents[1] / "configs" / "smoke.py"


def write_tiny_refiner(folder, *, seed: int = 0) -> pathlib.Path:
    """Writes manifest.json + params.msgpack of the smoke-size DepthRefiner; returns `folder`."""
    from drjax import train_metrics, weights_folder
    from drjax.configuration import load_config
    from drjax.models import build_model, pretrained
    from drjax.tasks.refiner import example_batch

    config = load_config(str(SMOKE_CONFIG))
    model = build_model(config.model)
    batch = example_batch((32, 64))
    params = model.init(jax.random.key(seed), **train_metrics.model_inputs(batch))["params"]
    params = jax.tree.map(np.asarray, params)
    head = params["UNet_0"]["residual_head"]
    head["kernel"] = np.random.default_rng(seed).normal(0, 1e-3, head["kernel"].shape).astype(
        np.float32)
    return weights_folder.write(folder, params, {
        "architecture": pretrained.ARCHITECTURE, "model": config.model.to_dict(),
        "steps": 0, "data": {"num_examples": 0, "seed": 5}, "made_by": "tests/_tiny_refiner.py"})
