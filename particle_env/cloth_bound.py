"""What ClothFold-v0's physics costs at least: ``python -m particle_env.cloth_bound``.

Issue 13 asks the ClothFold vector env at N = 256 for at least the env-steps per second of
``make_vec("Reacher-v5", 64, "sync")``. On this 2-core machine that leaves a copy's env step
(50 ms of cloth: 144 particles, 746 springs, in 3-D) ``2 / rate`` seconds of core time, about
77 us at Reacher's 26,000 env-steps/s. This bench asks whether any kernel could fit in it: it
times kernels written by hand for exactly this cloth, which leave out work the simulator does
(the floor's contact and collision handling, the pickers, the divergence checks), so their
times are lower bounds on any implementation's, beside the simulator's own step.

The states are those of a scripted fold (``train.controllers.cloth_fold`` on ClothFold-v0 at
its defaults, one episode, seed 0), recorded at the start of every env step with the particles
the pickers hold pinned; each row times the env step's physics from every recorded state in
turn, on one core, and prints the mean over the states (us per copy-step; the median of
``--repeats`` such sweeps):

- the simulator's ``implicit_euler`` (the env's default, 4 substeps of 12.5 ms) and
  ``symplectic_euler`` at 40 substeps (what ClothFold was trained with), stepping the recorded
  state as a ``BatchSystem`` of one copy on one thread;
- the hand-written backward Euler, Baraff & Witkin's step as the simulator takes it (the same
  spring Jacobians, the same Jacobi-preconditioned CG from the same start), at the simulator's
  CG tolerance (relative residual 1e-10) and looser ones, with the mean CG iterations;
- the hand-written symplectic Euler at 25 substeps (the fewest at which a scripted fold stayed
  stable, in the env's docstring) and 34 (the stability bound ``stable_dt`` gives).

The last row is the budget: 2 / (sync Reacher-v5 N = 64 env-steps/s), measured in the same run
(MuJoCo needed), or from the 26,000 env-steps/s measured here earlier without it.

The hand-written kernels compute the simulator's forces (gravity, drag, the damped springs) in
its order of operations, and ``tests/test_env_cloth_bound.py`` checks them against the
simulator on a cloth in the air (where the floor does nothing): symplectic Euler to 1e-13, the
backward Euler steps at the simulator's tolerance to 1e-10 m/s. At a relative residual of
1e-3 the same steps' velocities err by about 1% of their change.
"""

from __future__ import annotations

import argparse
import importlib.util
import statistics
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numba import njit

import sim
from sim import BatchSystem
from sim.bench.timing import interleaved

from . import cloth as cl
from .bench import rate_timer, reacher_timers

REACHER_RATE = 26_000.0  # sync Reacher-v5 N = 64 env-steps/s here, when MuJoCo is missing
RTOLS = (1e-10, 1e-6, 1e-3)  # CG tolerances of the hand-written backward Euler
SE_SUBSTEPS = (25, 34)  # hand-written symplectic Euler: stable in a fold / at stable_dt


@dataclass(frozen=True)
class Cloth:
    """The cloth's numbers as the hand-written kernels take them (SI units): springs ``ends``
    ``(m, 2)`` int64 with ``ks`` (N/m), ``kd`` (kg/s), ``rest`` (m) ``(m,)``; per particle
    ``mass`` (kg) and ``drag`` (kg/s) ``(n,)``; gravity ``g`` ``(3,)`` (m/s^2)."""

    ends: np.ndarray
    ks: np.ndarray
    kd: np.ndarray
    rest: np.ndarray
    mass: np.ndarray
    drag: np.ndarray
    g: np.ndarray

    @classmethod
    def of(cls, ps: sim.ParticleSystem) -> Cloth:
        """The numbers of a cloth scene (``cloth.cloth_system``): its gravity, drag and springs
        (its floor is left out)."""
        springs = [f for f in ps.forces if isinstance(f, sim.DampedSprings)]
        (gravity,) = [f for f in ps.forces if isinstance(f, sim.Gravity)]
        (drag,) = [f for f in ps.forces if isinstance(f, sim.ViscousDrag)]
        cat = np.concatenate
        return cls(ends=np.ascontiguousarray(cat([s.pairs for s in springs]), dtype=np.int64),
                   ks=cat([s.ks for s in springs]), kd=cat([s.kd for s in springs]),
                   rest=cat([s.rest for s in springs]), mass=ps.m.copy(),
                   drag=np.full(ps.n, float(drag.k)), g=np.asarray(gravity.g, dtype=float))


# -- the hand-written kernels: x, v, f (n, 3); inv_mass 0 on pinned particles --------------------

