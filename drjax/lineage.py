"""The chain of runs that made a set of weights: each fine-tuning stage's config.train.init_from,
followed back to random init or to packaged weights (whose manifest already holds the rest).

Shared by `drjax backbone package` and `drjax refiner package`; each says how to read one stage.
"""

from __future__ import annotations

from typing import Callable

from drjax.errors import CheckpointError

# A weights folder's stage record (None: `init_from` is not a weights folder).
WeightsStage = Callable[[str], "dict | None"]
# A training workdir's stage record and the init_from of that run ("" or None: random init).
WorkdirStage = Callable[[str], "tuple[dict, str | None]"]


def follow(init_from, weights_stage: WeightsStage, workdir_stage: WorkdirStage,
           _seen: tuple[str, ...] = ()) -> dict | None:
    """The record of what a run started from, nesting each earlier stage under "init_from".

    A weights folder ends the chain with its own record; a workdir adds its "steps" to the
    "total_steps" of the stage it started from, so "total_steps" counts every stage back to
    random init. None for a run from random init. A chain that comes back to a run it already
    passed raises CheckpointError naming that run.
    """
    if not init_from:
        return None
    init_from = str(init_from)
    record = weights_stage(init_from)
    if record is not None:
        return record
    if init_from in _seen:
        raise CheckpointError(f"{init_from}: config.train.init_from runs in a loop (a run "
                              "starts from one that started from it)")
    stage, earlier = workdir_stage(init_from)
    previous = follow(earlier, weights_stage, workdir_stage, (*_seen, init_from))
    if previous:
        stage["init_from"] = previous
    stage["total_steps"] = int(stage["steps"] or 0) + int((previous or {}).get("total_steps") or 0)
    return stage
