"""The pretrained refiner drjax ships (drjax/models/weights/, what `drjax demo` fine-tunes): the
paper's network (configs/synthetic_paper.py) trained in stages on the learned backbone's
disparities over synthetic scenes the demo and the backbone never saw, as one table.

`get_config()` is the last stage (SHIPPED_STAGE); `get_config("stage=N")` any row of STAGES.
`bash launch/pretrain_refiner.sh DIR` prepares each stage's scenes through the installed
backbone and runs the rows in order, each from the weights of the one before. It reproduces the
recipe, not the shipped weights: those stages saw fifteen backbones in turn. How each stage ran
and what it measured: docs/HISTORY.md.
"""

import default
import synthetic_paper

SHIPPED_STAGE = 17


def _stage_one():
    """The paper's refiner from random weights."""
    config = synthetic_paper.get_config()
    config.train.steps = 5000
    config.train.warmup_steps = 100
    config.train.log_every = 50
    config.train.checkpoint_every = 250
    config.eval.max_examples = 40
    return config


# name: (the row whose config it changes, scene seed, pairs, changes, why). Pairs of 192x384 of
# that seed go through the learned backbone (`drjax prepare --backbone learned`); "stage 2" for
# the scenes reuses stage 2's data set.
_FINE_TUNE = {"train.steps": 1200, "train.learning_rate": 2.5e-4}
STAGES = {
    "1": (None, 2, 1200, {}, "the paper's refiner on the learned backbone, from random weights"),
    "2": ("1", 2, 2400, {
        "train.init_from": "shipped", "train.steps": 4000, "train.learning_rate": 5e-4,
        "train.warmup_steps": 100}, "a second cosine cycle on twice the scenes"),
    "3": ("2", "stage 2", None, {"train.steps": 3000, "train.learning_rate": 2.5e-4},
          "follow a new backbone (stage 5 then)"),
    "4": ("3", "stage 2", None, _FINE_TUNE, "follow a new backbone (stage 6 then)"),
    "5": ("4", "stage 2", None, {}, "follow a new backbone (stage 7 then)"),
    "6": ("5", "stage 2", None, {}, "follow a new backbone (stage 8 then)"),
    "7": ("6", "stage 2", None, {}, "follow a new backbone (stage 10 then)"),
    "8": ("7", 11, 2400, {}, "new scenes through a new backbone (stage 11 then)"),
    "9": ("8", 13, 2400, {}, "new scenes through a new backbone (stage 12 then)"),
    "10": ("9", 15, 800, {"train.steps": 400}, "new scenes through a new backbone (stage 13)"),
    "11": ("10", 16, 800, {}, "new scenes through a new backbone (stage 14 then)"),
    "12": ("11", 18, 800, {}, "new scenes through a new backbone (stage 15 then)"),
    "13": ("12", 19, 800, {}, "new scenes through a new backbone (stage 16 then)"),
    "14": ("13", 42, 800, {}, "new scenes through a new backbone (stage 17 then)"),
    "15": ("14", 48, 800, {}, "new scenes through a new backbone (stage 19 then)"),
    "16": ("15", 60, 800, {}, "new scenes through a new backbone (stage 20 then)"),
    "17": ("16", 72, 800, {}, "new scenes through the shipped backbone (stage 21)"),
}


def get_config(arg=None):
    """The row `arg` names ("stage=N"; None or "" the shipped stage)."""
    return default.stage_from_table(STAGES, _stage_one, SHIPPED_STAGE, arg)


if __name__ == "__main__":  # for launch/pretrain_refiner.sh: stage, scene seed, pairs
    for _name, (_, _seed, _pairs, _, _) in STAGES.items():
        print(_name, "reuse 2" if _seed == "stage 2" else f"new {_seed} {_pairs}")
