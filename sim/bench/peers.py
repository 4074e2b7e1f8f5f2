"""Baselines a user would really write, for the five problems of ``sim.bench.accuracy``.

Two families, each with a right-hand side written by hand per problem from the problem's numbers
(the constants of ``accuracy``), nothing of ``sim`` inside it:

- **lean scipy**: ``scipy.integrate.solve_ivp`` with a vectorised NumPy right-hand side
  ``f(t, y, *params)`` (what an ordinary user writes: slices of the state vector, the chain's
  springs from ``d = x[1:] - x[:-1]``), methods ``accuracy.SCIPY_METHODS``;
- **CyRK**: ``CyRK.nbsolve2_ivp`` with a numba ``cfunc`` right-hand side (the performance-minded
  user), every method CyRK 0.20's ``nbsolve2_ivp`` accepts (``CYRK_METHODS``). The cfuncs are
  compiled once (``cache=True``: later processes load them), and ``nbsolve2_ivp`` is called from
  a small ``njit`` driver that copies the states out and frees CyRK's result: called from Python
  instead, each solve pays ~80 us of boxing on this machine. CyRK is optional: nothing here
  imports it before a CyRK series runs.

The states have the layout of ``ps.get_state()``: flat ``[x1, v1, x2, v2, ...]`` with x_i, v_i of
dimension 2 (m, m/s), so ``accuracy``'s error measures apply unchanged. Pinned particles (the
anchor of problem 1, the head of problem 5) have a zero acceleration, as in ``ps.deriv``, and
keep their zero velocity. The initial states are data: ``prob.build().get_state()``, taken once
per problem, outside the timed calls.
"""

from __future__ import annotations

import ctypes
import functools
import math
import time
from collections.abc import Callable
from dataclasses import dataclass

import numba as nb
import numpy as np

import sim
from sim.bench import accuracy as acc

# every method name CyRK 0.20's nbsolve2_ivp accepts (CyRK.cy.pyhelpers.find_ode_method_int,
# case-insensitive): explicit Runge-Kutta pairs, then the implicit BDF, LSODA and Radau
CYRK_METHODS: tuple[str, ...] = (
    "RK23", "RK45", "DOP853", "Tsit5", "Vern7", "Vern8", "BDF", "LSODA", "Radau")

# the C signature CyRK calls: void diffeq(double* dy, double t, double* y, double* args) (CyRK
# passes a fifth argument, a pre-evaluation hook, which the C calling convention lets us ignore)
CFUNC_SIGNATURE = nb.types.void(nb.types.CPointer(nb.types.float64), nb.types.float64,
                                nb.types.CPointer(nb.types.float64),
                                nb.types.CPointer(nb.types.float64))

_NO_SAMPLES = np.empty(0)


# -- NumPy right-hand sides (lean scipy) -------------------------------------------------------
def spring_rhs(t: float, y: np.ndarray, ks: float, kd: float, rest: float, m: float
               ) -> np.ndarray:
    """Problem 1: particle 1 on a damped spring (ks N/m, kd kg/s, rest m) to the pinned
    particle 0. ``y`` (8,) = [x0, v0, x1, v1]; returns dy/dt (8,)."""
    x0, v0, x1, v1 = y[0:2], y[2:4], y[4:6], y[6:8]
    d = x1 - x0
    length = np.sqrt(d @ d)
    u = d / length
    tension = ks * (length - rest) + kd * ((v1 - v0) @ u)
    return np.concatenate([v0, np.zeros(2), v1, -tension / m * u])


def gyro_rhs(t: float, y: np.ndarray, q: float, b: float, m: float) -> np.ndarray:
    """Problem 2: charge q (C), mass m (kg) in the out-of-plane field b (T): a = (q/m) v x B.
    ``y`` (4,) = [x, v]; returns dy/dt (4,)."""
    w = q * b / m
    return np.array([y[2], y[3], w * y[3], -w * y[2]])


