"""`drjax prepare`: TFDS shards from nothing, deterministic splits, atomic and restartable."""

import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from _paths import MIDDLEBURY_V2  # noqa: E402

from drjax.cli import main
from drjax.data import pipeline
from drjax.data.prepare import assign_splits, prepare_dataset
from drjax.errors import InputError

TINY = dict(
    num_examples=6, height=48, width=96, focal=120.0, backbone_options={"num_disparities": 16}
)


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    return prepare_dataset(
        "synthetic",
        data_dir=tmp_path_factory.mktemp("p") / "tiny",
        seed=3,
        num_folds=3,
        test_fraction=0.34,
        workers=2,
        **TINY,
    )


def test_synthetic_data_set_from_nothing(tiny):
    info = pipeline.dataset_info(tiny)
    assert info["splits"] == {"train": 4, "test": 2}
    assert info["source"] == "synthetic" and info["backbone"] == "sgbm"
    assert info["image_shape"] == [48, 96] and info["max_disparity"] == 16.0
    examples = list(pipeline.iterate_examples(tiny, split="all"))
    assert sorted(e["id"] for e in examples) == [f"synthetic-{i:06d}" for i in range(6)]
    expected = assign_splits([e["id"] for e in examples], num_folds=3, test_fraction=0.34)
    test_ids = {e["id"] for e in pipeline.iterate_examples(tiny, split="test")}
    assert test_ids == {i for i, (s, _) in expected.items() if s == "test"}
    for ex in examples:
        assert ex["left"].shape == ex["right"].shape == (48, 96, 3) and ex["left"].dtype == np.uint8
        assert (
            ex["disparity_backbone"].dtype == np.float32 and ex["disparity_backbone"].min() >= 0.5
        )
        assert set(np.unique(ex["backbone_valid"])) <= {0, 1}
        assert ex["focal"] == np.float32(120.0) and ex["baseline"] == np.float32(0.54)
        assert ex["max_disparity"] == 16.0 and ex["fold"] == expected[ex["id"]][1]
        valid = ex["valid"] > 0
        np.testing.assert_allclose(
            ex["depth_gt"][valid] * ex["disparity_gt"][valid], 120 * 0.54, rtol=1e-4
        )
    assert not any(p.name.startswith(".tiny.incomplete") for p in tiny.parent.iterdir())


def test_one_worker_writes_the_same_examples(tiny, tmp_path):
    other = prepare_dataset(
        "synthetic",
        data_dir=tmp_path / "one",
        seed=3,
        num_folds=3,
        test_fraction=0.34,
        workers=1,
        **TINY,
    )
    a = {e["id"]: e for e in pipeline.iterate_examples(tiny, split="all")}
    b = {e["id"]: e for e in pipeline.iterate_examples(other, split="all")}
    assert a.keys() == b.keys()
    for key in a:
        for name in ("left", "right", "disparity_backbone", "disparity_gt", "fold"):
            np.testing.assert_array_equal(a[key][name], b[key][name])


def test_assign_splits_is_deterministic_and_balanced():
    ids = [f"scene-{i}" for i in range(50)]
    first = assign_splits(ids, num_folds=5, test_fraction=0.2)
    assert assign_splits(list(reversed(ids)), num_folds=5, test_fraction=0.2) == first
    splits = [s for s, _ in first.values()]
    assert splits.count("test") == 10
    train_folds = [f for s, f in first.values() if s == "train"]
    assert sorted(np.bincount(train_folds)) == [8] * 5
    # Four scenes, four folds: one each, and one held out when asked.
    four = assign_splits(["a", "b", "c", "d"], num_folds=4, test_fraction=0.0)
    assert sorted(f for _, f in four.values()) == [0, 1, 2, 3]
    assert [
        s for s, _ in assign_splits(["a", "b", "c"], num_folds=2, test_fraction=0.1).values()
    ].count("test") == 1


def test_existing_or_foreign_folders_are_not_clobbered(tiny, tmp_path):
    with pytest.raises(InputError, match="already holds a prepared data set"):
        prepare_dataset("synthetic", data_dir=tiny, **TINY)
    foreign = tmp_path / "mine"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("keep me")
    with pytest.raises(InputError, match="not empty and is not a prepared data set"):
        prepare_dataset("synthetic", data_dir=foreign, **TINY)
    assert (foreign / "notes.txt").read_text() == "keep me"


