"""Fine-tuning on Middlebury from a SceneFlow checkpoint; small scenes, so small crops."""

import default


def get_config():
    config = default.get_config()
    config.data.dir = "data/middlebury"
    config.data.crop_size = (256, 256)
    config.train.init_from = "runs/sceneflow"
    config.train.steps = 2000
    config.train.batch_size = 4
    config.train.learning_rate = 2e-5
    config.train.warmup_steps = 100
    config.train.checkpoint_every = 500
    return config
