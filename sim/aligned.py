"""Arrays aligned to a cache line, for the arrays the kernels stream through.

NumPy aligns its data to 16 bytes only. The kernels' flat loops move 32-byte vectors, and on an
array that starts 16 bytes off a 32-byte boundary every other vector straddles two cache lines:
a gravity-only RK4 step at n = 1,024 took 1.4x as long when the scratch states happened to be
allocated that way (measured over 30 random placements here; the allocator decides, so the cost
came and went between runs). Starting every such array on a 64-byte boundary removes that.

``carve`` (and ``blocks``) cut several such arrays out of one allocation, laid out once per
set of shapes (``layout``): a small system's state, control force and first packed scene
(``ParticleSystem``), or a scene's parameters and scratch. For a small system the allocations,
not the physics, were most of what building it and taking its first step cost: each aligned
array took ~6 us (``np.prod``, ``ndarray.ctypes``); one allocation carved into five takes ~3 us.
"""

from __future__ import annotations

import ctypes
import functools
import math
from typing import NamedTuple

import numpy as np
from numpy.typing import DTypeLike

ALIGN = 64  # bytes: a cache line, and a whole number of AVX-512 vectors

_F64 = np.dtype(np.float64)
_BYTES = np.dtype(np.uint8)
_SMALL_BYTES = 1 << 16  # allocations carved from a bytearray, larger ones from np.zeros

# bound once: ``carve`` runs for every new system, where each attribute look-up counts
_zeros = np.zeros
_ndarray = np.ndarray
_addressof = ctypes.addressof
_from_buffer = ctypes.c_char.from_buffer

Shape = int | tuple[int, ...]


def address(a: np.ndarray | bytearray) -> int:
    """The address of the first byte of ``a``'s data (a writable buffer of at least one byte);
    ``a.ctypes.data`` builds a ctypes helper object first and costs three times as much."""
    return _addressof(_from_buffer(a))


def _aligned(shape: Shape, dtype: DTypeLike, zero: bool) -> np.ndarray:
    dt = _F64 if dtype is _F64 or dtype is np.float64 else np.dtype(dtype)
    size = (shape if type(shape) is int else math.prod(shape)) * dt.itemsize
    raw = (np.zeros if zero else np.empty)(size + ALIGN, _BYTES)
    return np.ndarray(shape, dt, raw, -address(raw) % ALIGN)


def empty(shape: Shape, dtype: DTypeLike = _F64) -> np.ndarray:
    """``np.empty(shape, dtype)`` whose data starts on an ``ALIGN``-byte boundary (C order)."""
    return _aligned(shape, dtype, False)


def zeros(shape: Shape, dtype: DTypeLike = _F64) -> np.ndarray:
    """``np.zeros(shape, dtype)`` on an ``ALIGN``-byte boundary."""
    return _aligned(shape, dtype, True)


def copy(a: np.ndarray) -> np.ndarray:
    """A C-ordered copy of ``a`` on an ``ALIGN``-byte boundary."""
    out = empty(a.shape, a.dtype)
    out[...] = a
    return out


class Layout(NamedTuple):
    """Float64 arrays one after another in one allocation, each on an ``ALIGN``-byte boundary
    (``layout``): ``nbytes`` in all, and each array's shape and byte offset."""

    nbytes: int
    parts: tuple[tuple[Shape, int], ...]


@functools.lru_cache(maxsize=1024)
def layout(*shapes: Shape) -> Layout:
    """The ``Layout`` of float64 arrays of ``shapes``, each rounded up to whole ``ALIGN``-byte
    lines (remembered: a system's layout depends on its size alone)."""
    parts = []
    total = 0
    for shape in shapes:
        parts.append((shape, total))
        size = (shape if type(shape) is int else math.prod(shape)) * _F64.itemsize
        total += -(-size // ALIGN) * ALIGN
    return Layout(total, tuple(parts))


def carve(plan: Layout) -> list[np.ndarray]:
    """Zeroed C-ordered float64 arrays laid out as ``plan`` says, carved out of one
    allocation: each starts on an ``ALIGN``-byte boundary and none overlaps another. They keep
    the allocation alive together and are freed together."""
    size = plan.nbytes + ALIGN
    # zeroed bytes: a bytearray costs less to make and to view than a NumPy array, while the
    # allocator zeroes them anyway; large ones come from np.zeros (calloc: zero pages for free)
    raw = bytearray(size) if size <= _SMALL_BYTES else _zeros(size, _BYTES)
    start = -_addressof(_from_buffer(raw)) % ALIGN
    return [_ndarray(shape, _F64, raw, start + offset) for shape, offset in plan.parts]


def blocks(*shapes: Shape) -> list[np.ndarray]:
    """``carve(layout(*shapes))``: zeroed float64 arrays of ``shapes`` in one allocation."""
    return carve(layout(*shapes))


class Reserve:
    """Arrays set aside for one later use: ``take`` hands them out once, then ``None``.

    Not part of its owner's state: pickled (and deep-copied) empty, so that a copy allocates
    arrays of its own; a shallow copy shares the reserve, whose arrays still go to one owner.
    """

    __slots__ = ("_arrays",)

    def __init__(self, arrays: list[np.ndarray] | None = None) -> None:
        self._arrays = arrays

    def take(self) -> list[np.ndarray] | None:
        """The arrays, the first time; ``None`` after that (or for an empty reserve)."""
        arrays, self._arrays = self._arrays, None
        return arrays

    def __reduce__(self) -> tuple[type[Reserve], tuple[()]]:
        return (Reserve, ())
