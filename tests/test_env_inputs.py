"""The particle envs refuse bad input with a ValueError naming the parameter and its allowed
range: constructor arguments, reset options and actions, single and vector env alike; refused
input changes nothing, and valid input of other real types (np.float32, NumPy ints) is taken."""

from __future__ import annotations

import math
import re
import warnings
from typing import Any

import gymnasium as gym
import numpy as np
import pytest

import particle_env

NAN = math.nan
INF = math.inf
REACH, CHAIN, VORTEX = particle_env.ENV_IDS
CLASSES = {REACH: particle_env.ParticleReachEnv, CHAIN: particle_env.ChainReachEnv,
           VORTEX: particle_env.VortexNavEnv}

# allowed ranges as the messages state them
POS = r"finite and > 0"
MASS = r"finite and >= 5\.56e-309 \(kg"
NONNEG = r"finite and >= 0"
FINITE = r"finite"
REAL = r"a real number"
UNIT = r"in \[0, 1\]"
CHOICE = r"one of"


def _arg_cases() -> list[tuple[str, dict[str, Any], str, str]]:
    """(env id, constructor kwargs, parameter named, allowed range stated)."""
    cases: list[tuple[str, dict[str, Any], str, str]] = []
    for env_id in CLASSES:
        thrust = "max_force" if env_id == CHAIN else "max_thrust"
        cases += [
            (env_id, {thrust: INF}, thrust, POS),  # inf * a zero action was NaN
            (env_id, {thrust: NAN}, thrust, POS),
            (env_id, {thrust: -5.0}, thrust, POS),  # inverted the thrust
            (env_id, {thrust: 0.0}, thrust, POS),
            (env_id, {thrust: "5"}, thrust, REAL),
            (env_id, {"ctrl_cost": NAN}, "ctrl_cost", NONNEG),  # NaN rewards
            (env_id, {"ctrl_cost": INF}, "ctrl_cost", NONNEG),
            (env_id, {"ctrl_cost": -0.05}, "ctrl_cost", NONNEG),
            (env_id, {"ctrl_cost": True}, "ctrl_cost", REAL),
            (env_id, {"success_bonus": NAN}, "success_bonus", NONNEG),
            (env_id, {"success_bonus": -INF}, "success_bonus", NONNEG),
            (env_id, {"success_bonus": -1.0}, "success_bonus", NONNEG),
            (env_id, {"target_radius": NAN}, "target_radius", POS),
            (env_id, {"target_radius": INF}, "target_radius", POS),
            (env_id, {"target_radius": 0.0}, "target_radius", POS),
            (env_id, {"target_radius": -0.1}, "target_radius", POS),
            (env_id, {"dt": True}, "dt", REAL),  # bools are not numbers
            (env_id, {"dt": "0.05"}, "dt", REAL),
            (env_id, {"substeps": True}, "substeps", "an integer"),
            (env_id, {"integrator": 4}, "integrator", CHOICE),
        ]
    cases += [
        (REACH, {"success_speed": NAN}, "success_speed", POS),
        (REACH, {"success_speed": INF}, "success_speed", POS),
        (REACH, {"success_speed": 0.0}, "success_speed", POS),
        (REACH, {"mass": "2"}, "mass", REAL),
        (REACH, {"mass": True}, "mass", REAL),
        (REACH, {"mass": (0.5, INF)}, "mass", MASS),
        (REACH, {"mass": (1.0, 2.0, 3.0)}, "mass", "a range"),
        (REACH, {"mass": 1e-320}, "mass", MASS),  # 1/m overflows
        (REACH, {"drag": (-0.1, 0.5)}, "drag", NONNEG),
        (REACH, {"drag": (0.5, NAN)}, "drag", NONNEG),
        (REACH, {"gravity": NAN}, "gravity", NONNEG),
        (REACH, {"gravity": INF}, "gravity", NONNEG),
        (REACH, {"gravity": -9.81}, "gravity", NONNEG),
        (REACH, {"gravity": "9.81"}, "gravity", REAL),
        (CHAIN, {"dim": 2.0}, "dim", r"one of 2, 3"),  # was a bare TypeError
        (CHAIN, {"dim": True}, "dim", r"one of 2, 3"),
        (CHAIN, {"dim": 4}, "dim", r"one of 2, 3"),
        (CHAIN, {"spacing": NAN}, "spacing", r"in \(0, 100000 / \(n_particles - 1\)\]"),
        (CHAIN, {"spacing": INF}, "spacing", r"in \(0, 100000 / \(n_particles - 1\)\]"),
        (CHAIN, {"spacing": "0.1"}, "spacing", REAL),
        (CHAIN, {"mass": (0.1, NAN)}, "mass", MASS),
        (CHAIN, {"mass": np.array([0.1, 0.2, 0.3])}, "mass", "a range"),
        (CHAIN, {"stiffness": (100.0, INF)}, "stiffness", NONNEG),
        (CHAIN, {"stiffness": (-100.0, 100.0)}, "stiffness", NONNEG),
        (CHAIN, {"damping": (0.5, -1.0)}, "damping", NONNEG),
        (CHAIN, {"damping": "1"}, "damping", REAL),
        (CHAIN, {"friction": (0.2, -0.1)}, "friction", NONNEG),
        (CHAIN, {"friction": (True, 0.5)}, "friction", REAL),
        (CHAIN, {"control": 1}, "control", r"one of 'head', 'all'"),
        (VORTEX, {"field": "2"}, "field", REAL),
        (VORTEX, {"vortex_strength": True}, "vortex_strength", REAL),
        (VORTEX, {"charge": NAN}, "charge", FINITE),
        (VORTEX, {"charge": INF}, "charge", FINITE),
        (VORTEX, {"charge": True}, "charge", REAL),
        (VORTEX, {"charge": 1e300, "field": 1e300}, "field", FINITE),  # q B overflows
        (VORTEX, {"mass": INF}, "mass", MASS),
        (VORTEX, {"mass": 0}, "mass", MASS),
        (VORTEX, {"drag": NAN}, "drag", NONNEG),
        (VORTEX, {"drag": INF}, "drag", NONNEG),
    ]
    return cases


