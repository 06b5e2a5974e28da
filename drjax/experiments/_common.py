"""What every experiment shares: a prepared data set, a trained model, an evaluation.

Each step is skipped when its output already exists (a prepared data set, a workdir trained to
its step count), so re-running an experiment command after an interruption redoes only what is
missing, and `drjax experiment results` can reuse the runs of the other experiments.
"""

from __future__ import annotations

import contextlib
import json
import os
import pathlib
import sys
import time
from collections.abc import Iterator, Sequence
from typing import Any

from drjax.errors import ConfigError, InputError


def find_config_dir(module_file: str | os.PathLike = __file__, prefix: str = sys.prefix
                    ) -> pathlib.Path:
    """configs/ beside the drjax package (a checkout or an editable install), else the copy a
    wheel installs as data files under <prefix>/share/drjax/configs."""
    beside = pathlib.Path(module_file).resolve().parents[2] / "configs"
    if beside.is_dir():
        return beside
    return pathlib.Path(prefix) / "share" / "drjax" / "configs"


CONFIG_DIR = find_config_dir()
DEFAULT_CONFIG = "synthetic"
PREPARED_MARKER = "drjax_prepared.json"


def config_path(name_or_path: str | os.PathLike | None) -> pathlib.Path:
    """A config file: an existing path, or the name of one in the repository's configs/."""
    candidate = pathlib.Path(name_or_path or DEFAULT_CONFIG)
    if candidate.is_file():
        return candidate
    named = CONFIG_DIR / f"{candidate.stem}.py"
    if named.is_file():
        return named
    raise ConfigError(f"{candidate}: config file not found (nor {named})")


def load_config(name_or_path=None, overrides: Sequence[str] = ()):
    """`config_path`'s file loaded; "NAME:ARG" (or "FILE.py:ARG") calls its get_config(ARG)."""
    from drjax import configuration

    text = str(name_or_path or DEFAULT_CONFIG)
    name, arg = text, None
    if not pathlib.Path(text).is_file() and ":" in text:
        name, arg = text.split(":", 1)
    path = config_path(name)
    return configuration.load_config(path if arg is None else f"{path}:{arg}", list(overrides))


def prepare_once(data_dir: os.PathLike | str, *, source: str = "synthetic", **options) -> str:
    """Prepares a data set into `data_dir` unless a completed one is there; returns its path.

    `options` go to `drjax.data.prepare.prepare_dataset` (num_examples, height, width, seed,
    num_folds, focal, baseline, root, ...). A marker written after success records the options;
    asking for different options on the same folder is an error rather than a silent reuse.
    """
    from drjax.data import prepare

    data_dir = pathlib.Path(data_dir)
    marker = data_dir / PREPARED_MARKER
    wanted = {"source": source, **{k: _jsonable(v) for k, v in options.items()}}
    if marker.is_file():
        recorded = json.loads(marker.read_text())
        if not same_options(recorded["options"], wanted):
            raise InputError(f"holds a data set prepared with {recorded['options']}, not "
                             f"{wanted}; use another --out", data_dir)
        _require_same_backbone_weights(recorded["path"], options, data_dir)
        return recorded["path"]
    path = prepare.prepare_dataset(source, data_dir=data_dir, **options)
    from drjax.evaluate import write_json

    write_json(marker, {"options": wanted, "path": str(path)})
    return str(path)


def same_options(recorded: dict, wanted: dict) -> bool:
    """Whether a marker's options ask for the same data set: a backbone checkpoint or a source
    root named by another path to the same folder (relative or absolute) is the same; the
    weights in it are checked apart (`_require_same_backbone_weights`)."""
    return _with_real_paths(recorded) == _with_real_paths(wanted)


def _with_real_paths(options: dict) -> dict:
    def real(path):
        return os.path.realpath(path) if isinstance(path, str) and path else path

    options = {**options, "root": real(options.get("root"))}
    backbone = options.get("backbone_options")
    if isinstance(backbone, dict) and "checkpoint" in backbone:
        options["backbone_options"] = {**backbone, "checkpoint": real(backbone["checkpoint"])}
    return options


def _require_same_backbone_weights(path, options, data_dir) -> None:
    """InputError when a data set of the learned backbone was prepared with other weights than
    the ones its options name today (e.g. new shipped weights under the same name)."""
    if options.get("backbone") != "learned":
        return
    from drjax.backbones.learned import weights_fingerprint
    from drjax.data import pipeline

    recorded = pipeline.dataset_info(path).get("backbone_weights")
    current = weights_fingerprint((options.get("backbone_options") or {}).get("checkpoint"))
    if recorded and recorded != current:
        raise InputError(f"holds a data set prepared with learned-backbone weights {recorded}, "
                         f"not today's {current}; use another --out or delete it", data_dir)


