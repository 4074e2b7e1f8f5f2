"""The validation vocabulary of ``sim`` and ``particle_env``: one way to take a value from a user.

Every function takes the parameter's ``name`` and the value, returns it in the one type the code
uses (a Python ``float`` or ``int``, or a fresh C-contiguous array that the caller owns), and
otherwise raises ``ValueError`` with a message naming the parameter, the allowed range and what
it got. Values are taken as real numbers only: ``bool``, strings, ``None`` and complex numbers
are refused (NumPy would turn ``True`` into 1.0, ``"2"`` into 2.0 and drop an imaginary part
with only a warning). Checks run where a value is taken (a constructor, ``add``, a setter,
``reset``), never per step.

Each check has a fast path for the common inputs (a Python ``float``; a list of floats; a
float64 or int64 ndarray of at most ``SMALL`` entries of the expected shape, checked entry by
entry in Python rather than with NumPy calls, which cost about a microsecond each however small
the array). A fast path only ever accepts, and returns what the general path would return for
that input; anything it does not accept goes the general way, which raises the errors.

- scalars: ``real``, ``positive``, ``non_negative``, ``in_range``, ``in_unit_interval``,
  ``mass``, ``integer``, ``one_of``; ``end_time`` (an advance whose end time stays finite);
- arrays: ``as_array`` (real, finite, a shape), ``per_item`` (a scalar or one per item),
  ``non_negative_array``, ``index_array`` (integer indices in a range), ``vector`` and
  ``unit_vector`` (a direction, normalised without overflow or underflow).
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Callable, Iterable
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

#: the most steps one call may take (``run``'s ``duration / dt``, ``substeps``, ``max_steps``,
#: a batch's ``nsteps``): step counts stay exact integers in float64 arithmetic below 2**53, and
#: at a nanosecond per step 2**53 steps would take a hundred days
MAX_STEPS = 2**53

#: the least mass (kg) a particle may have: 1 / m must be finite (about 5.56e-309, subnormal)
MIN_MASS = float(np.nextafter(1.0 / np.finfo(np.float64).max, np.inf))

#: the most copies a ``BatchSystem`` may hold: copy indices stay int32-sized, and at this many
#: even a one-particle scene's per-copy arrays (about a kilobyte) would pass two terabytes
MAX_COPIES = 2**31

#: the most particles an environment's size argument (``n_particles``, ``n_side**2``) may ask
#: for: the scene, its kernels' scratch and the float32 observations of 2**20 particles take a
#: few hundred megabytes; far more would exhaust a machine's memory (a NumPy ``MemoryError``
#: that names no parameter, or the process killed by the OS) instead of raising this error
MAX_ENV_PARTICLES = 2**20

#: the largest time span (s) that no finite time can overflow: t + span rounds to at most the
#: largest float64 for any finite t when span < 2**970, half the spacing of floats there
SAFE_SPAN = 2.0**970

_F64 = np.dtype(np.float64)
_I64 = np.dtype(np.int64)

#: arrays of at most this many entries take the fast paths: their entries are checked in a
#: Python loop over a list (about 30 ns an entry) instead of by NumPy calls (about 1 us each)
SMALL = 64

_isfinite = math.isfinite
_isnan = math.isnan
_below_zero = (0.0).__gt__  # 0.0 > v: True for v < 0, False for NaN (as NumPy's v < 0)
_REAL_KINDS = "iuf"  # NumPy dtype kinds taken as real numbers: signed, unsigned, float
_KIND_NAMES = {"b": "booleans", "c": "complex numbers", "U": "strings", "S": "bytes",
               "M": "datetimes", "m": "timedeltas", "V": "raw bytes"}


def _scalar(x: Any) -> float | None:
    """``x`` as a float if it is a real number (not a bool), else None; inf for a Python int
    too large for float64."""
    if isinstance(x, (bool, np.bool_)):
        return None
    if isinstance(x, numbers.Real):
        try:
            return float(x)
        except OverflowError:
            return math.inf if x > 0 else -math.inf
    if isinstance(x, np.ndarray) and x.ndim == 0 and x.dtype.kind in _REAL_KINDS:
        return float(x)
    return None


def _any(v: float) -> bool:
    """``real``'s default test: any finite value (its fast path knows it by identity)."""
    return True


