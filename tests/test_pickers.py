"""Pickers (``particle_env.pickers``): a gripped particle follows its picker exactly while the
rest of a rope follows through its springs; a released one falls freely; grips go to the nearest
particle within reach, one picker per particle, lower picker first; pickers never pass the
floor; a batch of copies agrees bitwise with single copies; the state pickles."""

from __future__ import annotations

import pickle

import numpy as np
import pytest

import sim
from particle_env.pickers import Pickers
from sim.batch import BatchSystem

G = 9.81
DT = 0.05  # env step (s)
SUBSTEPS = 10
METHOD = "rk4"
SPACING = 0.05  # rope rest length (m)
MASS = 0.02  # kg per rope particle


def rope(n: int = 6) -> sim.ParticleSystem:
    """A rope of ``n`` particles along x on a floor at z = 0 with friction, under gravity."""
    x = np.zeros((n, 3))
    x[:, 0] = SPACING * np.arange(n)
    ps = sim.ParticleSystem(x, m=MASS)
    pairs = np.stack([np.arange(n - 1), np.arange(1, n)], axis=1)
    ps.add(sim.Gravity((0.0, 0.0, -G)), sim.ViscousDrag(1e-3),
           sim.DampedSprings(pairs, ks=50.0, kd=0.05, rest=SPACING),
           sim.Plane((0.0, 0.0, 0.0), (0.0, 0.0, 1.0), restitution=0.0, friction=0.5))
    return ps


def free_points(x: np.ndarray, gravity: bool = False) -> sim.ParticleSystem:
    """Unconnected particles (1 kg) at ``x`` ``(n, 3)``, without a floor."""
    ps = sim.ParticleSystem(x, m=1.0)
    if gravity:
        ps.add(sim.Gravity((0.0, 0.0, -G)))
    return ps


def step(pk: Pickers, batch: BatchSystem, actions: np.ndarray) -> None:
    """One env step: the pickers act, then the physics runs for DT."""
    pk.apply(actions, batch, DT)
    batch.advance(DT / SUBSTEPS, SUBSTEPS, METHOD)


def act(*pickers: tuple[float, float, float, float]) -> np.ndarray:
    """One copy's action ``(1, 4 P)`` from per-picker ``(dx, dy, dz, grip)``."""
    return np.asarray(pickers, dtype=np.float64).reshape(1, -1)


def test_a_gripped_particle_follows_the_picker_and_the_rope_follows_it() -> None:
    ps = rope()
    batch = BatchSystem.over(ps)
    pk = Pickers(1, 2, picker_speed=0.02, grip_radius=0.03)
    pk.reset(0, [[0.01, 0.0, 0.0], [1.0, 1.0, 0.5]], batch)
    up = act((0.0, 0.0, 1.0, 1.0), (0.0, 0.0, 0.0, -1.0))
    for k in range(10):  # lift particle 0 to 0.2 m
        step(pk, batch, up)
        assert pk.held[0].tolist() == [0, -1]
        np.testing.assert_allclose(ps.x[0], pk.position[0, 0], rtol=0, atol=1e-13)
        assert pk.position[0, 0, 2] == pytest.approx(0.02 * (k + 1), rel=1e-12)
    assert ps.m[0] == np.inf and (ps.m[1:] == MASS).all()
    side = act((1.0, 0.5, 0.0, 1.0), (0.0, 0.0, 0.0, 0.0))
    for _ in range(10):  # then drag it sideways
        step(pk, batch, side)
        np.testing.assert_allclose(ps.x[0], pk.position[0, 0], rtol=0, atol=1e-13)
    for _ in range(20):  # and hold it still while the rope settles
        step(pk, batch, act((0.0, 0.0, 0.0, 1.0), (0.0, 0.0, 0.0, 0.0)))
    np.testing.assert_allclose(ps.x[0], [0.21, 0.1, 0.2], atol=1e-12)
    np.testing.assert_allclose(ps.v[0], 0.0, atol=1e-10)  # a held, still picker: v = 0
    # the rope hangs from the picker through its springs: particle 1 well off the floor and
    # close below the picker, the far end still on the floor, every spring near its rest length
    x = ps.x
    assert x[1, 2] > 0.1
    assert x[-1, 2] < 0.01
    lengths = np.linalg.norm(np.diff(x, axis=0), axis=1)
    assert (np.diff(lengths) < 0).all()  # each spring carries the weight below it
    assert (lengths > 0.99 * SPACING).all() and (lengths < 1.4 * SPACING).all()
    assert np.linalg.norm(x[-1, :2] - [0.25, 0.0]) > 0.02  # the tail was pulled along


