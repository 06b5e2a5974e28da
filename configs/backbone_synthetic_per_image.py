"""A stage-11 candidate of the DrStereo weights, not shipped: stage 10 on 8000 new scenes with a
loss that averages per image, as the evaluation does.

The evaluation protocol scores the mean over images of each image's mean error, and after
stage 10 the worst tenth of the seed-3 validation images carry a third of that mean; most of
them have few scored pixels (sky and a background beyond 100 m), so a near object cut by the
left border dominates them. The training loss so far averaged every scored pixel of the batch,
which gives such crops the least weight. Here each crop's mean counts the same
(`config.train.loss_reduction = "image"`); everything else is the out-of-view candidate's run
(configs/backbone_synthetic_out_of_view.py): the same 8000 seed-10 pairs, 4500 steps at peak
1.5e-4 from stage 10, but every pixel weighted alike:
    drjax train --config configs/backbone_synthetic_per_image.py --workdir STAGE11 \\
        --config.train.init_from=STAGE10 --config.data.dir=DATA10

Measured (2026-12-17, 2444 s on 2 cores, briefly shared with short test runs; the validation
worlds against stage 10, the same rule): EPE 1.266 -> 1.292 px and D1-3px 6.42 -> 6.49 % on
seed 3, 1.229 -> 1.212 px and 6.24 -> 6.13 % on seed 4, depth error -1 % and -2 %. It fails the
rule on seed 3, as the out-of-view candidate did, on the same batches; so did the average of the
two candidates' weights (seed 3: 1.282 px, 6.57 %). On 600 fresh pairs (seeds 21 and 22,
`drjax backbone compare`, paired per image) it is within noise of stage 10 (D1-3px -0.05 +- 0.06
points, EPE -0.010 +- 0.012 px), while the out-of-view candidate is lower and became stage 11.
docs/BACKBONE.md, section "Stage 11".
"""

import backbone_synthetic_out_of_view


def get_config():
    config = backbone_synthetic_out_of_view.get_config()
    config.train.out_of_view_weight = 1.0
    config.train.loss_reduction = "image"
    return config
