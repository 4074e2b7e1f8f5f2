"""A slow, obviously correct NumPy reference for ``ParticleSystem.deriv`` (the test oracle).

It is written from the force laws as the docstrings of :mod:`sim.forces`, :mod:`sim.plane` and
the kernels state them, and reads the parameters from the force and plane *objects* (never from
the packed arrays the kernels use), so that a packing or kernel mistake shows up as a mismatch:

- gravity            f_i = m_i g (free particles only)
- viscous drag       f_i = -k_i v_i
- damped spring      f_i = -[ks (L - r) + kd (dv . dx) / L] dx / L, f_j = -f_i, zero at L = 0
- magnetic field     f_i = q_i v_i x B (in 2-D, B = (0, 0, B_z) out of the plane)
- vortex / tornado   f = magnitude (axis x r) / R_c^(tightness + 1) + pull axis / R_c,
                     r the offset of x from the axis, R_c = sqrt(|r|^2 + core^2)
- control            f_i = u_i (``ParticleSystem.control``)
- user field         ``fn(t, x, v, f)`` adds into f
- resting contact    after every other force, plane by plane: a free particle with
                     |(x - P) . N| < eps and |v . N| < rest_speed whose force pushes into the plane
                     (F . N < 0) loses that normal component; with friction k_f the tangential
                     force is reduced by the uncapped Coulomb force k_f (-N . F): opposing the
                     tangential velocity v_t when |v_t| > STICK_FRACTION * rest_speed, else static
                     (the tangential force is cancelled when |F_T| <= k_f (-N . F), otherwise
                     reduced in magnitude by k_f (-N . F)).

The derivative is ``[v_1, f_1/m_1, v_2, f_2/m_2, ...]`` with f/m = 0 for pinned (m = inf)
particles.
"""

from __future__ import annotations

import numpy as np

from .forces import (
    ControlForce,
    DampedSprings,
    ForceField,
    Gravity,
    MagneticField,
    ViscousDrag,
    Vortex,
)
from .system import ParticleSystem

# the stick threshold of the contact law, as a fraction of a plane's rest speed (see
# sim.kernels.contact); restated here so the reference does not import the kernels
STICK_FRACTION = 1e-3


def _embed3(a: np.ndarray) -> np.ndarray:
    """(n, d) vectors as (n, 3), padding 2-D vectors with a zero z component."""
    out = np.zeros((a.shape[0], 3))
    out[:, : a.shape[1]] = a
    return out


def _per_particle(value: np.ndarray, n: int) -> np.ndarray:
    arr = np.asarray(value, dtype=np.float64)
    return np.full(n, float(arr)) if arr.ndim == 0 else arr.astype(np.float64)


def reference_forces(ps: ParticleSystem, x: np.ndarray, v: np.ndarray, t: float,
                     contact: bool = True) -> np.ndarray:
    """Total force (N) on every particle, shape (n, d), contact forces included unless
    ``contact`` is False."""
    n, d = x.shape
    m = ps.m
    free = np.isfinite(m)
    f = np.zeros((n, d))
    for force in ps.forces:
        if isinstance(force, Gravity):
            f[free] += m[free, None] * np.asarray(force.g)[None, :]
        elif isinstance(force, ViscousDrag):
            f -= _per_particle(force.k, n)[:, None] * v
        elif isinstance(force, DampedSprings):
            assert force.rest is not None
            ks = np.broadcast_to(force.ks, (len(force.pairs),))
            kd = np.broadcast_to(force.kd, (len(force.pairs),))
            rest = np.broadcast_to(force.rest, (len(force.pairs),))
            for s, (i, j) in enumerate(force.pairs):
                dx = x[i] - x[j]
                dv = v[i] - v[j]
                length = float(np.sqrt(np.dot(dx, dx)))
                if length == 0.0:
                    continue  # direction undefined: no force
                fi = -(ks[s] * (length - rest[s]) + kd[s] * np.dot(dv, dx) / length) * dx / length
                f[i] += fi
                f[j] -= fi
        elif isinstance(force, MagneticField):
            q = _per_particle(force.q, n)
            B = np.asarray(force.B, dtype=np.float64)
            f += q[:, None] * np.cross(_embed3(v), B[None, :])[:, :d]
        elif isinstance(force, Vortex):  # Tornado is a Vortex with a pull
            axis = np.asarray(force.axis, dtype=np.float64)
            axis = axis / np.linalg.norm(axis)
            r = _embed3(x - np.asarray(force.center)[None, :])
            r = r - (r @ axis)[:, None] * axis[None, :]  # offset perpendicular to the axis
            rc = np.sqrt(np.sum(r * r, axis=1) + force.core**2)
            swirl = force.magnitude * np.cross(axis[None, :], r) / rc[:, None] ** (
                force.tightness + 1.0)
            pull = (force.pull / rc)[:, None] * axis[None, :]
            f += (swirl + pull)[:, :d] if d == 3 else swirl[:, :d]
        elif isinstance(force, ControlForce):
            f += ps.control
        elif isinstance(force, ForceField):
            force.fn(float(t), np.ascontiguousarray(x), np.ascontiguousarray(v), f)
        else:  # pragma: no cover - a new force type needs a reference law here
            raise NotImplementedError(f"no reference law for {type(force).__name__}")
    for plane in ps.planes if contact else ():
        N = np.asarray(plane.normal, dtype=np.float64)
        P = np.asarray(plane.point, dtype=np.float64)
        for i in range(n):
            if not free[i]:
                continue
            dist = float(np.dot(x[i] - P, N))
            vn = float(np.dot(v[i], N))
            if not (abs(dist) < plane.eps and abs(vn) < plane.rest_speed):
                continue
            fn = float(np.dot(f[i], N))
            if fn >= 0.0:
                continue  # pulling away from the plane: no contact force
            f[i] = f[i] - fn * N  # F' = F_T
            if plane.friction == 0.0:
                continue
            fmax = plane.friction * -fn
            vt = v[i] - vn * N
            speed = float(np.linalg.norm(vt))
            if speed > STICK_FRACTION * plane.rest_speed:
                f[i] = f[i] - fmax * vt / speed  # kinetic: opposes the sliding velocity
            else:
                ft = float(np.linalg.norm(f[i]))
                f[i] = np.zeros(d) if ft <= fmax else f[i] * (1.0 - fmax / ft)
    return f


def reference_deriv(ps: ParticleSystem, y: np.ndarray | None = None,
                    t: float | None = None) -> np.ndarray:
    """dy/dt = [v_1, f_1/m_1, ...] of ``ps`` at state ``y`` (default: current) and time ``t``."""
    yy = ps.get_state() if y is None else np.asarray(y, dtype=np.float64)
    tt = ps.t if t is None else float(t)
    Y = yy.reshape(ps.n, 2, ps.dim)
    x = Y[:, 0].copy()
    v = Y[:, 1].copy()
    f = reference_forces(ps, x, v, tt)
    m = ps.m
    acc = np.zeros_like(f)
    free = np.isfinite(m)
    acc[free] = f[free] / m[free, None]
    out = np.empty((ps.n, 2, ps.dim))
    out[:, 0] = v
    out[:, 1] = acc
    return out.reshape(-1)


__all__ = ["reference_deriv", "reference_forces"]
