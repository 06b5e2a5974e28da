"""Stereo triangulation: disparity <-> depth and the propagation of disparity error into depth.

Units throughout: disparity and doffs in pixels, focal length in pixels, baseline and depth in
metres. Depth 0 and disparity 0 are the invalid markers (as in KITTI files).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
from jax.typing import ArrayLike

from drjax import _checks


@dataclasses.dataclass(frozen=True)
class Calibration:
    """A rectified stereo camera.

    Attributes:
      focal: horizontal focal length f_x, pixels.
      baseline: distance between the optical centres, metres.
      doffs: x-difference of the principal points (right minus left, Middlebury convention),
        pixels; depth = baseline * focal / (disparity + doffs).
    """

    focal: float
    baseline: float
    doffs: float = 0.0

    def __post_init__(self):
        _checks.require_positive_scalar("focal", self.focal)
        _checks.require_positive_scalar("baseline", self.baseline)
        _checks.require_finite_scalar("doffs", self.doffs)

    @property
    def focal_baseline(self) -> float:
        """b * f in metre-pixels: the constant that depth * disparity equals."""
        return float(self.focal) * float(self.baseline)

    def scaled(self, factor: float) -> Calibration:
        """The calibration of the same camera after resizing the images by `factor`."""
        return Calibration(self.focal * factor, self.baseline, self.doffs * factor)


def _check_calibration(focal, baseline, doffs) -> None:
    _checks.require_positive_scalar("focal", focal)
    _checks.require_positive_scalar("baseline", baseline)
    _checks.require_finite_scalar("doffs", doffs)


def _safe_reciprocal_scale(numerator: jax.Array, denominator: jax.Array) -> jax.Array:
    """numerator / denominator where denominator > 0, else 0; gradients finite everywhere.

    The double-where keeps the unselected branch from producing inf (and NaN gradients).
    """
    positive = denominator > 0
    safe = jnp.where(positive, denominator, 1.0)
    return jnp.where(positive, numerator / safe, 0.0)


def disparity_to_depth(
    disparity: ArrayLike, *, focal: ArrayLike, baseline: ArrayLike, doffs: ArrayLike = 0.0
) -> jax.Array:
    """Triangulates depth Z = baseline * focal / (disparity + doffs).

    Args:
      disparity: (...) disparity in pixels, any shape.
      focal: focal length in pixels; a scalar or broadcastable to `disparity`.
      baseline: baseline in metres; a scalar or broadcastable to `disparity`.
      doffs: principal-point offset in pixels (0 for KITTI and SceneFlow).

    Returns:
      (...) depth in metres, 0 where disparity + doffs <= 0 (the invalid marker). Gradients are
      finite everywhere, also at invalid pixels.
    """
    _check_calibration(focal, baseline, doffs)
    disparity = jnp.asarray(disparity, dtype=jnp.result_type(float))
    return _safe_reciprocal_scale(jnp.asarray(baseline) * jnp.asarray(focal), disparity + doffs)


def depth_to_disparity(
    depth: ArrayLike, *, focal: ArrayLike, baseline: ArrayLike, doffs: ArrayLike = 0.0
) -> jax.Array:
    """Inverse of `disparity_to_depth`: d = baseline * focal / Z - doffs.

    Args:
      depth: (...) depth in metres.
      focal: focal length in pixels.
      baseline: baseline in metres.
      doffs: principal-point offset in pixels.

    Returns:
      (...) disparity in pixels; 0 where depth <= 0 (invalid).
    """
    _check_calibration(focal, baseline, doffs)
    depth = jnp.asarray(depth, dtype=jnp.result_type(float))
    disparity = _safe_reciprocal_scale(jnp.asarray(baseline) * jnp.asarray(focal), depth)
    return jnp.where(depth > 0, disparity - doffs, 0.0)


def depth_error_from_disparity_error(
    disparity_error: ArrayLike, depth: ArrayLike, *, focal: ArrayLike, baseline: ArrayLike
) -> jax.Array:
    """First-order depth error of a disparity error (the paper's eq. 2): eps_Z = eps_d Z^2/(b f).

    Args:
      disparity_error: (...) disparity error eps_d in pixels.
      depth: (...) true depth Z in metres, broadcastable with `disparity_error`.
      focal: focal length in pixels.
      baseline: baseline in metres.

    Returns:
      (...) depth error in metres. With eps_d = d_a - d_gt (estimate minus truth) it
      approximates Z_gt - Z_a, as in eq. 2; valid while |eps_d| << d_gt.
    """
    _check_calibration(focal, baseline, 0.0)
    depth = jnp.asarray(depth, dtype=jnp.result_type(float))
    return jnp.asarray(disparity_error) * depth**2 / (jnp.asarray(baseline) * jnp.asarray(focal))