def test_overwrite_replaces_and_dead_leftovers_are_removed(tmp_path):
    target = tmp_path / "ds"
    small = dict(TINY, num_examples=3)
    prepare_dataset("synthetic", data_dir=target, workers=1, test_fraction=0.0, **small)
    dead = tmp_path / ".ds.incomplete-999999999-abcdef"
    (dead / "drjax_stereo").mkdir(parents=True)
    bigger = dict(TINY, num_examples=4)
    prepare_dataset(
        "synthetic", data_dir=target, workers=1, overwrite=True, test_fraction=0.0, **bigger
    )
    assert pipeline.dataset_info(target)["splits"] == {"train": 4}
    assert not dead.exists()


@pytest.mark.skipif(not MIDDLEBURY_V2.is_dir(), reason="shared Middlebury scenes not present")
def test_cli_prepares_the_middlebury_v2_scenes_with_sgbm(tmp_path, capsys):
    target = tmp_path / "mb"
    code = main(
        [
            "prepare",
            "--source",
            "middlebury-v2",
            "--root",
            str(MIDDLEBURY_V2),
            "--backbone",
            "sgbm",
            "--num-disparities",
            "64",
            "--data-dir",
            str(target),
            "--num-folds",
            "4",
            "--test-fraction",
            "0",
        ]
    )
    assert code == 0 and "train 4" in capsys.readouterr().out
    examples = {e["id"]: e for e in pipeline.iterate_examples(target, split="train")}
    assert sorted(examples) == ["cones", "teddy", "tsukuba", "venus"]
    assert sorted(int(e["fold"]) for e in examples.values()) == [0, 1, 2, 3]
    for scene, ex in examples.items():
        valid = (ex["valid"] > 0) & (ex["backbone_valid"] > 0)
        error = np.abs(ex["disparity_backbone"] - ex["disparity_gt"])[valid]
        assert np.median(error) < 1.0, scene  # SGBM does well on these classic scenes
        assert ex["focal"] == 720.0 and ex["max_disparity"] == 64.0


def test_cli_errors_are_one_line_and_exit_2(tmp_path, capsys):
    code = main(
        [
            "prepare",
            "--source",
            "folder",
            "--root",
            str(tmp_path / "nope"),
            "--data-dir",
            str(tmp_path / "out"),
        ]
    )
    err = capsys.readouterr().err.strip()
    assert code == 2 and err.count("\n") == 0
    assert err.startswith("drjax prepare: error:") and "nope" in err and "does not exist" in err
    assert not (tmp_path / "out").exists()


def test_cli_passes_the_rich_world_options_to_the_renderer(tmp_path, monkeypatch, capsys):
    from drjax.data import prepare as prepare_module

    seen = {}

    def record(source, **options):
        seen.update(options, source=source)
        raise ValueError("recorded")  # stop before any rendering

    monkeypatch.setattr(prepare_module, "prepare_dataset", record)
    code = main(["prepare", "--source", "synthetic", "--data-dir", str(tmp_path / "out"),
                 "--world", "mixed", "--mix-fraction", "0.3", "--camera-mismatch", "0.25"])
    assert code == 2 and "recorded" in capsys.readouterr().err
    assert seen["source"] == "synthetic" and seen["world"] == "mixed"
    assert seen["mix_fraction"] == 0.3 and seen["camera_mismatch"] == 0.25


def test_a_negative_camera_mismatch_is_one_line_naming_it(tmp_path, capsys):
    code = main(["prepare", "--source", "synthetic", "--data-dir", str(tmp_path / "out"),
                 "--num-examples", "2", "--height", "16", "--width", "32", "--world", "rich",
                 "--camera-mismatch", "-0.5"])
    err = capsys.readouterr().err.strip()
    assert code == 2 and err.count("\n") == 0, err
    assert err.startswith("drjax prepare: error:") and "camera_mismatch" in err, err


