"""Stage 10 of the shipped DrStereo weights: a second, gentler cycle of the context-refined
network on stage 9's scenes.

Stage 9 (configs/backbone_synthetic_context.py) lowered EPE on both validation worlds but not
D1-3px on seed 3, and its last 1000 training steps were still falling. This stage runs 3000 more
steps from it at a lower peak (1e-4, 50 warm-up steps) on the same 8000 seed-8 pairs, shuffled
anew (config.seed 9; the scenes stay seed 8's: pass stage 9's data set as config.data.dir):
    drjax train --config configs/backbone_synthetic_context_2.py --workdir STAGE10 \
        --config.train.init_from=STAGE9 --config.data.dir=STAGE9_DATA

Measured (2026-12-16, 1910 s on 2 cores, shared with a test run for its first ten minutes;
the seed-3 and seed-4 validation worlds, 500 pairs each, against stage 8, the rule fixed
before stage 9 ran): EPE 1.353 -> 1.266 px and D1-3px 6.90 -> 6.42 % on seed 3, 1.297 -> 1.229
px and 6.72 -> 6.24 % on seed 4, depth error -8 % on both.
"""

import backbone_synthetic_context


def get_config():
    config = backbone_synthetic_context.get_config()
    config.seed = 9
    config.train.steps = 3000
    config.train.learning_rate = 1e-4
    config.train.warmup_steps = 50
    return config
