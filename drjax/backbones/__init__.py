"""Stereo backbones: the disparity a refinement starts from.

The protocol is small, so a user can plug in their own: a backbone is a callable

    backbone(left, right, calibration) -> (disparity, backbone_valid)

with left/right (H, W, 3) uint8 RGB, a `drjax.geometry.Calibration`, disparity (H, W) float32
in pixels *filled so that every pixel is > 0* (use `fill_invalid_along_rows`), backbone_valid
(H, W) uint8 (1 where the backbone matched before filling), plus an attribute `max_disparity`
(pixels: the largest disparity it can report). A backbone that needs to know which example it
is looking at (e.g. one reading precomputed files) sets `needs_example_id = True` and is called
with the keyword `example_id=`. `drjax.backbones.custom.from_callable(fn, max_disparity=...)`
wraps a plain function (a PyTorch model, say) into one (docs/YOUR_BACKBONE.md).
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from drjax.backbones.fill import MIN_DISPARITY, fill_invalid_along_rows

__all__ = ["BACKBONES", "Backbone", "MIN_DISPARITY", "fill_invalid_along_rows", "make_backbone"]


@runtime_checkable
class Backbone(Protocol):
    max_disparity: float

    def __call__(
        self, left: np.ndarray, right: np.ndarray, calibration, /
    ) -> tuple[np.ndarray, np.ndarray]: ...


BACKBONES = ("sgbm", "files", "learned")


def make_backbone(name: str, *, backbone_dir=None, checkpoint=None, **options):
    """The backbone called `name` with its options.

    "sgbm": OpenCV's semi-global matching; "files": disparities precomputed by another network
    (`backbone_dir`); "learned": drjax's own stereo network, DrStereo, with the weights in
    `checkpoint` (a weights folder or a backbone training workdir; None = the shipped weights).
    """
    # Each backbone's stack loads only when one is built: a pool of SGBM workers needs no Flax
    # or weights, the learned backbone no OpenCV matcher (and this package's __init__ must not
    # import its own submodules that import it back).
    if name == "learned":
        from drjax.backbones.learned import LearnedBackbone

        if options:
            raise ValueError(f"backbone 'learned' takes no options {sorted(options)}")
        return LearnedBackbone(checkpoint)
    if checkpoint is not None:
        raise ValueError(f"--backbone-checkpoint applies to backbone 'learned', not {name!r}")
    if name == "sgbm":
        from drjax.backbones.sgbm import SGBMBackbone

        return SGBMBackbone(**options)
    if name == "files":
        from drjax.backbones.files import FilesBackbone

        if backbone_dir is None:
            raise ValueError(
                "backbone 'files' needs --backbone-dir (the folder of disparity files)"
            )
        return FilesBackbone(backbone_dir, **options)
    raise ValueError(f"unknown backbone {name!r}; choose one of {', '.join(BACKBONES)}")


def run_backbone(backbone, example) -> tuple[np.ndarray, np.ndarray]:
    """Calls `backbone` on a StereoExample and checks its output contract."""
    if getattr(backbone, "needs_example_id", False):
        disparity, valid = backbone(
            example.left, example.right, example.calibration, example_id=example.id
        )
    else:
        disparity, valid = backbone(example.left, example.right, example.calibration)
    disparity = np.asarray(disparity, np.float32)
    valid = np.asarray(valid).astype(np.uint8)
    if disparity.shape != example.shape or valid.shape != example.shape:
        raise ValueError(
            f"backbone returned disparity {disparity.shape} / valid {valid.shape} for an image of "
            f"{example.shape} ({example.id})"
        )
    if not (np.all(np.isfinite(disparity)) and np.all(disparity > 0)):
        raise ValueError(f"backbone returned a disparity that is not > 0 everywhere ({example.id})")
    return disparity, valid