def real(name: str, x: Any, allowed: str = "finite",
         ok: Callable[[float], bool] = _any) -> float:
    """``x`` as a finite float for which ``ok`` holds; the error names the ``allowed`` range."""
    if type(x) is float and ok is _any and _isfinite(x):
        return x
    xf = x if type(x) is float else _scalar(x)
    if xf is None:
        raise ValueError(f"{name} must be a real number, {allowed}; got {x!r}")
    if not (math.isfinite(xf) and ok(xf)):
        raise ValueError(f"{name} must be {allowed}, got {xf!r}")
    return xf


def positive(name: str, x: Any, unit: str = "") -> float:
    """``x`` as a finite float > 0."""
    if type(x) is float and 0.0 < x < math.inf:
        return x
    return real(name, x, "finite and > 0" + _unit(unit), lambda v: v > 0.0)


def non_negative(name: str, x: Any, unit: str = "") -> float:
    """``x`` as a finite float >= 0."""
    if type(x) is float and 0.0 <= x < math.inf:
        return x
    return real(name, x, "finite and >= 0" + _unit(unit), lambda v: v >= 0.0)


def in_range(name: str, x: Any, lo: float, hi: float, unit: str = "") -> float:
    """``x`` as a float in the closed interval [lo, hi]."""
    if type(x) is float and lo <= x <= hi and _isfinite(x):
        return x
    return real(name, x, f"in [{lo:g}, {hi:g}]" + _unit(unit), lambda v: lo <= v <= hi)


def mass(name: str, x: Any) -> float:
    """``x`` as a finite mass (kg) of at least ``MIN_MASS``, so that 1 / m is finite."""
    if type(x) is float and MIN_MASS <= x < math.inf:
        return x
    return real(name, x, f"finite and >= {MIN_MASS:.3g} (kg, the least mass whose inverse is "
                "finite in float64)", lambda v: v >= MIN_MASS)


def in_unit_interval(name: str, x: Any) -> float:
    """``x`` as a float in [0, 1]."""
    return in_range(name, x, 0.0, 1.0)


def _unit(unit: str) -> str:
    return f" ({unit})" if unit else ""


def integer(name: str, x: Any, lo: int | None = None, hi: int | None = None) -> int:
    """``x`` as an int in [lo, hi] (either end may be open); floats, even 2.0, are refused."""
    if type(x) is int and (lo is None or x >= lo) and (hi is None or x <= hi):
        return x
    if lo is not None and hi is not None:
        allowed = f"an integer in [{lo}, {_count(hi)}]"
    elif lo is not None:
        allowed = f"an integer >= {lo}"
    elif hi is not None:
        allowed = f"an integer <= {_count(hi)}"
    else:
        allowed = "an integer"
    if isinstance(x, (bool, np.bool_)) or not isinstance(x, numbers.Integral):
        raise ValueError(f"{name} must be {allowed}, got {x!r}")
    xi = int(x)
    if (lo is not None and xi < lo) or (hi is not None and xi > hi):
        raise ValueError(f"{name} must be {allowed}, got {_int_text(xi)}")
    return xi


def _count(k: int) -> str:
    """A bound as a message states it: a large power of two as ``2**p``."""
    if k >= 2**20 and k & (k - 1) == 0:
        return f"2**{k.bit_length() - 1}"
    return str(k)


def _int_text(k: int) -> str:
    """An integer as a message states it: a huge one (10**400) by its size, not its digits."""
    if abs(k) < 10**30:
        return repr(k)
    digits = len(str(abs(k))) if k.bit_length() < 10_000 else round(k.bit_length() * 0.30103) + 1
    return f"{'-' if k < 0 else ''}an integer of {digits} digits (about 10**{digits - 1})"


def end_time(name: str, t: float, span: float, what: str | None = None) -> float:
    """``t + span`` (s), the end of an advance of ``span`` seconds (>= 0) from the time ``t``,
    unless it overflows float64; else ``ValueError`` naming ``name``, the argument that sets
    the span (``what`` says how, ``dt * nsteps`` say; default ``name``). A NaN ``t`` (written
    into a batch's time in place) is passed through: the kernels report that copy."""
    end = t + span
    if end != math.inf and span != math.inf:
        return end
    what = name if what is None else what
    biggest = float(np.finfo(np.float64).max)
    room = min(biggest, biggest - t)  # (for t < 0 the difference overflows)
    raise ValueError(f"{what} must be at most {room:.6g} s from t = {t:.6g} s, so that the end "
                     f"time t + {what} stays finite in float64; got {what} = {span:.6g} s")


