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

Measured (2026-12-16, 2794 s on 2 cores; the seed-3 and seed-4 validation worlds, 500 pairs
each, against stage 8): EPE 1.353 -> 1.329 px and D1-3px 6.90 -> 6.98 % on seed 3, 1.297 ->
1.237 px and 6.72 -> 6.27 % on seed 4, depth error -5 % and -6 %; the out-of-view pixels, the
module's target, did not improve (EPE 6.67 -> 6.74 and 5.94 -> 6.05 px). It fails the rule the
shipped stages passed (lower EPE and D1-3px on both worlds); stage 10
(configs/backbone_synthetic_context_2.py) continues it, passes, and is shipped
(docs/BACKBONE.md, "Stages 9 and 10").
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