@njit(cache=True, _nrt=False, error_model="numpy")
def forces(x, v, mass, inv_mass, drag, g, ends, ks, kd, rest, f):
    """f = gravity + drag + damped springs, the simulator's terms in its order."""
    for i in range(x.shape[0]):
        mi = mass[i] if inv_mass[i] > 0.0 else 0.0
        for a in range(3):
            f[i, a] = 0.0 + mi * g[a]
    for i in range(x.shape[0]):
        for a in range(3):
            f[i, a] -= drag[i] * v[i, a]
    for s in range(ends.shape[0]):
        i = ends[s, 0]
        j = ends[s, 1]
        d0 = x[i, 0] - x[j, 0]
        d1 = x[i, 1] - x[j, 1]
        d2 = x[i, 2] - x[j, 2]
        ll = np.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
        if ll == 0.0:
            continue
        inv = 1.0 / ll
        vdot = ((v[i, 0] - v[j, 0]) * d0 + (v[i, 1] - v[j, 1]) * d1
                + (v[i, 2] - v[j, 2]) * d2)
        mag = ks[s] * (ll - rest[s]) + kd[s] * vdot * inv
        c = mag * inv
        f[i, 0] -= c * d0
        f[i, 1] -= c * d1
        f[i, 2] -= c * d2
        f[j, 0] += c * d0
        f[j, 1] += c * d1
        f[j, 2] += c * d2


@njit(cache=True, _nrt=False, error_model="numpy")
def symplectic_euler(x, v, mass, inv_mass, drag, g, ends, ks, kd, rest, f, h, nsteps):
    """``nsteps`` symplectic Euler steps of ``h`` (s) in place: v += h f / m, x += h v."""
    for _ in range(nsteps):
        forces(x, v, mass, inv_mass, drag, g, ends, ks, kd, rest, f)
        for i in range(x.shape[0]):
            for a in range(3):
                v[i, a] = v[i, a] + h * (f[i, a] * inv_mass[i])
                x[i, a] = x[i, a] + h * v[i, a]


@njit(cache=True, _nrt=False, error_model="numpy")
def _apply(c, inv_mass, ends, u, axial, transverse, P, out):
    """out = A P, A = (m + h drag) I + the springs' blocks, pinned rows zeroed."""
    for i in range(P.shape[0]):
        for a in range(3):
            out[i, a] = c[i] * P[i, a] if inv_mass[i] != 0.0 else 0.0
    for s in range(ends.shape[0]):
        i = ends[s, 0]
        j = ends[s, 1]
        p0 = P[i, 0] - P[j, 0]
        p1 = P[i, 1] - P[j, 1]
        p2 = P[i, 2] - P[j, 2]
        udp = u[s, 0] * p0 + u[s, 1] * p1 + u[s, 2] * p2
        ca = axial[s]
        cb = transverse[s]
        w0 = ca * udp * u[s, 0] + cb * (p0 - udp * u[s, 0])
        w1 = ca * udp * u[s, 1] + cb * (p1 - udp * u[s, 1])
        w2 = ca * udp * u[s, 2] + cb * (p2 - udp * u[s, 2])
        if inv_mass[i] != 0.0:
            out[i, 0] += w0
            out[i, 1] += w1
            out[i, 2] += w2
        if inv_mass[j] != 0.0:
            out[j, 0] -= w0
            out[j, 1] -= w1
            out[j, 2] -= w2


@njit(cache=True, _nrt=False, error_model="numpy")
def _dot(A, B):
    s = 0.0
    for i in range(A.shape[0]):
        for a in range(3):
            s += A[i, a] * B[i, a]
    return s