def one_of(name: str, x: Any, choices: Iterable[Any]) -> Any:
    """The one of ``choices`` that ``x`` equals, compared by type and value: 2.0 and True are
    not 2, but NumPy's integers and strings count as Python's."""
    options = tuple(choices)
    if isinstance(x, str):
        x = str(x)
    elif isinstance(x, numbers.Integral) and not isinstance(x, (bool, np.bool_)):
        x = int(x)
    for c in options:
        if type(x) is type(c) and x == c:
            return c
    text = ", ".join(repr(c) for c in options)
    raise ValueError(f"{name} must be one of {text}; got {x!r}")


def as_array(name: str, value: ArrayLike, shape: tuple[int | None, ...] | None = None,
             *, allow_inf: bool = False, allowed: str | None = None,
             note: str = "", copy: bool = True) -> np.ndarray:
    """``value`` as a fresh C-contiguous float64 array, checked for type, shape and finiteness.

    ``shape`` entries of ``None`` match any length; ``allowed`` is the range a NaN error names
    (by default finite, or a real number or inf); ``note`` follows the shape in a shape error.
    The result is a copy, so that changing the caller's array later changes nothing here;
    with ``copy=False`` (for a value read at once and not kept) a float64 ndarray may come back
    as it is, in whatever memory order it has.
    """
    flat = _small_floats(value, shape)
    if flat is not None:
        if all(map(_isfinite, flat)) or (allow_inf and not any(map(_isnan, flat))):
            return value.copy() if copy else value
    elif type(value) is float:
        if (shape is None or shape == ()) and (_isfinite(value) or (allow_inf and value == value)):
            return np.array(value)
    elif type(value) in (list, tuple) and len(value) <= SMALL \
            and all(type(e) is float for e in value):  # a Python list of floats
        if (shape is None or _fits(shape, (len(value),))) and (
                all(map(_isfinite, value)) or (allow_inf and not any(map(_isnan, value)))):
            return np.array(value)
    if type(value) is np.ndarray and value.dtype == _F64 and value.shape == shape:
        # a float64 array of the very shape
        arr = np.array(value, order="C") if copy else value
    else:
        arr = _real_array(name, value)
        if shape is not None:
            ok = arr.ndim == len(shape) and all(
                s is None or s == a for s, a in zip(shape, arr.shape, strict=False))
            if not ok:
                raise ValueError(f"{name} must have shape {_shape_text(shape)}{note}, got "
                                 f"{arr.shape}")
    if np.isfinite(arr).all():
        return arr
    if allowed is None:
        allowed = "a real number or inf" if allow_inf else "finite"
    nan = np.isnan(arr)
    if nan.any():
        raise ValueError(f"{name} must be {allowed}, got NaN{_where(arr, nan)}")
    if not allow_inf:
        inf = np.isinf(arr)
        if inf.any():
            raise ValueError(f"{name} must be finite, got inf{_where(arr, inf)}")
    return arr


def _fits(shape: tuple[int | None, ...], actual: tuple[int, ...]) -> bool:
    """Whether an array's ``actual`` shape is ``shape`` (``None`` entries: any length)."""
    if actual == shape:
        return True
    if len(actual) != len(shape):
        return False
    i = 0
    for s in shape:  # an index, not zip: half the cost on these short tuples
        if s is not None and s != actual[i]:
            return False
        i += 1
    return True


def _small_floats(value: object, shape: tuple[int | None, ...] | None) -> list[float] | None:
    """The entries of ``value`` as a flat list if it is a float64 ndarray (not a subclass) of
    at most ``SMALL`` entries and of ``shape`` (``None``: any), the fast paths' input; else
    ``None``."""
    if (type(value) is np.ndarray and value.dtype is _F64 and value.size <= SMALL
            and (shape is None or _fits(shape, value.shape))):
        return value.ravel().tolist()
    return None


def _filled(count: int, x: float) -> np.ndarray:
    """``np.full(count, x)`` for a float ``x``, at a third of its cost."""
    out = np.empty(count)
    out.fill(x)
    return out


