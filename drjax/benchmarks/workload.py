"""The benchmark problem, defined once for both frameworks (numpy only, no framework import).

A train step is one Adam step (lr 1e-3) of the U-Net on a batch of 7-channel inputs
(B, H, W, 7) with the paper's relative depth loss, mean over valid pixels of |(Z_gt - Z_a)/Z_a - f|
where f is the U-Net's one-channel output. Inference is the U-Net forward pass on one image,
edge-padded to a multiple of 8 as `DepthRefiner` pads, and cropped back.
"""

from __future__ import annotations

import dataclasses
import platform

import numpy as np

FEATURES = (32, 64, 128, 256)
IN_CHANNELS = 7
LEARNING_RATE = 1e-3
KITTI_SIZE = (375, 1242)
PAD_MULTIPLE = 2 ** (len(FEATURES) - 1)


@dataclasses.dataclass(frozen=True)
class Workload:
    """One measured configuration: task "train" | "infer" | "refiner" | "peak" and its shape."""

    task: str
    batch: int
    height: int
    width: int
    features: tuple[int, ...] = FEATURES

    @property
    def megapixels(self) -> float:
        return self.batch * self.height * self.width / 1e6

    def label(self) -> str:
        return f"{self.task} {self.batch}x{self.height}x{self.width}"


def cpu_name() -> str:
    """The CPU model from /proc/cpuinfo (Linux), else the platform's processor string."""
    try:
        with open("/proc/cpuinfo") as cpuinfo:
            for line in cpuinfo:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown cpu"


def padded_size(height: int, width: int, multiple: int = PAD_MULTIPLE) -> tuple[int, int]:
    return height + (-height % multiple), width + (-width % multiple)


def make_batch(workload: Workload, seed: int = 0) -> dict[str, np.ndarray]:
    """Deterministic float32 inputs: x (B, H, W, 7) in [-0.5, 0.5]; depths (B, H, W) in metres."""
    rng = np.random.default_rng(seed)
    shape = (workload.batch, workload.height, workload.width)
    depth_backbone = rng.uniform(5.0, 80.0, shape).astype(np.float32)
    return {
        "x": rng.uniform(-0.5, 0.5, shape + (IN_CHANNELS,)).astype(np.float32),
        "depth_backbone": depth_backbone,
        "depth_gt": (depth_backbone * rng.uniform(0.8, 1.2, shape)).astype(np.float32),
        "valid": (rng.uniform(size=shape) > 0.2).astype(np.float32),
    }


def unet_parameter_count(features=FEATURES, in_channels: int = IN_CHANNELS, out: int = 1) -> int:
    """Parameters of the U-Net (two 3x3 convs per level, 2x2 transposed-conv up, 1x1 head)."""

    def conv(cin, cout, k):
        return k * k * cin * cout + cout

    total, cin = 0, in_channels
    for width in features:
        total += conv(cin, width, 3) + conv(width, width, 3)
        cin = width
    for width in reversed(features[:-1]):
        total += conv(cin, width, 2)  # transposed conv, same parameter shape
        total += conv(2 * width, width, 3) + conv(width, width, 3)
        cin = width
    return total + conv(cin, out, 1)
