"""DrStereo, drjax's learned stereo backbone, on the synthetic world: the stages that made the
weights drjax ships, as one table.

    drjax train --config configs/backbone_synthetic.py:stage=20 --workdir DIR \\
        --config.train.init_from=STAGE19_DIR --config.data.dir=DATA

`get_config()` is the shipped stage (SHIPPED_STAGE); `get_config("stage=N")` any row of STAGES,
the rejected candidates included (`stage=per_image`, `stage=occluded`). Each row changes a few
keys of the row it starts from; `bash launch/train_backbone.sh DIR` runs the shipped rows in
order, each from the weights of the one before, and packages the last (a soup of it with its
SOUPS partner where the table says so). Why each stage was run and what it measured:
docs/HISTORY.md.
"""

import default

SHIPPED_STAGE = 21


def _stage_one():
    """DrStereo from random weights on 1000 auto-prepared pairs of seed 1 (never the demo's 0)."""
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
    # A key this config leaves out means the value it had before the key existed (the stage-1
    # network: no in-view channels, context, stacked hourglass or edge refinement, plain
    # soft-argmin), whatever DrStereo's own defaults say: drjax.tasks.backbone.build_model.
    config.model.in_view_channels = False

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


# name: (the row whose config it changes, shipped, training scenes, changes, why). A shipped
# stage trains from the weights of the shipped stage before it, a candidate from those its
# stage's shipped row trains from. Training scenes: "auto" (rendered into the workdir from
# config.data.auto_prepare), ("new", seed, pairs[, world]) (rendered once by the launch script,
# 2 % held out; the world of `drjax prepare --world`, classic when absent) or ("stage", N)
# (stage N's scenes again).
_NEW = "new"
STAGES = {
    "1": (None, True, "auto", {}, "a network and a loss that learn from random weights"),
    "2": ("1", True, "auto", {
        "data.auto_prepare.num_examples": 2000, "train.init_from": "shipped",
        "train.steps": 6000, "train.learning_rate": 5e-4, "train.warmup_steps": 100},
        "stage 1 was still improving: a second cosine cycle on twice the scenes"),
    "3": ("2", True, "auto", {
        "data.auto_prepare.num_examples": 4000, "train.steps": 2000,
        "train.learning_rate": 2.5e-4, "train.warmup_steps": 50},
        "twice the scenes again, before the in-view channels are grown on"),
    "4": ("3", True, ("stage", 3), {"model.in_view_channels": True, "train.steps": 1500},
          "tell the network which disparity bins have their match inside the right image"),
    "5": ("4", True, ("stage", 3), {
        "train.steps": 6000, "train.learning_rate": 5e-4, "train.warmup_steps": 100},
        "train the grown in-view network properly"),
    "6": ("5", True, (_NEW, 5, 8000), {
        "seed": 5, "data.auto_prepare.num_examples": 8000, "train.steps": 7000,
        "train.learning_rate": 3e-4}, "new scenes, not more passes over the old ones"),
    "7": ("6", True, (_NEW, 6, 8000), {"seed": 6, "train.learning_rate": 2e-4},
          "stage 6's recipe on other new scenes"),
    "8": ("7", True, (_NEW, 7, 8000), {
        "seed": 7, "train.steps": 4000, "train.learning_rate": 1.5e-4},
        "a shorter third fresh-scene cycle"),
    "9": ("8", True, (_NEW, 8, 8000), {
        "seed": 8, "model.context_refine": True, "model.context_widths": (16, 24, 32, 48),
        "train.steps": 6000, "train.learning_rate": 2.5e-4},
        "grow a context U-Net that guesses pixels whose match the right image does not show"),
    "10": ("9", True, ("stage", 9), {
        "seed": 9, "train.steps": 3000, "train.learning_rate": 1e-4, "train.warmup_steps": 50},
        "a gentler second cycle of the context network on stage 9's scenes, reshuffled"),
    "11": ("10", True, (_NEW, 10, 8000), {
        "seed": 10, "train.steps": 4500, "train.learning_rate": 1.5e-4,
        "train.out_of_view_weight": 3.0},
        "weigh the out-of-view pixels, 42 % of the bad ones, 3x"),
    "per_image": ("11", False, ("stage", 11), {
        "train.out_of_view_weight": 1.0, "train.loss_reduction": "image"},
        "stage-11 candidate: a loss averaged per image, as the evaluation is (not shipped)"),
    "12": ("11", True, (_NEW, 12, 8000), {
        "seed": 12, "model.stacked_aggregation": True, "train.steps": 6000,
        "train.learning_rate": 2.5e-4, "train.warmup_steps": 100},
        "the network underfits: grow a second, stacked hourglass"),
    "13": ("12", True, (_NEW, 14, 8000), {
        "seed": 14, "train.steps": 4500, "train.learning_rate": 2e-4},
        "train the stacked network longer on new scenes"),
    "14": ("13", True, ("stage", 13), {
        "model.edge_refine": True, "model.edge_refine_width": 16, "train.steps": 3000},
        "grow a full-resolution edge refinement: a quarter of the bad pixels sit at edges"),
    "15": ("14", True, (_NEW, 17, 8000), {
        "seed": 17, "train.learning_rate": 1.5e-4},
        "train the edge-refined network on new scenes"),
    "16": ("15", True, ("stage", 15), {
        "data.crop_size": (192, 384), "train.batch_size": 2, "train.steps": 2000,
        "train.learning_rate": 1e-4, "train.warmup_steps": 50},
        "whole 192x384 images instead of 128x256 crops, as every score is taken"),
    "17": ("16", True, (_NEW, 20, 8000), {},
           "stage 16's recipe on whole images of new scenes"),
    "18": ("17", True, ("stage", 17), {
        "seed": 21, "model.mode_window": 3, "model.mode_threshold": 0.0, "train.steps": 1200},
        "train with the windowed soft-argmin, which does not land between two modes"),
    "19": ("18", True, (_NEW, 47, 3000), {"seed": 47},
           "1200 more windowed steps on new scenes"),
    "20": ("19", True, (_NEW, 53, 4800), {"seed": 53, "train.steps": 2400},
           "2400 more windowed steps on new scenes, each seen once"),
    "occluded": ("20", False, ("stage", 20), {"train.occluded_weight": 3.0},
        "stage-20 candidate: stage 20 with the occluded pixels weighed 3x (not shipped)"),
    "rich_world": ("20", False, (_NEW, 70, 4800, "mixed"), {
        "seed": 70, "train.init_from": "shipped", "train.checkpoint_every": 200,
        "train.keep_checkpoints": 12},
        "candidate for real scenes: the shipped weights on scenes of `--world mixed`, half "
        "classic, half floors, walls, tables and steps with photographed textures (not shipped)"),
    "rich_long": ("20", False, (_NEW, 71, 8000, "mixed"), {
        "seed": 71, "train.init_from": "shipped", "train.steps": 4000,
        "train.checkpoint_every": 400, "train.keep_checkpoints": 12},
        "candidate for real scenes: rich_world's recipe for 4000 steps on 8000 fresh mixed "
        "pairs, each seen once (chosen on validation by the rule in docs/BACKBONE.md)"),
    "rich_refresh": ("rich_long", False, (_NEW, 73, 2400, "mixed", 0.3), {
        "seed": 73, "train.init_from": "", "train.steps": 1200, "train.learning_rate": 3e-5,
        "train.warmup_steps": 50, "train.checkpoint_every": 400},
        "candidate for real scenes: rich_long's step 4000 (--config.train.init_from=ITS "
        "WEIGHTS) for 1200 steps at 0.3x its learning rate on 2400 fresh pairs, 70 % of them "
        "classic (--mix-fraction 0.3), each seen once"),
    "rich_even": ("20", False, (_NEW, 74, 8000, "mixed", 0.5, 0.5), {
        "seed": 74, "train.init_from": "shipped", "train.steps": 4000,
        "train.checkpoint_every": 400, "train.keep_checkpoints": 12},
        "candidate for real scenes: rich_long's recipe on 8000 fresh mixed pairs whose rich "
        "scenes have cameras half as unequal (--camera-mismatch 0.5)"),
    "21": ("20", True, (_NEW, 74, 8000, "mixed", 0.5, 0.5), {
        "seed": 74, "train.steps": 4000, "train.checkpoint_every": 400,
        "train.keep_checkpoints": 12},
        "rich_even's recipe, shipped as a soup: 0.5 x its step 4000 + 0.5 x rich_long's step "
        "4000 (`drjax backbone interpolate`; two fine-tunings of stage 20 on scenes with floors, "
        "walls, tables and steps), chosen on validation by the rule in docs/BACKBONE.md"),
}


# A shipped row whose weights are a soup: (1 - ALPHA) x PARTNER's last step + ALPHA x its own,
# PARTNER a row trained from the same weights as it (`drjax backbone interpolate`).
SOUPS = {"21": ("rich_long", 0.5)}


def shipped_stages() -> list[str]:
    """The names of the shipped rows, in training order (stage 1 to SHIPPED_STAGE)."""
    return [name for name, row in STAGES.items() if row[1]]


def get_config(arg=None):
    """The row `arg` names ("stage=N"; None or "" the shipped stage)."""
    return default.stage_from_table(STAGES, _stage_one, SHIPPED_STAGE, arg)


def _scenes(name: str) -> tuple:
    scenes = STAGES[name][2]
    return (scenes,) if isinstance(scenes, str) else scenes


if __name__ == "__main__":  # for launch/train_backbone.sh
    import sys

    if sys.argv[1:2] == ["soup"]:  # "PARTNER ALPHA SCENES..." of the stage named, if a soup
        if sys.argv[2] in SOUPS:
            _partner, _alpha = SOUPS[sys.argv[2]]
            print(_partner, _alpha, *_scenes(_partner))
    else:  # one line per shipped stage
        for _name in shipped_stages():
            print(_name, *_scenes(_name))
