"""More sealed pairs for the comparisons that the sealed set's 600 cannot measure precisely.

The issue's precision target (every comparison's 95 % interval within +-2 % of the backbone's
depth error) is met by adding training seeds or sealed pairs. Where two arms' per-image
differences spread widely (M vs O on seed 1000: a standard deviation of 1.13 m, the 5 % largest
carrying 68 % of the squared differences; docs/PAPER_RUNS.md), more training seeds leave the
images' share of the interval as it is and only more images narrow it. So the arms of
paper_report.MORE_PAIRS_COMPARISONS, and the backbone, are also scored on the first
Sizes.more_pairs scenes of seeds.SEALED_MORE_SEED (sealed too, never looked at before), and
those comparisons are measured on both sets together. The arms' own table stays on the
sealed set alone.

A run's scores on them sit in MORE_FILE beside its sealed.json, in OUT and in its record. A run
recorded before they were scored whose weights are gone is made again from its recipe (the same
command, the same seeds); its sealed scores are then measured again against the record's
("remade" in the file: how far the new weights are from the recorded ones), and the record's
stay in the tables.
"""

from __future__ import annotations

import json
import pathlib
from typing import Any

from drjax import evaluate
from drjax.experiments import _common
from drjax.experiments.paper_records import columns_json, compact_rows, expand_rows
from drjax.experiments.paper_report import COMPARISONS, MORE_PAIRS_COMPARISONS
from drjax.experiments.paper_scores import sealed_scores

MORE_FILE = "sealed_more.json"


def more_arms() -> tuple[str, ...]:
    """The arms scored on the more sealed pairs: those of MORE_PAIRS_COMPARISONS."""
    arms = [arm for name, x, y, _ in COMPARISONS if name in MORE_PAIRS_COMPARISONS
            for arm in (x, y)]
    return tuple(dict.fromkeys(arms))


def recorded_rows(folder: pathlib.Path | None, key: dict[str, Any]) -> list | None:
    """The rows in folder/MORE_FILE scored with `key` (None: none, or another key's)."""
    path = None if folder is None else pathlib.Path(folder) / MORE_FILE
    if path is None or not path.is_file():
        return None
    content = json.loads(path.read_text())
    return expand_rows(content["table"]) if content.get("key") == key else None


def write_rows(folder: pathlib.Path, key: dict[str, Any], rows, remade=None) -> None:
    """folder/MORE_FILE in sealed.json's layout, one line per column (3400 images: about
    450 KB), with "remade" after the table when given."""
    more = {} if remade is None else {"remade": remade}
    evaluate.write_text_atomic(pathlib.Path(folder) / MORE_FILE,
                               columns_json(key, compact_rows(rows), **more))


def remade_check(recorded, again) -> dict[str, Any]:
    """How far a remade run's per-image sealed depth errors are from its record's (m):
    {"images", "max_abs_difference", "mean_difference"} over the images both scored."""
    old = {row["id"]: row["refined_depth_error"] for row in recorded if row["num_pixels"] > 0}
    new = {row["id"]: row["refined_depth_error"] for row in again if row["num_pixels"] > 0}
    both = sorted(set(old) & set(new))
    gaps = [new[i] - old[i] for i in both]
    return {"images": len(both),
            "max_abs_difference": float(max((abs(g) for g in gaps), default=0.0)),
            "mean_difference": float(sum(gaps) / len(gaps)) if gaps else 0.0}


def backbone_rows(paper) -> list | None:
    """The backbone alone on the more sealed pairs (None when the sizes have none)."""
    if paper.sizes.more_pairs <= 0:
        return None
    key = paper.more_key()
    folder = None if paper.records is None else paper.records / "backbone"
    rows = recorded_rows(folder, key)
    if rows is None:
        rows = sealed_scores(paper.out / "runs" / "backbone", paper.sealed_more(),
                             max_depth=paper.max_depth, progress=paper.progress, name=MORE_FILE)
        if folder is not None:  # the tables read what the record keeps (7 digits)
            write_rows(folder, key, rows)
            rows = recorded_rows(folder, key)
    return rows


def run_rows(paper, arm: str, seed: int, steps: int, found: dict[str, Any]) -> list | None:
    """(arm, seed)'s rows on the more sealed pairs, `found` its collect_run result: from its
    record, else scored from its weights in OUT, else (when the run is selected) from weights
    made again; None for an arm not of more_arms() or a run not selected whose weights are
    not in OUT."""
    if arm not in more_arms() or paper.sizes.more_pairs <= 0:
        return None
    key, folder = paper.more_key(), paper.record_dir(arm, seed)
    rows = recorded_rows(folder, key)
    if rows is not None:
        return rows
    workdir, remade = found["workdir"], None
    if workdir is None:  # recorded: its weights may be in OUT, or made again
        recipe = paper.arm_recipe(arm, seed, steps)
        trained = paper.run_dir(paper.arm_run_name(arm, recipe), seed) / "train"
        in_out = _common.finished(trained, steps) is not None
        if (arm, seed) not in paper.selected() and not in_out:
            return None
        workdir, sealed = paper.trained_run(arm, seed, steps)
        if not in_out:
            again = _score(paper, workdir, arm, sealed, "sealed.json")
            remade = remade_check(found["rows"], again)
    else:
        workdir = pathlib.Path(workdir)
    if arm == "O":
        data = paper.sealed_more(str(workdir), tag=f"-O-seed{seed}")
    elif arm == "O+M":
        data = paper.sealed_more(str(paper.one_step(seed, steps)), tag=f"-O-seed{seed}")
    else:
        data = paper.sealed_more()
    rows = _score(paper, workdir, arm, data, MORE_FILE)
    if folder is not None:
        write_rows(folder, key, rows, remade)
        rows = recorded_rows(folder, key)
    return rows


def _score(paper, workdir: pathlib.Path, arm: str, data: str, name: str) -> list:
    return sealed_scores(workdir.parent, data, workdir=None if arm == "O" else workdir,
                         max_depth=paper.max_depth, progress=paper.progress, name=name)