def test_a_released_particle_falls_freely_from_the_picker_speed() -> None:
    """Gripped, lifted and let go while moving: it keeps the picker's velocity, gets its mass
    back and follows z = z0 + v0 t - g t^2 / 2 (exact for RK4)."""
    ps = free_points(np.array([[0.0, 0.0, 1.0]]), gravity=True)
    batch = BatchSystem.over(ps)
    pk = Pickers(1, 1, picker_speed=0.01, grip_radius=0.05)
    pk.reset(0, [[0.0, 0.0, 1.0]], batch)
    for _ in range(5):
        step(pk, batch, act((0.5, 0.0, 1.0, 1.0)))
    np.testing.assert_allclose(ps.x[0], [0.025, 0.0, 1.05], atol=1e-13)
    np.testing.assert_allclose(ps.v[0], [0.1, 0.0, 0.2], rtol=1e-9)  # speed / dt
    x0, v0 = ps.x[0].copy(), ps.v[0].copy()
    for _ in range(10):
        step(pk, batch, act((0.0, 0.0, 1.0, -1.0)))  # released; the picker moves on alone
    assert pk.held[0, 0] == -1 and ps.m[0] == 1.0
    t = 10 * DT
    expect = x0 + v0 * t + 0.5 * np.array([0.0, 0.0, -G]) * t * t
    np.testing.assert_allclose(ps.x[0], expect, rtol=1e-12)
    np.testing.assert_allclose(ps.v[0], v0 + np.array([0.0, 0.0, -G]) * t, rtol=1e-12)


LINE = np.array([[0.0, 0.0, 0.0], [0.1, 0.0, 0.0], [0.2, 0.0, 0.0], [0.23, 0.0, 0.0],
                 [0.5, 0.0, 0.0]])


def grip_once(positions: list[list[float]], grips: tuple[float, ...],
              x: np.ndarray = LINE, radius: float = 0.05) -> tuple[Pickers, sim.ParticleSystem]:
    """Pickers at ``positions`` that grip (or not) once, without moving, over particles ``x``."""
    ps = free_points(x)
    batch = BatchSystem.over(ps)
    pk = Pickers(1, len(positions), picker_speed=0.01, grip_radius=radius)
    pk.reset(0, positions, batch)
    step(pk, batch, act(*[(0.0, 0.0, 0.0, g) for g in grips]))
    return pk, ps


def test_two_pickers_never_grip_the_same_particle() -> None:
    # picker 1 is nearer particle 2, but picker 0 chooses first; picker 1 takes its next nearest
    pk, ps = grip_once([[0.18, 0.0, 0.0], [0.21, 0.0, 0.0]], (1.0, 1.0))
    assert pk.held.tolist() == [[2, 3]]
    assert ps.m.tolist() == [1.0, 1.0, np.inf, np.inf, 1.0]
    np.testing.assert_array_equal(pk.held_mass, [[1.0, 1.0]])
    # with nothing else in reach the second picker holds nothing
    pk, _ = grip_once([[0.08, 0.0, 0.0], [0.11, 0.0, 0.0]], (1.0, 1.0))
    assert pk.held.tolist() == [[1, -1]]
    # a particle already held is never taken, even by a picker right on it
    ps = free_points(LINE)
    batch = BatchSystem.over(ps)
    pk = Pickers(1, 2, picker_speed=0.01, grip_radius=0.05)
    pk.reset(0, [[0.2, 0.0, 0.0], [0.5, 0.0, 0.0]], batch)
    step(pk, batch, act((0.0, 0.0, 0.0, 1.0), (-1.0, 0.0, 0.0, -1.0)))
    for _ in range(30):  # picker 1 travels onto particle 2, gripping all the way
        step(pk, batch, act((0.0, 0.0, 0.0, 1.0), (-1.0, 0.0, 0.0, 1.0)))
        assert pk.held[0, 0] == 2 and pk.held[0, 1] != 2
    assert pk.held.tolist() == [[2, 4]]  # it gripped particle 4 where it started


