"""Scripted baselines, one per task, written from each env's observation layout (see the env
docstrings). Each maps a batch of observations ``(B, O)`` to actions ``(B, A)`` in [-1, 1].

- ParticleReach: a PD controller on the particle with gravity compensation.
- ChainReach (``control="head"``): push the head along the floor towards the target with a PD
  law on the tail's error and velocity.
- VortexNav: thrust towards the target, with a damping term on the radial velocity, letting the
  swirl carry the particle round.
- ChainLift: lift the chain by its head at a bounded speed and bring the tail under the target,
  a velocity loop on the lifted part's mean velocity with an anti-sway term (the head follows
  the tail's horizontal offset), as a crane does.
- RopeShape: leapfrog pick-and-place along the rope: one picker holds the last laid keypoint at
  its goal point while the other drags the next one (every 5th particle) to its own.
- ClothFold: each picker grips a corner of the moving half's far edge, carries it over the
  fold line on a half circle and lays it by its mirror point, then lets go.
- TornadoHerd: calm, bring the tornado to the cluster; at full strength keep it V / omega to
  the left of the centroid (seen towards the goal), so the swirl rolls the cluster there; calm
  at the goal.
- MagnetSteer: pure pursuit of the current waypoint through the field alone: the arc tangent to
  the velocity through the waypoint, flown straight on while it is tighter than the full field's
  turn.
- SoftWalker: a travelling wave of muscle contractions (a bending wave, open loop on the
  observation's gait clock).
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


def chain_lift(obs: np.ndarray, n: int = 8, mass: float = 0.1, stiffness: float = 400.0,
               spacing: float = 0.1, max_force: float = 9.81, g: float = 9.81,
               kp: float = 1.5, vmax: float = 0.8, kv: float = 4.0, sway: float = 4.0,
               lifted: float = 0.01) -> np.ndarray:
    """Lift and hold the chain of ``ChainLift-v0`` (default arguments) by its head.

    The lifted part (the head and every particle more than ``lifted`` m above the floor, M kg)
    is given a desired velocity ``v* = kp (target - tail)`` (1/s), capped at ``vmax`` (m/s),
    plus, horizontally, ``sway (x_tail - x_head)``: moving the head towards the side the tail
    swings to damps the swing (for a pendulum of length l, a pivot velocity c l theta adds
    damping c). The head force is ``M kv (v* - v_lifted) + M g`` up plus the pull of the spring
    that still holds the first particle on the floor (so the lift neither stalls nor yanks),
    in units of ``max_force`` (N).
    """
    pos = obs[:, :2 * n].reshape(-1, n, 2)
    vel = obs[:, 2 * n:4 * n].reshape(-1, n, 2)
    err = obs[:, 4 * n + 2:4 * n + 4]
    head, tail = pos[:, 0], pos[:, -1]
    up = pos[:, :, 1] > lifted
    up[:, 0] = True
    k = up.sum(axis=1)
    v_up = (vel * up[:, :, None]).sum(axis=1) / k[:, None]
    m_up = mass * k
    v_star = kp * err
    v_star /= np.maximum(np.linalg.norm(v_star, axis=1, keepdims=True) / vmax, 1.0)
    v_star[:, 0] += sway * (tail[:, 0] - head[:, 0])
    f = m_up[:, None] * kv * (v_star - v_up)
    f[:, 1] += m_up * g
    rows = np.arange(obs.shape[0])
    j = np.minimum(k, n - 1)  # the first particle not counted as lifted
    d = pos[rows, j - 1] - pos[rows, j]
    length = np.linalg.norm(d, axis=1)
    pull = stiffness * np.maximum(length - spacing, 0.0) * d[:, 1] / np.maximum(length, 1e-9)
    f[:, 1] += np.where(k < n, pull, 0.0)
    return np.clip(f / max_force, -1.0, 1.0)


def _rope_orders(n: int) -> tuple[np.ndarray, np.ndarray]:
    """The four ways to lay a rope of ``n`` on a goal of ``n`` points, as (particle order,
    goal order) rows ``(4, n)``: step j brings particle ``P[o, j]`` to goal point ``Q[o, j]``.
    Forward pairing (i -> i) from either end, reversed pairing (i -> n - 1 - i) from either end.
    """
    a = np.arange(n)
    r = a[::-1]
    return np.stack([a, r, a, r]), np.stack([a, r, r, a])


def rope_shape(obs: np.ndarray, picker_speed: float = 0.03, grip_radius: float = 0.02,
               stride: int = 5, tol_loose: float = 0.012, tol_far: float = 0.03,
               tol_tight: float = 0.004,
               v_settle: float = 0.01, hover: float = 0.012, low: float = 0.002,
               idle: float = 0.04, align: float = 0.006) -> np.ndarray:
    """Leapfrog pick-and-place for ``RopeShape-v0`` (default arguments; n from the observation
    ``(B, 9 n + 8)``), stateless: every decision is read from the observation.

    The rope is laid at keypoints, every ``stride``-th particle along one of the four orderings
    (``_rope_orders``) and the last one. Keypoint j is moved by picker ``(j + c) % 2``, c
    chosen so that the picker that starts over the first particle moves it. The phase is the
    number of leading keypoints within ``tol_loose`` (m, xy) of their goal points, in the
    ordering with the most of them (none yet: the one whose first particle is nearest its goal
    point; dragging it straight at full speed keeps it the nearest). In phase j the *anchor*
    holds keypoint j - 1 at its goal point while the *mover* lets go of what it held, flies to
    keypoint j at ``hover`` m above it, grips it (within ``grip_radius`` and the nearest
    particle, as the env's grip rule), drags it ``low`` over the floor to its goal point and
    holds it there; it becomes the next anchor once it is within ``tol_tight`` and its segment
    of rope has settled (speeds below ``v_settle`` m/s), so that the other picker lets go of a
    keypoint only when the rope around it is at rest and stays put on the friction. The mover
    holds still while the anchor is not yet holding its keypoint. ``picker_speed`` and
    ``grip_radius`` are the env's (m per step, m).
    """
    B = obs.shape[0]
    n = (obs.shape[1] - 8) // 9
    obs = obs.astype(np.float64)
    x = obs[:, :3 * n].reshape(B, n, 3)
    speed = np.linalg.norm(obs[:, 3 * n:6 * n].reshape(B, n, 3), axis=-1)
    pk = obs[:, 6 * n:6 * n + 8].reshape(B, 2, 4)
    goal = obs[:, 6 * n + 8:9 * n + 8].reshape(B, n, 3)
    keys = np.unique(np.r_[np.arange(0, n, stride), n - 1])
    K = len(keys)
    P, Q = _rope_orders(n)
    rows = np.arange(B)
    err = np.linalg.norm(x[:, P[:, keys], :2] - goal[:, Q[:, keys], :2], axis=-1)  # (B, 4, K)
    # placed: a prefix of keypoints within tol_far whose last one is within tol_loose (a
    # released keypoint may creep a little on the friction without breaking the chain)
    chain = np.cumprod(err < tol_far, axis=2).astype(bool)
    placed = ((chain & (err < tol_loose)) * np.arange(1, K + 1)).max(axis=2)  # (B, 4)
    best = placed.max(axis=1)
    prefix_err = np.where(np.arange(K) < placed[:, :, None], err, 0.0).sum(axis=2)
    prefix_err[placed < best[:, None]] = np.inf
    opt = np.where(best > 0, np.argmin(prefix_err, axis=1), np.argmin(err[:, :, 0], axis=1))
    m = placed[rows, opt]
    e = err[rows, opt]  # (B, K)
    c = (P[opt, 0] != 0).astype(np.int64)  # the picker of keypoint 0: the one above it
    gripping = pk[:, :, 3] > 0.5
    d_pk = np.linalg.norm(x[:, None] - pk[:, :, None, :3], axis=-1)  # (B, 2, n)
    near = np.argmin(d_pk, axis=2)  # (B, 2): the held particle when gripping

    def holds(j: np.ndarray) -> np.ndarray:
        """Whether keypoint j's picker holds keypoint j's particle, ``(B,)``."""
        p = (j + c) % 2
        return gripping[rows, p] & (near[rows, p] == P[opt, keys[np.clip(j, 0, K - 1)]])

    # the last placed keypoint is done once it is held, tight and its segment at rest
    last = np.maximum(m - 1, 0)
    order = np.arange(n)
    seg = (order >= keys[np.maximum(last - 1, 0)][:, None]) & (order <= keys[last][:, None])
    seg_speed = np.where(seg, speed[rows[:, None], P[opt]], 0.0).max(axis=1)
    done = holds(last) & (e[rows, last] <= tol_tight) & (seg_speed <= v_settle)
    committed = (m >= 2) & ~holds(m - 2)  # the previous anchor has let go: no way back
    phase = np.where((m >= 1) & ~done & ~committed, m - 1, m)  # the mover's keypoint
    act = np.zeros((B, 2, 4))

    def move(b: np.ndarray, p: int, target: np.ndarray) -> None:
        delta = (target - pk[b, p, :3]) / picker_speed
        act[b, p, :3] = delta / np.maximum(np.abs(delta).max(axis=-1, keepdims=True), 1.0)

    def lift(b: np.ndarray, p: int) -> None:
        target = pk[b, p, :3].copy()
        target[:, 2] = idle
        move(b, p, target)
        act[b, p, 3] = -1.0

    def handle(b: np.ndarray, p: int, j: int, wait: np.ndarray | None = None) -> np.ndarray:
        """Picker p of copies b brings keypoint j to its goal point; returns whether it
        holds it."""
        part = P[opt[b], keys[j]]
        xp = x[b, part]
        dd = d_pk[b, p].copy()
        other = gripping[b, 1 - p]  # the particle the other picker holds is not for taking
        dd[np.flatnonzero(other), near[b, 1 - p][other]] = np.inf
        nearest = np.argmin(dd, axis=1) == part
        hp = gripping[b, p]
        right = hp & nearest
        reach = np.linalg.norm(pk[b, p, :3] - xp, axis=1) < 0.9 * grip_radius
        drag = right | (~hp & nearest & reach)
        target = np.empty((b.size, 3))
        target[:, :2] = np.where(drag[:, None], goal[b, Q[opt[b], keys[j]], :2], xp[:, :2])
        aligned = np.linalg.norm(pk[b, p, :2] - xp[:, :2], axis=1) < align
        target[:, 2] = np.where(drag, low, xp[:, 2] + np.where(aligned, low, hover))
        wrong = hp & ~right
        target[wrong] = pk[b[wrong], p, :3]
        target[wrong, 2] = idle  # let go and rise
        grip = np.where(drag, 1.0, -1.0)
        if wait is not None:  # hold whatever is held, still, until the anchor holds its own
            hold = wait & hp
            target[hold] = pk[b[hold], p, :3]
            grip[hold] = 1.0
        move(b, p, target)
        act[b, p, 3] = grip
        return right

    for ph in range(K + 1):
        for cc in (0, 1):
            sel = np.flatnonzero((phase == ph) & (c == cc))
            if sel.size == 0:
                continue
            mover = (ph + cc) % 2
            anchor = 1 - mover
            if ph == 0:
                handle(sel, mover, 0)
                target = x[sel, P[opt[sel], keys[1]]].copy()  # wait above keypoint 1
                target[:, 2] = idle
                move(sel, anchor, target)
                act[sel, anchor, 3] = -1.0
                continue
            ok = handle(sel, anchor, ph - 1)
            if ph < K:
                handle(sel, mover, ph, wait=~ok)
            else:
                lift(sel, mover)
    return act.reshape(B, 8).astype(np.float32)


def cloth_fold(obs: np.ndarray, n: int = 12, spacing: float = 0.03, speed: float = 0.02,
               grip_radius: float = 0.015, hover: float = 0.03, inset: float = 0.015,
               release: float = 0.01) -> np.ndarray:
    """Fold the cloth of ``ClothFold-v0`` (default arguments) with its two pickers.

    Per picker, stateless (the phase is read from the observation): descend onto its corner of
    the moving half's far edge (picker 0 the corner at lower y, or lower x, picker 1 the other),
    grip it, carry it over the fold line on a half circle of radius ``R = half width - inset``
    about the fold line (so the cloth between corner and crease stays slack and the fixed half
    is not dragged), lower it ``release`` m above its mirror point's start (pulled ``inset``
    towards the fold line, room for the crease), let go and wait while the cloth settles.
    """
    B = obs.shape[0]
    N = n * n
    pos = obs[:, :3 * N].reshape(B, N, 3).astype(np.float64)
    pick = obs[:, 6 * N:6 * N + 8].reshape(B, 2, 4).astype(np.float64)
    g = np.argmax(obs[:, 6 * N + 8:6 * N + 12], axis=1)  # goal 2 axis + (side > 0)
    centre = obs[:, 6 * N + 12:6 * N + 14].astype(np.float64)
    ax = g // 2
    sign = np.where(g % 2 == 1, 1.0, -1.0)
    rows = np.arange(B)
    a, b, c, d = 0, n - 1, n * (n - 1), N - 1
    corners = np.array([[a, c], [b, d], [a, b], [c, d]])  # far-edge corners per goal
    R = 0.5 * (n - 1) * spacing - inset
    dth = speed / R  # the angle one step advances along the half circle
    act = np.zeros((B, 2, 4))
    for p in range(2):
        P = pick[:, p, :3]
        held = pick[:, p, 3] > 0.5
        k = corners[g, p]
        corner = pos[rows, k]
        # approach: above the corner, then down onto it
        r = np.linalg.norm(corner[:, :2] - P[:, :2], axis=1)
        goal = corner.copy()
        goal[:, 2] = np.where(r > 0.01, np.maximum(corner[:, 2] + hover, P[:, 2]), corner[:, 2])
        v_approach = goal - P
        # carry: u is the signed distance from the fold line on the moving side, z the height
        f = centre[rows, ax]
        u = (P[rows, ax] - f) * sign
        th = np.arctan2(P[:, 2], u) + dth
        on_arc = th < np.pi
        along = centre[rows, 1 - ax] + spacing * (np.where(ax == 0, k // n, k % n)
                                                  - 0.5 * (n - 1))
        tgt = np.empty_like(P)
        tgt[rows, ax] = f + sign * np.where(on_arc, R * np.cos(np.minimum(th, np.pi)), -R)
        tgt[rows, 1 - ax] = along
        tgt[:, 2] = np.where(on_arc, R * np.sin(np.minimum(th, np.pi)), release)
        end = tgt.copy()
        end[rows, ax] = f - sign * R
        end[:, 2] = release
        arrived = np.linalg.norm(P - end, axis=1) < 0.004
        done = ((corner[rows, ax] - f) * sign < -0.5 * R) & ~held  # folded and let go
        near = np.linalg.norm(corner - P, axis=1) < 0.7 * grip_radius
        v = np.where(held[:, None], tgt - P, v_approach)
        v[:, 2] = np.where(~held & near & ~done, speed, v[:, 2])  # grip and start lifting
        v = np.where(done[:, None], 0.0, v)
        act[:, p, :3] = np.clip(v / speed, -1.0, 1.0)
        act[:, p, 3] = np.where(held, np.where(arrived, -1.0, 1.0),
                                np.where(near & ~done, 1.0, -1.0))
    return act.reshape(B, 8)



def magnet_steer(obs: np.ndarray, min_radius: float = 1.0 / 1.5, charge_sign: float = 1.0,
                 gain: float = 3.0) -> np.ndarray:
    """Pure pursuit of the current waypoint for ``MagnetSteer-v0`` (default arguments: the
    turning radius at the full field ``min_radius = m v0 / (|q| max_field)`` (m) and the sign
    of the charge).

    The arc from the particle, tangent to its velocity, through the waypoint has curvature
    ``kappa = 2 left / d^2`` (1/m; ``(ahead, left)`` the waypoint in the particle frame,
    ``d`` its distance), which the field ``B = -m v kappa / q`` follows; the action is ``B /
    max_field = -gain kappa min_radius``, saturated. An arc tighter than ``min_radius`` cannot
    be flown: the waypoint lies inside the circle of the full turn, and pursuing it would
    circle it for ever; then the particle flies straight on (B = 0) until the waypoint leaves
    that circle.
    """
    ahead, left = obs[:, 6].astype(np.float64), obs[:, 7].astype(np.float64)
    d2 = ahead * ahead + left * left
    kappa = 2.0 * left / np.maximum(d2, 1e-9)
    reachable = np.abs(kappa) * min_radius <= 1.0
    action = np.where(reachable, -charge_sign * gain * kappa * min_radius, 0.0)
    return np.clip(action, -1.0, 1.0)[:, None].astype(np.float32)


#: the default muscles' places along the body (columns, 0 at the left end) and rows (0 bottom,
#: 1 top): the bottom row's four horizontal springs, then the top row's
MUSCLE_COLUMNS = np.array([0.5, 1.5, 2.5, 3.5, 0.5, 1.5, 2.5, 3.5])
MUSCLE_ROWS = np.array([0.0, 0.0, 0.0, 0.0, 1.0, 1.0, 1.0, 1.0])


def soft_walker(obs: np.ndarray, wave_number: float = 1.75, row_phase: float = np.pi,
                amplitude: float = 2.0) -> np.ndarray:
    """A travelling wave of muscle contractions, open loop on the observation's clock (its last
    two entries, sin and cos of the gait phase): muscle j at column c_j and row r_j gets
    ``amplitude * sin(phase - wave_number c_j - row_phase r_j)`` (the phase runs once round
    each clock period, 0.28 s at the env's default). ``row_phase = pi`` drives the top row
    against the bottom one, so the wave is one of bending; the phase lags by ``wave_number``
    rad per column, so the wave travels forward (+x), from tail to head.
    ``amplitude`` 2 clips the sine to a near-square wave, which walks faster than a pure sine
    (100 evaluation episodes: 97 steps to the 3 m goal against 144 at amplitude 1).

    For the default body and muscles (5 x 3, ``"outer_rows"``); ``obs`` ``(B, O)`` -> actions
    ``(B, 8)`` in [-1, 1].
    """
    phase = np.arctan2(obs[:, -2], obs[:, -1])[:, None]
    a = amplitude * np.sin(phase - wave_number * MUSCLE_COLUMNS[None]
                           - row_phase * MUSCLE_ROWS[None])
    return np.clip(a, -1.0, 1.0)



def tornado_herd(obs: np.ndarray, max_speed: float = 0.5, dt: float = 0.05,
                 omega: float = 2.0, carry: float = 0.4, gain: float = 1.0,
                 engage: float = 0.3, arrive: float = 0.08) -> np.ndarray:
    """Roll the cluster to the goal with the tornado beside it, for ``TornadoHerd-v0`` (default
    arguments: the axis's ``max_speed`` (m/s) and the step ``dt`` (s)).

    Inside the core the swirl turns the particles about the axis nearly rigidly at a rate
    ``omega`` (rad/s; ``max_magnitude / (drag core^2)`` = 2.3 at the defaults, a little less
    with the floor's friction), so the cluster's centroid ``p`` moves at ``omega |p - c|`` at
    right angles to ``p - c`` (``c`` the axis), counter-clockwise. To move it towards the goal
    at a speed ``V = min(carry, gain |goal - p|)`` (m/s), the axis must stand ``V / omega`` (m)
    to the left of the centroid, seen along the way to the goal: the controller steers the
    axis there, as fast as it may, with the tornado at full strength once it is within
    ``engage`` (m) of that point. Farther away the tornado is calm (strength -1), since a
    strong one would send the cluster circling round it; calm again once the centroid is
    within ``arrive`` (m) of the goal, which leaves the particles where they are. Actions:
    ``(vx, vy, strength)`` in [-1, 1].
    """
    rel_goal = obs[:, 3:5].astype(np.float64)  # goal - axis
    rel_centroid = obs[:, 5:7].astype(np.float64)  # centroid - axis
    to_goal = rel_goal - rel_centroid
    dist = np.linalg.norm(to_goal, axis=1, keepdims=True)
    u = to_goal / np.maximum(dist, 1e-9)
    speed = np.minimum(carry, gain * dist)
    right = np.stack([u[:, 1], -u[:, 0]], axis=1)
    offset = rel_centroid - (speed / omega) * right  # where the axis should be, from the axis
    vel = offset / (max_speed * dt)
    vel /= np.maximum(np.linalg.norm(vel, axis=1, keepdims=True), 1.0)
    near = np.linalg.norm(offset, axis=1) < engage
    on = near & (dist[:, 0] > arrive)
    strength = np.where(on, 1.0, -1.0)
    return np.concatenate([vel, strength[:, None]], axis=1).astype(np.float32)

CONTROLLERS: dict[str, Controller] = {
    "ParticleReach-v0": particle_reach,
    "ChainReach-v0": chain_reach,
    "VortexNav-v0": vortex_nav,
    "ChainLift-v0": chain_lift,
    "RopeShape-v0": rope_shape,
    "ClothFold-v0": cloth_fold,
    "TornadoHerd-v0": tornado_herd,
    "MagnetSteer-v0": magnet_steer,
    "SoftWalker-v0": soft_walker,
}
