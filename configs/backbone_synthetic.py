"""The learned stereo backbone (DrStereo) on the synthetic world: the weights drjax ships.

`drjax train --config configs/backbone_synthetic.py --workdir DIR` renders its own training set
(seed 1, so none of its scenes is in the demo's seed-0 data set), trains with smooth L1 on
disparity plus the cross-entropy term and photometric augmentation, checkpoints every 250 steps
and resumes from the latest checkpoint when started again. `drjax backbone package --workdir DIR
--out drjax/backbones/weights` turns the finished run into the shipped weights;
`bash launch/train_backbone.sh DIR` does all of it (train, evaluate beside SGBM, package).

Stage 1 of the shipped weights (stage 2: configs/backbone_synthetic_finetune.py): 9000 steps,
4400 s on 2 shared CPU cores (docs/BACKBONE.md): on the demo's held-out split EPE 2.160 px (SGBM
4.619), D1-3px 12.7 % (SGBM 12.0 %), depth error 5.067 m (SGBM 7.659); after stage 2, 1.809 px,
10.3 %, 4.014 m.
"""

import default


def get_config():
    config = default.get_config()
    config.task = "backbone"
    config.seed = 1
    config.data.crop_size = (128, 256)
    config.data.auto_prepare.num_examples = 1000
    config.data.auto_prepare.height = 192
    config.data.auto_prepare.width = 384
    config.data.auto_prepare.backbone = "sgbm"  # scored beside the network, not trained on

    config.model = default.ml_collections.ConfigDict()
    config.model.max_disparity = 192  # pixels, a multiple of 4
    config.model.feature_widths = (24, 48)
    config.model.hourglass_widths = (48, 64, 96, 128)
    config.model.refine = True
    config.model.refine_width = 16
    config.model.in_view_channels = False  # one channel per disparity bin: its match in view

    config.train.steps = 9000
    config.train.batch_size = 4
    config.train.learning_rate = 1e-3
    config.train.warmup_steps = 200
    config.train.end_learning_rate_factor = 0.02
    config.train.weight_decay = 1e-5
    config.train.grad_clip_norm = 5.0
    config.train.log_every = 25
    config.train.checkpoint_every = 250
    config.train.keep_checkpoints = 2
    config.train.backbone_loss = "disparity"  # "depth": smooth L1 on Z = f b / d (one-step)
    config.train.cross_entropy_weight = 1.0
    config.train.augment_strength = 1.0
    config.train.out_of_view_weight = 1.0  # main-loss weight where the match is out of view
    config.train.occluded_weight = 1.0  # the same where the match is hidden in the right view
    config.train.loss_reduction = "pixel"  # "image": each crop's mean weighs the same
    config.eval.max_examples = 40
    return config
