"""``SoftWalker-v0``: muscles set their springs' rest lengths and so change the body's shape, the
forward reward and the success and flip accounting, the clock, the vector env through successes
and autoresets, pickling mid-stride, rendering of the muscles and the goal, bad input,
divergence, and that the task is solvable by the scripted gait but not by chance."""

from __future__ import annotations

import os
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
from particle_env import soft_walker as sw
from particle_env._render import TARGET
from sim.kernels.layout import SP_REST
from train.controllers import CONTROLLERS
from train.evaluate import random_policy, rollout

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("SDL_AUDIODRIVER", "dummy")

ID = particle_env.SOFT_WALKER_ID
SCRIPTED = CONTROLLERS["SoftWalker-v0"]  # the scripted gait, obs (B, O) -> actions (B, M)
N, M = 15, 8  # particles and muscles of the default body
OBS = 4 * N + M + 7
FRACTIONS = slice(4 * N + 4, 4 * N + 4 + M)  # the muscles' rest fractions in the observation
PROGRESS = 4 * N + M + 4  # travelled / goal_distance
FLIPPED = 4 * N + 3


def scripted(obs: np.ndarray) -> np.ndarray:
    """The scripted gait on one observation."""
    return SCRIPTED(obs[None])[0].astype(np.float32)


def com(env: gym.Env) -> np.ndarray:
    """The body's centre of mass (m), ``(2,)`` (equal masses: the mean position)."""
    return env.unwrapped.system.x.mean(axis=0)


def row_span(env: gym.Env, row: int) -> float:
    """The length (m) of lattice row ``row``, first to last particle along x."""
    u = env.unwrapped
    nx = u.shape[0]
    x = u.system.x[row * nx:(row + 1) * nx, 0]
    return float(x[-1] - x[0])


def test_checkers_and_human_mode() -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(gym.make(ID, render_mode="rgb_array").unwrapped)
        sb3_check_env(gym.make(ID), warn=True)
        check_env(gym.make(ID, shape=(3, 2), muscles="diagonal", stiffness=(60.0, 100.0),
                           friction=(0.5, 1.0)).unwrapped)
    assert_human_mode_runs(ID)


def test_spaces_and_defaults() -> None:
    env = gym.make(ID)
    u = env.unwrapped
    assert env.observation_space.shape == (OBS,) and env.action_space.shape == (M,)
    assert env.observation_space.dtype == np.float32
    assert np.isfinite(env.observation_space.low).all()
    assert np.isfinite(env.observation_space.high).all()
    assert u.default_max_episode_steps == 500  # 20 s; the vector env's default limit
    venv = gym.make_vec(ID, num_envs=2, vectorization_mode="vector_entry_point")
    assert venv.unwrapped.max_episode_steps == 500
    # the default muscles: the bottom row's horizontal springs, then the top row's
    assert u.springs[u.muscles].tolist() == [[0, 1], [1, 2], [2, 3], [3, 4],
                                             [10, 11], [11, 12], [12, 13], [13, 14]]
    assert u.springs.shape == (12 + 10 + 16, 2)  # horizontal, vertical, two diagonals a cell
    obs, info = env.reset(seed=0)
    assert env.observation_space.contains(obs)
    rel = obs[:2 * N].reshape(N, 2)
    assert np.allclose(rel.mean(axis=0), 0.0, atol=1e-6)  # positions relative to the COM
    assert np.all(u.system.x[:5, 1] == 0.0)  # the bottom row stands on the floor
    assert np.all(obs[FRACTIONS] == 1.0) and obs[PROGRESS] == 0.0 and obs[FLIPPED] == 0.0
    assert np.array_equal(obs[-2:], [0.0, 1.0])  # the clock at phase 0
    assert abs(com(env)[0]) <= 0.11 and info["distance"] == pytest.approx(3.0)
    assert u.target[0] == pytest.approx(com(env)[0] + 3.0)
    # the start is randomised
    assert not np.array_equal(obs, env.reset(seed=1)[0])


