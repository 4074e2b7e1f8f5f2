"""What the cheaper set-up of a system could break (issue 15): the arrays carved out of one
allocation, copies and pickles of systems, and the fast paths of ``sim.validate``.

Not a timing test (``python -m sim.bench speed --fixed-cost`` times it): these check that the
carved arrays are aligned, C-ordered and apart, that copies own their arrays, that a fast path
accepts and refuses exactly what the general path does (with the same message), and that the
results do not depend on which path an input took.
"""

from __future__ import annotations

import copy
import itertools
import math
import pickle
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
from conftest import DIMS
from hypothesis import given, settings
from hypothesis import strategies as st

import sim
from sim import aligned
from sim import validate as ck
from sim.bench import speed
from sim.scene import PackedScene

NAN, INF = math.nan, math.inf


def _offset(a: np.ndarray) -> int:
    return a.ctypes.data % aligned.ALIGN


def _system(n: int, d: int, *, springs: bool = True) -> sim.ParticleSystem:
    rng = np.random.default_rng(n * 10 + d)
    ps = sim.ParticleSystem(rng.normal(size=(n, d)), rng.normal(size=(n, d)),
                            rng.uniform(0.5, 2.0, n))
    g = np.zeros(d)
    g[1] = -9.81
    ps.add(sim.Gravity(g), sim.ViscousDrag(0.1))
    if springs and n > 1:
        ps.add(sim.DampedSprings(np.stack([np.arange(n - 1), np.arange(1, n)], axis=1), 50.0,
                                 0.2))
    return ps


def _streamed_arrays(ps: sim.ParticleSystem) -> dict[str, np.ndarray]:
    """The arrays the kernels stream through, by name."""
    _, pp, _, _, ctrl, *_, work, fxv = ps.kernel_args
    return {"state": ps.state_view, "control": ctrl, "pp": pp, "work": work, "fxv": fxv}


def _assert_apart(arrays: dict[str, np.ndarray]) -> None:
    """Each array aligned, C-ordered, writable and sharing no memory with another; filling one
    leaves the others as they were."""
    for name, a in arrays.items():
        assert a.flags.c_contiguous and a.flags.writeable, name
        assert _offset(a) == 0, name
    for (na, a), (nb, b) in itertools.combinations(arrays.items(), 2):
        assert not np.shares_memory(a, b), (na, nb)
    before = {name: a.copy() for name, a in arrays.items()}
    for name, a in arrays.items():
        a.fill(7.25)
        for other, b in arrays.items():
            if other != name:
                np.testing.assert_array_equal(b, before[other], err_msg=f"{name} -> {other}")
        a[...] = before[name]


# -- the carved arrays -------------------------------------------------------------------------

@pytest.mark.parametrize("d", DIMS)
@pytest.mark.parametrize("n", [1, 2, 3, 7, 100, 171, 1000])  # 171 in 2-D: state 684 < 1024 < 1026
def test_a_systems_arrays_are_aligned_c_ordered_and_apart(n: int, d: int) -> None:
    ps = _system(n, d)
    arrays = _streamed_arrays(ps)
    assert arrays["state"].shape == (n, 2, d) and arrays["control"].shape == (n, d)
    _assert_apart(arrays)


@pytest.mark.parametrize("n", [2, 600])  # with and without the first scene carved with the state
def test_a_packing_after_add_gets_new_aligned_arrays_and_keeps_the_state(n: int) -> None:
    ps = _system(n, 2, springs=False)
    first = _streamed_arrays(ps)
    ps.run(0.01, 1e-3, "rk4")
    state = ps.get_state()
    ps.add(sim.ViscousDrag(0.05))
    second = _streamed_arrays(ps)
    np.testing.assert_array_equal(ps.get_state(), state)
    assert second["state"] is first["state"] and second["control"] is first["control"]
    for name in ("pp", "work", "fxv"):
        assert not np.shares_memory(first[name], second[name]), name
    _assert_apart(second)
    np.testing.assert_array_equal(second["pp"][sim.kernels.layout.PP_DRAG], 0.1 + 0.05)


