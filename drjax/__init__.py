"""drjax: depth refinement for stereo, in JAX.

The pure core is importable from the top level; training, data and evaluation live in their own
modules (`drjax.train`, `drjax.data`, `drjax.evaluate`, `drjax.infer`).
"""

from drjax.xla_flags import apply_fast_cpu_flags as _apply_fast_cpu_flags

_apply_fast_cpu_flags()  # before anything below imports jax

from drjax.geometry import (  # noqa: E402
    Calibration,
    depth_error_from_disparity_error,
    depth_to_disparity,
    disparity_to_depth,
)
from drjax.losses import (  # noqa: E402
    additive_depth_loss,
    evaluation_mask,
    refine_depth,
    relative_depth_loss,
)
from drjax.warp import warp_right_to_left  # noqa: E402

__version__ = "0.1.0"

__all__ = [
    "Calibration",
    "additive_depth_loss",
    "depth_error_from_disparity_error",
    "depth_to_disparity",
    "disparity_to_depth",
    "evaluation_mask",
    "refine_depth",
    "relative_depth_loss",
    "warp_right_to_left",
    "__version__",
]
