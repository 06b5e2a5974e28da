"""A stage-18 candidate of the DrStereo weights: stage 17 trained with the windowed soft-argmin.

Why: where the 1/4-resolution disparity distribution has two modes (a foreground and a
background at an edge, a seen and a guessed surface in the out-of-view band) the plain
soft-argmin lands between them, on neither surface: a gross error. Run on the shipped stage-17
weights as they are, the windowed soft-argmin (`config.model.mode_window`, the expectation over
the bins within 3 of the most likely one) lowered D1-3px by 0.15 +- 0.03 points on 300 fresh
pairs (seed 45) but raised depth error by 0.106 +- 0.019 m: those weights were trained to put
part of every pixel's estimate in the distribution's tail, which the window cuts. This stage
trains with the window on, so that the network learns to put its estimate inside it; stage 17's
recipe otherwise (whole 192x384 images, two per batch, peak 1e-4, 50 warm-up steps), 1200 steps,
on stage 17's 8000 pairs of seed 20, reshuffled:
    drjax train --config configs/backbone_synthetic_mode_window.py --workdir STAGE18 \\
        --config.train.init_from=STAGE17 --config.data.dir=DATA20
"""

import backbone_synthetic_whole_images


def get_config():
    config = backbone_synthetic_whole_images.get_config()
    config.seed = 21  # another shuffle of the same pairs
    config.model.mode_window = 3
    config.model.mode_threshold = 0.0
    config.train.steps = 1200
    return config
