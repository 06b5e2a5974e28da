"""The paper's ablation: an additive residual (metres) trained with an L1 depth loss."""

import default


def get_config():
    config = default.get_config()
    config.model.mode = "additive"
    return config
