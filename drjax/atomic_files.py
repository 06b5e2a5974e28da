"""The one write-then-rename of drjax: a file under its final name is always complete.

Data goes to a hidden temporary `.NAME.XXXX.tmp` in the destination folder (same disk, so the
rename is atomic), then `os.replace`s the final name; on any error the temporary is removed, so
a full disk, a kill or an exception leaves the old file (or none), never half of a new one.
A write fault (no space, read-only, no permission, the folder gone) is raised as a WriteFault
naming the final path (drjax.write_faults), still an OSError.
"""

from __future__ import annotations

import contextlib
import os
import pathlib
import tempfile
from collections.abc import Iterator

from drjax import write_faults


def umask_mode() -> int:
    """The mode a plain open() would give a new file (0o666 less the umask)."""
    mask = os.umask(0)
    os.umask(mask)
    return 0o666 & ~mask


@contextlib.contextmanager
def atomic_output(path: str | os.PathLike, *, fsync: bool = False,
                  mode: int | None = None) -> Iterator[pathlib.Path]:
    """Yields a temporary path beside `path` for the caller to write; on success it replaces
    `path` (after an fsync with `fsync`; chmod to `mode`, else mkstemp's 0o600), else it is
    removed."""
    path = pathlib.Path(path)
    with write_faults.translating(path):
        handle, temp_name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp",
                                             dir=path.parent)
        os.close(handle)
    temp = pathlib.Path(temp_name)
    try:
        with write_faults.translating(path):
            yield temp
            if fsync:
                with open(temp, "rb+") as written:
                    os.fsync(written.fileno())  # durable before the rename makes it look complete
            if mode is not None:
                os.chmod(temp, mode)
            os.replace(temp, path)
    except BaseException:
        temp.unlink(missing_ok=True)
        raise


def atomic_write(path: str | os.PathLike, data: bytes | str, *, fsync: bool = False,
                 mode: int | None = None) -> pathlib.Path:
    """Writes `data` (str: UTF-8) to `path` atomically (see `atomic_output`); returns `path`."""
    data = data.encode("utf-8") if isinstance(data, str) else data
    with atomic_output(path, fsync=fsync, mode=mode) as temp:
        with open(temp, "wb") as handle:
            handle.write(data)
    return pathlib.Path(path)
