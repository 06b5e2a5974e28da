"""Stage 6 of the shipped DrStereo weights: the in-view network on 8000 scenes it never saw.

At the end of stage 5 (configs/backbone_synthetic_inview.py) the training EPE on augmented
crops averaged 1.31 px over its last 1000 steps and its held-out EPE was 1.61 px, after 6000
steps of batch 4 had gone six times over the same 4000 pairs. This stage renders 8000 new pairs
of another seed (5; the demo's scenes are seed 0, the validation worlds 3 and 4) and runs one
more cosine cycle at a lower peak (3e-4), so the network sees each pair about 3.5 times.

The data set is prepared apart (launch/train_backbone.sh), with 2 % held out rather than 20 %:
    drjax prepare --source synthetic --backbone sgbm --data-dir DATA --num-examples 8000 \
        --height 192 --width 384 --seed 5 --test-fraction 0.02

Measured (2026-12-16, 4697 s on 2 cores; chosen on the seed-3 and seed-4 validation worlds,
500 pairs each, against stage 5): EPE 1.645 -> 1.457 px and D1-3px 8.70 -> 7.92 % on seed 3,
1.586 -> 1.442 px and 8.46 -> 7.40 % on seed 4.
"""

import backbone_synthetic_inview


def get_config():
    config = backbone_synthetic_inview.get_config()
    config.seed = 5
    config.data.auto_prepare.num_examples = 8000
    config.train.steps = 7000
    config.train.learning_rate = 3e-4
    config.train.warmup_steps = 100
    return config
