"""The one trainer: a pure, jitted, sharded train step and the loop around it, for every task.

What is trained comes from `config.task` (drjax.tasks): the DR refiner ("refiner", the default)
or the learned stereo backbone ("backbone"); a task supplies the model, its loss and its held-out
scores, and everything here is shared. `train_step(state, batch) -> (state, metrics)` is one pure
function; `make_train_step` binds the model, optimiser and objective and jits it over a
Mesh(("data",)) with the state donated. The loop
(`train_and_evaluate`) adds the input pipeline, Orbax checkpoints that resume exactly (state, rng
and input position), metrics files, a progress bar and the held-out evaluation at the end.
"""

from __future__ import annotations

import functools
import json
import pathlib
from typing import Any

import flax.struct
import jax
import jax.numpy as jnp
import numpy as np
import optax
from jax.experimental import multihost_utils
from ml_collections import ConfigDict
from tqdm import tqdm

from drjax import checkpoints, disk_space, distributed, folder_lock, lineage, loading, tasks
from drjax.atomic_files import atomic_write
from drjax.data import pipeline, prepare
from drjax.errors import DrjaxError, InputError
from drjax.metrics_writer import JSONL_NAME, MetricsWriter
from drjax.optim import learning_rate_schedule, make_optimizer

FINAL_METRICS_NAME = "final_metrics.json"
# Bytes of an Orbax checkpoint beyond its arrays (metadata, manifests, the iterator position:
# about 150 KB of small files for the smoke config's 75 KB state).
CHECKPOINT_OVERHEAD = 160 * 1024
PRNG_IMPL = "rbg"
# The config.train keys the compiled step depends on (logging or checkpoint keys do not).
OPTIMIZER_KEYS = ("steps", "warmup_steps", "learning_rate", "end_learning_rate_factor",
                  "weight_decay", "grad_clip_norm")


class TrainState(flax.struct.PyTreeNode):
    """Everything a resumed run needs besides the input position: step, params, optimiser, rng."""

    step: jax.Array
    params: Any
    opt_state: Any
    rng: jax.Array  # raw uint32 key data, so Orbax stores it as a plain array


def build_model(config):
    """The model `config` trains: its task's model from config.model. A bare model section
    (config.model itself, as before tasks existed) builds the refiner."""
    if "model" not in config:
        return tasks.get_task(tasks.DEFAULT_TASK).build_model(config)
    return tasks.get_task(config).build_model(config.model)


def example_batch(config, batch_size: int = 1) -> dict:
    """Zeros shaped like a training batch of `config`'s task (for init and shape inference)."""
    return tasks.get_task(config).example_batch(config.data.crop_size, batch_size)


def init_train_state(model, optimizer, *, seed: int, batch, task: str = tasks.DEFAULT_TASK
                     ) -> TrainState:
    """A fresh TrainState (pure): params from `seed`, zero optimiser moments, step 0."""
    # "rbg" keys (XLA's RngBitGenerator): deterministic for a given program and several times
    # faster to compile on CPU than threefry, which dominated start-up of small runs.
    init_key, state_key = jax.random.split(jax.random.key(seed, impl=PRNG_IMPL))
    params = tasks.get_task(task).init_params(model, init_key, batch)
    return TrainState(
        step=jnp.zeros((), jnp.int32), params=params, opt_state=optimizer.init(params),
        rng=jax.random.key_data(state_key),
    )


def train_step(state: TrainState, batch, *, model, optimizer, objective):
    """One optimiser step on `batch` (arrays (B, H, W[, 3]) as make_train_iterator yields them).

    `objective(model, params, batch, rng) -> (loss, scores)` is the task's loss (e.g.
    drjax.tasks.refiner.Objective); rng is this step's key (dropout, augmentation).

    Returns:
      (new state, metrics): the objective's scores on this batch (refiner: "loss",
      "depth_error" (m), "epe" (px)), plus "grad_norm".
    """
    step_rng = jax.random.fold_in(jax.random.wrap_key_data(state.rng, impl=PRNG_IMPL), state.step)

    def loss_fn(params):
        return objective(model, params, batch, step_rng)

    grads, scores = jax.grad(loss_fn, has_aux=True)(state.params)
    updates, opt_state = optimizer.update(grads, state.opt_state, state.params)
    params = optax.apply_updates(state.params, updates)
    new_state = state.replace(step=state.step + 1, params=params, opt_state=opt_state)
    return new_state, dict(scores, grad_norm=optax.tree.norm(grads))


