"""Write faults (no space, read-only, no permission, a vanished folder) as one line naming the path.

They arrive in many shapes: an OSError with an errno, NumPy's errno-less "N requested and M
written", TensorStore's ValueError "... No space left on device [os_error_code='28']" from an
Orbax save thread, TFDS's "Failed to finalize writing of split" with the OSError as its cause.
`fault_errno` finds the errno in any of them; `translating(path)` turns such an error into a
WriteFault naming `path`; `quiet_background_errors` keeps the tracebacks that Orbax's and
TensorBoard's threads print from reaching the user (the main thread reports the error once).
"""

from __future__ import annotations

import contextlib
import errno
import gc
import logging
import re
import sys
import threading
import warnings

from drjax.disk_space import format_mb, free_bytes
from drjax.errors import WriteFault

REASONS = {
    errno.ENOSPC: "no space left on device",
    errno.EDQUOT: "disk quota exceeded",
    errno.EROFS: "read-only file system",
    errno.EACCES: "permission denied",
    errno.EPERM: "operation not permitted",
    errno.ENOENT: "its folder does not exist (any more)",
    errno.EIO: "input/output error",
}
# Text of errors that carry no errno (TensorStore's status strings, NumPy's short write).
_TEXT_ERRNOS = (
    (re.compile(r"os_error_code='(\d+)'"), None),
    (re.compile(r"No space left on device", re.I), errno.ENOSPC),
    (re.compile(r"Disk quota exceeded", re.I), errno.EDQUOT),
    (re.compile(r"Read-only file system", re.I), errno.EROFS),
    (re.compile(r"\d+ requested and \d+ written"), errno.ENOSPC),
)


def _chain(error: BaseException):
    seen = set()
    while error is not None and id(error) not in seen:
        seen.add(id(error))
        yield error
        error = error.__cause__ or error.__context__


def fault_errno(error: BaseException, *, vanished_ok: bool = False) -> int | None:
    """The errno of the write fault behind `error` (walking its causes), None if it is none.

    ENOENT counts only with `vanished_ok` (inside a write, where the folder was there before);
    elsewhere a missing file is bad input, reported as it is today.
    """
    for item in _chain(error):
        if isinstance(item, WriteFault):
            return item.errno
        code = getattr(item, "errno", None) if isinstance(item, OSError) else None
        if code in REASONS and (code != errno.ENOENT or vanished_ok):
            return code
        if isinstance(item, (OSError, ValueError, RuntimeError)):
            text = str(item)
            for pattern, fixed in _TEXT_ERRNOS:
                match = pattern.search(text)
                if match:
                    code = fixed if fixed is not None else int(match.group(1))
                    if code in REASONS and code != errno.ENOENT:
                        return code
    return None


# A disk that is full or cannot be written: what a block that also reads may translate.
DISK_ERRNOS = (errno.ENOSPC, errno.EDQUOT, errno.EROFS)


def reason(code: int, path) -> str:
    """'no space left on device (3.2 MB free)' and the like, for `code` on `path`'s disk."""
    text = REASONS.get(code, errno.errorcode.get(code, "write failed").lower())
    if code in (errno.ENOSPC, errno.EDQUOT):
        text += f" ({format_mb(free_bytes(path))} free)"
    return text


def as_write_fault(error: BaseException, path, *, vanished_ok: bool = True,
                   only=None) -> WriteFault | None:
    """`error` as a WriteFault naming `path`; None when it is not a write fault (or, with
    `only`, not one of those errnos)."""
    for item in _chain(error):
        if isinstance(item, WriteFault):
            return item
    code = fault_errno(error, vanished_ok=vanished_ok)
    if code is None or (only is not None and code not in only):
        return None
    return WriteFault(path, code, reason(code, path))


