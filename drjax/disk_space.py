"""Free space on the disk a path is on, and refusing a long write up front when it cannot fit.

A write that fails at its end (hours of preparation, a checkpoint after the first epoch) costs
the work before it; these checks cost one statvfs call.
"""

from __future__ import annotations

import os
import pathlib
import shutil

from drjax.errors import WriteFault

MB = 1 << 20


def _existing_ancestor(path) -> pathlib.Path:
    """`path` or the nearest folder above it that exists (a folder not created yet is on its
    parent's disk)."""
    path = pathlib.Path(os.path.abspath(os.fspath(path)))
    while not path.exists() and path != path.parent:
        path = path.parent
    return path


def free_bytes(path) -> int | None:
    """Bytes a non-root user may still write on the disk holding `path`; None if unknown."""
    try:
        return int(shutil.disk_usage(_existing_ancestor(path)).free)
    except OSError:
        return None


def format_mb(num_bytes: float | None) -> str:
    """'3.2 MB' (one decimal below 10 MB, none above); '?' when unknown."""
    if num_bytes is None:
        return "?"
    mb = num_bytes / MB
    return f"{mb:.1f} MB" if mb < 10 else f"{mb:.0f} MB"


def require_free(path, needed: int, what: str, *, free: int | None = None) -> None:
    """Raises WriteFault (ENOSPC) naming `path` when its disk has fewer than `needed` bytes
    free for `what` (e.g. "two checkpoints"). Unknown free space passes (nothing to go on)."""
    free = free_bytes(path) if free is None else free
    if free is not None and free < needed:
        import errno

        raise WriteFault(path, errno.ENOSPC,
                         f"not enough free space for {what}: needs about {format_mb(needed)}, "
                         f"{format_mb(free)} free")


def tree_bytes(tree) -> int:
    """Bytes of the arrays in a pytree (anything with .nbytes; other leaves count 0)."""
    import jax

    return int(sum(getattr(leaf, "nbytes", 0) for leaf in jax.tree.leaves(tree)))
