"""The simulator's edges: inputs are copied where they are taken, every bad argument is a
ValueError naming the parameter and its range, no internal exception (numba ``TypingError``,
``OverflowError``) and no crash reaches a user, and a user field that raises stops the run with
``sim.ForceFieldError`` instead of carrying on with a wrong force."""

from __future__ import annotations

import math
import re
from collections.abc import Callable

import numpy as np
import pytest
from conftest import swept

import sim
from sim.batch import BatchSystem
from sim.system import MAX_AUTO_SUBSTEPS, MIN_MASS


def pair(d: int = 2) -> sim.ParticleSystem:
    """A pinned anchor at the origin and a free 1 kg particle 1 m away along x."""
    x = np.zeros((2, d))
    x[1, 0] = 1.0
    return sim.ParticleSystem(x, m=[np.inf, 1.0])


# -- inputs are copied (or frozen) where they are taken ---------------------------------------
def test_spring_pairs_are_copied_so_a_changed_caller_array_changes_nothing() -> None:
    pairs = np.array([[0, 1]])
    ps = pair().add(sim.DampedSprings(pairs, ks=10.0, rest=0.5))
    ref = pair().add(sim.DampedSprings([[0, 1]], ks=10.0, rest=0.5))
    pairs[0, 1] = 10_000_000  # was packed unchecked at the first step: a segfault
    ps.run(0.1, 1e-3)
    ref.run(0.1, 1e-3)
    np.testing.assert_array_equal(ps.get_state(), ref.get_state())
    assert ps.x[1, 0] < 1.0  # the spring pulled


def test_spring_pairs_rewired_to_a_valid_index_change_nothing() -> None:
    pairs = np.array([[0, 1]])
    x = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
    ps = sim.ParticleSystem(x).add(sim.DampedSprings(pairs, ks=10.0, rest=0.5))
    pairs[0, 1] = 2
    ps.run(0.1, 1e-3)
    assert ps.x[2].tolist() == [0.0, 1.0]  # not joined to particle 2
    assert ps.x[1, 0] < 1.0


@pytest.mark.parametrize("make, attr", [
    (lambda: sim.DampedSprings([[0, 1]], ks=[1.0], kd=0.1, rest=1.0), "pairs"),
    (lambda: sim.DampedSprings([[0, 1]], ks=[1.0], kd=0.1, rest=1.0), "ks"),
    (lambda: sim.DampedSprings([[0, 1]], ks=[1.0], kd=0.1, rest=1.0), "rest"),
    (lambda: sim.Gravity((0.0, -9.81)), "g"),
    (lambda: sim.ViscousDrag([0.1, 0.2]), "k"),
    (lambda: sim.MagneticField(1.0, [1.0, 2.0]), "q"),
    (lambda: sim.Vortex((0.0, 0.0)), "center"),
    (lambda: sim.Plane((0.0, 0.0), (0.0, 1.0)), "normal"),
])
def test_a_force_or_plane_keeps_read_only_copies(make: Callable[[], object], attr: str) -> None:
    arr = getattr(make(), attr)
    with pytest.raises(ValueError, match="read-only"):
        arr[0] = 5


def test_every_array_argument_is_copied() -> None:
    g = np.array([0.0, -9.81])
    x = np.array([[0.0, 1.0]])
    k = np.array([0.5])
    ps = sim.ParticleSystem(x).add(sim.Gravity(g), sim.ViscousDrag(k))
    ref = sim.ParticleSystem([[0.0, 1.0]]).add(sim.Gravity((0.0, -9.81)), sim.ViscousDrag(0.5))
    g[1], x[0, 1], k[0] = 100.0, 7.0, 9.0
    ps.run(0.5, 1e-3)
    ref.run(0.5, 1e-3)
    np.testing.assert_array_equal(ps.get_state(), ref.get_state())


def test_empty_spring_list_is_taken() -> None:
    springs = sim.DampedSprings([])
    assert springs.pairs.shape == (0, 2)
    ps = pair().add(springs, sim.Gravity((0.0, -1.0)))
    ps.run(1.0, 1e-2)
    assert ps.x[1, 1] == pytest.approx(-0.5)  # free fall, x = -g t^2 / 2


