"""More sealed pairs for the comparisons that the sealed set's 600 cannot measure precisely.

The issue's precision target (every comparison's 95 % interval within +-2 % of the backbone's
depth error) is met by adding training seeds or sealed pairs. Where two arms' per-image
differences spread widely (M vs O on seed 1000: a standard deviation of 1.13 m, the 5 % largest
carrying 68 % of the squared differences; docs/PAPER_RUNS.md), more training seeds leave the
images' share of the interval as it is and only more images narrow it. So the arms of
paper_report.MORE_PAIRS_COMPARISONS, and the backbone, are also scored on the first
Sizes.more_pairs scenes of each of seeds.SEALED_MORE_SEEDS (sealed too, never looked at
before), and those comparisons are measured on all the sets together once every set is scored.
The arms' own table stays on the sealed set alone.

A run's scores on a set sit in more_file(seed) beside its sealed.json, in OUT and in its
record; a set added later is scored on its own, the others' scores kept. A run recorded before
a set was scored whose weights are gone is made again from its recipe (the same command, the
same seeds); its sealed scores are then measured again against the record's ("remade" in the
file: how far the new weights are from the recorded ones), and the record's stay in the
tables.
"""

from __future__ import annotations

import json
import pathlib
from typing import Any

from drjax import evaluate
from drjax.experiments import _common, seeds
from drjax.experiments.paper_records import columns_json, compact_rows, expand_rows
from drjax.experiments.paper_report import COMPARISONS, MORE_PAIRS_COMPARISONS
from drjax.experiments.paper_scores import sealed_scores

MORE_FILE = "sealed_more.json"  # the first seed's, seeds.SEALED_MORE_SEED


def more_file(seed: int) -> str:
    """The file name of a run's scores on the more sealed pairs of `seed`."""
    return MORE_FILE if int(seed) == seeds.SEALED_MORE_SEED else f"sealed_more_{int(seed)}.json"


def joined(per_set) -> list | None:
    """[(seed, rows or None)] as one list of rows, ids told apart ("<seed>/<id>"), or None
    when a set is not scored."""
    if any(rows is None for _, rows in per_set):
        return None
    return [{**row, "id": f"{seed}/{row['id']}"} for seed, rows in per_set for row in rows]


def more_arms() -> tuple[str, ...]:
    """The arms scored on the more sealed pairs: those of MORE_PAIRS_COMPARISONS."""
    arms = [arm for name, x, y, _ in COMPARISONS if name in MORE_PAIRS_COMPARISONS
            for arm in (x, y)]
    return tuple(dict.fromkeys(arms))


def recorded_rows(folder: pathlib.Path | None, key: dict[str, Any]) -> list | None:
    """The rows in folder/more_file(key's seed) scored with `key` (None: none, or another
    key's)."""
    path = None if folder is None else pathlib.Path(folder) / more_file(key["seed"])
    if path is None or not path.is_file():
        return None
    content = json.loads(path.read_text())
    return expand_rows(content["table"]) if content.get("key") == key else None


def unscored(paper, folder: pathlib.Path | None) -> list[int]:
    """The seeds of paper's more sealed pairs with no rows in the record `folder`."""
    return [seed for seed, _ in paper.more_sets()
            if recorded_rows(folder, paper.more_key(seed)) is None]


def write_rows(folder: pathlib.Path, key: dict[str, Any], rows, remade=None) -> None:
    """folder/more_file(key's seed) in sealed.json's layout, one line per column (3400
    images: about 450 KB), with "remade" after the table when given."""
    more = {} if remade is None else {"remade": remade}
    evaluate.write_text_atomic(pathlib.Path(folder) / more_file(key["seed"]),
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
    """The backbone alone on every set of more sealed pairs, joined (None when the sizes have
    none)."""
    if not paper.more_sets():
        return None
    folder = None if paper.records is None else paper.records / "backbone"
    per_set = []
    for seed, _ in paper.more_sets():
        key = paper.more_key(seed)
        rows = recorded_rows(folder, key)
        if rows is None:
            rows = sealed_scores(paper.out / "runs" / "backbone", paper.sealed_more(seed=seed),
                                 max_depth=paper.max_depth, progress=paper.progress,
                                 name=more_file(seed))
            if folder is not None:  # the tables read what the record keeps (7 digits)
                write_rows(folder, key, rows)
                rows = recorded_rows(folder, key)
        per_set.append((seed, rows))
    return joined(per_set)


def run_rows(paper, arm: str, seed: int, steps: int, found: dict[str, Any]) -> list | None:
    """(arm, seed)'s rows on every set of more sealed pairs, joined, `found` its collect_run
    result; each set's from its record, else scored from its weights in OUT, else (when the
    run is selected) from weights made again. None for an arm not of more_arms(), or while a
    set is not scored and the run is not selected and its weights are not in OUT."""
    if arm not in more_arms() or not paper.more_sets():
        return None
    folder = paper.record_dir(arm, seed)
    per_set = [(s, recorded_rows(folder, paper.more_key(s))) for s, _ in paper.more_sets()]
    if all(rows is not None for _, rows in per_set):
        return joined(per_set)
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
    scored = []
    for more_seed, rows in per_set:
        if rows is None:
            key = paper.more_key(more_seed)
            rows = _score(paper, workdir, arm, _data(paper, arm, seed, steps, workdir,
                                                     more_seed), more_file(more_seed))
            if folder is not None:
                write_rows(folder, key, rows, remade)
                rows = recorded_rows(folder, key)
        scored.append((more_seed, rows))
    return joined(scored)


def _data(paper, arm: str, seed: int, steps: int, workdir: pathlib.Path, more_seed: int) -> str:
    """The more sealed pairs of more_seed through the backbone (arm, seed) refines."""
    if arm == "O":
        return paper.sealed_more(str(workdir), tag=f"-O-seed{seed}", seed=more_seed)
    if arm == "O+M":
        return paper.sealed_more(str(paper.one_step(seed, steps)), tag=f"-O-seed{seed}",
                                 seed=more_seed)
    return paper.sealed_more(seed=more_seed)


def _score(paper, workdir: pathlib.Path, arm: str, data: str, name: str) -> list:
    return sealed_scores(workdir.parent, data, workdir=None if arm == "O" else workdir,
                         max_depth=paper.max_depth, progress=paper.progress, name=name)