def test_grip_picks_the_nearest_lowest_index_and_only_within_the_radius() -> None:
    ties = np.array([[0.5, 0.0, 0.0], [0.125, 0.0, 0.0], [0.375, 0.0, 0.0], [0.25, 0.125, 0.0]])
    pk, _ = grip_once([[0.25, 0.0, 0.0]], (1.0,), ties, radius=0.2)  # 1, 2, 3 all 0.125 away
    assert pk.held.tolist() == [[1]]
    pk, _ = grip_once([[0.2501, 0.0, 0.0]], (1.0,), ties, radius=0.2)
    assert pk.held.tolist() == [[2]]
    pk, ps = grip_once([[0.0, 0.0, 0.0501]], (1.0,))  # just out of reach (above particle 0)
    assert pk.held.tolist() == [[-1]] and (ps.m == 1.0).all()
    pk, _ = grip_once([[0.0, 0.0, 0.0499]], (1.0,))
    assert pk.held.tolist() == [[0]]
    pk, _ = grip_once([[0.0, 0.0, 0.0]], (0.0,))  # grip = 0 does not grip
    assert pk.held.tolist() == [[-1]]
    ps = free_points(LINE)  # a particle the scene pins (m = inf) is never gripped
    ps.set_mass(0, np.inf)
    batch = BatchSystem.over(ps)
    pk = Pickers(1, 1, grip_radius=0.05)
    pk.reset(0, [[0.0, 0.0, 0.0]])
    step(pk, batch, act((0.0, 0.0, 0.0, 1.0)))
    assert pk.held.tolist() == [[-1]]


def test_a_picker_cannot_tunnel_through_the_floor_nor_drag_a_particle_below_it() -> None:
    ps = rope()
    batch = BatchSystem.over(ps)
    pk = Pickers(1, 2, picker_speed=5.0, grip_radius=0.03, floor=0.0)
    pk.reset(0, [[0.25, 0.0, 0.0], [0.1, 0.0, 0.3]], batch)
    down = np.array([[0.01, 0.0, -1e6, 1.0, -1e300, 1e-3, -1e300, 0.0]])  # clipped to [-1, 1]
    for _ in range(50):
        step(pk, batch, down)
        assert (pk.position[0, :, 2] == 0.0).all()
        assert pk.held[0, 0] == 5
        assert ps.x[5, 2] >= -1e-12
        assert (ps.x[:, 2] > -1e-3).all()  # the rest of the rope rests on the floor plane
    np.testing.assert_allclose(pk.position[0, :, :2], [[0.25 + 50 * 0.05, 0.0],
                                                       [0.1 - 250.0, 5.0 * 1e-3 * 50]])
    # a floor above z = 0 and a workspace box bound the pickers the same way
    pk = Pickers(1, 1, picker_speed=1.0, floor=0.5, bounds=([-1.0, -1.0, -9.0], [1.0, 1.0, 2.0]))
    pk.reset(0, [[0.0, 0.0, 0.5]])
    far = free_points(np.array([[9.0, 9.0, 9.0]]))
    for a in ([1.0, -1.0, -1.0, 0.0], [1.0, 1.0, 1.0, 0.0], [1.0, 1.0, 1.0, 0.0]):
        pk.apply(np.array([a]), BatchSystem.over(far), DT)
    assert pk.position[0, 0].tolist() == [1.0, 1.0, 2.0]
    pk.apply(np.array([[0.0, 0.0, -1.0, 0.0]] ), BatchSystem.over(far), DT)
    assert pk.position[0, 0].tolist() == [1.0, 1.0, 1.0]


def test_observation_and_reset() -> None:
    ps = rope()
    batch = BatchSystem.over(ps)
    pk = Pickers(1, 2, picker_speed=0.02, grip_radius=0.03)
    pk.reset(0, [[0.0, 0.0, 0.0], [0.5, 0.5, 0.5]], batch)
    step(pk, batch, act((0.0, 0.0, 1.0, 1.0), (0.0, 0.0, 0.0, 1.0)))
    obs = pk.observation()
    np.testing.assert_allclose(obs, [[0.0, 0.0, 0.02, 1.0, 0.5, 0.5, 0.5, 0.0]])
    out = np.zeros((1, 8), dtype=np.float32)
    assert pk.observation(out) is out and out[0, 3] == 1.0
    assert ps.m[0] == np.inf
    pk.reset(0, [[0.3, 0.0, 0.1], [0.0, 0.0, 0.0]], batch)  # releases: the mass comes back
    assert ps.m.tolist() == [MASS] * 6 and pk.held.tolist() == [[-1, -1]]
    assert np.isnan(pk.held_mass).all()
    np.testing.assert_array_equal(pk.position[0], [[0.3, 0.0, 0.1], [0.0, 0.0, 0.0]])
    step(pk, batch, act((0.0, 0.0, 0.0, 1.0), (0.0, 0.0, 0.0, 1.0)))
    assert pk.held.tolist() == [[-1, 0]]
    pk.release_all(batch)
    assert pk.held.tolist() == [[-1, -1]] and ps.m[0] == MASS


