"""A candidate after stage 20: the shipped weights fine-tuned on a mix of the rich synthetic
world (floors, roads, walls, tables, stairs, photographed and weak textures, unequal cameras;
drjax.data.world_surfaces) and the classic one, for issue 34 (weak texture on near slanted
surfaces and large disparities on real scenes).

Why a mix and not the rich world alone: the classic scenes keep what the test split measures
(stage 20: EPE 1.095 px, D1-3px 5.75 %; the target allows 10 % more) while half of the scenes
teach what real scenes are made of. One data set of `--world mixed` (each scene classic or rich
by a draw on its seed, half and half) rather than two: training reads one folder, and the
shuffle then mixes the two worlds in every stretch of steps. Seed 70 (seeds 0-62 are used;
80 and 81 hold the held-out scenes this candidate is scored on; 1000+ are reserved):
    drjax prepare --source synthetic --world mixed --backbone sgbm --data-dir DATA70 \\
        --num-examples 4800 --height 192 --width 384 --seed 70 --test-fraction 0.02
    drjax train --config configs/backbone_rich_world.py --workdir RICH \\
        --config.data.dir=DATA70
Stage 20's recipe otherwise (whole 192x384 images, two per batch, peak 1e-4, 50 warm-up
steps, 2400 steps: each pair seen once), checkpointed every 200 steps so a stopped run resumes
from at most 200 steps back when started again with the same command.
"""

import backbone_synthetic_mode_window_3


def get_config():
    config = backbone_synthetic_mode_window_3.get_config()
    config.seed = 70
    config.train.init_from = "shipped"
    config.train.steps = 2400
    config.train.checkpoint_every = 200
    config.train.keep_checkpoints = 12  # every stage of the run stays scorable
    return config
