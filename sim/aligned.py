"""Arrays aligned to a cache line, for the arrays the kernels stream through.

NumPy aligns its data to 16 bytes only. The kernels' flat loops move 32-byte vectors, and on an
array that starts 16 bytes off a 32-byte boundary every other vector straddles two cache lines:
a gravity-only RK4 step at n = 1,024 took 1.4x as long when the scratch states happened to be
allocated that way (measured over 30 random placements here; the allocator decides, so the cost
came and went between runs). Starting every such array on a 64-byte boundary removes that.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import DTypeLike

ALIGN = 64  # bytes: a cache line, and a whole number of AVX-512 vectors


def empty(shape: int | tuple[int, ...], dtype: DTypeLike = np.float64) -> np.ndarray:
    """``np.empty(shape, dtype)`` whose data starts on an ``ALIGN``-byte boundary (C order)."""
    dt = np.dtype(dtype)
    count = int(np.prod(shape, dtype=np.int64))
    buf = np.empty(count * dt.itemsize + ALIGN, dtype=np.uint8)
    start = -buf.ctypes.data % ALIGN
    return buf[start:start + count * dt.itemsize].view(dt).reshape(shape)


def zeros(shape: int | tuple[int, ...], dtype: DTypeLike = np.float64) -> np.ndarray:
    """``np.zeros(shape, dtype)`` on an ``ALIGN``-byte boundary."""
    out = empty(shape, dtype)
    out[...] = 0
    return out


def copy(a: np.ndarray) -> np.ndarray:
    """A C-ordered copy of ``a`` on an ``ALIGN``-byte boundary."""
    out = empty(a.shape, a.dtype)
    out[...] = a
    return out
