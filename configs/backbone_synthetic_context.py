"""Stage 9 of the DrStereo weights: the context refinement grown onto stage 8, on 8000 new scenes.

After stage 8 (configs/backbone_synthetic_fresh_scenes_3.py) three in five of the network's
bad pixels are ones whose match the right image does not show (out of view or occluded), and
fresh scenes lowered D1-3px by less at each stage. `model.context_refine` adds a U-Net at 1/2
to 1/16 resolution (drjax.backbones.stereo_net.ContextRefinement) that sees where the current
disparity's match is out of view or photometrically wrong, with a receptive field wide enough
to guess those pixels from their surroundings. Its output layer starts at zero, so the run
starts from exactly stage 8's output (`config.train.init_from` grows the weights). The data
set is 8000 pairs of a seed no earlier stage used (8), prepared apart:
    drjax prepare --source synthetic --backbone sgbm --data-dir DATA --num-examples 8000 \
        --height 192 --width 384 --seed 8 --test-fraction 0.02
"""

import backbone_synthetic_fresh_scenes


def get_config():
    config = backbone_synthetic_fresh_scenes.get_config()
    config.seed = 8
    config.model.context_refine = True
    config.model.context_widths = (16, 24, 32, 48)
    config.train.steps = 6000
    config.train.learning_rate = 2.5e-4
    config.train.warmup_steps = 100
    return config