def projectile_rhs(t: float, y: np.ndarray, gx: float, gy: float, k: float, m: float
                   ) -> np.ndarray:
    """Problem 3: gravity (gx, gy) m/s^2 and linear drag k (kg/s) on mass m (kg).
    ``y`` (4,) = [x, v]; returns dy/dt (4,)."""
    v = y[2:]
    return np.concatenate([v, np.array([gx, gy]) - (k / m) * v])


def free_chain_rhs(t: float, y: np.ndarray, ks: float, rest: float, m: float) -> np.ndarray:
    """Problem 4: a free chain of equal masses m (kg) on undamped springs (ks N/m, rest m).
    ``y`` (4 n,) = [x1, v1, ..., xn, vn]; returns dy/dt (4 n,)."""
    Y = y.reshape(-1, 2, 2)
    x, v = Y[:, 0], Y[:, 1]
    d = x[1:] - x[:-1]                                   # (n - 1, 2): spring k, from k to k+1
    length = np.hypot(d[:, 0], d[:, 1])
    f = (ks / m * (length - rest) / length)[:, None] * d  # its pull on particle k (m/s^2)
    out = np.empty_like(Y)
    out[:, 0] = v
    a = out[:, 1]
    a[:] = 0.0
    a[:-1] += f
    a[1:] -= f
    return out.reshape(-1)


def hanging_chain_rhs(t: float, y: np.ndarray, ks: float, kd: float, rest: float, m: float,
                      gx: float, gy: float, drag: float) -> np.ndarray:
    """Problem 5: a chain of masses m (kg) on damped springs (ks N/m, kd kg/s, rest m) under
    gravity (gx, gy) m/s^2 and linear drag (kg/s), its first particle pinned.
    ``y`` (4 n,) = [x1, v1, ..., xn, vn]; returns dy/dt (4 n,)."""
    Y = y.reshape(-1, 2, 2)
    x, v = Y[:, 0], Y[:, 1]
    d = x[1:] - x[:-1]                                   # (n - 1, 2): spring k, from k to k+1
    dv = v[1:] - v[:-1]
    length = np.hypot(d[:, 0], d[:, 1])
    stretch_rate = (dv[:, 0] * d[:, 0] + dv[:, 1] * d[:, 1]) / length   # (m/s)
    f = ((ks * (length - rest) + kd * stretch_rate) / (m * length))[:, None] * d  # (m/s^2)
    out = np.empty_like(Y)
    out[:, 0] = v
    a = out[:, 1]
    np.multiply(v, -drag / m, out=a)
    a += (gx, gy)
    a[:-1] += f
    a[1:] -= f
    a[0] = 0.0                                           # the pinned head
    return out.reshape(-1)


# -- numba cfunc right-hand sides (CyRK): plain loops, parameters from CyRK's args -------------
def spring_cfunc_rhs(dy_ptr, t, y_ptr, p_ptr):  # pragma: no cover - runs compiled
    """Problem 1 (as ``spring_rhs``); args = [ks, kd, rest, m]."""
    y = nb.carray(y_ptr, (8,))
    dy = nb.carray(dy_ptr, (8,))
    p = nb.carray(p_ptr, (4,))
    ks, kd, rest, m = p[0], p[1], p[2], p[3]
    dx = y[4] - y[0]
    dz = y[5] - y[1]
    length = math.sqrt(dx * dx + dz * dz)
    ux = dx / length
    uz = dz / length
    tension = ks * (length - rest) + kd * ((y[6] - y[2]) * ux + (y[7] - y[3]) * uz)
    dy[0] = y[2]
    dy[1] = y[3]
    dy[2] = 0.0
    dy[3] = 0.0
    dy[4] = y[6]
    dy[5] = y[7]
    dy[6] = -tension / m * ux
    dy[7] = -tension / m * uz


def gyro_cfunc_rhs(dy_ptr, t, y_ptr, p_ptr):  # pragma: no cover - runs compiled
    """Problem 2 (as ``gyro_rhs``); args = [q, b, m]."""
    y = nb.carray(y_ptr, (4,))
    dy = nb.carray(dy_ptr, (4,))
    p = nb.carray(p_ptr, (3,))
    w = p[0] * p[1] / p[2]
    dy[0] = y[2]
    dy[1] = y[3]
    dy[2] = w * y[3]
    dy[3] = -w * y[2]