def test_stable_step_is_within_the_documented_bound() -> None:
    u = gym.make(ID).unwrapped
    h = u.dt / u.substeps
    bound = u.system.stable_dt("symplectic_euler")
    assert bound == pytest.approx(0.0154, abs=5e-4)  # the docstring's 15.4 ms
    assert h <= 0.9 * bound


def test_actions_set_the_muscles_rest_lengths_and_nothing_else() -> None:
    env = gym.make(ID)
    env.reset(seed=0)
    u = env.unwrapped
    rest0 = u._batch.sp_par[0, SP_REST].copy()
    a = np.linspace(-1.0, 1.0, M).astype(np.float32)
    a[0] = 3.0  # clipped to 1
    obs = env.step(a)[0]
    rest = u._batch.sp_par[0, SP_REST]
    frac = 1.0 + 0.25 * np.clip(a.astype(np.float64), -1.0, 1.0)
    assert np.array_equal(rest[u.muscles], rest0[u.muscles] * frac)
    assert rest0[u.muscles] == pytest.approx(0.2)
    others = np.setdiff1d(np.arange(u.springs.shape[0]), u.muscles)
    assert np.array_equal(rest[others], rest0[others])
    assert np.allclose(obs[FRACTIONS], frac) and obs[FRACTIONS][0] == 1.25
    assert np.array_equal(u.task_state[sw.T_REST:], frac)
    env.reset(seed=0)  # the muscles start at their nominal lengths again
    assert np.array_equal(u._batch.sp_par[0, SP_REST], rest0)


def test_muscles_change_the_bodys_shape() -> None:
    """Both rows contracted shorten the body, both extended lengthen it; the bottom row
    contracted against the top one extended bends it (the top row longer)."""
    spans = {}
    for name, a in (("short", -np.ones(M)), ("long", np.ones(M)),
                    ("bent", np.r_[-np.ones(4), np.ones(4)])):
        env = gym.make(ID)
        env.reset(seed=0)
        for _ in range(40):
            env.step(a.astype(np.float32))
        spans[name] = (row_span(env, 0), row_span(env, 2))
    nominal = 0.8
    assert spans["short"][0] < 0.9 * nominal and spans["short"][1] < 0.9 * nominal
    assert spans["long"][0] > 1.1 * nominal and spans["long"][1] > 1.1 * nominal
    assert spans["bent"][1] - spans["bent"][0] > 0.2 * nominal


def test_forward_reward_control_cost_and_success() -> None:
    env = gym.make(ID, ctrl_cost=0.01)
    env.reset(seed=2)
    u = env.unwrapped
    start = com(env)[0]
    total = 0.0
    a = np.full(M, 0.5, dtype=np.float32)
    for _ in range(5):
        before = com(env)[0]
        obs, reward, terminated, truncated, info = env.step(a)
        dx = com(env)[0] - before
        assert info["reward_dist"] == pytest.approx(10.0 * dx, abs=1e-12)
        assert info["reward_ctrl"] == pytest.approx(-0.01 * M * 0.25)
        assert reward == pytest.approx(info["reward_dist"] + info["reward_ctrl"])
        total += info["reward_dist"]
        assert not terminated and not info["is_success"]
    travelled = com(env)[0] - start
    assert total == pytest.approx(10.0 * travelled, abs=1e-9)  # the terms telescope
    assert info["travelled"] == pytest.approx(travelled)
    assert info["distance"] == pytest.approx(3.0 - travelled)
    assert obs[PROGRESS] == pytest.approx(travelled / 3.0, abs=1e-6)
    # carried 2.9 m on: not yet there; 0.2 m more: success
    for shift, success in ((2.9 - travelled, False), (0.2, True)):
        u.system.x = u.system.x + np.array([shift, 0.0])
        obs, reward, terminated, truncated, info = env.step(np.zeros(M, dtype=np.float32))
        assert terminated == success == info["is_success"] and not truncated
    assert info["reward_success"] == 10.0 and info["travelled"] >= 3.0
    assert reward == pytest.approx(info["reward_dist"] + 10.0)
    assert obs[PROGRESS] == 1.0


