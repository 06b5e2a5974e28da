"""Fine-tuning on Middlebury (2014, or 2001/2003 with `--source middlebury-v2`) from the refiner
drjax ships; small scenes, so small crops. docs/YOUR_BACKBONE.md has the whole sequence.

The model section is the shipped refiner's (drjax/models/weights/manifest.json: U-Net features
(16, 32, 64, 128), the paper's network), so `init_from = "shipped"` loads it. From a pretraining
of your own instead (configs/sceneflow.py): `--config.train.init_from=runs/sceneflow`.

How long (estimated from the step count, not measured): 2000 steps of batch 4 at 256x256 crops,
about a quarter of a KITTI step's work (configs/kitti2015.py). On 2 CPU cores about 0.6 s a step,
20 minutes; on one accelerator (H100-class GPU) about 1 minute.
"""

import default


def get_config():
    config = default.get_config()
    config.data.dir = "data/middlebury"
    config.data.crop_size = (256, 256)
    config.model.features = (16, 32, 64, 128)  # the shipped refiner's
    config.train.init_from = "shipped"  # or a workdir trained with configs/sceneflow.py
    config.train.steps = 2000
    config.train.batch_size = 4
    config.train.learning_rate = 2e-5
    config.train.warmup_steps = 100
    config.train.checkpoint_every = 500
    return config
