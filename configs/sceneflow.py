"""Pre-training on SceneFlow (paper Sec. 4): a prepared SceneFlow data set is required."""

import default


def get_config():
    config = default.get_config()
    config.data.dir = "data/sceneflow"  # `drjax prepare sceneflow ...` writes it
    config.data.crop_size = (256, 512)
    config.train.steps = 100000
    config.train.batch_size = 8
    config.train.learning_rate = 1e-4
    config.train.checkpoint_every = 2000
    return config
