"""Last stages of the shipped DrStereo weights: in-view channels, on twice the second stage's scenes.

A third of D1-3px of the second-stage weights sat on the 6 % of pixels whose match is out of the
right image (x - d < 0, drjax.pixel_regions), where the cost volume holds no evidence and the
network has to guess from context. `model.in_view_channels` hands it, per disparity bin, whether
that bin's match is in view; `train.init_from` weights without those channels are grown with zero
kernels, so training starts from exactly their function.

The shipped weights came from three runs on one set of 4000 seed-1 pairs (launch/train_backbone.sh):
2000 steps at peak 2.5e-4 without the channels, 1500 steps at 2.5e-4 with them, then this config,
6000 steps at 5e-4.

Measured (2026-12-16, 2 cores; model chosen on the seed-3 and seed-4 validation worlds, 500
pairs each): EPE 1.902 -> 1.586 px and D1-3px 9.73 -> 8.46 % on seed 4 (seed 3: 1.820 -> 1.645,
9.64 -> 8.70 %); then, scored once, on the demo's held-out split EPE 1.809 -> 1.595 px,
D1-3px 10.3 -> 9.1 %, depth error 4.014 -> 3.524 m (SGBM 4.619 px, 12.0 %, 7.659 m); Middlebury
zero-shot EPE 1.686 -> 1.447 px.
"""

import backbone_synthetic_finetune


def get_config():
    config = backbone_synthetic_finetune.get_config()
    config.model.in_view_channels = True
    config.data.auto_prepare.num_examples = 4000
    config.train.steps = 6000
    config.train.learning_rate = 5e-4
    config.train.warmup_steps = 100
    return config
