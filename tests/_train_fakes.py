"""An in-memory stand-in for drjax.data.pipeline.make_train_iterator (same keys, shapes, state).

Each batch is a pure function of (seed, position), so get_state()/set_state() resume exactly.
Scenes: a fronto-parallel plane per image at 5-60 m, f 100 px, b 0.5 m, backbone disparity with
noise and a block of "invalid" pixels.
"""

from __future__ import annotations

import numpy as np


def make_batch(seed: int, position: int, *, batch_size: int, height: int, width: int) -> dict:
    rng = np.random.default_rng([seed, position])
    focal = np.full((batch_size,), 100.0, np.float32)
    baseline = np.full((batch_size,), 0.5, np.float32)
    depth = rng.uniform(5.0, 60.0, (batch_size, 1, 1)) * (
        1.0 + 0.2 * rng.uniform(-1, 1, (batch_size, height, width)))
    depth = depth.astype(np.float32)
    disparity_gt = (focal * baseline)[:, None, None] / depth
    noise = rng.normal(0.0, 0.3, disparity_gt.shape).astype(np.float32)
    backbone_valid = np.ones_like(depth)
    backbone_valid[:, : height // 4, : width // 4] = 0.0
    disparity_backbone = np.maximum(disparity_gt + noise * (1 + 3 * (1 - backbone_valid)), 0.05)
    left = rng.uniform(0, 1, (batch_size, height, width, 3)).astype(np.float32)
    return {
        "left": left,
        "right": np.roll(left, -1, axis=2),
        "disparity_backbone": disparity_backbone.astype(np.float32),
        "backbone_valid": backbone_valid,
        "disparity_gt": disparity_gt.astype(np.float32),
        "depth_gt": depth,
        "valid": np.ones_like(depth),
        "focal": focal,
        "baseline": baseline,
        "doffs": np.zeros((batch_size,), np.float32),
        "max_disparity": np.full((batch_size,), 64.0, np.float32),
    }


class FakeTrainIterator:
    def __init__(self, *, batch_size: int, crop_size=(32, 64), seed: int = 0):
        self.batch_size, self.crop_size, self.seed = batch_size, tuple(crop_size), seed
        self.position = 0

    def __iter__(self):
        return self

    def __next__(self) -> dict:
        batch = make_batch(self.seed, self.position, batch_size=self.batch_size,
                           height=self.crop_size[0], width=self.crop_size[1])
        self.position += 1
        return batch

    def get_state(self) -> dict:
        return {"position": self.position}

    def set_state(self, state: dict) -> None:
        self.position = int(state["position"])


def fake_examples(count: int = 2, *, height: int = 40, width: int = 72, seed: int = 99):
    """Held-out examples as iterate_examples yields them (uint8 images, unbatched)."""
    for i in range(count):
        batch = make_batch(seed, i, batch_size=1, height=height, width=width)
        example = {k: v[0] for k, v in batch.items()}
        for key in ("left", "right"):
            example[key] = (example[key] * 255).astype(np.uint8)
        yield example
