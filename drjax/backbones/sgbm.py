"""OpenCV's semi-global block matching as the embedded backbone."""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np

from drjax.backbones.fill import MIN_DISPARITY, fill_invalid_along_rows

_MODES = {
    "sgbm": cv2.STEREO_SGBM_MODE_SGBM,
    "hh": cv2.STEREO_SGBM_MODE_HH,
    "sgbm_3way": cv2.STEREO_SGBM_MODE_SGBM_3WAY,
}


@dataclasses.dataclass(frozen=True)
class SGBMBackbone:
    """cv2.StereoSGBM with the left border padded and holes filled along rows.

    Without padding SGBM cannot match the leftmost `num_disparities` columns (their matches
    would lie left of the right image), so both images are padded on the left by
    `num_disparities` replicated columns and the result is cropped back.

    Attributes:
      num_disparities: search range in pixels (a multiple of 16); also `max_disparity`.
      block_size: matching window side (odd).
      p1, p2: smoothness penalties per channel and window pixel (P = p * 3 * block_size^2).
      uniqueness_ratio, speckle_window_size, speckle_range, disp12_max_diff, pre_filter_cap:
        as in OpenCV.
      mode: "sgbm", "hh" or "sgbm_3way".
      min_disparity: floor of the filled map, pixels (depth stays finite everywhere).
    """

    num_disparities: int = 128
    block_size: int = 5
    p1: int = 8
    p2: int = 32
    uniqueness_ratio: int = 10
    speckle_window_size: int = 100
    speckle_range: int = 2
    disp12_max_diff: int = 1
    pre_filter_cap: int = 63
    mode: str = "sgbm_3way"
    min_disparity: float = MIN_DISPARITY

    def __post_init__(self):
        if self.num_disparities <= 0 or self.num_disparities % 16:
            raise ValueError(
                f"num_disparities must be a positive multiple of 16, got {self.num_disparities}"
            )
        if self.block_size < 1 or self.block_size % 2 == 0:
            raise ValueError(f"block_size must be odd and positive, got {self.block_size}")
        if self.mode not in _MODES:
            raise ValueError(f"mode must be one of {sorted(_MODES)}, got {self.mode!r}")
        if not self.min_disparity > 0:
            raise ValueError(f"min_disparity must be > 0, got {self.min_disparity}")

    @property
    def max_disparity(self) -> float:
        return float(self.num_disparities)

    def _matcher(self):
        area = 3 * self.block_size**2
        return cv2.StereoSGBM_create(
            minDisparity=0,
            numDisparities=self.num_disparities,
            blockSize=self.block_size,
            P1=self.p1 * area,
            P2=self.p2 * area,
            disp12MaxDiff=self.disp12_max_diff,
            preFilterCap=self.pre_filter_cap,
            uniquenessRatio=self.uniqueness_ratio,
            speckleWindowSize=self.speckle_window_size,
            speckleRange=self.speckle_range,
            mode=_MODES[self.mode],
        )

    def raw(self, left, right) -> tuple[np.ndarray, np.ndarray]:
        """Unfilled SGBM disparity (H, W) float32 px and its validity (H, W) uint8."""
        left, right = np.ascontiguousarray(left), np.ascontiguousarray(right)
        if left.shape != right.shape or left.ndim != 3 or left.dtype != np.uint8:
            raise ValueError(
                f"SGBM needs two uint8 (H, W, 3) images of one size, got {left.shape} {left.dtype} "
                f"and {right.shape} {right.dtype}"
            )
        pad = self.num_disparities
        left_padded = cv2.copyMakeBorder(left, 0, 0, pad, 0, cv2.BORDER_REPLICATE)
        right_padded = cv2.copyMakeBorder(right, 0, 0, pad, 0, cv2.BORDER_REPLICATE)
        fixed = self._matcher().compute(left_padded, right_padded)[:, pad:]
        # SGBM reports disparity * 16; negative means no match, 0 is useless (infinite depth).
        valid = fixed > 0
        return (fixed.astype(np.float32) / 16.0) * valid, valid.astype(np.uint8)

    def __call__(self, left, right, calibration=None) -> tuple[np.ndarray, np.ndarray]:
        """Filled disparity (H, W) float32 px, > 0 everywhere, and backbone_valid (H, W) uint8."""
        disparity, valid = self.raw(left, right)
        filled = fill_invalid_along_rows(disparity, valid, min_disparity=self.min_disparity)
        return filled, valid
