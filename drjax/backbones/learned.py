"""The learned backbone: DrStereo with weights, behind the Backbone protocol.

Weights come from one of three places:
- None: the weights shipped inside the package (drjax/backbones/weights/), trained on the
  synthetic world by `bash launch/train_backbone.sh` (the manifest beside them says how);
- a weights folder (manifest.json + params.msgpack), as `package_weights` writes it;
- a training workdir of `drjax train --config configs/backbone_synthetic.py` (its latest
  Orbax checkpoint).
"""

from __future__ import annotations

import functools
import pathlib

import jax
import jax.numpy as jnp
import numpy as np

from drjax import checkpoints, configuration, weights_folder
from drjax.backbones.stereo_net import DOWNSAMPLE, MIN_SIZE, UNSET_MEANS, DrStereo, backbone_output
from drjax.errors import CheckpointError, ConfigError, InputError

WEIGHTS_DIR = pathlib.Path(__file__).parent / "weights"
MANIFEST_NAME = weights_folder.MANIFEST_NAME
PARAMS_NAME = weights_folder.PARAMS_NAME
ARCHITECTURE = "DrStereo"
REINSTALL_HINT = ("reinstall drjax (pip install --force-reinstall drjax) or retrain the weights "
                  "with `bash launch/train_backbone.sh`")


# The config.model keys of task "backbone": DrStereo's options.
MODEL_KEYS = ("max_disparity", "feature_widths", "hourglass_widths", "refine", "refine_width",
              "in_view_channels", "context_refine", "context_widths", "stacked_aggregation",
              "edge_refine", "edge_refine_width", "mode_window", "mode_threshold")

def config_values(model_config) -> dict:
    """A model section (ConfigDict or mapping) as a plain dict."""
    return dict(model_config.to_dict() if hasattr(model_config, "to_dict") else model_config)


def build_model(model_config):
    """The DrStereo that `config.model` describes; ConfigError on unknown keys or bad values."""
    values = config_values(model_config)
    unset = UNSET_MEANS  # a key the config leaves out
    unknown = sorted(set(values) - set(MODEL_KEYS))
    if unknown:
        raise ConfigError(f"config.model has unknown keys {unknown} for task 'backbone'; known "
                          f"keys: {MODEL_KEYS}")
    max_disparity = values.get("max_disparity", unset["max_disparity"])
    if (not isinstance(max_disparity, int | float) or max_disparity <= 0
            or int(max_disparity) != max_disparity or int(max_disparity) % DOWNSAMPLE):
        raise ConfigError(f"config.model.max_disparity must be a positive multiple of "
                          f"{DOWNSAMPLE} pixels, got {max_disparity!r}")
    features = tuple(int(v) for v in values.get("feature_widths", unset["feature_widths"]))
    hourglass = tuple(int(v) for v in values.get("hourglass_widths", unset["hourglass_widths"]))
    if len(features) != 2 or len(hourglass) != 4 or min(features + hourglass) <= 0:
        raise ConfigError("config.model.feature_widths needs 2 and hourglass_widths 4 positive "
                          f"widths, got {features} and {hourglass}")
    refine_width = int(values.get("refine_width", unset["refine_width"]))
    if refine_width <= 0:
        raise ConfigError(f"config.model.refine_width must be > 0, got {refine_width}")
    context = tuple(int(v) for v in values.get("context_widths", unset["context_widths"]))
    if len(context) != 4 or min(context) <= 0:
        raise ConfigError(f"config.model.context_widths needs 4 positive widths, got {context}")
    edge_width = int(values.get("edge_refine_width", unset["edge_refine_width"]))
    if edge_width <= 0:
        raise ConfigError(f"config.model.edge_refine_width must be > 0, got {edge_width}")
    mode_window = values.get("mode_window", unset["mode_window"])
    if not isinstance(mode_window, int) or isinstance(mode_window, bool) or mode_window < 0:
        raise ConfigError(f"config.model.mode_window must be an integer >= 0 (bins at 1/4 "
                          f"resolution), got {mode_window!r}")
    mode_threshold = values.get("mode_threshold", unset["mode_threshold"])
    if (not isinstance(mode_threshold, int | float) or isinstance(mode_threshold, bool)
            or not mode_threshold >= 0):
        raise ConfigError(f"config.model.mode_threshold must be a number >= 0 (bins at 1/4 "
                          f"resolution), got {mode_threshold!r}")
    flag = {key: bool(values.get(key, unset[key])) for key in (
        "refine", "in_view_channels", "context_refine", "stacked_aggregation", "edge_refine")}
    return DrStereo(max_disparity=int(max_disparity), feature_widths=features,
                    hourglass_widths=hourglass, refine_width=refine_width, context_widths=context,
                    edge_refine_width=edge_width, mode_window=mode_window, **flag,
                    mode_threshold=float(mode_threshold))


