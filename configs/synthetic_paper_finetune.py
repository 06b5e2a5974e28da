"""The demo's refiner on the learned backbone (`drjax demo`): configs/synthetic_paper.py (the
paper's network, no extensions) fine-tuned from the refiner drjax ships (drjax/models/weights/,
made by `bash launch/pretrain_refiner.sh`) instead of random weights.

Why: on 2 CPU cores the demo's budget buys a few hundred refiner steps, and the refiner's gain
grows with its steps (docs/BACKBONE.md: -7.6 % at 400 steps, -15.7 % at 1600 from scratch). The
shipped refiner was trained for thousands of steps on the shipped backbone's disparities over
synthetic scenes of their own seed (2), disjoint from the demo's scenes (seed 0) and from the
backbone's training scenes (seed 1); the demo fine-tunes it on its own training split.

The fine-tuning rate was chosen on a validation world of its own (seed 3: 200 pairs through the
shipped backbone, 439 fine-tuning steps as the demo ran on 2 cores, 40 held-out pairs), not on
the demo's: depth error 3.841 m (backbone) -> 2.841 m with the pretrained refiner as shipped;
fine-tuned at a peak rate of 3e-4: 2.869 m (worse), 1e-4: 2.840 m, 3e-5: 2.842 m. At 1e-4 the
demo's fine-tuning keeps what the pretraining learnt; at 3e-4 it undoes some of it.
`drjax demo --from-scratch` trains configs/synthetic_paper.py from random weights.
"""

import synthetic_paper


def get_config():
    config = synthetic_paper.get_config()
    config.train.init_from = "shipped"
    config.train.learning_rate = 1e-4
    return config
