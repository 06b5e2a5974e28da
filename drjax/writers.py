"""Writers for refined depth: npy, 16-bit PNG, PFM, coloured PLY point cloud and a preview image.

Every writer is atomic: it writes to a hidden temporary file in the destination folder and then
`os.replace`s it onto the final name, so a file with the final name is always complete (a run
killed mid-write leaves at most a `.NAME.*.tmp` file, which `remove_stale_temporaries` deletes).

Conventions: depth in metres, 0 = invalid. Non-finite or negative depths are written as 0.
Paths may contain spaces and any Unicode: images are encoded in memory and written as bytes.
"""

from __future__ import annotations

import os
import pathlib
import re
from collections.abc import Sequence

import cv2
import numpy as np

from drjax import atomic_files
from drjax.data.formats import encode_pfm, encode_png
from drjax.errors import InputError

# Output format name -> file-name suffix appended to the pair's stem.
FORMAT_SUFFIXES = {
    "npy": ".npy",
    "png16": ".png",
    "pfm": ".pfm",
    "ply": ".ply",
    "preview": "_preview.png",
}
FORMATS = tuple(FORMAT_SUFFIXES)
BACKBONE_SUFFIX = ".backbone.npy"
_TEMP_PATTERN = re.compile(r"^\..+\.[A-Za-z0-9_]+\.tmp$")
PNG16_MAX_METRES = 65.535  # uint16 millimetres saturate here


def output_paths(out_dir: str | os.PathLike, stem: str,
                 formats: Sequence[str]) -> list[pathlib.Path]:
    """The files `write_depth_outputs` writes for `stem`, in `formats` order."""
    check_formats(formats)
    return [pathlib.Path(out_dir) / f"{stem}{FORMAT_SUFFIXES[f]}" for f in formats]


def check_formats(formats: Sequence[str]) -> tuple[str, ...]:
    unknown = [f for f in formats if f not in FORMAT_SUFFIXES]
    if unknown or not formats:
        raise ValueError(f"unknown output format(s) {unknown}; choose from {', '.join(FORMATS)}")
    return tuple(formats)


def atomic_output(path: str | os.PathLike):
    """Yields a temporary path next to `path`; on success it is fsynced and replaces `path`,
    else it is removed (drjax.atomic_files)."""
    # Inference outputs are fsynced: durable before the rename makes them look complete.
    return atomic_files.atomic_output(path, fsync=True)


def write_bytes_atomic(path: str | os.PathLike, data: bytes) -> pathlib.Path:
    return atomic_files.atomic_write(path, data, fsync=True)


def remove_stale_temporaries(out_dir: str | os.PathLike) -> list[pathlib.Path]:
    """Deletes temporaries a killed run left in `out_dir` (names like `.STEM.npy.abc123.tmp`)."""
    removed = []
    for entry in pathlib.Path(out_dir).iterdir():
        if entry.is_file() and _TEMP_PATTERN.match(entry.name):
            entry.unlink(missing_ok=True)
            removed.append(entry)
    return removed


def clean_depth(depth: np.ndarray) -> np.ndarray:
    """(H, W) float32 metres with NaN, inf and negative values set to 0 (invalid)."""
    depth = np.asarray(depth, dtype=np.float32)
    if depth.ndim != 2:
        raise ValueError(f"depth must be (H, W), got shape {depth.shape}")
    return np.where(np.isfinite(depth) & (depth > 0), depth, np.float32(0)).astype(np.float32)


def write_npy(path, depth: np.ndarray) -> pathlib.Path:
    """Depth as float32 metres (0 = invalid) in NumPy's .npy format."""
    with atomic_output(path) as temp:
        with open(temp, "wb") as f:
            np.save(f, clean_depth(depth))
    return pathlib.Path(path)


def depth_to_png16(depth: np.ndarray) -> np.ndarray:
    """uint16 millimetres, 0 = invalid; depths beyond 65.535 m saturate at 65535."""
    millimetres = np.rint(clean_depth(depth).astype(np.float64) * 1000.0)
    return np.clip(millimetres, 0, 65535).astype(np.uint16)


def write_png16(path, depth: np.ndarray) -> pathlib.Path:
    """Depth as a 16-bit grayscale PNG in millimetres (0 = invalid, 65535 = 65.535 m or more)."""
    return write_bytes_atomic(path, encode_png(depth_to_png16(depth)))


def write_pfm(path, depth: np.ndarray) -> pathlib.Path:
    """Depth (metres, 0 = invalid) as a little-endian single-channel PFM file."""
    return write_bytes_atomic(path, encode_pfm(clean_depth(depth)))