def run_pickers(batch: BatchSystem, pk: Pickers, actions: np.ndarray, copies: slice) -> None:
    for a in actions:
        step(pk, batch, a[copies])


def random_actions(rng: np.random.Generator, steps: int, num: int) -> np.ndarray:
    a = rng.uniform(-1.0, 1.0, (steps, num, 8))
    a[:, :, 3::4] = np.where(rng.random((steps, num, 2)) < 0.8, 1.0, -1.0)  # mostly gripping
    return a


def starts(num: int) -> np.ndarray:
    """Per copy, the pickers over the rope's two ends (m), ``(num, 2, 3)``."""
    pos = np.zeros((num, 2, 3))
    pos[:, 0, 0] = 0.01 * np.arange(num)
    pos[:, 1, 0] = 0.25 - 0.01 * np.arange(num)
    return pos


def test_a_batch_agrees_bitwise_with_single_copies() -> None:
    num, steps = 3, 40
    actions = random_actions(np.random.default_rng(7), steps, num)
    batch = BatchSystem(rope(), num)
    pk = Pickers(num, 2, picker_speed=0.02, grip_radius=0.03)
    for b in range(num):
        pk.reset(b, starts(num)[b], batch)
    gripped = 0
    for a in actions:
        step(pk, batch, a)
        gripped += int((pk.held >= 0).sum())
    assert gripped > steps  # the actions did grip, move and release
    for b in range(num):
        ps = rope()
        one = BatchSystem.over(ps)
        pk1 = Pickers(1, 2, picker_speed=0.02, grip_radius=0.03)
        pk1.reset(0, starts(num)[b], one)
        run_pickers(one, pk1, actions, slice(b, b + 1))
        np.testing.assert_array_equal(ps.state_view, batch.Y[b])
        np.testing.assert_array_equal(ps.m, batch.pp[b, 0])
        np.testing.assert_array_equal(pk1.position[0], pk.position[b])
        np.testing.assert_array_equal(pk1.held[0], pk.held[b])


def test_one_copys_grip_does_not_touch_another_copy() -> None:
    batch = BatchSystem(rope(), 2)
    pk = Pickers(2, 2, picker_speed=0.02, grip_radius=0.03)
    for b in range(2):
        pk.reset(b, starts(1)[0], batch)
    lift = np.array([[0.0, 0.0, 1.0, 1.0, 0.0, 0.0, 1.0, 1.0],
                     [0.0, 0.0, 1.0, -1.0, 0.0, 0.0, 1.0, -1.0]])
    for _ in range(10):
        step(pk, batch, lift)
    assert pk.held.tolist() == [[0, 5], [-1, -1]]
    assert batch.x[0, 0, 2] == pytest.approx(0.2, abs=1e-12)
    ref = rope()  # copy 1 lies as an untouched rope does
    ref_batch = BatchSystem.over(ref)
    ref_batch.advance(DT / SUBSTEPS, 10 * SUBSTEPS, METHOD)
    np.testing.assert_array_equal(batch.Y[1], ref.state_view)
    assert (batch.pp[1, 0] == MASS).all()


def test_pickle_round_trip_mid_grip() -> None:
    num = 2
    actions = random_actions(np.random.default_rng(3), 30, num)
    actions[:10, :, 3::4] = 1.0
    batch = BatchSystem(rope(), num)
    pk = Pickers(num, 2, picker_speed=0.02, grip_radius=0.03)
    for b in range(num):
        pk.reset(b, starts(num)[b], batch)
    run_pickers(batch, pk, actions[:10], slice(None))
    assert (pk.held >= 0).any()
    pk2 = pickle.loads(pickle.dumps(pk))
    batch2 = BatchSystem(rope(), num)
    batch2.Y[...] = batch.Y
    batch2.pp[...] = batch.pp
    batch2.t[...] = batch.t
    for k in ("position", "held", "held_mass"):
        np.testing.assert_array_equal(getattr(pk2, k), getattr(pk, k))
    run_pickers(batch, pk, actions[10:], slice(None))
    run_pickers(batch2, pk2, actions[10:], slice(None))
    np.testing.assert_array_equal(batch2.Y, batch.Y)
    np.testing.assert_array_equal(pk2.observation(), pk.observation())


