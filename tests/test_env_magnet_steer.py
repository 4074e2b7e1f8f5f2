"""``MagnetSteer-v0``: the field turns the particle on the circle physics says and the thrust
holds its speed, waypoints count in order only, one field setter call per step, the vector env
through autoresets, pickling mid-course, rendering of the field and the waypoints, bad input,
divergence, and that the scripted pursuit solves the task where random fields do not."""

from __future__ import annotations

import math
import os
import pickle
import warnings

import gymnasium as gym
import numpy as np
import pytest
from env_checks import (
    assert_human_mode_runs,
    assert_pickle_continues_to_success,
    assert_seeded_runs_repeat,
    assert_vector_pickle_continues,
    vector_matches_singles,
)
from gymnasium.utils.env_checker import check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import particle_env
from particle_env import PhysicsDivergenceWarning
from particle_env import magnet_steer as ms
from particle_env._render import BACKGROUND, TARGET
from sim.batch import BatchSystem
from sim.kernels.layout import PP_QB
from train.controllers import CONTROLLERS
from train.evaluate import random_policy, rollout

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("SDL_AUDIODRIVER", "dummy")

ID = particle_env.MAGNET_STEER_ID
SCRIPTED = CONTROLLERS["MagnetSteer-v0"]  # pure pursuit, obs (B, O) -> actions (B, 1)
FAR = np.array([[1.8, 1.8], [-1.8, 1.8], [1.8, -1.8]])  # waypoints off the tested paths
SQUARE = np.array([[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0]])


def act(a: float) -> np.ndarray:
    return np.array([a], dtype=np.float32)


def scripted(obs: np.ndarray) -> np.ndarray:
    """The scripted controller on one observation."""
    return SCRIPTED(obs[None])[0]


def place(env: gym.Env, x: np.ndarray, v: np.ndarray) -> None:
    """Put the particle at ``x`` (m) with velocity ``v`` (m/s)."""
    env.unwrapped.system.x = np.asarray(x, dtype=np.float64)[None]
    env.unwrapped.system.v = np.asarray(v, dtype=np.float64)[None]


def test_checkers_and_human_mode() -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(gym.make(ID, render_mode="rgb_array").unwrapped)
        sb3_check_env(gym.make(ID), warn=True)
        check_env(gym.make(ID, charge=-2.0, max_field=0.5, half_size=3.0).unwrapped)
    assert_human_mode_runs(ID)


def test_spaces_defaults_and_start() -> None:
    env = gym.make(ID)
    u = env.unwrapped
    assert env.observation_space.shape == (16,) and env.action_space.shape == (1,)
    assert env.observation_space.dtype == np.float32
    assert np.isfinite(env.observation_space.low).all()
    assert np.isfinite(env.observation_space.high).all()
    assert u.default_max_episode_steps == 250
    assert u.speed == 1.0 and u.min_radius == pytest.approx(1.0 / 1.5)
    inner = u.half_size - u.margin
    for seed in range(20):
        obs, info = env.reset(seed=seed)
        task = u.task_state
        wps = task[ms.T_WAYPOINTS:ms.T_INDEX].reshape(3, 2)
        x, v = obs[:2].astype(np.float64), obs[2:4].astype(np.float64)
        assert np.abs(x).max() <= inner and np.abs(wps).max() <= inner
        assert np.linalg.norm(v) == pytest.approx(1.0, abs=1e-6)  # at cruising speed
        assert np.linalg.norm(wps[0] - x) >= 1.5 - 1e-6
        assert np.linalg.norm(np.diff(wps, axis=0), axis=1).min() >= 1.5
        assert task[ms.T_INDEX] == 0 and task[ms.T_FIELD] == 0 and obs[15] == 0
        assert np.array_equal(obs[12:15], [1, 0, 0])
        assert np.allclose(obs[4:6], wps[0] - x, atol=1e-6)
        assert np.allclose(obs[8:10], wps[1] - x, atol=1e-6)
        # the particle frame: ahead along v, left of it; the same distance
        heading = v / np.linalg.norm(v)
        rel = wps[0] - x
        assert obs[6] == pytest.approx(rel @ heading, abs=1e-5)
        assert obs[7] == pytest.approx(heading[0] * rel[1] - heading[1] * rel[0], abs=1e-5)
        assert info["distance"] == pytest.approx(np.linalg.norm(rel), abs=1e-6)
        assert u._batch.pp[0, PP_QB + 2, 0] == 0.0  # no field at a start (q B row, z)