def test_a_flip_is_latched_forbids_success_and_stops_the_forward_reward() -> None:
    env = gym.make(ID)
    env.reset(seed=0)
    u = env.unwrapped
    zero = np.zeros(M, dtype=np.float32)
    x = u.system.x.copy()
    th = np.radians(80.0)  # tipped 80 degrees forward, nearly on its side: not flipped
    tilted = x @ np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
    u.system.x = tilted - np.array([0.0, tilted[:, 1].min()])
    obs, _, _, _, info = env.step(zero)
    up = u.system.x[10:].mean(axis=0) - u.system.x[:5].mean(axis=0)
    assert up[1] > 0.0 and info["flipped"] == 0.0 and obs[FLIPPED] == 0.0
    flipped = x.copy()
    flipped[:, 1] = x[:, 1].max() - x[:, 1]  # upside down: the top row on the floor
    u.system.x = flipped
    obs, reward, terminated, _, info = env.step(zero)
    assert info["flipped"] == 1.0 and obs[FLIPPED] == 1.0 and info["reward_dist"] == 0.0
    assert u.task_state[sw.T_FLIPPED] == 1.0 and reward == 0.0 and not terminated
    u.system.x = x  # upright again, and carried past the goal: the flip still counts
    for _ in range(2):
        u.system.x = u.system.x + np.array([2.0, 0.0])
        obs, _, terminated, _, info = env.step(zero)
        assert info["travelled"] > 1.9 and not terminated and not info["is_success"]
        assert info["flipped"] == 1.0 and info["reward_dist"] == 0.0
    env.reset()
    assert u.task_state[sw.T_FLIPPED] == 0.0  # a reset clears the latch


def test_clock_runs_with_the_steps() -> None:
    env = gym.make(ID, clock_period=0.2)
    obs, _ = env.reset(seed=0)
    for k in range(1, 8):
        obs = env.step(np.zeros(M, dtype=np.float32))[0]
        phase = 2.0 * np.pi * k * 0.04 / 0.2
        assert obs[-2:] == pytest.approx([np.sin(phase), np.cos(phase)], abs=1e-6)


def test_muscle_sets_and_shapes() -> None:
    for muscles, count in (("horizontal", 12), ("vertical", 10), ("diagonal", 16),
                           ("structural", 22), ("all", 38), ([0, 5, 30], 3)):
        env = gym.make(ID, muscles=muscles)
        assert env.action_space.shape == (count,)
        assert env.observation_space.shape == (4 * N + count + 7,)
    u = gym.make(ID, shape=(4, 2), muscles=[0, 2]).unwrapped
    assert u.springs[u.muscles].tolist() == [[0, 1], [2, 3]]
    assert u.n_particles == 8 and u.springs.shape[0] == 3 * 2 + 4 + 2 * 3


def test_reset_options_and_validation() -> None:
    env = gym.make(ID)
    env.reset(seed=0, options={"goal_distance": 1.5, "friction": 0.3, "stiffness": 100.0})
    u = env.unwrapped
    assert u.target[0] == pytest.approx(com(env)[0] + 1.5)
    assert u.task_state[sw.T_GOAL] == 1.5 and u._batch.sp_par[0, 0, 0] == 100.0
    env.reset(seed=0)
    assert u.task_state[sw.T_GOAL] == 3.0
    with pytest.raises(ValueError, match="no target option"):
        env.reset(options={"target": [1.0, 0.0]})
    with pytest.raises(ValueError, match="unknown reset options"):
        env.reset(options={"shape": (3, 3)})
    with pytest.raises(ValueError, match=r"goal_distance.*must"):
        env.reset(options={"goal_distance": 0.0})
    for kw, name in (({"shape": (1, 3)}, "shape"), ({"shape": (5,)}, "shape"),
                     ({"shape": (5, 2.0)}, "shape"), ({"shape": (33, 3)}, "shape"),
                     ({"muscles": "legs"}, "muscles"), ({"muscles": []}, "muscles"),
                     ({"muscles": [0, 0]}, "muscles"), ({"muscles": [38]}, "muscles"),
                     ({"muscles": [0.5]}, "muscles"), ({"spacing": np.nan}, "spacing"),
                     ({"goal_distance": -1.0}, "goal_distance"),
                     ({"clock_period": 0.0}, "clock_period"),
                     ({"stiffness": (5.0, 1.0)}, "stiffness"), ({"mass": 0.0}, "mass"),
                     ({"friction": -0.1}, "friction"), ({"ctrl_cost": -1.0}, "ctrl_cost"),
                     ({"forward_weight": np.inf}, "forward_weight"),
                     ({"success_bonus": True}, "success_bonus"), ({"substeps": 0}, "substeps"),
                     ({"integrator": "rk45"}, "integrator")):
        with pytest.raises(ValueError, match=rf"\b{name}\b.*must"):
            sw.SoftWalkerEnv(**kw)