ARG_CASES = _arg_cases()

# refused before the env checked its arguments (by the old checks or by ``sim``): guards that
# the messages stay as good
GUARD_ARG_CASES: list[tuple[str, dict[str, Any], str, str]] = [
    *[(env_id, kw, param, allowed) for env_id in CLASSES
      for kw, param, allowed in [({"substeps": 2.0}, "substeps", "an integer"),
                                 ({"render_mode": 1}, "render_mode", CHOICE)]],
    (REACH, {"restitution": 1.5}, "restitution", UNIT),
    (REACH, {"restitution": NAN}, "restitution", UNIT),
    (REACH, {"restitution": True}, "restitution", REAL),
    (REACH, {"friction": -0.3}, "friction", NONNEG),
    (REACH, {"friction": INF}, "friction", NONNEG),
    (CHAIN, {"n_particles": 8.0}, "n_particles", r"an integer in \[2, 2\*\*20\]"),
    (CHAIN, {"n_particles": True}, "n_particles", r"an integer in \[2, 2\*\*20\]"),
    (VORTEX, {"field": (-2.0, INF)}, "field", FINITE),
    (VORTEX, {"vortex_strength": NAN}, "vortex_strength", FINITE),
    (VORTEX, {"vortex_strength": (INF, 1.0)}, "vortex_strength", FINITE),
    (VORTEX, {"core": INF}, "core", POS),
    (VORTEX, {"core": "0.1"}, "core", REAL),
]


def _id(case: tuple[str, dict[str, Any], str, str]) -> str:
    env_id, kw, _, _ = case
    return f"{env_id.split('/')[1][:-3]}-" + "-".join(f"{k}={v!r}" for k, v in kw.items())


def _pattern(param: str, allowed: str) -> str:
    """The parameter named, then 'must', then the allowed range."""
    return rf"\b{param}\b.*\bmust\b.*{allowed}"