def test_sigkill_during_prepare_then_rerun_completes(tmp_path):
    target = tmp_path / "killed ds ü"  # spaces and unicode in the path, too
    command = [
        sys.executable,
        "-m",
        "drjax",
        "prepare",
        "--source",
        "synthetic",
        "--data-dir",
        str(target),
        "--num-examples",
        "300",
        "--height",
        "48",
        "--width",
        "96",
        "--focal",
        "120",
        "--num-disparities",
        "16",
        "--workers",
        "2",
    ]
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    process = subprocess.Popen(
        command,
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )
    deadline = time.time() + 60
    while time.time() < deadline and not list(tmp_path.glob(".killed*incomplete-*/drjax_stereo")):
        time.sleep(0.05)
    time.sleep(0.5)
    os.killpg(process.pid, signal.SIGKILL)  # the whole group: the CLI and its workers
    process.wait(timeout=30)
    assert process.returncode == -signal.SIGKILL
    assert not (target / "dataset_info.json").exists()
    with pytest.raises(InputError, match="not a prepared data set"):
        pipeline.dataset_info(target)
    command[command.index("300")] = "20"  # a shorter rerun of the same data set
    done = subprocess.run(command, env=env, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr[-2000:]
    info = pipeline.dataset_info(target)
    assert sum(info["splits"].values()) == 20
    ids = [e["id"] for e in pipeline.iterate_examples(target, split="all")]
    assert len(ids) == len(set(ids)) == 20
    assert [p.name for p in tmp_path.iterdir()] == [target.name]  # no leftovers


@pytest.mark.slow
def test_beam_runner_writes_the_same_data_set(tiny, tmp_path):
    pytest.importorskip("apache_beam")
    built = prepare_dataset(
        "synthetic",
        data_dir=tmp_path / "beam",
        seed=3,
        num_folds=3,
        test_fraction=0.34,
        workers=2,
        runner="beam",
        **TINY,
    )
    assert pipeline.dataset_info(built)["splits"] == {"train": 4, "test": 2}
    local = {e["id"]: e for e in pipeline.iterate_examples(tiny, split="all")}
    for ex in pipeline.iterate_examples(built, split="all"):
        for name in ("left", "right", "disparity_backbone", "backbone_valid", "depth_gt", "fold"):
            np.testing.assert_array_equal(ex[name], local[ex["id"]][name], err_msg=name)


needs_no_tensorflow = pytest.mark.skipif(
    __import__("importlib").util.find_spec("tensorflow") is not None,
    reason="with TensorFlow installed TFDS spills large splits to disk itself")


@needs_no_tensorflow
def test_a_split_larger_than_tfds_memory_buffer_is_written_without_tensorflow(
        tiny, tmp_path, monkeypatch):
    from tensorflow_datasets.core import shuffle

    # TFDS's own 1 GB limit, scaled to the tiny pairs: past it TFDS would need TensorFlow.
    monkeypatch.setattr(shuffle, "MAX_MEM_BUFFER_SIZE", 10_000)
    path = prepare_dataset("synthetic", data_dir=tmp_path / "big", seed=3, num_folds=3,
                           test_fraction=0.34, workers=1, **TINY)
    assert shuffle.MAX_MEM_BUFFER_SIZE == 10_000  # restored after the build
    written = list(pipeline.iterate_examples(str(path), split="all"))
    expected = list(pipeline.iterate_examples(str(tiny), split="all"))
    assert [e["id"] for e in written] == [e["id"] for e in expected]
    np.testing.assert_array_equal(written[0]["disparity_backbone"],
                                  expected[0]["disparity_backbone"])


@needs_no_tensorflow
def test_a_split_beyond_half_the_memory_names_the_beam_runner(tmp_path, monkeypatch):
    from drjax.data import prepare

    monkeypatch.setattr(prepare, "_memory_bytes", lambda: 0)
    from tensorflow_datasets.core import shuffle

    monkeypatch.setattr(shuffle, "MAX_MEM_BUFFER_SIZE", 10_000)
    with pytest.raises(InputError, match=r"more than 0\.0 GB.*--runner beam"):
        prepare_dataset("synthetic", data_dir=tmp_path / "big", seed=3, workers=1, **TINY)
    assert not (tmp_path / "big").exists()
