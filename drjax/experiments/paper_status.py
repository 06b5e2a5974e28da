"""Where the paper's grid stands: `drjax experiment paper --out DIR --publish DOCS --status`.

Read from the records and OUT only, so it runs beside a training of the grid (it takes no lock,
trains nothing, prepares no data, opens no checkpoint): for the budget, each of O's
learning-rate candidates and each (arm, training seed), one of
- "recorded": its record is in RECORDS (the committed result; with its sealed depth error, and
  for the arms of drjax.experiments.paper_more whether its more sealed pairs are scored);
- "finished": trained and scored under OUT, recorded by the next run of the command;
- "trained": every step checkpointed under OUT, not scored yet;
- "training": started under OUT (the same command resumes from its latest checkpoint), with
  its pace and the time left when its open session saved two checkpoints;
- "not started";
- "waits": O and O+M while O's learning rate is not chosen, every run while the budget is not.
"""

from __future__ import annotations

import json
import pathlib
import time
from typing import Any

from drjax.experiments import paper_more
from drjax.experiments.paper_records import read_record


def _checkpoint_steps(workdir: pathlib.Path) -> list[int]:
    """The finished checkpoints' steps in a training workdir, read from the folder names only
    (an in-progress save has a temporary name; opening a checkpoint manager here could touch a
    folder another process is training in)."""
    folder = workdir / "checkpoints"
    if not folder.is_dir():
        return []
    return sorted(int(p.name) for p in folder.iterdir() if p.is_dir() and p.name.isdigit())


def _logged_step(workdir: pathlib.Path) -> int | None:
    """The last step in the workdir's metrics log (None: nothing logged yet)."""
    path = workdir / "metrics.jsonl"
    if not path.is_file():
        return None
    for line in reversed(path.read_text().splitlines()):
        try:
            return int(json.loads(line)["step"])
        except (ValueError, KeyError, TypeError):
            continue  # a line being written, or not a step's
    return None


def _pace(run_dir: pathlib.Path, saved: list[int]) -> tuple[float, float] | None:
    """(seconds per step between the latest two checkpoints, the latest one's save time) when
    both were saved in the run's open session (run.json's last session, not finished: across
    sessions the gap would count the time between them); None otherwise."""
    try:
        sessions = json.loads((run_dir / "run.json").read_text()).get("sessions", [])
    except (OSError, ValueError):
        return None  # no record yet, or one being written
    if len(saved) < 2 or not sessions or sessions[-1].get("seconds") is not None:
        return None
    folder = run_dir / "train" / "checkpoints"
    try:
        before, last = ((folder / str(step)).stat().st_mtime for step in saved[-2:])
    except OSError:
        return None  # the training removed the older one since the folder was listed
    if before < float(sessions[-1]["started"]) or last <= before:
        return None
    return (last - before) / (saved[-1] - saved[-2]), last


def _run_state(run_dir: pathlib.Path, steps: int, now: float | None = None) -> dict[str, Any]:
    """A run folder's state: "finished" (scored on the sealed set), "trained" (every step
    checkpointed, not scored yet), "training" (the latest checkpoint, None before the first;
    "seconds_per_step" and "seconds_left" to its last step, at `now`, when _pace knows) or
    "not started"."""
    if (run_dir / "sealed.json").is_file():
        return {"state": "finished", "steps": steps}
    saved = _checkpoint_steps(run_dir / "train")
    if saved and saved[-1] >= steps:
        return {"state": "trained", "steps": steps}
    if saved or (run_dir / "run.json").is_file():
        entry = {"state": "training", "checkpoint": saved[-1] if saved else None,
                 "logged": _logged_step(run_dir / "train"), "steps": steps}
        pace = _pace(run_dir, saved)
        if pace is not None:
            per_step, saved_at = pace
            since = (time.time() if now is None else now) - saved_at
            entry.update(seconds_per_step=per_step,
                         seconds_left=max(0.0, (steps - saved[-1]) * per_step - since))
        return entry
    return {"state": "not started", "steps": steps}


def _sealed_depth_error(rows) -> float:
    from drjax.experiments.paper_report import arm_metrics

    return float(arm_metrics([rows])["depth_error"]["mean"])


