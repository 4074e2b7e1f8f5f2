"""Compiled per-step kernels shared by every task, single env (B = 1) and vector env alike.

Both loop over a leading batch axis B and treat each copy on its own, so a copy's observation and
reward do not depend on the batch it sits in: a vector env agrees bitwise with single envs.

- ``write_control`` checks and clips the actions ``(B, A)`` in [-1, 1] and scales them into the
  control forces ``ctrl`` ``(B, n, d)`` (N).
- ``clip_actions`` does the checking and clipping alone, for tasks actuated otherwise.
- ``observe_reward`` builds float32 observations ``(B, O)`` and the reward terms ``(B, OUT_COLS)``.
- ``observe_hold`` does the same for a task whose success is to hold the tracked particle inside
  the target radius for ``hold_steps`` consecutive steps, counted in the per-copy task state.
"""

import math
from pathlib import Path

import numpy as np
from numba import njit

from sim.cache import guard_caches

# before the kernels below are decorated: drop the package's cached kernels from the folder numba
# uses (in-tree, NUMBA_CACHE_DIR or, for a read-only install, the user-wide one) if compiled from
# other sources. One stamp per folder, so it covers every file of the package with cached kernels
# (this one, the pickers', the rope's...). The package imports this module first, so the check
# runs before any of them loads.
_HERE = Path(__file__).resolve().parent
KERNEL_SOURCES = tuple(p for p in sorted(_HERE.glob("*.py")) if "cache=True" in p.read_text())
KERNEL_CACHE = guard_caches(_HERE, KERNEL_SOURCES)

# columns of the ``out`` array of ``observe_reward``
OUT_REWARD = 0  # total reward
OUT_DIST = 1  # reward_dist = -w_dist * distance
OUT_CTRL = 2  # reward_ctrl = -w_ctrl * |a|^2
OUT_SUCCESS = 3  # reward_success = bonus on success, else 0
OUT_DISTANCE = 4  # distance (m) of the tracked particle to the target
OUT_IS_SUCCESS = 5  # 1.0 on success, else 0.0
OUT_COLS = 6

# entries of the ``par`` array of ``observe_reward``
P_W_DIST = 0  # weight of the distance (1/m)
P_W_CTRL = 1  # weight of the squared action
P_BONUS = 2  # success bonus
P_RADIUS = 3  # success radius (m)
P_VMAX = 4  # success needs the tracked particle slower than this (m/s)
P_HOLD = 5  # observe_hold: consecutive steps inside the radius that make a success
N_PAR = 6

# entries of a copy's task state in ``observe_hold``
T_HOLD = 0  # consecutive steps (so far) with the tracked particle inside the radius


@njit(cache=True, _nrt=False)
def write_control(action, rows, cols, scale, ctrl, clipped):
    """Clip ``action`` ``(B, A)`` to [-1, 1] into ``clipped`` and write
    ``ctrl[b, rows[j], cols[j]] = scale[j] * clipped[b, j]`` (N).

    Returns the number of copies whose action holds a NaN or infinity; then nothing is written.
    """
    B, A = action.shape
    bad = 0
    for b in range(B):
        for j in range(A):
            if not math.isfinite(action[b, j]):
                bad += 1
                break
    if bad:
        return bad
    for b in range(B):
        for j in range(A):
            a = min(max(action[b, j], -1.0), 1.0)
            clipped[b, j] = a
            ctrl[b, rows[j], cols[j]] = scale[j] * a
    return 0


@njit(cache=True, _nrt=False)
def clip_actions(action, clipped):
    """Clip ``action`` ``(B, A)`` to [-1, 1] into ``clipped`` (for tasks actuated through scene
    parameters, not control forces).

    Returns 1 if an action holds a NaN or infinity (then nothing is written), else 0.
    """
    B, A = action.shape
    for b in range(B):
        for j in range(A):
            if not math.isfinite(action[b, j]):
                return 1
    for b in range(B):
        for j in range(A):
            clipped[b, j] = min(max(action[b, j], -1.0), 1.0)
    return 0


