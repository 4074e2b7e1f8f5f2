"""Shared helpers for the simulator tests: random scenes with every force type and contacts."""

from __future__ import annotations

import numpy as np
import pytest

import sim
from sim.kernels import specialise
from sim.system import METHOD_CODES

# the explicit fixed-step integrators and the global order of accuracy each must show
EXPLICIT_ORDERS: dict[str, int] = {
    "euler": 1,
    "symplectic_euler": 1,
    "midpoint": 2,
    "rk4": 4,
    "verlet": 2,
}

DIMS = (2, 3)

#: the higher-order methods, which have tests of their own (tests/test_sim_high_order.py,
#: tests/test_stability.py): the generic sweeps over every method take them only with -m slow,
#: since each scene composition they would compile costs the default suite 5-10 s
HIGH_ORDER = ("yoshida4", "blanes_moan4", "dop853")
DEFAULT_METHODS = tuple(m for m in sim.METHODS if m not in HIGH_ORDER)


def swept(methods: tuple[str, ...] = sim.METHODS) -> list[object]:
    """``methods`` as a parametrize list, the ``HIGH_ORDER`` ones marked slow."""
    return [pytest.param(m, marks=pytest.mark.slow) if m in HIGH_ORDER else m for m in methods]


def refuses_friction(ps: sim.ParticleSystem, method: str) -> bool:
    """Whether ``method`` refuses ``ps``'s scene: yoshida4 takes no plane with friction
    (``sim.system.check_friction``)."""
    return method == "yoshida4" and any(p.friction > 0.0 for p in ps.planes)


def flat_advance(ps: sim.ParticleSystem, dt: float, nsteps: int, method: str
                 ) -> tuple[int, int]:
    """``nsteps`` steps of ``dt`` of ``method`` with the flat (not streamed) kernels compiled for
    ``ps``'s scene, however large it is, from ``ps``'s state at t = 0: (status, steps done)."""
    kern = ps._kernels(METHOD_CODES[method])
    status, done = np.zeros(1, dtype=np.int64), np.zeros(1, dtype=np.int64)
    field, pp, g, flags, ctrl, sp_ij, sp_par, vort, planes, work, fxv = ps.kernel_args
    kern.advance_batch(np.array([[0, 1]]), np.zeros(1, dtype=np.int64), 0, ps.state_view[None],
                       np.zeros(1), dt, nsteps, ps.max_abs, status, done, field, pp[None],
                       g[None], flags, ctrl[None], sp_ij, sp_par[None], vort[None],
                       planes[None], work[None], fxv[None])
    return int(status[0]), int(done[0])


def compiled_kernels() -> int:
    """How many scene kernels this process has compiled so far (every specialisation of every
    kernel of ``sim.kernels.specialise``'s modules)."""
    return sum(len(getattr(module, name).signatures)
               for module in list(specialise._MODULES.values())
               for name in ("advance_batch", "advance_streamed", "advance_adaptive", "deriv"))


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(20240611)


def random_unit(rng: np.random.Generator, d: int) -> np.ndarray:
    """A random unit vector of length d."""
    u = rng.normal(size=d)
    return u / np.linalg.norm(u)


def random_scene(rng: np.random.Generator, d: int, n: int = 7, *, planes: bool = True,
                 pinned: bool = True, copies: int = 1) -> sim.ParticleSystem:
    """A scene with every built-in force type (no user field), some pinned particles, and
    particles placed in resting contact with random planes (some sliding, some at rest).

    ``copies`` > 1 stacks that many identical, coincident copies of the scene (particle
    ``i + c n`` is copy c's particle i; no spring joins two copies), so every copy moves exactly
    as the one scene does, bitwise: a way to run a small scene through a large scene's kernels.
    """
    x = rng.uniform(-1.5, 1.5, size=(n, d))
    v = rng.normal(size=(n, d))
    m = rng.uniform(0.5, 3.0, size=n)
    if pinned:
        m[0] = np.inf
        v[0] = 0.0
    pairs = np.array([(i, (i + 1) % n) for i in range(n)] + [(0, n // 2), (1, n - 1)])
    ns = len(pairs)
    g = rng.normal(scale=5.0, size=d)
    drag = rng.uniform(0.0, 1.0, size=n)
    ks, kd, rest = rng.uniform(1.0, 100.0, ns), rng.uniform(0.0, 2.0, ns), rng.uniform(0.2, 2.0, ns)
    B, q = (rng.normal() if d == 2 else rng.normal(size=3)), rng.normal(size=n)
    vortex = (rng.normal(size=d), rng.normal(), rng.uniform(0.0, 3.0))
    vortex_axis = (0.0, 0.0, -1.0) if d == 2 else random_unit(rng, 3)
    vortex_core = rng.uniform(0.05, 0.5)
    offsets = n * np.arange(copies)

    def tiled(a: np.ndarray) -> np.ndarray:
        return np.concatenate([a] * copies)

    ps = sim.ParticleSystem(tiled(x), tiled(v), tiled(m))
    ps.add(
        sim.Gravity(g),
        sim.ViscousDrag(tiled(drag)),
        sim.ViscousDrag(0.2),  # two drag forces sum
        sim.DampedSprings(np.concatenate([pairs + o for o in offsets]), tiled(ks), tiled(kd),
                          tiled(rest)),
        # rest=None: rest length taken at add
        sim.DampedSprings(np.array([[2, 3]]) + offsets[:, None], ks=7.0, kd=0.3),
        sim.MagneticField(B, tiled(q)),
        sim.Vortex(*vortex, axis=vortex_axis, core=vortex_core),
        sim.ControlForce(),
    )
    if d == 3:
        ps.add(sim.Tornado(rng.normal(size=3), rng.normal(), rng.normal(), rng.uniform(0, 2),
                           axis=random_unit(rng, 3), core=rng.uniform(0.05, 0.5)))
    u = rng.normal(scale=3.0, size=(n, d))
    if planes:
        xs = x.copy()
        vs = v.copy()
        for k in range(2):
            normal = random_unit(rng, d)
            point = rng.normal(size=d)
            plane = sim.Plane(point, normal, restitution=0.5, friction=rng.uniform(0.1, 1.0),
                              eps=1e-3, rest_speed=0.1)
            ps.add(plane)
            # put particles 1+3k and 2+3k on this plane: one sliding, one at rest, both pushed
            # into it by a control force that beats the other forces
            for i, sliding in ((1 + 3 * k, True), (2 + 3 * k, False)):
                u[i] -= 1000.0 * normal
                xs[i] -= ((xs[i] - point) @ normal - rng.uniform(-5e-4, 5e-4)) * normal
                vt = vs[i] - (vs[i] @ normal) * normal
                vs[i] = (vt if sliding else 0.0 * vt) + rng.uniform(-0.05, 0.05) * normal
        ps.x = tiled(xs)
        ps.v = tiled(vs)
    ps.set_control(tiled(u))
    return ps


def assert_finite_state(ps: sim.ParticleSystem) -> None:
    state = ps.get_state()
    assert np.isfinite(state).all(), f"non-finite state {state}"
