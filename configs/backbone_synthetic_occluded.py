"""A stage-20 candidate of the DrStereo weights: stage 19 trained 2400 more steps with the
occluded pixels weighed 3x.

Why: after stage 19 nearly three in five of the test split's bad pixels lie where the right
image does not show the match: out of view (weighed 3x in the loss since stage 11) or occluded
behind a nearer surface (weighed 1x so far; 8.6 % of the pixels, 21 % of the bad ones). This
candidate weighs the occluded pixels' smooth-L1 term 3x as well (`config.train.occluded_weight`,
`drjax.backbones.objectives.occluded`, the same region `drjax.pixel_regions` scores), everything
else as the stage-20 candidate `configs/backbone_synthetic_mode_window_3.py` (the same 4800
pairs of seed 53 in the same order, 2400 steps, peak 1e-4), so that the pair of them isolates the
weight:
    drjax train --config configs/backbone_synthetic_occluded.py --workdir STAGE20_OCCLUDED \\
        --config.train.init_from=STAGE19 --config.data.dir=DATA53
"""

import backbone_synthetic_mode_window_3


def get_config():
    config = backbone_synthetic_mode_window_3.get_config()
    config.train.occluded_weight = 3.0
    return config