def make_train_step(model, optimizer, *, objective, mesh, state_sharding):
    """`train_step` jitted over `mesh`: batch split on "data", state as `state_sharding`
    (replicated), the input state donated."""
    step = functools.partial(train_step, model=model, optimizer=optimizer, objective=objective)
    return jax.jit(
        step,
        in_shardings=(state_sharding, distributed.data_sharding(mesh)),
        out_shardings=(state_sharding, distributed.replicated_sharding(mesh)),
        donate_argnums=0,
    )


def compiled_train_step(config, mesh):
    """(jitted train step, its optimiser) for `config` on `mesh`, shared by every run in this
    process with the same model and optimiser settings."""
    optimizer_settings = json.dumps({k: config.train[k] for k in OPTIMIZER_KEYS})
    objective = tasks.get_task(config).make_objective(config)
    return _cached_train_step(build_model(config), optimizer_settings, objective, mesh)


@functools.lru_cache(maxsize=8)
def _cached_train_step(model, optimizer_settings: str, objective, mesh):
    """One jitted step per (model, optimiser settings, objective, mesh): k-fold runs and
    repeated runs in one process reuse the compiled program instead of compiling it again."""
    optimizer = make_optimizer(ConfigDict(json.loads(optimizer_settings)))
    step = make_train_step(model, optimizer, objective=objective, mesh=mesh,
                           state_sharding=distributed.replicated_sharding(mesh))
    return step, optimizer


def abstract_train_state(config, *, sharding):
    """ShapeDtypeStructs of `config`'s TrainState, each placed by `sharding` (for restores)."""
    model, optimizer = build_model(config), make_optimizer(config.train)
    init = functools.partial(init_train_state, model, optimizer, seed=0,
                             batch=example_batch(config), task=tasks.task_name(config))
    shapes = jax.eval_shape(init)
    return jax.tree.map(lambda s: jax.ShapeDtypeStruct(s.shape, s.dtype, sharding=sharding), shapes)


def create_sharded_state(model, optimizer, config, mesh) -> TrainState:
    """Init through eval_shape, then jit(init, out_shardings=replicated) on the mesh."""
    init = _cached_init(model, optimizer, tuple(int(v) for v in config.data.crop_size), mesh,
                        tasks.task_name(config))
    return init(np.int32(config.seed))


@functools.lru_cache(maxsize=8)
def _cached_init(model, optimizer, crop_size, mesh, task):
    batch = tasks.get_task(task).example_batch(crop_size)

    def init(seed):
        return init_train_state(model, optimizer, seed=seed, batch=batch, task=task)

    shapes = jax.eval_shape(init, np.int32(0))
    shardings = jax.tree.map(lambda _: distributed.replicated_sharding(mesh), shapes)
    return jax.jit(init, out_shardings=shardings)


def _atomic_write_json(path: pathlib.Path, payload) -> None:
    atomic_write(path, json.dumps(payload, indent=2, sort_keys=True))


def _truncate_metrics_log(workdir: pathlib.Path, last_step: int) -> None:
    """Keeps only the records up to `last_step` in workdir/metrics.jsonl."""
    path = workdir / JSONL_NAME
    if not path.is_file():
        return
    lines = path.read_text(encoding="utf-8").splitlines()
    kept = [line for line in lines if _record_step(line) is not None
            and _record_step(line) <= last_step]
    atomic_write(path, "".join(line + "\n" for line in kept))


def _record_step(line: str) -> int | None:
    """The step of one metrics.jsonl line; None for a blank or cut-off line (a full disk can
    stop a run mid-line on file systems that keep part of a write)."""
    try:
        return int(json.loads(line).get("step", 0)) if line.strip() else None
    except (ValueError, AttributeError):
        return None


def _require_batch_keys(batch, config, data_dir) -> None:
    needed = tasks.get_task(config).required_batch_keys(config)
    missing = sorted(needed - set(batch))
    if missing:
        raise InputError(f"data set lacks features {missing} that config needs", data_dir)