def _refuses(case: tuple) -> None:
    env_id, kw, param, allowed = case
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no RuntimeWarning or ComplexWarning on the way
        with pytest.raises(ValueError, match=_pattern(param, allowed)):
            CLASSES[env_id](**kw)


@pytest.mark.parametrize("case", ARG_CASES, ids=[_id(c) for c in ARG_CASES])
def test_bad_constructor_argument_names_parameter_and_range(case: tuple) -> None:
    _refuses(case)


@pytest.mark.parametrize("case", GUARD_ARG_CASES, ids=[_id(c) for c in GUARD_ARG_CASES])
def test_already_refused_constructor_argument_still_names_parameter_and_range(
        case: tuple) -> None:
    _refuses(case)


@pytest.mark.parametrize("env_id", [REACH, CHAIN, VORTEX])
def test_vector_env_checks_the_env_arguments_too(env_id: str) -> None:
    thrust = "max_force" if env_id == CHAIN else "max_thrust"
    with pytest.raises(ValueError, match=_pattern(thrust, POS)):
        gym.make_vec(env_id, num_envs=2, vectorization_mode="vector_entry_point",
                     **{thrust: INF})


OPTION_CASES: list[tuple[str, dict[str, Any], str, str]] = [
    (REACH, {"mass": "2"}, "mass", REAL),
    (REACH, {"mass": True}, "mass", REAL),
    (REACH, {"mass": INF}, "mass", MASS),
    (REACH, {"mass": 1e-320}, "mass", MASS),
    (REACH, {"drag": "0.5"}, "drag", REAL),
    (REACH, {"drag": INF}, "drag", NONNEG),
    (REACH, {"target": [True, 0.0]}, "target", "real numbers"),
    (REACH, {"target": ["1", "0"]}, "target", "real numbers"),
    (REACH, {"target": np.array([1.0 + 1.0j, 0.0])}, "target", "real numbers"),
    (REACH, {"target": [[0.5, 1.0]]}, "target", r"shape \(2,\)"),
    (CHAIN, {"target": [True, 0.0]}, "target", "real numbers"),
    (CHAIN, {"stiffness": "250"}, "stiffness", REAL),
    (CHAIN, {"stiffness": INF}, "stiffness", NONNEG),
    (CHAIN, {"damping": True}, "damping", REAL),
    (CHAIN, {"friction": "0.5"}, "friction", REAL),
    (CHAIN, {"mass": INF}, "mass", MASS),
    (VORTEX, {"target": [False, 1.0]}, "target", "real numbers"),
    (VORTEX, {"field": "-2"}, "field", REAL),
    (VORTEX, {"field": True}, "field", REAL),
    (VORTEX, {"field": INF}, "field", FINITE),
    (VORTEX, {"vortex_strength": "1"}, "vortex_strength", REAL),
    (VORTEX, {"vortex_strength": np.float64(NAN)}, "vortex_strength", FINITE),
]


@pytest.mark.parametrize("case", OPTION_CASES, ids=[_id(c) for c in OPTION_CASES])
def test_bad_reset_option_names_option_and_range_and_changes_nothing(case: tuple) -> None:
    env_id, options, param, allowed = case
    env, twin = gym.make(env_id), gym.make(env_id)
    for e in (env, twin):
        e.reset(seed=3)
        e.step(np.full(e.action_space.shape, 0.5, dtype=np.float32))
    with pytest.raises(ValueError, match=rf"options\['{param}'\].*\bmust\b.*{allowed}"):
        env.reset(options=options)
    # nothing changed, not even the random stream: the two envs go on alike
    a = np.full(env.action_space.shape, -0.25, dtype=np.float32)
    assert np.array_equal(env.step(a)[0], twin.step(a)[0])
    assert np.array_equal(env.reset()[0], twin.reset()[0])


VEC_OPTION_CASES = [(REACH, {"mass": "2"}, "mass"), (CHAIN, {"target": [True, 0.0]}, "target"),
                    (VORTEX, {"vortex_strength": INF}, "vortex_strength")]