def grid_status(paper) -> dict[str, Any]:
    """{"budget", "learning_rate", "runs"} for `paper` (a drjax.experiments.paper.Paper); each
    entry has "state" (see the module docstring) and what that state knows: "steps",
    "checkpoint", "depth_error" (sealed, m, for a recorded run), "wall_seconds", "chosen"."""
    known = paper.known_budget()
    if known is None:
        return {"budget": _run_state(paper.out / "budget", paper.sizes.max_budget),
                "learning_rate": {"state": "waits"},
                "runs": {f"{arm}:{seed}": {"state": "waits"} for arm, seed in paper.grid()}}
    steps, curve = known
    status = {"budget": {"state": "recorded" if curve is not None else "given",
                         "steps": steps}}
    status["learning_rate"] = _learning_rate_status(paper, steps)
    status["runs"] = {f"{arm}:{seed}": _arm_status(paper, arm, seed, steps)
                      for arm, seed in paper.grid()}
    return status


def _learning_rate_status(paper, steps: int) -> dict[str, Any]:
    choice = paper.known_rate(steps)
    sweep = paper.sweep_steps(steps)
    candidates = {}
    for rate in paper.sizes.learning_rates:
        score = paper.recorded_candidate(steps, rate)
        if score is not None:
            candidates[f"{rate:g}"] = {"state": "recorded", "steps": sweep,
                                       "depth_error": float(score["depth_error"])}
        else:
            _, _, name = paper.candidate(steps, rate)
            candidates[f"{rate:g}"] = _run_state(paper.run_dir(name, 0), sweep)
    state = "recorded" if choice is not None else "waits"
    return {"state": state, "chosen": None if choice is None else float(choice["chosen"]),
            "sweep_steps": sweep, "candidates": candidates}


def _arm_status(paper, arm: str, seed: int, steps: int) -> dict[str, Any]:
    recipe = paper.arm_recipe(arm, seed, steps)
    if recipe is None:
        return {"state": "waits", "steps": steps}
    record_dir = paper.record_dir(arm, seed)
    if record_dir is not None:
        record = read_record(record_dir, {**recipe, "sealed": paper.sealed_key()})
        if record is not None and "rows" in record:
            entry = {"state": "recorded", "steps": steps,
                     "depth_error": _sealed_depth_error(record["rows"]),
                     "wall_seconds": float(record["run"]["wall_seconds"])}
            if arm in paper_more.more_arms() and paper.more_sets():
                missing = paper_more.unscored(paper, record_dir)
                entry["more_pairs"] = "scored" if not missing else \
                    "not scored yet" + ("" if len(missing) == len(paper.more_sets()) else
                                        " on seed " + ", ".join(map(str, missing)))
            return entry
    return _run_state(paper.run_dir(paper.arm_run_name(arm, recipe), seed), steps)


def _describe(entry: dict[str, Any]) -> str:
    state = entry["state"]
    if state == "training":
        saved = "no checkpoint yet" if entry["checkpoint"] is None else \
            f"checkpoint {entry['checkpoint']}"
        logged = "" if entry.get("logged") is None else f", logged step {entry['logged']}"
        pace = "" if "seconds_per_step" not in entry else (
            f", {entry['seconds_per_step']:.1f} s/step, about "
            f"{_duration(entry['seconds_left'])} left")
        return f"training: {saved} of {entry['steps']} steps{logged}{pace}"
    if state == "recorded" and "depth_error" in entry:
        more = (f", {entry['wall_seconds']:.0f} s" if "wall_seconds" in entry else "")
        if "more_pairs" in entry:
            more += f"; more sealed pairs {entry['more_pairs']}"
        return f"recorded: {entry['depth_error']:.3f} m{more}"
    if state == "waits":
        return "waits for O's learning rate" if "steps" in entry else "waits for the budget"
    return state


def _duration(seconds: float) -> str:
    minutes = round(seconds / 60)
    return f"{minutes} min" if minutes < 90 else f"{seconds / 3600:.1f} h"


def markdown(status: dict[str, Any]) -> str:
    """The status as a short text: one line for the budget and O's learning rate, then a
    table of the runs (depth errors on the sealed set)."""
    budget = status["budget"]
    lines = ["budget: " + (f"{budget['steps']} steps ({budget['state']})"
                           if budget["state"] in ("recorded", "given") else _describe(budget))]
    rate = status["learning_rate"]
    if rate["state"] == "recorded":
        lines.append(f"O's learning rate: {rate['chosen']:g} (recorded)")
    elif "candidates" in rate:
        lines.append(f"O's learning rate: not chosen yet; candidates of {rate['sweep_steps']} "
                     "steps (validation depth error): " + "; ".join(
                         f"{name} {_describe(entry)}"
                         for name, entry in rate["candidates"].items()))
    else:
        lines.append("O's learning rate: waits for the budget")
    lines += ["", "| run | state |", "|---|---|"]
    lines += [f"| {run} | {_describe(entry)} |" for run, entry in status["runs"].items()]
    return "\n".join(lines) + "\n"
