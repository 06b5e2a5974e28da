"""Faults that are not bad input: a full disk, a read-only or vanished folder, two runs on one
folder. Each is one line naming the path (exit 2), leaves nothing partial under a final name,
and training resumes to the parameters of an uninterrupted run (docs/FAULTS.md lists them).

The disk fills through a patched write layer (any user, any CI); where the tests run as root a
real tmpfs of a few hundred KB is used as well.
"""

import errno
import json
import os
import pathlib
import re
import signal
import subprocess
import sys
import textwrap
import time

import jax
import numpy as np
import pytest

from drjax import atomic_files, checkpoints, cli, disk_space, folder_lock, write_faults
from drjax.errors import FolderBusyError, InputError, WriteFault
from drjax.metrics_writer import read_jsonl

REPO = pathlib.Path(__file__).resolve().parents[1]
SMOKE = str(REPO / "configs" / "smoke.py")
TRAIN = ("--config.eval.max_examples=0", "--config.train.steps=8")
TINY = dict(num_examples=6, height=48, width=96, focal=120.0,
            backbone_options={"num_disparities": 16})
NO_SPACE = "no space left on device"


def train_cli(workdir, data_dir, *extra):
    return cli.main(["train", "--config", SMOKE, "--workdir", str(workdir),
                     f"--config.data.dir={data_dir}", *TRAIN, *extra])


def final_params(workdir):
    params, _ = checkpoints.restore_params(workdir)
    return jax.tree.leaves(jax.tree.map(np.asarray, params))


def assert_same_params(a, b):
    leaves_a, leaves_b = final_params(a), final_params(b)
    assert len(leaves_a) == len(leaves_b)
    for x, y in zip(leaves_a, leaves_b, strict=True):
        np.testing.assert_array_equal(x, y)


def error_lines(capfd) -> list[str]:
    return [line for line in capfd.readouterr().err.splitlines() if line.strip()]


def no_temporaries(folder) -> bool:
    return not [p for p in pathlib.Path(folder).rglob("*")
                if p.name.endswith(".tmp") or "incomplete" in p.name]


class FillingFile:
    """A binary file that takes `budget[0]` more bytes, then fails like a full disk (the part
    that fitted is written, as a real disk does)."""

    def __init__(self, handle, budget):
        self._handle, self._budget = handle, budget

    def write(self, data):
        data = bytes(data)
        room = self._budget[0]
        if len(data) > room:
            self._handle.write(data[:room])
            self._budget[0] = 0
            self._handle.flush()
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        self._budget[0] -= len(data)
        return self._handle.write(data)

    def __getattr__(self, name):
        return getattr(self._handle, name)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self._handle.close()


def filling_open(budget):
    """An `open` whose files written in binary mode share `budget` (a one-item list) bytes."""
    def fake_open(file, mode="r", *args, **kwargs):
        handle = open(file, mode, *args, **kwargs)
        return FillingFile(handle, budget) if any(c in mode for c in "wa") else handle
    return fake_open


@pytest.fixture(scope="module")
def data_dir(tmp_path_factory):
    from drjax.data.prepare import prepare_dataset

    return prepare_dataset("synthetic", data_dir=tmp_path_factory.mktemp("faults") / "data",
                           seed=3, workers=1, test_fraction=0.0, **TINY)


@pytest.fixture(scope="module")
def lone(data_dir, tmp_path_factory):
    """An uninterrupted training run: what every interrupted run must end identical to."""
    workdir = tmp_path_factory.mktemp("lone") / "run"
    assert train_cli(workdir, data_dir) == 0
    return workdir


# --- full disk during training ----------------------------------------------------------------