def test_blocks_are_zeroed_aligned_and_apart_small_and_large() -> None:
    for shapes in [(3, (2, 2), (1, 1, 1)), (8, (5, 7), 0, (3,)), ((9000,), (2, 4100))]:
        arrays = aligned.blocks(*shapes)
        assert [a.shape for a in arrays] == [np.zeros(s).shape for s in shapes]
        assert all(a.dtype == np.float64 and not a.any() for a in arrays)
        _assert_apart({str(i): a for i, a in enumerate(arrays) if a.size})
    plan = aligned.layout(5, (2, 3))
    assert plan.nbytes == 2 * aligned.ALIGN and [o for _, o in plan.parts] == [0, aligned.ALIGN]


@pytest.mark.parametrize("dtype", [np.float64, "float64", np.dtype(np.float64), np.int64,
                                   np.float32, np.uint8])
@pytest.mark.parametrize("shape", [5, (3,), (2, 3), (4, 1, 2), (0, 3), ()])
def test_aligned_empty_and_zeros_take_every_dtype_spelling(dtype: Any, shape: Any) -> None:
    for make in (aligned.empty, aligned.zeros):
        a = make(shape, dtype)
        assert a.shape == np.zeros(shape).shape and a.dtype == np.dtype(dtype)
        assert a.flags.c_contiguous and a.flags.writeable
        if a.size:
            assert _offset(a) == 0
    assert not aligned.zeros(shape, dtype).any()


def test_a_reserve_hands_its_arrays_out_once_and_is_pickled_and_copied_empty() -> None:
    arrays = aligned.blocks(3, 4)
    reserve = aligned.Reserve(arrays)
    assert pickle.loads(pickle.dumps(reserve)).take() is None
    assert copy.deepcopy(reserve).take() is None
    assert reserve.take() is arrays and reserve.take() is None


# -- copies and pickles ------------------------------------------------------------------------

COPIES: dict[str, Callable[[sim.ParticleSystem], sim.ParticleSystem]] = {
    "pickle": lambda ps: pickle.loads(pickle.dumps(ps)),
    "copy": copy.copy,
    "deepcopy": copy.deepcopy,
}


@pytest.mark.parametrize("packed", [False, True], ids=["before packing", "after a run"])
@pytest.mark.parametrize("how", sorted(COPIES))
def test_a_copy_owns_aligned_arrays_and_steps_apart_from_the_original(how: str,
                                                                      packed: bool) -> None:
    ps = _system(3, 2)
    if packed:
        ps.run(0.01, 1e-3, "rk4")
    twin = COPIES[how](ps)
    mine, theirs = _streamed_arrays(ps), _streamed_arrays(twin)
    _assert_apart(theirs)
    for (na, a), (nb, b) in itertools.product(mine.items(), theirs.items()):
        assert not np.shares_memory(a, b), (na, nb)
    start = ps.get_state()
    twin.run(0.05, 1e-3, "rk4")
    np.testing.assert_array_equal(ps.get_state(), start)
    ps.run(0.05, 1e-3, "rk4")
    np.testing.assert_array_equal(ps.get_state(), twin.get_state())  # the same steps, bitwise


def test_a_system_pickled_before_the_reserve_existed_packs_aligned_arrays() -> None:
    ps = _system(3, 2)
    del ps.__dict__["_reserve"]  # as in a pickle of an older version
    old = pickle.loads(pickle.dumps(ps))
    _assert_apart(_streamed_arrays(old))
    old.run(0.01, 1e-3, "rk4")
    ps.run(0.01, 1e-3, "rk4")
    np.testing.assert_array_equal(old.get_state(), ps.get_state())


def test_a_pickle_of_an_unpacked_system_carries_no_scratch() -> None:
    ps = sim.ParticleSystem(np.zeros((50, 3)))  # state 2.4 KB; its first scene's scratch 22 KB
    assert len(pickle.dumps(ps)) < 10_000  # the arrays reserved for the scene are not pickled


# -- the fast paths of sim.validate take and refuse what the general path does ----------------

def _outcome(fn: Callable[[], Any]) -> tuple[str, Any]:
    """("ok", result) or ("error", message) of ``fn()``; results as (dtype, shape, bytes) for
    arrays, so that equal outcomes are bitwise equal."""
    try:
        out = fn()
    except ValueError as exc:
        return "error", str(exc)
    if isinstance(out, np.ndarray):
        assert out.flags.c_contiguous
        return "ok", (out.dtype.str, out.shape, out.tobytes())
    return "ok", (type(out), out)