@pytest.mark.parametrize(("env_id", "options", "param"), VEC_OPTION_CASES)
def test_vector_env_bad_reset_option_changes_nothing(env_id: str, options: dict,
                                                     param: str) -> None:
    venv = gym.make_vec(env_id, num_envs=3, vectorization_mode="vector_entry_point",
                        max_episode_steps=4)
    twin = gym.make_vec(env_id, num_envs=3, vectorization_mode="vector_entry_point",
                        max_episode_steps=4)
    venv.reset(seed=0)
    twin.reset(seed=0)
    with pytest.raises(ValueError, match=rf"options\['{param}'\]"):
        venv.reset(seed=5, options=options)
    a = np.full(venv.action_space.shape, 0.5, dtype=np.float32)
    for _ in range(6):  # through the autoresets, which reuse the last accepted options
        assert np.array_equal(venv.step(a)[0], twin.step(a)[0])


# -- actions -----------------------------------------------------------------------------------
def _stepped_vec(env_id: str, n: int = 3) -> gym.vector.VectorEnv:
    venv = gym.make_vec(env_id, num_envs=n, vectorization_mode="vector_entry_point")
    venv.reset(seed=0)
    venv.step(np.full(venv.action_space.shape, 0.5, dtype=np.float32))
    return venv


def _vec_state(venv: gym.vector.VectorEnv) -> list[np.ndarray]:
    u = venv.unwrapped
    return [u.batch.Y.copy(), u.batch.t.copy(), u.batch.ctrl.copy(), u._act.copy(),
            u._steps.copy(), u._obs.copy()]


@pytest.mark.parametrize("shape", [(2, 3), (6,), (1, 6), (3, 2, 1), (3, 1, 2), (2,), (3, 3)])
def test_vector_env_refuses_wrong_shape_actions_and_leaves_state(shape: tuple) -> None:
    venv = _stepped_vec(CHAIN)  # 3 copies of action shape (2,)
    before = _vec_state(venv)
    for dtype in (np.float32, np.float64, np.int64):
        with pytest.raises(ValueError, match=rf"\bactions\b must have shape \(3, 2\).*, got "
                                             rf"{re.escape(str(shape))}"):
            venv.step(np.zeros(shape, dtype=dtype))
    with pytest.raises(ValueError, match=r"\bactions\b must have shape \(3, 2\)"):
        venv.step(np.zeros(shape).tolist())
    after = _vec_state(venv)
    assert all(np.array_equal(x, y) for x, y in zip(before, after, strict=True))


@pytest.mark.parametrize("env_id", [REACH, CHAIN, VORTEX])
@pytest.mark.parametrize("shape", ["1A", "A1", "2A", "scalar"])
def test_single_env_takes_exactly_one_action_shape(env_id: str, shape: str) -> None:
    env = gym.make(env_id)
    env.reset(seed=1)
    ps = env.unwrapped.system
    before = (ps.get_state(), ps.t, ps.control.copy())
    A = env.action_space.shape[0]
    bad = {"1A": (1, A), "A1": (A, 1), "2A": (2 * A,), "scalar": ()}[shape]
    with pytest.raises(ValueError, match=rf"\baction\b must have shape \({A},\), got"):
        env.step(np.zeros(bad, dtype=np.float32))
    assert np.array_equal(before[0], ps.get_state()) and before[1] == ps.t
    assert np.array_equal(before[2], ps.control)


@pytest.mark.parametrize("vector", [False, True])
@pytest.mark.parametrize("bad", ["complex", "complex_real_only", "bool", "bool_list", "str",
                                 "object"])
def test_actions_must_be_real_numbers(vector: bool, bad: str) -> None:
    if vector:
        env: Any = _stepped_vec(REACH)
        state = lambda: _vec_state(env)  # noqa: E731
    else:
        env = gym.make(REACH)
        env.reset(seed=0)
        ps = env.unwrapped.system
        state = lambda: [ps.get_state(), ps.control.copy()]  # noqa: E731
    shape = env.action_space.shape
    value: Any = {
        "complex": np.full(shape, 0.5 + 0.5j),
        "complex_real_only": np.zeros(shape, dtype=np.complex64),
        "bool": np.ones(shape, dtype=bool),
        "bool_list": np.ones(shape, dtype=bool).tolist(),
        "str": np.full(shape, "0.5"),
        "object": np.full(shape, None, dtype=object),
    }[bad]
    before = state()
    name = "actions" if vector else "action"
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # NumPy's ComplexWarning would be one
        with pytest.raises(ValueError, match=rf"\b{name}\b must be an array of real numbers"):
            env.step(value)
    assert all(np.array_equal(x, y) for x, y in zip(before, state(), strict=True))