@njit(cache=True, _nrt=False, error_model="numpy")
def backward_euler(x, v, mass, inv_mass, drag, g, ends, ks, kd, rest, h, nsteps, rtol, work,
                   u, spring_k):
    """``nsteps`` backward Euler steps of ``h`` (s) in place, one Newton step each solved by
    Jacobi-preconditioned CG to a relative residual ``rtol`` (``sim.kernels.implicit``'s
    step); returns the CG iterations summed over the steps. ``work`` ``(9, n, 3)``, ``u``
    ``(m, 3)`` and ``spring_k`` ``(4, m)`` are scratch."""
    f, b, dv, r, z, p, ap, diag = (work[0], work[1], work[2], work[3], work[4], work[5],
                                   work[6], work[7])
    k_ax, k_tr, axial, transverse = spring_k[0], spring_k[1], spring_k[2], spring_k[3]
    n = x.shape[0]
    c = work[8][:, 0]  # m + h drag per particle (kg)
    iterations = 0
    for _ in range(nsteps):
        forces(x, v, mass, inv_mass, drag, g, ends, ks, kd, rest, f)
        for s in range(ends.shape[0]):  # the springs' Jacobian blocks
            i = ends[s, 0]
            j = ends[s, 1]
            ll = 0.0
            for a in range(3):
                u[s, a] = x[i, a] - x[j, a]
                ll += u[s, a] * u[s, a]
            ll = np.sqrt(ll)
            if ll == 0.0:
                u[s, 0] = u[s, 1] = u[s, 2] = 0.0
                k_ax[s] = k_tr[s] = 0.0
                axial[s] = transverse[s] = 0.0
                continue
            for a in range(3):
                u[s, a] /= ll
            k_ax[s] = ks[s]
            k_tr[s] = ks[s] * max(0.0, 1.0 - rest[s] / ll)
            axial[s] = h * kd[s] + h * h * ks[s]
            transverse[s] = h * h * k_tr[s]
        for i in range(n):  # b = h (f0 + h dF/dx v0), filtered; the diagonal of A
            c[i] = mass[i] + h * drag[i]
            for a in range(3):
                b[i, a] = 0.0
                diag[i, a] = c[i] if inv_mass[i] != 0.0 else 1.0
        for s in range(ends.shape[0]):
            i = ends[s, 0]
            j = ends[s, 1]
            udv = 0.0
            for a in range(3):
                udv += u[s, a] * (v[i, a] - v[j, a])
            for a in range(3):
                w = -(k_ax[s] * udv * u[s, a] + k_tr[s] * (v[i, a] - v[j, a] - udv * u[s, a]))
                b[i, a] += w
                b[j, a] -= w
                dg = axial[s] * u[s, a] * u[s, a] + transverse[s] * (1.0 - u[s, a] * u[s, a])
                if inv_mass[i] != 0.0:
                    diag[i, a] += dg
                if inv_mass[j] != 0.0:
                    diag[j, a] += dg
        for i in range(n):
            for a in range(3):
                b[i, a] = h * (f[i, a] + h * b[i, a]) if inv_mass[i] != 0.0 else 0.0
                dv[i, a] = b[i, a] / diag[i, a]
        _apply(c, inv_mass, ends, u, axial, transverse, dv, ap)
        for i in range(n):
            for a in range(3):
                r[i, a] = b[i, a] - ap[i, a]
                z[i, a] = r[i, a] / diag[i, a]
                p[i, a] = z[i, a]
        bnorm = np.sqrt(_dot(b, b))
        rz = _dot(r, z)
        it = 0
        while it < 12 * n and np.sqrt(_dot(r, r)) > rtol * bnorm:
            _apply(c, inv_mass, ends, u, axial, transverse, p, ap)
            alpha = rz / _dot(p, ap)
            for i in range(n):
                for a in range(3):
                    dv[i, a] += alpha * p[i, a]
                    r[i, a] -= alpha * ap[i, a]
                    z[i, a] = r[i, a] / diag[i, a]
            rz_new = _dot(r, z)
            beta = rz_new / rz
            rz = rz_new
            for i in range(n):
                for a in range(3):
                    p[i, a] = z[i, a] + beta * p[i, a]
            it += 1
        iterations += it
        for i in range(n):
            for a in range(3):
                if inv_mass[i] != 0.0:
                    v[i, a] += dv[i, a]
                x[i, a] += h * v[i, a]
    return iterations


class HandWritten:
    """The hand-written kernels on one cloth, with their scratch: ``step(method, x, v,
    inv_mass, h, nsteps, rtol)`` advances ``x``, ``v`` in place and returns the CG iterations
    (0 for symplectic Euler)."""

    def __init__(self, cloth: Cloth) -> None:
        self.cloth = cloth
        n, m = cloth.mass.shape[0], cloth.ends.shape[0]
        self.f = np.zeros((n, 3))
        self.work = np.zeros((9, n, 3))
        self.u = np.zeros((m, 3))
        self.spring_k = np.zeros((4, m))

    def step(self, method: str, x: np.ndarray, v: np.ndarray, inv_mass: np.ndarray, h: float,
             nsteps: int, rtol: float = 1e-10) -> int:
        c = self.cloth
        if method == "symplectic_euler":
            symplectic_euler(x, v, c.mass, inv_mass, c.drag, c.g, c.ends, c.ks, c.kd, c.rest,
                             self.f, h, nsteps)
            return 0
        return int(backward_euler(x, v, c.mass, inv_mass, c.drag, c.g, c.ends, c.ks, c.kd,
                                  c.rest, h, nsteps, rtol, self.work, self.u, self.spring_k))


# -- the bench -----------------------------------------------------------------------------------

def fold_states(seed: int = 0) -> list[tuple[np.ndarray, np.ndarray]]:
    """``(Y (n, 2, 3), masses (n,))`` at the start of every env step of a scripted fold of
    ClothFold-v0 at its defaults (masses ``inf`` where a picker holds a particle)."""
    import gymnasium as gym

    from train import controllers

    env = gym.make("particle_env/ClothFold-v0")
    obs, _ = env.reset(seed=seed)
    ps = env.unwrapped.system  # the env's scene, stepped in place: read, never written
    states = []
    done = False
    while not done:
        states.append((np.stack([ps.x, ps.v], axis=1), ps.m.copy()))
        obs, _, term, trunc, _ = env.step(controllers.cloth_fold(obs[None])[0])
        done = bool(term or trunc)
    env.close()
    return states