@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_non_finite_action_raises_and_changes_nothing(bad: float) -> None:
    env = gym.make(ID)
    env.reset(seed=0)
    env.step(np.full(M, 0.5, dtype=np.float32))
    u = env.unwrapped
    before = (u.system.get_state(), u._batch.sp_par.copy(), u.task_state)
    a = np.zeros(M)
    a[3] = bad
    with pytest.raises(ValueError, match="finite"):
        env.step(a)
    after = (u.system.get_state(), u._batch.sp_par, u.task_state)
    assert all(np.array_equal(p, q) for p, q in zip(before, after, strict=True))
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros(M + 1))
    venv = gym.make_vec(ID, num_envs=3, vectorization_mode="vector_entry_point")
    venv.reset(seed=0)
    a = np.zeros((3, M))
    a[1, 0] = bad
    with pytest.raises(ValueError, match="finite"):
        venv.step(a)


def test_divergence_truncates() -> None:
    env = gym.make(ID, stiffness=1e6)
    env.reset(seed=0)
    with pytest.warns(PhysicsDivergenceWarning, match="h\\*omega_max"):
        for _ in range(50):
            obs, _, terminated, truncated, info = env.step(np.ones(M, dtype=np.float32))
            if truncated:
                break
    assert truncated and info["diverged"] and not terminated
    assert env.observation_space.contains(obs)


def _scripted_vector_run(autoreset_mode: gym.vector.AutoresetMode, steps: int = 150,
                         limit: int = 64) -> None:
    """The vector env equals single envs seeded alike, task states included, through successes
    and time limits and the autoresets after them: three copies walk the scripted gait with a
    little noise to a 1 m goal (about 47 steps), the fourth mostly noise, which times out."""
    scale = np.array([0.1, 0.1, 0.1, 2.0])[:, None]
    noise = np.random.default_rng(0).normal(size=(steps, 4, M)) * scale
    ends = vector_matches_singles(
        ID, lambda obs, k: (SCRIPTED(obs) + noise[k]).astype(np.float32), n=4, steps=steps,
        limit=limit, mode=autoreset_mode, kwargs={"goal_distance": 1.0})
    assert ends["success"] >= 6 and ends["limit"] >= 2


@pytest.mark.parametrize("mode", [gym.vector.AutoresetMode.NEXT_STEP,
                                  gym.vector.AutoresetMode.SAME_STEP])
def test_vector_env_equals_single_envs_through_successes_and_autoresets(
        mode: gym.vector.AutoresetMode) -> None:
    _scripted_vector_run(mode)


def test_seeded_runs_repeat() -> None:
    assert_seeded_runs_repeat(ID, 40)


def test_pickle_mid_stride_continues_identically() -> None:
    env = gym.make(ID)
    obs, _ = env.reset(seed=1_000_000)
    for _ in range(40):
        obs = env.step(scripted(obs))[0]
    assert_pickle_continues_to_success(env, obs, scripted)  # on to a success, alike


