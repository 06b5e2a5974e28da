"""configs/synthetic.py without the extensions: the paper's network (inputs Z_a, I_l, I_r^l; no
clamp, no gate). The demo's refiner on the learned backbone (`drjax demo`), and the ablation
partner of configs/synthetic.py on SGBM."""

import synthetic


def get_config():
    config = synthetic.get_config()
    config.model.extra_inputs = ()
    config.model.max_input_depth = None
    config.model.gate_residual = False
    return config