def test_full_disk_inside_an_orbax_save_is_one_line_and_rerun_ends_identical(
        lone, data_dir, tmp_path, monkeypatch, capfd):
    from etils.epath import gpath

    real_write_text = gpath.PosixGPath.write_text

    def full_from_step_4(self, *args, **kwargs):  # Orbax writes this from its save threads
        if "/4.orbax-checkpoint-tmp" in str(self):
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return real_write_text(self, *args, **kwargs)

    monkeypatch.setattr(gpath.PosixGPath, "write_text", full_from_step_4)
    workdir = tmp_path / "run"
    capfd.readouterr()
    assert train_cli(workdir, data_dir) == 2
    lines = error_lines(capfd)
    assert len(lines) <= 5, lines
    # The free space it names is the disk's at the fault; another process may write beside it.
    said = re.fullmatch(re.escape(f"drjax train: error: {workdir.absolute() / 'checkpoints'}: "
                                  f"{NO_SPACE} (") + r"([0-9.]+) MB free\)", lines[-1])
    assert said, lines[-1]
    assert (abs(float(said[1]) * disk_space.MB - disk_space.free_bytes(workdir))
            < 256 * disk_space.MB)
    assert checkpoints.kept_steps(workdir) == [2]  # step 4 never got its final name
    monkeypatch.undo()
    assert train_cli(workdir, data_dir) == 0
    assert_same_params(lone, workdir)
    assert [r["step"] for r in read_jsonl(workdir) if "train/loss" in r] == [2, 4, 6, 8]


def test_full_disk_while_writing_metrics_keeps_whole_lines_and_rerun_ends_identical(
        lone, data_dir, tmp_path, monkeypatch, capfd):
    from drjax import metrics_writer

    first_two_records = sum(len(json.dumps(r)) + 1 for r in read_jsonl(lone)[:2])
    monkeypatch.setattr(metrics_writer, "open", filling_open([first_two_records + 20]),
                        raising=False)
    workdir = tmp_path / "run"
    capfd.readouterr()
    assert train_cli(workdir, data_dir) == 2
    lines = error_lines(capfd)
    assert len(lines) <= 5, lines
    assert lines[-1].startswith(f"drjax train: error: {workdir / 'metrics.jsonl'}: {NO_SPACE} (")
    text = (workdir / "metrics.jsonl").read_text()
    assert text.endswith("\n") and len(text.splitlines()) == 2  # the cut-off third is gone
    monkeypatch.undo()
    assert train_cli(workdir, data_dir) == 0
    assert_same_params(lone, workdir)
    assert [r["step"] for r in read_jsonl(workdir) if "train/loss" in r] == [2, 4, 6, 8]


def test_train_refuses_up_front_without_room_for_two_checkpoints(
        data_dir, tmp_path, monkeypatch, capfd):
    monkeypatch.setattr(disk_space, "free_bytes", lambda path: 100_000)
    capfd.readouterr()
    assert train_cli(tmp_path / "run", data_dir) == 2
    (line,) = error_lines(capfd)
    assert "checkpoints: not enough free space for two checkpoints: needs about " in line
    assert line.endswith(", 0.1 MB free")
    assert checkpoints.kept_steps(tmp_path / "run") == []


def _mount_tmpfs(path, size) -> bool:
    if os.geteuid() != 0:
        return False
    path.mkdir(parents=True, exist_ok=True)
    done = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(path)],
                          capture_output=True)
    return done.returncode == 0


@pytest.fixture
def small_tmpfs(tmp_path):
    """A real 540 KB file system (root only): room for the checks and two smoke checkpoints,
    not for the third that Orbax writes before it deletes the oldest."""
    mount = tmp_path / "disk"
    if not _mount_tmpfs(mount, "540k"):
        pytest.skip("needs root and tmpfs to mount a small file system")
    yield mount
    subprocess.run(["umount", "-l", str(mount)], capture_output=True)


def test_real_full_disk_during_training_on_a_small_tmpfs(lone, data_dir, small_tmpfs, capfd):
    workdir = small_tmpfs / "run"
    capfd.readouterr()
    assert train_cli(workdir, data_dir) == 2
    lines = error_lines(capfd)
    assert len(lines) <= 5, lines
    assert lines[-1].startswith(f"drjax train: error: {workdir}")
    assert NO_SPACE in lines[-1] and "MB free)" in lines[-1]
    kept = checkpoints.kept_steps(workdir)
    assert kept and max(kept) < 8
    subprocess.run(["mount", "-o", "remount,size=8m", str(small_tmpfs)], check=True)
    assert train_cli(workdir, data_dir) == 0
    assert_same_params(lone, workdir)


# --- prepare, infer, export -------------------------------------------------------------------


def test_full_disk_at_the_last_write_of_prepare(tmp_path, monkeypatch, capfd):
    monkeypatch.setattr(atomic_files, "open", filling_open([0]), raising=False)
    target = tmp_path / "data"
    capfd.readouterr()
    rc = cli.main(["prepare", "--source", "synthetic", "--data-dir", str(target),
                   "--num-examples", "4", "--height", "48", "--width", "96", "--workers", "1",
                   "--num-disparities", "16"])
    lines = error_lines(capfd)
    assert rc == 2 and len(lines) <= 5, lines
    assert lines[-1].startswith(f"drjax prepare: error: {target}")
    assert NO_SPACE in lines[-1]
    assert not target.exists() and no_temporaries(tmp_path)


