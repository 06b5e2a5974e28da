"""A stage-16 candidate of the DrStereo weights: stage 15 trained on whole 192x384 images.

Why: every stage so far trained on random 128x256 crops of the 192x384 scenes, while every
score is taken on whole images. Scored as the test split is, stage 12 did worse on crops of its
own training scenes than on the whole scenes (D1-3px 8.3 against 6.8 %; docs/BACKBONE.md), and
the pixels that hold most of the gross errors are the ones that need the most context: near
surfaces whose match leaves the right image at its left border, and occlusions beside them. A
crop cuts that context at its left edge where the whole image would not. Same network, same
8000 pairs of seed 17 as stage 15 (the lever is the crop, not new scenes), two whole images
per batch (about the pixels of four crops), at a lower peak rate:
    drjax train --config configs/backbone_synthetic_whole_images.py --workdir STAGE16 \\
        --config.train.init_from=STAGE15 --config.data.dir=DATA17
"""

import backbone_synthetic_stage15


def get_config():
    config = backbone_synthetic_stage15.get_config()
    config.data.crop_size = (192, 384)
    config.train.batch_size = 2
    config.train.steps = 2000
    config.train.learning_rate = 1e-4
    config.train.warmup_steps = 50
    return config
