"""Collision planes (the seed's point-plane collisions)."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from . import validate as ck
from .kernels.layout import PL_COLS, PL_EPS, PL_KF, PL_KR, PL_N, PL_P, PL_REST


class Plane:
    """An immovable plane through ``point`` with outward ``normal`` (normalised); the free side is
    (x - point) . normal > 0.

    :param restitution: k_r in [0, 1]; a collision sets V' = V_T - k_r V_N.
    :param friction: Coulomb coefficient k_f >= 0 acting in resting contact.
    :param eps: distance tolerance (m) > 0 for collision and contact detection.
    :param rest_speed: normal speed (m/s) > 0 below which a particle counts as resting on the
        plane; slower rebounds are set to zero so bounces settle.
    """

    def __init__(self, point: ArrayLike, normal: ArrayLike, restitution: float = 0.5,
                 friction: float = 0.0, eps: float = 1e-6, rest_speed: float = 1e-3) -> None:
        self.point = ck.vector("point", point)
        self.normal = ck.unit_vector("normal", normal)  # 1e-200 and 1e200 long alike
        if self.normal.shape != self.point.shape:
            raise ValueError(f"normal must have the length of point ({self.point.shape[0]}), "
                             f"got {self.normal.shape[0]}")
        self.point.flags.writeable = False
        self.normal.flags.writeable = False
        self.restitution = ck.in_unit_interval("restitution", restitution)
        self.friction = ck.non_negative("friction", friction)
        self.eps = ck.positive("eps", eps)
        self.rest_speed = ck.positive("rest_speed", rest_speed)

    def bind(self, x: np.ndarray) -> None:
        if self.point.shape[0] != x.shape[1]:
            raise ValueError(f"Plane point must have length d={x.shape[1]}, "
                             f"got {self.point.shape[0]}")

    def row(self) -> np.ndarray:
        r = np.zeros((1, PL_COLS))
        d = self.point.shape[0]
        r[0, PL_P:PL_P + d] = self.point
        r[0, PL_N:PL_N + d] = self.normal
        r[0, PL_KR] = self.restitution
        r[0, PL_KF] = self.friction
        r[0, PL_EPS] = self.eps
        r[0, PL_REST] = self.rest_speed
        return r

    def distance(self, x: np.ndarray) -> np.ndarray:
        """Signed distances (m) of positions ``x`` ``(n, d)`` from the plane."""
        return (x - self.point) @ self.normal


def box(lo: ArrayLike, hi: ArrayLike, **kwargs: float) -> list[Plane]:
    """The 2*d inward-facing planes of the axis-aligned box [lo, hi]."""
    lo_ = ck.vector("lo", lo)
    hi_ = ck.vector("hi", hi)
    if lo_.shape != hi_.shape or not (lo_ < hi_).all():
        raise ValueError(f"lo must be < hi in every axis, got lo={lo_}, hi={hi_}")
    planes = []
    for a in range(lo_.shape[0]):
        e = np.zeros_like(lo_)
        e[a] = 1.0
        planes.append(Plane(lo_, e, **kwargs))
        planes.append(Plane(hi_, -e, **kwargs))
    return planes