def point_cloud(
    depth: np.ndarray,
    image: np.ndarray,
    *,
    focal: float,
    principal_point: tuple[float, float] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Back-projects valid pixels: X = (u - cx) Z / f, Y = (v - cy) Z / f, Z (camera frame).

    Args:
      depth: (H, W) metres, 0 = invalid (skipped).
      image: (H, W, 3) uint8 RGB colours of the same view.
      focal: focal length in pixels.
      principal_point: (cx, cy) in pixels; the image centre when None.

    Returns:
      points (N, 3) float32 metres (x right, y down, z forward) and colours (N, 3) uint8.
    """
    depth = clean_depth(depth)
    image = np.asarray(image)
    if image.shape[:2] != depth.shape or image.ndim != 3 or image.shape[2] != 3:
        raise ValueError(f"image {image.shape} must be (H, W, 3) with depth's (H, W) {depth.shape}")
    height, width = depth.shape
    cx, cy = principal_point if principal_point is not None else ((width - 1) / 2, (height - 1) / 2)
    rows, cols = np.nonzero(depth > 0)
    z = depth[rows, cols].astype(np.float64)
    points = np.stack([(cols - cx) * z / focal, (rows - cy) * z / focal, z], axis=-1)
    return points.astype(np.float32), np.asarray(image[rows, cols], dtype=np.uint8)


def ply_bytes(points: np.ndarray, colours: np.ndarray) -> bytes:
    """A binary little-endian PLY with float x, y, z and uchar red, green, blue per vertex."""
    vertex = np.empty(
        len(points),
        dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("r", "u1"), ("g", "u1"), ("b", "u1")],
    )
    for i, axis in enumerate("xyz"):
        vertex[axis] = points[:, i]
    for i, channel in enumerate("rgb"):
        vertex[channel] = colours[:, i]
    header = (
        "ply\nformat binary_little_endian 1.0\ncomment drjax refined depth, metres\n"
        f"element vertex {len(points)}\n"
        "property float x\nproperty float y\nproperty float z\n"
        "property uchar red\nproperty uchar green\nproperty uchar blue\nend_header\n"
    )
    return header.encode("ascii") + vertex.tobytes()


def write_ply(path, depth, image, *, focal: float, principal_point=None) -> pathlib.Path:
    """Coloured point cloud of the valid pixels of `depth` (see `point_cloud`)."""
    points, colours = point_cloud(depth, image, focal=focal, principal_point=principal_point)
    return write_bytes_atomic(path, ply_bytes(points, colours))


def shading(depth: np.ndarray, *, epsilon: float = 0.05) -> np.ndarray:
    """The paper's shading image (||grad Z|| + eps)^-1 scaled to [0, 1] (1 = flat surface)."""
    depth = clean_depth(depth)
    if min(depth.shape) < 2:
        return np.ones_like(depth)
    d_row, d_col = np.gradient(depth.astype(np.float64))
    return (epsilon / (np.hypot(d_row, d_col) + epsilon)).astype(np.float32)


def colourise_depth(depth: np.ndarray, *, max_depth: float | None = None) -> np.ndarray:
    """(H, W, 3) uint8 RGB: inverse depth through the turbo colour map (near = red), invalid black.

    Inverse depth keeps near structure visible; `max_depth` (metres) sets the far end of the
    scale, by default the 95th percentile of the valid depths.
    """
    depth = clean_depth(depth)
    valid = depth > 0
    if not valid.any():
        return np.zeros(depth.shape + (3,), np.uint8)
    far = max_depth or float(np.percentile(depth[valid], 95))
    near = float(depth[valid].min())
    inverse = np.where(valid, 1.0 / np.maximum(depth, 1e-6), 0.0)
    low, high = 1.0 / max(far, near * 1.0001), 1.0 / near
    scaled = np.clip((inverse - low) / max(high - low, 1e-12), 0.0, 1.0)
    bgr = cv2.applyColorMap((scaled * 255).astype(np.uint8), cv2.COLORMAP_TURBO)
    rgb = bgr[..., ::-1].copy()
    rgb[~valid] = 0
    return rgb


def preview_image(depth: np.ndarray, *, max_depth: float | None = None) -> np.ndarray:
    """(H, 2W, 3) uint8: colourised depth on the left, the shading image on the right."""
    grey = (shading(depth) * 255).astype(np.uint8)
    return np.concatenate([colourise_depth(depth, max_depth=max_depth),
                           np.repeat(grey[..., None], 3, -1)], 1)


def write_preview(path, depth: np.ndarray, *, max_depth: float | None = None) -> pathlib.Path:
    """Writes `preview_image(depth)` as an 8-bit RGB PNG."""
    return write_bytes_atomic(path, encode_png(preview_image(depth, max_depth=max_depth)))


def write_depth_outputs(
    out_dir: str | os.PathLike,
    stem: str,
    depth: np.ndarray,
    *,
    formats: Sequence[str] = FORMATS,
    image: np.ndarray | None = None,
    focal: float | None = None,
    principal_point: tuple[float, float] | None = None,
    backbone_depth: np.ndarray | None = None,
) -> list[pathlib.Path]:
    """Writes `depth` (H, W metres) as `stem` + each format's suffix into `out_dir`.

    "ply" needs the left `image` (H, W, 3 uint8) and `focal` (px). `backbone_depth`, when
    given, is also written as STEM.backbone.npy. Returns the written paths.
    """
    formats = check_formats(formats)
    if "/" in stem or "\\" in stem or stem in ("", ".", ".."):
        raise InputError(f"not a usable output name: {stem!r}", out_dir)
    paths = output_paths(out_dir, stem, formats)
    for fmt, path in zip(formats, paths, strict=True):
        if fmt == "npy":
            write_npy(path, depth)
        elif fmt == "png16":
            write_png16(path, depth)
        elif fmt == "pfm":
            write_pfm(path, depth)
        elif fmt == "ply":
            if image is None or focal is None:
                raise ValueError("the ply format needs the left image and the focal length")
            write_ply(path, depth, image, focal=focal, principal_point=principal_point)
        else:
            write_preview(path, depth)
    if backbone_depth is not None:
        paths.append(write_npy(pathlib.Path(out_dir) / f"{stem}{BACKBONE_SUFFIX}", backbone_depth))
    return paths
