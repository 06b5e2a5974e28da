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

`load_exported(path)` below is that loader with the checks; this module imports nothing of
drjax at top level, so the function can be copied out and used on its own.
"""

from __future__ import annotations

import json
import pathlib

import numpy as np

INPUT_NAMES = ("left", "right", "disparity", "focal", "baseline", "doffs", "backbone_valid")
FORMAT_VERSION = 1
DEFAULT_PLATFORMS = ("cpu", "cuda", "tpu")


def manifest_path(path) -> pathlib.Path:
    return pathlib.Path(f"{path}.json")


def _input_specs(size_multiple: int):
    import jax
    import jax.numpy as jnp
    from jax import export

    if size_multiple == 1:
        batch, height, width = export.symbolic_shape("b, h, w")
    else:  # the model cannot pad symbolic sizes itself: ask for multiples
        batch, hh, ww = export.symbolic_shape("b, hh, ww")
        height, width = size_multiple * hh, size_multiple * ww
    image = jax.ShapeDtypeStruct((batch, height, width, 3), jnp.float32)
    plane = jax.ShapeDtypeStruct((batch, height, width), jnp.float32)
    scalar = jax.ShapeDtypeStruct((batch,), jnp.float32)
    return (image, image, plane, scalar, scalar, scalar, plane)


def export_refiner(model, params, *, platforms=DEFAULT_PLATFORMS):
    """(Exported, size_multiple): `model` with `params` (as load_for_inference returns them)
    exported with a symbolic batch, height and width.

    Free H and W when the model's internal padding can be expressed symbolically; otherwise H
    and W are symbolic multiples of 2^(levels - 1) (size_multiple), a shape the model needs no
    padding for.
    """
    import jax
    from jax import export

    constants = jax.tree.map(np.asarray, params)

    def refine(left, right, disparity, focal, baseline, doffs, backbone_valid):
        out = model.apply({"params": constants}, left, right, disparity, focal, baseline, doffs,
                          backbone_valid=backbone_valid)
        return out["depth"]

    def export_with(size_multiple):
        specs = _input_specs(size_multiple)
        return export.export(jax.jit(refine), platforms=tuple(platforms))(*specs), size_multiple

    try:
        return export_with(1)
    except Exception:  # noqa: BLE001 - jax raises TypeError or InconclusiveDimensionOperation
        return export_with(2 ** (len(model.features) - 1))


def _write_atomic(path: pathlib.Path, data: bytes) -> None:
    from drjax.data.formats import atomic_write_bytes

    atomic_write_bytes(path, data)


def export_checkpoint(checkpoint, out, *, platforms=DEFAULT_PLATFORMS) -> dict:
    """Exports the latest checkpoint of training workdir `checkpoint` to file `out` (+ .json).

    Returns the manifest (also written to `out`.json).
    """
    import jax

    from drjax import __version__, configuration
    from drjax.checkpoints import load_for_inference
    from drjax.errors import InputError

    out = pathlib.Path(out)
    if out.is_dir():
        raise InputError("is a folder; give the artifact's file name, e.g. refiner.jax", out)
    if not out.parent.is_dir():
        raise InputError("the folder for the exported file does not exist", out.parent)
    model, params, config = load_for_inference(checkpoint)
    exported, size_multiple = export_refiner(model, params, platforms=platforms)
    manifest = {
        "format_version": FORMAT_VERSION,
        "drjax_version": __version__,
        "jax_version": jax.__version__,
        "checkpoint": str(pathlib.Path(checkpoint).absolute()),
        "platforms": list(exported.platforms),
        "inputs": {
            "left": "(B, H, W, 3) float32 RGB in [0, 1]",
            "right": "(B, H, W, 3) float32 RGB in [0, 1]",
            "disparity": "(B, H, W) float32 backbone disparity, px, > 0 everywhere",
            "focal": "(B,) float32 px", "baseline": "(B,) float32 metres",
            "doffs": "(B,) float32 px",
            "backbone_valid": "(B, H, W) float32, 1 where the backbone matched",
        },
        "input_order": list(INPUT_NAMES),
        "output": "(B, H, W) float32 refined depth, metres",
        "size_multiple": size_multiple,
        "model": json.loads(configuration.to_json(config)).get("model", {}),
    }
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

    def refine(left, right, disparity, focal, baseline, doffs=0.0, backbone_valid=None):
        left = np.asarray(left, np.float32)
        batch, height, width = left.shape[:3]
        if height % multiple or width % multiple:
            raise ValueError(f"{path}: this export needs H and W multiples of {multiple}, "
                             f"got {height}x{width}")
        per_image = lambda v: np.broadcast_to(np.asarray(v, np.float32), (batch,))  # noqa: E731
        valid = np.ones(left.shape[:3], np.float32) if backbone_valid is None else backbone_valid
        return exported.call(
            left, np.asarray(right, np.float32), np.asarray(disparity, np.float32),
            per_image(focal), per_image(baseline), per_image(doffs),
            np.asarray(valid, np.float32),
        )

    refine.manifest = manifest
    refine.exported = exported
    return refine
