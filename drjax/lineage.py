"""The chain of runs that made a set of weights: each fine-tuning stage's config.train.init_from,
followed back to random init or to packaged weights (whose manifest already holds the rest).

Shared by `drjax backbone package` and `drjax refiner package`; each says how to read one stage.
"""

from __future__ import annotations

import json
import pathlib
from collections.abc import Callable

from drjax.atomic_files import atomic_write, umask_mode
from drjax.errors import CheckpointError

# A weights folder's stage record (None: `init_from` is not a weights folder). Given a
# manifest, the record is built from it instead of from the folder as it is now.
WeightsStage = Callable[..., "dict | None"]
# A training workdir's stage record and the init_from of that run ("" or None: random init).
WorkdirStage = Callable[[str], "tuple[dict, str | None]"]


# Beside a workdir's config.json: the manifest of the weights its config.train.init_from named
# when the run started. "shipped" names whatever weights are shipped at the time, and a run's
# own weights may be shipped before it is packaged, so the name alone no longer says.
STARTED_FROM_NAME = "init_from_manifest.json"


def record_start(workdir, manifest: dict | None) -> pathlib.Path:
    """Write `manifest` (of the weights a run fine-tunes from) into `workdir`, atomically; with
    None (a run from random init or from another workdir) remove any earlier run's record."""
    path = pathlib.Path(workdir) / STARTED_FROM_NAME
    if not manifest:
        path.unlink(missing_ok=True)
        return path
    # A plain open()'s permissions, as before the shared helper.
    return atomic_write(path, json.dumps(manifest, indent=1) + "\n", mode=umask_mode())


def started_from(workdir) -> dict | None:
    """The manifest `record_start` wrote into `workdir`; None when it has none."""
    path = pathlib.Path(workdir) / STARTED_FROM_NAME
    if not path.is_file():
        return None
    try:
        manifest = json.loads(path.read_text())
    except (OSError, ValueError) as error:
        raise CheckpointError(f"{path}: not a readable manifest ({error})") from None
    if not isinstance(manifest, dict):
        raise CheckpointError(f"{path}: not a manifest (a JSON object)")
    return manifest


def follow(init_from, weights_stage: WeightsStage, workdir_stage: WorkdirStage,
           started: dict | None = None, _seen: tuple[str, ...] = ()) -> dict | None:
    """The record of what a run started from, nesting each earlier stage under "init_from".

    `started` is the manifest the run saved when it started (`started_from` of its workdir):
    where there is one, it is the record of the weights `init_from` named, whatever the folder
    holds now, and each earlier run's own saved manifest is used in turn. A weights folder
    ends the chain with its own record; a workdir adds its "steps" to the
    "total_steps" of the stage it started from, so "total_steps" counts every stage back to
    random init. None for a run from random init. A chain that comes back to a run it already
    passed raises CheckpointError naming that run.
    """
    if not init_from:
        return None
    init_from = str(init_from)
    if started is not None:
        return weights_stage(init_from, started)
    record = weights_stage(init_from)
    if record is not None:
        return record
    if init_from in _seen:
        raise CheckpointError(f"{init_from}: config.train.init_from runs in a loop (a run "
                              "starts from one that started from it)")
    stage, earlier = workdir_stage(init_from)
    previous = follow(earlier, weights_stage, workdir_stage, started_from(init_from),
                      (*_seen, init_from))
    if previous:
        stage["init_from"] = previous
    stage["total_steps"] = int(stage["steps"] or 0) + int((previous or {}).get("total_steps") or 0)
    return stage


def flatten(record) -> list[dict] | None:
    """The stages of a record `follow` nests, oldest first, each without "init_from": the flat
    list the shipped manifests hold under "init_from" (stage 1 first, the stage just before
    last). An "init_from" that already is such a list (weights packaged on top of shipped
    ones) stays in front as it is; a stage that names no "stage" is numbered by its place.
    None for None (random init)."""
    if not record:
        return None
    stages: list[dict] = []

    def visit(node):
        if isinstance(node, list | tuple):
            for item in node:
                visit(item)
        elif isinstance(node, dict):
            visit(node.get("init_from"))
            stages.append({key: value for key, value in node.items() if key != "init_from"})

    visit(record)
    for number, stage in enumerate(stages, 1):
        stage.setdefault("stage", str(number))
    return stages


def previous_total_steps(init_from) -> int | None:
    """The "total_steps" of the stage a run started from, in a nested record or a flat list (its
    last entry); None when it does not say."""
    if isinstance(init_from, list | tuple):
        init_from = init_from[-1] if init_from else None
    if isinstance(init_from, dict) and init_from.get("total_steps") is not None:
        return int(init_from["total_steps"])
    return None