def _host_params(params):
    """Replicated params as numpy (works when they span processes)."""
    return jax.tree.map(lambda x: np.asarray(x.addressable_data(0)), params)


def train_and_evaluate(config, workdir, *, train_iterator=None, eval_examples=None) -> dict:
    # One writer per workdir: a second run on it is refused at once (drjax.folder_lock).
    with folder_lock.hold(workdir, "drjax train", enabled=jax.process_index() == 0):
        return _train_and_evaluate(config, workdir, train_iterator=train_iterator,
                                   eval_examples=eval_examples)


def _train_and_evaluate(config, workdir, *, train_iterator=None, eval_examples=None) -> dict:
    """Trains `config` in `workdir` (resuming its latest checkpoint), then scores held-out data.

    Args:
      config: an ml_collections.ConfigDict (configs/default.py lists the keys).
      workdir: directory for config.json, checkpoints/, metrics.jsonl, tensorboard/.
      train_iterator: optional iterator of local batches with get_state()/set_state(); default
        drjax.data.pipeline.make_train_iterator over config.data.dir.
      eval_examples: optional callable returning an iterable of held-out examples; default
        drjax.data.pipeline.iterate_examples(split=config.eval.split).

    Returns:
      dict of final metrics: the held-out "heldout/..." scores (refined and "_backbone") and
      the last training step's "train/..." metrics.
    """
    workdir = pathlib.Path(workdir)
    task = tasks.get_task(config)
    model = build_model(config)
    # Weights the task reads itself ("shipped" or a weights folder); None = a training workdir.
    weights = (task.pretrained_params(config.train.init_from, config.model)
               if config.train.init_from else None)
    if config.train.init_from and weights is None:  # refuse a mismatched model before any work
        loading.require_same_model(checkpoints.read_config(config.train.init_from), config,
                                       where=str(config.train.init_from))
    mesh = distributed.make_mesh()
    local_batch = distributed.local_batch_size(
        int(config.train.batch_size), device_count=jax.device_count(),
        process_count=jax.process_count(),
    )
    is_chief = jax.process_index() == 0
    data_dir = _resolve_data_dir(config, workdir) if train_iterator is None else None
    if train_iterator is None:
        train_iterator = pipeline.make_train_iterator(
            data_dir, batch_size=local_batch, crop_size=tuple(config.data.crop_size),
            seed=int(config.seed), split=config.data.train_split,
            folds=tuple(config.data.folds) or None,
        )

    checkpointer = checkpoints.Checkpointer(workdir, keep=int(config.train.keep_checkpoints))
    try:
        latest = checkpointer.latest_step()
        if latest is not None:
            loading.require_same_model(checkpoints.read_config(workdir), config,
                                           where=str(workdir))
        if is_chief:
            checkpoints.write_config(workdir, config)
            recorded_data = data_dir or config.data.dir
            if recorded_data and tasks.task_name(config) == "refiner":
                checkpoints.write_backbone_record(workdir, recorded_data)
            # Records logged after the checkpoint we restart from would appear twice.
            _truncate_metrics_log(workdir, latest or 0)
            if latest is None:
                lineage.record_start(workdir, config.train.init_from and
                                     task.init_manifest(config.train.init_from))
        state_sharding = distributed.replicated_sharding(mesh)
        step_fn, step_fn_optimizer = compiled_train_step(config, mesh)
        if latest is not None:
            abstract = abstract_train_state(config, sharding=state_sharding)
            state, data_state = checkpointer.restore(latest, abstract)
            if data_state:
                train_iterator.set_state(data_state)
        else:
            state = create_sharded_state(model, step_fn_optimizer, config, mesh)
            if weights is not None:
                state = state.replace(params=jax.device_put(weights, state_sharding))
            elif config.train.init_from:
                params, _ = checkpoints.restore_params(  # its model checked above
                    config.train.init_from, sharding=state_sharding)
                state = state.replace(params=params)

        if is_chief and (latest or 0) < int(config.train.steps):
            # Fail now, not at the first save after an epoch of work.
            disk_space.require_free(
                checkpointer.directory,
                2 * (disk_space.tree_bytes(state) + CHECKPOINT_OVERHEAD), "two checkpoints")
        state, train_scores = _run_steps(
            state, step_fn, train_iterator, checkpointer, config, workdir=workdir,
            data_dir=data_dir, mesh=mesh, is_chief=is_chief)
        checkpointer.wait()
    finally:
        checkpointer.close()

    result = {f"train/{k}": v for k, v in train_scores.items()}
    if int(config.eval.max_examples) > 0 and (eval_examples is not None or data_dir):
        if eval_examples is None:
            eval_examples = functools.partial(pipeline.iterate_examples, data_dir,
                                              split=config.eval.split)
        heldout = task.evaluate_heldout(model, _host_params(state.params), eval_examples(),
                                        config)
        result.update({f"heldout/{k}": v for k, v in heldout.items()})
    result["step"] = int(jax.device_get(state.step.addressable_data(0)))
    if is_chief:
        with MetricsWriter(workdir) as writer:
            writer.write(result["step"],
                         {k: v for k, v in result.items() if k.startswith("heldout/")})
        _atomic_write_json(workdir / FINAL_METRICS_NAME, result)
    return result