def _general(value: Any) -> Any:
    """The same numbers in a form no fast path takes: a big-endian array for an array (a
    different dtype object), a NumPy scalar for a Python float or int."""
    if isinstance(value, np.ndarray):
        return value.astype(value.dtype.newbyteorder(">"))
    if type(value) is float:
        return np.float64(value)
    if type(value) is int:
        return np.int64(value)
    return value


SPECIAL = [0.0, -0.0, 1.0, -2.5, 1e-310, 1e308, -1e308, NAN, INF, -INF, 5e-324]
floats = st.one_of(st.sampled_from(SPECIAL), st.floats(allow_nan=True, allow_infinity=True))
shapes = st.sampled_from([(), (1,), (3,), (2, 2), (1, 3), (4, 2), (2, 3), (0, 2), (5, 1, 2)])


@st.composite
def float_arrays(draw: st.DrawFn) -> np.ndarray:
    shape = draw(shapes)
    return np.array(draw(st.lists(floats, min_size=math.prod(shape),
                                  max_size=math.prod(shape))), dtype=np.float64).reshape(shape)


AS_ARRAY_CALLS = [
    dict(), dict(allow_inf=True), dict(shape=(2, 2)), dict(shape=(None, 2)), dict(shape=(3,)),
    dict(shape=(None,), allow_inf=True, allowed="> 0 (kg)"), dict(shape=()),
]


@settings(max_examples=300, deadline=None)
@given(value=float_arrays(), call=st.sampled_from(AS_ARRAY_CALLS))
def test_as_array_fast_path_matches_the_general_one(value: np.ndarray,
                                                    call: dict[str, Any]) -> None:
    fast = _outcome(lambda: ck.as_array("x", value, **call))
    assert fast == _outcome(lambda: ck.as_array("x", _general(value), **call))
    if value.size:  # (an empty array's list forgets its shape)
        assert fast == _outcome(lambda: ck.as_array("x", value.tolist(), **call))
    if fast[0] == "ok":
        assert _outcome(lambda: ck.as_array("x", value, copy=False, **call)) == fast


@settings(max_examples=200, deadline=None)
@given(x=floats, lo=st.sampled_from([0.0, -1.0, 1e-300]), hi=st.sampled_from([1.0, 1e300]))
def test_scalar_fast_paths_match_the_general_ones(x: float, lo: float, hi: float) -> None:
    checks: list[Callable[[Any], Any]] = [
        lambda v: ck.real("a", v), lambda v: ck.positive("a", v, "m"),
        lambda v: ck.non_negative("a", v), lambda v: ck.in_range("a", v, lo, hi),
        lambda v: ck.mass("a", v), lambda v: ck.as_array("a", v),
        lambda v: ck.as_array("a", v, allow_inf=True), lambda v: ck.per_item("a", v, 3),
        lambda v: ck.non_negative_per_item("a", v, 2, what="spring"),
    ]
    for check in checks:
        assert _outcome(lambda c=check: c(x)) == _outcome(lambda c=check: c(_general(x)))


@settings(max_examples=200, deadline=None)
@given(value=float_arrays(), count=st.sampled_from([1, 2, 3, 4]))
def test_per_item_fast_paths_match_the_general_ones(value: np.ndarray, count: int) -> None:
    for check in (lambda v: ck.per_item("k", v, count),
                  lambda v: ck.non_negative_per_item("k", v, count, what="spring"),
                  lambda v: ck.non_negative_array("k", ck.as_array("k", v, allow_inf=True))):
        assert _outcome(lambda c=check: c(value)) == _outcome(lambda c=check: c(_general(value)))


@settings(max_examples=200, deadline=None)
@given(lo=st.integers(-3, 3), hi=st.integers(-3, 5))
def test_integer_fast_path_matches_the_general_one(lo: int, hi: int) -> None:
    for x in range(-4, 7):
        for bounds in ((lo, hi), (lo, None), (None, hi), (None, None)):
            assert (_outcome(lambda b=bounds, v=x: ck.integer("k", v, *b))
                    == _outcome(lambda b=bounds, v=x: ck.integer("k", np.int64(v), *b)))


@settings(max_examples=200, deadline=None)
@given(rows=st.lists(st.tuples(st.integers(-2, 4), st.integers(-2, 4)), max_size=5),
       count=st.sampled_from([None, 1, 3, 5]), shape=st.sampled_from([(None, 2), (2, 2)]))
