"""A stage-12 candidate of the DrStereo weights: stage 11 grown by a second hourglass at 1/4
(`config.model.stacked_aggregation`), on 8000 new scenes.

Why: after stage 11 the network's D1-3px on the augmented training crops (about 5-6 %) is close
to its D1-3px on fresh validation scenes (6.4-6.6 % on 300-pair worlds of seeds 21 and 22), so
more scenes alone buy little: the network underfits. This stage adds capacity where the disparity
is decided, a second hourglass over the first one's features and disparity distribution that
corrects the cost logits (`drjax.backbones.stereo_net.StackedAggregation`); its output layer
starts at zero, so `config.train.init_from` grows stage 11 into it with the same output. It
keeps stage 11's out-of-view weight and trains on 8000 pairs of a scene seed no earlier stage
used (12), prepared apart:
    drjax prepare --source synthetic --backbone sgbm --data-dir DATA --num-examples 8000 \\
        --height 192 --width 384 --seed 12 --test-fraction 0.02
    drjax train --config configs/backbone_synthetic_stacked.py --workdir STAGE12 \\
        --config.train.init_from=STAGE11 --config.data.dir=DATA
"""

import backbone_synthetic_out_of_view


def get_config():
    config = backbone_synthetic_out_of_view.get_config()
    config.seed = 12
    config.model.stacked_aggregation = True
    config.train.steps = 6000
    config.train.learning_rate = 2.5e-4
    config.train.warmup_steps = 100
    return config
