"""A particle-system simulator after Witkin & Baraff's *Physically Based Modeling* notes.

Particles carry position x, velocity v, a force accumulator and mass m. A ``ParticleSystem``
exposes the solver interface (``state_dim``, ``get_state``/``set_state``, ``deriv``) and advances
itself with a named integrator (``sim.METHODS``) in one compiled numba call per ``step``/``run``.
"""

from . import validate
from .batch import BatchSystem
from .energy import kinetic_energy, momentum, potential_energy, total_energy
from .errors import DivergenceError, ForceFieldError
from .forces import (
    ControlForce,
    DampedSprings,
    Force,
    ForceField,
    Gravity,
    MagneticField,
    Tornado,
    ViscousDrag,
    Vortex,
)
from .plane import Plane, box
from .system import ADAPTIVE_METHODS, METHODS, ParticleSystem

__version__ = "0.1.0"

__all__ = [
    "ADAPTIVE_METHODS",
    "METHODS",
    "BatchSystem",
    "ControlForce",
    "DampedSprings",
    "DivergenceError",
    "Force",
    "ForceField",
    "ForceFieldError",
    "Gravity",
    "MagneticField",
    "ParticleSystem",
    "Plane",
    "Tornado",
    "ViscousDrag",
    "Vortex",
    "box",
    "kinetic_energy",
    "momentum",
    "potential_energy",
    "total_energy",
    "validate",
]
