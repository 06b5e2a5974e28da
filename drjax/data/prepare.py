"""`drjax prepare`: read a data set, run a backbone over it, write TFDS array_record shards.

The data set is built in a hidden temporary folder beside the target and renamed onto it at the
very end, so an interrupted run leaves nothing that reads as a data set (a data set is complete
exactly when its folder holds dataset_info.json); the next run removes the leftovers of dead
runs and starts again. Split and fold come from a hash of each example's id, so they do not
depend on the order files are listed or on the number of worker processes.
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import importlib.util
import json
import multiprocessing
import os
import pathlib
import shutil
import uuid
import zlib

import numpy as np
from tqdm import tqdm

from drjax import disk_space, folder_lock, write_faults
from drjax.backbones import run_backbone
from drjax.data import pipeline, records
from drjax.data.formats import atomic_write_bytes, encode_png, opencv_single_threaded
from drjax.data.readers import open_reader
from drjax.errors import ConfigError, InputError

DATASET_NAME = "drjax_stereo"
DATASET_VERSION = "1.0.0"
COMPLETE_MARKER = "dataset_info.json"


def id_hash(example_id: str) -> int:
    """A stable 64-bit hash of an example id (sha256; not Python's salted hash)."""
    return int.from_bytes(hashlib.sha256(example_id.encode("utf-8")).digest()[:8], "big")


def assign_splits(ids, *, num_folds: int, test_fraction: float) -> dict[str, tuple[str, int]]:
    """{id: (split, fold)}: ids ordered by hash; the first round(n * test_fraction) are "test"
    (at least one when test_fraction > 0 and n >= 2); folds go round-robin in hash order within
    each split, so every fold gets its share even of a handful of scenes."""
    ordered = sorted(ids, key=lambda i: (id_hash(i), i))
    count = len(ordered)
    n_test = int(round(count * test_fraction))
    if test_fraction > 0 and count >= 2:
        n_test = min(max(n_test, 1), count - 1)
    result = {}
    for position, example_id in enumerate(ordered):
        if position < n_test:
            result[example_id] = ("test", position % num_folds)
        else:
            result[example_id] = ("train", (position - n_test) % num_folds)
    return result


# --- the target folder ------------------------------------------------------------------------


def _check_target(target: pathlib.Path, overwrite: bool) -> None:
    if target.exists() and not target.is_dir():
        raise InputError("exists and is not a folder", target)
    if (target / COMPLETE_MARKER).exists():
        if not overwrite:
            raise InputError(
                "already holds a prepared data set (pass --overwrite to replace it)", target
            )
    elif target.exists() and any(target.iterdir()):
        raise InputError(
            "folder is not empty and is not a prepared data set; refusing to write into it", target
        )
    parent = target.parent
    parent.mkdir(parents=True, exist_ok=True)
    if not os.access(parent, os.W_OK):
        raise InputError("folder is not writable", parent)


def _temp_prefix(target: pathlib.Path) -> str:
    return f".{target.name}.incomplete-"


def _remove_dead_leftovers(target: pathlib.Path) -> None:
    """Deletes temporary folders of earlier runs on this target whose process has died."""
    for path in target.parent.glob(_temp_prefix(target) + "*"):
        try:
            pid = int(path.name[len(_temp_prefix(target)) :].split("-")[0])
            os.kill(pid, 0)
            alive = pid != os.getpid()
        except (ValueError, ProcessLookupError):
            alive = False
        except PermissionError:
            alive = True
        if not alive:
            shutil.rmtree(path, ignore_errors=True)


def _install(built: pathlib.Path, target: pathlib.Path) -> None:
    """Moves the finished data set onto `target` (renames only; the old one goes last)."""
    old = None
    if target.exists():
        if any(target.iterdir()):
            old = target.parent / f"{_temp_prefix(target)}{os.getpid()}-old-{uuid.uuid4().hex[:6]}"
            os.replace(target, old)
        else:
            target.rmdir()
    os.replace(built, target)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


# --- the entry point --------------------------------------------------------------------------


def _prepare_dataset(
    source: str,
    *,
    data_dir,
    backbone="sgbm",
    root=None,
    backbone_dir=None,
    num_examples=None,
    height=None,
    width=None,
    seed: int = 0,
    num_folds: int = 5,
    test_fraction: float = 0.2,
    workers: int | None = None,
    overwrite: bool = False,
    backbone_options: dict | None = None,
    runner: str = "local",
    beam_options=None,
    on_summary=None,
    **options,
) -> pathlib.Path:
    """Builds the prepared data set of `source` in `data_dir` and returns its path.

    Args:
      source: one of drjax.data.readers.SOURCES.
      data_dir: the data set folder to create (it holds dataset_info.json when complete).
      backbone: "sgbm", "files", "learned", or a callable following the drjax.backbones
        protocol.
      root: the source's folder (all sources except synthetic).
      backbone_dir: the folder of disparity files for backbone "files".
      num_examples, height, width: size of a synthetic data set (also limits real ones to the
        first `num_examples` ids in hash order).
      seed: seed of the synthetic world.
      num_folds, test_fraction: the deterministic k-fold assignment and held-out share.
      workers: processes that read and run the backbone (default: all cores).
      overwrite: replace an existing prepared data set.
      backbone_options: keyword options of the backbone (e.g. num_disparities for sgbm,
        checkpoint for learned: a weights folder or training workdir; None = shipped weights).
      runner: "local" (a process pool) or "beam" (TFDS's Apache Beam path; extra drjax[beam]).
      beam_options: Beam pipeline flags (default: DirectRunner, `workers` processes).
      on_summary: called with one line saying what was matched (examples per split, and for
        backbone "files" the disparity files found) before any pair is processed.
      **options: the reader's options (e.g. focal, baseline, mask, left_glob, calib).
    """
    if runner not in ("local", "beam"):
        raise ConfigError(f"runner must be 'local' or 'beam', got {runner!r}")
    if int(num_folds) < 1:
        raise ConfigError(f"num_folds must be >= 1, got {num_folds}")
    if not 0.0 <= float(test_fraction) < 1.0:
        raise ConfigError(f"test_fraction must be in [0, 1), got {test_fraction}")
    target = pathlib.Path(data_dir).expanduser().absolute()
    _check_target(target, overwrite)
    _remove_dead_leftovers(target)

    reader = open_reader(
        source,
        root=root,
        num_examples=num_examples,
        height=height,
        width=width,
        seed=seed,
        **options,
    )
    if callable(backbone):
        backbone_spec, backbone_name = (
            backbone,
            getattr(backbone, "__name__", type(backbone).__name__),
        )
    else:
        backbone_spec, backbone_name = (
            (backbone, backbone_dir, dict(backbone_options or {})),
            backbone,
        )
    probe = records.build_backbone(backbone_spec)  # fail on bad options before any work
    ids = reader.ids()
    assignment = assign_splits(ids, num_folds=int(num_folds), test_fraction=float(test_fraction))
    if num_examples is not None and source != "synthetic":
        keep = sorted(ids, key=lambda i: (id_hash(i), i))[: int(num_examples)]
        assignment = {i: assignment[i] for i in keep}
    by_split = {"train": [], "test": []}
    for example_id in sorted(assignment):
        split, fold = assignment[example_id]
        by_split[split].append((example_id, fold))
    by_split = {k: v for k, v in by_split.items() if v}
    summary = _check_backbone_files(probe, reader, ids, sorted(assignment))
    if on_summary is not None:
        splits = ", ".join(f"{k} {len(v)}" for k, v in by_split.items())
        on_summary(f"{source}{'' if root is None else ' in ' + str(root)}: {len(assignment)} "
                   f"examples ({splits}; {int(num_folds)} folds){summary}")

    workers = max(1, min(int(workers or os.cpu_count() or 1), len(assignment)))
    if getattr(probe, "single_process", False):
        workers = 1  # a network backbone already uses every core; processes would fight
    metadata = {
        "source": source,
        "root": None if root is None else str(root),
        "backbone": backbone_name,
        "backbone_checkpoint": (None if callable(backbone) else
                                _jsonable_path((backbone_options or {}).get("checkpoint"))),
        # A content hash for network backbones: a checkpoint path or "shipped" names weights
        # that can change under it.
        "backbone_weights": getattr(probe, "fingerprint", None),
        "max_disparity": float(probe.max_disparity),
        "num_folds": int(num_folds),
        "test_fraction": float(test_fraction),
        "seed": int(seed),
        # The synthetic world's scene options (world, sky, ...): the scenes are those options
        # and the seed; None for other sources.
        "scene_options": dict(reader.scene_options) if source == "synthetic" else None,
        "world": reader.config().world if source == "synthetic" else None,
        "num_examples": len(assignment),
        "image_shape": None,
    }
    # Refuse now what the disk cannot hold, not after hours of backbone work.
    disk_space.require_free(target.parent, estimated_bytes(reader, sorted(assignment)),
                            f"the prepared data set ({len(assignment)} examples)")
    temp = target.parent / f"{_temp_prefix(target)}{os.getpid()}-{uuid.uuid4().hex[:6]}"
    temp.mkdir()
    try:
        if runner == "beam":
            from drjax.data.beam import build_with_beam  # TFDS's Beam path: the optional extra

            built = build_with_beam(
                temp,
                reader,
                backbone_spec,
                by_split,
                metadata,
                workers=workers,
                beam_options=beam_options,
            )
        else:
            built = _build(temp, reader, backbone_spec, by_split, metadata, workers)
        _finish(built, metadata)
        _install(built, target)
    finally:
        shutil.rmtree(temp, ignore_errors=True)
    return target


@functools.wraps(_prepare_dataset)
def prepare_dataset(source: str, *, data_dir, **options) -> pathlib.Path:
    # One writer per data set: the lock sits beside the target (`.NAME.drjax.lock`), since the
    # target folder itself is replaced by a rename at the end.
    target = pathlib.Path(data_dir).expanduser().absolute()
    with folder_lock.hold(target.parent, "drjax prepare", name=f".{target.name}.drjax.lock",
                          subject=target), \
            write_faults.translating(target, only=write_faults.DISK_ERRNOS, rename=True):
        return _prepare_dataset(source, data_dir=data_dir, **options)


# Bytes of a prepared data set beyond its examples (dataset_info, features, index, metadata).
DATASET_OVERHEAD = 64 * 1024


def estimated_bytes(reader, ids, *, samples: int = 3) -> int:
    """Bytes the shards of `ids` will take: the encoded size of up to `samples` examples spread
    over them (PNG images, zlib maps as TFDS stores them; the backbone's disparity counted as
    raw float32, as a noisy map barely compresses), times the count, plus 10 % and
    DATASET_OVERHEAD. Reads `samples` examples; runs no backbone."""
    if not ids:
        return DATASET_OVERHEAD
    picked = sorted({ids[round(i * (len(ids) - 1) / max(samples - 1, 1))]
                     for i in range(min(samples, len(ids)))})
    import cv2

    # OpenCV's thread pool, once started here (the synthetic reader remaps), deadlocks the
    # worker processes forked next.
    threads = cv2.getNumThreads()
    cv2.setNumThreads(1)
    try:
        sizes = [_encoded_size(reader.load(example_id)) for example_id in picked]
    finally:
        cv2.setNumThreads(threads)
    return int(np.mean(sizes) * len(ids) * 1.1) + DATASET_OVERHEAD


def _encoded_size(example) -> int:
    blank = np.zeros(example.left.shape[:2], np.float32)
    maps = tuple(blank if m is None else m for m in (example.disparity_gt, example.depth_gt))
    masks = (blank if example.valid is None else example.valid, blank)  # + backbone_valid
    return (len(encode_png(example.left)) + len(encode_png(example.right)) + blank.size * 4
            + sum(len(zlib.compress(np.asarray(m, np.float32).tobytes())) for m in maps)
            + sum(len(zlib.compress(np.asarray(m, np.uint8).tobytes())) for m in masks) + 256)




def _check_backbone_files(probe, reader, all_ids, ids) -> str:
    """For a backbone reading files (`match`): pairs every example with its file and runs the
    first example, so a missing, extra or wrongly sized file stops the run before any work;
    returns the summary's backbone part ("" for other backbones)."""
    if not hasattr(probe, "match"):
        return ""
    matched = probe.match(ids, all_ids=all_ids)
    if ids:
        with opencv_single_threaded():
            run_backbone(probe, reader.load(ids[0]))
    kinds = {}
    for path in matched.values():
        kinds[path.suffix.lower()] = kinds.get(path.suffix.lower(), 0) + 1
    listed = ", ".join(f"{n} {suffix}" for suffix, n in sorted(kinds.items()))
    return (f"; backbone files: {len(matched)} disparity files matched in {probe.directory} "
            f"({listed or 'none'})")


def _jsonable_path(value):
    return None if value is None else str(pathlib.Path(value).expanduser().absolute())


def _memory_bytes() -> int | None:
    try:
        return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError, AttributeError):  # pragma: no cover - not a POSIX system
        return None