def test_sb3_adapter_still_takes_n_by_a_actions() -> None:
    from particle_env.sb3 import make_sb3_vec_env

    env = make_sb3_vec_env(CHAIN, 3, seed=0)
    env.reset()
    obs, _, _, _ = env.step(np.zeros((3, 2), dtype=np.float32))
    assert obs.shape == (3, *env.observation_space.shape)
    with pytest.raises(ValueError, match=r"\bactions\b must have shape \(3, 2\)"):
        env.step(np.zeros((2, 3), dtype=np.float32))


# -- valid input of other real types -------------------------------------------------------
def _rollout(env: gym.Env, seed: int = 7, steps: int = 25) -> list[np.ndarray]:
    obs, _ = env.reset(seed=seed)
    acts = np.random.default_rng(seed).uniform(-1, 1, (steps, *env.action_space.shape))
    out = [obs]
    for a in acts.astype(np.float32):
        obs, reward, terminated, truncated, _ = env.step(a)
        out += [obs, np.array([reward, terminated, truncated])]
        if terminated or truncated:
            out.append(env.reset()[0])
    return out


@pytest.mark.parametrize("env_id", [REACH, CHAIN, VORTEX])
def test_float32_dt_is_taken_like_its_float64_value(env_id: str) -> None:
    dt32 = np.float32(0.05)
    a = _rollout(gym.make(env_id, dt=dt32))
    b = _rollout(gym.make(env_id, dt=float(dt32)))  # float32(0.05) != 0.05 exactly
    assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))
    assert gym.make(env_id, dt=dt32).unwrapped.dt == float(dt32)


def test_numpy_scalars_and_ranges_are_taken_like_python_numbers() -> None:
    np_kw = {"n_particles": np.int64(4), "dim": np.int64(3), "spacing": np.float32(0.125),
             "stiffness": np.array([100.0, 300.0]), "substeps": np.int32(4),
             "max_force": np.int64(5)}
    py_kw = {"n_particles": 4, "dim": 3, "spacing": 0.125, "stiffness": (100.0, 300.0),
             "substeps": 4, "max_force": 5.0}
    a = _rollout(gym.make(CHAIN, **np_kw))
    b = _rollout(gym.make(CHAIN, **py_kw))
    assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))


# -- the vector env's own arguments --------------------------------------------------------
VEC_CASES: list[tuple[dict[str, Any], str, str]] = [
    ({"num_envs": 2.5}, "num_envs", r"an integer in \[1, 2\*\*31\]"),  # silently became 2
    ({"num_envs": 0}, "num_envs", r"an integer in \[1, 2\*\*31\]"),
    ({"num_envs": True}, "num_envs", r"an integer in \[1, 2\*\*31\]"),
    ({"num_envs": "3"}, "num_envs", r"an integer in \[1, 2\*\*31\]"),
    # a MemoryError from NumPy, or an OverflowError for 10**400, before the cap
    ({"num_envs": 2**31 + 1}, "num_envs", r"an integer in \[1, 2\*\*31\], got 2147483649"),
    ({"num_envs": 10**400}, "num_envs", r"got an integer of 401 digits"),
    ({"max_episode_steps": 0}, "max_episode_steps", r"an integer in \[1, "),
    ({"max_episode_steps": -5}, "max_episode_steps", r"an integer in \[1, "),
    ({"max_episode_steps": 12.5}, "max_episode_steps", r"an integer in \[1, "),
    ({"max_episode_steps": True}, "max_episode_steps", r"an integer in \[1, "),
]