def _jsonable(value):
    if isinstance(value, os.PathLike):
        return str(value)
    if isinstance(value, tuple):
        return list(value)
    return value


def finished(workdir: os.PathLike | str, steps: int) -> dict[str, Any] | None:
    """The final metrics of a run in `workdir` that completed `steps` steps, else None."""
    from drjax.train import FINAL_METRICS_NAME

    path = pathlib.Path(workdir) / FINAL_METRICS_NAME
    if not path.is_file():
        return None
    final = json.loads(path.read_text())
    return final if int(final.get("step", -1)) == int(steps) else None


def train(config, workdir: os.PathLike | str) -> dict[str, Any]:
    """Trains `config` in `workdir`; a run already finished at config.train.steps is reused."""
    from drjax.train import train_and_evaluate

    done = finished(workdir, config.train.steps)
    return done if done is not None else train_and_evaluate(config, str(workdir))


def evaluate_checkpoint(workdir, data_dir, *, split: str = "test", folds=None,
                        max_depth: float = 100.0, max_disparity: float | None = None,
                        on_image=None, progress: bool = True,
                        max_examples: int | None = None):
    """drjax.evaluate.evaluate of the latest checkpoint in `workdir` on a prepared data set
    (its first `max_examples` examples of `split` when given)."""
    import itertools

    from drjax import evaluate, loading
    from drjax.data import pipeline

    model, params, _ = loading.load_for_inference(workdir)
    examples = pipeline.iterate_examples(str(data_dir), split=split, folds=folds)
    if max_examples is not None:
        examples = itertools.islice(examples, max_examples)
    return evaluate.evaluate(model, params, examples, max_depth=max_depth,
                             max_disparity=max_disparity, on_image=on_image, progress=progress)


def evaluate_clamp_only(data_dir, *, max_input_depth: float, split: str = "test",
                        max_depth: float = 100.0, max_disparity: float | None = None,
                        progress: bool = True):
    """The backbone with its depth clamped at `max_input_depth` metres and no network: what a
    model's input clamp alone achieves (the "refined" entries of the result)."""
    from drjax import evaluate
    from drjax.data import pipeline

    pairs = ((example, evaluate.clamped_backbone(example, max_input_depth=max_input_depth))
             for example in pipeline.iterate_examples(str(data_dir), split=split))
    return evaluate.evaluate_predictions(pairs, max_depth=max_depth, max_disparity=max_disparity,
                                         progress=progress)


def backbone_label(data_dir) -> str:
    """The row label of a data set's backbone ("SGBM", "files", ...)."""
    from drjax.data import pipeline

    name = str(pipeline.dataset_info(str(data_dir)).get("backbone", "backbone"))
    return {"sgbm": "SGBM", "learned": "learned (DrStereo)"}.get(name.lower(), name)


def dataset_camera(data_dir, *, split: str = "test") -> dict[str, float]:
    """focal (px) and baseline (m) of a prepared data set's split, and the split's size."""
    import numpy as np

    from drjax.data import pipeline

    count, camera = 0, None
    for example in pipeline.iterate_examples(str(data_dir), split=split):
        count += 1
        camera = camera or {"focal": float(np.asarray(example["focal"])),
                            "baseline": float(np.asarray(example["baseline"]))}
    if camera is None:
        raise InputError(f"has no {split} example", data_dir)
    return {**camera, "num_test": count}


class Timer:
    """Wall-clock seconds of named stages, saved to timings.json in the output folder."""

    def __init__(self, out_dir: os.PathLike | str):
        self.path = pathlib.Path(out_dir) / "timings.json"
        self.seconds: dict[str, float] = (json.loads(self.path.read_text())
                                          if self.path.is_file() else {})

    @contextlib.contextmanager
    def stage(self, name: str, *, skip: bool = False) -> Iterator[None]:
        """Times the block; with skip=True (reused work) the earlier timing is kept."""
        start = time.perf_counter()
        yield
        if skip and name in self.seconds:
            return
        self.seconds[name] = round(time.perf_counter() - start, 1)
        from drjax.evaluate import write_json

        write_json(self.path, self.seconds)
