"""A stage-11 candidate of the DrStereo weights, not shipped: stage 10 trained on 8000 new scenes
with its out-of-view pixels weighted up.

After stage 10 (configs/backbone_synthetic_context_2.py) the pixels whose match lies left of the
right image hold 42 % of the test split's bad pixels (D1-3px), and the network gets them wrong
by value, not by place: for 94 % of them its own match is out of view too, and it
under-estimates them by 5 px on average. This stage weighs those pixels 3x in the smooth-L1
term (`config.train.out_of_view_weight`; "out of view" within each training crop, since the
crop is all the network sees) so that more of the context refinement's capacity goes to them,
and trains on 8000 pairs of a scene seed no earlier stage used (10), prepared apart:
    drjax prepare --source synthetic --backbone sgbm --data-dir DATA --num-examples 8000 \\
        --height 192 --width 384 --seed 10 --test-fraction 0.02
    drjax train --config configs/backbone_synthetic_out_of_view.py --workdir STAGE11 \\
        --config.train.init_from=STAGE10 --config.data.dir=DATA

Measured (2026-12-17, 2216 s on 2 idle cores; the seed-3 and seed-4 validation worlds, 500 pairs
each, against stage 10, the rule fixed before the run): EPE 1.266 -> 1.285 px and D1-3px 6.42 ->
6.69 % on seed 3, 1.229 -> 1.211 px and 6.24 -> 6.15 % on seed 4. It fails the rule. The
out-of-view pixels improved on seed 4 only (D1-3px 38.8 -> 36.7 %; seed 3 39.4 -> 40.4 %) and
the occluded ones got worse on both (14.2 -> 14.5 %, 14.2 -> 15.1 %).
"""

import backbone_synthetic_context_2


def get_config():
    config = backbone_synthetic_context_2.get_config()
    config.seed = 10
    config.train.steps = 4500
    config.train.learning_rate = 1.5e-4
    config.train.warmup_steps = 50
    config.train.out_of_view_weight = 3.0
    return config
