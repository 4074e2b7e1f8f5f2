"""Pickers: points the agent moves and that grip particles, after SoftGym's action model.

Each of ``P`` pickers per copy is a point in 3-D (z up) that the agent moves by a bounded
displacement per env step and that grips a particle when asked. The action of one picker is
``(dx, dy, dz, grip)`` in [-1, 1]: the displacement is ``picker_speed * (dx, dy, dz)`` (m per
env step), and ``grip > 0`` holds on, ``grip <= 0`` lets go. A copy's action is the ``P``
pickers' actions one after the other, ``(4 P,)``.

**The constraint.** A gripped particle is pinned (m = inf: no force moves it, planes ignore it,
it keeps its velocity, see ``sim.ParticleSystem.set_mass``) and, at the start of every env step
of ``dt`` seconds, given the velocity ``(picker_point - x) / dt``: it travels in a straight line
and ends the step at the picker's new point (to round-off), whatever the integrator and
substeps. The rest of the scene is simulated by the simulator's forces as usual: springs pull a
rope after its gripped particle. On release the particle's own mass is restored and it keeps the
velocity it had, so a released particle falls (or is thrown) under gravity.

**One env step** (``Pickers.apply``, before the physics step), per copy, in this order:

1. *Release*: every picker with ``grip <= 0`` that holds a particle lets it go.
2. *Grip*: every picker with ``grip > 0`` that holds nothing grips the nearest particle within
   ``grip_radius`` (m) of its point *before the move* (the point the agent observed): ties go to
   the lowest particle index; pickers choose in index order, so when two want the same particle
   the lower picker index gets it and the other takes its next nearest within reach, or nothing.
   A particle already held (or pinned by the scene, m = inf) is never taken.
3. *Move*: every picker moves by its displacement, clamped into the workspace: z never below
   ``floor`` (m), whatever the action (the clamp applies to the new point, so no step can pass
   through the floor), and inside ``bounds`` when given.
4. *Drag*: every held particle gets the velocity that takes it to its picker's new point at
   the end of the step; since the point lies at or above the floor and the path is a straight
   line from a point at or above it, a held particle is never dragged below the floor.

No Python loop runs over the ``B`` copies: release and move are NumPy operations on the whole
batch; the grip search (nearest of n particles, per copy and picker, in picker order) and the
drag velocities are compiled loops (``grip_nearest``, ``drag_velocities``). The simulator is
changed only through ``BatchSystem.set_mass`` and ``BatchSystem.set_particles``. A single env
uses ``B = 1`` (with ``sim.batch.BatchSystem.over``) and the same code, so single and vector
envs agree bitwise. The
state is three plain NumPy arrays, so a ``Pickers`` object pickles as it is.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numba import njit
from numpy.typing import ArrayLike

from sim import validate as ck
from sim.batch import BatchSystem

_FLOATS = (np.dtype(np.float32), np.dtype(np.float64))

#: entries of one picker's action: (dx, dy, dz, grip)
ACTION_SIZE = 4


@njit(cache=True, _nrt=False)
def grip_nearest(wants, x, m, pos, radius, held, held_mass, new_b, new_p):
    """The grip rule, per copy b and, in index order, picker p with ``wants[b, p]``: take the
    nearest particle within ``radius`` (m) of ``pos[b, p]`` (squared distance <= radius**2;
    lowest index on ties) that no picker of copy b holds and that is not pinned (``m[b, i]``
    finite).

    ``wants`` ``(B, P)`` bool (pickers that grip and hold nothing); ``x`` ``(B, n, 3)``
    particle positions (m); ``m`` ``(B, n)`` masses (kg); ``pos`` ``(B, P, 3)`` picker points
    (m). Writes ``held[b, p]`` (the particle index) and ``held_mass[b, p]`` (its mass) of each
    picker that gripped, and its pair into ``new_b[k], new_p[k]``; returns their count k.
    Each copy is treated on its own, with the same arithmetic whatever B (bitwise per copy).
    """
    B, P = wants.shape
    n = x.shape[1]
    k = 0
    for b in range(B):
        for p in range(P):
            if not wants[b, p]:
                continue
            best = -1
            best_d = radius * radius
            px, py, pz = pos[b, p, 0], pos[b, p, 1], pos[b, p, 2]
            for i in range(n):
                if math.isinf(m[b, i]):
                    continue
                dx = x[b, i, 0] - px
                dy = x[b, i, 1] - py
                dz = x[b, i, 2] - pz
                d = dx * dx + dy * dy + dz * dz  # squared distance (m^2)
                if d < best_d or (best < 0 and d == best_d):
                    taken = False
                    for q in range(P):
                        if held[b, q] == i:
                            taken = True
                    if not taken:
                        best = i
                        best_d = d
            if best >= 0:
                held[b, p] = best
                held_mass[b, p] = m[b, best]
                new_b[k] = b
                new_p[k] = p
                k += 1
    return k


@njit(cache=True, _nrt=False)
def drag_velocities(held, pos, x, dt, out_b, out_i, out_v):
    """The drag rule: for each picker ``(b, p)`` holding particle ``i = held[b, p]``, the
    velocity ``(pos[b, p] - x[b, i]) / dt`` (m/s) that takes the particle to the picker point in
    ``dt`` seconds, written with its pair into ``out_b[k], out_i[k], out_v[k]``; returns the
    count k. ``held`` ``(B, P)``, ``pos`` ``(B, P, 3)`` (m), ``x`` ``(B, n, 3)`` (m)."""
    B, P = held.shape
    k = 0
    for b in range(B):
        for p in range(P):
            i = held[b, p]
            if i < 0:
                continue
            out_b[k] = b
            out_i[k] = i
            for a in range(3):
                out_v[k, a] = (pos[b, p, a] - x[b, i, a]) / dt
            k += 1
    return k


class Pickers:
    """``n_pickers`` pickers in each of ``num`` copies of a 3-D scene (z up).

    :param num: number of copies B >= 1 (1 for a single env).
    :param n_pickers: pickers per copy P >= 1.
    :param picker_speed: displacement (m) per env step of an action component of 1; > 0.
    :param grip_radius: a picker grips only particles within this distance (m) of its point; > 0.
    :param floor: height (m) of the floor: pickers stay at z >= floor. Match the scene's floor
        plane, so that a released particle starts above it.
    :param bounds: optional workspace box ``(low, high)``, each ``(3,)`` (m): pickers are clamped
        into it (z still at least ``floor``); ``None``: only the floor bounds them.

    State, per copy ``b`` and picker ``p`` (named arrays, plain NumPy):

    - ``position`` ``(B, P, 3)`` float64: the picker points (m);
    - ``held`` ``(B, P)`` int64: the index of the held particle, -1 for none;
    - ``held_mass`` ``(B, P)`` float64: the held particle's own mass (kg), restored on release
      (NaN when nothing is held).
    """

    def __init__(self, num: int, n_pickers: int = 2, *, picker_speed: float = 0.05,
                 grip_radius: float = 0.05, floor: float = 0.0,
                 bounds: tuple[ArrayLike, ArrayLike] | None = None) -> None:
        self.num = ck.integer("num", num, 1)
        self.n_pickers = ck.integer("n_pickers", n_pickers, 1)
        self.picker_speed = ck.positive("picker_speed", picker_speed, "m per step")
        self.grip_radius = ck.positive("grip_radius", grip_radius, "m")
        self.floor = ck.real("floor", floor, "finite (m)")
        low = np.array([-np.inf, -np.inf, self.floor])
        high = np.full(3, np.inf)
        if bounds is not None:
            if not isinstance(bounds, (tuple, list)) or len(bounds) != 2:
                raise ValueError(f"bounds must be None or a pair (low, high) of 3-vectors (m), "
                                 f"got {bounds!r}")
            lo = ck.vector("bounds low", bounds[0], (3,))
            hi = ck.vector("bounds high", bounds[1], (3,))
            if not (lo <= hi).all():
                raise ValueError(f"bounds must have low <= high in every axis, got low "
                                 f"{lo.tolist()}, high {hi.tolist()}")
            if hi[2] < self.floor:
                raise ValueError(f"bounds high z = {float(hi[2])!r} m lies below the floor "
                                 f"({self.floor!r} m)")
            low = np.maximum(lo, low)
            high = hi
        self.low = low  # (3,) m, the workspace's lower corner (z = max(floor, low z))
        self.high = high  # (3,) m
        B, P = self.num, self.n_pickers
        self.position = np.zeros((B, P, 3))
        self.position[..., 2] = self.floor
        self.held = np.full((B, P), -1, dtype=np.int64)
        self.held_mass = np.full((B, P), np.nan)
        self._act_shape = (B, ACTION_SIZE * P)
        self._clipped = np.zeros(self._act_shape)
        self._new_b = np.zeros(B * P, dtype=np.int64)  # grip_nearest's output buffers
        self._new_p = np.zeros(B * P, dtype=np.int64)
        self._drag_b = np.zeros(B * P, dtype=np.int64)  # drag_velocities' output buffers
        self._drag_i = np.zeros(B * P, dtype=np.int64)
        self._drag_v = np.zeros((B * P, 3))

    @property
    def action_size(self) -> int:
        """Entries of one copy's action, ``4 P``."""
        return ACTION_SIZE * self.n_pickers

    @property
    def gripping(self) -> np.ndarray:
        """``(B, P)`` bool: whether each picker holds a particle (a fresh array)."""
        return self.held >= 0

    # -- episodes --------------------------------------------------------------------------
    def reset(self, b: int, positions: ArrayLike, batch: BatchSystem | None = None) -> None:
        """Release everything in copy ``b`` and place its pickers at ``positions`` ``(P, 3)``
        (m), each inside the workspace (z >= floor).

        With ``batch``, the particles copy ``b``'s pickers held get their own masses back
        first; call this *before* a new start is written into the batch's copy ``b`` (so that a
        start's own masses win). Without it the pickers only forget what they held (for a
        batch whose copy ``b`` is rebuilt from scratch). Nothing changes if an argument is
        refused.
        """
        b = ck.integer("b", b, 0, self.num - 1)
        pos = ck.as_array("positions", positions, (self.n_pickers, 3))
        outside = (pos < self.low) | (pos > self.high)
        if outside.any():
            p, a = (int(i) for i in np.argwhere(outside)[0])
            raise ValueError(f"positions[{p}, {a}] = {float(pos[p, a])!r} m lies outside the "
                             f"pickers' workspace [{float(self.low[a])!r}, "
                             f"{float(self.high[a])!r}] m (z >= floor {self.floor!r} m)")
        if batch is not None:
            self._check_batch(batch)
            holding = np.flatnonzero(self.held[b] >= 0)
            if holding.size:
                batch.set_mass(b, self.held[b, holding], self.held_mass[b, holding])
        self.held[b] = -1
        self.held_mass[b] = np.nan
        self.position[b] = pos

    def release_all(self, batch: BatchSystem) -> None:
        """Every picker of every copy lets go: held particles get their masses back and keep
        their velocities."""
        self._check_batch(batch)
        bb, pp = np.nonzero(self.held >= 0)
        if bb.size:
            batch.set_mass(bb, self.held[bb, pp], self.held_mass[bb, pp])
        self.held[...] = -1
        self.held_mass[...] = np.nan

    # -- stepping --------------------------------------------------------------------------
    def apply(self, actions: Any, batch: BatchSystem, dt: float) -> np.ndarray:
        """Take one env step's actions ``(B, 4 P)`` (clipped to [-1, 1]; real and finite, of
        exactly that shape, never reshaped) before the physics step of ``dt`` seconds: release,
        grip, move and drag as the module docstring says. Returns the clipped actions
        ``(B, 4 P)`` (a view of an internal buffer, overwritten by the next call).

        Refused actions (wrong shape, NaN, inf) raise ``ValueError`` and change nothing.
        """
        if batch is not self._batch_ok:
            self._check_batch(batch)
        if not (type(dt) is float and 0.0 < dt < math.inf):
            dt = ck.positive("dt", dt, "s")
        clipped = self._clipped
        if (type(actions) is np.ndarray and actions.shape == self._act_shape
                and actions.dtype in _FLOATS):
            # the sum first (cheaper); it overflows only when some entry is huge or not finite
            if not math.isfinite(actions.sum()) and not np.isfinite(actions).all():
                raise ValueError(f"actions must be finite, got {actions!r}; the pickers are "
                                 "unchanged")
            np.clip(actions, -1.0, 1.0, out=clipped)
        else:
            a = ck.as_array("actions", actions, self._act_shape,
                            note=f" (one action of {self.action_size} entries per copy: "
                                 "(dx, dy, dz, grip) per picker)")
            np.clip(a, -1.0, 1.0, out=clipped)
        act = clipped.reshape(self.num, self.n_pickers, ACTION_SIZE)
        grip = act[:, :, 3] > 0.0
        held = self.held

        # 1. release
        rel_b, rel_p = np.nonzero((held >= 0) & ~grip)
        if rel_b.size:
            batch.set_mass(rel_b, held[rel_b, rel_p], self.held_mass[rel_b, rel_p])
            held[rel_b, rel_p] = -1
            self.held_mass[rel_b, rel_p] = np.nan

        # 2. grip, at the points before the move; pickers choose in index order
        wants = grip & (held < 0)
        new_b = new_p = None
        if wants.any():
            new_b, new_p = self._grip(wants, batch)

        # 3. move, clamped into the workspace (z >= floor)
        pos = self.position
        pos += self.picker_speed * act[:, :, :3]
        np.maximum(pos, self.low, out=pos)
        np.minimum(pos, self.high, out=pos)

        # 4. drag: pin newly gripped particles, set every held particle's velocity
        if new_b is not None and new_b.size:
            batch.set_mass(new_b, held[new_b, new_p], np.inf)
        k = drag_velocities(held, pos, batch.x, dt, self._drag_b, self._drag_i, self._drag_v)
        if k:
            batch.set_particles(self._drag_b[:k], self._drag_i[:k], v=self._drag_v[:k])
        return clipped

    _batch_ok: BatchSystem | None = None  # the last batch checked (its shape cannot change)

    def _grip(self, wants: np.ndarray, batch: BatchSystem) -> tuple[np.ndarray, np.ndarray]:
        """Step 2 of ``apply``: assign particles to the pickers in ``wants`` ``(B, P)`` (which
        hold nothing); returns the (copy, picker) pairs that gripped, ``(k,)`` int64 each."""
        new_b, new_p = self._new_b, self._new_p
        k = grip_nearest(wants, batch.x, batch.m, self.position, self.grip_radius,
                         self.held, self.held_mass, new_b, new_p)
        return new_b[:k], new_p[:k]

    def _check_batch(self, batch: BatchSystem) -> None:
        if not isinstance(batch, BatchSystem):
            raise ValueError(f"batch must be a sim.batch.BatchSystem, got {batch!r}")
        if batch.num != self.num or batch.dim != 3:
            raise ValueError(f"batch must hold {self.num} copies of a 3-D scene (z up) for "
                             f"these pickers, got {batch.num} copies in {batch.dim}-D")
        if self.held.size and int(self.held.max()) >= batch.n:
            raise ValueError(f"batch has {batch.n} particles, fewer than the held indices")
        self._batch_ok = batch

    # -- observation -----------------------------------------------------------------------
    def observation(self, out: np.ndarray | None = None) -> np.ndarray:
        """Per copy, each picker's point (m) and grip flag (1.0 holding, 0.0 not):
        ``(B, 4 P)`` float64 ordered ``(x, y, z, gripping)`` per picker (written into ``out``
        of that shape, any float dtype, when given)."""
        B, P = self.num, self.n_pickers
        if out is None:
            out = np.empty((B, ACTION_SIZE * P))
        view = out.reshape(B, P, ACTION_SIZE)
        view[:, :, :3] = self.position
        view[:, :, 3] = self.held >= 0
        return out

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state.pop("_batch_ok", None)  # a cache, not state: the batch is checked again
        return state

    def __repr__(self) -> str:
        return (f"Pickers(num={self.num}, n_pickers={self.n_pickers}, picker_speed="
                f"{self.picker_speed:g}, grip_radius={self.grip_radius:g}, floor={self.floor:g})")


__all__ = ["ACTION_SIZE", "Pickers"]
