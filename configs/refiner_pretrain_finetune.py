"""Second stage of the pretrained refiner drjax ships (drjax/models/weights/): continues the
first stage (configs/refiner_pretrain.py, 5000 steps on 960 scenes) on twice the scenes.

Why: the refiner's gain grows with its training (docs/BACKBONE.md), and a longer run on the
same 960 scenes would mostly revisit them. This stage starts from its
weights (`config.train.init_from`: the first stage's workdir, a weights folder or "shipped"),
renders 2400 scenes of the same seed 2 (so the first 1200 are the first stage's, and still none
of the demo's seed-0 or the backbone's seed-1 scenes) and runs a second cosine cycle at half
the first stage's peak rate, as the backbone's second stage does.

Whether this stage ships was decided on a validation world of its own (seed 3), not on the
demo's scenes. `bash launch/pretrain_refiner.sh DIR` runs both stages and packages the result.
"""

import refiner_pretrain


def get_config():
    config = refiner_pretrain.get_config()
    config.train.init_from = "shipped"
    config.train.steps = 4000
    config.train.learning_rate = 5e-4
    config.train.warmup_steps = 100
    return config