def projectile_cfunc_rhs(dy_ptr, t, y_ptr, p_ptr):  # pragma: no cover - runs compiled
    """Problem 3 (as ``projectile_rhs``); args = [gx, gy, k, m]."""
    y = nb.carray(y_ptr, (4,))
    dy = nb.carray(dy_ptr, (4,))
    p = nb.carray(p_ptr, (4,))
    c = p[2] / p[3]
    dy[0] = y[2]
    dy[1] = y[3]
    dy[2] = p[0] - c * y[2]
    dy[3] = p[1] - c * y[3]


def chain_cfunc_rhs(dy_ptr, t, y_ptr, p_ptr):  # pragma: no cover - runs compiled
    """Problems 4 and 5: a chain of n masses m on damped springs under gravity and drag;
    args = [n, ks, kd, rest, m, gx, gy, drag, pinned_head (1.0 or 0.0)]."""
    p = nb.carray(p_ptr, (9,))
    n = int(p[0])
    ks, kd, rest, m = p[1], p[2], p[3], p[4]
    gx, gy, c = p[5], p[6], p[7] / p[4]
    y = nb.carray(y_ptr, (4 * n,))
    dy = nb.carray(dy_ptr, (4 * n,))
    for i in range(n):
        k = 4 * i
        dy[k] = y[k + 2]
        dy[k + 1] = y[k + 3]
        dy[k + 2] = gx - c * y[k + 2]
        dy[k + 3] = gy - c * y[k + 3]
    for s in range(n - 1):
        i = 4 * s
        j = i + 4
        dx = y[j] - y[i]
        dz = y[j + 1] - y[i + 1]
        length = math.sqrt(dx * dx + dz * dz)
        ux = dx / length
        uz = dz / length
        tension = ks * (length - rest) + kd * ((y[j + 2] - y[i + 2]) * ux
                                               + (y[j + 3] - y[i + 3]) * uz)
        ax = tension / m * ux
        az = tension / m * uz
        dy[i + 2] += ax
        dy[i + 3] += az
        dy[j + 2] -= ax
        dy[j + 3] -= az
    if p[8] != 0.0:
        dy[2] = 0.0
        dy[3] = 0.0


# -- the problems' peers -----------------------------------------------------------------------
@dataclass(frozen=True)
class Peer:
    """The hand-written right-hand sides of one problem and their numbers."""

    numpy_rhs: Callable[..., np.ndarray]   # f(t, y, *numpy_params) -> dy/dt (state_dim,)
    numpy_params: tuple[float, ...]
    cfunc_rhs: Callable[..., None]         # body of the cfunc (dy*, t, y*, args*) -> None
    cfunc_params: tuple[float, ...]        # CyRK's args, float64


def _peers() -> dict[str, Peer]:
    g = (float(acc.G[0]), float(acc.G[1]))
    spring = (acc.SPRING_KS, acc.SPRING_KD, acc.SPRING_REST, acc.SPRING_MASS)
    gyro = (acc.GYRO_Q, acc.GYRO_B, acc.GYRO_MASS)
    projectile = (*g, acc.K_DRAG, acc.PROJECTILE_MASS)
    free = (acc.FREE_CHAIN_KS, 0.0, acc.FREE_CHAIN_SPACING, acc.FREE_CHAIN_MASS, 0.0, 0.0, 0.0)
    hang = (acc.HANG_KS, acc.HANG_KD, acc.HANG_SPACING, acc.HANG_MASS, *g, acc.HANG_DRAG)
    return {
        "1": Peer(spring_rhs, spring, spring_cfunc_rhs, spring),
        "2": Peer(gyro_rhs, gyro, gyro_cfunc_rhs, gyro),
        "3": Peer(projectile_rhs, projectile, projectile_cfunc_rhs, projectile),
        "4": Peer(free_chain_rhs, (acc.FREE_CHAIN_KS, acc.FREE_CHAIN_SPACING,
                                   acc.FREE_CHAIN_MASS),
                  chain_cfunc_rhs, (float(acc.FREE_CHAIN_N), *free, 0.0)),
        "5": Peer(hanging_chain_rhs, hang, chain_cfunc_rhs, (float(acc.HANG_N), *hang, 1.0)),
    }


