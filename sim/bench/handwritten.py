"""The project beside kernels written by hand for one scene: ``python -m sim.bench handwritten``.

Issue 16 asks how far ``ps.run(T, dt, "rk4")`` is from a kernel written for exactly one scene,
and whether a scene costs the sum of what it uses; issue 15 asks how close the adaptive
``dop853``'s per-step bookkeeping is to a hand-written numba integrator of the same ODE. Printed
as markdown tables, measured in one run (medians of repeats after compilation; the cells of a
table are timed in turn, round by round, ``sim.bench.timing.interleaved``):

1. ns per particle-step of the project's RK4 on nine scene compositions in 2-D and 3-D at
   n = 8, 1,024, 10^4 and 10^5 (``--quick``: 8 and 1,024), each beside a hand-written RK4 for
   exactly that composition, and their ratio; for the five compositions whose forces are each
   particle's own, also beside a hand-written RK4 that takes each particle through the four
   stages at once (no stage arrays: what such a scene allows);
2. the sum check: each composition with several forces against the cost of gravity alone plus
   the marginal cost of each force it adds, for the project and for the hand-written kernels;
3. the project's ``dop853`` against a hand-written DOP853 on the accuracy bench's problems 1 and
   5 (``sim.bench.accuracy.problems``): step counts, run times, ns per derivative evaluation.

The hand-written RK4 kernels are what a performance-minded user would write for one scene: one
``@njit(cache=True)`` kernel per composition and dimension (``_nrt=False`` too: see
``hand_kernel``), plain loops over float64 arrays ``x``, ``v`` of shape ``(n, d)`` (positions in
m, velocities in m/s), the derivative written out inside the stage loops, the stage arrays
preallocated, the dimension a compile-time constant (each composition's body is an inlined
function called with a literal ``d``: with ``d`` read from the arrays' shape the same kernels
ran 1.5-2x slower), the scene's numbers as scalars (one mass, one drag coefficient, one
stiffness), the floor's normal a fixed axis. They compute the project's physics in the
project's operation order (``tests/test_bench_handwritten.py`` checks that the states agree to
1e-12; they come out bitwise equal). They do not check for divergence each step, as the project
does (``max_abs``). The hand-written DOP853 takes Hairer's tableau (scipy's copy of his
digits), the project's error norm and step-size control (``sim.kernels.dop853``'s module
docstring) and the derivative of the one problem, written out.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import os
import statistics
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numba import njit
from scipy.integrate._ivp import dop853_coefficients as hairer

import sim
from sim.bench import accuracy as acc
from sim.bench.timing import interleaved, paired_ratio

# -- the scenes' numbers (SI: m, s, kg, N/m, kg/s, C, T) --------------------------------------
DT = 1e-4               # step of the timed RK4 runs (s)
MASS = 1.0              # every particle's mass (kg)
G = 9.81                # gravity (m/s^2), along -e_1 (down, towards the floor)
DRAG = 0.1              # linear drag coefficient (kg/s)
KS = 1e3                # chain springs' stiffness (N/m)
KD = 1.0                # chain springs' damping (kg/s)
RESTITUTION = 0.5       # the floor's k_r; frictionless
FLOOR_EPS = 1e-6        # the floor's contact distance (m): sim.Plane's default
FLOOR_REST_SPEED = 1e-3  # the floor's rest speed (m/s): sim.Plane's default
FLOOR_AXIS = 1          # the floor is the plane x_1 = 0, normal +e_1
B_2D = 1.0              # magnetic field out of the plane (T)
B_3D = (0.3, 0.4, 1.0)  # magnetic field in 3-D (T)
CHARGE = 1.0            # every particle's charge (C)
CONTROL_SCALE = 1.0     # control forces drawn from N(0, CONTROL_SCALE^2) (N)

#: the compositions: key -> the forces (and floor) the scene has
COMPOSITIONS: dict[str, tuple[str, ...]] = {
    "gravity": ("gravity",),
    "gravity+drag": ("gravity", "drag"),
    "gravity+springs": ("gravity", "springs"),
    "springs": ("springs",),
    "gravity+floor": ("gravity", "floor"),
    "magnetic": ("magnetic",),
    "control": ("control",),
    "gravity+drag+springs": ("gravity", "drag", "springs"),
    "gravity+drag+springs+floor": ("gravity", "drag", "springs", "floor"),
}


# -- the hand-written RK4: shared bookkeeping -------------------------------------------------
#: the decorator of the hand-written kernels. ``_nrt=False``: they do not allocate, and without
#: numba's reference counting the inlined helpers that take arrays cost nothing; with it each
#: such helper call pays atomic reference-count updates (about 300 ns a step of the springs
#: kernels, 2.3x their cost at n = 8), which a kernel written out as one function does not pay
#: (measured: the same springs kernel in one function, default ``njit``, runs as fast as this)
hand_kernel = njit(cache=True, _nrt=False)

@njit(cache=True, inline="always")
def _rk4_update(stage, i, a, kx, kv, x, v, xs, vs, sx, sv, dt):
    """RK4's bookkeeping for component ``a`` of particle ``i`` given the derivative
    ``(kx, kv)`` (m/s, m/s^2) of stage ``stage + 1`` at the stage state ``(xs, vs)``: stage 0
    starts the sums ``sx, sv = k1``, stages 1 and 2 add ``2 k``; stages 0-2 set the next stage
    state (``y + dt/2 k1``, ``y + dt/2 k2``, ``y + dt k3``); stage 3 ends the step,
    ``y += dt/6 (k1 + 2 k2 + 2 k3 + k4)``. ``stage`` is a literal at every call, so the
    branches fold away."""
    if stage == 0:
        sx[i, a] = kx
        sv[i, a] = kv
    elif stage < 3:
        sx[i, a] += 2.0 * kx
        sv[i, a] += 2.0 * kv
    if stage < 2:
        xs[i, a] = x[i, a] + 0.5 * dt * kx
        vs[i, a] = v[i, a] + 0.5 * dt * kv
    elif stage == 2:
        xs[i, a] = x[i, a] + dt * kx
        vs[i, a] = v[i, a] + dt * kv
    else:
        c = dt / 6.0
        x[i, a] += c * (sx[i, a] + kx)
        v[i, a] += c * (sv[i, a] + kv)


@njit(cache=True, inline="always")
def _rk4_stage_from_forces(stage, V, f, inv_m, x, v, xs, vs, sx, sv, dt, d):
    """``_rk4_update`` for every particle, the derivative ``[V, f / m]`` of a stage whose
    forces ``f`` ``(n, d)`` (N) are summed; ``V`` is the stage's velocities."""
    for i in range(x.shape[0]):
        for a in range(d):
            _rk4_update(stage, i, a, V[i, a], f[i, a] * inv_m, x, v, xs, vs, sx, sv, dt)


@njit(cache=True, inline="always")
def _add_chain_springs(X, V, f, ks, kd, rest, d):
    """Add into ``f`` ``(n, d)`` (N) the damped springs (s, s + 1) of a chain at positions
    ``X`` and velocities ``V`` ``(n, d)``: with dx = x_s - x_{s+1}, L = |dx|,
    f_s = -[ks (L - rest_s) + kd (dv . dx) / L] dx / L = -f_{s+1}; ``ks`` (N/m), ``kd``
    (kg/s), ``rest`` ``(n - 1,)`` (m)."""
    for s in range(X.shape[0] - 1):
        j = s + 1
        ll = 0.0
        for a in range(d):
            dxa = X[s, a] - X[j, a]
            ll += dxa * dxa
        ll = math.sqrt(ll)
        inv = 1.0 / ll
        vdot = 0.0
        for a in range(d):
            vdot += (V[s, a] - V[j, a]) * (X[s, a] - X[j, a])
        mag = ks * (ll - rest[s]) + kd * vdot * inv
        for a in range(d):
            fa = -mag * (X[s, a] - X[j, a]) * inv
            f[s, a] += fa
            f[j, a] -= fa


@njit(cache=True, inline="always")
def _floor_contacts(x, v, resting, eps, rest_speed):
    """``resting[i]``: whether particle i rests on the floor at the step's start (within
    ``eps`` (m) of it, normal speed below ``rest_speed`` (m/s))."""
    for i in range(x.shape[0]):
        resting[i] = abs(x[i, FLOOR_AXIS]) < eps and abs(v[i, FLOOR_AXIS]) < rest_speed


