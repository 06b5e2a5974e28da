"""A stage-14 candidate of the DrStereo weights: stage 13 grown by a full-resolution edge
refinement (`config.model.edge_refine`), trained on stage 13's scenes.

Why: every stage before this one decides disparity at 1/4 or 1/2 resolution and upsamples it,
and a quarter of the bad pixels (D1-3px) lie within 3 px of a depth discontinuity, where a jump
placed a pixel off makes the pixels between wrong by the whole jump. The edge refinement
(`drjax.backbones.stereo_net.EdgeRefinement`) corrects the disparity at full resolution from the
left image and the photometric error of the right image warped by it; its output layer starts at
zero, so `config.train.init_from` grows stage 13 into it with the same output. It trains on
stage 13's 8000 pairs of seed 14 (the lever here is the new module, not new scenes):
    drjax prepare --source synthetic --backbone sgbm --data-dir DATA --num-examples 8000 \\
        --height 192 --width 384 --seed 14 --test-fraction 0.02
    drjax train --config configs/backbone_synthetic_edge.py --workdir STAGE14 \\
        --config.train.init_from=STAGE13 --config.data.dir=DATA

How the shipped weights ran (2026-12-17, 2 AMD EPYC cores): 3000 steps in one leg, 11:39-13:00
UTC, 4895 s (1.3-1.6 s per step; the module adds about 0.4 s to a step of stage 13's 1 s).

Measured against stage 13 with `drjax backbone compare` (600 new pairs of seeds 30 and 31,
paired per image; the rule, fixed before it ran: D1-3px lower by more than 2 SE, neither EPE
nor depth error higher by more than 2): D1-3px -0.22 +- 0.07 points (6.36 -> 6.14 %), EPE
-0.028 +- 0.009 px, depth error -0.055 +- 0.016 m; shipped (docs/BACKBONE.md, "Stage 14").
"""

import backbone_synthetic_stage13


def get_config():
    config = backbone_synthetic_stage13.get_config()
    config.model.edge_refine = True
    config.model.edge_refine_width = 16
    config.train.steps = 3000
    config.train.learning_rate = 2e-4
    config.train.warmup_steps = 100
    return config
