"""One drjax writer per folder: an flock on a `.drjax.lock` file that the kernel drops with the
process, so a second run on the same folder is refused at once and a SIGKILLed run never
leaves a lock behind (its file may stay; it holds no lock and the next run takes it over).

The file holds one JSON line naming the holder (pid, host, start time, command) for the
refusal message. A file of that name that is not drjax's is left alone and refused. Locks are
re-entrant within a process (an experiment trains in its own folder). See docs/FAULTS.md for
what holds on NFS and object stores.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import json
import os
import pathlib
import socket
import sys
import time

from drjax import write_faults
from drjax.errors import FolderBusyError, InputError

LOCK_NAME = ".drjax.lock"
_MAGIC = "drjax_lock"
_HELD: dict[str, list] = {}  # real path of a lock file -> [file descriptor, depth]


def lock_path_for(folder, name: str = LOCK_NAME) -> pathlib.Path:
    return pathlib.Path(folder) / name


def _holder(text: str) -> dict | None:
    """The holder record in a lock file's text; {} for an empty file (one being written);
    None when the text is not a drjax lock."""
    if not text.strip():
        return {}
    try:
        record = json.loads(text)
    except ValueError:
        return None
    return record if isinstance(record, dict) and record.get(_MAGIC) == 1 else None


def _describe(record: dict) -> str:
    if not record:
        return "another drjax process (it has not written its name yet)"
    started = time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime(record.get("started", 0)))
    return (f"{record.get('command', 'drjax')} (pid {record.get('pid', '?')} on "
            f"{record.get('host', '?')}, started {started})")


def _refuse_foreign(path: pathlib.Path) -> None:
    raise InputError("exists but is not a drjax lock file (drjax uses this name to keep two "
                     "runs out of one folder); it was left alone: move or rename it", path)


def _read(fd: int) -> str:
    os.lseek(fd, 0, os.SEEK_SET)
    return os.read(fd, 65536).decode("utf-8", "replace")


@contextlib.contextmanager
def hold(folder, command: str, *, enabled: bool = True, name: str = LOCK_NAME, subject=None):
    """Holds the lock of `folder` (created if missing) for the block.

    Raises FolderBusyError naming the holder when another process holds it (at once, no
    waiting), InputError when `name` in `folder` is someone else's file. `enabled=False`
    (processes other than 0 of a multi-process run; object-store paths) does nothing.
    `subject` is what the refusal names (default: `folder`).
    """
    if not enabled or "://" in str(folder):
        yield None
        return
    folder = pathlib.Path(folder)
    if folder.exists() and not folder.is_dir():
        raise InputError("exists and is not a folder", folder)
    with write_faults.translating(folder, vanished_ok=False):
        folder.mkdir(parents=True, exist_ok=True)
    path = lock_path_for(folder, name)
    key = os.path.realpath(path)
    if key in _HELD:  # this process holds it already
        _HELD[key][1] += 1
        try:
            yield path
        finally:
            _HELD[key][1] -= 1
        return
    fd = _acquire(path, command, subject or folder)
    _HELD[key] = [fd, 1]
    try:
        yield path
    finally:
        del _HELD[key]
        _release(path, fd)


def _acquire(path: pathlib.Path, command: str, subject) -> int | None:
    if path.is_dir() or (path.is_symlink() and not path.exists()):
        _refuse_foreign(path)
    while True:
        if path.exists():
            try:
                text = path.read_text(encoding="utf-8", errors="replace")
            except OSError:
                text = ""
            if _holder(text) is None:
                _refuse_foreign(path)
        with write_faults.translating(path.parent):
            fd = os.open(path, os.O_RDWR | os.O_CREAT | getattr(os, "O_CLOEXEC", 0), 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            record = _holder(_read(fd)) or {}
            os.close(fd)
            raise FolderBusyError(
                f"{subject}: in use by {_describe(record)}; wait for it to finish or stop "
                f"it (a killed run releases the folder by itself)") from None
        except OSError as err:
            os.close(fd)
            if err.errno in (errno.ENOLCK, errno.EOPNOTSUPP, errno.ENOSYS):
                print(f"drjax: warning: {path.parent}: this file system cannot lock files "
                      f"({err.strerror}); nothing keeps a second run out of it",
                      file=sys.stderr)
                return None
            raise
        # A releasing holder may have unlinked the file between our open and flock: then we
        # hold a lock on a file nobody else can find; start again on the one at the path.
        try:
            same = os.path.samestat(os.fstat(fd), os.stat(path))
        except FileNotFoundError:
            same = False
        if not same:
            os.close(fd)
            continue
        if _holder(_read(fd)) is None:  # replaced by a foreign file since we looked
            os.close(fd)
            _refuse_foreign(path)
        record = {_MAGIC: 1, "pid": os.getpid(), "host": socket.gethostname(),
                  "started": round(time.time(), 3), "command": command}
        try:
            os.ftruncate(fd, 0)
            os.pwrite(fd, (json.dumps(record) + "\n").encode(), 0)
        except OSError:
            pass  # a full disk: the lock holds all the same, only the holder's name is missing
        return fd


def _release(path: pathlib.Path, fd: int | None) -> None:
    if fd is None:
        return
    try:
        path.unlink()  # while still locked, so nobody takes a lock on a file about to go
    except OSError:
        pass
    os.close(fd)