@njit(cache=True, inline="always")
def _collide_floor(x, v, i, a_n, dt, restitution, eps, rest_speed):
    """The project's collision rule (``sim.kernels.contact.collide_particle``) for particle i
    and the frictionless floor after a step of ``dt`` (s); ``a_n`` (m/s^2) is its normal
    acceleration in the step's last stage. Heading in within ``eps``: moved to the surface, the
    normal speed reflected and scaled by ``restitution`` (first reduced by the energy the depth
    would add), zero if slower than ``rest_speed + 2 max(0, -a_n) dt``; behind the floor and
    heading out: moved to the surface."""
    dist = x[i, FLOOR_AXIS]
    vn = v[i, FLOOR_AXIS]
    if dist >= eps:
        return
    if vn < 0.0:
        vin2 = vn * vn
        if dist < 0.0:
            vin2 = max(0.0, vin2 - 2.0 * a_n * dist)
        vnew = restitution * math.sqrt(vin2)
        if vnew < rest_speed + 2.0 * max(0.0, -a_n) * dt:
            vnew = 0.0
        x[i, FLOOR_AXIS] -= dist
        v[i, FLOOR_AXIS] += vnew - vn
    elif dist < 0.0:
        x[i, FLOOR_AXIS] -= dist


# -- the hand-written RK4: one body per composition -------------------------------------------
# Each takes the state x, v (n, d) (advanced in place), the step dt (s), the step count, the
# scene's numbers, the preallocated stage arrays xs, vs (the stage state) and sx, sv (the sums
# of the stages' derivatives), all (n, d), and the dimension d, a literal.

@njit(cache=True, inline="always")
def _gravity(x, v, dt, nsteps, g, xs, vs, sx, sv, d):
    """Gravity ``g`` ``(d,)`` (m/s^2)."""
    n = x.shape[0]
    for _ in range(nsteps):
        for i in range(n):
            for a in range(d):
                _rk4_update(0, i, a, v[i, a], g[a], x, v, xs, vs, sx, sv, dt)
        for i in range(n):
            for a in range(d):
                _rk4_update(1, i, a, vs[i, a], g[a], x, v, xs, vs, sx, sv, dt)
        for i in range(n):
            for a in range(d):
                _rk4_update(2, i, a, vs[i, a], g[a], x, v, xs, vs, sx, sv, dt)
        for i in range(n):
            for a in range(d):
                _rk4_update(3, i, a, vs[i, a], g[a], x, v, xs, vs, sx, sv, dt)


@njit(cache=True, inline="always")
def _gravity_drag(x, v, dt, nsteps, g, rate, xs, vs, sx, sv, d):
    """Gravity ``g`` ``(d,)`` (m/s^2) and linear drag, a = g - rate v with ``rate`` = k / m
    (1/s)."""
    n = x.shape[0]
    for _ in range(nsteps):
        for i in range(n):
            for a in range(d):
                _rk4_update(0, i, a, v[i, a], g[a] - rate * v[i, a], x, v, xs, vs, sx, sv, dt)
        for i in range(n):
            for a in range(d):
                _rk4_update(1, i, a, vs[i, a], g[a] - rate * vs[i, a], x, v, xs, vs, sx, sv, dt)
        for i in range(n):
            for a in range(d):
                _rk4_update(2, i, a, vs[i, a], g[a] - rate * vs[i, a], x, v, xs, vs, sx, sv, dt)
        for i in range(n):
            for a in range(d):
                _rk4_update(3, i, a, vs[i, a], g[a] - rate * vs[i, a], x, v, xs, vs, sx, sv, dt)


@njit(cache=True, inline="always")
def _gravity_springs(x, v, dt, nsteps, g, m, ks, kd, rest, xs, vs, sx, sv, f, d):
    """Gravity ``g`` ``(d,)`` (m/s^2) on particles of mass ``m`` (kg) and a chain of damped
    springs (``_add_chain_springs``); ``f`` ``(n, d)`` is the force scratch (N)."""
    n = x.shape[0]
    inv_m = 1.0 / m
    for _ in range(nsteps):
        for i in range(n):
            for a in range(d):
                f[i, a] = m * g[a]
        _add_chain_springs(x, v, f, ks, kd, rest, d)
        _rk4_stage_from_forces(0, v, f, inv_m, x, v, xs, vs, sx, sv, dt, d)
        for i in range(n):
            for a in range(d):
                f[i, a] = m * g[a]
        _add_chain_springs(xs, vs, f, ks, kd, rest, d)
        _rk4_stage_from_forces(1, vs, f, inv_m, x, v, xs, vs, sx, sv, dt, d)
        for i in range(n):
            for a in range(d):
                f[i, a] = m * g[a]
        _add_chain_springs(xs, vs, f, ks, kd, rest, d)
        _rk4_stage_from_forces(2, vs, f, inv_m, x, v, xs, vs, sx, sv, dt, d)
        for i in range(n):
            for a in range(d):
                f[i, a] = m * g[a]
        _add_chain_springs(xs, vs, f, ks, kd, rest, d)
        _rk4_stage_from_forces(3, vs, f, inv_m, x, v, xs, vs, sx, sv, dt, d)


@njit(cache=True, inline="always")
def _springs(x, v, dt, nsteps, m, ks, kd, rest, xs, vs, sx, sv, f, d):
    """A chain of damped springs (``_add_chain_springs``) between particles of mass ``m``
    (kg); ``f`` ``(n, d)`` is the force scratch (N)."""
    inv_m = 1.0 / m
    for _ in range(nsteps):
        f[:] = 0.0
        _add_chain_springs(x, v, f, ks, kd, rest, d)
        _rk4_stage_from_forces(0, v, f, inv_m, x, v, xs, vs, sx, sv, dt, d)
        f[:] = 0.0
        _add_chain_springs(xs, vs, f, ks, kd, rest, d)
        _rk4_stage_from_forces(1, vs, f, inv_m, x, v, xs, vs, sx, sv, dt, d)
        f[:] = 0.0
        _add_chain_springs(xs, vs, f, ks, kd, rest, d)
        _rk4_stage_from_forces(2, vs, f, inv_m, x, v, xs, vs, sx, sv, dt, d)
        f[:] = 0.0
        _add_chain_springs(xs, vs, f, ks, kd, rest, d)
        _rk4_stage_from_forces(3, vs, f, inv_m, x, v, xs, vs, sx, sv, dt, d)


@njit(cache=True, inline="always")
def _floor_gravity(g, a, resting):
    """Component ``a`` of the acceleration (m/s^2) of a particle under gravity ``g`` over the
    floor: a resting particle pushed into the floor has no normal acceleration (the floor
    cancels the force's normal component, ``sim.kernels.contact.contact_force``)."""
    if resting and a == FLOOR_AXIS and g[a] < 0.0:
        return 0.0
    return g[a]


@njit(cache=True, inline="always")
def _gravity_floor(x, v, dt, nsteps, g, restitution, eps, rest_speed, xs, vs, sx, sv, resting, d):
    """Gravity ``g`` ``(d,)`` (m/s^2) over the frictionless floor x_1 = 0: contacts decided at
    each step's start (``resting`` ``(n,)`` bool scratch), collisions after the step."""
    n = x.shape[0]
    for _ in range(nsteps):
        _floor_contacts(x, v, resting, eps, rest_speed)
        for i in range(n):
            for a in range(d):
                _rk4_update(0, i, a, v[i, a], _floor_gravity(g, a, resting[i]), x, v, xs, vs,
                            sx, sv, dt)
        for i in range(n):
            for a in range(d):
                _rk4_update(1, i, a, vs[i, a], _floor_gravity(g, a, resting[i]), x, v, xs, vs,
                            sx, sv, dt)
        for i in range(n):
            for a in range(d):
                _rk4_update(2, i, a, vs[i, a], _floor_gravity(g, a, resting[i]), x, v, xs, vs,
                            sx, sv, dt)
        for i in range(n):
            for a in range(d):
                _rk4_update(3, i, a, vs[i, a], _floor_gravity(g, a, resting[i]), x, v, xs, vs,
                            sx, sv, dt)
        for i in range(n):
            _collide_floor(x, v, i, _floor_gravity(g, FLOOR_AXIS, resting[i]), dt, restitution,
                           eps, rest_speed)


@njit(cache=True, inline="always")
def _control(x, v, dt, nsteps, u, inv_m, xs, vs, sx, sv, d):
    """A constant force ``u`` ``(n, d)`` (N) on each particle, ``inv_m`` = 1 / m (1/kg)."""
    n = x.shape[0]
    for _ in range(nsteps):
        for i in range(n):
            for a in range(d):
                _rk4_update(0, i, a, v[i, a], u[i, a] * inv_m, x, v, xs, vs, sx, sv, dt)
        for i in range(n):
            for a in range(d):
                _rk4_update(1, i, a, vs[i, a], u[i, a] * inv_m, x, v, xs, vs, sx, sv, dt)
        for i in range(n):
            for a in range(d):
                _rk4_update(2, i, a, vs[i, a], u[i, a] * inv_m, x, v, xs, vs, sx, sv, dt)
        for i in range(n):
            for a in range(d):
                _rk4_update(3, i, a, vs[i, a], u[i, a] * inv_m, x, v, xs, vs, sx, sv, dt)


