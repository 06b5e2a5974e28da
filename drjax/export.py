"""A deployable inference function: `jax.export` (StableHLO) of the trained refiner.

The artifact is one file holding the serialised `jax.export.Exported` with the parameters baked
in as constants, plus `FILE.json`, a small manifest (inputs, units, shapes, platforms, the
config it came from). Running it needs only `jax` (and `flatbuffers`), not drjax:

    import json, numpy as np
    from jax import export
    exported = export.deserialize(open("refiner.jax", "rb").read())
    depth = exported.call(left, right, disparity, focal, baseline, doffs, backbone_valid)

Inputs (float32; B, H, W free unless the manifest's `size_multiple` > 1, then H and W must be
multiples of it): left, right (B, H, W, 3) RGB in [0, 1]; disparity (B, H, W) backbone disparity
in px, > 0 everywhere (holes filled); focal (B,) px; baseline (B,) metres; doffs (B,) px;
backbone_valid (B, H, W) 1 where the backbone matched (ignored by models that do not use it).
Output: depth (B, H, W) refined depth in metres.

With the backbone (`drjax export --with-backbone`) the function starts one step earlier, from
the rectified pair: DrStereo, drjax's learned stereo backbone, gives the disparity (clamped and
with backbone_valid as `drjax.backbones.learned.LearnedBackbone` makes them), and the same
refiner call turns it into depth:

    depth = exported.call(left, right, focal, baseline, doffs)

with left, right (B, H, W, 3) float32 RGB in [0, 1] (divide uint8 images by 255) and H, W at
least the manifest's `min_size` (DrStereo's disparity search must fit the padded width). Its
manifest has `includes_backbone: true` and a `backbone` entry (architecture, model config,
checkpoint).

`load_exported(path)` below is that loader with the checks; this module imports nothing of
drjax (nor jax) at top level, so the function can be copied out and used on its own: that is why
its imports sit in the functions that need them (tests/test_export.py runs it without drjax).
"""

from __future__ import annotations

import json
import math
import pathlib

import numpy as np

INPUT_NAMES = ("left", "right", "disparity", "focal", "baseline", "doffs", "backbone_valid")
# The inputs of an export that includes the backbone (--with-backbone): the pair and calibration.
PAIR_INPUT_NAMES = ("left", "right", "focal", "baseline", "doffs")
FORMAT_VERSION = 1
DEFAULT_PLATFORMS = ("cpu", "cuda", "tpu")


def manifest_path(path) -> pathlib.Path:
    return pathlib.Path(f"{path}.json")