def test_registered_time_limit() -> None:
    # registered with the class's time limit (25 s; the scripted course takes 100 steps)
    assert gym.make(ID).spec.max_episode_steps == ms.MagnetSteerEnv.default_max_episode_steps
    venv = gym.make_vec(ID, num_envs=2, vectorization_mode="vector_entry_point")
    assert venv.unwrapped.max_episode_steps == 250


@pytest.mark.parametrize("a", [1.0, -1.0, 0.75])
def test_field_turns_the_particle_on_a_circle_of_radius_m_v_over_q_b(a: float) -> None:
    # a faint thrust and drag (the same cruising speed): the Lorentz force alone
    env = gym.make(ID, thrust=1e-9, drag=1e-9)
    env.reset(seed=0, options={"position": [0.0, 0.0], "heading": 0.0, "waypoints": FAR})
    u = env.unwrapped
    B = a * u.max_field
    R = u.mass * u.speed / (u.charge * abs(B))  # 0.67 m at the full field
    centre = np.array([0.0, -R if B > 0 else R])  # B > 0: clockwise for a positive charge
    period = 2.0 * math.pi * u.mass / (u.charge * abs(B))
    steps = round(period / u.dt)
    xs = []
    for _ in range(steps):
        obs, *_ = env.step(act(a))
        xs.append(u.system.x[0].copy())
        # RK4 loses (omega h)^6 / 144 of the speed per substep: 2.5e-9 per step at full field
        assert np.linalg.norm(u.system.v[0]) == pytest.approx(u.speed, rel=1e-6)
    xs = np.array(xs)
    assert np.abs(np.linalg.norm(xs - centre, axis=1) - R).max() < 1e-6
    assert np.sign(xs[0, 1]) == -np.sign(B)  # the turn's sense
    # one period brings it round to the start, up to the period's rounding to whole steps
    angle = (steps * u.dt - period) / period * 2.0 * math.pi
    assert np.linalg.norm(xs[-1]) == pytest.approx(2.0 * R * abs(math.sin(angle / 2)), abs=1e-5)
    assert obs[15] == np.float32(a)  # the observed field


def test_with_the_thrust_the_full_turn_keeps_the_speed_within_half_a_percent() -> None:
    env = gym.make(ID)
    env.reset(seed=0, options={"position": [0.0, 0.0], "heading": 0.0, "waypoints": FAR})
    u = env.unwrapped
    speeds, xs = [], []
    for _ in range(200):  # 20 s, five turns at the full field
        env.step(act(1.0))
        speeds.append(np.linalg.norm(u.system.v[0]))
        xs.append(u.system.x[0].copy())
    # the thrust, fixed over a step, lags the turning velocity by omega dt / 2 on average
    lag = 0.5 * u.charge * u.max_field / u.mass * u.dt
    assert np.array(speeds[50:]) == pytest.approx(u.speed * math.cos(lag), rel=1e-3)
    # it also pushes a little outwards: a circle a few percent wider than m v / (q B)
    r = 0.5 * np.ptp(np.array(xs[100:]), axis=0)
    assert r == pytest.approx(u.min_radius, rel=0.05)


def test_thrust_along_the_velocity_settles_the_speed_at_thrust_over_drag() -> None:
    env = gym.make(ID)
    env.reset(seed=0, options={"position": [-1.5, 0.0], "heading": 0.0, "waypoints": FAR})
    u = env.unwrapped
    place(env, [-1.5, 0.0], [0.2, 0.0])
    for k in range(1, 11):
        obs, *_ = env.step(act(0.0))
        # m dv/dt = thrust - drag v, held along the velocity: v0 - (v0 - 0.2) exp(-drag t / m)
        expected = u.speed - (u.speed - 0.2) * math.exp(-u.drag * k * u.dt / u.mass)
        assert obs[2] == pytest.approx(expected, rel=1e-6) and obs[3] == 0.0
    # the control force is the thrust along the velocity at the start of the step
    v = np.array([0.6, -0.8])
    place(env, [0.0, 0.0], v)
    env.step(act(0.3))
    assert np.allclose(u._batch.ctrl[0, 0], u.thrust * v, rtol=0, atol=1e-15)
    assert u._batch.pp[0, PP_QB + 2, 0] == pytest.approx(0.3 * u.max_field * u.charge, rel=1e-6)


