"""Input validation shared by the front end: every error names the parameter and its range."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import ArrayLike


def as_array(name: str, value: ArrayLike, shape: tuple[int | None, ...] | None = None,
             *, allow_inf: bool = False, allowed: str | None = None) -> np.ndarray:
    """``value`` as a C-contiguous float64 array, checked for shape and finiteness.

    ``shape`` entries of ``None`` match any length; ``allowed`` is the range a NaN error names
    (by default finite, or a real number or inf).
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
    if allowed is None:
        allowed = "a real number or inf" if allow_inf else "finite"
    if np.isnan(arr).any():
        raise ValueError(f"{name} must be {allowed}, got NaN{_where(arr, np.isnan(arr))}")
    if not allow_inf and np.isinf(arr).any():
        raise ValueError(f"{name} must be finite, got inf{_where(arr, np.isinf(arr))}")
    return arr


def _where(arr: np.ndarray, bad: np.ndarray) -> str:
    """`` at index i`` of the first bad entry of an array ('' for a scalar)."""
    if arr.ndim == 0:
        return ""
    first = tuple(int(i) for i in np.argwhere(bad)[0])
    return f" at index {first[0] if len(first) == 1 else first}"


def per_item(name: str, value: ArrayLike, count: int, *, what: str = "particle") -> np.ndarray:
    """A scalar broadcast to ``(count,)``, or an array of exactly ``count`` values."""
    arr = as_array(name, value, allow_inf=True, allowed="finite")
    if arr.ndim == 0:
        arr = np.full(count, float(arr))
    elif arr.shape != (count,):
        raise ValueError(f"{name} must be a scalar or one value per {what} (shape ({count},)), "
                         f"got shape {arr.shape}")
    if np.isinf(arr).any():
        raise ValueError(f"{name} must be finite, got inf{_where(arr, np.isinf(arr))}")
    return arr


def non_negative(name: str, arr: np.ndarray) -> np.ndarray:
    if (arr < 0).any():
        raise ValueError(f"{name} must be >= 0, got {np.min(arr)!r}")
    return arr


def in_unit_interval(name: str, x: float) -> float:
    return real(name, x, "in [0, 1]", lambda v: 0.0 <= v <= 1.0)


def at_least_zero(name: str, x: Any) -> float:
    """``x`` as a finite float >= 0."""
    return real(name, x, "finite and >= 0", lambda v: v >= 0.0)


def real(name: str, x: Any, allowed: str = "finite",
         ok: Callable[[float], bool] = lambda v: True) -> float:
    """``x`` as a finite float for which ``ok`` holds; the error names the ``allowed`` range."""
    try:
        xf = float(x)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a real number, {allowed}; got {x!r}") from exc
    if not (math.isfinite(xf) and ok(xf)):
        raise ValueError(f"{name} must be {allowed}, got {xf!r}")
    return xf


def positive(name: str, x: Any) -> float:
    return real(name, x, "> 0 and finite", lambda v: v > 0.0)


def vector(name: str, value: ArrayLike, dims: tuple[int, ...] = (2, 3)) -> np.ndarray:
    arr = as_array(name, value)
    if arr.ndim != 1 or arr.shape[0] not in dims:
        allowed = " or ".join(str(d) for d in dims)
        raise ValueError(f"{name} must be a vector of length {allowed}, got shape {arr.shape}")
    return arr
