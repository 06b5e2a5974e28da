"""Which synthetic scene seeds are for what: the one place they are written down.

A synthetic scene is rendered from (seed, index) (drjax.data.readers: example i of a data set of
seed S is scene (S, i)), so a seed names an endless, deterministic stream of scenes and a data set
of N pairs of seed S holds its first N. A seed's scenes are used for one role only:

- SEALED_TEST_SEEDS: the final tables of `drjax experiment paper` and nothing else. No config,
  launch script, shipped manifest, demo or comparison trains or chooses on them
  (tests/test_sealed_seeds.py checks the configs, launch scripts and manifests). The whole
  SEALED_RANGE is reserved, so that more sealed pairs come from new seeds of it, never from
  scenes that were looked at. SEALED_MORE_SEEDS are such: more sealed pairs for the
  comparisons whose per-image differences spread too widely for 600 pairs
  (drjax.experiments.paper_more), SEALED_MORE_SEED the first of them.
- VALIDATION_SEEDS: every choice the paper experiment makes on the way (its step budget, the
  one-step arm's learning rate).
- PAPER_TRAINING_SEEDS: the scenes every arm of the paper experiment trains on.
- USED: the seeds spent before the sealed set existed, by role (none may become sealed).
"""

from __future__ import annotations

SEALED_RANGE = range(1000, 1100)
SEALED_TEST_SEEDS = (1000,)
SEALED_PAIRS = 600  # pairs of 192x384 px, all of seed 1000's first 600 scenes
SEALED_MORE_SEED = 1001
SEALED_MORE_PAIRS = 3400  # seed 1001's first 3400 scenes: 4000 pairs with seed 1000's
# Each seed of more sealed pairs and how many of its first scenes: seed 1002 came when 4000
# pairs projected M vs O at +-2.1 % (docs/PAPER_RUNS.md, "M seed 3"); 6000 pairs in all.
SEALED_MORE_SETS = ((SEALED_MORE_SEED, SEALED_MORE_PAIRS), (1002, 2000))
SEALED_MORE_SEEDS = tuple(seed for seed, _ in SEALED_MORE_SETS)

VALIDATION_SEEDS = tuple(range(100, 110))
BUDGET_VALIDATION_SEED = 100  # the step budget's validation curve
LEARNING_RATE_VALIDATION_SEED = 101  # the one-step arm's learning rate
PAPER_TRAINING_SEEDS = (110,)  # the scenes of every arm's training set
CROSS_CALIBRATION_SEED = 1000  # the sealed scenes, seen by a camera with another f*b

USED = {
    "demo": (0,),
    "validation (backbone stages)": (3, 4),
    "backbone training data": (1, 5, 6, 7, 8, 10, 12, 14, 17, 20, 47, 53),
    "refiner training data": (2, 11, 13, 15, 16, 18, 19, 42, 48, 60, 72),
    "backbone and refiner comparisons": (*range(21, 47), 49, 50, 51, 52, 55, 58, 59, 61, 62),
    "backbone training data, rich world (configs/backbone_synthetic.py:stage=rich_world)": (70,),
    "backbone training data, rich world (configs/backbone_synthetic.py:stage=rich_long; half of "
    "the shipped stage 21)": (71,),
    "backbone training data, 70 % classic "
    "(configs/backbone_synthetic.py:stage=rich_refresh)": (73,),
    "backbone training data, rich world (configs/backbone_synthetic.py:stage=rich_even; the "
    "other half of stage 21)": (74,),
    "validation of rich-world backbones (80: rich world, 81-83: classic world)": (80, 81, 82, 83),
    "transfer to foreign backbones (drjax.benchmarks.transfer)": (90, 91, 92),
}


def is_sealed(seed) -> bool:
    """Whether a scene seed (an int) is reserved for the final tables."""
    try:
        return int(seed) in SEALED_RANGE
    except (TypeError, ValueError):
        return False


def _check() -> None:
    used = {s for seeds in USED.values() for s in seeds}
    roles = [set(VALIDATION_SEEDS), set(PAPER_TRAINING_SEEDS), used]
    if any(is_sealed(s) for r in roles for s in r):
        raise AssertionError("a validation, training or used seed lies in the sealed range")
    if set(VALIDATION_SEEDS) & (set(PAPER_TRAINING_SEEDS) | used) or \
            set(PAPER_TRAINING_SEEDS) & used:
        raise AssertionError("a seed has two roles")
    if not set(SEALED_TEST_SEEDS) | set(SEALED_MORE_SEEDS) <= set(SEALED_RANGE) or \
            set(SEALED_MORE_SEEDS) & set(SEALED_TEST_SEEDS) or \
            len(set(SEALED_MORE_SEEDS)) != len(SEALED_MORE_SEEDS):
        raise AssertionError("a sealed test seed lies outside the sealed range, or the seed of "
                             "more sealed pairs is one of the tables' (or given twice)")


_check()