@njit(cache=True, inline="always")
def _magnetic_2d_stage(stage, V, w, x, v, xs, vs, sx, sv, dt):
    """One stage of a 2-D charge in a field out of the plane: a = w (v_y, -v_x), ``w`` = q B / m
    (1/s)."""
    for i in range(x.shape[0]):
        vx = V[i, 0]
        vy = V[i, 1]
        _rk4_update(stage, i, 0, vx, w * vy, x, v, xs, vs, sx, sv, dt)
        _rk4_update(stage, i, 1, vy, -w * vx, x, v, xs, vs, sx, sv, dt)


@njit(cache=True, inline="always")
def _magnetic_3d_stage(stage, V, w, x, v, xs, vs, sx, sv, dt):
    """One stage of a 3-D charge in a uniform field: a = v x w, ``w`` = q B / m ``(3,)`` (1/s)."""
    wx, wy, wz = w[0], w[1], w[2]
    for i in range(x.shape[0]):
        vx = V[i, 0]
        vy = V[i, 1]
        vz = V[i, 2]
        _rk4_update(stage, i, 0, vx, vy * wz - vz * wy, x, v, xs, vs, sx, sv, dt)
        _rk4_update(stage, i, 1, vy, vz * wx - vx * wz, x, v, xs, vs, sx, sv, dt)
        _rk4_update(stage, i, 2, vz, vx * wy - vy * wx, x, v, xs, vs, sx, sv, dt)


@njit(cache=True, inline="always")
def _gravity_drag_chain_forces(X, V, f, g, m, k, ks, kd, rest, d):
    """f = m g - k v + the chain's springs at ``(X, V)``, into ``f`` ``(n, d)`` (N)."""
    for i in range(X.shape[0]):
        for a in range(d):
            f[i, a] = m * g[a] - k * V[i, a]
    _add_chain_springs(X, V, f, ks, kd, rest, d)


@njit(cache=True, inline="always")
def _gravity_drag_springs(x, v, dt, nsteps, g, m, k, ks, kd, rest, xs, vs, sx, sv, f, d):
    """Gravity ``g`` (m/s^2), drag ``k`` (kg/s) and the chain's springs on particles of mass
    ``m`` (kg); ``f`` ``(n, d)`` is the force scratch (N)."""
    inv_m = 1.0 / m
    for _ in range(nsteps):
        _gravity_drag_chain_forces(x, v, f, g, m, k, ks, kd, rest, d)
        _rk4_stage_from_forces(0, v, f, inv_m, x, v, xs, vs, sx, sv, dt, d)
        _gravity_drag_chain_forces(xs, vs, f, g, m, k, ks, kd, rest, d)
        _rk4_stage_from_forces(1, vs, f, inv_m, x, v, xs, vs, sx, sv, dt, d)
        _gravity_drag_chain_forces(xs, vs, f, g, m, k, ks, kd, rest, d)
        _rk4_stage_from_forces(2, vs, f, inv_m, x, v, xs, vs, sx, sv, dt, d)
        _gravity_drag_chain_forces(xs, vs, f, g, m, k, ks, kd, rest, d)
        _rk4_stage_from_forces(3, vs, f, inv_m, x, v, xs, vs, sx, sv, dt, d)


@njit(cache=True, inline="always")
def _floor_holds(f, resting):
    """The floor's normal force on the resting particles: cancel a force pushing them in."""
    for i in range(f.shape[0]):
        if resting[i] and f[i, FLOOR_AXIS] < 0.0:
            f[i, FLOOR_AXIS] = 0.0


@njit(cache=True, inline="always")
def _chain_floor(x, v, dt, nsteps, g, m, k, ks, kd, rest, restitution, eps, rest_speed, xs, vs,
                 sx, sv, f, resting, d):
    """``_gravity_drag_springs`` over the frictionless floor x_1 = 0 (``_gravity_floor``'s
    contacts and collisions; the collisions take the normal force of the last stage)."""
    n = x.shape[0]
    inv_m = 1.0 / m
    for _ in range(nsteps):
        _floor_contacts(x, v, resting, eps, rest_speed)
        _gravity_drag_chain_forces(x, v, f, g, m, k, ks, kd, rest, d)
        _floor_holds(f, resting)
        _rk4_stage_from_forces(0, v, f, inv_m, x, v, xs, vs, sx, sv, dt, d)
        _gravity_drag_chain_forces(xs, vs, f, g, m, k, ks, kd, rest, d)
        _floor_holds(f, resting)
        _rk4_stage_from_forces(1, vs, f, inv_m, x, v, xs, vs, sx, sv, dt, d)
        _gravity_drag_chain_forces(xs, vs, f, g, m, k, ks, kd, rest, d)
        _floor_holds(f, resting)
        _rk4_stage_from_forces(2, vs, f, inv_m, x, v, xs, vs, sx, sv, dt, d)
        _gravity_drag_chain_forces(xs, vs, f, g, m, k, ks, kd, rest, d)
        _floor_holds(f, resting)
        _rk4_stage_from_forces(3, vs, f, inv_m, x, v, xs, vs, sx, sv, dt, d)
        for i in range(n):
            _collide_floor(x, v, i, f[i, FLOOR_AXIS] * inv_m, dt, restitution, eps, rest_speed)


# -- the hand-written RK4: the kernels, one per composition and dimension ----------------------
# Each: (x, v, dt, nsteps, *params) with the parameters of ``hand_params``.

@hand_kernel
def rk4_gravity_2d(x, v, dt, nsteps, g, xs, vs, sx, sv):
    _gravity(x, v, dt, nsteps, g, xs, vs, sx, sv, 2)


@hand_kernel
def rk4_gravity_3d(x, v, dt, nsteps, g, xs, vs, sx, sv):
    _gravity(x, v, dt, nsteps, g, xs, vs, sx, sv, 3)


@hand_kernel
def rk4_gravity_drag_2d(x, v, dt, nsteps, g, rate, xs, vs, sx, sv):
    _gravity_drag(x, v, dt, nsteps, g, rate, xs, vs, sx, sv, 2)


@hand_kernel
def rk4_gravity_drag_3d(x, v, dt, nsteps, g, rate, xs, vs, sx, sv):
    _gravity_drag(x, v, dt, nsteps, g, rate, xs, vs, sx, sv, 3)


@hand_kernel
def rk4_gravity_springs_2d(x, v, dt, nsteps, g, m, ks, kd, rest, xs, vs, sx, sv, f):
    _gravity_springs(x, v, dt, nsteps, g, m, ks, kd, rest, xs, vs, sx, sv, f, 2)


@hand_kernel
def rk4_gravity_springs_3d(x, v, dt, nsteps, g, m, ks, kd, rest, xs, vs, sx, sv, f):
    _gravity_springs(x, v, dt, nsteps, g, m, ks, kd, rest, xs, vs, sx, sv, f, 3)


@hand_kernel
def rk4_springs_2d(x, v, dt, nsteps, m, ks, kd, rest, xs, vs, sx, sv, f):
    _springs(x, v, dt, nsteps, m, ks, kd, rest, xs, vs, sx, sv, f, 2)


@hand_kernel
def rk4_springs_3d(x, v, dt, nsteps, m, ks, kd, rest, xs, vs, sx, sv, f):
    _springs(x, v, dt, nsteps, m, ks, kd, rest, xs, vs, sx, sv, f, 3)


@hand_kernel
def rk4_gravity_floor_2d(x, v, dt, nsteps, g, restitution, eps, rest_speed, xs, vs, sx, sv,
                         resting):
    _gravity_floor(x, v, dt, nsteps, g, restitution, eps, rest_speed, xs, vs, sx, sv, resting, 2)


@hand_kernel
def rk4_gravity_floor_3d(x, v, dt, nsteps, g, restitution, eps, rest_speed, xs, vs, sx, sv,
                         resting):
    _gravity_floor(x, v, dt, nsteps, g, restitution, eps, rest_speed, xs, vs, sx, sv, resting, 3)


@hand_kernel
def rk4_magnetic_2d(x, v, dt, nsteps, w, xs, vs, sx, sv):
    for _ in range(nsteps):
        _magnetic_2d_stage(0, v, w, x, v, xs, vs, sx, sv, dt)
        _magnetic_2d_stage(1, vs, w, x, v, xs, vs, sx, sv, dt)
        _magnetic_2d_stage(2, vs, w, x, v, xs, vs, sx, sv, dt)
        _magnetic_2d_stage(3, vs, w, x, v, xs, vs, sx, sv, dt)


@hand_kernel
def rk4_magnetic_3d(x, v, dt, nsteps, w, xs, vs, sx, sv):
    for _ in range(nsteps):
        _magnetic_3d_stage(0, v, w, x, v, xs, vs, sx, sv, dt)
        _magnetic_3d_stage(1, vs, w, x, v, xs, vs, sx, sv, dt)
        _magnetic_3d_stage(2, vs, w, x, v, xs, vs, sx, sv, dt)
        _magnetic_3d_stage(3, vs, w, x, v, xs, vs, sx, sv, dt)


