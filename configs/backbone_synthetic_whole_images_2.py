"""A stage-17 candidate of the DrStereo weights: stage 16 trained on whole images of new scenes.

Why: stage 16 (configs/backbone_synthetic_whole_images.py) showed that whole 192x384 images
move the gross errors that crops did not (occluded 11.2 -> 9.9 %, out of view 29.2 -> 27.3 % on
the test split), and its D1-3px on its own whole training images was flat at 3.4-3.5 % over its
last thousand steps: more passes over the same 8000 pairs would fit them, new scenes teach. Same
recipe as stage 16 on 8000 new pairs of seed 20:
    drjax train --config configs/backbone_synthetic_whole_images_2.py --workdir STAGE17 \\
        --config.train.init_from=STAGE16 --config.data.dir=DATA20

How it ran (2026-12-17, 2 AMD EPYC cores, otherwise idle): 8000 pairs of seed 20 rendered in
726 s, then 2000 steps in one leg, 20:37-21:41 UTC, 3832 s (1.7-2.0 s per step).

Measured against stage 16 with `drjax backbone compare` (paired per image), under the rule fixed
before anything was rendered (the one stages 13, 15 and 16 shipped on): depth error lower by
more than 2 SE over 600 new pairs of seeds 40 and 41, neither D1-3px nor EPE higher by more
than 2. There: depth error -0.035 +- 0.012 m, D1-3px -0.02 +- 0.05 points, EPE -0.007 +- 0.009
px. Shipped as stage 17 (docs/BACKBONE.md, "Stage 17").
"""

import backbone_synthetic_whole_images


def get_config():
    return backbone_synthetic_whole_images.get_config()
