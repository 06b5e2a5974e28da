"""Fine-tuning on KITTI 2015 from a SceneFlow checkpoint (paper: k-fold over the 200 pairs)."""

import default


def get_config():
    config = default.get_config()
    config.data.dir = "data/kitti2015"
    config.data.crop_size = (256, 512)
    config.train.init_from = "runs/sceneflow"  # a workdir trained with configs/sceneflow.py
    config.train.steps = 5000
    config.train.learning_rate = 2e-5
    config.train.warmup_steps = 100
    config.train.checkpoint_every = 500
    config.train.max_depth = 100.0
    return config
