"""The default configuration: every key drjax training knows, with paper-faithful values.

Variants import this file (`import default`) and override a few fields. From the command line:
`drjax train --config configs/default.py --workdir DIR --config.train.steps=100`.
"""

import ml_collections
from ml_collections import config_dict


def get_config() -> ml_collections.ConfigDict:
    config = ml_collections.ConfigDict()
    config.seed = 0
    config.task = "refiner"  # what is trained: "refiner" (the DR network) or "backbone"

    config.data = ml_collections.ConfigDict()
    config.data.dir = ""  # a prepared data set (`drjax prepare`); "" = prepare one (see auto_prepare)
    config.data.crop_size = (256, 512)  # (H, W) random training crops, pixels
    config.data.train_split = "train"
    config.data.folds = ()  # fold indices to train on; () = all
    # Used only when data.dir is "": drjax prepares this synthetic data set inside the workdir.
    config.data.auto_prepare = ml_collections.ConfigDict()
    config.data.auto_prepare.source = "synthetic"
    config.data.auto_prepare.num_examples = 64
    config.data.auto_prepare.height = 256
    config.data.auto_prepare.width = 512
    config.data.auto_prepare.backbone = "sgbm"

    config.model = ml_collections.ConfigDict()
    config.model.features = (32, 64, 128, 256)
    config.model.mode = "multiplicative"  # the paper; "additive" is the ablation
    config.model.extra_inputs = ()  # beyond the paper: "backbone_valid", "disparity", ...
    config.model.disparity_scale = 64.0
    config.model.normalization = "none"
    config.model.max_input_depth = config_dict.placeholder(float)  # metres; None = no clamp
    config.model.gate_residual = False
    config.model.residual_activation = "linear"  # the paper; "expm1": U-Net outputs log(Z / Z_a)

    config.train = ml_collections.ConfigDict()
    config.train.steps = 20000
    config.train.batch_size = 8  # global, over all devices and processes
    config.train.learning_rate = 1e-4
    config.train.warmup_steps = 500
    config.train.end_learning_rate_factor = 0.01  # cosine decays to lr * this
    config.train.weight_decay = 1e-4
    config.train.grad_clip_norm = 1.0
    config.train.loss_weighting = "none"  # the paper; "depth" weighs pixels by Z_a (beyond it)
    config.train.max_depth = 100.0  # metres; pixels beyond are not trained on (the paper)
    config.train.log_every = 50
    config.train.checkpoint_every = 1000
    config.train.keep_checkpoints = 3
    # A workdir to fine-tune from (its parameters only); task "backbone" also takes a weights
    # folder (manifest.json + params.msgpack) or "shipped" (the weights drjax ships).
    config.train.init_from = ""

    config.eval = ml_collections.ConfigDict()
    config.eval.split = "test"
    config.eval.max_examples = 64  # held-out examples scored at the end; 0 = none
    return config


def stage_from_table(stages, first, shipped, arg=None):
    """The config of one row of a stage table (configs/backbone_synthetic.py and
    configs/refiner_pretrain.py): `arg` is "stage=NAME" (None or "": `shipped`).

    `stages` maps a name to (the row it starts from or None, ..., changes, why), with the
    dotted-key `changes` at index 3; `first()` builds the row that starts from nothing.
    """
    options = dict(part.split("=", 1) for part in (arg or "").split(",") if part)
    unknown = set(options) - {"stage"}
    if unknown:
        raise ValueError(f"unknown argument {sorted(unknown)}; this config takes stage=NAME")
    name = str(options.get("stage", shipped))
    if name not in stages:
        raise ValueError(f"no stage {name!r}; the stages are {', '.join(stages)}")

    def build(row):
        start, changes = stages[row][0], stages[row][3]
        config = first() if start is None else build(start)
        for key, value in changes.items():
            *sections, leaf = key.split(".")
            node = config
            for section in sections:
                node = node[section]
            node[leaf] = value
        return config

    return build(name)
