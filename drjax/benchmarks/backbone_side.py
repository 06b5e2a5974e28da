"""The backbone sides of the benchmark: SGBM and the learned DrStereo on one rectified pair.

Each serves the worker protocol (setup(), run(n) -> seconds per call, info) for the "backbone"
task. A call is the whole backbone as `drjax prepare` / `drjax infer` call it: two (H, W, 3)
uint8 images in, the filled disparity and backbone_valid out.

The learned side loads the shipped weights (checkpoint None) or a weights folder / backbone
training workdir. When the shipped weights are missing it times a DrStereo of the default
config (drjax.tasks.backbone.build_model({})) with random weights instead and says so in
`info["weights"]`: the network's cost does not depend on its weights.

Each side imports its own stack inside its functions (OpenCV for SGBM, Flax and the weights for
the learned one), so an SGBM worker process never loads JAX's network code.
"""

from __future__ import annotations

import time

# isort: off
import drjax  # noqa: F401  (applies the fast XLA CPU flags before jax starts)
import numpy as np
# isort: on

if __package__:
    from . import workload as wl
else:  # run by path inside a benchmark worker
    import workload as wl

RANDOM_INIT = "random init"
SHIPPED = "shipped"
SHIFT = 16  # px: the pair's disparity


def stereo_pair(height: int, width: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """A deterministic textured uint8 pair: blocky colour texture plus noise, right view shifted
    by SHIFT px (content barely changes either backbone's time; the size does)."""
    rng = np.random.default_rng(seed)
    coarse = rng.integers(0, 256, (-(-height // 4), -(-(width + SHIFT) // 4), 3))
    texture = np.kron(coarse, np.ones((4, 4, 1)))[:height, : width + SHIFT]
    texture = np.clip(texture + rng.normal(0, 12, texture.shape), 0, 255).astype(np.uint8)
    return (np.ascontiguousarray(texture[:, SHIFT:]),
            np.ascontiguousarray(texture[:, : width]))


def shipped_weights_present() -> bool:
    from drjax.backbones import learned

    return all((learned.WEIGHTS_DIR / name).is_file()
               for name in (learned.MANIFEST_NAME, learned.PARAMS_NAME))


def learned_backbone(checkpoint: str | None):
    """(LearnedBackbone, weights label): "shipped", the checkpoint's path, or RANDOM_INIT."""
    import pathlib

    from drjax.backbones import learned

    if checkpoint is not None:
        return (learned.LearnedBackbone(checkpoint),
                str(pathlib.Path(checkpoint).expanduser().absolute()))
    if shipped_weights_present():
        return learned.LearnedBackbone(None), SHIPPED
    from drjax.tasks.backbone import build_model, model_defaults

    if __package__:
        from .jax_side import random_params
    else:
        from jax_side import random_params
    model = build_model({})
    image = np.zeros((1, 64, 64, 3), np.float32)
    # LearnedBackbone's __call__ with these weights; its __init__ would load shipped ones.
    backbone = learned.LearnedBackbone.__new__(learned.LearnedBackbone)
    backbone.checkpoint, backbone.model = None, model
    backbone.params = random_params(model, image, image)["params"]
    backbone.manifest = {"architecture": learned.ARCHITECTURE, "model": model_defaults()}
    return backbone, RANDOM_INIT


class _BackboneSide:
    """setup() builds the backbone and makes one warm-up call; run(n) times n more."""

    framework = "backbone"

    def __init__(self, workload: wl.Workload, *, checkpoint: str | None = None,
                 num_disparities: int = 192):
        if workload.task != "backbone" or workload.batch != 1:
            raise ValueError(f"a backbone side times one pair, got {workload.label()}")
        self.workload, self.checkpoint, self.num_disparities = (workload, checkpoint,
                                                                 num_disparities)
        self.info: dict = {"device": f"cpu: {wl.cpu_name()}"}
        self._pair = stereo_pair(workload.height, workload.width)

    def _build(self):
        raise NotImplementedError

    def setup(self) -> None:
        start = time.perf_counter()
        self._backbone = self._build()
        self.info["build_s"] = time.perf_counter() - start
        start = time.perf_counter()
        disparity, valid = self._backbone(*self._pair)  # warm-up (compiles the network)
        self.info["first_call_s"] = time.perf_counter() - start
        if disparity.shape != self._pair[0].shape[:2] or not np.all(disparity > 0):
            raise RuntimeError(f"{self.framework} gave a disparity outside its contract")

    def run(self, n: int) -> list[float]:
        times = []
        for _ in range(n):
            start = time.perf_counter()
            self._backbone(*self._pair)
            times.append(time.perf_counter() - start)
        return times

    def device_peak_bytes(self) -> int | None:
        return None


class SGBMSide(_BackboneSide):
    framework = "sgbm"

    def _build(self):
        import cv2

        from drjax.backbones.sgbm import SGBMBackbone

        self.info.update(version=cv2.__version__, num_disparities=self.num_disparities,
                         weights=None)
        return SGBMBackbone(num_disparities=self.num_disparities)


class LearnedSide(_BackboneSide):
    framework = "learned"

    def _build(self):
        import jax

        backbone, weights = learned_backbone(self.checkpoint)
        self.info.update(
            version=jax.__version__, weights=weights, model=dict(backbone.manifest["model"]),
            max_disparity=backbone.max_disparity,
            parameters=int(sum(np.size(p) for p in jax.tree.leaves(backbone.params))))
        device = jax.devices()[0]
        if device.platform != "cpu":
            self.info["device"] = f"{device.platform}: {device.device_kind}"
        return backbone

    def device_peak_bytes(self) -> int | None:
        import jax

        stats = jax.devices()[0].memory_stats() or {}
        peak = stats.get("peak_bytes_in_use")
        return int(peak) if peak is not None else None
