"""First stage of the pretrained refiner drjax ships (drjax/models/weights/):
configs/synthetic_paper.py (the paper's network) trained from random weights for 5000 steps on
the learned backbone's disparities over 1200 synthetic 192x384 scenes of seed 2 (960 train, 240
held out), which neither the demo (seed 0) nor the backbone's training (seed 1) sees. The second
stage (configs/refiner_pretrain_finetune.py) continues it on 2400 scenes of the same seed.
`bash launch/pretrain_refiner.sh` prepares both data sets and runs both stages; `drjax demo`
fine-tunes the result (configs/synthetic_paper_finetune.py).
"""

import synthetic_paper


def get_config():
    config = synthetic_paper.get_config()
    config.train.steps = 5000
    config.train.warmup_steps = 100
    config.train.log_every = 50
    config.train.checkpoint_every = 250
    config.eval.max_examples = 40
    return config
