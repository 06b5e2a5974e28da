"""Stage 7 of the shipped DrStereo weights: stage 6's recipe once more, on 8000 other new scenes.

Stage 6 (configs/backbone_synthetic_fresh_scenes.py) gained more on the validation worlds than
any stage before it, and it ended at stage 5's training error with a lower held-out one: the
new scenes, not a better fit of the old crops, made the gain. This stage renders 8000 pairs of
yet another seed (6; the demo's scenes are seed 0, the validation worlds 3 and 4, stage 6's 5)
and runs one more cosine cycle from stage 6 at a lower peak (2e-4):
    drjax prepare --source synthetic --backbone sgbm --data-dir DATA --num-examples 8000 \
        --height 192 --width 384 --seed 6 --test-fraction 0.02

Measured (2026-12-16, 2915 s on 2 cores; chosen on the seed-3 and seed-4 validation worlds,
500 pairs each, against stage 6): EPE 1.457 -> 1.368 px and D1-3px 7.92 -> 7.32 % on seed 3,
1.442 -> 1.308 px and 7.40 -> 6.95 % on seed 4.
"""

import backbone_synthetic_fresh_scenes


def get_config():
    config = backbone_synthetic_fresh_scenes.get_config()
    config.seed = 6
    config.train.learning_rate = 2e-4
    return config
