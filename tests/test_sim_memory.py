"""The arrays the kernels stream through start on a cache line (see ``sim.aligned``)."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import DIMS

import sim
from sim import aligned
from sim.batch import BatchSystem


def _offset(a: np.ndarray) -> int:
    return a.ctypes.data % aligned.ALIGN


@pytest.mark.parametrize("shape", [7, (3,), (2, 3), (11, 1024, 2, 2), (5, 1, 3), (0, 3), (4, 0)])
@pytest.mark.parametrize("dtype", [np.float64, np.int64, np.float32])
def test_aligned_arrays_are_c_ordered_of_the_asked_shape_and_start_on_a_cache_line(
        shape: int | tuple[int, ...], dtype: type) -> None:
    for _ in range(8):  # the allocator hands out varied addresses; each must be realigned
        z = aligned.zeros(shape, dtype)
        assert z.shape == np.zeros(shape).shape and z.dtype == dtype and z.flags.c_contiguous
        assert z.flags.writeable and not z.any()
        if z.size:
            assert _offset(z) == 0
    a = np.arange(24.0).reshape(2, 3, 4)[:, ::2]
    c = aligned.copy(a)
    np.testing.assert_array_equal(c, a)
    assert c.flags.c_contiguous and _offset(c) == 0


@pytest.mark.parametrize("d", DIMS)
@pytest.mark.parametrize("n", [1, 3, 1000, 1024])
def test_system_and_batch_arrays_start_on_a_cache_line(n: int, d: int) -> None:
    ps = sim.ParticleSystem(np.random.default_rng(n).normal(size=(n, d)), m=1.0)
    ps.add(sim.Gravity(np.ones(d)), sim.ViscousDrag(0.1))
    _, pp, _, _, ctrl, *_, work, fxv = ps.kernel_args
    for name, arr in {"state": ps.state_view, "pp": pp, "ctrl": ctrl, "work": work,
                      "fxv": fxv}.items():
        assert _offset(arr) == 0, name
    bs = BatchSystem(ps, 3)
    for name in ("Y", "pp", "ctrl", "work", "fxv"):
        assert _offset(getattr(bs, name)) == 0, name
    state = ps.get_state()
    ps.set_state(state[::-1].copy())  # set_state writes into the aligned array, never swaps it
    assert _offset(ps.state_view) == 0