@contextlib.contextmanager
def _split_buffer_in_memory():
    """Lets TFDS's local writer hold a split of up to half the machine's memory in memory.

    Past its in-memory buffer (1 GB, about 1700 pairs of 192x384 with a backbone's disparity)
    TFDS spills a split to temporary files through TensorFlow, which drjax does not install;
    without TensorFlow the limit is raised, and a split that outgrows even that is an error that
    names the scalable path (`--runner beam`). With TensorFlow installed nothing changes."""
    from tensorflow_datasets.core import shuffle

    default = shuffle.MAX_MEM_BUFFER_SIZE
    if importlib.util.find_spec("tensorflow") is not None:
        yield default
        return
    limit = max(default, (_memory_bytes() or 0) // 2)
    shuffle.MAX_MEM_BUFFER_SIZE = limit
    try:
        yield limit
    except ModuleNotFoundError as err:
        if err.name != "tensorflow":
            raise
        raise InputError(
            f"drjax prepare: a split holds more than {limit / 2**30:.1f} GB, more than TFDS's "
            "local writer keeps in memory here (half of this machine's memory), and spilling "
            "it to disk needs TensorFlow; prepare it with --runner beam (pip install "
            "'drjax[beam]'), or fewer or smaller pairs per data set, or pip install "
            "tensorflow") from err
    finally:
        shuffle.MAX_MEM_BUFFER_SIZE = default


def _build(temp, reader, backbone_spec, by_split, metadata, workers) -> pathlib.Path:
    # tensorflow_datasets takes seconds to import; train imports this module for auto-prepare
    # and most runs never build, so TFDS (and the builder on it) load only here.
    import tensorflow_datasets as tfds

    from drjax.data.tfds_builder import DrjaxStereo

    tfds.disable_progress_bar()
    total = sum(len(v) for v in by_split.values())
    progress = tqdm(total=total, desc="drjax prepare", unit="pair", disable=None)
    pool = None
    if workers > 1:
        # Never fork: a forked worker can inherit a lock another thread held (tqdm's monitor,
        # TFDS's imports) and hang for good; a rerun after a SIGKILL hung so about 1 in 5
        # under load. forkserver's workers start from a clean process.
        context = multiprocessing.get_context("forkserver")
        pool = context.Pool(workers, initializer=records.init_worker,
                            initargs=(reader, backbone_spec))
        map_fn = lambda tasks: pool.imap(records.make_record, tasks, chunksize=1)  # noqa: E731
    else:
        records.init_worker(reader, backbone_spec)
        map_fn = lambda tasks: map(records.make_record, tasks)  # noqa: E731

    def split_factory(tasks):
        def generate():
            for record in map_fn(tasks):
                progress.update(1)
                yield record["id"], record

        return generate

    try:
        builder = DrjaxStereo(
            splits={name: split_factory(tasks) for name, tasks in by_split.items()},
            metadata=metadata,
            data_dir=str(temp),
            file_format="array_record",
        )
        with _split_buffer_in_memory():
            builder.download_and_prepare(
                download_dir=str(temp / "downloads"),
                download_config=tfds.download.DownloadConfig(try_download_gcs=False),
            )
    finally:
        progress.close()
        if pool is not None:
            pool.terminate()
            pool.join()
    return temp / DATASET_NAME / DATASET_VERSION


def _finish(built: pathlib.Path, metadata: dict) -> None:
    """Writes the id/fold index and the final metadata (TFDS saved it before the examples were
    made, so the image shape is only known now)."""
    if not (built / COMPLETE_MARKER).is_file():  # pragma: no cover - TFDS contract
        raise RuntimeError(f"TFDS did not write {built / COMPLETE_MARKER}")
    shapes = pipeline.write_index(built)
    metadata = dict(metadata, image_shape=list(next(iter(shapes))) if len(shapes) == 1 else None)
    atomic_write_bytes(built / "metadata.json", json.dumps(metadata).encode())