@hand_kernel
def rk4_control_2d(x, v, dt, nsteps, u, inv_m, xs, vs, sx, sv):
    _control(x, v, dt, nsteps, u, inv_m, xs, vs, sx, sv, 2)


@hand_kernel
def rk4_control_3d(x, v, dt, nsteps, u, inv_m, xs, vs, sx, sv):
    _control(x, v, dt, nsteps, u, inv_m, xs, vs, sx, sv, 3)


@hand_kernel
def rk4_gravity_drag_springs_2d(x, v, dt, nsteps, g, m, k, ks, kd, rest, xs, vs, sx, sv, f):
    _gravity_drag_springs(x, v, dt, nsteps, g, m, k, ks, kd, rest, xs, vs, sx, sv, f, 2)


@hand_kernel
def rk4_gravity_drag_springs_3d(x, v, dt, nsteps, g, m, k, ks, kd, rest, xs, vs, sx, sv, f):
    _gravity_drag_springs(x, v, dt, nsteps, g, m, k, ks, kd, rest, xs, vs, sx, sv, f, 3)


@hand_kernel
def rk4_chain_floor_2d(x, v, dt, nsteps, g, m, k, ks, kd, rest, restitution, eps, rest_speed,
                       xs, vs, sx, sv, f, resting):
    _chain_floor(x, v, dt, nsteps, g, m, k, ks, kd, rest, restitution, eps, rest_speed, xs, vs,
                 sx, sv, f, resting, 2)


@hand_kernel
def rk4_chain_floor_3d(x, v, dt, nsteps, g, m, k, ks, kd, rest, restitution, eps, rest_speed,
                       xs, vs, sx, sv, f, resting):
    _chain_floor(x, v, dt, nsteps, g, m, k, ks, kd, rest, restitution, eps, rest_speed, xs, vs,
                 sx, sv, f, resting, 3)


#: the hand-written kernel of each (composition, dimension)
KERNELS: dict[tuple[str, int], Callable[..., None]] = {
    ("gravity", 2): rk4_gravity_2d,
    ("gravity", 3): rk4_gravity_3d,
    ("gravity+drag", 2): rk4_gravity_drag_2d,
    ("gravity+drag", 3): rk4_gravity_drag_3d,
    ("gravity+springs", 2): rk4_gravity_springs_2d,
    ("gravity+springs", 3): rk4_gravity_springs_3d,
    ("springs", 2): rk4_springs_2d,
    ("springs", 3): rk4_springs_3d,
    ("gravity+floor", 2): rk4_gravity_floor_2d,
    ("gravity+floor", 3): rk4_gravity_floor_3d,
    ("magnetic", 2): rk4_magnetic_2d,
    ("magnetic", 3): rk4_magnetic_3d,
    ("control", 2): rk4_control_2d,
    ("control", 3): rk4_control_3d,
    ("gravity+drag+springs", 2): rk4_gravity_drag_springs_2d,
    ("gravity+drag+springs", 3): rk4_gravity_drag_springs_3d,
    ("gravity+drag+springs+floor", 2): rk4_chain_floor_2d,
    ("gravity+drag+springs+floor", 3): rk4_chain_floor_3d,
}


# -- the hand-written RK4, fused: the four stages of a particle at once ------------------------
# Where each particle's force depends on that particle alone, a kernel written for the scene
# needs no stage arrays: it takes each particle through the four stages in registers, reading
# and writing its state once a step. These bodies do that, with the same arithmetic as above.

@njit(cache=True, inline="always")
def _gravity_fused(x, v, dt, nsteps, g, d):
    """``_gravity`` with the stages fused per particle."""
    half = 0.5 * dt
    sixth = dt / 6.0
    for _ in range(nsteps):
        for i in range(x.shape[0]):
            for a in range(d):
                x0 = x[i, a]
                v0 = v[i, a]
                ga = g[a]
                v2 = v0 + half * ga
                v3 = v0 + half * ga
                v4 = v0 + dt * ga
                x[i, a] = x0 + sixth * (v0 + 2.0 * v2 + 2.0 * v3 + v4)
                v[i, a] = v0 + sixth * (ga + 2.0 * ga + 2.0 * ga + ga)


@njit(cache=True, inline="always")
def _gravity_drag_fused(x, v, dt, nsteps, g, rate, d):
    """``_gravity_drag`` with the stages fused per particle."""
    half = 0.5 * dt
    sixth = dt / 6.0
    for _ in range(nsteps):
        for i in range(x.shape[0]):
            for a in range(d):
                x0 = x[i, a]
                v0 = v[i, a]
                ga = g[a]
                k1 = ga - rate * v0
                v2 = v0 + half * k1
                k2 = ga - rate * v2
                v3 = v0 + half * k2
                k3 = ga - rate * v3
                v4 = v0 + dt * k3
                k4 = ga - rate * v4
                x[i, a] = x0 + sixth * (v0 + 2.0 * v2 + 2.0 * v3 + v4)
                v[i, a] = v0 + sixth * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


@njit(cache=True, inline="always")
def _control_fused(x, v, dt, nsteps, u, inv_m, d):
    """``_control`` with the stages fused per particle."""
    half = 0.5 * dt
    sixth = dt / 6.0
    for _ in range(nsteps):
        for i in range(x.shape[0]):
            for a in range(d):
                x0 = x[i, a]
                v0 = v[i, a]
                k = u[i, a] * inv_m
                v2 = v0 + half * k
                v3 = v0 + half * k
                v4 = v0 + dt * k
                x[i, a] = x0 + sixth * (v0 + 2.0 * v2 + 2.0 * v3 + v4)
                v[i, a] = v0 + sixth * (k + 2.0 * k + 2.0 * k + k)


@njit(cache=True, inline="always")
def _gravity_floor_fused(x, v, dt, nsteps, g, restitution, eps, rest_speed, d):
    """``_gravity_floor`` with the stages fused per particle: its contact test, four stages and
    collision in one pass."""
    half = 0.5 * dt
    sixth = dt / 6.0
    for _ in range(nsteps):
        for i in range(x.shape[0]):
            resting = abs(x[i, FLOOR_AXIS]) < eps and abs(v[i, FLOOR_AXIS]) < rest_speed
            for a in range(d):
                x0 = x[i, a]
                v0 = v[i, a]
                ga = _floor_gravity(g, a, resting)
                v2 = v0 + half * ga
                v3 = v0 + half * ga
                v4 = v0 + dt * ga
                x[i, a] = x0 + sixth * (v0 + 2.0 * v2 + 2.0 * v3 + v4)
                v[i, a] = v0 + sixth * (ga + 2.0 * ga + 2.0 * ga + ga)
            _collide_floor(x, v, i, _floor_gravity(g, FLOOR_AXIS, resting), dt, restitution,
                           eps, rest_speed)


@hand_kernel
def rk4_gravity_fused_2d(x, v, dt, nsteps, g):
    _gravity_fused(x, v, dt, nsteps, g, 2)


@hand_kernel
def rk4_gravity_fused_3d(x, v, dt, nsteps, g):
    _gravity_fused(x, v, dt, nsteps, g, 3)


@hand_kernel
def rk4_gravity_drag_fused_2d(x, v, dt, nsteps, g, rate):
    _gravity_drag_fused(x, v, dt, nsteps, g, rate, 2)


@hand_kernel
def rk4_gravity_drag_fused_3d(x, v, dt, nsteps, g, rate):
    _gravity_drag_fused(x, v, dt, nsteps, g, rate, 3)


@hand_kernel
def rk4_control_fused_2d(x, v, dt, nsteps, u, inv_m):
    _control_fused(x, v, dt, nsteps, u, inv_m, 2)


@hand_kernel
def rk4_control_fused_3d(x, v, dt, nsteps, u, inv_m):
    _control_fused(x, v, dt, nsteps, u, inv_m, 3)


@hand_kernel
def rk4_gravity_floor_fused_2d(x, v, dt, nsteps, g, restitution, eps, rest_speed):
    _gravity_floor_fused(x, v, dt, nsteps, g, restitution, eps, rest_speed, 2)


@hand_kernel
def rk4_gravity_floor_fused_3d(x, v, dt, nsteps, g, restitution, eps, rest_speed):
    _gravity_floor_fused(x, v, dt, nsteps, g, restitution, eps, rest_speed, 3)


