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
