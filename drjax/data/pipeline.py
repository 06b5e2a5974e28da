"""Reading a prepared data set: its description, full-size examples, and training batches.

Training batches come from grain over the TFDS array_record data source: each process takes
its own slice of the examples (`[process_index::process_count]`), then a seeded shuffle that
changes every epoch, random crops and a stereo-safe photometric jitter (the same for both views
up to a small per-view gain, no horizontal flip: flipping would need the views swapped and a
right-view disparity), batched as numpy arrays. The iterator's `get_state()` is a JSON-able
dict; `set_state()` on a fresh iterator continues with exactly the batches that would have
followed.
"""

from __future__ import annotations

import json
import pathlib
import threading
from collections.abc import Iterator

import jax
import numpy as np

from drjax.data.formats import atomic_write_bytes
from drjax.errors import ConfigError, InputError

INDEX_FILE = "drjax_index.json"
SPLITS = ("train", "test")
_MAP_KEYS = ("disparity_backbone", "backbone_valid", "disparity_gt", "depth_gt", "valid")
_SCALAR_KEYS = ("focal", "baseline", "doffs", "max_disparity")


def _dataset_dir(data_dir) -> pathlib.Path:
    path = pathlib.Path(data_dir)
    if not (path / "dataset_info.json").is_file():
        raise InputError(
            "not a prepared data set (no dataset_info.json; run `drjax prepare`, or an earlier "
            "prepare was interrupted)",
            path,
        )
    return path


def _read_json(path: pathlib.Path):
    try:
        return json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as err:
        raise InputError(f"cannot read ({err})", path) from None


def dataset_info(data_dir) -> dict:
    """What a prepared data set holds: {"splits": {name: size}, "num_folds", "source",
    "backbone", "image_shape" ([H, W] or None when sizes vary), "max_disparity", ...}."""
    path = _dataset_dir(data_dir)
    info = _read_json(path / "dataset_info.json")
    metadata = _read_json(path / "metadata.json") if (path / "metadata.json").is_file() else {}
    splits = {
        s["name"]: sum(int(n) for n in s.get("shardLengths", [])) for s in info.get("splits", [])
    }
    return {**metadata, "splits": splits, "path": str(path), "version": info.get("version")}


def _data_source(path: pathlib.Path, split: str, *, decode=None):
    """TFDS's random-access source of `split`; `decode`: the only features to decode (the
    others stay encoded bytes, so reading ids and folds does not decode every image)."""
    import tensorflow_datasets as tfds  # seconds to import: only when a data set is read

    builder = tfds.builder_from_directory(str(path))
    decoders = None if decode is None else {
        name: tfds.decode.SkipDecoding() for name in builder.info.features if name not in decode}
    return builder.as_data_source(split, decoders=decoders)


def _index(path: pathlib.Path, split: str) -> list[tuple[str, int]]:
    """(id, fold) of every record of `split` in storage order (from the index file if any)."""
    if (path / INDEX_FILE).is_file():
        return [tuple(x) for x in _read_json(path / INDEX_FILE)[split]]
    source = _data_source(path, split, decode=("id", "fold"))
    return [(_text(record["id"]), int(record["fold"])) for record in
            (source[i] for i in range(len(source)))]


def write_index(data_dir) -> set[tuple[int, int]]:
    """Writes the (id, fold) list of each split, so fold filtering needs no pass over the data;
    returns the set of image shapes (H, W) seen."""
    path = pathlib.Path(data_dir)
    index, shapes = {}, set()
    for split in _present_splits(path):
        source = _data_source(path, split, decode=("id", "fold", "disparity_gt"))
        index[split] = []
        for i in range(len(source)):
            record = source[i]
            index[split].append((_text(record["id"]), int(record["fold"])))
            shapes.add(tuple(np.shape(record["disparity_gt"])))
    atomic_write_bytes(path / INDEX_FILE, json.dumps(index).encode())
    return shapes


def _present_splits(path: pathlib.Path) -> list[str]:
    info = _read_json(path / "dataset_info.json")
    return [
        s["name"] for s in info.get("splits", []) if sum(int(n) for n in s.get("shardLengths", []))
    ]


def _selected_splits(path: pathlib.Path, split: str) -> list[str]:
    present = _present_splits(path)
    if split == "all":
        return present
    if split not in SPLITS:
        raise ConfigError(f"split must be 'train', 'test' or 'all', got {split!r}")
    if split not in present:
        raise InputError(f"the data set has no {split!r} examples (splits: {present})", path)
    return [split]


def _text(value) -> str:
    return value.decode("utf-8") if isinstance(value, bytes) else str(value)


def _to_numpy(record: dict) -> dict:
    example = {k: np.asarray(v) for k, v in record.items() if k != "id"}
    example["id"] = _text(record["id"])
    for key in _SCALAR_KEYS:
        example[key] = np.float32(example[key])
    example["fold"] = np.int64(example["fold"])
    return example


def _indices(path, split, folds) -> list[int]:
    keep = None if folds is None else {int(f) for f in folds}
    return [i for i, (_, fold) in enumerate(_index(path, split)) if keep is None or fold in keep]