@hand_kernel
def rk4_magnetic_fused_2d(x, v, dt, nsteps, w):
    """``rk4_magnetic_2d`` with the stages fused per particle."""
    half = 0.5 * dt
    sixth = dt / 6.0
    for _ in range(nsteps):
        for i in range(x.shape[0]):
            vx0 = v[i, 0]
            vy0 = v[i, 1]
            ax1 = w * vy0
            ay1 = -w * vx0
            vx2 = vx0 + half * ax1
            vy2 = vy0 + half * ay1
            ax2 = w * vy2
            ay2 = -w * vx2
            vx3 = vx0 + half * ax2
            vy3 = vy0 + half * ay2
            ax3 = w * vy3
            ay3 = -w * vx3
            vx4 = vx0 + dt * ax3
            vy4 = vy0 + dt * ay3
            ax4 = w * vy4
            ay4 = -w * vx4
            x[i, 0] += sixth * (vx0 + 2.0 * vx2 + 2.0 * vx3 + vx4)
            x[i, 1] += sixth * (vy0 + 2.0 * vy2 + 2.0 * vy3 + vy4)
            v[i, 0] = vx0 + sixth * (ax1 + 2.0 * ax2 + 2.0 * ax3 + ax4)
            v[i, 1] = vy0 + sixth * (ay1 + 2.0 * ay2 + 2.0 * ay3 + ay4)


@njit(cache=True, inline="always")
def _cross(vx, vy, vz, wx, wy, wz):
    """v x w."""
    return vy * wz - vz * wy, vz * wx - vx * wz, vx * wy - vy * wx


@hand_kernel
def rk4_magnetic_fused_3d(x, v, dt, nsteps, w):
    """``rk4_magnetic_3d`` with the stages fused per particle."""
    half = 0.5 * dt
    sixth = dt / 6.0
    wx, wy, wz = w[0], w[1], w[2]
    for _ in range(nsteps):
        for i in range(x.shape[0]):
            vx0 = v[i, 0]
            vy0 = v[i, 1]
            vz0 = v[i, 2]
            ax1, ay1, az1 = _cross(vx0, vy0, vz0, wx, wy, wz)
            vx2 = vx0 + half * ax1
            vy2 = vy0 + half * ay1
            vz2 = vz0 + half * az1
            ax2, ay2, az2 = _cross(vx2, vy2, vz2, wx, wy, wz)
            vx3 = vx0 + half * ax2
            vy3 = vy0 + half * ay2
            vz3 = vz0 + half * az2
            ax3, ay3, az3 = _cross(vx3, vy3, vz3, wx, wy, wz)
            vx4 = vx0 + dt * ax3
            vy4 = vy0 + dt * ay3
            vz4 = vz0 + dt * az3
            ax4, ay4, az4 = _cross(vx4, vy4, vz4, wx, wy, wz)
            x[i, 0] += sixth * (vx0 + 2.0 * vx2 + 2.0 * vx3 + vx4)
            x[i, 1] += sixth * (vy0 + 2.0 * vy2 + 2.0 * vy3 + vy4)
            x[i, 2] += sixth * (vz0 + 2.0 * vz2 + 2.0 * vz3 + vz4)
            v[i, 0] = vx0 + sixth * (ax1 + 2.0 * ax2 + 2.0 * ax3 + ax4)
            v[i, 1] = vy0 + sixth * (ay1 + 2.0 * ay2 + 2.0 * ay3 + ay4)
            v[i, 2] = vz0 + sixth * (az1 + 2.0 * az2 + 2.0 * az3 + az4)


#: the fused hand-written kernel of each particle-local (composition, dimension)
FUSED_KERNELS: dict[tuple[str, int], Callable[..., None]] = {
    ("gravity", 2): rk4_gravity_fused_2d,
    ("gravity", 3): rk4_gravity_fused_3d,
    ("gravity+drag", 2): rk4_gravity_drag_fused_2d,
    ("gravity+drag", 3): rk4_gravity_drag_fused_3d,
    ("gravity+floor", 2): rk4_gravity_floor_fused_2d,
    ("gravity+floor", 3): rk4_gravity_floor_fused_3d,
    ("magnetic", 2): rk4_magnetic_fused_2d,
    ("magnetic", 3): rk4_magnetic_fused_3d,
    ("control", 2): rk4_control_fused_2d,
    ("control", 3): rk4_control_fused_3d,
}
#: the compositions whose forces are each particle's own (``FUSED_KERNELS``)
PARTICLE_LOCAL: tuple[str, ...] = ("gravity", "gravity+drag", "gravity+floor", "magnetic",
                                   "control")