def test_prepare_refuses_up_front_when_the_data_set_cannot_fit(tmp_path, monkeypatch, capfd):
    from drjax.data import prepare

    monkeypatch.setattr(disk_space, "free_bytes", lambda path: 50_000)
    built = []
    monkeypatch.setattr(prepare, "_build", lambda *a, **k: built.append(1))
    capfd.readouterr()
    rc = cli.main(["prepare", "--source", "synthetic", "--data-dir",
                   str(tmp_path / "data"), "--num-examples", "40", "--height", "48", "--width",
                   "96", "--num-disparities", "16"])
    (line,) = error_lines(capfd)
    assert rc == 2 and not built  # no example was computed
    assert line.startswith(f"drjax prepare: error: {tmp_path / 'data'}: not enough free space "
                           "for the prepared data set (40 examples): needs about ")
    assert line.endswith(" MB, 0.0 MB free")
    assert not (tmp_path / "data").exists()


def test_estimated_size_of_a_prepared_data_set_is_close_to_what_it_takes(data_dir):
    from drjax.data.prepare import estimated_bytes
    from drjax.data.readers import open_reader

    reader = open_reader("synthetic", seed=3, num_examples=6, height=48, width=96, focal=120.0)
    estimate = estimated_bytes(reader, reader.ids())
    taken = sum(p.stat().st_size for p in pathlib.Path(data_dir).rglob("*") if p.is_file())
    assert taken <= estimate <= 3 * taken  # never short, not absurdly long


def test_real_full_disk_during_prepare_on_a_small_tmpfs(tmp_path, monkeypatch, capfd):
    mount = tmp_path / "disk"
    if not _mount_tmpfs(mount, "64k"):
        pytest.skip("needs root and tmpfs to mount a small file system")
    try:
        # Past the up-front check, to reach TFDS's own shard writes.
        monkeypatch.setattr(disk_space, "require_free", lambda *a, **k: None)
        capfd.readouterr()
        rc = cli.main(["prepare", "--source", "synthetic", "--data-dir",
                       str(mount / "data"), "--num-examples", "6", "--height", "48",
                       "--width", "96", "--workers", "1", "--num-disparities", "16"])
        lines = error_lines(capfd)
        assert rc == 2 and len(lines) <= 5, lines
        assert lines[-1].startswith(f"drjax prepare: error: {mount / 'data'}: {NO_SPACE}")
        assert not (mount / "data").exists() and no_temporaries(mount)
    finally:
        subprocess.run(["umount", "-l", str(mount)], capture_output=True)


@pytest.fixture(scope="module")
def refiner(tmp_path_factory):
    from _tiny_refiner import write_tiny_refiner

    return write_tiny_refiner(tmp_path_factory.mktemp("refiner") / "weights")


def write_pairs(folder, count):
    from drjax.data import formats

    folder.mkdir(parents=True)
    rng = np.random.default_rng(0)
    for i in range(count):
        texture = rng.integers(0, 255, (40, 76, 3), dtype=np.uint8)
        formats.write_png(folder / f"p{i}_left.png", texture[:, 4:])
        formats.write_png(folder / f"p{i}_right.png", texture[:, :72])
    return folder


def infer_cli(refiner, pairs, out, *extra):
    return cli.main(["infer", "--checkpoint", str(refiner), "--left", str(pairs / "*_left.png"),
                     "--right", str(pairs / "*_right.png"), "--focal", "100", "--baseline",
                     "0.5", "--max-disparity", "16", "--format", "npy", "--out", str(out),
                     *extra])