def _us_timer(fn: Callable[[int], object], count: int) -> Callable[[], float]:
    """A timer of one sweep, ``fn(k)`` for every k < ``count``: the mean us per call
    (``particle_env.bench.rate_timer``'s calls per second, inverted)."""
    timed = rate_timer(fn, count, 1)
    return lambda: 1e6 / timed()


def report(repeats: int = 5) -> list[tuple[str, str, str]]:
    """The bench's rows: (what, us per copy-step, note); every row one sweep per round, in
    turn (``sim.bench.timing.interleaved``), medians over ``repeats`` rounds."""
    dt, substeps = cl.DT, cl.SUBSTEPS
    ps = cl.cloth_system()
    states = fold_states()
    count = len(states)
    inv_masses = [np.where(np.isinf(m), 0.0, 1.0 / m) for _, m in states]  # outside the timing
    hand = HandWritten(Cloth.of(ps))
    batch = BatchSystem(ps, 1, num_threads=1)
    iters: dict[float, list[int]] = {rtol: [] for rtol in RTOLS}

    def project(method: str, sub: int) -> Callable[[int], object]:
        def run(k: int) -> None:
            Y, m = states[k]
            batch.Y[0] = Y
            batch.set_mass(0, np.arange(ps.n), m)
            batch.advance(dt / sub, sub, method=method)
        return run

    def handwritten(method: str, sub: int, rtol: float) -> Callable[[int], object]:
        def run(k: int) -> None:
            Y = states[k][0]
            it = hand.step(method, Y[:, 0].copy(), Y[:, 1].copy(), inv_masses[k], dt / sub, sub,
                           rtol)
            if method == "implicit_euler":
                iters[rtol].append(it)
        return run

    ms = 1e3 * dt
    timers: dict[str, Callable[[], float]] = {}
    notes: dict[str, str] = {}
    for method, sub in (("implicit_euler", substeps), ("symplectic_euler", 40)):
        key = f"simulator {method}, {sub} x {ms / sub:g} ms"
        timers[key] = _us_timer(project(method, sub), count)
        notes[key] = "the whole step: forces, floor contact, collisions, checks"
    for rtol in RTOLS:
        key = f"hand-written backward Euler, {substeps} x {ms / substeps:g} ms, CG rtol {rtol:g}"
        timers[key] = _us_timer(handwritten("implicit_euler", substeps, rtol), count)
    for sub in SE_SUBSTEPS:
        key = f"hand-written symplectic Euler, {sub} x {ms / sub:.2f} ms"
        timers[key] = _us_timer(handwritten("symplectic_euler", sub, 0.0), count)
        notes[key] = "forces and the kick-drift only (no contact)"
    reacher = None
    if importlib.util.find_spec("mujoco") is not None:
        found = reacher_timers(10, 100)
        assert found is not None
        reacher = found[1]
        timers["reacher"] = lambda: 2e6 / reacher()  # us of core time per env step, 2 cores
    times = interleaved(timers, repeats)
    rows = []
    for key in timers:
        if key == "reacher":
            continue
        note = notes.get(key, "")
        for rtol in RTOLS:
            if key.endswith(f"rtol {rtol:g}"):
                mean_it = sum(iters[rtol]) / len(iters[rtol]) / substeps
                note = f"{mean_it:.0f} CG iterations per step on average (no contact)"
        rows.append((key, f"{statistics.median(times[key]):,.0f}", note))
    if reacher is None:
        budget = 2e6 / REACHER_RATE
        note = f"2 / {REACHER_RATE:,.0f} env-steps/s, measured here earlier (MuJoCo not installed)"
    else:
        budget = statistics.median(times["reacher"])
        note = f"2 / {2e6 / budget:,.0f} env-steps/s of sync Reacher-v5 N=64, in the same rounds"
    rows.append(("budget at 1x sync Reacher-v5 N=64 on 2 cores", f"{budget:,.0f}", note))
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m particle_env.cloth_bound",
                                     description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=5,
                        help="sweeps over the recorded states per row (median printed)")
    args = parser.parse_args(argv)
    if args.repeats < 1:
        parser.error(f"--repeats must be an integer >= 1, got {args.repeats}")
    rows = report(args.repeats)
    print("ClothFold-v0's physics per copy-step (us, one core), mean over the states of a "
          "scripted fold")
    for what, us, note in rows:
        print(f"{what:58s} {us:>7s}  {note}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
