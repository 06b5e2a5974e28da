"""The demo's refiner on the learned backbone (`drjax demo`): configs/synthetic_paper.py (the
paper's network, no extensions) fine-tuned from the refiner drjax ships (drjax/models/weights/,
made by `bash launch/pretrain_refiner.sh`) instead of random weights.

Why: on 2 CPU cores the demo's budget buys a few hundred refiner steps, and the refiner's gain
grows with its steps (docs/BACKBONE.md: -7.6 % at 400 steps, -15.7 % at 1600 from scratch). The
shipped refiner was trained for thousands of steps on the shipped backbone's disparities over
synthetic scenes of their own seed (2), disjoint from the demo's scenes (seed 0) and from the
backbone's training scenes (seed 1); the demo fine-tunes it on its own training split.

The fine-tuning rate was chosen on validation worlds of their own, not on the demo's scenes:
seeds 3 and 4, 200 pairs each through the stage-2 backbone (the shipped one then), 439
fine-tuning steps as the demo ran on 2 cores, 40 held-out pairs each. With the two-stage
refiner (the shipped one then), depth error 3.841 / 3.671 m (backbone) -> 2.742 / 2.653 m as
shipped; fine-tuned at a peak rate of 1e-4:
2.762 / 2.616 m; at 3e-5: 2.747 / 2.605 m, the lower on both worlds. (With the first stage
alone, on seed 3: 3e-4 2.869 m, worse than not fine-tuning, 2.841 m; 1e-4 2.840 m; 3e-5
2.842 m.) With the stage-5 pair (stage-5 backbone, three-stage refiner; the worlds' pairs
through that backbone) 715 steps at 3e-5 give 2.611 -> 2.651 m (seed 3) and 2.274 -> 2.244 m
(seed 4), a wash; no other rate was tried. On the demo's split, measured after the fact, the
same steps moved that refiner 2.555 -> 2.619 m (+2.5 %); with the stage-6 pair shipped now,
665 steps moved it 2.406 -> 2.411 m (+0.2 %). With the stage-11 pair (eight-stage refiner,
2026-12-17) 627 steps at 3e-5 raise depth error on both validation worlds (200 pairs through the
stage-11 backbone: 1.957 -> 2.010 m on seed 3, 1.732 -> 1.764 m on seed 4) and on the demo's
split (1.996 -> 2.043 m): the pretrained refiner has seen 1920 training pairs through this
backbone (and 1920 others through earlier ones), and the demo's 160 now cost it more than they
add. No other rate has been tried on this pair.

Since 2026-12-17 the demo no longer keeps the last step blindly (`drjax.selection`): it trains
on folds 0-3 of its training split, keeps a checkpoint every quarter of the run, and scores
them and the pretrained refiner itself on fold 4 (32 pairs it never trained on); the lowest
mean depth error is the demo's refiner. `drjax demo --no-select` restores the old behaviour.
With the stage-12 pair (nine-stage refiner) on the validation worlds it kept the pretrained
refiner on seed 3 (1.874 m; the last step 1.903 m) and step 82 on seed 4 (1.625 m; pretrained
1.630, last step 1.639 m); on the demo's own split it kept the pretrained refiner (1.908 m).
`drjax demo --from-scratch` trains configs/synthetic_paper.py from random weights.
"""

import synthetic_paper


def get_config():
    config = synthetic_paper.get_config()
    config.train.init_from = "shipped"
    config.train.learning_rate = 3e-5
    return config
