"""A stage-19 candidate of the DrStereo weights: the stage-18 candidate, trained on with the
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
"""

import backbone_synthetic_mode_window


def get_config():
    config = backbone_synthetic_mode_window.get_config()
    config.seed = 47
    return config
