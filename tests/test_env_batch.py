"""``sim.batch.BatchSystem``: copies stepped together equal copies stepped alone, bit for bit."""

from __future__ import annotations

import numpy as np
import pytest

import sim
from sim.batch import FIXED_STEP_METHODS, BatchSystem
from sim.kernels.layout import PP_DRAG, SP_KS
from sim.threads import available_cores


def chain(n: int = 6, ks: float = 200.0, friction: float = 0.5) -> sim.ParticleSystem:
    x = np.stack([np.arange(n) * 0.1, np.zeros(n)], axis=1)
    ps = sim.ParticleSystem(x, m=0.1)
    pairs = np.stack([np.arange(n - 1), np.arange(1, n)], axis=1)
    ps.add(sim.Gravity((0.0, -9.81)), sim.ViscousDrag(0.05),
           sim.DampedSprings(pairs, ks, 0.5), sim.ControlForce(),
           sim.Plane((0.0, 0.0), (0.0, 1.0), 0.3, friction))
    return ps


def randomised(B: int, seed: int = 0, friction: float = 0.5, **kw: int | None) -> BatchSystem:
    rng = np.random.default_rng(seed)
    bs = BatchSystem(chain(friction=friction), B, **kw)
    bs.Y[:, :, 1] = rng.normal(size=bs.Y[:, :, 1].shape)
    bs.ctrl[:] = rng.normal(size=bs.ctrl.shape)
    bs.pp[:, PP_DRAG] = rng.uniform(0.0, 0.2, size=(B, 1))
    bs.sp_par[:, SP_KS] = rng.uniform(50.0, 400.0, size=(B, 1))
    return bs


@pytest.mark.parametrize("method", FIXED_STEP_METHODS)
def test_batch_equals_single_systems(method: str) -> None:
    friction = 0.0 if method == "yoshida4" else 0.5  # yoshida4 refuses friction
    bs = randomised(5, friction=friction)
    singles = []
    for b in range(5):
        ps = chain(friction=friction)
        ps.set_state(bs.Y[b].ravel())
        ps.set_control(bs.ctrl[b])
        ps.packed().pp[...] = bs.pp[b]
        ps.packed().sp_par[...] = bs.sp_par[b]
        singles.append(ps)
    for _ in range(3):
        assert not bs.advance(0.002, 5, method).any()
        for ps in singles:
            ps.run(0.01, 0.002, method)
    for b, ps in enumerate(singles):
        assert np.array_equal(bs.Y[b], ps._Y), (method, b)
        assert bs.t[b] == ps.t


def test_parallel_serial_and_thread_count_agree() -> None:
    runs = []
    for threads in (1, 2, 3, 7, 37, 64, None):
        bs = randomised(37, num_threads=threads)
        for _ in range(4):
            bs.advance(0.002, 5, "rk4")
        runs.append((bs.Y.copy(), bs.t.copy(), bs.status, bs.steps_done))
    for other in runs[1:]:
        for a, b in zip(runs[0], other, strict=True):
            assert np.array_equal(a, b)


def test_a_diverging_copy_is_reported_the_same_on_any_thread_count() -> None:
    results = []
    for threads in (1, 2, 5):
        bs = randomised(11, num_threads=threads)
        bs.sp_par[3, SP_KS] *= 1e6  # copy 3 only: stiff far beyond rk4's stable step
        diverged = bs.advance(0.002, 20, "rk4")
        results.append((diverged, bs.Y.copy(), bs.t.copy()))
        assert diverged.tolist() == [b == 3 for b in range(11)]
    for other in results[1:]:
        for a, b in zip(results[0], other, strict=True):
            assert np.array_equal(a, b)


def test_automatic_threads_start_serial_and_take_more_once_a_step_costs_enough() -> None:
    from sim.batch import PARALLEL_MIN_SECONDS

    bs = randomised(8)
    assert bs.num_threads is None and bs.threads_for(5) == 1  # nothing measured yet
    bs.advance(0.002, 5, "rk4")  # compiles or loads: not a measurement
    assert bs.threads_for(5) == 1
    bs.advance(0.002, 5, "rk4")
    assert bs._serial_cost > 0.0
    steps = int(PARALLEL_MIN_SECONDS / (bs._serial_cost * bs.num)) + 1
    assert bs.threads_for(steps) == min(available_cores(), bs.num)
    assert BatchSystem(chain(), 3, num_threads=8).threads_for(1) == 3  # one copy per thread


def test_automatic_threads_take_the_faster_way_and_recheck_the_other() -> None:
    from sim import batch as batch_module

    bs = randomised(8)
    bs.advance(0.002, 5, "rk4")  # compiles or loads
    bs.advance(0.002, 5, "rk4")  # timed serially
    steps = int(batch_module.PARALLEL_MIN_SECONDS / (bs._serial_cost * bs.num)) + 1
    cores = min(available_cores(), bs.num)
    if cores == 1:
        pytest.skip("one core: an automatic batch never threads")
    assert bs.threads_for(steps) == cores  # threads not timed yet: tried
    # the threaded advances timed slower than the serial ones (the other cores busy): serial,
    # but every RECHECK_EVERY-th advance threaded again, so an idle machine is noticed
    bs._serial_recent, bs._threaded_recent = 1e-6, 2e-6
    ways = []
    for k in range(2 * batch_module.RECHECK_EVERY):
        bs._auto_calls = k
        ways.append(bs.threads_for(steps))
    assert ways.count(cores) == 2 and ways[batch_module.RECHECK_EVERY - 1] == cores
    assert set(ways) == {1, cores}
    # threaded faster (an idle machine): threads, with a serial recheck as often
    bs._threaded_recent = 0.5e-6
    ways = []
    for k in range(2 * batch_module.RECHECK_EVERY):
        bs._auto_calls = k
        ways.append(bs.threads_for(steps))
    assert ways.count(1) == 2 and ways[batch_module.RECHECK_EVERY - 1] == 1
    assert bs.threads_for(0) == 1  # an advance too cheap for threads, whatever was timed