# -- normals and axes of any finite, non-zero length ------------------------------------------
@pytest.mark.parametrize("scale", [1e-200, 1e-5, 1.0, 1e200, 1.7e308])
def test_plane_normal_of_any_length_makes_a_working_floor(scale: float) -> None:
    floor = sim.Plane((0.0, 0.0), (0.0, scale), restitution=1.0)
    np.testing.assert_array_equal(floor.normal, [0.0, 1.0])
    ps = sim.ParticleSystem([[0.0, 0.5]], [[0.0, -1.0]]).add(floor)
    ps.run(1.0, 1e-3)
    assert ps.x[0, 1] > 0.0 and ps.v[0, 1] == pytest.approx(1.0)  # bounced off it


@pytest.mark.parametrize("scale", [1e-200, 1.0, 1e200])
def test_vortex_axis_of_any_length_gives_the_unit_axis_force(scale: float) -> None:
    axis = np.array([0.0, 1.0, 1.0])
    ref = sim.ParticleSystem([[1.0, 0.0, 0.0]]).add(sim.Vortex((0, 0, 0), 2.0, axis=axis))
    ps = sim.ParticleSystem([[1.0, 0.0, 0.0]]).add(sim.Vortex((0, 0, 0), 2.0, axis=axis * scale))
    f = ps.deriv()[3:]
    assert np.linalg.norm(f) > 0.5
    np.testing.assert_allclose(f, ref.deriv()[3:], rtol=1e-15, atol=0.0)


@pytest.mark.parametrize("make", [
    lambda: sim.Plane((0.0, 0.0), (0.0, 0.0)),
    lambda: sim.Vortex((0.0, 0.0, 0.0), axis=(0.0, 0.0, 0.0)),
])
def test_zero_normal_or_axis_is_refused(make: Callable[[], object]) -> None:
    with pytest.raises(ValueError, match=r"(normal|axis) must be a non-zero vector"):
        make()


# -- types: real numbers only -----------------------------------------------------------------
Z = np.zeros((1, 2), dtype=complex)
BAD_TYPES: dict[str, tuple[Callable[[], object], str]] = {
    "x_complex_numpy": (lambda: sim.ParticleSystem(Z), r"\bx\b.*real.*complex"),
    "x_complex_list": (lambda: sim.ParticleSystem([[1 + 1j, 0.0]]), r"\bx\b.*real"),
    "x_strings": (lambda: sim.ParticleSystem([["1", "2"]]), r"\bx\b.*real.*strings"),
    "x_bools": (lambda: sim.ParticleSystem([[True, False]]), r"\bx\b.*real.*booleans"),
    "x_none": (lambda: sim.ParticleSystem([[None, 1.0]]), r"\bx\b.*real"),
    "v_complex": (lambda: sim.ParticleSystem([[0.0, 0.0]], Z), r"\bv\b.*real"),
    "m_true": (lambda: sim.ParticleSystem([[0.0, 0.0]], m=True), r"\bm\b.*real"),
    "m_string": (lambda: sim.ParticleSystem([[0.0, 0.0]], m="2"), r"\bm\b.*real"),
    "t_string": (lambda: sim.ParticleSystem([[0.0, 0.0]], t="1"), r"\bt\b.*real"),
    "t_bool": (lambda: sim.ParticleSystem([[0.0, 0.0]], t=True), r"\bt\b.*real"),
    "g_complex": (lambda: sim.Gravity(np.array([0.0, -9.8 + 1j])), r"\bg\b.*real"),
    "g_bool_among_floats": (lambda: sim.Gravity((True, 0.0)), r"\bg\b.*real"),
    "m_bool_among_floats": (lambda: sim.ParticleSystem(np.zeros((2, 2)), m=[1.0, False]),
                            r"\bm\b.*real"),
    "set_state_shape": (lambda: pair().set_state(np.zeros(7)), r"y must have shape \(8,\)"),
    "drag_bool": (lambda: sim.ViscousDrag(True), r"\bk\b.*real"),
    "ks_string": (lambda: sim.DampedSprings([[0, 1]], ks="10"), r"\bks\b.*real"),
    "pairs_bool": (lambda: sim.DampedSprings([[True, False]]), r"\bpairs\b.*integer"),
    "B_complex": (lambda: sim.MagneticField(1j), r"\bB\b.*real"),
    "magnitude_string": (lambda: sim.Vortex((0.0, 0.0), "1"), r"\bmagnitude\b.*real"),
    "core_bool": (lambda: sim.Vortex((0.0, 0.0), core=True), r"\bcore\b.*real"),
    "restitution_bool": (lambda: sim.Plane((0, 0), (0, 1), restitution=True),
                         r"\brestitution\b.*real"),
    "normal_complex": (lambda: sim.Plane((0, 0), (0, 1j)), r"\bnormal\b.*real"),
    "set_state_complex": (lambda: pair().set_state(np.zeros(8, dtype=complex)), r"\by\b.*real"),
    "set_control_complex": (lambda: pair().set_control(np.zeros((2, 2), dtype=complex)),
                            r"\bcontrol\b.*real"),
    "set_control_strings": (lambda: pair().set_control([["1", "0"], ["0", "0"]]),
                            r"\bcontrol\b.*real"),
    "x_setter_complex": (lambda: setattr(pair(), "x", np.zeros((2, 2), dtype=complex)),
                         r"\bx\b.*real"),
    "dt_bool": (lambda: pair().step(True), r"\bdt\b"),
    "dt_string": (lambda: pair().step("0.01"), r"\bdt\b"),
    "dt_complex": (lambda: pair().step(0.01j), r"\bdt\b"),
    "duration_string": (lambda: pair().run("1", 0.01), r"\bduration\b"),
    "substeps_bool": (lambda: pair().step(0.01, substeps=True), r"\bsubsteps\b"),
    "substeps_float": (lambda: pair().step(0.01, substeps=2.0), r"\bsubsteps\b"),
    "substeps_other_string": (lambda: pair().step(0.01, substeps="many"), r"\bsubsteps\b"),
    "method_not_string": (lambda: pair().step(0.01, method=4), r"\bmethod\b"),
}


