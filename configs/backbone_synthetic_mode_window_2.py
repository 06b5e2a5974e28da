"""Stage 19 of the DrStereo weights: the stage-18 candidate, trained on with the
windowed soft-argmin on 3000 new pairs of seed 47.

Why: the stage-18 candidate (configs/backbone_synthetic_mode_window.py, 1200 steps with
`model.mode_window` 3 from the shipped stage 17) lowered D1-3px by 0.12 +- 0.06 points over 600
fresh pairs with EPE and depth error unmoved: trained with the window, the network no longer
pays for it in depth error, but 1200 steps on the stage-17 pairs were not enough to pass its rule
(D1-3px lower by more than two standard errors). This candidate trains it 1200 steps more, same
recipe, on new scenes:
    drjax prepare --source synthetic --backbone sgbm --data-dir DATA47 --num-examples 3000 \\
        --height 192 --width 384 --seed 47 --test-fraction 0.02
    drjax train --config configs/backbone_synthetic_mode_window_2.py --workdir STAGE19 \\
        --config.train.init_from=STAGE18 --config.data.dir=DATA47

How it ran (2026-12-18, 2 AMD EPYC cores, otherwise idle): 3000 pairs rendered in 193 s, then
1200 steps, 00:30-00:57 UTC, 1564 s. Against stage 17 over 600 new pairs of seeds 49 and 50,
under a rule fixed before anything was rendered (D1-3px lower by more than 2 SE, neither EPE nor
depth error higher by more than 2): D1-3px -0.18 +- 0.05 points (5.70 -> 5.52 %), EPE -0.016 +-
0.006 px, depth error -0.011 +- 0.012 m. Shipped as stage 19 (docs/BACKBONE.md, "Stage 19").
"""

import backbone_synthetic_mode_window


def get_config():
    config = backbone_synthetic_mode_window.get_config()
    config.seed = 47
    return config
