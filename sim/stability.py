"""Stable step estimates for the explicit integrators.

Each free particle i gets a modal model of the linearised scene, bounded by Gershgorin's theorem:
the fastest oscillation omega_i = sqrt(Σ w ks / m_i) + |q B| / m_i (cyclotron) and the damping
rate gamma_i = (k_drag + Σ w kd) / m_i, summing over the springs at i with w = 2 when the other
end is free and w = 1 when it is pinned (exact for one spring to an anchor and for the fastest
mode of a long uniform chain, an upper bound in general). Its eigenvalues are
lambda = -gamma/2 ± sqrt(gamma^2/4 - omega^2), and a method is stable when h lambda lies in its
stability region:

- euler, midpoint, rk4: |R(h lambda)| <= 1 with R the method's stability polynomial. On an
  undamped oscillator (lambda = ±i omega) explicit Euler and midpoint are unstable at every h; RK4
  needs h omega < 2.83; on pure damping Euler and midpoint need h gamma < 2, RK4 h gamma < 2.79.
- symplectic_euler and verlet: h^2 omega^2 + 2 h gamma < 4 (h omega < 2 undamped).
- yoshida4 (three Verlet steps of w1 h, w0 h, w1 h): the spectral radius of the product of the
  three Verlet maps of the damped mode (as the kernel computes them: a velocity-dependent force
  sees the predicted velocity) <= 1, found by bisection; h omega < 1.573 undamped.
- blanes_moan4 (7 kicks and 6 drifts): the same for the product of its kick and drift maps;
  h omega < 5.03 undamped.
- implicit_euler, rk45 and dop853 have no step bound (backward Euler is unconditionally stable
  on this model; the adaptive methods pick their own steps).

Vortex, user and contact forces are not part of the model.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from .kernels.layout import PP_DRAG, PP_MINV, PP_QB, SP_KD, SP_KS
from .kernels.steps import BM_DRIFTS, BM_KICKS, YOSHIDA_W0, YOSHIDA_W1

_POLY = {
    "euler": np.array([1.0, 1.0]),
    "midpoint": np.array([1.0, 1.0, 1 / 2]),
    "rk4": np.array([1.0, 1.0, 1 / 2, 1 / 6, 1 / 24]),
}
SYMPLECTIC = ("symplectic_euler", "verlet")
#: the estimate where the stable step lies below float64's range: the least positive double (0
#: is kept for "unstable at every step", explicit Euler or midpoint on an undamped spring)
TINY_DT = 5e-324
UNBOUNDED = ("implicit_euler", "rk45", "dop853")
#: methods composed of Verlet steps: the fractions of the step each takes (the kernels' own)
COMPOSED = {"yoshida4": (YOSHIDA_W1, YOSHIDA_W0, YOSHIDA_W1)}
#: methods split into kicks and drifts: (kick fractions, drift fractions), a kick first, the
#: kicks and drifts alternating (Blanes & Moan's SRKN_6^b, the kernels' coefficients)
SPLIT = {"blanes_moan4": (tuple(BM_KICKS.tolist()), tuple(BM_DRIFTS.tolist()))}

BOUND_TEXT = {
    "euler": "|1 + h lambda| <= 1 (unstable on undamped springs at any dt)",
    "midpoint": "|1 + z + z^2/2| <= 1, z = h lambda (unstable on undamped springs at any dt)",
    "rk4": "|R4(h lambda)| <= 1 (h omega < 2.83 undamped)",
    "symplectic_euler": "h^2 omega^2 + 2 h gamma < 4 (h omega < 2 undamped)",
    "verlet": "h^2 omega^2 + 2 h gamma < 4 (h omega < 2 undamped)",
    "yoshida4": "three Verlet maps of w h, w = 1.351, -1.702, 1.351, stable (h omega < 1.573 "
                "undamped)",
    "blanes_moan4": "its 7 kick and 6 drift maps stable (h omega < 5.03 undamped)",
}


def modal_rates(pp: np.ndarray, sp_ij: np.ndarray, sp_par: np.ndarray, d: int
                ) -> tuple[np.ndarray, np.ndarray]:
    """Per free particle: the oscillation bound omega (rad/s) and damping rate gamma (1/s)."""
    n = pp.shape[1]
    minv = pp[PP_MINV]
    # Gershgorin row sums of M^-1 K: every spring at i on the diagonal, and once more for each
    # spring whose other end is free (a pinned end contributes no off-diagonal entry)
    ks_sum = np.zeros(n)
    kd_sum = np.zeros(n)
    for col, other in ((0, 1), (1, 0)):
        weight = 1.0 + (minv[sp_ij[:, other]] > 0)
        with np.errstate(over="ignore"):  # a sum beyond float64 is inf: see stable_dt_from
            np.add.at(ks_sum, sp_ij[:, col], weight * sp_par[SP_KS])
            np.add.at(kd_sum, sp_ij[:, col], weight * sp_par[SP_KD])
    qb = pp[PP_QB + 2] if d == 2 else pp[PP_QB:PP_QB + 3]
    cyclotron = np.abs(qb) if d == 2 else np.linalg.norm(qb, axis=0)
    free = minv > 0
    with np.errstate(over="ignore"):  # a rate beyond float64 is inf: see stable_dt_from
        omega = np.sqrt(ks_sum[free]) * np.sqrt(minv[free]) + cyclotron[free] * minv[free]
        gamma = (pp[PP_DRAG, free] + kd_sum[free]) * minv[free]
    return omega, gamma


def _eigenvalues(omega: np.ndarray, gamma: np.ndarray) -> np.ndarray:
    """-gamma/2 - sqrt(gamma^2/4 - omega^2), the root farther from the origin (for overdamped
    modes), computed on rates scaled to at most 1 so that no square overflows."""
    scale = np.maximum(np.maximum(gamma / 2, omega), 1e-300)
    g, w = gamma / 2 / scale, omega / scale
    root = np.sqrt((g * g - w * w).astype(complex))
    return (-g - root) * scale


def _largest_stable(unstable: Callable[[np.ndarray], np.ndarray], shape: tuple[int, ...]
                    ) -> np.ndarray:
    """Per mode, the largest r in (0, 10] with ``unstable(r)`` False, by scan then bisection
    (every region here is bounded, and stable from 0 up to its edge)."""
    lo = np.zeros(shape)
    hi = np.full(shape, 1e-6)
    # grow hi until unstable (every explicit region is bounded) or give up at r = 10
    for _ in range(60):
        bad = unstable(hi)
        if bad.all():
            break
        lo = np.where(bad, lo, hi)
        hi = np.where(bad, hi, np.minimum(hi * 2.0, 10.0))
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        bad = unstable(mid)
        hi = np.where(bad, mid, hi)
        lo = np.where(bad, lo, mid)
    return lo


def _poly_dt(coeffs: np.ndarray, lam: np.ndarray) -> np.ndarray:
    """Largest h with |R(h lambda)| <= 1 along each lambda, by scan then bisection."""
    out = np.full(lam.shape, np.inf)
    mag = np.abs(lam)
    active = mag > 0
    if not active.any():
        return out
    lam_a = lam[active]
    unit = lam_a / np.abs(lam_a)

    def unstable(r: np.ndarray) -> np.ndarray:
        return np.abs(np.polyval(coeffs[::-1], r * unit)) > 1.0

    out[active] = _largest_stable(unstable, lam_a.shape) / np.abs(lam_a)
    return out


def verlet_map(tau: np.ndarray, omega: np.ndarray, gamma: np.ndarray) -> np.ndarray:
    """The kernel's velocity Verlet step of ``tau`` (s) on x'' = -omega^2 x - gamma x' as a
    matrix on (x, v), one ``(2, 2)`` per mode: ``(k, 2, 2)``."""
    a0 = np.stack([-omega**2, -gamma], axis=-1)  # a = a0 . (x, v)
    t = tau[:, None]
    T = np.stack([np.array([1.0, 0.0]) + t * np.array([0.0, 1.0]) + 0.5 * t * t * a0,
                  np.array([0.0, 1.0]) + t * a0], axis=1)  # predicted (x, v)
    a1 = np.einsum("ka,kab->kb", a0, T)
    v_new = np.array([0.0, 1.0]) + 0.5 * t * (a0 + a1)
    return np.stack([T[:, 0], v_new], axis=1)


def split_map(kicks: tuple[float, ...], drifts: tuple[float, ...], tau: np.ndarray,
              omega: np.ndarray, gamma: np.ndarray) -> np.ndarray:
    """A kick-drift step of ``tau`` (s) on x'' = -omega^2 x - gamma x' as a matrix on (x, v),
    ``(k, 2, 2)``: kicks v += b tau a(x, v) and drifts x += c tau v, alternating, a kick first."""
    k = tau.shape[0]
    P = np.broadcast_to(np.eye(2), (k, 2, 2))
    for j, b in enumerate(kicks):
        kick = np.zeros((k, 2, 2))
        kick[:, 0, 0] = 1.0
        kick[:, 1, 0] = -b * tau * omega**2
        kick[:, 1, 1] = 1.0 - b * tau * gamma
        P = kick @ P
        if j < len(drifts):
            drift = np.broadcast_to(np.eye(2), (k, 2, 2)).copy()
            drift[:, 0, 1] = drifts[j] * tau
            P = drift @ P
    return P


def _composed_dt(method: str, omega: np.ndarray, gamma: np.ndarray) -> np.ndarray:
    """Largest h at which ``method``'s step (Verlet maps of ``w h``, or kicks and drifts) has
    spectral radius <= 1 for each mode (omega, gamma)."""
    scale = np.maximum(np.maximum(omega, gamma), 1e-300)
    w, g = omega / scale, gamma / scale

    def unstable(r: np.ndarray) -> np.ndarray:
        if method in SPLIT:
            P = split_map(*SPLIT[method], r, w, g)
        else:
            P = np.broadcast_to(np.eye(2), (r.shape[0], 2, 2))
            for weight in COMPOSED[method]:
                P = verlet_map(weight * r, w, g) @ P
        tr = P[:, 0, 0] + P[:, 1, 1]
        det = P[:, 0, 0] * P[:, 1, 1] - P[:, 0, 1] * P[:, 1, 0]
        # Jury's test: both eigenvalues of a real 2 x 2 matrix lie in the closed unit disk iff
        # |det| <= 1 and |tr| <= 1 + det (no square root: a neutral mode stays neutral)
        return (np.abs(det) > 1.0 + 1e-12) | (np.abs(tr) > 1.0 + det + 1e-12)

    return _largest_stable(unstable, omega.shape) / scale


def stable_dt_from(pp: np.ndarray, sp_ij: np.ndarray, sp_par: np.ndarray, d: int,
                   method: str) -> float:
    """The estimated largest stable step (s) of ``method`` for a packed scene (inf: no bound)."""
    if method in UNBOUNDED:
        return math.inf
    omega, gamma = modal_rates(pp, sp_ij, sp_par, d)
    if omega.size == 0:
        return math.inf
    if not (np.isfinite(omega).all() and np.isfinite(gamma).all()):
        return TINY_DT  # a rate beyond float64 (ks / m > 1e308, say): no step is small enough
    if method in SYMPLECTIC:
        # h^2 omega^2 + 2 h gamma = 4 solved as 4 / (gamma + sqrt(gamma^2 + 4 omega^2)), which
        # neither overflows nor divides by omega^2 (2 / gamma without springs, inf at rest)
        with np.errstate(divide="ignore"):
            h = 4.0 / (gamma + np.hypot(gamma, 2.0 * omega))
        return max(float(np.min(h)), TINY_DT)
    if method in COMPOSED or method in SPLIT:
        active = (omega > 0) | (gamma > 0)
        if not active.any():
            return math.inf
        h = _composed_dt(method, omega[active], gamma[active])
        return max(float(np.min(h)), TINY_DT)
    if method not in _POLY:
        raise ValueError(f"no stability model for method {method!r}")
    if method in ("euler", "midpoint") and np.any((gamma == 0) & (omega > 0)):
        return 0.0  # their stability regions miss the imaginary axis: undamped modes grow
    lam = _eigenvalues(omega, gamma)
    return max(float(np.min(_poly_dt(_POLY[method], lam))), TINY_DT)