def _input_specs(size_multiple: int, *, with_backbone: bool = False, min_size=(1, 1)):
    """Symbolic (B, H, W) specs of the inputs: INPUT_NAMES, or PAIR_INPUT_NAMES with_backbone.

    min_size (height, width): constraints on H and W (the backbone needs its disparity search
    to fit the padded width for its shapes to be decidable).
    """
    import jax
    import jax.numpy as jnp
    from jax import export

    if size_multiple == 1:
        names = ("h", "w")
        limits = min_size
    else:  # the model cannot pad symbolic sizes itself: ask for multiples
        names = ("hh", "ww")
        limits = tuple(-(-n // size_multiple) for n in min_size)
    constraints = [f"{name} >= {limit}" for name, limit in zip(names, limits, strict=True)
                   if limit > 1]
    batch, height, width = export.symbolic_shape(f"b, {', '.join(names)}",
                                                 constraints=constraints)
    if size_multiple != 1:
        height, width = size_multiple * height, size_multiple * width
    image = jax.ShapeDtypeStruct((batch, height, width, 3), jnp.float32)
    plane = jax.ShapeDtypeStruct((batch, height, width), jnp.float32)
    scalar = jax.ShapeDtypeStruct((batch,), jnp.float32)
    if with_backbone:
        return (image, image, scalar, scalar, scalar)
    return (image, image, plane, scalar, scalar, scalar, plane)


def backbone_min_size(backbone_model) -> tuple[int, int]:
    """(height, width): the smallest pair an export with DrStereo `backbone_model` takes.

    DrStereo pads to a multiple of SIZE_MULTIPLE and searches max_disparity / DOWNSAMPLE shifts
    at 1/DOWNSAMPLE resolution; with a symbolic width the export can only be traced when every
    shift is known to lie inside that padded width, so the width must reach it.
    """
    from drjax.backbones.stereo_net import DOWNSAMPLE, MIN_SIZE, SIZE_MULTIPLE

    shifts = int(backbone_model.max_disparity) // DOWNSAMPLE
    per_block = SIZE_MULTIPLE // DOWNSAMPLE  # coarse columns per padding block
    width = SIZE_MULTIPLE * (-(-shifts // per_block) - 1) + 1
    return MIN_SIZE, max(MIN_SIZE, width)


def _backbone_then(refine, backbone_model, backbone_params):
    """pair (left, right, focal, baseline, doffs) -> `refine`'s depth, disparity from DrStereo.

    The disparity and backbone_valid are LearnedBackbone's (drjax.backbones.learned): valid
    where the match x - d lies inside the right image and d < max_disparity, then the
    disparity clamped to >= MIN_DISPARITY so that depth is finite everywhere.
    """
    import jax
    import jax.numpy as jnp

    from drjax.backbones.stereo_net import backbone_output

    constants = jax.tree.map(np.asarray, backbone_params)
    max_disparity = float(backbone_model.max_disparity)

    def refine_pair(left, right, focal, baseline, doffs):
        raw = backbone_model.apply({"params": constants}, left, right)["disparity"]
        disparity, valid = backbone_output(raw, max_disparity)
        return refine(left, right, disparity, focal, baseline, doffs,
                      valid.astype(jnp.float32))

    return refine_pair


def export_refiner(model, params, *, platforms=DEFAULT_PLATFORMS, backbone=None):
    """(Exported, size_multiple): `model` with `params` (as load_for_inference returns them)
    exported with a symbolic batch, height and width.

    Free H and W when the model's internal padding can be expressed symbolically; otherwise H
    and W are symbolic multiples of 2^(levels - 1) (size_multiple), a shape the model needs no
    padding for.

    backbone: None, or (DrStereo module, its params): the function then takes the pair and
    calibration (PAIR_INPUT_NAMES) and runs the backbone before the refiner; H and W are at
    least `backbone_min_size`, and a size_multiple is a multiple of the backbone's padding too.
    """
    import jax
    from jax import export

    constants = jax.tree.map(np.asarray, params)

    def refine(left, right, disparity, focal, baseline, doffs, backbone_valid):
        out = model.apply({"params": constants}, left, right, disparity, focal, baseline, doffs,
                          backbone_valid=backbone_valid)
        return out["depth"]

    function, min_size, multiple = refine, (1, 1), 2 ** (len(model.features) - 1)
    if backbone is not None:
        from drjax.backbones.stereo_net import SIZE_MULTIPLE

        backbone_model, backbone_params = backbone
        function = _backbone_then(refine, backbone_model, backbone_params)
        min_size = backbone_min_size(backbone_model)
        multiple = math.lcm(multiple, SIZE_MULTIPLE)

    def export_with(size_multiple):
        specs = _input_specs(size_multiple, with_backbone=backbone is not None,
                             min_size=min_size)
        return export.export(jax.jit(function), platforms=tuple(platforms))(*specs), size_multiple

    try:
        return export_with(1)
    except Exception:  # noqa: BLE001 - jax raises TypeError or InconclusiveDimensionOperation
        return export_with(multiple)


def _write_atomic(path: pathlib.Path, data: bytes) -> None:
    from drjax.atomic_files import atomic_write

    atomic_write(path, data)


REFINER_INPUTS = {
    "left": "(B, H, W, 3) float32 RGB in [0, 1]",
    "right": "(B, H, W, 3) float32 RGB in [0, 1]",
    "disparity": "(B, H, W) float32 backbone disparity, px, > 0 everywhere",
    "focal": "(B,) float32 px", "baseline": "(B,) float32 metres",
    "doffs": "(B,) float32 px",
    "backbone_valid": "(B, H, W) float32, 1 where the backbone matched",
}
PAIR_INPUTS = {
    "left": "(B, H, W, 3) float32 RGB in [0, 1] of the rectified left view (uint8 / 255)",
    "right": "(B, H, W, 3) float32 RGB in [0, 1] of the rectified right view (uint8 / 255)",
    "focal": "(B,) float32 px", "baseline": "(B,) float32 metres",
    "doffs": "(B,) float32 px",
}


def _load_backbone(backbone_checkpoint):
    """(model, params, manifest entry) of the learned backbone to bake into an export."""
    from drjax.backbones import learned
    from drjax.errors import CheckpointError

    try:
        model, params, manifest = learned.load(
            None if backbone_checkpoint is None else str(backbone_checkpoint))
    except CheckpointError as err:
        if backbone_checkpoint is not None:
            raise
        raise CheckpointError(f"{err}; or export with --backbone-checkpoint DIR (a weights "
                              "folder or a backbone training workdir)") from err
    if backbone_checkpoint is None:
        where, weights = str(learned.WEIGHTS_DIR), "shipped"
    else:
        where = weights = str(pathlib.Path(backbone_checkpoint).expanduser().absolute())
    entry = {k: v for k, v in manifest.items() if k != "config"}  # the training config: long
    entry.update({"architecture": manifest["architecture"], "model": manifest["model"],
                  "checkpoint": where, "weights": weights,
                  "max_disparity": float(model.max_disparity)})
    return model, params, entry


def export_checkpoint(checkpoint, out, *, platforms=DEFAULT_PLATFORMS, with_backbone=False,
                      backbone_checkpoint=None) -> dict:
    """Exports the latest checkpoint of training workdir `checkpoint` to file `out` (+ .json).

    with_backbone: export the function from the rectified pair (PAIR_INPUT_NAMES) with the
    learned backbone DrStereo in front of the refiner; its weights come from
    `backbone_checkpoint` (a weights folder or backbone training workdir; None = the shipped
    weights).

    Returns the manifest (also written to `out`.json).
    """
    import jax

    from drjax import __version__, configuration, loading
    from drjax.errors import ConfigError, InputError

    if backbone_checkpoint is not None and not with_backbone:
        raise ConfigError("--backbone-checkpoint applies only with --with-backbone")
    out = pathlib.Path(out)
    if out.is_dir():
        raise InputError("is a folder; give the artifact's file name, e.g. refiner.jax", out)
    if not out.parent.is_dir():
        raise InputError("the folder for the exported file does not exist", out.parent)
    model, params, config = loading.load_for_inference(checkpoint)
    backbone = _load_backbone(backbone_checkpoint) if with_backbone else None
    exported, size_multiple = export_refiner(
        model, params, platforms=platforms,
        backbone=None if backbone is None else backbone[:2])
    manifest = {
        "format_version": FORMAT_VERSION,
        "drjax_version": __version__,
        "jax_version": jax.__version__,
        "checkpoint": str(pathlib.Path(checkpoint).absolute()),
        "platforms": list(exported.platforms),
        "includes_backbone": with_backbone,
        "inputs": dict(PAIR_INPUTS if with_backbone else REFINER_INPUTS),
        "input_order": list(PAIR_INPUT_NAMES if with_backbone else INPUT_NAMES),
        "output": "(B, H, W) float32 refined depth, metres",
        "size_multiple": size_multiple,
        "model": json.loads(configuration.to_json(config)).get("model", {}),
    }
    if backbone is not None:
        min_size = backbone_min_size(backbone[0])
        manifest["min_size"] = [size_multiple * -(-n // size_multiple) for n in min_size]
        manifest["backbone"] = backbone[2]
        # The backbone whose disparities the refiner was trained on (None: not recorded).
        manifest["refiner_trained_on_backbone"] = loading.read_backbone_record(checkpoint)
    _write_atomic(out, bytes(exported.serialize()))
    _write_atomic(manifest_path(out), json.dumps(manifest, indent=2).encode())
    return manifest


def load_exported(path):
    """Loads an artifact written by `drjax export`; needs only jax, not drjax's model code.

    Args:
      path: the exported file (its manifest `path`.json is read when present).

    Returns:
      refine(left, right, disparity, focal, baseline, doffs=0, backbone_valid=None) -> depth:
      arrays as in this module's docstring (backbone_valid defaults to all ones, doffs to 0,
      scalars broadcast to the batch); returns (B, H, W) depth in metres as a jax.Array.
      For an export that includes the backbone (`refine.manifest["includes_backbone"]`):
      refine(left, right, focal, baseline, doffs=0) -> depth, with left and right (B, H, W, 3)
      uint8, or float in [0, 1].
    """
    from jax import export

    path = pathlib.Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no exported drjax function here")
    manifest_file = manifest_path(path)
    manifest = json.loads(manifest_file.read_text()) if manifest_file.is_file() else {}
    try:
        exported = export.deserialize(bytearray(path.read_bytes()))
    except Exception as err:  # flatbuffers raise assorted errors on a foreign or cut file
        raise ValueError(f"{path}: not a jax.export artifact or truncated ({err})") from None
    multiple = int(manifest.get("size_multiple", 1))
    with_backbone = bool(manifest.get("includes_backbone",
                                      len(exported.in_avals) == len(PAIR_INPUT_NAMES)))
    min_height, min_width = manifest.get("min_size", (1, 1))

    def image(value):
        value = np.asarray(value)
        scale = 255.0 if value.dtype == np.uint8 else 1.0
        return np.asarray(value, np.float32) / np.float32(scale)

    def checked(left):
        batch, height, width = left.shape[:3]
        if height % multiple or width % multiple:
            raise ValueError(f"{path}: this export needs H and W multiples of {multiple}, "
                             f"got {height}x{width}")
        if height < min_height or width < min_width:
            raise ValueError(f"{path}: this export needs images of at least {min_height}x"
                             f"{min_width} (H x W), got {height}x{width}")
        return lambda v: np.broadcast_to(np.asarray(v, np.float32), (batch,))

    def refine(left, right, disparity, focal, baseline, doffs=0.0, backbone_valid=None):
        left = np.asarray(left, np.float32)
        per_image = checked(left)
        valid = np.ones(left.shape[:3], np.float32) if backbone_valid is None else backbone_valid
        return exported.call(
            left, np.asarray(right, np.float32), np.asarray(disparity, np.float32),
            per_image(focal), per_image(baseline), per_image(doffs),
            np.asarray(valid, np.float32),
        )

    def refine_pair(left, right, focal, baseline, doffs=0.0):
        left = image(left)
        per_image = checked(left)
        return exported.call(left, image(right), per_image(focal), per_image(baseline),
                             per_image(doffs))

    function = refine_pair if with_backbone else refine
    function.manifest = manifest
    function.exported = exported
    return function
