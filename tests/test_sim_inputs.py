"""Bad input is refused with a ValueError naming the parameter; singular configurations give
finite forces; a diverging run raises DivergenceError and keeps the last finite state."""

from __future__ import annotations

import math
import re
from collections.abc import Callable

import numpy as np
import pytest
from conftest import DIMS

import sim
from sim import validate as ck
from sim.batch import BatchSystem
from sim.reference import reference_deriv

NAN = math.nan
INF = math.inf


def two(d: int = 2) -> sim.ParticleSystem:
    x = np.zeros((2, d))
    x[1, 0] = 1.0
    return sim.ParticleSystem(x)


def _field_two_args(t, x):  # a user field with the wrong signature
    pass


def _field_bad_body(t, x, v, f):  # a user field whose body numba cannot type
    f[0, 0] += x.no_such_attribute


BAD_CONSTRUCTION: dict[str, tuple[Callable[[], object], str]] = {
    # ParticleSystem
    "x_1d": (lambda: sim.ParticleSystem([1.0, 2.0]), r"\bx\b"),
    "x_dim4": (lambda: sim.ParticleSystem(np.zeros((2, 4))), r"\bx\b"),
    "x_dim1": (lambda: sim.ParticleSystem(np.zeros((2, 1))), r"\bx\b"),
    "x_empty": (lambda: sim.ParticleSystem(np.zeros((0, 2))), r"\bx\b"),
    "x_nan": (lambda: sim.ParticleSystem([[0.0, NAN]]), r"\bx\b"),
    "x_inf": (lambda: sim.ParticleSystem([[0.0, INF]]), r"\bx\b"),
    "x_text": (lambda: sim.ParticleSystem([["a", "b"]]), r"\bx\b"),
    "v_shape": (lambda: sim.ParticleSystem(np.zeros((2, 2)), np.zeros((2, 3))), r"\bv\b"),
    "v_nan": (lambda: sim.ParticleSystem([[0.0, 0.0]], [[NAN, 0.0]]), r"\bv\b"),
    "v_inf": (lambda: sim.ParticleSystem([[0.0, 0.0]], [[-INF, 0.0]]), r"\bv\b"),
    "m_zero": (lambda: sim.ParticleSystem([[0.0, 0.0]], m=0.0), r"\bm\b"),
    "m_negative": (lambda: sim.ParticleSystem(np.zeros((2, 2)), m=[1.0, -1.0]), r"\bm\b"),
    "m_nan": (lambda: sim.ParticleSystem([[0.0, 0.0]], m=NAN), r"\bm\b"),
    "m_minus_inf": (lambda: sim.ParticleSystem([[0.0, 0.0]], m=-INF), r"\bm\b"),
    "m_shape": (lambda: sim.ParticleSystem(np.zeros((2, 2)), m=[1.0, 2.0, 3.0]), r"\bm\b"),
    # forces
    "g_nan": (lambda: sim.Gravity((0.0, NAN)), r"\bg\b"),
    "g_length": (lambda: two().add(sim.Gravity((0.0, 0.0, -1.0))), r"\bg\b"),
    "drag_negative": (lambda: sim.ViscousDrag(-0.1), r"\bk\b"),
    "drag_nan": (lambda: sim.ViscousDrag(NAN), r"\bk\b"),
    "drag_count": (lambda: two().add(sim.ViscousDrag([0.1, 0.2, 0.3])), r"\bk\b"),
    "pairs_shape": (lambda: sim.DampedSprings([0, 1]), r"\bpairs\b"),
    "pairs_float": (lambda: sim.DampedSprings([[0.0, 1.0]]), r"\bpairs\b"),
    "pairs_self": (lambda: sim.DampedSprings([[0, 1], [1, 1]]), r"\bpairs\b"),
    "pairs_range": (lambda: two().add(sim.DampedSprings([[0, 2]])), r"\bpairs\b"),
    "pairs_negative": (lambda: two().add(sim.DampedSprings([[-1, 0]])), r"\bpairs\b"),
    "ks_negative": (lambda: sim.DampedSprings([[0, 1]], ks=-1.0), r"\bks\b"),
    "ks_nan": (lambda: sim.DampedSprings([[0, 1]], ks=NAN), r"\bks\b"),
    "ks_inf": (lambda: sim.DampedSprings([[0, 1]], ks=INF), r"\bks\b"),
    "ks_count": (lambda: sim.DampedSprings([[0, 1]], ks=[1.0, 2.0]), r"\bks\b"),
    "kd_negative": (lambda: sim.DampedSprings([[0, 1]], kd=-0.5), r"\bkd\b"),
    "kd_nan": (lambda: sim.DampedSprings([[0, 1]], kd=NAN), r"\bkd\b"),
    "rest_negative": (lambda: sim.DampedSprings([[0, 1]], rest=-1.0), r"\brest\b"),
    "B_nan": (lambda: sim.MagneticField(NAN), r"\bB\b"),
    "B_shape": (lambda: sim.MagneticField((1.0, 2.0)), r"\bB\b"),
    "B_scalar_3d": (lambda: two(3).add(sim.MagneticField(1.0)), r"\bB\b"),
    "B_inplane_2d": (lambda: two().add(sim.MagneticField((1.0, 0.0, 0.0))), r"\bB\b"),
    "q_nan": (lambda: sim.MagneticField(1.0, NAN), r"\bq\b"),
    "q_count": (lambda: two().add(sim.MagneticField(1.0, [1.0, 2.0, 3.0])), r"\bq\b"),
    "vortex_center_nan": (lambda: sim.Vortex((NAN, 0.0)), r"\bcenter\b"),
    "vortex_center_length": (lambda: two().add(sim.Vortex((0.0, 0.0, 0.0))), r"\bcenter\b"),
    "vortex_magnitude_nan": (lambda: sim.Vortex((0.0, 0.0), NAN), r"\bmagnitude\b"),
    "vortex_tightness": (lambda: sim.Vortex((0.0, 0.0), 1.0, -1.0), r"\btightness\b"),
    "vortex_core_zero": (lambda: sim.Vortex((0.0, 0.0), core=0.0), r"\bcore\b"),
    "vortex_axis_zero": (lambda: sim.Vortex((0.0, 0.0, 0.0), axis=(0.0, 0.0, 0.0)), r"\baxis\b"),
    "vortex_axis_2d": (lambda: two().add(sim.Vortex((0.0, 0.0), axis=(1.0, 0.0, 0.0))),
                       r"\baxis\b"),
    "tornado_2d": (lambda: two().add(sim.Tornado((0.0, 0.0))), r"Tornado"),
    "tornado_pull_nan": (lambda: sim.Tornado((0.0, 0.0, 0.0), pull=NAN), r"\bpull\b"),
    "field_not_callable": (lambda: sim.ForceField(3.0), r"\bfn\b"),  # type: ignore[arg-type]
    "field_builtin": (lambda: sim.ForceField(print), r"\bfn\b"),  # type: ignore[arg-type]
    "field_ufunc": (lambda: sim.ForceField(np.sin), r"\bfn\b"),  # type: ignore[arg-type]
    # numba's TypingError, caught and said plainly: the signature, then the body
    "field_arity": (lambda: sim.ForceField(_field_two_args), r"\bfn\b.*_field_two_args"),
    "field_body": (lambda: sim.ForceField(_field_bad_body), r"\bfn\b.*Unknown attribute"),
    "add_junk": (lambda: two().add("gravity"), r"\badd\b"),  # type: ignore[arg-type]
    "add_0d_array": (lambda: two().add(np.array(1.0)), r"\badd\b"),  # type: ignore[arg-type]
    # planes
    "restitution_high": (lambda: sim.Plane((0.0, 0.0), (0.0, 1.0), restitution=1.5),
                         r"\brestitution\b"),
    "restitution_negative": (lambda: sim.Plane((0.0, 0.0), (0.0, 1.0), restitution=-0.1),
                             r"\brestitution\b"),
    "restitution_nan": (lambda: sim.Plane((0.0, 0.0), (0.0, 1.0), restitution=NAN),
                        r"\brestitution\b"),
    "friction_negative": (lambda: sim.Plane((0.0, 0.0), (0.0, 1.0), friction=-0.2),
                          r"\bfriction\b"),
    "friction_nan": (lambda: sim.Plane((0.0, 0.0), (0.0, 1.0), friction=NAN), r"\bfriction\b"),
    "normal_zero": (lambda: sim.Plane((0.0, 0.0), (0.0, 0.0)), r"\bnormal\b"),
    "normal_nan": (lambda: sim.Plane((0.0, 0.0), (NAN, 1.0)), r"\bnormal\b"),
    "normal_length": (lambda: sim.Plane((0.0, 0.0), (0.0, 0.0, 1.0)), r"\bnormal\b"),
    "point_nan": (lambda: sim.Plane((NAN, 0.0), (0.0, 1.0)), r"\bpoint\b"),
    "plane_dim": (lambda: two().add(sim.Plane((0.0, 0.0, 0.0), (0.0, 0.0, 1.0))), r"\bpoint\b"),
    "eps_zero": (lambda: sim.Plane((0.0, 0.0), (0.0, 1.0), eps=0.0), r"\beps\b"),
    "rest_speed_negative": (lambda: sim.Plane((0.0, 0.0), (0.0, 1.0), rest_speed=-1.0),
                            r"\brest_speed\b"),
    "box_inverted": (lambda: sim.box((0.0, 0.0), (1.0, -1.0)), r"\blo\b"),
}


