"""Stage 18 of the DrStereo weights: stage 17 trained with the windowed soft-argmin.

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

How it ran (2026-12-17 23:56 to 2026-12-18 00:22 UTC, 1560 s, 2 AMD EPYC cores, otherwise idle).
Against stage 17 over 600 new pairs of seeds 43 and 44 (`drjax backbone compare`, paired per
image), under a rule fixed before it trained (D1-3px lower by more than 2 SE, neither EPE nor
depth error higher by more than 2): D1-3px -0.12 +- 0.06 points, EPE +0.003 +- 0.009 px, depth
error +0.016 +- 0.015 m. Trained with the window, the network no longer pays for it in depth error,
but at 1.8 SE the D1-3px gain did not pass the rule on its own. Stage 19
(configs/backbone_synthetic_mode_window_2.py) continues it and is shipped.
"""

import backbone_synthetic_whole_images


def get_config():
    config = backbone_synthetic_whole_images.get_config()
    config.seed = 21  # another shuffle of the same pairs
    config.model.mode_window = 3
    config.model.mode_threshold = 0.0
    config.train.steps = 1200
    return config