def test_full_disk_during_infer_stops_and_names_the_written_pairs(
        refiner, tmp_path, monkeypatch, capfd):
    from drjax import writers

    pairs = write_pairs(tmp_path / "pairs", 5)
    one_npy = 128 + 40 * 72 * 4
    monkeypatch.setattr(writers, "open", filling_open([2 * one_npy + 100]), raising=False)
    out = tmp_path / "out"
    capfd.readouterr()
    assert infer_cli(refiner, pairs, out) == 2
    lines = error_lines(capfd)
    assert len(lines) <= 5, lines
    assert lines[-1].startswith(f"drjax infer: error: {out / 'p2_left.npy'}: {NO_SPACE} (")
    assert lines[-1].endswith("stopped after writing 2 of 5 pair(s) (p0_left, p1_left); free "
                              "space and rerun with --skip-existing")
    assert sorted(p.name for p in out.iterdir()) == ["p0_left.npy", "p1_left.npy"]  # whole
    assert np.load(out / "p1_left.npy").shape == (40, 72)
    monkeypatch.undo()
    capfd.readouterr()
    assert infer_cli(refiner, pairs, out, "--skip-existing") == 0
    assert "kept 2 finished earlier" in capfd.readouterr().out
    assert sorted(p.name for p in out.iterdir()) == [f"p{i}_left.npy" for i in range(5)]


def test_vanished_and_read_only_output_folders_are_one_line(tmp_path, monkeypatch):
    gone = tmp_path / "gone"
    gone.mkdir()
    gone.rmdir()
    with pytest.raises(WriteFault) as vanished:
        atomic_files.atomic_write(gone / "a.npy", b"x")
    assert str(vanished.value) == f"{gone / 'a.npy'}: its folder does not exist (any more)"
    assert vanished.value.errno == errno.ENOENT and isinstance(vanished.value, OSError)

    def read_only(*args, **kwargs):
        raise OSError(errno.EROFS, os.strerror(errno.EROFS))

    monkeypatch.setattr(atomic_files, "open", read_only, raising=False)
    with pytest.raises(WriteFault, match=r"a\.json: read-only file system$"):
        atomic_files.atomic_write(tmp_path / "a.json", "{}")
    assert list(tmp_path.iterdir()) == []


def test_full_disk_during_export(refiner, tmp_path, monkeypatch, capfd):
    monkeypatch.setattr(atomic_files, "open", filling_open([1000]), raising=False)
    out = tmp_path / "refiner.jax"
    capfd.readouterr()
    rc = cli.main(["export", "--checkpoint", str(refiner), "--out", str(out),
                   "--platforms", "cpu"])
    lines = error_lines(capfd)
    assert rc == 2 and len(lines) <= 5, lines
    assert lines[-1].startswith(f"drjax export: error: {out}: {NO_SPACE} (")
    assert list(tmp_path.iterdir()) == []  # neither the file nor a temporary


@pytest.mark.parametrize("error, code", [
    (ValueError('RESOURCE_EXHAUSTED: Error writing local file "x": Failed to write 7391 bytes '
                "to file 19: No space left on device [os_error_code='28']"), errno.ENOSPC),
    (OSError("168750 requested and 76768 written"), errno.ENOSPC),
    (RuntimeError("Failed to finalize writing of split 'train'"), None),
    (OSError(errno.EDQUOT, "Disk quota exceeded"), errno.EDQUOT),
    (FileNotFoundError(errno.ENOENT, "No such file", "input.png"), None),  # bad input, as before
])
def test_the_shapes_a_write_fault_arrives_in(error, code):
    assert write_faults.fault_errno(error) == code
    wrapped = RuntimeError("Failed to finalize writing of split 'train'")
    wrapped.__cause__ = error
    assert write_faults.fault_errno(wrapped) == code


# --- one writer per folder ----------------------------------------------------------------


HOLDER = textwrap.dedent("""
    import sys, time
    from drjax import folder_lock
    with folder_lock.hold(sys.argv[1], "drjax test-holder"):
        print("held", flush=True)
        time.sleep(120)
""")


def start_holder(folder):
    process = subprocess.Popen([sys.executable, "-c", HOLDER, str(folder)],
                               stdout=subprocess.PIPE, text=True, cwd=REPO)
    assert process.stdout.readline().strip() == "held"
    return process


def test_busy_folder_is_refused_at_once_naming_the_holder_and_sigkill_frees_it(tmp_path):
    import socket

    holder = start_holder(tmp_path)
    try:
        start = time.monotonic()
        with pytest.raises(FolderBusyError) as busy:
            with folder_lock.hold(tmp_path, "drjax train"):
                pass
        # the holder sleeps 120 s: a hold() that waited for it would take about that long
        assert time.monotonic() - start < 60
        message = str(busy.value)
        assert message.startswith(f"{tmp_path}: in use by drjax test-holder (pid {holder.pid} "
                                  f"on {socket.gethostname()}, started 20")
        assert "UTC)" in message
    finally:
        holder.send_signal(signal.SIGKILL)
        holder.wait(timeout=30)
        holder.stdout.close()
    with folder_lock.hold(tmp_path, "drjax train") as path:  # no stale lock
        record = json.loads(path.read_text())
        assert record["pid"] == os.getpid() and record["command"] == "drjax train"
        with folder_lock.hold(tmp_path, "drjax experiment"):  # re-entrant in one process
            pass
    assert not path.exists()  # a clean release leaves nothing behind