@pytest.mark.parametrize("case", sorted(BAD_TYPES))
def test_non_real_values_are_refused(case: str) -> None:
    make, pattern = BAD_TYPES[case]
    with pytest.raises(ValueError, match=pattern):
        make()


def test_complex_input_raises_instead_of_warning() -> None:
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")  # NumPy's ComplexWarning would make this an error too
        with pytest.raises(ValueError, match="complex"):
            sim.ParticleSystem(np.array([[1.0 + 0j, 2.0]]))


# -- internal exceptions never leak; step counts have a documented limit ----------------------
LEAKS: dict[str, tuple[Callable[[sim.ParticleSystem], object], str]] = {
    "run_duration_1e300": (lambda ps: ps.run(1e300, 1e-3), r"duration / dt.*2\*\*53"),
    "run_dt_denormal": (lambda ps: ps.run(1.0, 1e-320), r"duration / dt.*2\*\*53"),
    "run_duration_huge_int": (lambda ps: ps.run(10**400, 1e-3), r"\bduration\b"),
    "step_dt_huge_int": (lambda ps: ps.step(10**400), r"\bdt\b"),
    "substeps_1e20": (lambda ps: ps.step(0.01, substeps=10**20), r"substeps.*\[1, 2\*\*53\]"),
    "substeps_run_1e20": (lambda ps: ps.run(0.1, 0.01, substeps=10**20),
                          r"substeps.*\[1, 2\*\*53\]"),
    "max_steps_2_70": (lambda ps: ps.run(0.1, 1e-3, "rk45", max_steps=2**70),
                       r"max_steps.*\[1, 2\*\*53\]"),
    "max_steps_float": (lambda ps: ps.run(0.1, 1e-3, "rk45", max_steps=10.0), r"max_steps"),
}


@pytest.mark.parametrize("case", sorted(LEAKS))
def test_huge_counts_are_value_errors_not_internal_ones(case: str) -> None:
    action, pattern = LEAKS[case]
    ps = pair().add(sim.DampedSprings([[0, 1]], ks=10.0))
    before = ps.get_state()
    with pytest.raises(ValueError, match=pattern):
        action(ps)
    np.testing.assert_array_equal(ps.get_state(), before)
    assert ps.t == 0.0


