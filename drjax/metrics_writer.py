"""Training metrics to a JSONL file and TensorBoard event files (tensorboardX, no TensorFlow).

Only process 0 writes; the others get a writer that does nothing, so callers need no `if`.
"""

from __future__ import annotations

import contextlib
import errno
import json
import math
import pathlib
import sys

from drjax import write_faults

JSONL_NAME = "metrics.jsonl"
TENSORBOARD_DIR = "tensorboard"


def _import_summary_writer():
    """tensorboardX.SummaryWriter without tensorboardX importing torch (seconds of start-up
    for nothing: drjax logs scalars from numpy). It only probes torch with try/except."""
    if "torch" in sys.modules or "tensorboardX" in sys.modules:
        from tensorboardX import SummaryWriter

        return SummaryWriter
    sys.modules["torch"] = None  # makes `import torch` raise ImportError
    try:
        from tensorboardX import SummaryWriter
    finally:
        del sys.modules["torch"]
    return SummaryWriter


class MetricsWriter:
    """Appends {"step": n, name: value, ...} lines to workdir/metrics.jsonl and scalars to
    workdir/tensorboard/. Use as a context manager or call close()."""

    def __init__(self, workdir, *, enabled: bool = True):
        self.enabled = enabled
        self._jsonl = None
        self._tensorboard = None
        if not enabled:
            return
        workdir = pathlib.Path(workdir)
        workdir.mkdir(parents=True, exist_ok=True)
        SummaryWriter = _import_summary_writer()
        self._jsonl_path = workdir / JSONL_NAME
        self._tensorboard_path = workdir / TENSORBOARD_DIR
        with write_faults.translating(self._jsonl_path):
            # Unbuffered bytes: a record that does not fit is cut back off at once (below).
            self._jsonl = open(self._jsonl_path, "ab", buffering=0)  # noqa: SIM115
        with write_faults.translating(self._tensorboard_path):
            self._tensorboard = SummaryWriter(str(self._tensorboard_path))

    def write(self, step: int, metrics: dict) -> None:
        if not self.enabled:
            return
        values = {name: float(value) for name, value in metrics.items()}
        record = {"step": int(step)}
        # JSON has no NaN/inf; write them as strings so the file stays valid JSON lines.
        record.update({k: (v if math.isfinite(v) else str(v)) for k, v in values.items()})
        self._append((json.dumps(record) + "\n").encode("utf-8"))
        with write_faults.translating(self._tensorboard_path):
            for name, value in values.items():
                self._tensorboard.add_scalar(name, value, int(step))
            self._check_tensorboard_thread()

    def _check_tensorboard_thread(self) -> None:
        """tensorboardX writes events in a thread; one that died (a full disk) would leave
        add_scalar blocking on its queue, so its error is raised here instead."""
        writer = getattr(getattr(self._tensorboard, "file_writer", None), "event_writer", None)
        worker = getattr(writer, "_worker", None)
        if worker is None or worker.is_alive():
            return
        died = [e for e in write_faults.background_errors() if isinstance(e, OSError)]
        raise died[-1] if died else OSError(errno.EIO, "the TensorBoard writer thread stopped")

    def _append(self, line: bytes) -> None:
        """Appends one whole line; on a full disk the part that fitted is truncated away, so
        the file never ends in half a record."""
        start = self._jsonl.seek(0, 2)
        try:
            with write_faults.translating(self._jsonl_path):
                done = 0
                while done < len(line):
                    written = self._jsonl.write(line[done:])
                    if not written:
                        raise OSError(errno.ENOSPC, "no space left on device")
                    done += written
        except BaseException:
            with contextlib.suppress(OSError):
                self._jsonl.truncate(start)
            raise

    def flush(self) -> None:
        if self.enabled:
            with write_faults.translating(self._tensorboard_path):
                self._tensorboard.flush()

    def close(self) -> None:
        if self.enabled and self._jsonl is not None:
            self._jsonl.close()
            self._jsonl = None
            with write_faults.translating(self._tensorboard_path):
                self._tensorboard.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def read_jsonl(workdir) -> list[dict]:
    """The records of workdir/metrics.jsonl (for tests and reports)."""
    path = pathlib.Path(workdir) / JSONL_NAME
    with open(path, encoding="utf-8") as handle:
        return [json.loads(line) for line in handle if line.strip()]