def _shape_text(shape: tuple[int | None, ...]) -> str:
    """``(n, 2)``-style text of a shape, ``None`` entries as "any"; ``(3,)`` for one entry."""
    parts = ["any" if s is None else str(s) for s in shape]
    return "(" + ", ".join(parts) + ("," if len(parts) == 1 else "") + ")"


def _real_array(name: str, value: ArrayLike) -> np.ndarray:
    """A float64 copy of ``value``, refusing booleans, complex numbers, strings and objects that
    are not real numbers (NumPy would convert most of them silently, and a bool in a list of
    floats without a word)."""
    try:
        raw = np.asarray(value)
    except (TypeError, ValueError) as exc:  # ragged nested lists
        raise ValueError(f"{name} must be an array of real numbers, got {value!r}") from exc
    kind = raw.dtype.kind
    if kind in _REAL_KINDS and isinstance(value, (list, tuple)):
        kind = "O"  # a Python sequence may hide bools among the numbers: look at each entry
        raw = np.asarray(value, dtype=object)
    if kind == "O":
        if not all(_scalar(e) is not None for e in raw.flat):
            raise ValueError(f"{name} must be an array of real numbers, got {value!r}")
    elif kind not in _REAL_KINDS:
        what = _KIND_NAMES.get(kind, f"dtype {raw.dtype}")
        raise ValueError(f"{name} must be an array of real numbers, got {what}: {value!r}")
    try:
        return np.array(raw, dtype=np.float64, order="C")  # a copy, even of a float64 array
    except OverflowError as exc:  # a Python int beyond float64 in an object array
        raise ValueError(f"{name} must be finite, got {value!r}") from exc


def _where(arr: np.ndarray, bad: np.ndarray) -> str:
    """`` at index i`` of the first bad entry of an array ('' for a scalar)."""
    if arr.ndim == 0:
        return ""
    first = tuple(int(i) for i in np.argwhere(bad)[0])
    return f" at index {first[0] if len(first) == 1 else first}"


def per_item(name: str, value: ArrayLike, count: int, *, what: str = "particle") -> np.ndarray:
    """A finite scalar broadcast to ``(count,)``, or an array of exactly ``count`` finite
    values (a copy)."""
    if type(value) is float:
        if _isfinite(value):
            return _filled(count, value)
    else:
        flat = _small_floats(value, None)
        if flat is not None and all(map(_isfinite, flat)):
            assert isinstance(value, np.ndarray)
            if value.ndim == 0:
                return _filled(count, flat[0])
            if value.shape == (count,):
                return value.copy()
    arr = as_array(name, value, allow_inf=True, allowed="finite")
    if arr.ndim == 0:
        arr = np.full(count, float(arr))
    elif arr.shape != (count,):
        raise ValueError(f"{name} must be a scalar or one value per {what} (shape ({count},)), "
                         f"got shape {arr.shape}")
    if np.isinf(arr).any():
        raise ValueError(f"{name} must be finite, got inf{_where(arr, np.isinf(arr))}")
    return arr


def non_negative_array(name: str, arr: np.ndarray) -> np.ndarray:
    """``arr`` unchanged if every entry is >= 0."""
    if arr.dtype is _F64 and arr.size <= SMALL:
        if not any(map(_below_zero, arr.ravel().tolist())):
            return arr
    if (arr < 0).any():
        raise ValueError(f"{name} must be >= 0, got {float(np.min(arr))!r}")
    return arr


def non_negative_per_item(name: str, value: ArrayLike, count: int, *,
                          what: str = "particle") -> np.ndarray:
    """``non_negative_array(name, per_item(name, value, count, what=what))``: a finite scalar
    >= 0 broadcast to ``(count,)``, or ``count`` such values (a copy)."""
    if type(value) is float and 0.0 <= value < math.inf:
        return _filled(count, value)
    return non_negative_array(name, per_item(name, value, count, what=what))