def test_a_run_at_the_step_limit_is_still_taken() -> None:
    ps = sim.ParticleSystem([[0.0, 0.0]], [[1.0, 0.0]])
    ps.run(2.0**40 * 1e-3, 1e-3 * 2.0**40 / 3)  # three steps, counted in float64 exactly
    assert ps.x[0, 0] == pytest.approx(2.0**40 * 1e-3)


# -- masses ------------------------------------------------------------------------------------
def test_mass_whose_inverse_overflows_is_refused() -> None:
    below = float(np.nextafter(MIN_MASS, 0.0))
    assert math.isfinite(1.0 / MIN_MASS) and not math.isfinite(1.0 / below)
    with pytest.raises(ValueError, match=r"m must be >= 5\.56e-309 kg"):
        sim.ParticleSystem([[0.0, 0.0]], m=1e-309)
    with pytest.raises(ValueError, match=r"\bm\b"):
        sim.ParticleSystem(np.zeros((2, 2)), m=[1.0, 5e-324])


def test_least_mass_falls_freely() -> None:
    ps = sim.ParticleSystem([[0.0, 0.0]], m=MIN_MASS).add(sim.Gravity((0.0, -9.81)))
    ps.run(1.0, 1e-2)
    assert ps.x[0, 1] == pytest.approx(-9.81 / 2, rel=1e-12)


# -- method-specific arguments are not silently ignored ---------------------------------------
@pytest.mark.parametrize("method", swept(tuple(m for m in sim.METHODS
                                                    if m not in sim.ADAPTIVE_METHODS)))
@pytest.mark.parametrize("kwarg", [{"rtol": 1e-3}, {"atol": 1e-6}, {"max_steps": 10}])
def test_fixed_step_methods_refuse_tolerances(method: str, kwarg: dict[str, float]) -> None:
    name = next(iter(kwarg))
    for call in (lambda ps: ps.step(1e-3, method, **kwarg),
                 lambda ps: ps.run(0.01, 1e-3, method, **kwarg)):
        with pytest.raises(ValueError, match=rf"{name} applies to the adaptive methods"):
            call(pair())


@pytest.mark.parametrize("substeps", [2, "auto"])
def test_adaptive_method_refuses_substeps(substeps: int | str) -> None:
    with pytest.raises(ValueError, match="substeps applies to the fixed-step methods only"):
        pair().run(0.1, 1e-2, "rk45", substeps=substeps)
    with pytest.raises(ValueError, match="substeps applies to the fixed-step methods only"):
        pair().step(0.1, "rk45", substeps=substeps)


def test_defaults_of_the_adaptive_method_are_unchanged() -> None:
    a = pair().add(sim.DampedSprings([[0, 1]], ks=100.0, rest=0.5))
    b = pair().add(sim.DampedSprings([[0, 1]], ks=100.0, rest=0.5))
    a.run(1.0, 1e-2, "rk45")
    b.run(1.0, 1e-2, "rk45", rtol=1e-6, atol=1e-9, max_steps=1_000_000)
    np.testing.assert_array_equal(a.get_state(), b.get_state())


# -- substeps="auto" is capped ------------------------------------------------------------------
def test_auto_substeps_on_a_very_stiff_scene_is_refused_and_points_to_implicit_euler() -> None:
    ps = sim.ParticleSystem([[0.0, 0.0], [1.0, 0.0]], [[0.0, 0.0], [0.0, 1.0]], m=[np.inf, 1e-6])
    ps.add(sim.DampedSprings([[0, 1]], ks=1e8))
    need = 1.0 / (0.9 * ps.stable_dt("rk4"))
    assert need > MAX_AUTO_SUBSTEPS
    with pytest.raises(ValueError, match=r"substeps='auto' would take .*implicit_euler"):
        ps.step(1.0, substeps="auto")
    assert ps.t == 0.0
    ps.step(1.0, "implicit_euler")  # the way the message points to
    assert np.isfinite(ps.get_state()).all()


def test_auto_substeps_below_the_cap_still_work() -> None:
    ps = sim.ParticleSystem([[0.0, 0.0], [1.0, 0.0]], [[0.0, 0.0], [0.0, 1.0]], m=[np.inf, 1.0])
    ps.add(sim.DampedSprings([[0, 1]], ks=1e6))
    ps.step(1e-2, substeps="auto")  # about 13 substeps of rk4
    assert ps.t == pytest.approx(1e-2)
    assert abs(ps.x[1, 0]) < 2.0


