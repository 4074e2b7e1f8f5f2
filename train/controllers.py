"""Scripted baselines, one per task, written from each env's observation layout (see the env
docstrings). Each maps a batch of observations ``(B, O)`` to actions ``(B, A)`` in [-1, 1].

- ParticleReach: a PD controller on the particle with gravity compensation.
- ChainReach (``control="head"``): push the head along the floor towards the target with a PD
  law on the tail's error and velocity.
- VortexNav: thrust towards the target, with a damping term on the radial velocity, letting the
  swirl carry the particle round.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

Controller = Callable[[np.ndarray], np.ndarray]


def _clip_norm(f: np.ndarray) -> np.ndarray:
    """Scale each row to norm <= 1 (keeps the direction when saturated)."""
    n = np.linalg.norm(f, axis=-1, keepdims=True)
    return f / np.maximum(n, 1.0)


def particle_reach(obs: np.ndarray, kp: float = 4.0, kd: float = 0.6,
                   max_thrust: float = 20.0, mass: float = 1.0, g: float = 9.81) -> np.ndarray:
    """PD toward the target plus the hover force ``m g`` (actions are thrust / max_thrust)."""
    v, err = obs[:, 2:4], obs[:, 6:8]
    f = kp * err - kd * v
    f[:, 1] += mass * g / max_thrust
    return np.clip(f, -1.0, 1.0)


def chain_reach(obs: np.ndarray, n: int = 8, dim: int = 2, kp: float = 8.0,
                kd: float = 0.6) -> np.ndarray:
    """Drag or push the head along the floor so the tail closes on the target (head control)."""
    vel = obs[:, n * dim:2 * n * dim].reshape(-1, n, dim)
    err = obs[:, 2 * n * dim + dim:2 * n * dim + 2 * dim].copy()
    v_tail = vel[:, -1].copy()
    err[:, -1] = 0.0
    v_tail[:, -1] = 0.0
    f = kp * err - kd * v_tail
    return _clip_norm(f)


def vortex_nav(obs: np.ndarray, kp: float = 1.0, kr: float = 1.0) -> np.ndarray:
    """Thrust toward the target and damp the radial velocity."""
    x, v, err = obs[:, 0:2], obs[:, 2:4], obs[:, 6:8]
    r_hat = x / np.maximum(np.linalg.norm(x, axis=1, keepdims=True), 1e-6)
    v_rad = np.sum(v * r_hat, axis=1, keepdims=True)
    f = kp * err - kr * v_rad * r_hat
    return _clip_norm(f)


CONTROLLERS: dict[str, Controller] = {
    "ParticleReach-v0": particle_reach,
    "ChainReach-v0": chain_reach,
    "VortexNav-v0": vortex_nav,
}
