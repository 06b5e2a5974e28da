"""Weights folders: params.msgpack (a Flax state dict) + manifest.json (what made them).

The format of the weights drjax ships inside the package (the learned backbone's in
drjax/backbones/weights/, the pretrained refiner's in drjax/models/weights/) and of what
`drjax backbone package` / `drjax refiner package` write. Loadable with Flax and no Orbax.
"""

from __future__ import annotations

import hashlib
import json
import os
import pathlib
import re

import jax
import numpy as np
from flax import serialization

from drjax.data.formats import atomic_write_bytes
from drjax.errors import CheckpointError

MANIFEST_NAME = "manifest.json"
PARAMS_NAME = "params.msgpack"


def is_weights_folder(path) -> bool:
    path = pathlib.Path(path)
    return (path / MANIFEST_NAME).is_file()


def read_manifest(folder, *, architecture: str, what: str) -> dict:
    """The manifest of `folder`; CheckpointError unless it describes `architecture` weights.

    `what` names the weights in messages (e.g. "backbone", "refiner")."""
    path = pathlib.Path(folder) / MANIFEST_NAME
    try:
        manifest = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError, UnicodeDecodeError) as err:
        raise CheckpointError(f"{path}: unreadable {what} manifest ({err})") from err
    if not isinstance(manifest, dict) or not isinstance(manifest.get("model"), dict):
        raise CheckpointError(f"{path}: not a {architecture} {what} manifest (a JSON object "
                              "with a 'model' object expected)")
    if manifest.get("architecture") != architecture:
        raise CheckpointError(
            f"{path}: not a {architecture} {what} (architecture "
            f"{manifest.get('architecture')!r}); {architecture} weights are needed")
    return manifest


def read_params(folder, template, *, architecture: str, what: str):
    """The params in folder/params.msgpack, in the tree and shapes of `template` (numpy
    leaves); CheckpointError for a missing, damaged or differently shaped file."""
    path = pathlib.Path(folder) / PARAMS_NAME
    try:
        raw = serialization.msgpack_restore(path.read_bytes())
        params = serialization.from_state_dict(template, raw)
    except OSError as err:
        raise CheckpointError(f"{path}: cannot read the {what} weights ({err})") from err
    except Exception as err:  # msgpack / tree-structure errors: wrong or damaged file
        raise CheckpointError(f"{path}: weights do not fit the {architecture} its manifest "
                              f"describes ({type(err).__name__}: {str(err)[:160]})") from err
    if jax.tree.map(np.shape, params) != jax.tree.map(np.shape, template):
        raise CheckpointError(f"{path}: weights have other shapes than the {architecture} its "
                              "config describes (a checkpoint of another architecture?)")
    return params


# An absolute path inside a string (a value, or a token of a command line), not part of a URL
# or of a longer relative path.
_ABSOLUTE = re.compile(r"(?<![\w.:/~-])/[^\s'\"=,;()\[\]{}]*")


def portable(value, *, run_area=None):
    """`value` (a manifest, or any JSON value) with every absolute path made relative: to the
    current folder when it lies inside it (the checkout, as `runs/s20/data53`), else to
    `run_area` (e.g. the folder holding the training workdir) when inside that, else its last
    name. A manifest then reads the same in every clone and names no folder of the machine."""
    bases = [pathlib.Path.cwd().absolute()]
    if run_area is not None:
        bases.append(pathlib.Path(run_area).absolute())

    def relative(match) -> str:
        path = pathlib.Path(os.path.normpath(match.group(0)))
        for base in bases:
            if path == base:
                return "."
            if path.is_relative_to(base):
                return str(path.relative_to(base))
        return path.name or "."

    if isinstance(value, str):
        return _ABSOLUTE.sub(relative, value)
    if isinstance(value, dict):
        return {key: portable(item, run_area=run_area) for key, item in value.items()}
    if isinstance(value, list | tuple):
        return [portable(item, run_area=run_area) for item in value]
    return value


def interpolate(start, end, alpha: float):
    """The parameter tree (1 - alpha) * start + alpha * end, leaf by leaf (weight-space
    interpolation of two fine-tuned copies of one network: alpha 0 is `start`, 1 is `end`).

    Pure. Args: start, end: parameter trees of the same structure, shapes and dtypes; alpha: a
    float in [0, 1]. Raises ValueError naming the problem when the trees differ or alpha is
    outside [0, 1]."""
    if not 0.0 <= float(alpha) <= 1.0:
        raise ValueError(f"alpha must be in [0, 1], got {alpha}")
    if jax.tree.structure(start) != jax.tree.structure(end):
        raise ValueError("the two parameter trees have different structures")
    shapes = [(np.shape(a), np.shape(b)) for a, b in zip(jax.tree.leaves(start),
                                                         jax.tree.leaves(end), strict=True)]
    if any(a != b for a, b in shapes):
        raise ValueError("the two parameter trees have leaves of different shapes")
    return jax.tree.map(
        lambda a, b: (np.asarray(a, np.float64) * (1.0 - alpha)
                      + np.asarray(b, np.float64) * alpha).astype(np.asarray(a).dtype),
        start, end)


def fingerprint(params) -> str:
    """A short content hash of a parameter tree (hex): equal for equal weights wherever they
    were read from (a weights folder, a training workdir), so records can tell weights apart
    that share a name such as "the shipped weights"."""
    host = jax.tree.map(np.asarray, params)
    data = serialization.msgpack_serialize(serialization.to_state_dict(host))
    return hashlib.sha256(data).hexdigest()[:16]


def write(out_dir, params, manifest: dict) -> pathlib.Path:
    """Writes `params` and `manifest` (plus "num_parameters") into `out_dir`, atomically and
    world-readable (a folder shipped inside a wheel is read by every user)."""
    out = pathlib.Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    host = jax.tree.map(np.asarray, params)
    atomic_write_bytes(out / PARAMS_NAME, serialization.msgpack_serialize(
        serialization.to_state_dict(host)))
    manifest = {**manifest,
                "num_parameters": int(sum(np.size(v) for v in jax.tree.leaves(host)))}
    atomic_write_bytes(out / MANIFEST_NAME,
                       json.dumps(manifest, indent=2, sort_keys=True, default=list).encode())
    for name in (PARAMS_NAME, MANIFEST_NAME):
        (out / name).chmod(0o644)
    return out
