"""Pre-training on SceneFlow (paper Sec. 4): a prepared SceneFlow data set is required
(`drjax prepare --source sceneflow --root SCENEFLOW ...`, docs/YOUR_BACKBONE.md).

The model section is the shipped refiner's (drjax/models/weights/manifest.json: U-Net features
(16, 32, 64, 128), the paper's network), and training starts from it (`init_from = "shipped"`),
so the result fine-tunes into configs/kitti2015.py and configs/middlebury.py
(`--config.train.init_from=runs/sceneflow`). From random weights, as the paper:
`--config.train.init_from=`.

How long (estimated from the step count, not measured): 100000 steps of batch 8 at 256x512
crops, about 220 GFLOP a step. On 2 CPU cores (about 2.4 s a step) close to 3 days: not a CPU
job. On one accelerator (an H100-class GPU, about 0.03-0.05 s a step) about 1-1.5 hours.
"""

import default


def get_config():
    config = default.get_config()
    config.data.dir = "data/sceneflow"  # `drjax prepare --source sceneflow ...` writes it
    config.data.crop_size = (256, 512)
    config.model.features = (16, 32, 64, 128)  # the shipped refiner's
    config.train.init_from = "shipped"  # "" = from random weights, as the paper
    config.train.steps = 100000
    config.train.batch_size = 8
    config.train.learning_rate = 1e-4
    config.train.checkpoint_every = 2000
    return config
