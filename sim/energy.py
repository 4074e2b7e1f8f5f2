"""Energy and momentum of a ``ParticleSystem`` (pinned particles, of infinite mass, excluded)."""

from __future__ import annotations

import numpy as np

from .system import ParticleSystem


def kinetic_energy(ps: ParticleSystem) -> float:
    """Sum of m |v|^2 / 2 over free particles (J)."""
    free = np.isfinite(ps.m)
    return float(0.5 * np.sum(ps.m[free] * np.sum(ps.v[free] ** 2, axis=1)))


def potential_energy(ps: ParticleSystem) -> float:
    """Potential energy (J) of the conservative forces: gravity (zero at the origin) and springs.

    Drag, magnetic, vortex, control and user fields have no potential here and add nothing.
    """
    return float(sum(f.potential_energy(ps.x, ps.m) for f in ps.forces))


def total_energy(ps: ParticleSystem) -> float:
    """Kinetic plus potential energy (J)."""
    return kinetic_energy(ps) + potential_energy(ps)


def momentum(ps: ParticleSystem) -> np.ndarray:
    """Total linear momentum (kg m/s) of the free particles, shape ``(d,)``."""
    free = np.isfinite(ps.m)
    return np.sum(ps.m[free, None] * ps.v[free], axis=0)