def test_automatic_threads_time_both_ways_and_give_the_same_bits() -> None:
    from sim import batch as batch_module

    auto, serial = randomised(16), randomised(16, num_threads=1)
    auto.advance(0.002, 5, "rk4")
    auto.advance(0.002, 5, "rk4")
    serial.advance(0.002, 10, "rk4")
    steps = int(batch_module.PARALLEL_MIN_SECONDS / (auto._serial_cost * auto.num)) + 1
    for _ in range(batch_module.RECHECK_EVERY + 3):
        auto.advance(0.002, steps, "rk4")
        serial.advance(0.002, steps, "rk4")
    assert auto._serial_recent > 0.0
    if min(available_cores(), auto.num) > 1:
        assert auto._threaded_recent > 0.0 and auto._pooled
    assert np.array_equal(auto.Y, serial.Y) and np.array_equal(auto.t, serial.t)


def test_copy_position_does_not_matter() -> None:
    bs = randomised(8)
    flipped = randomised(8)
    for name in ("Y", "ctrl", "pp", "sp_par"):
        getattr(flipped, name)[...] = getattr(bs, name)[::-1]
    bs.advance(0.002, 10, "verlet")
    flipped.advance(0.002, 10, "verlet")
    assert np.array_equal(bs.Y, flipped.Y[::-1])


def test_per_copy_divergence_status() -> None:
    bs = BatchSystem(chain(), 3)
    bs.Y[:, :, 1] = 0.1
    bs.sp_par[1, SP_KS] = 1e9  # far beyond symplectic Euler's bound at this dt
    before = bs.Y[1].copy()
    status = bs.advance(0.01, 50, "symplectic_euler")
    assert status.tolist() == [False, True, False]
    assert np.isfinite(bs.Y).all()
    assert bs.steps_done[1] < 50 and bs.steps_done[0] == 50
    assert bs.t[1] == pytest.approx(0.01 * bs.steps_done[1])
    assert not np.array_equal(before, bs.Y[1]) or bs.steps_done[1] == 0


def test_over_shares_the_system() -> None:
    ps = chain()
    ps.set_control(np.ones((6, 2)))
    ref = chain()
    ref.set_control(np.ones((6, 2)))
    bs = BatchSystem.over(ps)
    bs.advance(0.002, 7, "rk4")
    ref.run(0.014, 0.002, "rk4")
    assert np.array_equal(ps._Y, ref._Y)
    assert ps.t == bs.t[0] == pytest.approx(0.014)


def test_bad_arguments() -> None:
    with pytest.raises(ValueError, match="num"):
        BatchSystem(chain(), 0)
    with pytest.raises(ValueError, match="unknown or adaptive"):
        BatchSystem(chain(), 2).advance(0.01, 1, "leapfrog")
    for method in sim.ADAPTIVE_METHODS:
        with pytest.raises(ValueError, match="unknown or adaptive"):
            BatchSystem(chain(), 2).advance(0.01, 1, method)
    with pytest.raises(ValueError, match="dt"):
        BatchSystem(chain(), 2).advance(-1.0)


def test_batches_leave_other_openmp_users_thread_count_alone() -> None:
    """Starting numba's OpenMP pool resets the thread count torch shares; batches on one thread
    or several (Python threads, ``sim.threads``) must not start it (a fresh process, since this
    one's pool may have started already)."""
    import subprocess
    import sys
    code = (
        "import torch; torch.set_num_threads(1)\n"
        "import gymnasium as gym, numpy as np, particle_env\n"
        "assert torch.get_num_threads() == 1  # a training script reads it: torch's pool is up\n"
        "envs = gym.make_vec('particle_env/ChainReach-v0', num_envs=4,\n"
        "                    vectorization_mode='vector_entry_point', num_threads=2)\n"
        "print(torch.get_num_threads())\n"
        "envs.reset(seed=0)\n"
        "envs.step(np.zeros(envs.action_space.shape, dtype=np.float32))\n"
        "print(torch.get_num_threads())\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split()[-2:] == ["1", "1"], out.stdout + out.stderr


def test_the_chunk_pool_runs_every_chunk_once_and_raises_a_chunk_s_error_after_all_ran() -> None:
    from sim.threads import ChunkPool

    pool = ChunkPool(3)
    seen: list[int] = []
    pool.run(seen.append, 10)
    assert sorted(seen) == list(range(10))

    def fails_on_4(c: int) -> None:
        seen.append(c)
        if c == 4:
            raise RuntimeError("chunk 4")

    seen.clear()
    with pytest.raises(RuntimeError, match="chunk 4"):
        pool.run(fails_on_4, 8)
    assert sorted(seen) == list(range(8))
    seen.clear()
    pool.run(seen.append, 2)  # the pool still works after an error
    assert sorted(seen) == [0, 1]