def test_vector_env_pickles_mid_episode() -> None:
    venv = gym.make_vec(ID, num_envs=3, vectorization_mode="vector_entry_point").unwrapped
    obs, _ = venv.reset(seed=7)
    for _ in range(30):
        obs = venv.step(SCRIPTED(obs).astype(np.float32))[0]
    assert_vector_pickle_continues(venv, obs, lambda o: SCRIPTED(o).astype(np.float32), 15)


def _pixels(frame: np.ndarray, colour: tuple[int, ...]) -> np.ndarray:
    return np.argwhere(np.all(frame == colour, axis=-1))


def test_rgb_array_shows_the_muscles_contraction_and_the_goal() -> None:
    env = gym.make(ID, render_mode="rgb_array")
    env.reset(seed=0)
    u = env.unwrapped
    frame = env.render()
    w, h = u.frame_size
    assert frame.shape == (h, w, 3) and frame.dtype == np.uint8
    # the goal line at the target's x (px/m = W / view width)
    goal = _pixels(frame, TARGET)
    x0, x1 = u.view[:2]
    assert len(goal) > 20
    assert goal[:, 1].mean() == pytest.approx((u.target[0] - x0) * w / (x1 - x0), abs=2)
    neutral = u.muscle_colour(1.0)
    assert neutral == sw.MUSCLE_NEUTRAL and len(_pixels(frame, neutral)) > 50
    for a, shown, absent in ((-1.0, sw.MUSCLE_CONTRACTED, sw.MUSCLE_EXTENDED),
                             (1.0, sw.MUSCLE_EXTENDED, sw.MUSCLE_CONTRACTED)):
        env.step(np.full(M, a, dtype=np.float32))
        frame = env.render()
        assert len(_pixels(frame, shown)) > 50 and len(_pixels(frame, absent)) == 0
        assert len(_pixels(frame, sw.PASSIVE)) > 50  # the other springs, grey
    half = np.r_[-np.ones(4), np.zeros(4)].astype(np.float32)  # the bottom row contracted
    env.step(half)
    frame = env.render()
    red, purple = _pixels(frame, sw.MUSCLE_CONTRACTED), _pixels(frame, sw.MUSCLE_NEUTRAL)
    assert red[:, 0].mean() > purple[:, 0].mean() + 20  # the bottom row is drawn lower
    assert u.muscle_colour(0.875) == tuple(
        round(0.5 * p + 0.5 * q) for p, q in zip(sw.MUSCLE_NEUTRAL, sw.MUSCLE_CONTRACTED,
                                                 strict=True))
    venv = gym.make_vec(ID, num_envs=2, vectorization_mode="vector_entry_point",
                        render_mode="rgb_array")
    venv.reset(seed=0)
    frames = venv.render()
    assert len(frames) == 2 and all(len(_pixels(f, TARGET)) > 20 for f in frames)


def test_a_far_goal_is_followed_by_the_view() -> None:
    env = gym.make(ID, render_mode="rgb_array", goal_distance=20.0)
    env.reset(seed=0)
    u = env.unwrapped
    first = env.render()
    assert len(_pixels(first, TARGET)) == 0  # the goal lies beyond the 8 m view
    u.system.x = u.system.x + np.array([19.0, 0.0])
    env.step(np.zeros(M, dtype=np.float32))
    frame = env.render()
    assert len(_pixels(frame, TARGET)) > 20 and len(_pixels(frame, sw.MUSCLE_NEUTRAL)) > 50


def test_scripted_gait_walks_and_random_policy_does_not() -> None:
    episodes, seed = 8, 1_000_000
    solved = rollout("SoftWalker-v0", {}, SCRIPTED, episodes, seed)
    assert solved["success_rate"] == 1.0 and solved["mean_length"] < 250
    space = gym.make(ID).action_space
    rand = rollout("SoftWalker-v0", {}, random_policy(space, seed), episodes, seed)
    assert rand["success_rate"] == 0.0 and rand["mean_length"] == 500
    assert solved["mean_return"] > rand["mean_return"] + 30