PEERS: dict[str, Peer] = _peers()


@functools.cache
def _initial_state(build: Callable[[], sim.ParticleSystem]) -> np.ndarray:
    return build().get_state()


def initial_state(prob: acc.Problem) -> np.ndarray:
    """``prob.build().get_state()`` (state_dim,), built once per problem (do not write to it)."""
    return _initial_state(prob.build)


def _output_times(prob: acc.Problem) -> np.ndarray | None:
    return acc.sample_times(prob) if prob.energy else None


def numpy_deriv(prob: acc.Problem, y: np.ndarray, t: float = 0.0) -> np.ndarray:
    """The lean NumPy right-hand side of ``prob`` at state ``y`` (state_dim,) and time t (s)."""
    peer = PEERS[prob.key]
    return peer.numpy_rhs(t, np.asarray(y, dtype=float), *peer.numpy_params)


# -- lean scipy --------------------------------------------------------------------------------
def lean_scipy_solve(prob: acc.Problem, method: str, rtol: float) -> np.ndarray:
    """``solve_ivp`` with the hand-written NumPy right-hand side; states (k, state_dim) at the
    solver's steps (the last at T) or, for an energy problem, at ``accuracy.sample_times``.
    atol = rtol * ``prob.atol_scale``. Raises ``RuntimeError`` when the solver fails."""
    from scipy.integrate import solve_ivp

    peer = PEERS[prob.key]
    sol = solve_ivp(peer.numpy_rhs, (0.0, prob.T), initial_state(prob), method=method,
                    rtol=rtol, atol=rtol * prob.atol_scale, t_eval=_output_times(prob),
                    args=peer.numpy_params)
    if not sol.success:
        raise RuntimeError(f"solve_ivp {method} rtol={rtol:g} (NumPy RHS): {sol.message}")
    return sol.y.T


def measure_lean_scipy(prob: acc.Problem, method: str, rtol: float, cfg: acc.Settings
                       ) -> acc.Point:
    """Error and median time (s) of ``lean_scipy_solve`` (kind ``"scipy-lean"``)."""
    return acc.measure_solver(prob, "scipy-lean", method, rtol, cfg,
                              lambda: lean_scipy_solve(prob, method, rtol))


def sweep_lean_scipy(prob: acc.Problem, method: str, cfg: acc.Settings) -> list[acc.Point]:
    """rtol sweep of ``measure_lean_scipy``, loose to tight, until a run takes longer than
    ``cfg.scipy_cap`` (s)."""
    return acc.sweep_solver(prob, method, cfg, measure_lean_scipy)


# -- CyRK --------------------------------------------------------------------------------------
def cyrk_missing() -> str | None:
    """Why CyRK cannot run here (``None`` when it can)."""
    try:
        import CyRK  # noqa: F401
    except (ImportError, OSError) as exc:
        return f"CyRK is not importable ({exc}); pip install 'CyRK>=0.20'"
    return None


def cyrk_label() -> str:
    """"CyRK <version>" of the CyRK that runs, or "CyRK not installed"."""
    if cyrk_missing() is not None:
        return "CyRK not installed"
    import CyRK

    return f"CyRK {CyRK.__version__}"


def cyrk_methods() -> tuple[str, ...]:
    """The methods of the CyRK series: all that CyRK 0.20's ``nbsolve2_ivp`` accepts."""
    return CYRK_METHODS


@functools.cache
def compiled_rhs(body: Callable[..., None]) -> nb.core.ccallback.CFunc:
    """``body`` compiled to a C callback of ``CFUNC_SIGNATURE`` (cached on disk by numba)."""
    return nb.cfunc(CFUNC_SIGNATURE, cache=True)(body)