# refused before too (by sim.batch.BatchSystem): guards that the messages stay as good
GUARD_VEC_CASES: list[tuple[dict[str, Any], str, str]] = [
    ({"num_threads": 0}, "num_threads", r"an integer >= 1"),
    ({"num_threads": 2.0}, "num_threads", r"an integer >= 1"),
    ({"num_threads": True}, "num_threads", r"an integer >= 1"),
]


def _vec_id(case: tuple) -> str:
    return ",".join(f"{k}={v!r}" for k, v in case[0].items())


def _vec_refuses(env_id: str, case: tuple) -> None:
    kw, param, allowed = case
    with pytest.raises(ValueError, match=_pattern(param, allowed)):
        gym.make_vec(env_id, vectorization_mode="vector_entry_point", **{"num_envs": 3, **kw})


@pytest.mark.parametrize("case", VEC_CASES, ids=[_vec_id(c) for c in VEC_CASES])
@pytest.mark.parametrize("env_id", [REACH, CHAIN])
def test_bad_vector_env_argument_names_parameter_and_range(env_id: str, case: tuple) -> None:
    _vec_refuses(env_id, case)


@pytest.mark.parametrize("case", GUARD_VEC_CASES, ids=[_vec_id(c) for c in GUARD_VEC_CASES])
def test_already_refused_vector_env_argument_still_names_parameter_and_range(
        case: tuple) -> None:
    _vec_refuses(VORTEX, case)


def test_vector_env_integer_arguments_of_numpy_types_are_taken() -> None:
    venv = gym.make_vec(CHAIN, num_envs=np.int64(3), vectorization_mode="vector_entry_point",
                        max_episode_steps=np.int32(5), num_threads=np.int64(2))
    assert venv.unwrapped.num_envs == 3 and venv.unwrapped.max_episode_steps == 5
    assert venv.unwrapped.batch.num_threads == 2 and type(venv.unwrapped.batch.num_threads) is int
    venv.reset(seed=0)
    for _ in range(5):
        _, _, _, truncated, _ = venv.step(np.zeros((3, 2)))
    assert truncated.all()


# -- bounds that keep observations finite, and sizes (the fuzz report) ----------------------
HERD, MAGNET = particle_env.TornadoHerdEnv, particle_env.MagnetSteerEnv
LIFT, CLOTH = particle_env.ChainLiftEnv, particle_env.ClothFoldEnv
WALKER, ROPE = particle_env.SoftWalkerEnv, particle_env.RopeShapeEnv
CHAIN_ENV = particle_env.ChainReachEnv
BIG = r"in \(0, 100000\] \(m"  # a tenth of the state's divergence bound 1e6 m
SPEED = r"in \(0, 100000\] \(a tenth of the state's divergence bound"

