"""Stage 8 of the shipped DrStereo weights: a shorter third fresh-scene cycle, 8000 pairs of seed 7.

Stage 7 (configs/backbone_synthetic_fresh_scenes_2.py) lowered EPE and D1-3px again on both
validation worlds, so this stage renders 8000 pairs of yet another seed (7; the demo's scenes
are seed 0, the validation worlds 3 and 4, stages 6 and 7 seeds 5 and 6) and runs a shorter
cosine cycle from stage 7 at a lower peak (4000 steps at 1.5e-4), so each pair is seen twice:
    drjax prepare --source synthetic --backbone sgbm --data-dir DATA --num-examples 8000 \
        --height 192 --width 384 --seed 7 --test-fraction 0.02

Measured (2026-12-16, 1495 s on 2 cores; chosen on the seed-3 and seed-4 validation worlds,
500 pairs each, against stage 7): EPE 1.368 -> 1.353 px and D1-3px 7.32 -> 6.90 % on seed 3,
1.308 -> 1.297 px and 6.95 -> 6.72 % on seed 4 (depth error +0.7 % and +0.5 %).
"""

import backbone_synthetic_fresh_scenes


def get_config():
    config = backbone_synthetic_fresh_scenes.get_config()
    config.seed = 7
    config.train.steps = 4000
    config.train.learning_rate = 1.5e-4
    return config