# -- a user field that raises -------------------------------------------------------------------
def raises_after(t, x, v, f):  # in the numba subset
    if t > 0.0045:
        raise ValueError("the field gave up")
    for i in range(x.shape[0]):
        f[i, 0] -= x[i, 0]


@pytest.fixture(scope="module")
def failing_field() -> sim.ForceField:
    return sim.ForceField(raises_after)


@pytest.mark.parametrize("method", swept())
def test_a_raising_field_stops_the_run_with_a_clear_error(failing_field: sim.ForceField,
                                                          method: str) -> None:
    ps = sim.ParticleSystem([[1.0, 0.0], [2.0, 0.0]]).add(failing_field)
    with pytest.raises(sim.ForceFieldError, match=r"raises_after.*raised an exception") as info:
        ps.run(0.01, 1e-3, method)
    assert isinstance(info.value.__cause__, ValueError)
    assert "the field gave up" in str(info.value)
    assert np.isfinite(ps.get_state()).all()
    assert 0.003 <= ps.t <= 0.005 and ps.t == info.value.t
    assert ps.v[0, 0] < 0.0  # the field acted up to there
    # the flag was cleared: the same error again, not a stale one
    with pytest.raises(sim.ForceFieldError):
        ps.run(0.01, 1e-3, method)


def test_a_raising_field_in_deriv_and_in_a_batch(failing_field: sim.ForceField) -> None:
    ps = sim.ParticleSystem([[1.0, 0.0]]).add(failing_field)
    ps.set_state(ps.get_state(), t=1.0)
    with pytest.raises(sim.ForceFieldError):
        ps.deriv()
    fresh = sim.ParticleSystem([[1.0, 0.0]]).add(failing_field)
    batch = BatchSystem(fresh, 3)
    with pytest.raises(sim.ForceFieldError):
        batch.advance(1e-3, 10)
    assert np.isfinite(batch.Y).all()


def test_a_second_force_field_is_refused_at_add(failing_field: sim.ForceField) -> None:
    other = sim.ForceField(raises_after)
    with pytest.raises(ValueError, match="one ForceField"):
        pair().add(failing_field, other)
    ps = pair().add(failing_field)
    with pytest.raises(ValueError, match="one ForceField"):
        ps.add(other)
    assert len(ps.forces) == 1
    ps.run(1e-3, 1e-3)  # the system still runs with its one field


# -- pickling and copying keep a system whole ------------------------------------------------
@pytest.mark.parametrize("clone", ["pickle", "deepcopy"])
def test_a_pickled_or_copied_system_runs_on_as_the_original(clone: str) -> None:
    import copy
    import pickle

    ps = sim.ParticleSystem([[0.0, 1.0], [1.0, 1.0], [2.0, 1.5]], m=[np.inf, 1.0, 2.0])
    ps.add(sim.Gravity((0.0, -9.81)), sim.DampedSprings([(0, 1), (1, 2)], ks=100.0, kd=0.5),
           sim.Plane((0.0, 0.0), (0.0, 1.0), friction=0.3), sim.ControlForce(),
           sim.ForceField(raises_after))
    ps.run(0.004, 1e-3)
    ps.set_mass(2, 3.0)
    twin = pickle.loads(pickle.dumps(ps)) if clone == "pickle" else copy.deepcopy(ps)
    for sys_ in (ps, twin):
        sys_.set_control([[0.0, 0.0], [1.0, 0.0], [0.0, 0.0]])
        sys_.step(4e-4)  # t = 0.0044 s: before the field gives up
    np.testing.assert_array_equal(twin.get_state(), ps.get_state())
    assert twin.t == ps.t and twin.m.tolist() == ps.m.tolist()
    mine = ps.get_state()
    twin.step(5e-5)  # the copy steps on its own arrays
    np.testing.assert_array_equal(ps.get_state(), mine)
    assert not np.array_equal(twin.get_state(), mine)
    with pytest.raises(sim.ForceFieldError):  # the copy has a working field of its own
        twin.run(0.01, 1e-3)


