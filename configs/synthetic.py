"""The embedded default on SGBM (`drjax demo --backbone sgbm`): told where SGBM matched and with
the backbone depth clamped at 100 m, the extensions that measured best on SGBM's gross outliers
(docs/HISTORY.md, "The refiner on SGBM"; configs/synthetic_paper.py is the paper's network)."""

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
