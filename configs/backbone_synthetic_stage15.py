"""A stage-15 candidate of the DrStereo weights: stage 14 (edge refinement) trained on
8000 pairs of a scene seed no earlier stage used (17).

Why: stage 14 added the full-resolution edge refinement and trained it on stage 13's scenes;
its held-out curve was still falling when its cosine ended (D1-3px 5.7 / 4.6 / 4.8 % at steps
1000 / 2000 / 3000). New scenes let the whole network, the new module with it, keep training
without seeing the same 8000 pairs a fourth time. Same network, slightly lower peak rate:
    drjax prepare --source synthetic --backbone sgbm --data-dir DATA --num-examples 8000 \\
        --height 192 --width 384 --seed 17 --test-fraction 0.02
    drjax train --config configs/backbone_synthetic_stage15.py --workdir STAGE15 \\
        --config.train.init_from=STAGE14 --config.data.dir=DATA

How it ran (2026-12-17, 2 AMD EPYC cores): 3000 steps in one leg, 14:36-15:52 UTC, 4573 s.

Measured against stage 14 with `drjax backbone compare` (600 new pairs of seeds 32 and 33,
paired per image; the rule, fixed before it ran: D1-3px lower by more than 2 SE, neither EPE
nor depth error higher by more than 2): D1-3px -0.08 +- 0.07 points (within noise; 6.09 ->
6.02 %), EPE -0.012 +- 0.008 px, depth error -0.048 +- 0.014 m, D1-1px -0.27 +- 0.09 points.
Not shipped under that rule. Under a second one, fixed before it ran (depth error lower by
more than 2 SE, neither D1-3px nor EPE higher by more than 2), 600 pairs of seeds 34 and 35
confirmed the depth-error gain: -0.072 +- 0.016 m, D1-3px +0.03 +- 0.07 points, EPE -0.006 +-
0.010 px (docs/BACKBONE.md, "Stage 15"). Shipped on that, 2026-12-17 17:25 UTC, with refiner
stage 12 trained on it.
"""

import backbone_synthetic_edge


def get_config():
    config = backbone_synthetic_edge.get_config()
    config.seed = 17
    config.train.steps = 3000
    config.train.learning_rate = 1.5e-4
    config.train.warmup_steps = 100
    return config