def test_waypoints_count_in_order_with_progress_bonuses_and_success() -> None:
    env = gym.make(ID)
    obs, info = env.reset(seed=0, options={"position": [0.0, 1.5], "heading": math.pi,
                                           "waypoints": SQUARE})
    u = env.unwrapped
    before = info["distance"]
    obs, reward, term, trunc, info = env.step(act(0.5))  # an ordinary step
    assert info["reward_dist"] == pytest.approx(before - info["distance"], abs=1e-12)
    assert info["reward_ctrl"] == pytest.approx(-0.01 * 0.25)
    assert info["reward_waypoint"] == 0 and info["waypoints_passed"] == 0
    assert reward == pytest.approx(info["reward_dist"] + info["reward_ctrl"])
    v = np.array([0.0, 1.0])
    # out of order (the 2nd, the 3rd first) counts nothing; in order each counts once
    for j, (point, passed, new) in enumerate(((SQUARE[1], 0, False), (SQUARE[2], 0, False),
                                              (SQUARE[0], 1, True), (SQUARE[2], 1, False),
                                              (SQUARE[1], 2, True))):
        place(env, point, v)  # ends the step 0.1 m away: inside the 0.2 m radius
        last = u.task_state[ms.T_DIST]
        obs, reward, term, trunc, info = env.step(act(0.0))
        assert info["waypoints_passed"] == passed == u.task_state[ms.T_INDEX], j
        assert info["reward_waypoint"] == (1.0 if new else 0.0)
        assert not term and not info["is_success"]
        assert np.array_equal(obs[12:15], np.eye(3)[passed])
        assert np.array_equal(u.target, SQUARE[passed])
        if new:  # the progress on the passing step is towards the waypoint passed
            d = np.linalg.norm(obs[:2].astype(np.float64) - SQUARE[passed - 1])
            assert info["reward_dist"] == pytest.approx(last - d, abs=1e-6)
    place(env, SQUARE[2], v)
    obs, reward, term, trunc, info = env.step(act(0.0))
    assert term and info["is_success"] and not trunc and info["waypoints_passed"] == 3
    assert info["reward_waypoint"] == 1.0 and info["reward_success"] == 5.0
    assert reward == pytest.approx(info["reward_dist"] + 1.0 + 5.0)
    assert np.array_equal(obs[12:15], [0, 0, 0])
    env.reset()
    assert u.task_state[ms.T_INDEX] == 0


def test_one_field_setter_call_per_step_for_the_whole_batch(
        monkeypatch: pytest.MonkeyPatch) -> None:
    calls: list[tuple[np.ndarray, np.ndarray]] = []
    original = BatchSystem.set_magnetic_field

    def counting(self: BatchSystem, b: object, B: object) -> None:
        calls.append((np.array(b), np.array(B)))
        original(self, b, B)

    venv = gym.make_vec(ID, num_envs=8, vectorization_mode="vector_entry_point")
    venv.reset(seed=0)
    monkeypatch.setattr(BatchSystem, "set_magnetic_field", counting)
    actions = np.linspace(-1.0, 1.0, 8, dtype=np.float32)[:, None]
    for _ in range(5):
        venv.step(actions)
    assert len(calls) == 5
    fields = 1.5 * actions[:, 0].astype(np.float64)  # max_field * a (T), one per copy
    assert all(np.array_equal(b, np.arange(8)) and np.array_equal(B, fields) for b, B in calls)