@njit(cache=True, _nrt=False, inline="always")
def write_reward(act, b, dist, success, par, out):
    """Copy ``b``'s reward terms into ``out[b]`` (columns ``OUT_*``): ``-w_dist * dist``,
    ``-w_ctrl * |act[b]|^2``, the bonus if ``success``, their sum, the distance (m) and the
    success flag."""
    a2 = 0.0
    for j in range(act.shape[1]):
        a2 += act[b, j] * act[b, j]
    r_dist = -par[P_W_DIST] * dist
    r_ctrl = -par[P_W_CTRL] * a2
    r_succ = par[P_BONUS] if success else 0.0
    out[b, OUT_REWARD] = r_dist + r_ctrl + r_succ
    out[b, OUT_DIST] = r_dist
    out[b, OUT_CTRL] = r_ctrl
    out[b, OUT_SUCCESS] = r_succ
    out[b, OUT_DISTANCE] = dist
    out[b, OUT_IS_SUCCESS] = 1.0 if success else 0.0


@njit(cache=True, _nrt=False)
def observe_reward(Y, target, act, pos_idx, vel_idx, track, lo, hi, par, obs, out):
    """Observations and rewards of every copy.

    ``obs[b]`` = [x_i for i in pos_idx] + [v_i for i in vel_idx] + target + (target - x_track),
    each a d-vector (m, m/s), clipped to [lo, hi] and stored as float32. ``out[b]`` holds the
    reward terms (columns ``OUT_*``): success is distance < radius and speed < vmax.
    """
    B, _, _, d = Y.shape
    for b in range(B):
        k = 0
        for i in pos_idx:
            for a in range(d):
                obs[b, k] = np.float32(min(max(Y[b, i, 0, a], lo[k]), hi[k]))
                k += 1
        for i in vel_idx:
            for a in range(d):
                obs[b, k] = np.float32(min(max(Y[b, i, 1, a], lo[k]), hi[k]))
                k += 1
        for a in range(d):
            obs[b, k] = np.float32(min(max(target[b, a], lo[k]), hi[k]))
            k += 1
        dist2 = 0.0
        speed2 = 0.0
        for a in range(d):
            delta = target[b, a] - Y[b, track, 0, a]
            obs[b, k] = np.float32(min(max(delta, lo[k]), hi[k]))
            k += 1
            dist2 += delta * delta
            speed2 += Y[b, track, 1, a] * Y[b, track, 1, a]
        dist = math.sqrt(dist2)
        success = dist < par[P_RADIUS] and speed2 < par[P_VMAX] * par[P_VMAX]
        write_reward(act, b, dist, success, par, out)


@njit(cache=True, _nrt=False)
def observe_hold(Y, target, act, task, stepped, track, lo, hi, par, obs, out):
    """Observations and rewards of a hold task, every copy.

    ``obs[b]`` = every position, every velocity, target, target - x_track (d-vectors, m and
    m/s) and the hold fraction ``task[b, T_HOLD] / par[P_HOLD]``, clipped to [lo, hi] as
    float32. After a step (``stepped``) the counter ``task[b, T_HOLD]`` counts one more step if
    the tracked particle is within ``par[P_RADIUS]`` of the target, else restarts at 0; success
    is a counter of at least ``par[P_HOLD]``. ``out[b]`` holds the reward terms (``OUT_*``).
    """
    B, n, _, d = Y.shape
    for b in range(B):
        k = 0
        for s in range(2):
            for i in range(n):
                for a in range(d):
                    obs[b, k] = np.float32(min(max(Y[b, i, s, a], lo[k]), hi[k]))
                    k += 1
        for a in range(d):
            obs[b, k] = np.float32(min(max(target[b, a], lo[k]), hi[k]))
            k += 1
        dist2 = 0.0
        for a in range(d):
            delta = target[b, a] - Y[b, track, 0, a]
            obs[b, k] = np.float32(min(max(delta, lo[k]), hi[k]))
            k += 1
            dist2 += delta * delta
        dist = math.sqrt(dist2)
        if stepped:
            task[b, T_HOLD] = task[b, T_HOLD] + 1.0 if dist < par[P_RADIUS] else 0.0
        held = task[b, T_HOLD]
        obs[b, k] = np.float32(min(max(held / par[P_HOLD], lo[k]), hi[k]))
        write_reward(act, b, dist, held >= par[P_HOLD], par, out)