def test_a_lock_file_that_is_not_drjax_is_left_alone(tmp_path):
    mine = tmp_path / folder_lock.LOCK_NAME
    mine.write_text("my notes, not a lock\n")
    with pytest.raises(InputError, match="exists but is not a drjax lock file.*left alone"):
        with folder_lock.hold(tmp_path, "drjax infer"):
            pass
    assert mine.read_text() == "my notes, not a lock\n"


def _communicate_or_dump_stacks(process, timeout):
    """communicate(), a guard against a hang, not a speed test: a process still running after
    `timeout` s prints its threads' stacks (drjax's SIGUSR1), is killed, and the test fails
    with them."""
    try:
        return process.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        process.send_signal(signal.SIGUSR1)
        time.sleep(3)
        process.kill()
        out, err = process.communicate()
        pytest.fail(f"pid {process.pid} still running after {timeout} s; its stacks:\n"
                    f"{err[-20000:]}")


def test_sigusr1_prints_every_thread_stack_and_the_command_goes_on():
    code = ("import os, signal, sys, threading, time; from drjax import cli\n"
            "assert cli.dump_stacks_on_sigusr1()\n"
            "threading.Thread(target=time.sleep, args=(30,), daemon=True, name='sleeper').start()\n"
            "os.kill(os.getpid(), signal.SIGUSR1); time.sleep(0.2); print('went on')")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=60)
    assert done.returncode == 0 and done.stdout.strip() == "went on", done.stderr
    # the main thread and the sleeper, each with its frames
    assert ("Current thread 0x" in done.stderr
            and re.search(r"(^|\n)Thread 0x", done.stderr)), done.stderr
    assert 'line 4 in <module>' in done.stderr and "threading.py" in done.stderr, done.stderr


def test_sigterm_runs_the_finally_blocks_and_exits_like_ctrl_c():
    code = ("import os, signal, time; from drjax import cli\n"
            "assert cli.stop_like_ctrl_c_on_sigterm()\n"
            "try:\n"
            "    os.kill(os.getpid(), signal.SIGTERM); time.sleep(5); print('slept')\n"
            "except KeyboardInterrupt:\n"
            "    print('interrupted')\n"
            "finally:\n"
            "    print('finally ran')")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=60)
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == ["interrupted", "finally", "ran"], done.stdout


def test_second_drjax_train_on_a_busy_workdir_is_refused_and_the_first_is_untouched(
        lone, data_dir, tmp_path):
    workdir = tmp_path / "run"
    command = [sys.executable, "-m", "drjax", "train", "--config", SMOKE, "--workdir",
               str(workdir), f"--config.data.dir={data_dir}", *TRAIN]
    first = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    lock = workdir / folder_lock.LOCK_NAME
    deadline = time.monotonic() + 120
    while not (lock.is_file() and lock.read_text()) and first.poll() is None:
        assert time.monotonic() < deadline, "the first run never took its lock"
        time.sleep(0.01)
    # The first run is stopped while the second starts, so it holds the lock for the whole of
    # the second's life however loaded the machine is: a second run that waited on the lock
    # would hang here until the timeout, one that raced past it would train (exit 0).
    os.kill(first.pid, signal.SIGSTOP)
    try:
        second = subprocess.run(command, capture_output=True, text=True, timeout=120)
    except subprocess.TimeoutExpired:
        pytest.fail("the second drjax train waited on the busy workdir instead of refusing")
    finally:
        os.kill(first.pid, signal.SIGCONT)
    out, err = _communicate_or_dump_stacks(first, timeout=300)
    assert first.returncode == 0, err
    assert second.returncode == 2, second.stderr
    (line,) = second.stderr.splitlines()
    assert line.startswith(f"drjax train: error: {workdir}: in use by drjax train (pid "
                           f"{first.pid} on ")
    assert_same_params(lone, workdir)