def test_index_array_fast_path_matches_the_general_one(rows: list[tuple[int, int]],
                                                       count: int | None,
                                                       shape: tuple[int | None, ...]) -> None:
    value = np.array(rows, dtype=np.int64).reshape(-1, 2)
    fast = _outcome(lambda: ck.index_array("pairs", value, shape, count))
    assert fast == _outcome(lambda: ck.index_array("pairs", value.astype(np.int32), shape, count))
    assert fast == _outcome(lambda: ck.index_array("pairs", value.tolist(), shape, count))


BAD_VALUES: dict[str, Any] = {
    "bool": True, "bool array": np.array([True, False]), "complex": 1 + 2j,
    "complex array": np.array([1 + 2j, 0]), "string": "2", "strings": np.array(["1", "2"]),
    "None": None, "object": object(), "float32 nan": np.array([np.nan], dtype=np.float32),
    "list with a bool": [1.0, True], "ragged": [[1.0], [1.0, 2.0]],
}


@pytest.mark.parametrize("kind", sorted(BAD_VALUES))
def test_the_checks_refuse_bools_complex_strings_and_objects(kind: str) -> None:
    value = BAD_VALUES[kind]
    for check in (lambda: ck.as_array("val", value), lambda: ck.per_item("val", value, 2),
                  lambda: ck.non_negative_per_item("val", value, 2)):
        with pytest.raises(ValueError, match=r"\bval\b"):
            check()
    if not isinstance(value, (list, np.ndarray)):
        for scalar in (ck.real, ck.positive, ck.non_negative, ck.mass):
            with pytest.raises(ValueError, match=r"\bval\b"):
                scalar("val", value)


def test_copies_are_taken_where_values_are_taken() -> None:
    x, m, pairs, ks = (np.array([[0.0, 0.0], [1.5, 0.0]]), np.array([np.inf, 1.0]),
                       np.array([[0, 1]]), np.array([100.0]))
    ps = sim.ParticleSystem(x, x.copy(), m)
    springs = sim.DampedSprings(pairs, ks, 0.5, 1.0)
    ps.add(springs)
    x[:], m[:], pairs[:], ks[:] = 9.0, 9.0, 0, 9.0
    assert ps.x[1, 0] == 1.5 and ps.m[1] == 1.0
    assert springs.pairs.tolist() == [[0, 1]] and springs.ks[0] == 100.0
    value = np.array([1.0, 2.0])
    for taken in (ck.as_array("a", value), ck.per_item("a", value, 2),
                  ck.non_negative_per_item("a", value, 2), ck.index_array("i", pairs, (None, 2))):
        assert not np.shares_memory(taken, value) and not np.shares_memory(taken, pairs)


# -- systems built from fast and general inputs are the same system ----------------------------

def _built(x: Any, v: Any, m: Any, pairs: Any, ks: Any, kd: Any, rest: Any, k: Any,
           g: Any) -> sim.ParticleSystem:
    ps = sim.ParticleSystem(x, v, m)
    ps.add(sim.DampedSprings(pairs, ks, kd, rest), sim.ViscousDrag(k), sim.Gravity(g))
    return ps


@pytest.mark.parametrize("method", ["rk4", "rk45", "implicit_euler"])
def test_a_system_from_fast_inputs_steps_bitwise_as_one_from_general_inputs(method: str) -> None:
    x = np.array([[0.0, 0.0], [1.5, 0.0], [0.5, 1.0]])
    v = np.array([[0.0, -0.0], [0.1, 0.0], [0.0, 0.3]])
    m = np.array([np.inf, 1.0, 0.5])
    pairs = np.array([[0, 1], [1, 2]])
    fast = _built(x, v, m, pairs, 100.0, 0.5, 1.0, 0.25, np.array([0.0, -9.81]))
    general = _built(x.tolist(), v.tolist(), m.tolist(), pairs.tolist(), np.float64(100.0),
                     [0.5, 0.5], np.array([1.0, 1.0]), np.float64(0.25), (0.0, -9.81))
    for a, b in zip(fast.kernel_args[1:], general.kernel_args[1:], strict=True):
        np.testing.assert_array_equal(a, b)
    for ps in (fast, general):
        for _ in range(100):
            ps.step(1e-3, method)
    assert fast.get_state().tobytes() == general.get_state().tobytes()


