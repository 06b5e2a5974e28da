"""Second stage of the shipped DrStereo weights: fine-tunes a first-stage run on a larger set.

The first stage (configs/backbone_synthetic.py, 9000 steps on 1000 pairs) was still improving
when its schedule ended, and its held-out EPE sat well above its training EPE. This stage starts
from its weights (`config.train.init_from`: a first-stage workdir, a weights folder, or "shipped"),
renders twice the scenes (2000 pairs, seed 1, so still none of the demo's seed-0 scenes) and runs
a second cosine cycle at half the first stage's peak learning rate.

Measured (the stage-2 weights, shipped until the in-view stages; 2026-12-16, 5340 s on 2 shared
cores): on the demo's held-out split EPE 2.160 -> 1.809 px, D1-3px 12.7 -> 10.3 %, depth error
5.067 -> 4.014 m (SGBM 4.619 px, 12.0 %, 7.659 m); Middlebury zero-shot EPE 1.813 -> 1.686 px.

`bash launch/train_backbone.sh DIR` runs all five stages, scores the result beside SGBM and packages it.
"""

import backbone_synthetic


def get_config():
    config = backbone_synthetic.get_config()
    config.data.auto_prepare.num_examples = 2000
    config.train.init_from = "shipped"
    config.train.steps = 6000
    config.train.learning_rate = 5e-4
    config.train.warmup_steps = 100
    return config
