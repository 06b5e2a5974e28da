"""Orbax checkpoints of a training run: what a workdir holds, saved and restored as handed.

This module knows no task: the trainer hands it the state to save and the abstract state to
restore onto; `restore_params` reads the shapes from the checkpoint itself. Loading a model for
inference, which needs the task, is drjax.loading.

A workdir holds `config.json` (the resolved config, written before the first step) and
`checkpoints/<step>/` with the train state and the input iterator's position. Orbax writes each
step to a temporary directory and renames it when complete, so a run killed mid-save leaves no
step that looks complete; such leftovers are removed when the manager opens.
"""

from __future__ import annotations

import json
import os
import pathlib

import jax
import orbax.checkpoint as ocp

from drjax import configuration, write_faults
from drjax.atomic_files import atomic_write
from drjax.data import pipeline
from drjax.errors import CheckpointError, InputError

CONFIG_NAME = "config.json"
# Which backbone made the disparities a refiner was trained on (drjax infer's default backbone).
BACKBONE_RECORD_NAME = "backbone.json"
CHECKPOINT_DIR = "checkpoints"
_STATE = "state"
_DATA = "data_iterator"


def write_config(workdir, config) -> pathlib.Path:
    """Writes the resolved config as workdir/config.json atomically (temp file, then rename)."""
    workdir = pathlib.Path(workdir)
    workdir.mkdir(parents=True, exist_ok=True)
    target = workdir / CONFIG_NAME
    atomic_write(target, configuration.to_json(config))
    return target


