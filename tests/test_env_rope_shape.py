"""``RopeShape-v0``: the checkers, the vector env against single envs through successes and
autoresets, seeded determinism, pickling mid-grip, frames that show the goal and the pickers,
bad input, divergence, the ``shape`` option, and that the task is solvable by the scripted
controller but not by chance."""

from __future__ import annotations

import os
import pickle
import warnings
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from env_checks import assert_human_mode_runs, assert_seeded_runs_repeat, vector_matches_singles
from gymnasium.utils.env_checker import check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import particle_env
from particle_env import PhysicsDivergenceWarning, RopeShapeEnv
from particle_env import rope_shapes as rs
from particle_env._render import TARGET
from particle_env.picker_task import PICKER
from train.controllers import CONTROLLERS
from train.evaluate import random_policy

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("SDL_AUDIODRIVER", "dummy")

ID = particle_env.ROPE_SHAPE_ID
SCRIPTED = CONTROLLERS["RopeShape-v0"]
N = rs.N_PARTICLES
GOAL = slice(6 * N + 8, 9 * N + 8)  # the goal points in the observation
PICKERS = slice(6 * N, 6 * N + 8)


def scripted(obs: np.ndarray) -> np.ndarray:
    """The scripted controller on one observation."""
    return SCRIPTED(obs[None])[0]


def test_checkers_and_human_mode() -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(gym.make(ID, render_mode="rgb_array").unwrapped)
        sb3_check_env(gym.make(ID), warn=True)
        check_env(gym.make(ID, n_particles=5, shapes=("U",)).unwrapped)
    assert_human_mode_runs(ID)


def test_spaces_and_start() -> None:
    env = gym.make(ID)
    assert env.observation_space.shape == (9 * N + 8,) == (224,)
    assert env.action_space.shape == (8,) and env.spec.max_episode_steps == 300
    assert np.isfinite(env.observation_space.low).all()
    obs, info = env.reset(seed=0)
    x = obs[:3 * N].reshape(N, 3)
    np.testing.assert_allclose(np.linalg.norm(np.diff(x, axis=0), axis=1), rs.SPACING,
                               rtol=1e-5)
    assert (x[:, 2] == 0.0).all()  # at rest on the floor
    pick = obs[PICKERS].reshape(2, 4)
    np.testing.assert_allclose(pick[:, :3], x[[0, -1]] + [0.0, 0.0, 0.05], atol=1e-6)
    assert (pick[:, 3] == 0.0).all()
    goal = obs[GOAL].reshape(N, 3)
    gap = np.linalg.norm(goal[:, :2].mean(axis=0) - x[:, :2].mean(axis=0))
    assert 0.15 - 1e-6 <= gap <= 0.25 + 1e-6  # the goal's centre lies 0.15-0.25 m away
    assert info["distance"] == pytest.approx(rs.shape_distance(x[None], goal[None])[0],
                                             rel=1e-5)


def _vector_run(autoreset_mode: gym.vector.AutoresetMode, steps: int = 100,
                limit: int = 60) -> None:
    """The vector env, driven by the scripted controller (copies 0-2) and random actions
    (copy 3) through successes, time limits and autoresets, equals single envs seeded alike,
    task states and grips included."""
    rand = np.random.default_rng(0).uniform(-1.5, 1.5, size=(steps, 8))

    def policy(obs: np.ndarray, k: int) -> np.ndarray:
        a = SCRIPTED(obs)
        a[3] = rand[k]
        return a

    def same_grips(env: gym.Env, venv: Any, i: int) -> None:
        assert np.array_equal(env.unwrapped._pickers.held[0], venv.pickers.held[i])

    ends = vector_matches_singles(ID, policy, n=4, steps=steps, limit=limit,
                                  mode=autoreset_mode, extra=same_grips)
    assert ends["success"] >= 2 and ends["limit"] >= 1


def test_vector_env_equals_single_envs_through_successes_and_autoresets() -> None:
    _vector_run(gym.vector.AutoresetMode.NEXT_STEP)


def test_vector_env_same_step_autoreset() -> None:
    _vector_run(gym.vector.AutoresetMode.SAME_STEP, steps=70)


def test_seeded_runs_repeat() -> None:
    assert_seeded_runs_repeat(ID, 30)


def _gripping(obs: np.ndarray) -> np.ndarray:
    return obs[..., PICKERS].reshape(*obs.shape[:-1], 2, 4)[..., 3] > 0.5


