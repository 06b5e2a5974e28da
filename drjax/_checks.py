"""Argument checks shared by the pure modules; they run on static shapes, before tracing."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np


def shape_of(name: str, value) -> tuple[int, ...]:
    try:
        return tuple(np.shape(value))
    except Exception as err:  # pragma: no cover - exotic inputs
        raise ValueError(f"{name}: cannot read a shape from {type(value).__name__}") from err


def require_min_rank(name: str, value, rank: int, layout: str) -> tuple[int, ...]:
    shape = shape_of(name, value)
    if len(shape) < rank:
        raise ValueError(f"{name} must have at least {rank} dimensions {layout}, got shape {shape}")
    return shape


def require_same_shape(names: Sequence[str], values: Sequence) -> tuple[int, ...]:
    shapes = [shape_of(n, v) for n, v in zip(names, values, strict=True)]
    if any(s != shapes[0] for s in shapes[1:]):
        listed = ", ".join(f"{n}={s}" for n, s in zip(names, shapes, strict=True))
        raise ValueError(f"shape mismatch: {listed}")
    return shapes[0]


def require_positive_scalar(name: str, value) -> None:
    """Checks a concrete calibration value; traced values are left to the caller."""
    try:
        concrete = np.asarray(value, dtype=np.float64)
    except Exception:  # a tracer: checked where it was concrete
        return
    if not np.all(np.isfinite(concrete)) or not np.all(concrete > 0):
        raise ValueError(f"{name} must be positive and finite, got {value!r}")


def require_finite_scalar(name: str, value) -> None:
    try:
        concrete = np.asarray(value, dtype=np.float64)
    except Exception:
        return
    if not np.all(np.isfinite(concrete)):
        raise ValueError(f"{name} must be finite, got {value!r}")


def require_positive_number(name: str, value: float) -> None:
    if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
        raise ValueError(f"{name} must be a positive number, got {value!r}")