@pytest.mark.parametrize("clone", ["pickle", "deepcopy"])
def test_a_pickled_batch_runs_on_as_the_original(clone: str) -> None:
    import copy
    import pickle

    template = pair().add(sim.DampedSprings([[0, 1]], ks=10.0, rest=0.5), sim.ControlForce())
    batch = BatchSystem(template, 3)
    batch.advance(1e-3, 10)
    twin = pickle.loads(pickle.dumps(batch)) if clone == "pickle" else copy.deepcopy(batch)
    for b in (batch, twin):
        b.ctrl[:, 1, 0] = [1.0, 2.0, 3.0]
        b.set_mass(1, 0, 2.0)
        b.advance(1e-3, 50)
    np.testing.assert_array_equal(twin.Y, batch.Y)
    assert twin.Y.ctypes.data % 64 == 0  # aligned again


def test_a_pickled_batch_over_a_system_stays_over_its_copy() -> None:
    import pickle

    ps = pair().add(sim.DampedSprings([[0, 1]], ks=10.0, rest=0.5))
    twin = pickle.loads(pickle.dumps(BatchSystem.over(ps)))
    twin.advance(1e-3, 10)
    assert twin.template.t == pytest.approx(0.01) and ps.t == 0.0
    np.testing.assert_array_equal(twin.Y[0], twin.template.state_view)


# -- BatchSystem ----------------------------------------------------------------------------------
@pytest.fixture
def batch() -> BatchSystem:
    return BatchSystem(pair().add(sim.DampedSprings([[0, 1]], ks=10.0, rest=0.5)), 3)


BAD_BATCH: dict[str, tuple[Callable[[BatchSystem], object], str]] = {
    "nsteps_negative": (lambda b: b.advance(1e-3, -5), r"nsteps must be an integer in \[0"),
    "nsteps_float": (lambda b: b.advance(1e-3, 2.5), r"\bnsteps\b"),
    "nsteps_string": (lambda b: b.advance(1e-3, "3"), r"\bnsteps\b"),
    "nsteps_huge": (lambda b: b.advance(1e-3, 2**70), r"\bnsteps\b"),
    "dt_negative": (lambda b: b.advance(-1e-3, 1), r"\bdt\b"),
    "method_adaptive": (lambda b: b.advance(1e-3, 1, "rk45"), r"\bmethod\b|fixed-step"),
    "reset_nan": (lambda b: b.reset_copy(0, np.full((2, 2), np.nan), np.zeros((2, 2))),
                  r"\bx\b must be finite"),
    "reset_v_inf": (lambda b: b.reset_copy(0, np.zeros((2, 2)), np.full((2, 2), np.inf)),
                    r"\bv\b must be finite"),
    "reset_broadcast_x": (lambda b: b.reset_copy(0, np.zeros(2), np.zeros((2, 2))),
                          r"x must have shape \(2, 2\)"),
    "reset_broadcast_v": (lambda b: b.reset_copy(0, np.zeros((2, 2)), 0.0),
                          r"v must have shape \(2, 2\)"),
    "reset_complex": (lambda b: b.reset_copy(0, np.zeros((2, 2), complex), np.zeros((2, 2))),
                      r"\bx\b.*real"),
    "reset_copy_index": (lambda b: b.reset_copy(3, np.zeros((2, 2)), np.zeros((2, 2))),
                         r"b must be an integer in \[0, 2\]"),
    "reset_t_nan": (lambda b: b.reset_copy(0, np.zeros((2, 2)), np.zeros((2, 2)), math.nan),
                    r"\bt\b must be finite"),
}


@pytest.mark.parametrize("case", sorted(BAD_BATCH))
def test_batch_refuses_bad_arguments_and_changes_nothing(batch: BatchSystem, case: str) -> None:
    action, pattern = BAD_BATCH[case]
    Y, t = batch.Y.copy(), batch.t.copy()
    with pytest.raises(ValueError, match=pattern):
        action(batch)
    np.testing.assert_array_equal(batch.Y, Y)
    np.testing.assert_array_equal(batch.t, t)


