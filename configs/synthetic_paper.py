"""configs/synthetic.py without the extensions: the paper's network (inputs Z_a, I_l, I_r^l; no
clamp, no gate), for ablations against the synthetic default."""

import synthetic


def get_config():
    config = synthetic.get_config()
    config.model.extra_inputs = ()
    config.model.max_input_depth = None
    config.model.gate_residual = False
    return config
