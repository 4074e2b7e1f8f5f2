"""Adversarial fuzz of the simulator's promise on extreme but valid scenes.

A run of any valid scene, with any method, ends with a finite state or raises
``sim.DivergenceError`` leaving the system at the last finite state: it never returns NaN or inf
silently, and never crashes or leaks an internal exception (numba's TypingError, OverflowError,
ZeroDivisionError, a RuntimeWarning turned into an error by the pytest config...).

Hypothesis draws scenes of 1-12 particles in 2-D and 3-D (and, rarely, a scene large enough for
the streamed kernels of ``sim.kernels.fused``) with masses from 1e-6 to 1e6 kg and pinned
particles, every force at extreme parameters (springs up to 1e8 N/m between coincident particles
with zero rest length, drag up to 1e4 kg/s, |qB| up to 1e4, vortices and tornadoes with particles
on their axis, a stiff user field, control forces up to 1e4 N), planes and boxes with particles
resting on, sliding on and hitting them at up to 1000 m/s, and runs them with every method of
``sim.METHODS`` at dt from 1e-5 to 10 s, with substeps 1, an integer or ``"auto"``, through
``run`` and ``step``, and fixed-step methods also through ``sim.batch.BatchSystem``. Each run is
bounded to a few thousand (sub)steps so that one example takes milliseconds.

``test_extreme_scenes_keep_the_promise`` runs a small sample in the default suite, with the
methods other than the high-order ones (``conftest.HIGH_ORDER``, which would compile a kernel
module per composition drawn); ``test_extreme_scenes_keep_the_promise_high_order`` (``-m
slow``) runs those, and ``test_extreme_scenes_keep_the_promise_many`` (``-m slow``) thousands of
scenes with every method. Hypothesis' example database replays any failure first on the next
run; the failing example's ``note`` prints a reproducer.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cache
from typing import Any

import numpy as np
import pytest
from conftest import DEFAULT_METHODS, HIGH_ORDER, refuses_friction
from hypothesis import HealthCheck, given, note, settings
from hypothesis import strategies as st

import sim
from sim.batch import BatchSystem
from sim.kernels.fused import FUSED_MIN_STATE
from sim.system import MAX_AUTO_SUBSTEPS

FIXED_METHODS = tuple(m for m in sim.METHODS if m not in sim.ADAPTIVE_METHODS)
#: the most substeps ``substeps="auto"`` may pick before it refuses with a ValueError
AUTO_SUBSTEP_CAP = MAX_AUTO_SUBSTEPS
#: the most (sub)steps one call takes: a small scene, a large (streamed) one
STEP_BUDGET = 3_000
LARGE_STEP_BUDGET = 6
#: rk45's step budget per call (it raises DivergenceError when it runs out)
RK45_MAX_STEPS = 20_000
LARGE_RK45_MAX_STEPS = 6


# -- user force fields: compiled once (~0.5 s each), on first use -----------------------------

def _soft_field(t: float, x: np.ndarray, v: np.ndarray, f: np.ndarray) -> None:
    """A unit spring to the origin (its stiffness per mass spans 1e-6..1e6 with the masses)."""
    for i in range(x.shape[0]):
        for a in range(x.shape[1]):
            f[i, a] -= x[i, a]


def _stiff_field(t: float, x: np.ndarray, v: np.ndarray, f: np.ndarray) -> None:
    """A stiff damped spring to the origin, 1e6 N/m and 10 kg/s, and a 50 rad/s drive."""
    drive = 100.0 * math.sin(50.0 * t)
    for i in range(x.shape[0]):
        for a in range(x.shape[1]):
            f[i, a] -= 1e6 * x[i, a] + 10.0 * v[i, a]
        f[i, 0] += drive


FIELD_FUNCTIONS = {"soft": _soft_field, "stiff": _stiff_field}


@cache
def user_field(name: str) -> sim.ForceField:
    return sim.ForceField(FIELD_FUNCTIONS[name])


# -- the scene: plain data, built into a fresh system as often as needed ----------------------

def _lit(value: Any) -> str:
    """A Python literal for nested lists of floats, with inf spelled ``np.inf``."""
    if isinstance(value, np.ndarray):
        value = value.tolist()
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_lit(v) for v in value) + "]"
    if isinstance(value, float) and math.isinf(value):
        return "np.inf" if value > 0 else "-np.inf"
    return repr(value)


@dataclass
class Scene:
    d: int
    x: np.ndarray
    v: np.ndarray
    m: np.ndarray
    t0: float
    forces: list[tuple[str, dict[str, Any]]] = field(default_factory=list)
    planes: list[tuple[str, dict[str, Any]]] = field(default_factory=list)  # Plane or box
    control: np.ndarray | None = None

    @property
    def n(self) -> int:
        return self.x.shape[0]

    @property
    def large(self) -> bool:
        return 2 * self.n * self.d >= FUSED_MIN_STATE

    def build(self) -> sim.ParticleSystem:
        ps = sim.ParticleSystem(self.x, self.v, self.m, t=self.t0)
        for name, kwargs in self.forces:
            if name == "ForceField":
                ps.add(user_field(kwargs["fn"]))
            else:
                ps.add(getattr(sim, name)(**kwargs))
        for name, kwargs in self.planes:
            ps.add(getattr(sim, name)(**kwargs))
        if self.control is not None:
            ps.set_control(self.control)
        return ps

    def code(self) -> str:
        """Python source that builds this scene (arrays elided for large scenes)."""
        if self.large:
            arrays = f"x, v, m = ...  # large scene: n={self.n}, d={self.d}, see the draw"
        else:
            arrays = f"x = {_lit(self.x)}\nv = {_lit(self.v)}\nm = {_lit(self.m)}"
        lines = [arrays, f"ps = sim.ParticleSystem(x, v, m, t={self.t0!r})"]
        for name, kwargs in self.forces:
            if name == "ForceField":
                lines.append(f"ps.add(sim.ForceField({FIELD_FUNCTIONS[kwargs['fn']].__name__}))"
                             "  # see tests/test_fuzz_extreme.py")
                continue
            args = ", ".join(f"{k}={_lit(v) if k != 'pairs' or not self.large else '...'}"
                             for k, v in kwargs.items())
            lines.append(f"ps.add(sim.{name}({args}))")
        for name, kwargs in self.planes:
            args = ", ".join(f"{k}={_lit(v)}" for k, v in kwargs.items())
            lines.append(f"ps.add(sim.{name}({args}))")
        if self.control is not None:
            lines.append("ps.set_control(...)" if self.large
                         else f"ps.set_control({_lit(self.control)})")
        return "\n".join(lines)


@dataclass
class Call:
    kind: str  # "run" or "step"
    steps: float  # run: duration / dt (before the step budget); step: unused
    kwargs: dict[str, Any]  # substeps, or rtol/atol/max_steps for rk45


@dataclass
class Case:
    scene: Scene
    method: str
    dt: float
    calls: list[Call]
    repeat: bool  # check determinism: the same scene run twice is bitwise identical
    batch: int  # copies for a BatchSystem check (0: none)

    def code(self) -> str:
        lines = [self.scene.code()]
        for c in self.calls:
            extra = "".join(f", {k}={v!r}" for k, v in c.kwargs.items())
            if c.kind == "run":
                lines.append(f"ps.run({c.steps!r} * {self.dt!r}, {self.dt!r}, "
                             f"{self.method!r}{extra})  # before the step budget")
            else:
                lines.append(f"ps.step({self.dt!r}, {self.method!r}{extra})")
        return "\n".join(lines)


# -- strategies ------------------------------------------------------------------------------

@cache  # a strategy built once and reused: building and validating one is slow
def log_uniform(lo: int, hi: int) -> st.SearchStrategy[float]:
    """10**e for e in [lo, hi], the ends themselves often."""
    return st.one_of(st.sampled_from([10.0 ** lo, 10.0 ** hi]),
                     st.floats(lo, hi).map(lambda e: 10.0 ** e))


@cache
def non_negative(lo: int, hi: int) -> st.SearchStrategy[float]:
    return st.one_of(st.just(0.0), log_uniform(lo, hi))


@cache
def signed(lo: int, hi: int) -> st.SearchStrategy[float]:
    return st.builds(lambda s, a: s * a, st.sampled_from([1.0, -1.0]), non_negative(lo, hi))


@cache
def vectors(d: int, elements: st.SearchStrategy[float]) -> st.SearchStrategy[list[float]]:
    return st.lists(elements, min_size=d, max_size=d)


@cache
def directions(d: int) -> st.SearchStrategy[np.ndarray]:
    """A unit vector: an axis (often) or a random direction."""
    axis = st.builds(lambda a, s: s * np.eye(d)[a], st.integers(0, d - 1),
                     st.sampled_from([1.0, -1.0]))
    rand = vectors(d, st.floats(-1.0, 1.0)).map(np.array).filter(
        lambda u: np.linalg.norm(u) > 1e-3).map(lambda u: u / np.linalg.norm(u))
    return st.one_of(axis, rand)


def _tangential(rng: np.random.Generator, normal: np.ndarray, speed: float) -> np.ndarray:
    u = rng.normal(size=normal.shape[0])
    u -= (u @ normal) * normal
    norm = np.linalg.norm(u)
    return speed * u / norm if norm > 1e-9 else np.zeros_like(u)


def _place(rng: np.random.Generator, x: np.ndarray, v: np.ndarray, i: int, point: np.ndarray,
           normal: np.ndarray, eps: float, rest_speed: float, mode: str, speed: float) -> None:
    """Put particle i resting on, sliding on, hitting or behind the plane (point, normal)."""
    if mode == "hit":
        gap = rng.uniform(0.0, 1.0)
        v[i] = _tangential(rng, normal, rng.uniform(0.0, speed)) - speed * normal
    else:
        gap = rng.uniform(-0.9, 0.9) * eps
        if mode == "behind":  # tunnelled already: inside the wall, heading further in
            gap = -rng.uniform(eps, 1.0)
        vt = _tangential(rng, normal, speed) if mode in ("slide", "behind") else 0.0 * normal
        v[i] = vt + rng.uniform(-0.9, 0.9) * rest_speed * normal
    x[i] -= ((x[i] - point) @ normal - gap) * normal


@st.composite
def scenes(draw: st.DrawFn, allow_large: bool = True) -> Scene:
    d = draw(st.sampled_from((2, 3)))
    large = allow_large and draw(st.integers(0, 24)) == 0
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)  # the bulk of a large scene and the placement details
    speed = draw(st.sampled_from([0.0, 1.0, 10.0, 1000.0]))
    if large:
        n = draw(st.integers(FUSED_MIN_STATE // (2 * d), FUSED_MIN_STATE // (2 * d) + 800))
        x = rng.uniform(-10.0, 10.0, size=(n, d))
        v = speed * rng.uniform(-1.0, 1.0, size=(n, d))
        lo, hi = sorted(draw(st.lists(st.integers(-6, 6), min_size=2, max_size=2)))
        m = 10.0 ** rng.uniform(lo, hi, size=n)
        m[rng.random(n) < draw(st.sampled_from([0.0, 0.01, 0.3]))] = np.inf
        coincident = rng.random(n) < 0.05
        coincident[0] = False
        x[coincident] = x[np.flatnonzero(coincident) - 1]
    else:
        n = draw(st.integers(1, 12))
        x = np.array(draw(st.lists(vectors(d, st.floats(-10.0, 10.0)), min_size=n,
                                   max_size=n)))
        for i in range(1, n):  # coincident particles
            if draw(st.integers(0, 4)) == 0:
                x[i] = x[draw(st.integers(0, i - 1))]
        v = speed * np.array(draw(st.lists(vectors(d, st.floats(-1.0, 1.0)), min_size=n,
                                           max_size=n)))
        m = np.array([np.inf if draw(st.integers(0, 4)) == 0 else draw(log_uniform(-6, 6))
                      for _ in range(n)])
    scene = Scene(d, x, v, m, t0=draw(st.sampled_from([0.0, 0.0, -3.5, 1e4])))
    forces = scene.forces

    if draw(st.booleans()):
        forces.append(("Gravity", {"g": draw(vectors(d, signed(-1, 3)))}))
    if draw(st.booleans()):
        per = not large and draw(st.booleans())
        k = draw(st.lists(non_negative(-3, 4), min_size=n, max_size=n)) if per \
            else draw(non_negative(-3, 4))
        forces.append(("ViscousDrag", {"k": k}))
    if n >= 2 and draw(st.booleans()):
        if large:
            chain = np.flatnonzero(rng.random(n - 1) < 0.8)
            pairs = np.stack([chain, chain + 1], axis=1)
            ks, kd = draw(non_negative(-2, 8)), draw(non_negative(-3, 4))
            rest = draw(st.one_of(st.none(), st.just(0.0), st.floats(0.0, 10.0)))
        else:
            pairs = draw(st.lists(st.tuples(st.integers(0, n - 1), st.integers(0, n - 1)).filter(
                lambda p: p[0] != p[1]), min_size=1, max_size=2 * n))
            k = len(pairs)
            ks = draw(st.lists(non_negative(-2, 8), min_size=k, max_size=k))
            kd = draw(st.lists(non_negative(-3, 4), min_size=k, max_size=k))
            rest = draw(st.one_of(st.none(), st.lists(
                st.one_of(st.just(0.0), st.floats(0.0, 10.0)), min_size=k, max_size=k)))
        forces.append(("DampedSprings", {"pairs": np.asarray(pairs, dtype=np.int64), "ks": ks,
                                         "kd": kd, "rest": rest}))
    if draw(st.booleans()):
        # |q B| up to 1e4 (in 3-D |B| up to sqrt(3) 1e2)
        B = draw(signed(-2, 2)) if d == 2 else draw(vectors(3, signed(-2, 2)))
        per = not large and draw(st.booleans())
        q = draw(st.lists(signed(-2, 2), min_size=n, max_size=n)) if per \
            else draw(signed(-2, 2))
        forces.append(("MagneticField", {"B": B, "q": q}))
    swirls = ["Vortex"] * draw(st.integers(0, 2))
    if d == 3:
        swirls += ["Tornado"] * draw(st.integers(0, 1))
    for kind in swirls:
        on_axis = draw(st.booleans())
        center = x[draw(st.integers(0, n - 1))].copy() if on_axis \
            else np.array(draw(vectors(d, st.floats(-10.0, 10.0))))
        axis = (0.0, 0.0, draw(st.sampled_from([1.0, -1.0]))) if d == 2 \
            else draw(directions(3))
        kw: dict[str, Any] = {"center": center, "magnitude": draw(signed(-3, 3)),
                              "tightness": draw(st.one_of(st.sampled_from([0.0, 4.0]),
                                                          st.floats(0.0, 4.0))),
                              "axis": np.asarray(axis, dtype=float),
                              "core": draw(log_uniform(-3, 0))}
        if kind == "Tornado":
            kw["pull"] = draw(signed(-3, 3))
        if on_axis and d == 3:  # more particles on the axis
            for i in np.flatnonzero(rng.random(n) < 0.3):
                x[i] = center + rng.uniform(-2.0, 2.0) * kw["axis"]
        forces.append((kind, kw))
    if draw(st.integers(0, 3)) == 0:
        forces.append(("ForceField", {"fn": draw(st.sampled_from(sorted(FIELD_FUNCTIONS)))}))
    control = draw(st.booleans())
    if control:
        forces.append(("ControlForce", {}))
        scale = draw(non_negative(-1, 4))
        scene.control = scale * rng.uniform(-1.0, 1.0, size=(n, d))

    walls: list[tuple[np.ndarray, np.ndarray, dict[str, Any]]] = []

    def wall_params() -> dict[str, Any]:
        return {"restitution": draw(st.one_of(st.sampled_from([0.0, 1.0]), st.floats(0.0, 1.0))),
                "friction": draw(st.one_of(st.sampled_from([0.0, 5.0]), st.floats(0.0, 5.0))),
                "eps": draw(log_uniform(-6, -1)), "rest_speed": draw(log_uniform(-4, 0))}

    for _ in range(draw(st.integers(0, 3))):
        kw = {"point": np.array(draw(vectors(d, st.floats(-10.0, 10.0)))),
              "normal": draw(directions(d)), **wall_params()}
        scene.planes.append(("Plane", kw))
        walls.append((kw["point"], kw["normal"], kw))
    if draw(st.integers(0, 3)) == 0:
        half = draw(log_uniform(-1, 1))
        kw = {"lo": -half * np.ones(d), "hi": half * np.ones(d), **wall_params()}
        scene.planes.append(("box", kw))
        for a in range(d):
            e = np.eye(d)[a]
            walls += [(-half * e, e, kw), (half * e, -e, kw)]
    if walls:  # put particles on, sliding on, into or behind the walls
        hit_speed = draw(log_uniform(-1, 3))
        chosen = np.flatnonzero(rng.random(n) < draw(st.sampled_from([0.2, 0.6, 1.0])))
        chosen = chosen[:64]  # a large scene: a few of its particles (placing is Python)
        for i in chosen:
            point, normal, kw = walls[rng.integers(len(walls))]
            mode = ("rest", "slide", "hit", "behind")[rng.integers(4)]
            _place(rng, x, v, int(i), point, normal, kw["eps"], kw["rest_speed"], mode,
                   hit_speed)
            if control and rng.random() < 0.5:  # pushed into the wall
                scene.control[i] -= 10.0 ** rng.uniform(0, 4) * normal
    pinned = ~np.isfinite(m)
    v[pinned] *= draw(st.sampled_from([0.0, 1.0]))  # anchors, or pinned and moving
    return scene


@st.composite
def cases(draw: st.DrawFn, allow_large: bool = True,
          methods: tuple[str, ...] = DEFAULT_METHODS) -> Case:
    scene = draw(scenes(allow_large))
    method = draw(st.sampled_from(methods))
    dt = draw(log_uniform(-5, 1))
    calls = []
    for _ in range(1 if scene.large else draw(st.integers(1, 2))):
        kind = draw(st.sampled_from(["run", "step"]))
        steps = draw(st.one_of(st.integers(0, 500).map(float), st.floats(0.0, 500.0)))
        if method in sim.ADAPTIVE_METHODS:
            kwargs: dict[str, Any] = {
                "rtol": draw(log_uniform(-10, -2)), "atol": draw(log_uniform(-12, -3)),
                "max_steps": draw(st.integers(1, LARGE_RK45_MAX_STEPS if scene.large
                                              else RK45_MAX_STEPS))}
        else:
            substeps = draw(st.one_of(st.just(1), st.integers(2, 64), st.just("auto")))
            kwargs = {} if substeps == 1 else {"substeps": substeps}
        calls.append(Call(kind, steps, kwargs))
    repeat = not scene.large and draw(st.integers(0, 3)) == 0
    batch = draw(st.integers(2, 3)) if (method in FIXED_METHODS and not scene.large
                                        and draw(st.integers(0, 2)) == 0) else 0
    return Case(scene, method, dt, calls, repeat, batch)


# -- the checks ------------------------------------------------------------------------------

def assert_finite(ps: sim.ParticleSystem, what: str) -> None:
    y = ps.get_state()
    bad = np.flatnonzero(~np.isfinite(y))
    assert bad.size == 0, f"{what}: non-finite state entries at {bad[:8]} (t={ps.t})"
    assert np.abs(y).max() <= ps.max_abs, f"{what}: |state| {np.abs(y).max():g} > max_abs"
    assert math.isfinite(ps.t), f"{what}: t = {ps.t}"


def substep_count(ps: sim.ParticleSystem, method: str, dt: float,
                  substeps: int | str) -> tuple[int, str]:
    """The substeps a call will take (as ``ParticleSystem`` picks them) and the ValueError it may
    raise: "" (none), "unstable" (``"auto"`` with a method unstable at any dt) or "cap"."""
    if substeps != "auto":
        return int(substeps), ""
    bound = ps.stable_dt(method)
    if bound == 0.0:
        return 1, "unstable"
    need = dt / (0.9 * bound)
    if not math.isfinite(need):  # a bound of 5e-324: a rate beyond float64
        return 1, "cap"
    return max(1, math.ceil(need)), "cap" if need > AUTO_SUBSTEP_CAP / 2 else ""


def do_call(ps: sim.ParticleSystem, case: Case, call: Call) -> tuple[str, float]:
    """Make one call within the step budget and check its outcome; returns (outcome, t)."""
    method, dt = case.method, case.dt
    budget = LARGE_STEP_BUDGET if case.scene.large else STEP_BUDGET
    kwargs = dict(call.kwargs)
    k, refusal = substep_count(ps, method, dt, kwargs.get("substeps", 1))
    if not refusal and refuses_friction(ps, method):
        refusal = "friction"
    kind = call.kind
    if kind == "run":
        outer = call.steps
        if method not in sim.ADAPTIVE_METHODS:
            outer = min(outer, budget / k)  # below one dt when k > budget: a shortened run
        duration = outer * dt
    elif method not in sim.ADAPTIVE_METHODS and k > budget:
        kind, duration = "run", budget / k * dt  # the first `budget` substeps of the step
    else:
        duration = dt
    t0 = ps.t
    t_end = t0 + duration
    try:
        if kind == "run":
            ps.run(duration, dt, method, **kwargs)
        else:
            ps.step(dt, method, **kwargs)
    except sim.DivergenceError as err:
        assert_finite(ps, "after DivergenceError")
        tol = 1e-9 * max(1.0, abs(t0), abs(t_end))
        assert t0 - tol <= ps.t <= t_end + tol, (t0, ps.t, t_end)
        assert err.method == method
        assert isinstance(err.t, float) and math.isfinite(err.t)
        assert err.t == ps.t, (err.t, ps.t)
        assert isinstance(err.dt, float) and not math.isnan(err.dt)
        return "DivergenceError", ps.t
    except ValueError as err:
        # substeps="auto" may refuse: a method unstable at any dt, or more than the cap
        msg = str(err)
        assert refusal, f"unexpected ValueError: {msg}"
        assert refusal != "cap" or "substeps" in msg, msg
        assert refusal != "unstable" or "unstable" in msg, msg
        assert refusal != "friction" or "friction" in msg, msg
        assert ps.t == t0
        assert_finite(ps, "after a refused call")
        return "ValueError", ps.t
    assert_finite(ps, f"after {kind}")
    assert math.isclose(ps.t, t_end, rel_tol=1e-9, abs_tol=1e-15), (t0, ps.t, t_end)
    return "ok", ps.t


def check_deriv(ps: sim.ParticleSystem) -> None:
    try:
        dy = ps.deriv()
    except sim.DivergenceError:
        return
    bad = np.flatnonzero(~np.isfinite(dy))
    assert bad.size == 0, f"deriv() returned non-finite entries at {bad[:8]}"


def run_case(case: Case) -> tuple[list[tuple[str, float]], np.ndarray]:
    ps = case.scene.build()
    check_deriv(ps)
    outcomes = [do_call(ps, case, call) for call in case.calls]
    check_deriv(ps)
    return outcomes, ps.get_state()


def check_batch(case: Case) -> None:
    """``BatchSystem.advance`` on a few copies (the first the scene itself, the others with
    faster particles): every copy ends finite, a copy not flagged as diverged completed every
    step, and copy 0 moves bitwise as the scene alone does."""
    ps = case.scene.build()
    call = case.calls[0]
    k, refusal = substep_count(ps, case.method, case.dt, call.kwargs.get("substeps", 1))
    if refusal:
        k = 1
    h = case.dt / k
    nsteps = int(min(max(call.steps, 1.0) * k, STEP_BUDGET))
    batch = BatchSystem(ps, case.batch)
    if refuses_friction(ps, case.method):
        with pytest.raises(ValueError, match="friction"):
            batch.advance(h, nsteps, case.method)
        return
    batch.ctrl[:] = ps.control  # a batch starts with zero control
    for b in range(1, case.batch):
        batch.reset_copy(b, ps.x, ps.v * (1.0 + 10.0 * b) + b, ps.t)
    t0 = batch.t.copy()
    flagged = batch.advance(h, nsteps, case.method)
    assert flagged.shape == (case.batch,) and flagged.dtype == bool
    Y = batch.Y.reshape(case.batch, -1)
    for b in range(case.batch):
        what = "diverged" if flagged[b] else "not diverged"
        assert np.isfinite(Y[b]).all(), f"copy {b} ({what}) has a non-finite state"
        assert np.abs(Y[b]).max() <= ps.max_abs, f"copy {b} ({what}): |state| > max_abs"
        done = int(batch.steps_done[b])
        assert done < nsteps if flagged[b] else done == nsteps, (b, done, nsteps)
        assert math.isclose(batch.t[b], t0[b] + done * h, rel_tol=1e-12, abs_tol=1e-15)
    alone = case.scene.build()
    try:
        alone.run(nsteps * h, h, case.method)
    except sim.DivergenceError:
        assert flagged[0]
    else:
        assert not flagged[0]
    np.testing.assert_array_equal(Y[0], alone.get_state())


def check_case(case: Case) -> None:
    note(case.code())
    outcomes, state = run_case(case)
    note(f"outcomes: {outcomes}")
    if case.repeat:
        outcomes2, state2 = run_case(case)
        assert outcomes2 == outcomes
        np.testing.assert_array_equal(state2, state)
    if case.batch:
        check_batch(case)


COMMON = {"deadline": None, "suppress_health_check": [HealthCheck.too_slow,
                                                      HealthCheck.data_too_large]}


@settings(max_examples=80, **COMMON)
@given(cases())
def test_extreme_scenes_keep_the_promise(case: Case) -> None:
    check_case(case)


@pytest.mark.slow
@settings(max_examples=5_000, **COMMON)
@given(cases(methods=sim.METHODS))
def test_extreme_scenes_keep_the_promise_many(case: Case) -> None:
    check_case(case)


@pytest.mark.slow  # compiles the high-order methods for every composition the scenes draw
@settings(max_examples=200, **COMMON)
@given(cases(methods=HIGH_ORDER))
def test_extreme_scenes_keep_the_promise_high_order(case: Case) -> None:
    check_case(case)