def iterate_examples(data_dir, *, split: str = "test", folds=None) -> Iterator[dict]:
    """Full-size examples one at a time as numpy dicts (images uint8 (H, W, 3), maps (H, W),
    scalars, "id" str, "fold" int); split "train", "test" or "all"; folds: indices to keep."""
    path = _dataset_dir(data_dir)
    for name in _selected_splits(path, split):
        source = _data_source(path, name)
        for i in _indices(path, name, folds):
            yield _to_numpy(source[i])


class _Subset:
    """Random access to the chosen records of a TFDS data source, decoded to numpy.

    `open()` it in the thread that builds the pipeline: opened first from grain's prefetch
    threads, two of them importing TFDS at once can deadlock for good (Python 3.11's
    functools.cached_property holds one lock for all of etils' lazy modules while it imports,
    against the import lock of the module the other thread is importing)."""

    _opening = threading.Lock()  # one class-wide lock, for the same reason

    def __init__(self, path: pathlib.Path, split: str, indices: list[int]):
        self._path, self._split, self._indices = path, split, indices
        self._source = None

    def open(self) -> _Subset:
        if self._source is None:
            with self._opening:
                if self._source is None:
                    self._source = _data_source(self._path, self._split)
        return self

    def __len__(self):
        return len(self._indices)

    def __getitem__(self, index):
        return _to_numpy(self.open()._source[self._indices[index]])


def crop_and_augment(
    example: dict, rng: np.random.Generator, *, crop_size, augment: bool = True
) -> dict:
    """A random (h, w) crop of every map, the same window in both views, as float32 training
    inputs; with `augment`, brightness/contrast/gamma shared by both views and up to +-2 % gain
    difference between them. Disparity needs no change: both views are cut at the same columns.
    """
    height, width = example["left"].shape[:2]
    crop_h, crop_w = crop_size
    if crop_h > height or crop_w > width:
        raise ConfigError(
            f"crop {crop_h}x{crop_w} is larger than example {example['id']!r} ({height}x{width})"
        )
    y = int(rng.integers(0, height - crop_h + 1))
    x = int(rng.integers(0, width - crop_w + 1))
    window = (slice(y, y + crop_h), slice(x, x + crop_w))
    left = example["left"][window].astype(np.float32) / 255.0
    right = example["right"][window].astype(np.float32) / 255.0
    if augment:
        gamma = rng.uniform(0.8, 1.25)
        contrast = rng.uniform(0.8, 1.2)
        brightness = rng.uniform(-0.08, 0.08)
        gains = 1.0 + rng.uniform(-0.02, 0.02, size=2)

        def jitter(image, gain):
            image = image**gamma
            image = (image - 0.5) * contrast + 0.5 + brightness
            return np.clip(image * gain, 0.0, 1.0).astype(np.float32)

        left, right = jitter(left, gains[0]), jitter(right, gains[1])
    out = {"left": left, "right": right}
    for key in _MAP_KEYS:
        out[key] = example[key][window].astype(np.float32)
    for key in _SCALAR_KEYS:
        out[key] = np.float32(example[key])
    return out


def make_train_iterator(
    data_dir,
    *,
    batch_size: int,
    crop_size=(256, 512),
    seed: int,
    split: str = "train",
    folds=None,
    process_index: int | None = None,
    process_count: int | None = None,
    num_epochs: int | None = None,
    augment: bool = True,
):
    """An iterator of training batches (dicts of numpy arrays, see the module docstring):
    left/right (B, h, w, 3) float32 in [0, 1]; disparity_backbone, backbone_valid, disparity_gt,
    depth_gt, valid (B, h, w) float32; focal, baseline, doffs, max_disparity (B,) float32.
    It has get_state() / set_state(state) for exact resumption. num_epochs None = forever."""
    import grain  # as tensorflow_datasets: checkpoints and train import this module unread

    if batch_size < 1:
        raise ConfigError(f"batch_size must be >= 1, got {batch_size}")
    if process_index is None or process_count is None:
        process_index = jax.process_index() if process_index is None else process_index
        process_count = jax.process_count() if process_count is None else process_count
    path = _dataset_dir(data_dir)
    names = _selected_splits(path, split)
    if len(names) != 1:
        raise ConfigError("training reads one split: 'train' or 'test'")
    indices = _indices(path, names[0], folds)
    local = indices[process_index::process_count]
    if len(local) == 0:
        raise InputError(
            f"no examples for process {process_index} of {process_count} "
            f"(split {split!r}, folds {folds}, {len(indices)} examples in all)",
            path,
        )
    crop = tuple(int(c) for c in crop_size)
    dataset = (
        grain.MapDataset.source(_Subset(path, names[0], local).open())
        .shuffle(seed=int(seed) % 2**32)
        .random_map(
            lambda ex, rng: crop_and_augment(ex, rng, crop_size=crop, augment=augment),
            seed=(int(seed) + 1) % 2**32,
        )
        .repeat(num_epochs)
        .batch(int(batch_size), drop_remainder=True)
    )
    options = grain.ReadOptions(num_threads=2, prefetch_buffer_size=4)
    return iter(dataset.to_iter_dataset(read_options=options))