def model_defaults() -> dict:
    """The value each MODEL_KEYS key means when a config leaves it out (UNSET_MEANS)."""
    return {k: UNSET_MEANS[k] for k in MODEL_KEYS}


def _read_manifest(folder: pathlib.Path) -> dict:
    return weights_folder.read_manifest(folder, architecture=ARCHITECTURE, what="backbone")


def parameter_template(model):
    """The parameter tree of `model` (shapes only matter), for checking and restoring."""
    size = (1, 64, 64, 3)
    shapes = jax.eval_shape(lambda: model.init(jax.random.key(0), jnp.zeros(size),
                                               jnp.zeros(size))["params"])
    return jax.tree.map(lambda s: np.zeros(s.shape, s.dtype), shapes)


def _load_weights_folder(folder: pathlib.Path):
    manifest = _read_manifest(folder)
    try:
        model = build_model(manifest["model"])
    except ConfigError as err:
        raise CheckpointError(f"{folder / MANIFEST_NAME}: its model does not build ({err})"
                              ) from err
    params = weights_folder.read_params(folder, parameter_template(model),
                                        architecture=ARCHITECTURE, what="backbone")
    return model, params, manifest


def _load_workdir(workdir: pathlib.Path, step: int | None = None):
    """(model, params, manifest) of the latest checkpoint in a backbone training `workdir`, or
    of `step`, one it keeps (InputError naming the kept steps otherwise)."""
    saved = checkpoints.read_config(workdir)
    if configuration.task_name(saved) != "backbone":
        raise CheckpointError(
            f"{workdir}: holds a checkpoint of task {configuration.task_name(saved)!r}, not a "
            "learned stereo backbone (train one with configs/backbone_synthetic.py)")
    if step is not None:
        step = checkpoints.chosen_step(workdir, step)
    params, config = checkpoints.restore_params(workdir, step=step)
    model = build_model(config.model)
    manifest = {"architecture": ARCHITECTURE, "model": config.model.to_dict(),
                "source": str(workdir)}
    return model, params, manifest


def _version(path: pathlib.Path) -> tuple:
    """What changes when the weights at `path` change (file times), for the load cache."""
    watched = [path / MANIFEST_NAME, path / PARAMS_NAME, path / "checkpoints"]
    return tuple(p.stat().st_mtime_ns for p in watched if p.exists())


def load(checkpoint=None):
    """(DrStereo module, params, manifest) from `checkpoint` (None = the shipped weights).

    Cached per resolved path and file times, so repackaged or retrained weights are reread."""
    return _load(*_cache_key(checkpoint))


def weights_fingerprint(checkpoint=None) -> str:
    """The content hash of the backbone weights in `checkpoint` (None = the shipped weights):
    what prepared data sets and refiners record, so that shipping new weights under the same
    name is noticed."""
    return _fingerprint(*_cache_key(checkpoint))


def _cache_key(checkpoint) -> tuple:
    if checkpoint is None:
        return None, ()
    path = pathlib.Path(checkpoint).expanduser().absolute()
    return str(path), _version(path)


@functools.lru_cache(maxsize=4)
def _fingerprint(checkpoint: str | None, version: tuple) -> str:
    return weights_folder.fingerprint(_load(checkpoint, version)[1])


@functools.lru_cache(maxsize=4)
def _load(checkpoint: str | None, version: tuple):
    if checkpoint is None:
        if not (WEIGHTS_DIR / MANIFEST_NAME).is_file() or not (WEIGHTS_DIR / PARAMS_NAME).is_file():
            raise CheckpointError(f"{WEIGHTS_DIR}: the shipped learned-backbone weights are "
                                  f"missing (a broken install); {REINSTALL_HINT}")
        return _load_weights_folder(WEIGHTS_DIR)
    path = pathlib.Path(checkpoint).expanduser()
    if not path.exists():
        raise InputError("backbone checkpoint not found", path)
    if (path / MANIFEST_NAME).is_file():
        return _load_weights_folder(path)
    if (path / "config.json").is_file():
        return _load_workdir(path)
    raise CheckpointError(f"{path}: neither a backbone weights folder ({MANIFEST_NAME}) nor a "
                          "training workdir (config.json)")


@functools.lru_cache(maxsize=4)
def _predict_fn(model):
    @jax.jit
    def predict(params, left, right):
        return model.apply({"params": params}, left, right)["disparity"]

    return predict


