"""The embedded default (used by `drjax demo`): synthetic world + SGBM, ~6 minutes of CPU training.

Beyond the paper (see MEASURED.md's accuracy probe and drjax/models/refiner.py): the network is
told where SGBM matched ("backbone_valid") and the backbone depth is clamped at 150 m. For the
paper-faithful network use configs/default.py or override
`--config.model.extra_inputs='()' --config.model.max_input_depth=None`.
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
    config.model.max_input_depth = 150.0
    config.train.steps = 400
    config.train.batch_size = 8
    config.train.learning_rate = 1e-3
    config.train.warmup_steps = 20
    config.train.log_every = 10
    config.train.checkpoint_every = 100
    config.eval.max_examples = 40
    return config
