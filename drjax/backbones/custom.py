"""A user's own network as a drjax backbone: wrap a plain function (PyTorch, ONNX, numpy, ...).

    from drjax.backbones.custom import from_callable

    def my_network(left, right):          # (H, W, 3) uint8 RGB each
        ...                               # e.g. torch: to tensor, model(l, r), .cpu().numpy()
        return disparity                  # (H, W) px of the left view; 0 or inf = no estimate

    backbone = from_callable(my_network, max_disparity=192)

The result follows the `drjax.backbones` protocol, so `drjax.data.prepare.prepare_dataset(...,
backbone=backbone)` prepares a data set with it and `drjax.infer.infer_folder(...,
backbone=backbone)` refines pairs with it. Its output goes through the same checks as
`--backbone files` (no NaN, no negative value, one size with the image) and the same hole
filling along rows.
"""

from __future__ import annotations

import inspect

import numpy as np

from drjax.backbones.fill import MIN_DISPARITY, fill_invalid_along_rows


class CallableBackbone:
    """`function(left, right[, calibration])` -> disparity, or (disparity, valid), as a backbone.

    Args:
      function: takes (H, W, 3) uint8 RGB left and right images (and the pair's
        `drjax.geometry.Calibration` when it accepts three positional arguments); returns the
        left view's disparity (H, W) in pixels at the images' resolution, with 0 or +inf where
        it has no estimate (filled along rows, marked invalid), or a tuple (disparity, valid)
        with valid (H, W) 1 where trusted (values where it is 0 are kept, marked invalid).
      max_disparity: the largest disparity the network can report, pixels (evaluation ignores
        true disparities at or above it, as the paper's protocol does).
      name: what a prepared data set records as its backbone (default: the function's name).
      single_process: True (default) makes `drjax prepare` call it in one process: a network
        already uses every core (or the GPU), and a torch model need not be picklable.
    """

    def __init__(self, function, *, max_disparity: float, name: str | None = None,
                 single_process: bool = True, min_disparity: float = MIN_DISPARITY):
        if not callable(function):
            raise TypeError(f"from_callable needs a function, got {type(function).__name__}")
        if not float(max_disparity) > 0:
            raise ValueError(f"max_disparity must be > 0 pixels, got {max_disparity}")
        self.function = function
        self.max_disparity = float(max_disparity)
        self.min_disparity = float(min_disparity)
        self.single_process = bool(single_process)
        self.__name__ = name or getattr(function, "__name__", type(function).__name__)
        self._wants_calibration = _positional_arity(function) >= 3

    def __call__(self, left, right, calibration=None):
        from drjax.backbones.files import check_disparity_values

        if self._wants_calibration:
            out = self.function(left, right, calibration)
        else:
            out = self.function(left, right)
        valid = None
        if isinstance(out, tuple):
            out, valid = out
        disparity = np.asarray(out, np.float32)
        if disparity.ndim == 3 and 1 in (disparity.shape[0], disparity.shape[-1]):
            disparity = np.squeeze(disparity)  # (1, H, W) or (H, W, 1), as networks return
        shape = tuple(np.shape(left)[:2])
        if disparity.shape != shape:
            raise ValueError(
                f"backbone {self.__name__!r} returned a disparity of {disparity.shape} for an "
                f"image of {shape} (H, W); return it at the image's resolution (a disparity "
                "computed at lower resolution is resized and multiplied by the width ratio)")
        check_disparity_values(disparity, f"backbone {self.__name__!r}")
        estimated = np.isfinite(disparity) & (disparity > 0)
        # Only pixels without an estimate are filled: a value the network gave stays, even where
        # its own `valid` says it is unsure (that goes to backbone_valid).
        filled = fill_invalid_along_rows(disparity, estimated, min_disparity=self.min_disparity)
        filled = np.where(estimated, np.maximum(disparity, self.min_disparity), filled)
        valid = estimated if valid is None else estimated & (np.asarray(valid) > 0)
        return filled.astype(np.float32), valid.astype(np.uint8)


def _positional_arity(function) -> int:
    try:
        parameters = inspect.signature(function).parameters.values()
    except (TypeError, ValueError):  # a builtin without a signature: the two images
        return 2
    kinds = (inspect.Parameter.POSITIONAL_ONLY, inspect.Parameter.POSITIONAL_OR_KEYWORD)
    if any(p.kind == inspect.Parameter.VAR_POSITIONAL for p in parameters):
        return 3
    return sum(p.kind in kinds for p in parameters)


def from_callable(function, *, max_disparity: float, name: str | None = None,
                  single_process: bool = True) -> CallableBackbone:
    """`function` as a drjax backbone (see `CallableBackbone` for what it takes and returns)."""
    return CallableBackbone(function, max_disparity=max_disparity, name=name,
                            single_process=single_process)