def predict_disparity(model, params, left: np.ndarray, right: np.ndarray, *,
                      predict=None) -> np.ndarray:
    """Disparity (B, H, W) float32 px of DrStereo on (B, H, W, 3) uint8 or [0, 1] float pairs.

    `predict`, when given, is `model`'s jitted apply (`_predict_fn(model)`), held by a caller
    that runs many pairs: the shared cache keeps only a few models' compiled functions, and
    a caller alternating between more models would recompile on every pair.
    """
    scale = 255.0 if np.asarray(left).dtype == np.uint8 else 1.0
    left = np.asarray(left, np.float32) / scale
    right = np.asarray(right, np.float32) / scale
    return np.asarray((predict or _predict_fn(model))(params, left, right))


class LearnedBackbone:
    """DrStereo as a drjax backbone: backbone(left, right, calibration) -> (disparity, valid).

    disparity is (H, W) float32 px, clamped to >= MIN_DISPARITY (depth finite everywhere);
    backbone_valid is 1 where the match lies inside the right image (x - d >= 0) and below
    max_disparity. The network uses every core, so `drjax prepare` runs it in one process.
    """

    name = "learned"
    single_process = True

    def __init__(self, checkpoint=None):
        self.checkpoint = None if checkpoint is None else str(checkpoint)
        self.model, self.params, self.manifest = load(self.checkpoint)
        self._predict = _predict_fn(self.model)  # its own: compiled once per backbone

    def __getstate__(self):  # worker processes reload the weights instead of pickling them
        return {"checkpoint": self.checkpoint}

    def __setstate__(self, state):
        self.__init__(state["checkpoint"])

    @property
    def max_disparity(self) -> float:
        return float(self.model.max_disparity)

    @property
    def fingerprint(self) -> str:
        """The content hash of these weights (`weights_fingerprint`)."""
        return weights_fingerprint(self.checkpoint)

    def describe(self) -> dict:
        """What a prepared data set or a refiner checkpoint records about this backbone."""
        return {"name": self.name, "checkpoint": self.checkpoint,
                "max_disparity": self.max_disparity, "weights": self.fingerprint}

    def __call__(self, left, right, calibration=None):
        left, right = np.asarray(left), np.asarray(right)
        if left.shape != right.shape or left.ndim != 3 or left.shape[-1] != 3:
            raise ValueError(f"the learned backbone needs two (H, W, 3) images of one size, got "
                             f"{left.shape} and {right.shape}")
        height, width = left.shape[:2]
        if height < MIN_SIZE or width < MIN_SIZE:
            raise ValueError(f"the learned backbone needs images of at least {MIN_SIZE}x"
                             f"{MIN_SIZE} pixels, got {height}x{width}")
        disparity = predict_disparity(self.model, self.params, left[None], right[None],
                                      predict=self._predict)[0]
        if not np.all(np.isfinite(disparity)):
            raise ValueError("the learned backbone produced a non-finite disparity (damaged "
                             f"weights? {REINSTALL_HINT})")
        disparity, valid = backbone_output(disparity, self.max_disparity)
        return np.asarray(disparity, np.float32), np.asarray(valid, np.uint8)


def recorded_on_weights(record, checkpoint) -> bool:
    """Whether a backbone record (a refiner's or a data set's: "checkpoint" and, if recorded,
    "weights") names the learned-backbone weights in `checkpoint` (None = shipped)."""
    record = record or {}
    current = weights_fingerprint(checkpoint) if record.get("weights") else None
    return checkpoints.same_backbone_weights(record.get("checkpoint"), checkpoint,
                                             fingerprints=(record.get("weights"), current))


def package_weights(workdir, out_dir, *, extra: dict | None = None,
                    step: int | None = None) -> pathlib.Path:
    """Writes the latest checkpoint (or the kept one of `step`; InputError naming the kept steps
    when there is none of it) of a backbone training `workdir` as a weights folder
    (params.msgpack + manifest.json with the model config, step and `extra`) in `out_dir`.
    Absolute paths in the manifest are written relative (weights_folder.portable)."""
    _, params, _ = _load_workdir(pathlib.Path(workdir), step)
    saved = checkpoints.read_config(workdir)
    manifest = {"architecture": ARCHITECTURE, "model": saved.model.to_dict(),
                "config": saved.to_dict(), **(extra or {})}
    run_area = pathlib.Path(workdir).absolute().parent
    return weights_folder.write(out_dir, params,
                                weights_folder.portable(manifest, run_area=run_area))


def _clear_caches() -> None:
    _load.cache_clear()
    _fingerprint.cache_clear()


load.cache_clear = _clear_caches  # type: ignore[attr-defined]