@pytest.mark.parametrize("bad", [
    dict(m=np.array([1.0, NAN])), dict(m=np.array([1.0, -1.0])), dict(m=np.array([0.0, 1.0])),
    dict(m=np.array([-INF, 1.0])), dict(m=np.array([INF, -INF])), dict(m=np.array([1.0])),
    dict(m=NAN), dict(m=0.0), dict(m=-INF), dict(m=1e-320), dict(x=np.array([[0.0, NAN]] * 2)),
    dict(x=np.array([[0.0, INF]] * 2)), dict(v=np.array([[0.0, NAN]] * 2)),
    dict(v=np.zeros((2, 3))), dict(t=NAN), dict(max_abs=0.0),
])
def test_a_bad_constructor_argument_raises_the_general_paths_error(bad: dict[str, Any]) -> None:
    args: dict[str, Any] = {"x": np.zeros((2, 2)), "v": None, "m": 1.0, "t": 0.0,
                            "max_abs": 1e12}
    args.update(bad)
    general = {k: _general(a) for k, a in args.items()}
    with pytest.raises(ValueError) as fast_error:
        sim.ParticleSystem(**args)
    with pytest.raises(ValueError) as general_error:
        sim.ParticleSystem(**general)
    assert str(fast_error.value) == str(general_error.value)
    name = next(iter(bad))
    assert name in str(fast_error.value)


# -- the springs' one block of parameters ------------------------------------------------------

def test_scalar_spring_parameters_pack_as_array_ones_and_stay_read_only() -> None:
    pairs = np.array([[0, 1], [1, 2]])
    block = sim.DampedSprings(pairs, 100.0, 0.5, 1.0)
    rows = sim.DampedSprings(pairs, [100.0, 100.0], [0.5, 0.5], [1.0, 1.0])
    packed = []
    for springs in (block, rows):
        for name in ("ks", "kd", "rest", "pairs"):
            with pytest.raises(ValueError, match="read-only"):
                getattr(springs, name)[0] = 0
        scene = PackedScene.empty(np.ones(3), 2)
        springs.pack(scene)
        assert scene.sp_par.flags.writeable and scene.sp_ij.flags.writeable
        packed.append((scene.sp_ij, scene.sp_par))
    np.testing.assert_array_equal(packed[0][0], packed[1][0])
    np.testing.assert_array_equal(packed[0][1], packed[1][1])
    changed = block.replaced(np.array([1]), 7.0, None, None)
    scene = PackedScene.empty(np.ones(3), 2)
    changed.pack(scene)
    assert scene.sp_par[sim.kernels.layout.SP_KS].tolist() == [100.0, 7.0]
    assert block.ks.tolist() == [100.0, 100.0]  # the original is unchanged
    for twin in (pickle.loads(pickle.dumps(block)), copy.copy(block), copy.deepcopy(block)):
        assert "_par" not in vars(twin)  # a copy packs its own arrays, row by row
        scene = PackedScene.empty(np.ones(3), 2)
        twin.pack(scene)
        np.testing.assert_array_equal(scene.sp_par, packed[0][1])


def test_rest_none_springs_take_linalg_norms_lengths_bitwise() -> None:
    x = np.random.default_rng(5).normal(size=(6, 3)) * 1e3
    pairs = np.array([[0, 1], [2, 5], [4, 3], [1, 5]])
    ps = sim.ParticleSystem(x).add(sim.DampedSprings(pairs, 10.0))
    rest = ps.forces[0].rest
    assert rest.tobytes() == np.linalg.norm(x[pairs[:, 0]] - x[pairs[:, 1]], axis=1).tobytes()
    assert not rest.flags.writeable


# -- the bench's fixed-cost table (its structure, not its times) -------------------------------

def test_the_fixed_cost_tables_warm_rk45_run_is_the_first_runs_physics() -> None:
    for prob in (p for p in speed.problems() if p.key in speed.FIXED_COST_SCENES):
        assert speed.warm_rk45_matches_fresh(prob.build, prob.T, prob.dt_max)
    table = speed.fixed_cost(repeats=3)
    assert set(table) == set(speed.FIXED_COST_SCENES)
    for row in table.values():
        assert set(row) == set(speed.FIXED_COST_ROWS)
        assert row["build"] > 0 and row["build+rk4"] > 0 and row["warm step"] > 0