def test_reset_options_and_validation() -> None:
    env = gym.make(ID)
    obs, _ = env.reset(seed=0, options={"waypoints": SQUARE, "position": [0.5, 0.25],
                                        "heading": math.pi / 2})
    assert np.allclose(obs[:4], [0.5, 0.25, 0.0, 1.0], atol=1e-6)
    assert np.array_equal(env.unwrapped.target, SQUARE[0])
    for options, name in (({"target": [0.0, 0.0]}, "unknown reset options"),
                          ({"waypoints": np.zeros((2, 2))}, "waypoints"),
                          ({"waypoints": [[2.5, 0.0], [0.0, 0.0], [1.0, 1.0]]}, "waypoints"),
                          ({"position": [0.0, -2.0]}, "position"),
                          ({"heading": np.nan}, "heading"), ({"heading": "north"}, "heading")):
        with pytest.raises(ValueError, match=name):
            env.reset(options=options)
    for kw, name in (({"half_size": 0.0}, "half_size"), ({"margin": 2.0}, "margin"),
                     ({"margin": -0.1}, "margin"), ({"min_separation": 1.7}, "min_separation"),
                     ({"waypoint_radius": 0.0}, "waypoint_radius"), ({"charge": 0.0}, "charge"),
                     ({"max_field": -1.0}, "max_field"), ({"thrust": np.nan}, "thrust"),
                     ({"drag": 0.0}, "drag"), ({"mass": 0.0}, "mass"),
                     ({"restitution": 1.5}, "restitution"), ({"ctrl_cost": -1.0}, "ctrl_cost"),
                     ({"success_bonus": True}, "success_bonus"), ({"substeps": 0}, "substeps"),
                     ({"integrator": "rk45"}, "integrator"), ({"dt": 0.0}, "dt"),
                     ({"charge": 1e300, "max_field": 1e10}, "charge")):
        with pytest.raises(ValueError, match=rf"\b{name}\b.*must"):
            ms.MagnetSteerEnv(**kw)
    # the allowed range is named
    with pytest.raises(ValueError, match=r"in \[0, 1.6\]"):
        ms.MagnetSteerEnv(min_separation=1.7)


@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_non_finite_action_raises_and_changes_nothing(bad: float) -> None:
    env = gym.make(ID)
    env.reset(seed=0)
    env.step(act(0.7))
    u = env.unwrapped
    before = (u.system.get_state(), u.task_state, u._batch.pp.copy(), u._batch.ctrl.copy())
    with pytest.raises(ValueError, match="finite"):
        env.step(act(bad))
    after = (u.system.get_state(), u.task_state, u._batch.pp, u._batch.ctrl)
    assert all(np.array_equal(x, y) for x, y in zip(before, after, strict=True))
    venv = gym.make_vec(ID, num_envs=3, vectorization_mode="vector_entry_point")
    venv.reset(seed=0)
    a = np.zeros((3, 1), dtype=np.float32)
    a[1, 0] = bad
    with pytest.raises(ValueError, match="finite"):
        venv.step(a)
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros(2, dtype=np.float32))


def test_divergence_truncates() -> None:
    env = gym.make(ID, max_field=1e4)  # omega h = 500: far beyond RK4's bound
    env.reset(seed=0)
    with pytest.warns(PhysicsDivergenceWarning, match=r"h\*omega = 500.*stable_dt"):
        for _ in range(50):
            obs, _, terminated, truncated, info = env.step(act(1.0))
            if truncated:
                break
    assert truncated and info["diverged"] and not terminated
    assert env.observation_space.contains(obs)


def _scripted_vector_run(autoreset_mode: gym.vector.AutoresetMode, steps: int = 240,
                         limit: int = 110) -> None:
    """The vector env, driven by the scripted controller with a little noise through
    successes, time limits and autoresets, equals single envs seeded alike, task states
    (waypoints, index, distance, field) included."""
    noise = np.random.default_rng(0).normal(scale=0.1, size=(steps, 4, 1))
    ends = vector_matches_singles(
        ID, lambda obs, k: (SCRIPTED(obs) + noise[k]).astype(np.float32), n=4,
        steps=steps, limit=limit, mode=autoreset_mode)
    assert ends["success"] >= 2 and ends["limit"] >= 1


@pytest.mark.parametrize("mode", [gym.vector.AutoresetMode.NEXT_STEP,
                                  gym.vector.AutoresetMode.SAME_STEP])
def test_vector_env_equals_single_envs_through_successes_and_autoresets(
        mode: gym.vector.AutoresetMode) -> None:
    _scripted_vector_run(mode)


def test_seeded_runs_repeat() -> None:
    assert_seeded_runs_repeat(ID, 40)


def test_pickle_mid_course_continues_identically() -> None:
    env = gym.make(ID)
    obs, _ = env.reset(seed=1_000_000)
    while env.unwrapped.task_state[ms.T_INDEX] < 1:
        obs, _, terminated, truncated, _ = env.step(scripted(obs))
        assert not (terminated or truncated)
    obs, *_ = env.step(scripted(obs))  # a field set: the clone must carry it
    clone = pickle.loads(pickle.dumps(env))  # carries the scene the actions set
    assert np.array_equal(clone.unwrapped._batch.pp, env.unwrapped._batch.pp)
    assert_pickle_continues_to_success(env, obs, scripted)  # on to a success, alike