def test_pickle_mid_grip_continues_identically() -> None:
    env = gym.make(ID)
    obs, _ = env.reset(seed=1_000_001)
    while _gripping(obs).sum() < 2:  # both pickers holding: one anchors, one drags
        obs, _, terminated, truncated, _ = env.step(scripted(obs))
        assert not (terminated or truncated)
    held = env.unwrapped._pickers.held.copy()
    clone = pickle.loads(pickle.dumps(env))
    assert np.array_equal(clone.unwrapped._pickers.held, held)
    assert np.array_equal(clone.unwrapped.system.m, env.unwrapped.system.m)
    assert np.isinf(clone.unwrapped.system.m).sum() == 2  # the held particles stay pinned
    o2, te = obs, False
    while not te:  # on to a success (the scripted controller solves this seed), in both alike
        obs, r, te, tr, _ = env.step(scripted(obs))
        o2, r2, te2, tr2, _ = clone.step(scripted(o2))
        assert np.array_equal(obs, o2) and (r, te, tr) == (r2, te2, tr2)
        assert not tr
    assert np.array_equal(env.reset()[0], clone.reset()[0])


def test_vector_env_pickles_mid_grip() -> None:
    venv = gym.make_vec(ID, num_envs=3, vectorization_mode="vector_entry_point").unwrapped
    obs, _ = venv.reset(seed=7)
    for _ in range(15):
        obs = venv.step(SCRIPTED(obs))[0]
    assert _gripping(obs).any()
    clone = pickle.loads(pickle.dumps(venv))
    assert np.array_equal(clone.pickers.held, venv.pickers.held)
    o2 = obs
    for _ in range(60):  # through successes and autoresets
        obs, r, te, tr, _ = venv.step(SCRIPTED(obs))
        o2, r2, te2, tr2, _ = clone.step(SCRIPTED(o2))
        assert np.array_equal(obs, o2) and np.array_equal(r, r2)
        assert np.array_equal(te, te2) and np.array_equal(tr, tr2)


def _pixels(frame: np.ndarray, color: tuple[int, int, int]) -> np.ndarray:
    """(row, col) of the pixels of exactly ``color``."""
    return np.argwhere(np.all(frame == color, axis=-1))


def _to_px(env: gym.Env, xy: np.ndarray) -> np.ndarray:
    """(row, col) of a floor point in the top view."""
    x0, x1, y0, y1 = env.unwrapped.view
    w, h = env.unwrapped.frame_size
    return np.array([(y1 - xy[1]) / (y1 - y0) * h, (xy[0] - x0) / (x1 - x0) * w])


def test_rgb_array_shows_the_goal_and_the_pickers_where_they_are() -> None:
    env = gym.make(ID, render_mode="rgb_array")
    obs, _ = env.reset(seed=0)
    frame = env.render()
    w, h = env.unwrapped.frame_size
    assert frame.shape == (h, w, 3) and frame.dtype == np.uint8
    goal = obs[GOAL].reshape(N, 3)
    green = _pixels(frame, TARGET)
    assert len(green) > 50
    np.testing.assert_allclose(green.mean(axis=0), _to_px(env, goal[:, :2].mean(axis=0)),
                               atol=8)
    red = _pixels(frame, PICKER)
    assert len(red) > 20
    pick = obs[PICKERS].reshape(2, 4)
    for p in pick:  # red pixels around each picker's point
        near = np.linalg.norm(red - _to_px(env, p[:2]), axis=1) < 12
        assert near.sum() > 5
    for _ in range(10):
        obs = env.step(scripted(obs))[0]
    assert not np.array_equal(frame, env.render())
    venv = gym.make_vec(ID, num_envs=2, vectorization_mode="vector_entry_point",
                        render_mode="rgb_array")
    venv.reset(seed=0)
    frames = venv.render()
    assert np.array_equal(frames[0], frame)
    assert all(len(_pixels(f, TARGET)) > 50 and len(_pixels(f, PICKER)) > 20 for f in frames)


@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_non_finite_action_raises(bad: float) -> None:
    env = gym.make(ID)
    obs, _ = env.reset(seed=0)
    for _ in range(8):  # mid-grip
        obs = env.step(scripted(obs))[0]
    before = env.unwrapped.system.get_state(), env.unwrapped.task_state
    a = scripted(obs)
    a[2] = bad
    with pytest.raises(ValueError, match="finite"):
        env.step(a)
    assert np.array_equal(before[0], env.unwrapped.system.get_state())
    assert np.array_equal(before[1], env.unwrapped.task_state)
    venv = gym.make_vec(ID, num_envs=3, vectorization_mode="vector_entry_point")
    venv.reset(seed=0)
    a = np.zeros((3, 8))
    a[1, 3] = bad
    with pytest.raises(ValueError, match="finite"):
        venv.step(a)


def test_divergence_truncates() -> None:
    env = gym.make(ID, stiffness=1e6)
    obs, _ = env.reset(seed=0)
    with pytest.warns(PhysicsDivergenceWarning, match="h\\*omega_max"):
        for _ in range(50):
            obs, _, terminated, truncated, info = env.step(scripted(obs))
            if truncated:
                break
    assert truncated and info["diverged"] and not terminated
    assert env.observation_space.contains(obs)
    venv = gym.make_vec(ID, num_envs=2, vectorization_mode="vector_entry_point", dt=1.0,
                        substeps=1)
    obs, _ = venv.reset(seed=0)
    with pytest.warns(PhysicsDivergenceWarning):
        for _ in range(50):
            obs, _, _, truncated, info = venv.step(SCRIPTED(obs))
            if truncated.any():
                break
    assert truncated.any() and np.array_equal(info["diverged"], truncated)


