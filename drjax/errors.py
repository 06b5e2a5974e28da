"""Errors a user can act on. The command line prints them as one line and exits non-zero."""


class DrjaxError(Exception):
    """Base of errors caused by the user's input, files or configuration (not by a bug)."""


class InputError(DrjaxError, ValueError):
    """A file or array the user gave is missing, unreadable or inconsistent.

    The message names the file (when there is one) and the problem.
    """

    def __init__(self, message: str, path=None):
        self.path = None if path is None else str(path)
        super().__init__(f"{self.path}: {message}" if self.path else message)


class ConfigError(DrjaxError, ValueError):
    """A configuration key or value that cannot work, found before any work starts."""


class CheckpointError(DrjaxError):
    """A checkpoint that is missing, half-written, or from a different model."""


class WriteFault(DrjaxError, OSError):
    """A write the machine refused: no space, a read-only or vanished folder, no permission.

    Not bad input, but the user acts on it the same way, so it is shown as one line naming the
    path: `PATH: no space left on device (3.2 MB free)`. It is an OSError (errno set), so code
    that catches OSError still does.
    """

    def __init__(self, path, errno_: int | None, reason: str):
        OSError.__init__(self, errno_, reason, None if path is None else str(path))
        self.path = None if path is None else str(path)
        self.reason = reason

    def __str__(self) -> str:
        return f"{self.path}: {self.reason}" if self.path else self.reason

    def __reduce__(self):  # pickles across process pools like any other error
        return (type(self), (self.path, self.errno, self.reason))


class FolderBusyError(DrjaxError):
    """Another drjax process writes into the same folder (see drjax.folder_lock)."""
