"""The embedded default (used by `drjax demo`): synthetic world + SGBM, ~6 minutes of CPU training.

Beyond the paper (see MEASURED.md's accuracy probe and drjax/models/refiner.py): the network is
told where SGBM matched ("backbone_valid") and the backbone depth is clamped at 100 m (the
evaluation range). For the paper's network use configs/synthetic_paper.py.

Measured (held-out 40 pairs 192x384 of a 200-pair synthetic set, per-image means over pixels
<= 100 m; 400 steps, batch 8, crops 128x256, U-Net 16-128; 2 busy CPU cores, 2026-12-13):
  SGBM alone                                   depth 7.659 m  EPE 4.619 px  rel. loss 0.4077
  clamp 150 m, no network                      6.838 (-10.7 %)
  clamp 100 m, no network                      6.235 (-18.6 %)
  valid + clamp 150                            6.827 (-10.9 %)  EPE 4.616  loss 0.4077
  valid + clamp 150 + loss_weighting=depth     6.289 (-17.9 %)  EPE 4.997 (worse)
  ... + gate_residual                          6.386 (-16.6 %)  EPE 4.899 (worse)
  valid + clamp 100 (this file)                6.276 (-18.1 %)  EPE 4.598  loss 0.4066
  valid + clamp 100 + loss_weighting=balanced  6.122 (-20.1 %)  EPE 36.7 (a few near-0 depths)
In 400 steps the network adds little over the clamp, and longer runs, full-image crops, 5x the
data and residual_activation="expm1" do not change that (docs/RELATIVE_LOSS.md: the relative loss
here is 80 % gross SGBM outliers that the inputs do not single out).
`drjax demo` with this file on 2 idle cores (744 steps, 7.5 min, 17:26 UTC): depth 7.659 -> 6.253 m
(-18.4 %), EPE 4.619 -> 4.596 px; clamp alone 6.235 m (-18.6 %).
"""

import default


def get_config():
    config = default.get_config()
    config.data.crop_size = (128, 256)
    config.data.auto_prepare.num_examples = 200
    config.data.auto_prepare.height = 192
    config.data.auto_prepare.width = 384
    config.model.features = (16, 32, 64, 128)
    config.model.extra_inputs = ("backbone_valid",)
    config.model.max_input_depth = 100.0
    config.train.steps = 400
    config.train.batch_size = 8
    config.train.learning_rate = 1e-3
    config.train.warmup_steps = 20
    config.train.log_every = 10
    config.train.checkpoint_every = 100
    config.eval.max_examples = 40
    return config