@pytest.mark.parametrize("case", sorted(BAD_CONSTRUCTION))
def test_bad_construction_raises_value_error_naming_parameter_and_range(case: str) -> None:
    make, name = BAD_CONSTRUCTION[case]
    with pytest.raises(ValueError, match=name) as err:
        make()
    assert re.search(r"\bmust\b", str(err.value)), f"no allowed range in {err.value}"


@pytest.mark.parametrize(("name", "value"), [("t", NAN), ("t", INF), ("t", "1"), ("t", None),
                                           ("max_abs", None), ("max_abs", "x"),
                                           ("max_abs", 0.0), ("max_abs", NAN), ("max_abs", [1.0])])
def test_time_and_divergence_bound_are_checked_where_set(name: str, value: object) -> None:
    """``ps.t`` and ``ps.max_abs`` are public attributes: a bad value is refused when set, not
    met later by a kernel as a numba TypingError or a silent NaN time."""
    ps = two()
    before = getattr(ps, name)
    with pytest.raises(ValueError, match=rf"\b{name}\b must"):
        setattr(ps, name, value)
    assert getattr(ps, name) == before
    ps.t, ps.max_abs = 2, 1e3  # an int time is taken as a float
    ps.step(0.5, "rk4")
    assert ps.t == 2.5 and isinstance(ps.t, float) and ps.max_abs == 1e3


