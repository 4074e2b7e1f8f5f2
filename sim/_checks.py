"""Input validation shared by the front end: every error names the parameter and its range."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import ArrayLike


def as_array(name: str, value: ArrayLike, shape: tuple[int | None, ...] | None = None,
             *, allow_inf: bool = False) -> np.ndarray:
    """``value`` as a C-contiguous float64 array, checked for shape and finiteness.

    ``shape`` entries of ``None`` match any length.
    """
    try:
        arr = np.array(value, dtype=np.float64)  # a copy, C-contiguous, 0-d stays 0-d
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be an array of real numbers, got {value!r}") from exc
    if shape is not None:
        ok = arr.ndim == len(shape) and all(
            s is None or s == a for s, a in zip(shape, arr.shape, strict=False))
        if not ok:
            want = "(" + ", ".join("any" if s is None else str(s) for s in shape) + ")"
            raise ValueError(f"{name} must have shape {want}, got {arr.shape}")
    if np.isnan(arr).any():
        raise ValueError(f"{name} contains NaN")
    if not allow_inf and np.isinf(arr).any():
        raise ValueError(f"{name} must be finite, got an infinite value")
    return arr


def per_item(name: str, value: ArrayLike, count: int, *, what: str = "particle") -> np.ndarray:
    """A scalar broadcast to ``(count,)``, or an array of exactly ``count`` values."""
    arr = as_array(name, value, allow_inf=True)
    if arr.ndim == 0:
        arr = np.full(count, float(arr))
    elif arr.shape != (count,):
        raise ValueError(f"{name} must be a scalar or one value per {what} (shape ({count},)), "
                         f"got shape {arr.shape}")
    if np.isinf(arr).any():
        raise ValueError(f"{name} must be finite, got an infinite value")
    return arr


def non_negative(name: str, arr: np.ndarray) -> np.ndarray:
    if (arr < 0).any():
        raise ValueError(f"{name} must be >= 0, got {np.min(arr)!r}")
    return arr


def in_unit_interval(name: str, x: float) -> float:
    x = real(name, x)
    if not 0.0 <= x <= 1.0:
        raise ValueError(f"{name} must lie in [0, 1], got {x!r}")
    return x


def real(name: str, x: Any) -> float:
    """``x`` as a finite float."""
    try:
        xf = float(x)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a real number, got {x!r}") from exc
    if not math.isfinite(xf):
        raise ValueError(f"{name} must be finite, got {xf!r}")
    return xf


def positive(name: str, x: Any) -> float:
    xf = real(name, x)
    if xf <= 0.0:
        raise ValueError(f"{name} must be > 0 and finite, got {xf!r}")
    return xf


def vector(name: str, value: ArrayLike, dims: tuple[int, ...] = (2, 3)) -> np.ndarray:
    arr = as_array(name, value)
    if arr.ndim != 1 or arr.shape[0] not in dims:
        allowed = " or ".join(str(d) for d in dims)
        raise ValueError(f"{name} must be a vector of length {allowed}, got shape {arr.shape}")
    return arr