def index_array(name: str, value: ArrayLike, shape: tuple[int | None, ...],
                count: int | None = None, *, copy: bool = True,
                single: bool = False) -> np.ndarray:
    """``value`` as a C-contiguous int64 array of ``shape`` (``None``: any length) whose
    entries index ``count`` items (in [0, count - 1]; any integer when ``count`` is None).

    A fresh copy, unless ``copy=False`` (for indices used at once and not kept, an int64
    array may then come back as it is). An empty list is taken whatever its dtype (``[]`` is
    float64 to NumPy). With ``single`` (for ``shape`` ``(None,)``) one index, a scalar, is
    taken as the array of that index. Anything NumPy cannot make an array of (ragged lists)
    is refused as not an array of integer indices.
    """
    if (type(value) is np.ndarray and value.dtype is _I64 and 0 < value.size <= SMALL
            and _fits(shape, value.shape)):
        if count is not None:
            flat = value.ravel().tolist()
            if not (min(flat) >= 0 and max(flat) < count):
                return _checked_indices(name, value, shape, count, copy, single)
        return value.copy() if copy or not value.flags.c_contiguous else value
    if single and type(value) is int and 0 <= value and (count is None or value < count):
        return np.array([value], dtype=np.int64)
    return _checked_indices(name, value, shape, count, copy, single)


def _checked_indices(name: str, value: ArrayLike, shape: tuple[int | None, ...],
                     count: int | None, copy: bool, single: bool = False) -> np.ndarray:
    """``index_array`` for any input (its general path, which raises its errors)."""
    if isinstance(value, np.ndarray):
        raw = value
    else:
        try:
            raw = np.asarray(value)
        except (TypeError, ValueError, OverflowError) as exc:  # ragged nested lists
            raise ValueError(f"{name} must be an array of integer indices of shape "
                             f"{_shape_text(shape)}, got {value!r}") from exc
    if single and raw.ndim == 0:
        raw = raw.reshape(1)
    if raw.size == 0:
        raw = np.zeros([0 if s is None else s for s in shape], dtype=np.int64)
    if raw.ndim != len(shape) or any(s is not None and s != a
                                     for s, a in zip(shape, raw.shape, strict=False)):
        raise ValueError(f"{name} must have shape {_shape_text(shape)}, got {raw.shape}")
    if raw.dtype.kind not in "iu":
        raise ValueError(f"{name} must hold integer indices, got dtype {raw.dtype}")
    out = (np.array(raw, dtype=np.int64, order="C") if copy  # a copy the caller cannot change
           else np.ascontiguousarray(raw, dtype=np.int64))
    if count is not None and out.size and (out.min() < 0 or out.max() >= count):
        bad = (out < 0) | (out >= count)
        if bad.any():
            where = tuple(int(i) for i in np.argwhere(bad)[0])
            raise ValueError(f"{name}[{where[0] if len(where) == 1 else where}] = "
                             f"{int(out[where])} is out of range: indices must lie in "
                             f"[0, {count - 1}]")
    return out


def vector(name: str, value: ArrayLike, dims: tuple[int, ...] = (2, 3)) -> np.ndarray:
    """A finite 1-D array of one of the lengths ``dims`` (a copy)."""
    arr = as_array(name, value)
    if arr.ndim != 1 or arr.shape[0] not in dims:
        allowed = " or ".join(str(d) for d in dims)
        raise ValueError(f"{name} must be a vector of length {allowed}, got shape {arr.shape}")
    return arr


def unit_vector(name: str, value: ArrayLike, dims: tuple[int, ...] = (2, 3)) -> np.ndarray:
    """``value`` normalised to length 1; any finite non-zero vector is taken, 1e-300 or 1e300
    long alike (it is scaled by its largest entry first, so the norm neither under- nor
    overflows)."""
    arr = vector(name, value, dims)
    big = float(np.max(np.abs(arr)))
    if big == 0.0:
        raise ValueError(f"{name} must be a non-zero vector, got {arr.tolist()}")
    scaled = arr / big
    return scaled / float(np.sqrt(scaled @ scaled))


__all__ = [
    "MAX_COPIES",
    "MAX_ENV_PARTICLES",
    "MAX_STEPS",
    "MIN_MASS",
    "SAFE_SPAN",
    "as_array",
    "end_time",
    "in_range",
    "in_unit_interval",
    "index_array",
    "integer",
    "mass",
    "non_negative",
    "non_negative_array",
    "non_negative_per_item",
    "one_of",
    "per_item",
    "positive",
    "real",
    "unit_vector",
    "vector",
]
