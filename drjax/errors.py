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