# -- the scenes, for the project and by hand ---------------------------------------------------
def initial_state(n: int, d: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Positions and velocities ``(n, d)`` (m, m/s) shared by every composition: particle i at
    x_0 = 0.1 i m; the even ones resting on the floor (x_1 = 0, no normal velocity), the odd
    ones 0.5 to 1 m above it; velocities N(0, 0.1^2) (m/s), a little spread along x_2 in 3-D."""
    rng = np.random.default_rng(seed)
    x = np.zeros((n, d))
    v = 0.1 * rng.standard_normal((n, d))
    x[:, 0] = 0.1 * np.arange(n)
    odd = np.arange(n) % 2 == 1
    x[:, FLOOR_AXIS] = np.where(odd, 0.5 + 0.5 * rng.random(n), 0.0)
    v[~odd, FLOOR_AXIS] = 0.0
    if d == 3:
        x[:, 2] = 0.1 * rng.random(n)
    return x, v


def gravity(d: int) -> np.ndarray:
    """The gravitational acceleration ``(d,)`` (m/s^2), towards the floor."""
    g = np.zeros(d)
    g[FLOOR_AXIS] = -G
    return g


def chain_rest(x: np.ndarray) -> np.ndarray:
    """The chain springs' rest lengths ``(n - 1,)`` (m): their lengths at positions ``x``, as
    ``sim.DampedSprings(rest=None)`` takes them."""
    return np.linalg.norm(x[:-1] - x[1:], axis=1)


def control_forces(n: int, d: int, seed: int = 1) -> np.ndarray:
    """The constant control force ``(n, d)`` (N) of the ``control`` composition."""
    return CONTROL_SCALE * np.random.default_rng(seed).standard_normal((n, d))


def magnetic_rate(d: int) -> float | np.ndarray:
    """q B / m (1/s): the scalar out of the plane in 2-D, a 3-vector in 3-D."""
    if d == 2:
        return CHARGE * B_2D / MASS
    return CHARGE * np.array(B_3D) / MASS


def project_scene(key: str, x: np.ndarray, v: np.ndarray) -> sim.ParticleSystem:
    """The composition ``key`` built with the project's public API from positions and velocities
    ``(n, d)``."""
    n, d = x.shape
    uses = COMPOSITIONS[key]
    ps = sim.ParticleSystem(x, v, m=MASS)
    if "gravity" in uses:
        ps.add(sim.Gravity(gravity(d)))
    if "drag" in uses:
        ps.add(sim.ViscousDrag(DRAG))
    if "springs" in uses:
        pairs = np.stack([np.arange(n - 1), np.arange(1, n)], axis=1)
        ps.add(sim.DampedSprings(pairs, ks=KS, kd=KD))
    if "floor" in uses:
        normal = np.zeros(d)
        normal[FLOOR_AXIS] = 1.0
        ps.add(sim.Plane(np.zeros(d), normal, restitution=RESTITUTION, friction=0.0,
                         eps=FLOOR_EPS, rest_speed=FLOOR_REST_SPEED))
    if "magnetic" in uses:
        ps.add(sim.MagneticField(B_2D if d == 2 else np.array(B_3D), q=CHARGE))
    if "control" in uses:
        ps.add(sim.ControlForce())
        ps.set_control(control_forces(n, d))
    return ps


def hand_params(key: str, x: np.ndarray) -> tuple:
    """The hand-written kernel's arguments after ``(x, v, dt, nsteps)`` for composition ``key``
    at the start positions ``x`` ``(n, d)``: the scene's numbers and fresh scratch arrays."""
    n, d = x.shape
    g = gravity(d)
    stages = tuple(np.zeros((n, d)) for _ in range(4))  # xs, vs, sx, sv
    f = np.zeros((n, d))
    resting = np.zeros(n, dtype=np.bool_)
    rest = chain_rest(x)
    floor = (RESTITUTION, FLOOR_EPS, FLOOR_REST_SPEED)
    if key == "gravity":
        return (g, *stages)
    if key == "gravity+drag":
        return (g, DRAG / MASS, *stages)
    if key == "gravity+springs":
        return (g, MASS, KS, KD, rest, *stages, f)
    if key == "springs":
        return (MASS, KS, KD, rest, *stages, f)
    if key == "gravity+floor":
        return (g, *floor, *stages, resting)
    if key == "magnetic":
        return (magnetic_rate(d), *stages)
    if key == "control":
        return (control_forces(n, d), 1.0 / MASS, *stages)
    if key == "gravity+drag+springs":
        return (g, MASS, DRAG, KS, KD, rest, *stages, f)
    if key == "gravity+drag+springs+floor":
        return (g, MASS, DRAG, KS, KD, rest, *floor, *stages, f, resting)
    raise ValueError(f"unknown composition {key!r}; choose one of {list(COMPOSITIONS)}")


def fused_params(key: str, x: np.ndarray) -> tuple:
    """``hand_params`` for the fused kernel of a particle-local composition (no scratch)."""
    n, d = x.shape
    if key == "gravity":
        return (gravity(d),)
    if key == "gravity+drag":
        return (gravity(d), DRAG / MASS)
    if key == "gravity+floor":
        return (gravity(d), RESTITUTION, FLOOR_EPS, FLOOR_REST_SPEED)
    if key == "magnetic":
        return (magnetic_rate(d),)
    if key == "control":
        return (control_forces(n, d), 1.0 / MASS)
    raise ValueError(f"no fused kernel for {key!r}; the particle-local compositions are "
                     f"{list(PARTICLE_LOCAL)}")


@dataclass
class HandScene:
    """A hand-written kernel with its scene's state and preallocated scratch."""

    kernel: Callable[..., None]
    x: np.ndarray  # (n, d) positions (m), advanced in place
    v: np.ndarray  # (n, d) velocities (m/s), advanced in place
    params: tuple  # the kernel's arguments after (x, v, dt, nsteps)

    @classmethod
    def of(cls, key: str, x: np.ndarray, v: np.ndarray, fused: bool = False) -> HandScene:
        """Composition ``key`` from positions and velocities ``(n, d)`` (copied); with
        ``fused`` its kernel that fuses the stages per particle (``PARTICLE_LOCAL`` only)."""
        if fused:
            return cls(FUSED_KERNELS[key, x.shape[1]], x.copy(), v.copy(), fused_params(key, x))
        return cls(KERNELS[key, x.shape[1]], x.copy(), v.copy(), hand_params(key, x))

    def run(self, dt: float, nsteps: int) -> None:
        """``nsteps`` RK4 steps of ``dt`` (s)."""
        self.kernel(self.x, self.v, dt, nsteps, *self.params)


# -- timing the compositions -------------------------------------------------------------------
def sim_timer(ps: sim.ParticleSystem, dt: float, steps: int) -> Callable[[], float]:
    """A timer of ``steps`` RK4 steps of ``ps`` from its state now: ns per particle-step."""
    start = ps.get_state()

    def timed() -> float:
        ps.set_state(start, t=0.0)
        t0 = time.perf_counter()
        ps.run(steps * dt, dt, "rk4")
        return (time.perf_counter() - t0) / (steps * ps.n) * 1e9

    return timed


def hand_timer(hs: HandScene, dt: float, steps: int) -> Callable[[], float]:
    """A timer of ``steps`` hand-written steps from the scene's state now: ns per particle-step."""
    x0, v0 = hs.x.copy(), hs.v.copy()

    def timed() -> float:
        hs.x[...] = x0
        hs.v[...] = v0
        t0 = time.perf_counter()
        hs.run(dt, steps)
        return (time.perf_counter() - t0) / (steps * x0.shape[0]) * 1e9

    return timed


def calibrated_steps(ps: sim.ParticleSystem, dt: float, target: float) -> int:
    """An even step count with which ``ps.run`` takes about ``target`` seconds (its kernels are
    compiled first); the state is left as it was."""
    start = ps.get_state()
    ps.run(2 * dt, dt, "rk4")  # compile or load the kernels
    trial = max(2, 2 * (10_000 // ps.n))
    ps.set_state(start, t=0.0)
    t0 = time.perf_counter()
    ps.run(trial * dt, dt, "rk4")
    elapsed = time.perf_counter() - t0
    ps.set_state(start, t=0.0)
    return max(2, 2 * round(0.5 * trial * target / elapsed))


Cell = tuple[int, int, str, str]  # (d, n, composition, "sim", "hand" or "fused")


def measure_compositions(dims: list[int], sizes: list[int], repeats: int, target: float
                         ) -> tuple[dict[Cell, list[float]], dict[tuple[int, int, str], int]]:
    """ns per particle-step of every composition, project and hand-written, for each dimension
    and size: the cells of one (d, n) timed in turn, ``repeats`` rounds; and the step count of
    each (d, n, composition)."""
    out: dict[Cell, list[float]] = {}
    step_counts: dict[tuple[int, int, str], int] = {}
    for d in dims:
        for n in sizes:
            x, v = initial_state(n, d)
            timers: dict[Cell, Callable[[], float]] = {}
            for key in COMPOSITIONS:
                ps = project_scene(key, x, v)
                steps = calibrated_steps(ps, DT, target)
                step_counts[d, n, key] = steps
                timers[d, n, key, "sim"] = sim_timer(ps, DT, steps)
                for kind in ("hand", "fused") if key in PARTICLE_LOCAL else ("hand",):
                    hs = HandScene.of(key, x, v, fused=kind == "fused")
                    hs.run(DT, 2)  # compile or load
                    hs.x[...], hs.v[...] = x, v
                    timers[d, n, key, kind] = hand_timer(hs, DT, steps)
            out.update(interleaved(timers, repeats))
    return out, step_counts


# -- the hand-written DOP853 -------------------------------------------------------------------
N_STAGES = hairer.N_STAGES  # 12
DOP_A = np.ascontiguousarray(hairer.A[:N_STAGES, :N_STAGES])
DOP_B = np.ascontiguousarray(hairer.B)
DOP_E3 = np.ascontiguousarray(hairer.E3[:N_STAGES])
DOP_E5 = np.ascontiguousarray(hairer.E5[:N_STAGES])
ERROR_EXPONENT = -1.0 / 8.0  # a step's error is O(h^8)
PI_BETA = 0.04               # the integral gain of the step-size control
SAFETY = 0.9
MIN_FACTOR = 0.2
MAX_FACTOR = 6.0


@njit(cache=True, inline="always")
def _dop_stage_state(out, y, h, K, s):
    """out = y + h sum_{j<s} A[s, j] K[j] (``s`` < 12), or the 8th-order solution with the
    weights B (``s`` = 12); flat ``(N,)`` states, ``K`` ``(13, N)``."""
    n = y.shape[0]
    for i in range(n):
        out[i] = 0.0
    for j in range(s):
        w = DOP_B[j] if s == N_STAGES else DOP_A[s, j]
        if w != 0.0:
            for i in range(n):
                out[i] += w * K[j, i]
    for i in range(n):
        out[i] = y[i] + h * out[i]


@njit(cache=True, inline="always")
def _dop_error(y, ynew, h, K, rtol, atol):
    """Hairer's error estimate (his eq. 10.16): |h| ||e5||^2 / sqrt(N (||e5||^2 + 0.01
    ||e3||^2)), the embedded differences in units of atol + rtol max(|y|, |ynew|)."""
    n = y.shape[0]
    acc5 = 0.0
    acc3 = 0.0
    for i in range(n):
        e5 = 0.0
        e3 = 0.0
        for j in range(N_STAGES):
            e5 += DOP_E5[j] * K[j, i]
            e3 += DOP_E3[j] * K[j, i]
        scale = atol + rtol * max(abs(y[i]), abs(ynew[i]))
        acc5 += (e5 / scale) ** 2
        acc3 += (e3 / scale) ** 2
    if acc5 == 0.0 and acc3 == 0.0:
        return 0.0
    return abs(h) * acc5 / math.sqrt((acc5 + 0.01 * acc3) * n)


@njit(cache=True, inline="always")
def _dop_next_h(err, err_old, hs, h, h_max, last, rejected_last):
    """The step after an accepted step of ``hs`` (s) with error ``err``: PI control,
    hs * clip(0.9 err^(-1/8 + 0.75 beta) err_old^beta, 0.2, 6), no growth right after a
    rejection, at most ``h_max``; ``h`` is kept when the step was a shortened last one."""
    if err == 0.0:
        fac = MAX_FACTOR
    else:
        fac = min(MAX_FACTOR, max(MIN_FACTOR, SAFETY * err ** (ERROR_EXPONENT + 0.75 * PI_BETA)
                                  * err_old ** PI_BETA))
    if rejected_last:
        fac = min(1.0, fac)
    if not last or hs >= h:
        return min(h_max, hs * fac)
    return h


@njit(cache=True, inline="always")
def _dop_shrink(err, hs):
    """The step to retry after a rejected step of ``hs`` (s) with error ``err``."""
    fac = MIN_FACTOR if not err < math.inf else max(MIN_FACTOR, SAFETY * err ** ERROR_EXPONENT)
    return hs * min(1.0, fac)


@njit(cache=True, inline="always")
def _spring_rhs(y, dy, ks, kd, rest, m):
    """Problem 1's derivative: ``y`` ``(8,)`` = [x0, v0, x1, v1] in 2-D, particle 0 pinned at the
    anchor, particle 1 (mass ``m``, kg) on a damped spring (``ks`` N/m, ``kd`` kg/s, ``rest``
    m) to it."""
    dx = y[4] - y[0]
    dz = y[5] - y[1]
    ll = math.sqrt(dx * dx + dz * dz)
    inv = 1.0 / ll
    mag = ks * (ll - rest) + kd * ((y[6] - y[2]) * dx + (y[7] - y[3]) * dz) * inv
    inv_m = 1.0 / m
    dy[0] = y[2]
    dy[1] = y[3]
    dy[2] = 0.0
    dy[3] = 0.0
    dy[4] = y[6]
    dy[5] = y[7]
    dy[6] = -mag * dx * inv * inv_m
    dy[7] = -mag * dz * inv * inv_m


@njit(cache=True, inline="always")
def _chain_rhs(y, dy, g, m, k, ks, kd, rest):
    """Problem 5's derivative: ``y`` ``(4 n,)`` = [x1, v1, ...] in 2-D, a chain of particles of
    mass ``m`` (kg) on damped springs (i, i + 1) (``ks`` N/m, ``kd`` kg/s, ``rest`` m) under
    gravity ``g`` ``(2,)`` (m/s^2) and drag ``k`` (kg/s), the head pinned."""
    Y = y.reshape((y.shape[0] // 4, 2, 2))
    D = dy.reshape(Y.shape)
    n = Y.shape[0]
    for i in range(n):  # the force into D's acceleration rows, then divided by m
        for a in range(2):
            D[i, 0, a] = Y[i, 1, a]
            D[i, 1, a] = m * g[a] - k * Y[i, 1, a]
    for s in range(n - 1):
        j = s + 1
        dx = Y[s, 0, 0] - Y[j, 0, 0]
        dz = Y[s, 0, 1] - Y[j, 0, 1]
        ll = math.sqrt(dx * dx + dz * dz)
        inv = 1.0 / ll
        vdot = (Y[s, 1, 0] - Y[j, 1, 0]) * dx + (Y[s, 1, 1] - Y[j, 1, 1]) * dz
        mag = ks * (ll - rest) + kd * vdot * inv
        fx = -mag * dx * inv
        fz = -mag * dz * inv
        D[s, 1, 0] += fx
        D[s, 1, 1] += fz
        D[j, 1, 0] -= fx
        D[j, 1, 1] -= fz
    inv_m = 1.0 / m
    D[0, 1, 0] = 0.0
    D[0, 1, 1] = 0.0
    for i in range(1, n):
        for a in range(2):
            D[i, 1, a] *= inv_m


@hand_kernel
def dop853_spring(y0, y, ynew, K, t_end, h_max, rtol, atol, ks, kd, rest, m, stats):
    """Problem 1 from ``y0`` ``(8,)`` at t = 0 to ``t_end`` (s) with DOP853, first and largest
    step ``h_max`` (s), into ``y`` ``(8,)``; ``ynew`` ``(8,)`` and ``K`` ``(13, 8)`` are the
    trial state and stage scratch. ``stats`` (int64, 3) accumulates the accepted and rejected
    steps and the derivative evaluations."""
    for i in range(y0.shape[0]):
        y[i] = y0[i]
    _spring_rhs(y, K[0], ks, kd, rest, m)
    stats[2] += 1
    t = 0.0
    h = h_max
    err_old = 1e-4
    rejected_last = False
    while t < t_end:
        last = t + h * (1.0 + 1e-9) >= t_end
        hs = t_end - t if last else h
        for s in range(1, N_STAGES + 1):
            _dop_stage_state(ynew, y, hs, K, s)
            _spring_rhs(ynew, K[s], ks, kd, rest, m)
        stats[2] += N_STAGES
        err = _dop_error(y, ynew, hs, K, rtol, atol)
        if not err <= 1.0:
            stats[1] += 1
            h = _dop_shrink(err, hs)
            rejected_last = True
            continue
        stats[0] += 1
        for i in range(y.shape[0]):  # the new state; its derivative starts the next step
            y[i] = ynew[i]
            K[0, i] = K[N_STAGES, i]
        t = t_end if last else t + hs
        h = _dop_next_h(err, err_old, hs, h, h_max, last, rejected_last)
        err_old = max(err, 1e-4)
        rejected_last = False


@hand_kernel
def dop853_chain(y0, y, ynew, K, t_end, h_max, rtol, atol, g, m, k, ks, kd, rest, stats):
    """Problem 5 from ``y0`` ``(4 n,)`` at t = 0 to ``t_end`` (s) into ``y``: ``dop853_spring``
    with ``_chain_rhs``."""
    for i in range(y0.shape[0]):
        y[i] = y0[i]
    _chain_rhs(y, K[0], g, m, k, ks, kd, rest)
    stats[2] += 1
    t = 0.0
    h = h_max
    err_old = 1e-4
    rejected_last = False
    while t < t_end:
        last = t + h * (1.0 + 1e-9) >= t_end
        hs = t_end - t if last else h
        for s in range(1, N_STAGES + 1):
            _dop_stage_state(ynew, y, hs, K, s)
            _chain_rhs(ynew, K[s], g, m, k, ks, kd, rest)
        stats[2] += N_STAGES
        err = _dop_error(y, ynew, hs, K, rtol, atol)
        if not err <= 1.0:
            stats[1] += 1
            h = _dop_shrink(err, hs)
            rejected_last = True
            continue
        stats[0] += 1
        for i in range(y.shape[0]):  # the new state; its derivative starts the next step
            y[i] = ynew[i]
            K[0, i] = K[N_STAGES, i]
        t = t_end if last else t + hs
        h = _dop_next_h(err, err_old, hs, h, h_max, last, rejected_last)
        err_old = max(err, 1e-4)
        rejected_last = False


def hand_dop853(prob: acc.Problem, rtol: float, atol: float
                ) -> tuple[Callable[[], np.ndarray], np.ndarray]:
    """A solve of accuracy problem ``prob`` ("1" or "5") to ``prob.T`` by the hand-written
    DOP853 (first and largest step ``prob.dt_max``): the call, returning the final state
    ``(state_dim,)`` (an array the next call overwrites), and its ``stats`` array (accepted,
    rejected, evaluations; accumulated). The scratch is allocated here, once."""
    y0 = prob.build().get_state()
    y, ynew, K = np.empty_like(y0), np.empty_like(y0), np.empty((N_STAGES + 1, y0.shape[0]))
    stats = np.zeros(3, dtype=np.int64)
    if prob.key == "1":
        def solve() -> np.ndarray:
            dop853_spring(y0, y, ynew, K, prob.T, prob.dt_max, rtol, atol, acc.SPRING_KS,
                          acc.SPRING_KD, acc.SPRING_REST, acc.SPRING_MASS, stats)
            return y
    elif prob.key == "5":
        def solve() -> np.ndarray:
            dop853_chain(y0, y, ynew, K, prob.T, prob.dt_max, rtol, atol, acc.G, acc.HANG_MASS,
                         acc.HANG_DRAG, acc.HANG_KS, acc.HANG_KD, acc.HANG_SPACING, stats)
            return y
    else:
        raise ValueError(f"hand-written DOP853 for problems 1 and 5 only, got {prob.key!r}")
    return solve, stats


def sim_dop853(prob: acc.Problem, rtol: float, atol: float) -> sim.ParticleSystem:
    """``prob`` built and run to ``prob.T`` by the project's ``dop853`` (first and largest step
    ``prob.dt_max``)."""
    ps = prob.build()
    ps.run(prob.T, prob.dt_max, "dop853", rtol=rtol, atol=atol)
    return ps


@dataclass
class AdaptiveRow:
    """One problem and tolerance of the adaptive table; times in us per solve."""

    problem: str
    rtol: float
    sim_steps: tuple[int, int, int]   # accepted, rejected, derivative evaluations
    hand_steps: tuple[int, int, int]
    state_diff: float                 # max |y_sim - y_hand| / max |y_sim|
    sim_run: list[float]
    sim_built: list[float]
    hand: list[float]
    sim_call: list[float] = dataclasses.field(default_factory=list)  # ps.run(0) on a new system


def measure_adaptive(repeats: int, target: float) -> list[AdaptiveRow]:
    """The project's and the hand-written DOP853 on accuracy problems 1 and 5 at rtol 1e-6 and
    1e-9 (atol = rtol * ``atol_scale``): step counts and times of ``repeats`` rounds, each
    timing as many solves as take about ``target`` seconds."""
    probs = {p.key: p for p in acc.problems()}
    rows = []
    timers: dict[tuple[int, str], Callable[[], float]] = {}
    for key in ("1", "5"):
        prob = probs[key]
        for rtol in (1e-6, 1e-9):
            atol = rtol * prob.atol_scale
            ps = sim_dop853(prob, rtol, atol)
            st = ps.last_run_stats
            solve, stats = hand_dop853(prob, rtol, atol)
            y = solve()
            ref = ps.get_state()
            rows.append(AdaptiveRow(
                key, rtol, (st["accepted"], st["rejected"], st["nfev"]),
                (int(stats[0]), int(stats[1]), int(stats[2])),
                float(np.max(np.abs(y - ref)) / np.max(np.abs(ref))), [], [], []))
            t0 = time.perf_counter()
            sim_dop853(prob, rtol, atol)
            reps = max(1, round(target / (time.perf_counter() - t0)))
            r = len(rows) - 1
            timers[r, "sim_run"] = _sim_run_timer(prob, rtol, atol, reps)
            timers[r, "sim_call"] = _sim_run_timer(prob, rtol, atol, reps, 0.0)
            timers[r, "sim_built"] = _per_call_timer(lambda p=prob, a=rtol, b=atol:
                                                     sim_dop853(p, a, b), reps)
            timers[r, "hand"] = _per_call_timer(solve, reps)
    times = interleaved(timers, repeats)
    for (r, kind), values in times.items():
        setattr(rows[r], kind, values)
    return rows


def _sim_run_timer(prob: acc.Problem, rtol: float, atol: float, reps: int,
                   duration: float | None = None) -> Callable[[], float]:
    """us per ``ps.run`` of ``prob`` by ``dop853`` over ``duration`` (s; default ``prob.T``),
    each on a new system built and packed beforehand. With ``duration`` 0 the run takes no
    step: its cost is what a run pays besides its steps (one derivative evaluation included)."""
    T = prob.T if duration is None else duration

    def timed() -> float:
        systems = [prob.build() for _ in range(reps)]
        for ps in systems:
            ps.packed()
        t0 = time.perf_counter()
        for ps in systems:
            ps.run(T, prob.dt_max, "dop853", rtol=rtol, atol=atol)
        return (time.perf_counter() - t0) / reps * 1e6

    return timed


def _per_call_timer(fn: Callable[[], object], reps: int) -> Callable[[], float]:
    """us per call of ``fn``, ``reps`` calls a round."""
    def timed() -> float:
        t0 = time.perf_counter()
        for _ in range(reps):
            fn()
        return (time.perf_counter() - t0) / reps * 1e6

    return timed


# -- the report --------------------------------------------------------------------------------
def _med(values: list[float]) -> float:
    return statistics.median(values)


def _size(n: int) -> str:
    return {10_000: "10^4", 100_000: "10^5"}.get(n, f"{n:,}")


def composition_tables(res: dict[Cell, list[float]], dims: list[int], sizes: list[int]) -> None:
    """Print, per dimension, ns per particle-step: project / hand-written = ratio, against the
    stage-array kernels and, for the particle-local compositions, the fused ones; and issue
    16's gravity target against both."""
    for d in dims:
        print(f"\n### {d}-D: ns per particle-step, project `rk4` / hand-written = ratio\n")
        print("| composition | " + " | ".join(f"n = {_size(n)}" for n in sizes) + " |")
        print("|---|" + "---:|" * len(sizes))
        for key in COMPOSITIONS:
            cells = []
            for n in sizes:
                s, h = res[d, n, key, "sim"], res[d, n, key, "hand"]
                cells.append(f"{_med(s):.1f} / {_med(h):.1f} = {paired_ratio(s, h):.2f}x")
            print(f"| {key} | " + " | ".join(cells) + " |")
    for d in dims:
        print(f"\n### {d}-D, the compositions whose forces are each particle's own: project / "
              "hand-written with the four stages fused per particle = ratio (ns per "
              "particle-step)\n")
        print("| composition | " + " | ".join(f"n = {_size(n)}" for n in sizes) + " |")
        print("|---|" + "---:|" * len(sizes))
        for key in PARTICLE_LOCAL:
            cells = []
            for n in sizes:
                s, f = res[d, n, key, "sim"], res[d, n, key, "fused"]
                cells.append(f"{_med(s):.1f} / {_med(f):.1f} = {paired_ratio(s, f):.2f}x")
            print(f"| {key} | " + " | ".join(cells) + " |")
    for kind, label in (("hand", "stage arrays"), ("fused", "stages fused per particle")):
        worst = max((paired_ratio(res[d, n, "gravity", "sim"], res[d, n, "gravity", kind]), d, n)
                    for d in dims for n in sizes)
        verdict = "met" if worst[0] <= 1.5 else "not met"
        print(f"\nIssue 16's target, gravity-only within 1.5x of the hand-written kernel "
              f"({label}) at every n and d: {verdict} (largest ratio {worst[0]:.2f}x, "
              f"{worst[1]}-D n = {_size(worst[2])})")


def sum_table(res: dict[Cell, list[float]], dims: list[int], sizes: list[int]) -> None:
    """Print the sum check: each multi-force composition against gravity + marginal costs."""
    print("\n### A scene's cost is the sum of what it uses (ns per particle-step, medians)\n")
    print("Marginal cost of a force = cost(gravity + it) - cost(gravity); predicted = "
          "gravity + the marginals of what the scene adds; in brackets measured / predicted "
          "(1 = the cost is the sum of the parts).\n")
    print("| d | n | kernel | gravity | +drag | +springs | +floor | g+drag+springs: predicted "
          "/ measured | g+drag+springs+floor: predicted / measured |")
    print("|---|---:|---|---:|---:|---:|---:|---:|---:|")
    for d in dims:
        for n in sizes:
            for kind in ("sim", "hand"):
                c = {key: _med(res[d, n, key, kind]) for key in COMPOSITIONS}
                base = c["gravity"]
                drag = c["gravity+drag"] - base
                springs = c["gravity+springs"] - base
                floor = c["gravity+floor"] - base
                p3 = base + drag + springs
                m3 = c["gravity+drag+springs"]
                p4 = p3 + floor
                m4 = c["gravity+drag+springs+floor"]
                label = "project" if kind == "sim" else "hand-written"
                print(f"| {d} | {_size(n)} | {label} | {base:.1f} | {drag:+.1f} | {springs:+.1f} "
                      f"| {floor:+.1f} | {p3:.1f} / {m3:.1f} ({m3 / p3:.2f}) | {p4:.1f} / "
                      f"{m4:.1f} ({m4 / p4:.2f}) |")


def adaptive_table(rows: list[AdaptiveRow]) -> None:
    """Print the project's dop853 against the hand-written DOP853."""
    print("\n### Adaptive bookkeeping: `dop853` against a hand-written numba DOP853\n")
    print("Steps: accepted / rejected (derivative evaluations). Times: us per solve, medians. "
          "'run' = `ps.run` alone (the system built and packed before timing); 'call' = what "
          "a run pays besides its steps (`ps.run(0.0, ...)` on a new system); 'built' = "
          "`prob.build()` + `ps.run`, as a user's script runs it; 'hand' = the hand-written "
          "solve (scratch allocated once). ns per derivative evaluation = time / evaluations, "
          "the integrator's bookkeeping included; the project's without its call cost. State "
          "diff = max |y_project - y_hand| / max |y_project| at T.\n")
    print("| problem | rtol | steps project | steps hand | project run | of it call | "
          "project built | hand | run / hand | built / hand | ns/eval project | "
          "ns/eval hand | state diff |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for r in rows:
        sa, sr, sf = r.sim_steps
        ha, hr, hf = r.hand_steps
        run, call = _med(r.sim_run), _med(r.sim_call)
        built, hand = _med(r.sim_built), _med(r.hand)
        print(f"| {r.problem} | {r.rtol:.0e} | {sa} / {sr} ({sf}) | {ha} / {hr} ({hf}) | "
              f"{run:.1f} | {call:.1f} | {built:.1f} | {hand:.1f} | "
              f"{paired_ratio(r.sim_run, r.hand):.2f}x | "
              f"{paired_ratio(r.sim_built, r.hand):.2f}x | {(run - call) / sf * 1e3:.1f} | "
              f"{hand / hf * 1e3:.1f} | {r.state_diff:.1e} |")
    same = all(r.sim_steps == r.hand_steps for r in rows)
    print("\nStep counts: " + ("the same in every row." if same else
                               "DIFFERENT in some rows (see above)."))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m sim.bench handwritten", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true", help="fewer sizes and repeats")
    args = parser.parse_args(argv)
    repeats = 5 if args.quick else 15
    sizes = [8, 1024] if args.quick else [8, 1024, 10_000, 100_000]
    dims = [2, 3]
    target = 0.03  # s per timed project run
    t_start = time.perf_counter()
    print(f"sim {sim.__version__} on {os.cpu_count()} cores, load average "
          f"{os.getloadavg()[0]:.2f}; RK4 dt = {DT:g} s, medians of {repeats} interleaved "
          f"rounds; each project run about {target * 1e3:.0f} ms (the hand-written kernel "
          "runs the same steps)")
    res, steps = measure_compositions(dims, sizes, repeats, target)
    ranges = []
    for d in dims:
        for n in sizes:
            counts = [steps[d, n, key] for key in COMPOSITIONS]
            ranges.append(f"{d}-D n = {_size(n)}: {min(counts):,}-{max(counts):,}")
    print("steps per timed run (by composition): " + "; ".join(ranges))
    composition_tables(res, dims, sizes)
    sum_table(res, dims, sizes)
    adaptive_table(measure_adaptive(repeats, 0.02))
    print(f"\nload average at the end {os.getloadavg()[0]:.2f}; the report took "
          f"{time.perf_counter() - t_start:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