@pytest.mark.parametrize("kwargs, pattern", [
    ({"num": 2.5}, r"\bnum\b"), ({"num": 0}, r"\bnum\b"), ({"num": True}, r"\bnum\b"),
    ({"num": 2, "num_threads": 0}, r"\bnum_threads\b"),
    ({"num": 2, "num_threads": 1.5}, r"\bnum_threads\b"),
])
def test_batch_constructor_refuses_bad_counts(kwargs: dict[str, object], pattern: str) -> None:
    with pytest.raises(ValueError, match=pattern):
        BatchSystem(pair(), **kwargs)  # type: ignore[arg-type]


def test_batch_zero_steps_is_a_no_op(batch: BatchSystem) -> None:
    Y = batch.Y.copy()
    assert not batch.advance(1e-3, 0).any()
    np.testing.assert_array_equal(batch.Y, Y)


def test_reset_copy_takes_a_copy(batch: BatchSystem) -> None:
    x = np.array([[0.0, 0.0], [0.3, 0.0]])
    batch.reset_copy(1, x, np.zeros((2, 2)), 0.5)
    x[1, 0] = 99.0
    assert batch.x[1, 1, 0] == 0.3 and batch.t[1] == 0.5


def test_every_message_names_an_allowed_range() -> None:
    """Spot check of the vocabulary's wording on a few of the cases above."""
    for make, _ in list(BAD_TYPES.values())[:5]:
        with pytest.raises(ValueError) as info:
            make()
        assert re.search(r"must (be|have)", str(info.value))


# -- rates beyond float64: estimates stay numbers, messages stay readable ----------------------
def test_stable_dt_of_an_overflowing_rate_is_tiny_not_nan() -> None:
    ps = sim.ParticleSystem([[0.0, 0.0], [1.0, 0.0]], [[0.0, 0.0], [1.0, 0.0]],
                            m=[np.inf, 1e-300])
    ps.add(sim.DampedSprings([(0, 1)], ks=1e300, rest=0.5))  # omega = sqrt(ks / m) = 1e300
    assert ps.stable_dt("verlet") == pytest.approx(2e-300, rel=1e-12)  # was NaN
    assert ps.stable_dt("rk4") == pytest.approx(2.785e-300, rel=1e-3)  # was 0 ("unstable")
    ps.add(sim.MagneticField(1e10))  # q B / m = 1e310: beyond float64
    for method in ("symplectic_euler", "verlet", "rk4"):
        assert ps.stable_dt(method) == 5e-324
    with pytest.raises(ValueError, match=r"substeps='auto' would take inf substeps"):
        ps.run(0.01, 1e-3, "verlet", substeps="auto")
    with pytest.raises(sim.DivergenceError):
        ps.run(0.01, 1e-3, "verlet")
    assert np.isfinite(ps.get_state()).all()


def test_stable_dt_of_a_huge_but_finite_rate_is_its_closed_form() -> None:
    # one spring to an anchor: omega = sqrt(ks / m); symplectic methods need h omega < 2
    ps = sim.ParticleSystem([[0.0, 0.0], [1.0, 0.0]], m=[np.inf, 1.0])
    ps.add(sim.DampedSprings([(0, 1)], ks=1e308, rest=0.5))
    assert ps.stable_dt("verlet") == pytest.approx(2.0 / 1e154, rel=1e-12)
    assert ps.stable_dt("rk4") == pytest.approx(2.785 / 1e154, rel=1e-3)
    with pytest.raises(ValueError, match=r"would take 5\.56e\+150 substeps"):
        ps.run(0.01, 1e-3, "verlet", substeps="auto")


def test_deriv_of_an_overflowing_force_raises_without_a_warning() -> None:
    ps = sim.ParticleSystem([[0.0, 0.0]], m=1e10).add(sim.Gravity([-1e300, 1e300]))
    with pytest.raises(sim.DivergenceError, match="not finite"):
        ps.deriv()  # the suite turns RuntimeWarnings into errors


def test_an_overflowing_magnetic_product_is_refused_at_add() -> None:
    ps = sim.ParticleSystem([[0.0, 0.0]], [[1.0, 0.0]])
    with pytest.raises(ValueError, match=r"q \* B must be finite"):
        ps.add(sim.MagneticField(1e200, 1e200))
    assert ps.forces == ()


def test_huge_finite_arrays_are_taken_without_a_warning() -> None:
    ps = sim.ParticleSystem([[1e308, 1e308]], [[-1e308, 1e308]], max_abs=1.7e308)
    assert ps.x[0, 0] == 1e308