@pytest.mark.parametrize("dt", [0.0, -0.01, NAN, INF, -INF])
@pytest.mark.parametrize("call", ["step", "run"])
def test_bad_dt(dt: float, call: str) -> None:
    ps = two()
    y0 = ps.get_state()
    with pytest.raises(ValueError, match=r"\bdt\b"):
        if call == "step":
            ps.step(dt, "rk4")
        else:
            ps.run(1.0, dt, "rk4")
    np.testing.assert_array_equal(ps.get_state(), y0)
    assert ps.t == 0.0


@pytest.mark.parametrize("duration", [-1.0, NAN, INF])
def test_bad_duration(duration: float) -> None:
    with pytest.raises(ValueError, match=r"\bduration\b"):
        two().run(duration, 0.01, "rk4")


@pytest.mark.parametrize("call", ["step", "run"])
def test_unknown_method_lists_methods(call: str) -> None:
    ps = two()
    with pytest.raises(ValueError, match="method") as info:
        if call == "step":
            ps.step(0.01, "leapfrog")
        else:
            ps.run(0.1, 0.01, "leapfrog")
    message = str(info.value)
    assert "leapfrog" in message
    for method in sim.METHODS:
        assert method in message


@pytest.mark.parametrize("u", [[[NAN, 0.0], [0.0, 0.0]], [[0.0, INF], [0.0, 0.0]]])
def test_nan_control_refused(u: list[list[float]]) -> None:
    ps = two().add(sim.ControlForce())
    with pytest.raises(ValueError, match="control"):
        ps.set_control(u)
    np.testing.assert_array_equal(ps.control, 0.0)


def test_control_shape_refused() -> None:
    with pytest.raises(ValueError, match="control"):
        two().set_control(np.zeros((3, 2)))


@pytest.mark.parametrize("y", [np.zeros(7), np.full(8, NAN), np.r_[np.zeros(7), INF]])
def test_bad_state_refused(y: np.ndarray) -> None:
    ps = two()
    y0 = ps.get_state()
    with pytest.raises(ValueError, match=r"\by\b"):
        ps.set_state(y)
    with pytest.raises(ValueError, match=r"\by\b"):
        ps.deriv(y)
    np.testing.assert_array_equal(ps.get_state(), y0)


def test_bad_position_assignment_refused() -> None:
    ps = two()
    with pytest.raises(ValueError, match=r"\bx\b"):
        ps.x = [[0.0, NAN], [1.0, 0.0]]
    with pytest.raises(ValueError, match=r"\bv\b"):
        ps.v = np.zeros((3, 2))
    with pytest.raises(ValueError):
        ps.x[0, 0] = 5.0  # the views are read-only


# -- singular configurations ----------------------------------------------------------------

@pytest.mark.parametrize("d", DIMS)
@pytest.mark.parametrize("rest", [0.0, 1.0])
def test_coincident_spring_ends_give_finite_force(d: int, rest: float) -> None:
    x = np.ones((2, d))
    v = np.zeros((2, d))
    v[0, 0] = 1.0
    ps = sim.ParticleSystem(x, v).add(sim.DampedSprings([[0, 1]], ks=10.0, kd=2.0, rest=rest))
    dy = ps.deriv()
    assert np.isfinite(dy).all()
    np.testing.assert_array_equal(dy.reshape(2, 2, d)[:, 1], 0.0)  # direction undefined: 0
    for method in sim.METHODS:
        ps.set_state(np.r_[x[0], v[0], x[1], v[1]], t=0.0)
        ps.run(0.1, 0.01, method)
        assert np.isfinite(ps.get_state()).all()


