"""Fine-tuning on KITTI 2015 from the refiner drjax ships (the paper's Table 2 protocol runs it
per fold: `drjax kfold`; docs/YOUR_BACKBONE.md has the whole sequence).

The model section is the shipped refiner's (drjax/models/weights/manifest.json: the paper's
network, U-Net features (16, 32, 64, 128), multiplicative residual, no extra inputs), so
`init_from = "shipped"` loads it. From a pretraining of your own instead (configs/sceneflow.py):
`--config.train.init_from=runs/sceneflow`.

How long (estimated from the step count, not measured): 5000 steps of batch 8 at 256x512 crops
are about 220 GFLOP a step. On 2 idle CPU cores (about 2.4 s a step, four times the 0.6 s
`drjax demo` measured at 128x256 crops): about 3.3 hours; with --config.train.steps=1000 (a
k-fold fold) about 40 minutes; on busy shared cores up to four times that (2.3 s a step at
128x256 measured there, docs/YOUR_BACKBONE.md). On one accelerator (an H100-class GPU at 5-10
TFLOP/s effective in f32, about 0.03-0.05 s a step): about 3-4 minutes.
"""

import default


def get_config():
    config = default.get_config()
    config.data.dir = "data/kitti2015"
    config.data.crop_size = (256, 512)
    config.model.features = (16, 32, 64, 128)  # the shipped refiner's
    config.train.init_from = "shipped"  # or a workdir trained with configs/sceneflow.py
    config.train.steps = 5000
    config.train.learning_rate = 2e-5
    config.train.warmup_steps = 100
    config.train.checkpoint_every = 500
    config.train.max_depth = 100.0
    return config
