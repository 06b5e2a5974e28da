"""The demo's refiner on the learned backbone (`drjax demo`): the paper's network
(configs/synthetic_paper.py) fine-tuned at a low rate from the pretrained refiner drjax ships,
because a few hundred CPU steps from random weights gain little (docs/HISTORY.md, "The demo's
fine-tuning"); `drjax demo --from-scratch` trains configs/synthetic_paper.py instead."""

import synthetic_paper


def get_config():
    config = synthetic_paper.get_config()
    config.train.init_from = "shipped"
    config.train.learning_rate = 3e-5
    return config
