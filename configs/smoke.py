"""Seconds on a laptop CPU, for tests: a tiny U-Net on a tiny synthetic data set it makes itself."""

import default


def get_config():
    config = default.get_config()
    config.data.crop_size = (32, 64)
    config.data.auto_prepare.num_examples = 8
    config.data.auto_prepare.height = 48
    config.data.auto_prepare.width = 96
    config.model.features = (8, 16)
    config.train.steps = 6
    config.train.batch_size = 4
    config.train.learning_rate = 1e-3
    config.train.warmup_steps = 2
    config.train.log_every = 2
    config.train.checkpoint_every = 2
    config.train.keep_checkpoints = 2
    config.eval.max_examples = 2
    return config
