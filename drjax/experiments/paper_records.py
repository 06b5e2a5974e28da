"""Records of the paper experiment: the small, portable, committed result of each finished run
(drjax.experiments.paper, "Records"), and the recipe check that keeps a run folder or record
of another recipe or backbone out of the tables.

A record folder holds recipe.json, sealed.json (per-image sealed scores as columns, 7 digits)
or other named files, and run.json, written last: a folder without run.json is unfinished.
"""

from __future__ import annotations

import hashlib
import json
import pathlib
from collections.abc import Sequence
from typing import Any

from drjax import evaluate
from drjax.errors import InputError


def recipe_difference(recorded: dict, wanted: dict) -> list[str]:
    """The keys on which two recipes differ, as "key: X there, Y now" (empty: the same)."""
    return [f"{key}: {recorded.get(key)!r} there, {wanted.get(key)!r} now"
            for key in sorted(set(recorded) | set(wanted)) if recorded.get(key) != wanted.get(key)]


def require_recipe(run_dir: pathlib.Path, recipe: dict[str, Any]) -> None:
    """Writes run_dir/recipe.json, or refuses (InputError naming what changed) a run folder
    made with another recipe or backbone, so it is never mixed into a table."""
    path = pathlib.Path(run_dir) / "recipe.json"
    wanted = json.loads(json.dumps(recipe))
    if path.is_file():
        recorded = json.loads(path.read_text())
        changed = recipe_difference(recorded, wanted)
        if changed:
            raise InputError("holds a run made with another recipe (" + "; ".join(changed)
                             + "); use another --out or delete this folder", run_dir)
        return
    evaluate.write_json(path, wanted)


def plain(tree):
    """`tree` as JSON reads it back (tuples as lists), so that recipes compare equal."""
    return json.loads(json.dumps(tree, default=str))


def portable(tree):
    """`tree` (JSON) naming no machine's paths (drjax.experiments.paper records): each absolute
    path relative to the current folder when inside it, else its last name."""
    from drjax import weights_folder

    return weights_folder.portable(tree)


def compact_rows(rows: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Per-image rows as {"ids": [...], "columns": {name: [...]}} (floats to 7 digits)."""
    names = list(rows[0]) if rows else []

    def value(v):
        return float(f"{v:.7g}") if isinstance(v, float) else v

    return {"ids": [row["id"] for row in rows],
            "columns": {name: [value(row[name]) for row in rows] for name in names
                        if name != "id"}}


def expand_rows(table: dict[str, Any]) -> list[dict[str, Any]]:
    columns = table["columns"]
    return [{"id": image, **{name: values[i] for name, values in columns.items()}}
            for i, image in enumerate(table["ids"])]


def columns_json(key: dict[str, Any], table: dict[str, Any], **more: Any) -> str:
    """sealed.json, one line per column (600 images: about 80 KB, diffs stay readable); `more`:
    small entries after the table, one line each."""
    lines = [f'  "{name}": {json.dumps(values, separators=(",", ":"))}'
             for name, values in table["columns"].items()]
    after = "".join(f',\n "{name}": {json.dumps(value)}' for name, value in more.items())
    return ('{"key": ' + json.dumps(key) + ',\n "table": {"ids": '
            + json.dumps(table["ids"], separators=(",", ":")) + ',\n "columns": {\n'
            + ",\n".join(lines) + "}}" + after + "}\n")


def recipe_hash(recipe: dict[str, Any]) -> str:
    return hashlib.sha256(json.dumps(plain(recipe), sort_keys=True).encode()).hexdigest()[:16]


def read_record(folder: pathlib.Path, recipe: dict[str, Any]) -> dict[str, Any] | None:
    """The record in `folder` ({"recipe", "run", "rows" when it has sealed scores}), None when
    there is none (or it is unfinished); InputError naming the difference for a record of
    another recipe or backbone weights."""
    folder = pathlib.Path(folder)
    if not (folder / "recipe.json").is_file() or not (folder / "run.json").is_file():
        return None
    recorded = json.loads((folder / "recipe.json").read_text())
    changed = recipe_difference(recorded, plain(recipe))
    if changed:
        raise InputError("holds a record made with another recipe (" + "; ".join(changed)
                         + "); it is not mixed into these tables: use another --records folder "
                         "or delete this record", folder)
    record = {"recipe": recorded, "run": json.loads((folder / "run.json").read_text())}
    if (folder / "sealed.json").is_file():
        record["rows"] = expand_rows(json.loads((folder / "sealed.json").read_text())["table"])
    return record


def write_record(folder: pathlib.Path, *, recipe: dict[str, Any], run_dir: pathlib.Path | None,
                 paper, rows=None, files: dict[str, Any] | None = None) -> None:
    """Writes a finished run's record into `folder` (run.json last: a record without it is
    unfinished): its recipe, its time and machine from run_dir/run.json, `rows` compacted;
    `paper` (a drjax.experiments.paper.Paper) gives the sealed key, command and mode."""
    folder = pathlib.Path(folder)
    recipe = plain(recipe)
    for name, content in (files or {}).items():
        evaluate.write_json(folder / name, portable(content))
    if rows is not None:
        evaluate.write_text_atomic(folder / "sealed.json",
                                   columns_json(paper.sealed_key(), compact_rows(rows)))
    evaluate.write_json(folder / "recipe.json", recipe)
    source = {}
    if run_dir is not None and (pathlib.Path(run_dir) / "run.json").is_file():
        source = json.loads((pathlib.Path(run_dir) / "run.json").read_text())
    sessions = source.get("sessions", [])
    from drjax.experiments.results import hardware

    run = {"arm": recipe.get("arm"), "training_seed": recipe.get("training_seed"),
           "steps": recipe.get("steps"), "wall_seconds": float(source.get("wall_seconds", 0.0)),
           "machine": sessions[-1]["machine"] if sessions else hardware(),
           "command": source.get("command", paper.command), "recipe_hash": recipe_hash(recipe),
           "backbone_weights": recipe.get("backbone_weights"), "quick": paper.quick,
           "sessions": sessions}
    evaluate.write_json(folder / "run.json", portable(run))
