"""One prepared example's features, as both runners of `drjax prepare` make them: the local
process pool (drjax.data.prepare) and Apache Beam (drjax.data.beam).

Each worker process builds its reader and backbone once (`init_worker`), then turns (id, fold)
tasks into feature dictionaries (`make_record`) with the keys of drjax.data.tfds_builder.
"""

from __future__ import annotations

import cv2
import numpy as np

from drjax.backbones import make_backbone, run_backbone
from drjax.data.formats import encode_png

_WORKER = {}


def build_backbone(spec):
    """The backbone `spec` names: a callable as it is, or (name, backbone_dir, options)."""
    if callable(spec):
        return spec
    name, backbone_dir, options = spec
    return make_backbone(name, backbone_dir=backbone_dir, **options)


def init_worker(reader, backbone_spec) -> None:
    """Sets up this process to make records: its reader and its backbone."""
    cv2.setNumThreads(1)  # one core per process: the pool already uses them all
    _WORKER["reader"] = reader
    _WORKER["backbone"] = build_backbone(backbone_spec)


def make_record(task) -> dict:
    """The feature dictionary of example `task` = (id, fold), read and run through the backbone
    of `init_worker`: PNG-encoded images, disparities (px) and depth (m) as float32 planes."""
    example_id, fold = task
    example = _WORKER["reader"].load(example_id)
    backbone = _WORKER["backbone"]
    disparity, backbone_valid = run_backbone(backbone, example)
    calib = example.calibration
    return {
        "left": encode_png(example.left),
        "right": encode_png(example.right),
        "disparity_backbone": disparity.astype(np.float32),
        "backbone_valid": backbone_valid.astype(np.uint8),
        "disparity_gt": example.disparity_gt.astype(np.float32),
        "depth_gt": example.depth_gt.astype(np.float32),
        "valid": example.valid.astype(np.uint8),
        "focal": np.float32(calib.focal),
        "baseline": np.float32(calib.baseline),
        "doffs": np.float32(calib.doffs),
        "max_disparity": np.float32(backbone.max_disparity),
        "id": example.id,
        "fold": np.int64(fold),
    }
