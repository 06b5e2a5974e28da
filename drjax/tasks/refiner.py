"""The "refiner" task: the DR network (drjax.models.DepthRefiner) on a backbone's disparity,
trained with the paper's relative loss (drjax.train_metrics has the loss and the scores)."""

from __future__ import annotations

import dataclasses

from drjax import models, train_metrics
from drjax.errors import ConfigError
from drjax.models import pretrained

NAME = "refiner"
BATCH_KEYS = train_metrics.BATCH_KEYS


def build_model(model_config):
    return models.build_model(model_config)


def model_defaults() -> dict:
    return models.model_defaults()


example_batch = train_metrics.example_batch


def pretrained_params(init_from, model_config):
    """The params to fine-tune from when config.train.init_from names refiner weights ("shipped"
    or a weights folder, drjax.models.pretrained); None for a training workdir, which the
    trainer restores (and checks) itself."""
    folder = pretrained.resolve(init_from)
    return None if folder is None else pretrained.load_params(folder, model_config)


def init_manifest(init_from) -> dict | None:
    """The manifest of the refiner weights config.train.init_from names ("shipped" or a weights
    folder), as it is now; None when it names a training workdir."""
    folder = pretrained.resolve(init_from)
    return None if folder is None else pretrained.read_manifest(folder)


def init_params(model, key, batch):
    return model.init(key, **train_metrics.model_inputs(batch))["params"]


@dataclasses.dataclass(frozen=True)
class Objective:
    """The refiner's loss and logged scores on a batch: (loss, {"loss", "depth_error", "epe"})."""

    max_depth: float
    loss_weighting: str = "none"

    def __call__(self, model, params, batch, rng):
        outputs = model.apply({"params": params}, **train_metrics.model_inputs(batch),
                              rngs={"dropout": rng})
        scores = train_metrics.score(outputs, batch, mode=model.mode, max_depth=self.max_depth,
                                     loss_weighting=self.loss_weighting)
        return scores["loss"], scores


def make_objective(config) -> Objective:
    weighting = str(config.train.get("loss_weighting", "none"))
    if weighting not in train_metrics.LOSS_WEIGHTINGS:
        raise ConfigError(f"config.train.loss_weighting must be one of "
                          f"{tuple(train_metrics.LOSS_WEIGHTINGS)}, got {weighting!r}")
    if weighting != "none" and config.model.mode != "multiplicative":
        raise ConfigError(f"config.train.loss_weighting={weighting!r} needs "
                          "model.mode='multiplicative'")
    return Objective(max_depth=float(config.train.max_depth), loss_weighting=weighting)


def required_batch_keys(config) -> set:
    needed = set(BATCH_KEYS) - {"backbone_valid"}
    if "backbone_valid" in tuple(config.model.extra_inputs):
        needed.add("backbone_valid")
    return needed


def evaluate_heldout(model, params, examples, config) -> dict:
    return train_metrics.evaluate_heldout(
        model, params, examples, max_depth=float(config.train.max_depth),
        max_examples=int(config.eval.max_examples))
