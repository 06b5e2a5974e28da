"""Training metrics to a JSONL file and TensorBoard event files (tensorboardX, no TensorFlow).

Only process 0 writes; the others get a writer that does nothing, so callers need no `if`.
"""

from __future__ import annotations

import json
import math
import pathlib

JSONL_NAME = "metrics.jsonl"
TENSORBOARD_DIR = "tensorboard"


def _import_summary_writer():
    """tensorboardX.SummaryWriter without tensorboardX importing torch (seconds of start-up
    for nothing: drjax logs scalars from numpy). It only probes torch with try/except."""
    import sys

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
        self._jsonl = open(workdir / JSONL_NAME, "a", encoding="utf-8")  # noqa: SIM115
        self._tensorboard = SummaryWriter(str(workdir / TENSORBOARD_DIR))

    def write(self, step: int, metrics: dict) -> None:
        if not self.enabled:
            return
        values = {name: float(value) for name, value in metrics.items()}
        record = {"step": int(step)}
        # JSON has no NaN/inf; write them as strings so the file stays valid JSON lines.
        record.update({k: (v if math.isfinite(v) else str(v)) for k, v in values.items()})
        self._jsonl.write(json.dumps(record) + "\n")
        self._jsonl.flush()
        for name, value in values.items():
            self._tensorboard.add_scalar(name, value, int(step))

    def flush(self) -> None:
        if self.enabled:
            self._jsonl.flush()
            self._tensorboard.flush()

    def close(self) -> None:
        if self.enabled and self._jsonl is not None:
            self._jsonl.close()
            self._tensorboard.close()
            self._jsonl = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def read_jsonl(workdir) -> list[dict]:
    """The records of workdir/metrics.jsonl (for tests and reports)."""
    path = pathlib.Path(workdir) / JSONL_NAME
    with open(path, encoding="utf-8") as handle:
        return [json.loads(line) for line in handle if line.strip()]