@pytest.mark.parametrize("d", DIMS)
def test_particle_on_vortex_axis_gets_finite_force(d: int) -> None:
    centre = np.full(d, 0.5)
    ps = sim.ParticleSystem([centre, centre + 0.3])
    ps.add(sim.Vortex(centre, 2.0, 2.0, core=0.05))
    if d == 3:
        ps.add(sim.Tornado(centre, 1.0, -1.0, 1.0, core=0.05))
    dy = ps.deriv()
    assert np.isfinite(dy).all()
    np.testing.assert_allclose(dy, reference_deriv(ps), rtol=1e-12, atol=1e-12)
    acc = dy.reshape(2, 2, d)[0, 1]
    # on the axis there is no swirl; only the tornado's finite pull |pull| / core along the axis
    expect = np.zeros(d)
    if d == 3:
        expect[2] = -1.0 / 0.05
    np.testing.assert_allclose(acc, expect, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("core, tightness", [(1e-200, 1.0), (1e-3, 120.0)])
def test_vortex_axis_finite_for_small_core_or_steep_falloff(core: float, tightness: float
                                                            ) -> None:
    """Valid parameters (core > 0, tightness >= 0): on the axis the swirl is zero, but the kernel
    computes magnitude / R_c^(tightness+1) first, and R_c^(tightness+1) = core^(tightness+1)
    underflows to 0 (1e-400, 1e-363): a ZeroDivisionError (or inf * 0 = NaN) instead of 0."""
    ps = sim.ParticleSystem([[0.0, 0.0], [0.2, 0.0]])
    ps.add(sim.Vortex((0.0, 0.0), 1.0, tightness, core=core))
    dy = ps.deriv()
    assert np.isfinite(dy).all()
    np.testing.assert_array_equal(dy[:4], 0.0)


@pytest.mark.parametrize("kind", ["vortex", "tornado"])
def test_3d_vortex_axis_finite_for_a_core_whose_square_underflows(kind: str) -> None:
    """core = 1e-200 is valid, but core^2 underflows to 0, and R_c = sqrt(0 + 0) gave a pull
    of pull / 0: on the axis the swirl is 0 and the pull must stay pull / core."""
    ps = sim.ParticleSystem([[0.0, 0.0, 1.0], [0.2, 0.0, 0.0]])
    axis = (0.0, 0.0, 1.0)
    if kind == "vortex":
        ps.add(sim.Vortex((0.0, 0.0, 0.0), 1.0, 1.0, axis=axis, core=1e-200))
    else:
        ps.add(sim.Tornado((0.0, 0.0, 0.0), 1.0, pull=-1e-150, axis=axis, core=1e-200))
    acc = ps.deriv().reshape(2, 2, 3)[0, 1]
    want = [0.0, 0.0, 0.0 if kind == "vortex" else -1e50]
    np.testing.assert_allclose(acc, want, rtol=1e-12, atol=0.0)


def test_a_force_that_overflows_raises_instead_of_returning_nan() -> None:
    """A valid but steep vortex (tightness 120) near its axis: magnitude / R_c^121 with
    R_c ~ 1.4e-3 is beyond float64. deriv and run say so; the state stays the last finite."""
    ps = sim.ParticleSystem([[1e-3, 0.0], [0.5, 0.0]])
    ps.add(sim.Vortex((0.0, 0.0), 1.0, 120.0, core=1e-3))
    with pytest.raises(sim.DivergenceError, match="not finite"):
        ps.deriv()
    y0 = ps.get_state()
    with pytest.raises(sim.DivergenceError):
        ps.run(0.01, 1e-3, "rk4")
    np.testing.assert_array_equal(ps.get_state(), y0)
    with pytest.raises(sim.DivergenceError, match="implicit_euler takes only springs") as err:
        ps.run(0.01, 1e-3, "implicit_euler")  # its hint does not suggest implicit_euler again
    assert "method='implicit_euler'" not in str(err.value).split("state. ")[-1]
    np.testing.assert_array_equal(ps.get_state(), y0)


# -- divergence -----------------------------------------------------------------------------

def stiff_pair() -> sim.ParticleSystem:
    ps = sim.ParticleSystem([[0.0, 0.0], [1.1, 0.0]])
    return ps.add(sim.DampedSprings([[0, 1]], ks=1e8, rest=1.0))


def test_divergence_raises_with_t_method_dt_and_keeps_last_finite_state() -> None:
    # euler on w = sqrt(2e8) ~ 1.4e4 with dt = 0.1: the amplitude grows ~ w dt = 1400x per step
    ps = stiff_pair()
    with pytest.raises(sim.DivergenceError) as info:
        ps.run(10.0, 0.1, "euler")
    err = info.value
    assert isinstance(err, FloatingPointError)
    assert err.method == "euler"
    assert err.dt == pytest.approx(0.1)
    assert err.t == pytest.approx(ps.t)
    message = str(err)
    assert re.search(r"\bt\s*=\s*" + re.escape(f"{err.t:g}"), message), message
    assert "euler" in message
    assert re.search(r"\bdt\s*=\s*0\.1\b", message), message
    # replay step by step: the system is left at the last state before the bad step
    replay = stiff_pair()
    states = [replay.get_state()]
    while True:
        try:
            replay.step(0.1, "euler")
        except sim.DivergenceError:
            break
        states.append(replay.get_state())
        assert len(states) < 100
    assert np.isfinite(states[-1]).all()
    np.testing.assert_array_equal(ps.get_state(), states[-1])
    assert ps.t == pytest.approx(0.1 * (len(states) - 1))
    assert err.t == pytest.approx(replay.t)
    # and that state really is the last finite one: one more Euler step (computed with the
    # reference derivative) leaves the finite range the system accepts
    y = states[-1]
    nxt = y + 0.1 * reference_deriv(ps, y)
    assert not (np.abs(nxt) <= ps.max_abs).all()


def test_divergence_in_step_leaves_state_and_time() -> None:
    ps = stiff_pair()
    ps.run(0.2, 0.1, "euler")  # still finite
    y, t = ps.get_state(), ps.t
    with pytest.raises(sim.DivergenceError):
        ps.step(0.1, "euler")
    np.testing.assert_array_equal(ps.get_state(), y)
    assert ps.t == t
    with pytest.raises(sim.DivergenceError):  # and it keeps refusing, without NaN
        ps.step(0.1, "euler")
    assert np.isfinite(ps.get_state()).all()


@pytest.mark.parametrize("dt", [np.float64(0.25), np.float32(0.25), np.int64(1)])
def test_numpy_scalar_dt_accepted(dt: np.generic) -> None:
    """dt computed with NumPy (a float32 or integer scalar) is a valid finite positive step and
    must act like the equal Python float, not be refused as "not a finite number > 0"."""
    ps = sim.ParticleSystem([[0.0, 1.0]], [[1.0, 0.0]]).add(sim.Gravity((0.0, -1.0)))
    ps.step(dt, "rk4")
    ps.run(2 * float(dt), dt, "rk4")
    ref = sim.ParticleSystem([[0.0, 1.0]], [[1.0, 0.0]]).add(sim.Gravity((0.0, -1.0)))
    ref.step(float(dt), "rk4")
    ref.run(2 * float(dt), float(dt), "rk4")
    np.testing.assert_array_equal(ps.get_state(), ref.get_state())
    assert ps.t == ref.t


@pytest.mark.parametrize("method", sim.METHODS)
def test_run_ends_exactly_at_duration(method: str) -> None:
    """run() shortens the last step so it ends exactly at t + duration."""
    ps = sim.ParticleSystem([[0.0, 0.0]], [[1.0, 2.0]])  # free flight: x = v t for any method
    ps.run(0.95, 0.1, method)
    assert ps.t == 0.95
    np.testing.assert_allclose(ps.x[0], [0.95, 1.9], rtol=1e-12)
    ps.run(1.05, 0.1, method)
    assert ps.t == pytest.approx(2.0, abs=1e-15)
    np.testing.assert_allclose(ps.x[0], [2.0, 4.0], rtol=1e-12)
    ps.run(0.0, 0.1, method)  # a zero-length run does nothing
    np.testing.assert_allclose(ps.x[0], [2.0, 4.0], rtol=1e-12)


def test_rest_none_springs_take_each_systems_lengths() -> None:
    """One DampedSprings(rest=None) added to two systems keeps each system's own lengths."""
    springs = sim.DampedSprings([(0, 1)], ks=10.0)
    a = sim.ParticleSystem([[0.0, 0.0], [1.0, 0.0]]).add(springs)
    b = sim.ParticleSystem([[0.0, 0.0], [2.0, 0.0]]).add(springs)
    assert springs.rest is None
    np.testing.assert_array_equal(a.forces[0].rest, [1.0])  # type: ignore[attr-defined]
    np.testing.assert_array_equal(b.forces[0].rest, [2.0])  # type: ignore[attr-defined]
    np.testing.assert_array_equal(b.deriv(), 0.0)  # at rest: no force in either
    np.testing.assert_array_equal(a.deriv(), 0.0)


# -- ragged index arguments, per-copy fields, end times, sizes (the fuzz report) -------------

RAGGED = [[0], [0, 1]]  # NumPy cannot make an array of it ("inhomogeneous shape")


def scene() -> sim.ParticleSystem:
    """Two particles in 3-D with a spring, a vortex, a field, drag and a plane: every
    parameter a ``set_*`` method changes."""
    ps = sim.ParticleSystem([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
    return ps.add(sim.DampedSprings([[0, 1]], ks=10.0), sim.Vortex((0.0, 0.0, 0.0)),
                  sim.MagneticField((0.0, 0.0, 1.0)), sim.ViscousDrag(0.1),
                  sim.Plane((0.0, 0.0, -1.0), (0.0, 0.0, 1.0)))


def batch_of(ps: sim.ParticleSystem, num: int = 3) -> BatchSystem:
    return BatchSystem(ps, num)


RAGGED_INDEX_CALLS: dict[str, tuple[Callable[[sim.ParticleSystem, BatchSystem], object], str]] = {
    "system_set_mass": (lambda ps, b: ps.set_mass(RAGGED, 1.0), "indices"),
    "system_set_particles": (lambda ps, b: ps.set_particles(RAGGED, np.zeros((2, 3))),
                             "indices"),
    "system_set_springs": (lambda ps, b: ps.set_springs(RAGGED, ks=1.0), "indices"),
    "system_set_planes": (lambda ps, b: ps.set_planes(RAGGED, friction=0.1), "indices"),
    "springs_pairs": (lambda ps, b: sim.DampedSprings(RAGGED), "pairs"),
    "batch_set_mass_b": (lambda ps, b: b.set_mass(RAGGED, 0, 1.0), "b"),
    "batch_set_mass_indices": (lambda ps, b: b.set_mass(0, RAGGED, 1.0), "indices"),
    "batch_set_particles_b": (lambda ps, b: b.set_particles(RAGGED, 0, np.zeros((1, 3))), "b"),
    "batch_set_particles_indices": (lambda ps, b: b.set_particles(0, RAGGED, np.zeros((2, 3))),
                                    "indices"),
    "batch_set_springs_b": (lambda ps, b: b.set_springs(RAGGED, ks=1.0), "b"),
    "batch_set_springs_b_indices": (lambda ps, b: b.set_springs(RAGGED, 0, ks=1.0), "b"),
    "batch_set_springs_indices": (lambda ps, b: b.set_springs(0, RAGGED, ks=1.0), "indices"),
    "batch_set_vortex_b": (lambda ps, b: b.set_vortex(RAGGED, 0, magnitude=1.0), "b"),
    "batch_set_planes_b": (lambda ps, b: b.set_planes(RAGGED, friction=0.1), "b"),
    "batch_set_planes_indices": (lambda ps, b: b.set_planes(0, RAGGED, friction=0.1),
                                 "indices"),
    "batch_set_drag_b": (lambda ps, b: b.set_drag(RAGGED, 0.1), "b"),
    "batch_set_magnetic_field_b": (lambda ps, b: b.set_magnetic_field(RAGGED, (0.0, 0.0, 1.0)),
                                   "b"),
}


@pytest.mark.parametrize("case", sorted(RAGGED_INDEX_CALLS))
def test_ragged_index_arguments_are_refused_naming_the_argument(case: str) -> None:
    """A ragged index list gave NumPy's "inhomogeneous shape" error, which names no argument."""
    call, name = RAGGED_INDEX_CALLS[case]
    ps = scene()
    batch = batch_of(scene())
    before = ps.get_state(), ps.deriv(), batch.Y.copy(), batch.pp.copy(), batch.sp_par.copy()
    with pytest.raises(ValueError, match=rf"^{name} must be an array of integer indices "
                                         rf"of shape \(any,( 2)?\), got \[\[0\], \[0, 1\]\]$"):
        call(ps, batch)
    after = ps.get_state(), ps.deriv(), batch.Y, batch.pp, batch.sp_par
    assert all(np.array_equal(x, y) for x, y in zip(before, after, strict=True))


@pytest.mark.parametrize("key, value", [("axis", [[0.0, 0.0, 1.0], [0.0, 1.0]]),
                                        ("tightness", [[1.0], [1.0, 2.0]]),
                                        ("core", [0.1, [0.2]])])
def test_ragged_per_copy_vortex_values_are_refused_naming_the_parameter(key: str,
                                                                        value: object) -> None:
    batch = batch_of(scene())
    vort = batch.vort.copy()
    with pytest.raises(ValueError, match=rf"^{key} must be an array of real numbers"):
        batch.set_vortex([0, 1], 0, **{key: value})
    np.testing.assert_array_equal(batch.vort, vort)


def test_one_index_is_still_taken_as_a_scalar_or_a_numpy_integer() -> None:
    """The index checks took one index as a list of one (``np.atleast_1d``) and still do."""
    ps, batch = scene(), batch_of(scene())
    for index in (1, np.int64(1), np.array(1), [1], np.array([1])):
        ps.set_mass(index, 2.0)
        batch.set_mass(index, index, 3.0)
        batch.set_drag(index, 0.5)
    assert ps.m.tolist() == [1.0, 2.0]
    assert batch.m.tolist() == [[1.0, 1.0], [1.0, 3.0], [1.0, 1.0]]
    with pytest.raises(ValueError, match=r"indices\[0\] = 2 is out of range"):
        ps.set_mass(2, 1.0)
    with pytest.raises(ValueError, match=r"b\[0\] = -1 is out of range"):
        batch.set_drag(-1, 0.5)


@pytest.mark.parametrize("d, B, shape", [
    (3, [[0.0, 1.0], [0.0, 1.0]], r"\(2, 2\)"),  # (k, 2) in 3-D: NumPy's broadcasting error
    (3, np.zeros((2, 3, 1)), r"\(2, 3, 1\)"),
    (3, np.zeros((3, 3)), r"\(3, 3\)"),  # one per copy, but 3 copies for 2
    (2, np.zeros((2, 3)), r"\(2, 3\)"),  # 2-D takes the out-of-plane scalar
    (2, np.zeros(3), r"\(3,\)"),
])
def test_batch_magnetic_field_per_copy_shape_is_checked(d: int, B: object, shape: str) -> None:
    x = np.zeros((1, d))
    batch = BatchSystem(sim.ParticleSystem(x).add(sim.MagneticField(1.0 if d == 2 else
                                                                    (0.0, 0.0, 1.0))), 3)
    pp = batch.pp.copy()
    one = r"\(2,\)" if d == 2 else r"\(2, 3\)"
    with pytest.raises(ValueError, match=rf"B must be one field for every copy or one per copy: "
                                         rf"in {d}-D .* shape {one} with one per copy; got shape "
                                         rf"{shape}"):
        batch.set_magnetic_field([0, 1], B)
    np.testing.assert_array_equal(batch.pp, pp)
    good = [1.0, -1.0] if d == 2 else [[0.0, 0.0, 1.0], [0.5, 0.0, 0.0]]
    batch.set_magnetic_field([0, 1], good)  # the right shape is still taken
    assert not np.array_equal(batch.pp, pp)


@pytest.mark.parametrize("method", ["euler", "rk4", "rk45", "dop853"])
@pytest.mark.parametrize("call", ["step", "run"])
def test_an_advance_whose_end_time_overflows_is_refused(call: str, method: str) -> None:
    """t + dt beyond float64: the time became inf silently (rk45: a misleading stiffness
    error)."""
    ps = sim.ParticleSystem([[0.5, 0.0]], t=1e308)  # at rest: a step of 1e307 s stays finite
    y = ps.get_state()
    name = "dt" if call == "step" else "duration"
    with pytest.raises(ValueError, match=rf"^{name} must be at most 7\.97693e\+307 s from "
                                         rf"t = 1e\+308 s, so that the end time t \+ {name} "
                                         rf"stays finite in float64; got {name} = 1e\+308 s$"):
        if call == "step":
            ps.step(1e308, method)
        else:
            ps.run(1e308, 1e308, method)
    assert ps.t == 1e308
    np.testing.assert_array_equal(ps.get_state(), y)
    ps.step(1e307, method)  # an end time within float64 is taken
    assert ps.t == 1e308 + 1e307


@pytest.mark.parametrize("t0, dt, nsteps", [
    (1e308, 1e308, 1),
    (0.0, 1e300, 10**10),  # dt * nsteps itself overflows
    (1.7976931348623157e308, 1e292, 1),  # just above the span no finite time can overflow
])
def test_a_batch_advance_whose_end_time_overflows_is_refused(t0: float, dt: float,
                                                             nsteps: int) -> None:
    batch = BatchSystem(sim.ParticleSystem([[0.0, 0.0]]), 2)
    batch.reset_copy(0, [[0.0, 0.0]], [[1.0, 0.0]], t0)
    Y, t = batch.Y.copy(), batch.t.copy()
    with pytest.raises(ValueError, match=r"^dt \* nsteps must be at most .* so that the end "
                                         r"time t \+ dt \* nsteps stays finite in float64"):
        batch.advance(dt, nsteps, "euler")
    np.testing.assert_array_equal(batch.Y, Y)
    np.testing.assert_array_equal(batch.t, t)
    batch.advance(1e-3, 2, "euler")  # a span far below the largest float: any time takes it
    assert batch.t[1] == 2e-3 and batch.t[0] == t0 + 2e-3


@pytest.mark.parametrize("method", sim.ADAPTIVE_METHODS)
@pytest.mark.parametrize("call, t, name, got", [
    ("step", 0.0, "dt", "1e-300"),
    ("run_dt", 0.0, "dt", "1e-300"),
    ("run_duration", 0.0, "duration", "1e-300"),
    ("step", 1e10, "dt", "1e-05"),  # the least step grows with |t|: 1e-4 s at t = 1e10 s
])
def test_an_adaptive_step_below_round_off_names_the_argument(method: str, call: str, t: float,
                                                             name: str, got: str) -> None:
    """A tiny but valid dt on a force-free scene: rk45 stopped at once with "the scene is too
    stiff for an explicit method", blaming the scene for the argument."""
    ps = sim.ParticleSystem([[0.0, 0.0]], [[1.0, 0.0]], t=t)
    least = re.escape(f"{1e-14 * max(1.0, t):.3g}")
    with pytest.raises(ValueError, match=rf"^{name} must be more than {least} s for "
                                         rf"method='{method}' .* got {name} = {got} s"):
        if call == "step":
            ps.step(float(got), method)
        elif call == "run_dt":
            ps.run(1.0, float(got), method)
        else:
            ps.run(float(got), 1e-3, method)
    assert ps.t == t
    ps.step(float(got), "rk4")  # the fixed-step methods take it
    ps.step(1e-3, method)  # and a step above the least is taken
    assert ps.x[0, 0] == pytest.approx(1e-3 + float(got), rel=1e-2)  # (t's round-off)


@pytest.mark.parametrize("num", [10**400, 2**62, ck.MAX_COPIES + 1])
def test_batch_copies_beyond_the_cap_are_refused_naming_num(num: int) -> None:
    """10**400 gave an OverflowError, 2**62 NumPy's "array is too big"."""
    with pytest.raises(ValueError, match=r"^num must be an integer in \[1, 2\*\*31\], got "):
        BatchSystem(sim.ParticleSystem([[0.0, 0.0]]), num)


def test_batch_copies_that_do_not_fit_in_memory_name_num(monkeypatch: pytest.MonkeyPatch
                                                         ) -> None:
    """Below the cap, copies that memory cannot hold raise MemoryError naming num (NumPy's
    own names only bytes and a shape). Allocation is faked: a real one would take 100 GB."""
    import sim.batch as sb

    def no_memory(shape: object, *args: object, **kwargs: object) -> np.ndarray:
        raise MemoryError("Unable to allocate 64.0 GiB for an array")

    template = sim.ParticleSystem([[0.0, 0.0]])
    template.packed()
    monkeypatch.setattr(sb.aligned, "empty", no_memory)
    monkeypatch.setattr(sb.aligned, "zeros", no_memory)
    with pytest.raises(MemoryError, match=r"^num = 2147483648 copies of this 1-particle scene "
                                          r"need about [0-9.]+ GiB, more than can be allocated"):
        BatchSystem(template, ck.MAX_COPIES)


def test_substeps_of_an_array_are_refused_naming_substeps() -> None:
    """``substeps == 1`` on an array raised NumPy's "truth value ... is ambiguous"."""
    ps = two()
    for method in ("rk4", "rk45"):
        with pytest.raises(ValueError, match=r"\bsubsteps\b"):
            ps.step(1e-3, method, substeps=np.array([1.0, 2.0]))
    assert ps.t == 0.0


@pytest.mark.parametrize("fn", [sim.kinetic_energy, sim.potential_energy, sim.total_energy,
                                sim.momentum])
@pytest.mark.parametrize("value", [None, "x", 3.0, "batch"])
def test_energy_helpers_take_only_a_particle_system(fn: Callable, value: object) -> None:
    """None and "x" gave an AttributeError; a BatchSystem gave the summed momentum of all its
    copies (or an AttributeError), silently, as if it were one system."""
    if value == "batch":
        value = batch_of(two(), 2)
        pattern = r"^ps must be a sim\.ParticleSystem, got a BatchSystem"
    else:
        pattern = rf"^ps must be a sim\.ParticleSystem, got {re.escape(repr(value))}$"
    with pytest.raises(ValueError, match=pattern):
        fn(value)
    ps = sim.ParticleSystem([[0.0, 0.0]], [[3.0, 4.0]], m=2.0)
    assert sim.kinetic_energy(ps) == 25.0 and sim.momentum(ps).tolist() == [6.0, 8.0]


@pytest.mark.parametrize("value", [None, "x", np.zeros((1, 2))])
def test_batch_over_takes_only_a_particle_system(value: object) -> None:
    with pytest.raises(ValueError, match=r"^ps must be a sim\.ParticleSystem, got "):
        BatchSystem.over(value)  # type: ignore[arg-type]