def _resolve_data_dir(config, workdir: pathlib.Path) -> str:
    """config.data.dir, or a synthetic data set prepared once inside the workdir."""
    if config.data.dir:
        path = pathlib.Path(config.data.dir)
        if not path.exists():
            raise InputError("prepared data set not found (run `drjax prepare` first)", path)
        return str(path)
    target = workdir / "data"
    spec = config.data.auto_prepare
    if jax.process_index() == 0 and not (target / "dataset_info.json").exists():
        prepared = prepare.prepare_dataset(
            spec.source, data_dir=target, backbone=spec.backbone,
            num_examples=int(spec.num_examples), height=int(spec.height), width=int(spec.width),
            seed=int(config.seed),
        )
        target = pathlib.Path(prepared)
    if jax.process_count() > 1:
        multihost_utils.sync_global_devices("drjax auto-prepare")
    return str(target)


def _run_steps(state, step_fn, iterator, checkpointer, config, *, workdir, data_dir, mesh,
               is_chief):
    steps, every = int(config.train.steps), int(config.train.checkpoint_every)
    log_every = max(1, int(config.train.log_every))
    schedule = learning_rate_schedule(config.train)
    start = int(jax.device_get(state.step.addressable_data(0)))
    scores: dict = {}
    batch_keys = tasks.get_task(config).BATCH_KEYS
    bar = tqdm(total=steps, initial=start, unit="step", desc="train", dynamic_ncols=True,
               disable=None if is_chief else True)
    with MetricsWriter(workdir, enabled=is_chief) as writer, bar:
        for step in range(start + 1, steps + 1):
            try:
                local = next(iterator)
            except StopIteration:
                raise InputError(f"training data ran out at step {step}", data_dir) from None
            if step == start + 1:
                _require_batch_keys(local, config, data_dir)
            batch = distributed.global_batch(
                {k: local[k] for k in batch_keys if k in local}, mesh)
            state, metrics = step_fn(state, batch)
            metrics = {k: float(v) for k, v in jax.device_get(metrics).items()}
            if not np.isfinite(metrics["loss"]):
                raise DrjaxError(
                    f"non-finite loss ({metrics['loss']}) at step {step}; training stopped "
                    f"(last checkpoint: step {checkpointer.latest_step()}); try a lower "
                    "config.train.learning_rate"
                )
            scores = metrics
            if step % log_every == 0 or step == steps:
                metrics["learning_rate"] = float(schedule(step - 1))
                writer.write(step, {f"train/{k}": v for k, v in metrics.items()})
                bar.set_postfix(loss=f"{metrics['loss']:.4f}", refresh=False)
            if step % every == 0 or step == steps:
                checkpointer.save(step, state, iterator.get_state())
            bar.update(1)
    return state, scores


__all__ = [
    "FINAL_METRICS_NAME", "TrainState", "abstract_train_state", "build_model",
    "compiled_train_step",
    "create_sharded_state",
    "example_batch", "init_train_state", "learning_rate_schedule", "make_train_step",
    "train_and_evaluate", "train_step", "DrjaxError",
]


train_and_evaluate.__doc__ = _train_and_evaluate.__doc__