@contextlib.contextmanager
def translating(path, *, vanished_ok: bool = True, only=None, rename: bool = False):
    """Re-raises a write fault inside the block as a WriteFault naming `path` (other errors
    pass unchanged), so the user reads the folder they chose, not a temporary name. `only`
    (errnos) limits it where the block also reads files (a permission error there is the
    input's); `rename` also renames WriteFaults raised inside (a build folder's files)."""
    try:
        yield
    except WriteFault as fault:
        if rename and fault.path != str(path):
            raise WriteFault(path, fault.errno, fault.reason) from fault
        raise
    except Exception as error:  # noqa: BLE001 - only write faults are changed; others re-raised
        fault = as_write_fault(error, path, vanished_ok=vanished_ok, only=only)
        if fault is None:
            raise
        raise fault from error


# --- background threads -----------------------------------------------------------------------

_BACKGROUND: list[BaseException] = []


def background_errors() -> list[BaseException]:
    """Exceptions that threads ended with while `quiet_background_errors` was active."""
    return list(_BACKGROUND)


class _DropLibraryErrors(logging.Filter):
    """Drops ERROR records of the libraries whose threads log each failure with its traceback
    (the main thread raises the same error and drjax reports it once)."""

    LIBRARIES = ("orbax", "tensorstore")

    def filter(self, record: logging.LogRecord) -> bool:
        if record.levelno < logging.ERROR:
            return True
        # absl reports its own file as the caller, so look at the message and traceback too.
        where = [record.pathname, record.name]
        if record.exc_info and record.exc_info[2] is not None:
            import traceback

            where += [frame.filename for frame in traceback.extract_tb(record.exc_info[2])]
        if any(name in text for text in where for name in self.LIBRARIES):
            return False
        return not str(record.msg).startswith("[process=")  # Orbax's prefix


def _closed_loop(error) -> bool:
    return isinstance(error, RuntimeError) and "Event loop is closed" in str(error)


def _drop_closed_loop_noise() -> None:
    """From now on in this process, drops the "Event loop is closed" tracebacks that
    TensorStore's threads print, until exit, after an Orbax save gave up (once installed, it
    stays: they come seconds later, up to interpreter shutdown)."""
    if getattr(sys.unraisablehook, "_drjax", False):
        return
    previous_hook, previous_unraisable = sys.excepthook, sys.unraisablehook

    def main_hook(kind, value, traceback):
        if not _closed_loop(value):
            previous_hook(kind, value, traceback)

    def unraisable(hook_args):
        if not _closed_loop(hook_args.exc_value):
            previous_unraisable(hook_args)

    main_hook._drjax = unraisable._drjax = True
    sys.excepthook, sys.unraisablehook = main_hook, unraisable


@contextlib.contextmanager
def quiet_background_errors():
    """While active: threads' uncaught exceptions are recorded, not printed; Orbax's ERROR logs
    and its abandoned coroutines' warnings are dropped (restored on exit). "Event loop is
    closed" tracebacks are dropped for the rest of the process (`_drop_closed_loop_noise`)."""
    _drop_closed_loop_noise()
    previous_thread_hook = threading.excepthook
    log_filter = _DropLibraryErrors()
    loggers = [logging.getLogger(name) for name in ("absl", "orbax", "")]

    def thread_hook(args):
        if args.exc_value is not None and not isinstance(args.exc_value, SystemExit):
            _BACKGROUND.append(args.exc_value)

    threading.excepthook = thread_hook
    for logger in loggers:
        logger.addFilter(log_filter)
    caught = warnings.catch_warnings()
    caught.__enter__()
    # An abandoned Orbax save leaves coroutines that warn when collected.
    warnings.filterwarnings("ignore", message="coroutine .* was never awaited",
                            category=RuntimeWarning)
    try:
        yield
    finally:
        if sys.exc_info()[0] is not None or _BACKGROUND:
            gc.collect()  # what a failed save left behind complains now, while still quiet
        caught.__exit__(None, None, None)
        threading.excepthook = previous_thread_hook
        for logger in loggers:
            logger.removeFilter(log_filter)


def one_line(error: BaseException) -> str | None:
    """The one line the command line shows for a write fault (None: not one)."""
    for item in _chain(error):
        if isinstance(item, WriteFault):
            return str(item)
    code = fault_errno(error)
    if code is None:
        return None
    path = next((item.filename for item in _chain(error)
                 if isinstance(item, OSError) and item.filename), None)
    return f"{path}: {reason(code, path)}" if path else reason(code, ".")