@pytest.mark.parametrize("kwargs, pattern", [
    ({"num": 0}, r"num must be an integer >= 1"),
    ({"n_pickers": 0}, r"n_pickers must be an integer >= 1"),
    ({"n_pickers": 2.0}, r"n_pickers"),
    ({"picker_speed": 0.0}, r"picker_speed must be finite and > 0"),
    ({"picker_speed": np.nan}, r"picker_speed"),
    ({"picker_speed": True}, r"picker_speed must be a real number"),
    ({"grip_radius": -0.1}, r"grip_radius must be finite and > 0 \(m\)"),
    ({"floor": np.inf}, r"floor"),
    ({"bounds": ([0.0, 0.0], [1.0, 1.0])}, r"bounds low must be a vector of length 3"),
    ({"bounds": ([0.0, 0.0, 0.0], [1.0, -1.0, 1.0])}, r"low <= high"),
    ({"bounds": ([0.0, 0.0, -2.0], [1.0, 1.0, -1.0])}, r"below the floor"),
    ({"bounds": [0.0, 1.0, 2.0]}, r"bounds must be None or a pair"),
])
def test_bad_parameters_are_refused(kwargs: dict, pattern: str) -> None:
    args = {"num": 1, **kwargs}
    with pytest.raises(ValueError, match=pattern):
        Pickers(**args)


def test_bad_actions_batches_and_resets_are_refused_and_change_nothing() -> None:
    ps = rope()
    batch = BatchSystem.over(ps)
    pk = Pickers(1, 2, picker_speed=0.02, grip_radius=0.03)
    pk.reset(0, [[0.0, 0.0, 0.0], [0.25, 0.0, 0.0]], batch)
    step(pk, batch, act((0.0, 0.0, 1.0, 1.0), (0.0, 0.0, 1.0, -1.0)))
    before = pickle.dumps(pk)
    y, m = ps.get_state(), ps.m
    good = np.zeros((1, 8))
    bad_calls = [
        (lambda: pk.apply(np.zeros((1, 7)), batch, DT), r"actions must have shape \(1, 8\)"),
        (lambda: pk.apply(np.zeros(8), batch, DT), r"actions must have shape \(1, 8\)"),
        (lambda: pk.apply(np.full((1, 8), np.nan), batch, DT), r"actions must be finite"),
        (lambda: pk.apply(np.full((1, 8), np.inf, np.float32), batch, DT),
         r"actions must be finite"),
        (lambda: pk.apply([[0.0] * 7 + [True]], batch, DT), r"actions must be an array of real"),
        (lambda: pk.apply(good, batch, 0.0), r"dt must be finite and > 0"),
        (lambda: pk.apply(good, batch, np.nan), r"dt must be"),
        (lambda: pk.apply(good, BatchSystem(rope(), 2), DT), r"batch must hold 1 copies"),
        (lambda: pk.apply(good, BatchSystem.over(free_points(np.zeros((3, 2)))), DT),
         r"of a 3-D scene"),
        (lambda: pk.apply(good, ps, DT), r"batch must be a sim.batch.BatchSystem"),
        (lambda: pk.reset(1, np.zeros((2, 3)), batch), r"b must be an integer in \[0, 0\]"),
        (lambda: pk.reset(0, np.zeros((3, 3)), batch), r"positions must have shape \(2, 3\)"),
        (lambda: pk.reset(0, [[0.0, 0.0, -0.01], [0.0, 0.0, 0.0]], batch),
         r"positions\[0, 2\] = -0.01 m lies outside the pickers' workspace"),
    ]
    for call, pattern in bad_calls:
        with pytest.raises(ValueError, match=pattern):
            call()
        assert pickle.dumps(pk) == before
        np.testing.assert_array_equal(ps.get_state(), y)
        np.testing.assert_array_equal(ps.m, m)
    # a list of numbers is taken like an array
    pk.apply([[0.0, 0.0, 1.0, 1.0, 0.0, 0.0, 0.0, 0.0]], batch, DT)
    assert pk.held.tolist() == [[0, -1]]
