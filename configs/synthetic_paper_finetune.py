"""The demo's refiner on the learned backbone (`drjax demo`): configs/synthetic_paper.py (the
paper's network, no extensions) fine-tuned from the refiner drjax ships (drjax/models/weights/,
made by `bash launch/pretrain_refiner.sh`) instead of random weights.

Why: on 2 CPU cores the demo's budget buys a few hundred refiner steps, and the refiner's gain
grows with its steps (docs/BACKBONE.md: -7.6 % at 400 steps, -15.7 % at 1600 from scratch). The
shipped refiner was trained for thousands of steps on the shipped backbone's disparities over
synthetic scenes of their own seed (2), disjoint from the demo's scenes (seed 0) and from the
backbone's training scenes (seed 1); the demo fine-tunes it on its own training split. A lower
peak rate than from scratch, so that fine-tuning adapts rather than undoes the pretrained
weights. `drjax demo --from-scratch` trains configs/synthetic_paper.py from random weights.
"""

import synthetic_paper


def get_config():
    config = synthetic_paper.get_config()
    config.train.init_from = "shipped"
    config.train.learning_rate = 3e-4
    return config
