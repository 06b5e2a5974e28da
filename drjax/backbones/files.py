"""Disparities precomputed by any network (RAFT-Stereo, PSMNet, ...), read from files by name."""

from __future__ import annotations

import pathlib

import numpy as np

from drjax.backbones.fill import MIN_DISPARITY, fill_invalid_along_rows
from drjax.data import formats
from drjax.errors import InputError

SUFFIXES = (".npy", ".pfm", ".png")


def read_disparity_file(path) -> np.ndarray:
    """A disparity map (H, W) float32 px from .npy, .pfm or KITTI 16-bit .png (0 = invalid)."""
    path = pathlib.Path(path)
    suffix = path.suffix.lower()
    if suffix == ".npy":
        try:
            array = np.load(path, allow_pickle=False)
        except (ValueError, OSError, EOFError) as err:
            raise InputError(f"cannot read .npy disparity ({err})", path) from None
    elif suffix == ".pfm":
        array = formats.read_pfm(path)
    elif suffix == ".png":
        array = formats.read_kitti_disparity(path)[0]
    else:
        raise InputError(
            f"unsupported disparity file type {suffix!r} (use {', '.join(SUFFIXES)})", path
        )
    array = np.squeeze(np.asarray(array))
    if array.ndim != 2 or not np.issubdtype(array.dtype, np.number):
        raise InputError(
            f"disparity must be a 2-D numeric map, got {array.dtype} {array.shape}", path
        )
    return array.astype(np.float32)


def check_disparity_values(disparity: np.ndarray, path) -> None:
    """Refuses values no network means: NaN, or negative disparity (a left-view disparity is >= 0).

    0 and +inf stay allowed: they are the KITTI and Middlebury markers of "no estimate".
    """
    nan = int(np.isnan(disparity).sum())
    if nan:
        raise InputError(
            f"disparity has {nan} NaN pixel(s); mark pixels without an estimate with 0 or inf", path
        )
    negative = int((disparity < 0).sum())
    if negative:
        raise InputError(
            f"disparity has {negative} negative pixel(s) (min {float(np.min(disparity)):.3g}); a "
            "left-view disparity is >= 0, with 0 or inf marking no estimate",
            path,
        )


class FilesBackbone:
    """Reads `<directory>/<example id><suffix>` (or the id's last path part) for each example.

    0 and +inf are the network's "no estimate": they are marked invalid in backbone_valid and
    filled along rows, like SGBM's holes. NaN or negative values are refused (`InputError`).
    """

    needs_example_id = True

    def __init__(
        self, directory, *, max_disparity: float = 192.0, min_disparity: float = MIN_DISPARITY
    ):
        self.directory = pathlib.Path(directory)
        if not self.directory.is_dir():
            raise InputError("backbone folder does not exist or is not a folder", self.directory)
        if not max_disparity > 0:
            raise ValueError(f"max_disparity must be > 0, got {max_disparity}")
        self.max_disparity = float(max_disparity)
        self.min_disparity = float(min_disparity)

    def candidates(self, example_id: str) -> list[pathlib.Path]:
        stems = [example_id]
        tail = pathlib.PurePosixPath(example_id).name
        if tail != example_id:
            stems.append(tail)
        return [self.directory / f"{stem}{suffix}" for stem in stems for suffix in SUFFIXES]

    def find(self, example_id: str) -> pathlib.Path:
        for path in self.candidates(example_id):
            if path.is_file():
                return path
        tried = ", ".join(p.name for p in self.candidates(example_id))
        raise InputError(
            f"no disparity file for example {example_id!r} (looked for {tried})", self.directory
        )

    def __call__(
        self, left, right, calibration=None, *, example_id: str
    ) -> tuple[np.ndarray, np.ndarray]:
        path = self.find(example_id)
        disparity = read_disparity_file(path)
        if disparity.shape != tuple(np.shape(left)[:2]):
            raise InputError(
                f"disparity map is {disparity.shape[1]}x{disparity.shape[0]} but the image is "
                f"{np.shape(left)[1]}x{np.shape(left)[0]} (W x H)",
                path,
            )
        check_disparity_values(disparity, path)
        valid = np.isfinite(disparity) & (disparity > 0)
        filled = fill_invalid_along_rows(disparity, valid, min_disparity=self.min_disparity)
        return filled, valid.astype(np.uint8)