@functools.cache
def cyrk_driver() -> Callable[..., tuple[bool, str, np.ndarray]]:
    """An ``njit`` function calling ``CyRK.nbsolve2_ivp``: ``drive(address, t_end, y0, method,
    t_eval, args, rtol, atol) -> (success, message, states)``, states (k, state_dim) a copy (at
    ``t_eval``, or the final state alone when ``t_eval`` is empty); CyRK's result is freed.
    ``nbsolve2_ivp`` is CyRK's ``njit`` without a disk cache, so the first call compiles
    (seconds) in every process."""
    from CyRK import nbsolve2_ivp

    @nb.njit
    def drive(address, t_end, y0, method, t_eval, args, rtol, atol):  # pragma: no cover
        sol = nbsolve2_ivp(address, (0.0, t_end), y0, method, t_eval, False, args, rtol, atol)
        if not sol.success or sol.size == 0:
            message = sol.message
            sol.free()
            return False, message, np.empty((0, y0.size))
        Y = sol.y
        states = Y.T.copy() if t_eval.size else Y[:, Y.shape[1] - 1:].T.copy()
        sol.free()
        return True, "", states

    return drive


def cfunc_deriv(prob: acc.Problem, y: np.ndarray, t: float = 0.0) -> np.ndarray:
    """The compiled cfunc right-hand side of ``prob``, called through ctypes, at state ``y``
    (state_dim,) and time t (s): dy/dt (state_dim,)."""
    peer = PEERS[prob.key]
    cf = compiled_rhs(peer.cfunc_rhs)
    yy = np.ascontiguousarray(y, dtype=float)
    dy = np.full_like(yy, np.nan)
    params = np.array(peer.cfunc_params)
    ptr = ctypes.POINTER(ctypes.c_double)
    cf.ctypes(dy.ctypes.data_as(ptr), float(t), yy.ctypes.data_as(ptr),
              params.ctypes.data_as(ptr))
    return dy


def compile_cyrk(prob: acc.Problem) -> str:
    """Compile (or load) ``prob``'s cfunc and the CyRK driver before anything is timed; what it
    took, as text."""
    t0 = time.perf_counter()
    cf = compiled_rhs(PEERS[prob.key].cfunc_rhs)
    t1 = time.perf_counter()
    cyrk_driver()(cf.address, 1e-6 * prob.T, initial_state(prob).copy(), "RK45", _NO_SAMPLES,
                  np.array(PEERS[prob.key].cfunc_params), 1e-3, 1e-6)
    t2 = time.perf_counter()
    return (f"cfunc RHS compiled or loaded in {t1 - t0:.2f} s, nbsolve2_ivp driver ready in "
            f"{t2 - t1:.2f} s")


def cyrk_solve(prob: acc.Problem, method: str, rtol: float) -> np.ndarray:
    """``CyRK.nbsolve2_ivp`` with the hand-written cfunc right-hand side; states (k, state_dim):
    the final state alone, or for an energy problem those at ``accuracy.sample_times``.
    atol = rtol * ``prob.atol_scale``. Raises ``RuntimeError`` when the solver fails."""
    peer = PEERS[prob.key]
    t_eval = _output_times(prob)
    ok, message, states = cyrk_driver()(
        compiled_rhs(peer.cfunc_rhs).address, prob.T, initial_state(prob), method,
        _NO_SAMPLES if t_eval is None else t_eval, np.array(peer.cfunc_params), rtol,
        rtol * prob.atol_scale)
    if not ok:
        raise RuntimeError(f"CyRK {method} rtol={rtol:g}: {message}")
    return states


def measure_cyrk(prob: acc.Problem, method: str, rtol: float, cfg: acc.Settings) -> acc.Point:
    """Error and median time (s) of ``cyrk_solve`` (kind ``"cyrk"``)."""
    return acc.measure_solver(prob, "cyrk", method, rtol, cfg,
                              lambda: cyrk_solve(prob, method, rtol))


def sweep_cyrk(prob: acc.Problem, method: str, cfg: acc.Settings) -> list[acc.Point]:
    """rtol sweep of ``measure_cyrk``, loose to tight, until a run takes longer than
    ``cfg.scipy_cap`` (s)."""
    return acc.sweep_solver(prob, method, cfg, measure_cyrk)
