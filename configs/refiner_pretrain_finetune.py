"""Second stage of the pretrained refiner drjax ships (drjax/models/weights/): continues the
first stage (configs/refiner_pretrain.py, 5000 steps on 960 scenes) on twice the scenes.

Why: the first stage's held-out gain was still growing when its schedule ended (-6.8 % at
step 1000, -17.1 % at 2000, -25.6 % at 5000 on the demo's split). This stage starts from its
weights (`config.train.init_from`: the first stage's workdir, a weights folder or "shipped"),
renders 2400 scenes of the same seed 2 (so the first 1200 are the first stage's, and still none
of the demo's seed-0 or the backbone's seed-1 scenes) and runs a second cosine cycle at half
the first stage's peak rate, as the backbone's second stage does.

`bash launch/pretrain_refiner.sh DIR` runs both stages and packages the result.
"""

import refiner_pretrain


def get_config():
    config = refiner_pretrain.get_config()
    config.train.init_from = "shipped"
    config.train.steps = 4000
    config.train.learning_rate = 5e-4
    config.train.warmup_steps = 100
    return config