def read_config(workdir):
    """The config saved in `workdir` (a ConfigDict); CheckpointError if there is none."""
    path = pathlib.Path(workdir) / CONFIG_NAME
    if not path.is_file():
        raise CheckpointError(f"{path}: no saved config; is {workdir} a drjax training workdir?")
    try:
        return configuration.from_json(path.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise CheckpointError(f"{path}: saved config is not valid JSON ({err})") from err


def write_backbone_record(workdir, data_dir) -> pathlib.Path | None:
    """Records the prepared data set's backbone ({"name", "checkpoint", "weights" (a content
    hash, or None), "max_disparity", "data_dir"}) in workdir/backbone.json; None when the data
    set does not say."""
    info = pipeline.dataset_info(str(data_dir))
    if not info.get("backbone"):
        return None
    record = {"name": str(info["backbone"]), "checkpoint": info.get("backbone_checkpoint"),
              "weights": info.get("backbone_weights"),
              "max_disparity": info.get("max_disparity"), "data_dir": str(data_dir)}
    target = pathlib.Path(workdir) / BACKBONE_RECORD_NAME
    atomic_write(target, json.dumps(record, indent=2, sort_keys=True))
    return target


def read_backbone_record(workdir) -> dict | None:
    """The backbone a refiner training `workdir` was trained on (see write_backbone_record), or
    None for a checkpoint written before drjax recorded it. drjax.loading.read_backbone_record
    also reads refiner weights ("shipped" or a weights folder)."""
    path = pathlib.Path(workdir) / BACKBONE_RECORD_NAME
    if not path.is_file():
        return None
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise CheckpointError(f"{path}: backbone record is not valid JSON ({err})") from err


def same_backbone_weights(a, b, *, fingerprints=(None, None)) -> bool:
    """Whether two learned-backbone checkpoints (paths; None = the shipped weights) are the same
    weights. With both content hashes known (`fingerprints`, from records or
    drjax.backbones.learned.weights_fingerprint), those decide: the same path can hold other
    weights later (new shipped weights, a retrained workdir)."""
    if all(fingerprints):
        return fingerprints[0] == fingerprints[1]
    return (a is None) == (b is None) and (a is None or os.path.abspath(a) == os.path.abspath(b))


def _normalised(section) -> dict:
    return json.loads(json.dumps(section.to_dict() if hasattr(section, "to_dict") else section))


def require_same_model_section(saved_model, model, *, defaults, where) -> None:
    """CheckpointError naming the differing keys if two model sections (config.model) differ.

    `defaults` (the model's default values, from its task) fills keys that one side lacks: a key
    added to config.model after a checkpoint was written means its default value."""
    defaults = _normalised(defaults)
    saved = {**defaults, **_normalised(saved_model)}
    current = {**defaults, **_normalised(model)}
    if saved != current:
        keys = sorted(k for k in set(saved) | set(current) if saved.get(k) != current.get(k))
        detail = ", ".join(f"model.{k}: saved {saved.get(k)!r} vs {current.get(k)!r}" for k in keys)
        raise CheckpointError(
            f"{where}: holds a checkpoint of a different model ({detail}); use another workdir "
            "or the saved config"
        )


class Checkpointer:
    """CheckpointManager over workdir/checkpoints: async saves, keep the newest `keep`."""

    def __init__(self, workdir, *, keep: int = 3, async_save: bool = True):
        self.directory = pathlib.Path(workdir).absolute() / CHECKPOINT_DIR
        options = ocp.CheckpointManagerOptions(
            max_to_keep=keep, create=True, enable_async_checkpointing=async_save,
            cleanup_tmp_directories=True,
        )
        self.manager = ocp.CheckpointManager(self.directory, options=options)

    def latest_step(self) -> int | None:
        return self.manager.latest_step()

    def save(self, step: int, state, data_state: dict | None) -> None:
        args = ocp.args.Composite(**{
            _STATE: ocp.args.StandardSave(state),
            _DATA: ocp.args.JsonSave(data_state or {}),
        })
        # A full disk surfaces here or in wait(), often from the save thread of an earlier
        # step: named as the checkpoints folder, not a temporary step folder.
        with write_faults.translating(self.directory):
            self.manager.save(int(step), args=args, force=True)

    def restore(self, step: int, abstract_state):
        """(state, data_state) of `step`, arrays laid out as `abstract_state` says."""
        args = ocp.args.Composite(**{
            _STATE: ocp.args.StandardRestore(abstract_state),
            _DATA: ocp.args.JsonRestore(),
        })
        try:
            restored = self.manager.restore(int(step), args=args)
        except Exception as err:  # orbax/tensorstore raise many types; all mean the same here
            raise self._unreadable(step, err) from err
        return restored[_STATE], dict(restored[_DATA] or {})

    def _unreadable(self, step: int, err: Exception) -> CheckpointError:
        return CheckpointError(
            f"{self.directory / str(step)}: checkpoint is incomplete, corrupt or of another "
            f"model ({type(err).__name__}: {(str(err).splitlines() or [''])[0][:200]}); delete "
            "this step directory to resume from an earlier one")

    def abstract_state(self, step: int, sharding):
        """The saved state of `step` as ShapeDtypeStructs placed by `sharding`, read from the
        checkpoint's own metadata (plain dicts and lists, whatever the saving task's types)."""
        try:
            path = self.directory / str(step) / _STATE
            tree = ocp.StandardCheckpointHandler().metadata(path).tree
        except Exception as err:  # orbax raises many types; all mean the same here
            raise self._unreadable(step, err) from err
        return jax.tree.map(lambda m: jax.ShapeDtypeStruct(m.shape, m.dtype, sharding=sharding),
                            tree)

    def wait(self) -> None:
        with write_faults.translating(self.directory):
            self.manager.wait_until_finished()

    def close(self) -> None:
        try:
            self.wait()
        finally:
            self.manager.close()


def restore_params(workdir, *, sharding=None, step: int | None = None):
    """(params, saved config) of the latest checkpoint in `workdir` (or of `step`, one that is
    kept), placed by `sharding` (default: the first local device), so it loads on any number of
    devices.

    The checkpoint's own metadata gives the shapes, so this restores any task's state without
    knowing it; to check the model first, use drjax.loading.require_same_model.
    """
    workdir = pathlib.Path(workdir)
    saved = read_config(workdir)
    checkpointer = Checkpointer(workdir, async_save=False)
    try:
        kept = checkpointer.manager.all_steps()
        if step is None:
            step = checkpointer.latest_step()
            if step is None:
                raise CheckpointError(f"{checkpointer.directory}: no complete checkpoint found")
        elif int(step) not in kept:
            raise CheckpointError(f"{checkpointer.directory}: no checkpoint of step {step} "
                                  f"(kept: {sorted(kept)})")
        sharding = sharding or jax.sharding.SingleDeviceSharding(jax.local_devices()[0])
        state, _ = checkpointer.restore(step, checkpointer.abstract_state(step, sharding))
    finally:
        checkpointer.close()
    if not isinstance(state, dict) or "params" not in state:
        raise CheckpointError(f"{checkpointer.directory / str(step)}: holds no train state params")
    return state["params"], saved


def kept_steps(workdir) -> list[int]:
    """The steps of the complete checkpoints kept in `workdir`, oldest first."""
    checkpointer = Checkpointer(workdir, async_save=False)
    try:
        return sorted(int(s) for s in checkpointer.manager.all_steps())
    finally:
        checkpointer.close()


def chosen_step(workdir, step: int | None = None) -> int:
    """`step` when `workdir` keeps a complete checkpoint of it, else (None) its latest step.

    InputError naming `workdir` and the kept steps when none of `step` is kept (what a
    `--step` flag reports); CheckpointError when it keeps no checkpoint at all."""
    kept = kept_steps(workdir)
    if step is None:
        if not kept:
            raise CheckpointError(f"{pathlib.Path(workdir).absolute() / CHECKPOINT_DIR}: no "
                                  "complete checkpoint found")
        return kept[-1]
    if int(step) not in kept:
        raise InputError(f"no checkpoint of step {int(step)} in this training workdir (steps "
                         f"kept: {', '.join(map(str, kept)) or 'none'})", workdir)
    return int(step)


def latest_step(workdir) -> int | None:
    """The step of the latest complete checkpoint in `workdir` (None: none yet)."""
    checkpointer = Checkpointer(workdir, async_save=False)
    try:
        return checkpointer.latest_step()
    finally:
        checkpointer.close()
