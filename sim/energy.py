"""Energy and momentum of a ``ParticleSystem`` (pinned particles, of infinite mass, excluded).

The sums are taken in float64 as they are: a legal state whose energy or momentum is beyond
float64 (1e300 kg at 1e11 m/s, say) gives ``inf`` (``-inf``, or NaN where overflows of both
signs meet), which these helpers return rather than raise.
"""

from __future__ import annotations

import numpy as np

from .system import ParticleSystem


def _system(ps: object) -> ParticleSystem:
    """``ps`` if it is a ``ParticleSystem``; else ``ValueError`` naming it."""
    if isinstance(ps, ParticleSystem):
        return ps
    from .batch import BatchSystem  # here: sim.batch imports sim.system too

    if isinstance(ps, BatchSystem):
        raise ValueError(
            "ps must be a sim.ParticleSystem, got a BatchSystem: its copies may differ from "
            "the template in masses, springs, gravity and fields, which these helpers read "
            "from a system's force objects; compute a copy's energy on a ParticleSystem in "
            "that copy's state and parameters")
    raise ValueError(f"ps must be a sim.ParticleSystem, got {ps!r}")


def kinetic_energy(ps: ParticleSystem) -> float:
    """Sum of m |v|^2 / 2 over free particles (J); ``inf`` when the true value overflows
    float64."""
    ps = _system(ps)
    free = np.isfinite(ps.m)
    return float(0.5 * np.sum(ps.m[free] * np.sum(ps.v[free] ** 2, axis=1)))


def potential_energy(ps: ParticleSystem) -> float:
    """Potential energy (J) of the conservative forces: gravity (zero at the origin) and springs;
    ``inf`` or ``-inf`` when the true value overflows float64.

    Drag, magnetic, vortex, control and user fields have no potential here and add nothing.
    """
    ps = _system(ps)
    return float(sum(f.potential_energy(ps.x, ps.m) for f in ps.forces))


def total_energy(ps: ParticleSystem) -> float:
    """Kinetic plus potential energy (J); ``inf`` or ``-inf`` when the true value overflows
    float64."""
    ps = _system(ps)
    return kinetic_energy(ps) + potential_energy(ps)


def momentum(ps: ParticleSystem) -> np.ndarray:
    """Total linear momentum (kg m/s) of the free particles, shape ``(d,)``; an entry is
    ``inf`` or ``-inf`` when the true value overflows float64."""
    ps = _system(ps)
    free = np.isfinite(ps.m)
    return np.sum(ps.m[free, None] * ps.v[free], axis=0)