# each was accepted as merely positive and gave NaN or inf observations or rewards
BOUND_CASES: list[tuple[type, dict[str, Any], str, str]] = [
    (HERD, {"half_size": 1e160}, "half_size", BIG),  # NaN obs and rewards, diverged False
    (HERD, {"half_size": 1.5e5, "spawn_half_size": 1.0}, "half_size", BIG),
    (HERD, {"scatter_radius": 1e300}, "scatter_radius", r"in \(0, half_size\] = \(0, 2\]"),
    (HERD, {"scatter_radius": 2.5}, "scatter_radius", r"in \(0, half_size\] = \(0, 2\]"),
    (MAGNET, {"half_size": 1e160}, "half_size", BIG),  # infinite distance, then NaN
    (MAGNET, {"thrust": 1e300}, "thrust", SPEED),  # non-finite observations
    (MAGNET, {"drag": 1e-300}, "drag", SPEED),
    (MAGNET, {"thrust": 2e5, "drag": 1.0}, "thrust", SPEED),
    (MAGNET, {"thrust": 1e-300, "drag": 1e300}, "thrust", SPEED),  # v0 underflows to 0
    (LIFT, {"spacing": 1e300}, "spacing",
     r"in \(0, 2\.94 / \(n_particles - 1\)\] = \(0, 0\.4202\] \(m: a chain at most 2\.94 m"),
    (LIFT, {"spacing": 1.0, "n_particles": 4}, "spacing", r"= \(0, 0\.9804\]"),
    (CHAIN_ENV, {"spacing": 1e300}, "spacing",
     r"in \(0, 100000 / \(n_particles - 1\)\] = \(0, 1\.429e\+04\] \(m: a chain at most "
     r"100000 m long"),
    (CHAIN_ENV, {"spacing": 2.5e4, "n_particles": 6}, "spacing", r"= \(0, 2e\+04\]"),
    (CLOTH, {"spacing": 1e300}, "spacing",
     r"in \(0, 1\.9 / \(n_side - 1\)\] = \(0, 0\.1727\] \(m: the flat cloth at most 1\.9 m"),
    (CLOTH, {"spacing": 0.7, "n_side": 4}, "spacing", r"= \(0, 0\.6333\]"),
    # the message named ``rest``, the springs' rest length that overflowed
    (WALKER, {"spacing": 1e300}, "spacing",
     r"in \(0, 100000 / \(columns \+ rows\)\] = \(0, 1\.25e\+04\]"),
    # sizes: OverflowError, NumPy's "Maximum allowed size exceeded" or a MemoryError before
    (CHAIN_ENV, {"n_particles": 2**70}, "n_particles", r"an integer in \[2, 2\*\*20\]"),
    (LIFT, {"n_particles": 10**400}, "n_particles", r"an integer in \[2, 2\*\*20\]"),
    (HERD, {"n_particles": 10**400}, "n_particles", r"an integer in \[1, 2\*\*20\]"),
    (ROPE, {"n_particles": 2**20 + 1}, "n_particles", r"an integer in \[3, 2\*\*20\]"),
    (CLOTH, {"n_side": 1026}, "n_side", r"an integer in \[4, 1024\]"),
    (CLOTH, {"n_side": 2**70}, "n_side", r"an integer in \[4, 1024\]"),
]


def _cls_id(case: tuple) -> str:
    cls, kw, _, _ = case
    text = "-".join(f"{k}={v!r}" if len(repr(v)) < 12 else f"{k}=big" for k, v in kw.items())
    return f"{cls.__name__[:-3]}-{text}"


@pytest.mark.parametrize("case", BOUND_CASES, ids=[_cls_id(c) for c in BOUND_CASES])
def test_argument_beyond_its_finite_bound_names_parameter_and_range(case: tuple) -> None:
    cls, kw, param, allowed = case
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(ValueError, match=_pattern(param, allowed)) as err:
            cls(**kw)
    assert str(err.value).startswith(param) or " / " in str(err.value), err.value


AT_THE_BOUNDS: list[tuple[type, dict[str, Any]]] = [
    (HERD, {"half_size": 1e5, "spawn_half_size": 1e5, "scatter_radius": 1e5}),
    (MAGNET, {"half_size": 1e5, "thrust": 1e5, "drag": 1.0}),
    (LIFT, {"spacing": particle_env.chain_lift.MAX_LENGTH / 7}),
    (CHAIN_ENV, {"spacing": particle_env.chain_reach.MAX_LENGTH / 7}),
    (CLOTH, {"spacing": 1.9 / 11}),
    (WALKER, {"spacing": 1.25e4}),
]


@pytest.mark.parametrize(("cls", "kw"), AT_THE_BOUNDS,
                         ids=[c.__name__ for c, _ in AT_THE_BOUNDS])
def test_at_the_bounds_observations_and_rewards_stay_finite(cls: type, kw: dict) -> None:
    env = cls(**kw)
    obs, _ = env.reset(seed=0)
    assert np.isfinite(obs).all() and env.observation_space.contains(obs)
    rng = np.random.default_rng(0)
    for _ in range(3):
        obs, reward, _, _, info = env.step(rng.uniform(-1, 1, env.action_space.shape)
                                           .astype(np.float32))
        assert np.isfinite(obs).all() and env.observation_space.contains(obs)
        assert math.isfinite(reward) and math.isfinite(info["distance"])
        assert not info["diverged"]
