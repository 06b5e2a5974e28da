"""The grain training pipeline and example iteration over a prepared data set."""

import json

import numpy as np
import pytest

from drjax.data import pipeline
from drjax.data.prepare import prepare_dataset
from drjax.errors import ConfigError, InputError


@pytest.fixture(scope="module")
def data_dir(tmp_path_factory):
    return prepare_dataset(
        "synthetic",
        data_dir=tmp_path_factory.mktemp("pipe") / "ds",
        num_examples=10,
        height=40,
        width=80,
        focal=100.0,
        backbone_options={"num_disparities": 16},
        num_folds=3,
        test_fraction=0.2,
        workers=2,
        seed=1,
    )


def _batches(iterator, count):
    return [next(iterator) for _ in range(count)]


def test_dataset_info_and_folds(data_dir):
    info = pipeline.dataset_info(data_dir)
    assert info["splits"] == {"train": 8, "test": 2} and info["num_folds"] == 3
    train = list(pipeline.iterate_examples(data_dir, split="train"))
    by_fold = {
        f: [e["id"] for e in pipeline.iterate_examples(data_dir, split="train", folds=[f])]
        for f in range(3)
    }
    assert sorted(sum(by_fold.values(), [])) == sorted(e["id"] for e in train)
    assert [len(v) for v in by_fold.values()] == [3, 3, 2]
    assert all(
        e["fold"] == f
        for f in range(3)
        for e in pipeline.iterate_examples(data_dir, split="train", folds=[f])
    )
    with pytest.raises(ConfigError, match="split must be"):
        next(pipeline.iterate_examples(data_dir, split="validation"))


def test_train_batches_have_the_contract_shapes(data_dir):
    iterator = pipeline.make_train_iterator(
        data_dir, batch_size=3, crop_size=(32, 48), seed=0, process_index=0, process_count=1
    )
    batch = next(iterator)
    assert batch["left"].shape == batch["right"].shape == (3, 32, 48, 3)
    for key in ("disparity_backbone", "backbone_valid", "disparity_gt", "depth_gt", "valid"):
        assert batch[key].shape == (3, 32, 48) and batch[key].dtype == np.float32, key
    for key in ("focal", "baseline", "doffs", "max_disparity"):
        assert batch[key].shape == (3,) and batch[key].dtype == np.float32, key
    assert 0.0 <= batch["left"].min() and batch["left"].max() <= 1.0
    np.testing.assert_allclose(batch["focal"], 100.0)
    assert batch["disparity_backbone"].min() >= 0.5


def test_crops_keep_views_and_ground_truth_aligned(data_dir):
    """Without augmentation a crop is a window of the stored example at the same place in
    every map (so disparities stay valid): find it back in the full examples."""
    full = {e["id"]: e for e in pipeline.iterate_examples(data_dir, split="train")}
    iterator = pipeline.make_train_iterator(
        data_dir,
        batch_size=1,
        crop_size=(16, 24),
        seed=5,
        process_index=0,
        process_count=1,
        augment=False,
    )
    for batch in _batches(iterator, 4):
        left = np.rint(batch["left"][0] * 255).astype(np.uint8)
        found = False
        for ex in full.values():
            h, w = 16, 24
            for y in range(ex["left"].shape[0] - h + 1):
                for x in range(ex["left"].shape[1] - w + 1):
                    if np.array_equal(ex["left"][y : y + h, x : x + w], left):
                        np.testing.assert_array_equal(
                            ex["right"][y : y + h, x : x + w],
                            np.rint(batch["right"][0] * 255).astype(np.uint8),
                        )
                        np.testing.assert_array_equal(
                            ex["disparity_gt"][y : y + h, x : x + w], batch["disparity_gt"][0]
                        )
                        found = True
                        break
                if found:
                    break
            if found:
                break
        assert found


def test_resuming_from_a_saved_state_gives_the_same_batches(data_dir):
    def make():
        return pipeline.make_train_iterator(
            data_dir, batch_size=2, crop_size=(24, 40), seed=7, process_index=0, process_count=1
        )

    reference = make()
    _batches(reference, 5)  # past the first epoch (8 examples = 4 batches)
    state = json.loads(json.dumps(reference.get_state()))  # JSON-serialisable
    expected = _batches(reference, 6)
    resumed = make()
    resumed.set_state(state)
    for a, b in zip(expected, _batches(resumed, 6), strict=True):
        for key in a:
            np.testing.assert_array_equal(a[key], b[key], err_msg=key)
    # A different seed gives different batches.
    other = pipeline.make_train_iterator(
        data_dir, batch_size=2, crop_size=(24, 40), seed=8, process_index=0, process_count=1
    )
    assert not np.array_equal(next(other)["left"], _batches(make(), 1)[0]["left"])


def test_processes_read_disjoint_slices(data_dir):
    def ids_of(index):
        iterator = pipeline.make_train_iterator(
            data_dir,
            batch_size=1,
            crop_size=(40, 80),
            seed=0,
            process_index=index,
            process_count=2,
            num_epochs=1,
            augment=False,
        )
        return {round(float(b["disparity_gt"][0].sum()), 2) for b in iterator}

    first, second = ids_of(0), ids_of(1)
    assert len(first) == len(second) == 4 and not first & second


def test_bad_requests_are_refused(data_dir, tmp_path):
    with pytest.raises(ConfigError, match="crop 64x64 is larger than example"):
        next(
            pipeline.make_train_iterator(
                data_dir, batch_size=1, crop_size=(64, 64), seed=0, process_index=0, process_count=1
            )
        )
    with pytest.raises(InputError, match="not a prepared data set"):
        pipeline.dataset_info(tmp_path)
    with pytest.raises(InputError, match="no examples for process 5 of 20"):
        pipeline.make_train_iterator(
            data_dir,
            batch_size=1,
            crop_size=(8, 8),
            seed=0,
            process_index=5,
            process_count=20,
            split="test",
        )



def test_the_training_pipeline_opens_its_source_in_the_thread_that_builds_it(
        data_dir, monkeypatch):
    """Opened first from grain's prefetch threads, the TFDS source's first import can deadlock
    (a training once hung there for good): it is opened before they start."""
    import threading

    opened_in = []
    real = pipeline._data_source

    def recording(*args, **kwargs):
        opened_in.append(threading.current_thread())
        return real(*args, **kwargs)

    monkeypatch.setattr(pipeline, "_data_source", recording)
    iterator = pipeline.make_train_iterator(
        data_dir, batch_size=2, crop_size=(32, 48), seed=0, process_index=0, process_count=1)
    for _ in range(3):
        next(iterator)
    assert opened_in and set(opened_in) == {threading.current_thread()}, opened_in
