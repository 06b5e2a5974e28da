"""The one structure a stereo pair travels in, from a reader to a backbone to the shards."""

from __future__ import annotations

import dataclasses

import numpy as np

from drjax.errors import InputError
from drjax.geometry import Calibration


@dataclasses.dataclass
class StereoExample:
    """A rectified stereo pair with optional ground truth.

    Attributes:
      id: a name unique within the data set (it also decides the split and fold).
      left, right: (H, W, 3) uint8 RGB images.
      calibration: focal (px), baseline (m), doffs (px) of the rectified pair.
      disparity_gt: (H, W) float32 left-view disparity in pixels, 0 where unknown; or None.
      depth_gt: (H, W) float32 depth in metres, 0 where unknown; or None.
      valid: (H, W) uint8, 1 where the ground truth is defined; or None.
      max_disparity: the largest disparity the scene can contain (px), e.g. Middlebury's ndisp;
        None when the source does not say. A backbone may use it to size its search.
      source: the file (or generator) the pair came from, for error messages.
    """

    id: str
    left: np.ndarray
    right: np.ndarray
    calibration: Calibration
    disparity_gt: np.ndarray | None = None
    depth_gt: np.ndarray | None = None
    valid: np.ndarray | None = None
    max_disparity: float | None = None
    source: str | None = None

    @property
    def shape(self) -> tuple[int, int]:
        return tuple(self.left.shape[:2])

    def check(self) -> StereoExample:
        """Raises InputError (naming the source) when arrays disagree in shape or dtype."""
        where = self.source or self.id
        for name in ("left", "right"):
            image = getattr(self, name)
            if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
                raise InputError(
                    f"{name} image must be (H, W, 3) uint8 RGB, got {image.shape} {image.dtype}",
                    where,
                )
        if self.left.shape != self.right.shape:
            raise InputError(
                f"left/right size mismatch: left {self.left.shape[1]}x{self.left.shape[0]}, "
                f"right {self.right.shape[1]}x{self.right.shape[0]} (W x H)",
                where,
            )
        for name in ("disparity_gt", "depth_gt", "valid"):
            value = getattr(self, name)
            if value is not None and value.shape != self.shape:
                raise InputError(
                    f"{name} has shape {value.shape}, the images are {self.shape}", where
                )
        for name in ("disparity_gt", "depth_gt"):
            value = getattr(self, name)
            if value is not None and not np.all(np.isfinite(value)):
                raise InputError(f"{name} contains NaN or inf (use 0 for unknown)", where)
            if value is not None and np.any(value < 0):
                raise InputError(f"{name} contains negative values (use 0 for unknown)", where)
        return self

    def with_ground_truth_completed(self) -> StereoExample:
        """Fills depth from disparity (or back) and `valid`, so all three are present.

        Where neither is known the maps are 0 and valid is 0; an example without any ground
        truth gets zero maps (inference-only data).
        """
        shape = self.shape
        calib = self.calibration
        disparity, depth = self.disparity_gt, self.depth_gt
        if disparity is None and depth is not None:
            disparity = _reciprocal(depth, calib.focal_baseline, -calib.doffs)
        if depth is None and disparity is not None:
            depth = _reciprocal(disparity + calib.doffs, calib.focal_baseline, 0.0)
            depth = np.where(disparity > 0, depth, 0.0).astype(np.float32)
        if disparity is None:
            disparity = np.zeros(shape, np.float32)
            depth = np.zeros(shape, np.float32)
        valid = self.valid
        known = (disparity > 0) & (depth > 0)
        valid = known if valid is None else (valid.astype(bool) & known)
        return dataclasses.replace(
            self,
            disparity_gt=np.where(valid, disparity, 0).astype(np.float32),
            depth_gt=np.where(valid, depth, 0).astype(np.float32),
            valid=valid.astype(np.uint8),
        )


def _reciprocal(values: np.ndarray, numerator: float, offset: float) -> np.ndarray:
    """numerator / values + offset where values > 0, else 0."""
    values = np.asarray(values, np.float64)
    positive = values > 0
    out = np.zeros(values.shape, np.float64)
    out[positive] = numerator / values[positive] + offset
    return out.astype(np.float32)