def test_vector_env_pickles_mid_episode() -> None:
    venv = gym.make_vec(ID, num_envs=3, vectorization_mode="vector_entry_point").unwrapped
    obs, _ = venv.reset(seed=7)
    for _ in range(40):
        obs = venv.step(SCRIPTED(obs))[0]
    assert_vector_pickle_continues(venv, obs, SCRIPTED, 80)


def _pixels(frame: np.ndarray, color: tuple[int, ...]) -> np.ndarray:
    return np.argwhere(np.all(frame == color, axis=-1))


def test_rgb_array_shows_the_field_and_the_waypoints_in_order() -> None:
    env = gym.make(ID, render_mode="rgb_array")
    env.reset(seed=0, options={"position": [-1.5, 1.5], "heading": 0.0, "waypoints": SQUARE})
    u = env.unwrapped
    canvas = u._canvas
    frames = {}
    for a in (1.0, -1.0, 0.0, 0.3):
        env.step(act(a))
        frames[a] = env.render()
    w, h = u.frame_size
    assert frames[0.0].shape == (h, w, 3) and frames[0.0].dtype == np.uint8
    canvas = u._canvas
    row, col = (int(v) for v in canvas.to_px(np.array([0.0, 0.5]))[::-1])  # empty box floor
    assert tuple(frames[0.0][row, col]) == BACKGROUND  # no field: no tint
    out, into, weak = (frames[a][row, col].astype(int) for a in (1.0, -1.0, 0.3))
    assert out[2] > out[0] + 30 and into[0] > into[2] + 30  # blue out of the page, red into it
    assert abs(weak - np.array(BACKGROUND)).sum() < abs(out - np.array(BACKGROUND)).sum()
    # the field's marks: dots and crosses in the tint's darker shade, absent without a field
    assert len(_pixels(frames[1.0], tuple(int(0.6 * v) for v in ms.FIELD_OUT))) > 50
    assert len(_pixels(frames[-1.0], tuple(int(0.6 * v) for v in ms.FIELD_IN))) > 50
    assert len(_pixels(frames[0.0], tuple(int(0.6 * v) for v in ms.FIELD_OUT))) == 0

    def centre(frame: np.ndarray, color: tuple[int, ...]) -> np.ndarray:
        return _pixels(frame, color)[:, ::-1].mean(axis=0)  # (column, row)

    frame = frames[0.0]
    assert np.allclose(centre(frame, TARGET), canvas.to_px(SQUARE[0]), atol=1.5)
    later = _pixels(frame, ms.LATER)[:, ::-1]
    assert np.abs(later - canvas.to_px(SQUARE[1])).max(axis=1).min() < 1.0
    assert np.abs(later - canvas.to_px(SQUARE[2])).max(axis=1).min() < 1.0
    place(env, SQUARE[0], [0.0, 1.0])
    env.step(act(0.0))
    passed = env.render()
    col, row = canvas.to_px(SQUARE[0])
    r_px = u.waypoint_radius * canvas.scale
    # the passed one is a grey disk (below its number dot; the particle left it upwards)
    disk = passed[int(row + 3):int(row + 0.6 * r_px), int(col - r_px / 2):int(col + r_px / 2)]
    assert disk.size and np.all(disk == ms.DONE, axis=-1).all()
    assert np.allclose(centre(passed, TARGET), canvas.to_px(SQUARE[1]), atol=1.5)
    venv = gym.make_vec(ID, num_envs=2, vectorization_mode="vector_entry_point",
                        render_mode="rgb_array")
    venv.reset(seed=0)
    vframes = venv.render()
    assert len(vframes) == 2 and all(len(_pixels(f, TARGET)) > 20 for f in vframes)
    assert not np.array_equal(vframes[0], vframes[1])


def test_scripted_controller_solves_and_random_policy_does_not() -> None:
    episodes, seed = 10, 1_000_000
    solved = rollout("MagnetSteer-v0", {}, SCRIPTED, episodes, seed)
    assert solved["success_rate"] == 1.0 and solved["mean_length"] < 150
    space = gym.make(ID).action_space
    rand = rollout("MagnetSteer-v0", {}, random_policy(space, seed), episodes, seed)
    assert rand["success_rate"] == 0.0
    assert solved["mean_return"] > rand["mean_return"] + 5.0