def _span(obs: np.ndarray) -> float:
    goal = obs[GOAL].reshape(N, 3)
    return float(np.linalg.norm(goal[-1] - goal[0]))


def test_the_shape_option() -> None:
    env = gym.make(ID)
    length = (N - 1) * rs.SPACING
    assert _span(env.reset(seed=0, options={"shape": "straight"})[0]) == pytest.approx(length)
    assert _span(env.reset(seed=0, options={"shape": "U"})[0]) < 0.6 * length
    obs, _ = env.reset(seed=0, options={"shape": "arc"})
    goal = obs[GOAL].reshape(N, 3)
    np.testing.assert_allclose(np.linalg.norm(np.diff(goal, axis=0), axis=1), rs.SPACING,
                               rtol=1e-5)
    # without the option the shape is drawn: straight ones (span = length) and curved ones
    spans = [_span(env.reset(seed=seed)[0]) for seed in range(12)]
    straight = np.isclose(spans, length, rtol=1e-5)
    assert straight.any() and not straight.all()
    with pytest.raises(ValueError, match=r"options\['shape'\] must be one of"):
        env.reset(options={"shape": "circle"})
    only_u = gym.make(ID, shapes=("U",))
    with pytest.raises(ValueError, match="this env's shapes"):
        only_u.reset(options={"shape": "S"})
    with pytest.raises(ValueError, match="unknown reset options"):
        env.reset(options={"shapes": "U"})


@pytest.mark.parametrize("shape", rs.SHAPES)
def test_scripted_controller_solves_each_shape_and_random_policy_does_not(shape: str) -> None:
    # four evaluation seeds (``train.evaluate``'s, 1_000_001-1_000_004) per shape; the
    # controller solves 95-100% of each shape's first 100 (S is the hardest)
    episodes, seed = 4, 1_000_001
    venv = gym.make_vec(ID, num_envs=episodes, vectorization_mode="vector_entry_point")
    space = venv.single_action_space
    results = {}
    for name, policy in (("scripted", SCRIPTED), ("random", random_policy(space, seed))):
        obs, _ = venv.reset(seed=seed, options={"shape": shape})
        active = np.ones(episodes, dtype=bool)
        success = np.zeros(episodes, dtype=bool)
        while active.any():
            obs, _, term, trunc, info = venv.step(policy(obs))
            success |= active & info["is_success"]
            active &= ~(term | trunc)
        results[name] = success
    assert results["scripted"].all() and not results["random"].any()


@pytest.mark.parametrize("kw, name", [
    ({"n_particles": 2}, "n_particles"), ({"n_particles": 4.5}, "n_particles"),
    ({"shapes": ()}, "shapes"), ({"shapes": ("U", "O")}, "shapes"),
    ({"stiffness": -1.0}, "stiffness"), ({"bend_stiffness": np.nan}, "bend_stiffness"),
    ({"friction": True}, "friction"), ({"picker_speed": 0.0}, "picker_speed"),
    ({"grip_radius": -0.01}, "grip_radius"), ({"success_threshold": 0.0}, "success_threshold"),
    ({"ctrl_cost": -1.0}, "ctrl_cost"), ({"success_bonus": np.inf}, "success_bonus"),
    ({"dt": 0.0}, "dt"), ({"substeps": 0}, "substeps"), ({"integrator": "rk45"}, "integrator"),
    ({"render_mode": "window"}, "render_mode"),
])
def test_bad_arguments_are_refused(kw: dict, name: str) -> None:
    with pytest.raises(ValueError, match=rf"\b{name}\b.*must"):
        RopeShapeEnv(**kw)


def test_pickers_stay_in_the_observed_workspace() -> None:
    """Pickers flown with full actions for many steps stay inside the workspace box, which lies
    inside the observation bounds: a picker is never observed clipped."""
    import gymnasium as gym

    env = gym.make("particle_env/RopeShape-v0").unwrapped
    env.reset(seed=0)
    lo, hi = (np.array(b) for b in env.workspace)
    for sign in (1.0, -1.0):
        for _ in range(60):
            obs, *_ = env.step(np.array([sign, sign, sign, 0.0] * 2, dtype=np.float32))
        pick = env.task_state[:8].reshape(2, 4)[:, :3]
        assert (pick >= lo - 1e-12).all() and (pick <= hi + 1e-12).all()
        n = env.n_particles
        np.testing.assert_array_equal(obs[6 * n:6 * n + 8].reshape(2, 4)[:, :3],
                                      pick.astype(np.float32))
