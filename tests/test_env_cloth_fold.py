"""``ClothFold-v0``: the fold metric's closed-form values, the goal options, the vector env
through successes and autoresets, pickling mid-grip, rendering, bad input, divergence, and that
the task is solvable by the scripted controller but not by chance."""

from __future__ import annotations

import os
import pickle
import warnings

import gymnasium as gym
import numpy as np
import pytest
from env_checks import assert_human_mode_runs, assert_seeded_runs_repeat, vector_matches_singles
from gymnasium.utils.env_checker import check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import particle_env
from particle_env import PhysicsDivergenceWarning
from particle_env import _kernels as kern
from particle_env import cloth as cl
from particle_env.cloth_fold import FIXED_SHADE, MOVING_SHADE
from particle_env.picker_task import PICKER
from train.controllers import CONTROLLERS
from train.evaluate import random_policy, rollout

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("SDL_AUDIODRIVER", "dummy")

ID = particle_env.CLOTH_FOLD_ID
SCRIPTED = CONTROLLERS["ClothFold-v0"]
FAST = {"integrator": "symplectic_euler", "substeps": 40}  # the docstring's explicit setting


def scripted(obs: np.ndarray, noise: np.ndarray | None = None) -> np.ndarray:
    a = SCRIPTED(obs[None])[0]
    return (a if noise is None else a + noise).astype(np.float32)


def judge(env: gym.Env, x: np.ndarray) -> tuple[float, float, float, bool]:
    """(distance, fixed_shift, height, success) of the cloth put at ``x`` in ``env``'s copy."""
    u = env.unwrapped
    u.system.x = x
    u.observe(u._batch.Y, u._target, u._act, u._task, u._obs, u._out, False)
    d, s, h = (float(v[0]) for v in u.metrics(u._batch.Y, u._task))
    return d, s, h, bool(u._out[0, kern.OUT_IS_SUCCESS])


def test_checkers_and_human_mode() -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(gym.make(ID, render_mode="rgb_array").unwrapped)
        sb3_check_env(gym.make(ID), warn=True)
        check_env(gym.make(ID, n_side=4, **FAST).unwrapped)
    assert_human_mode_runs(ID)


def test_spaces_and_defaults() -> None:
    env = gym.make(ID)
    u = env.unwrapped
    assert env.observation_space.shape == (6 * 144 + 14,) and env.action_space.shape == (8,)
    assert env.observation_space.dtype == np.float32
    assert np.isfinite(env.observation_space.low).all()
    assert np.isfinite(env.observation_space.high).all()
    assert env.spec.max_episode_steps == 100 and u.integrator == "implicit_euler"
    assert u.system.n == 144 and u.system.dim == 3
    assert not any(type(f).__name__ == "ControlForce" for f in u.system.forces)
    obs, info = env.reset(seed=0)
    assert np.all(obs[2:3 * 144:3] == 0.0)  # flat on the floor
    assert info["distance"] == pytest.approx(12 * cl.SPACING / 2)


def test_fold_metric_closed_forms() -> None:
    env = gym.make(ID)
    env.reset(seed=3, options={"axis": 0, "side": 1})
    u = env.unwrapped
    flat = u.system.x.copy()
    moving, partner = u._moving[1], u._partner[1]
    # flat: the half-width n s / 2, exactly
    d, s, h, ok = judge(env, flat)
    assert d == pytest.approx(12 * cl.SPACING / 2, rel=1e-12) and s == 0.0 and h == 0.0
    assert not ok
    # perfectly folded, on the fixed half: distance 0; raised by a thickness: on top
    d, s, h, ok = judge(env, cl.folded(flat, moving, partner, 0.0))
    assert d == 0.0 and s == 0.0 and ok
    d, s, h, ok = judge(env, cl.folded(flat, moving, partner, cl.THICKNESS))
    assert d == pytest.approx(cl.THICKNESS) and h == pytest.approx(cl.THICKNESS) and ok
    # folded under instead of on top: the fixed half a thickness above the moving half
    under = cl.folded(flat, moving, partner, 0.0)
    under[partner, 2] += cl.THICKNESS
    d, s, h, ok = judge(env, under)
    assert d == pytest.approx(cl.THICKNESS) and h == pytest.approx(-cl.THICKNESS) and not ok
    # the wrong half folded (the fixed half laid onto the moving one): the fixed half moved
    wrong = cl.folded(flat, partner, moving, 0.0)
    d, s, h, ok = judge(env, wrong)
    assert d == 0.0 and s == pytest.approx(12 * cl.SPACING / 2) and not ok
    # half way (the moving half standing up at 90 degrees) reads far above the threshold
    half = flat.copy()
    line = 0.5 * (flat[moving, 0].min() + flat[partner, 0].max())
    half[moving, 2] = flat[moving, 0] - line
    half[moving, 0] = line
    assert judge(env, half)[0] > 2 * u._par[kern.P_RADIUS]


def test_fold_pairs_are_mirror_images() -> None:
    x = cl.flat_grid(6, 0.1)
    moving, partner = cl.fold_pairs(6)
    for g in range(4):
        axis, side = g // 2, 1 if g % 2 else -1
        assert (np.sign(x[moving[g], axis]) == side).all()
        np.testing.assert_allclose(x[partner[g], axis], -x[moving[g], axis])
        np.testing.assert_array_equal(x[partner[g], 1 - axis], x[moving[g], 1 - axis])
        assert len(set(moving[g]) | set(partner[g])) == 36


def test_axis_and_side_options() -> None:
    env = gym.make(ID)
    u = env.unwrapped
    for axis, side, g in ((0, -1, 0), ("x", 1, 1), (1, -1, 2), ("y", 1, 3)):
        obs, _ = env.reset(seed=0, options={"axis": axis, "side": side})
        assert u.goal_of(u.task_state) == (g // 2, 1 if g % 2 else -1)
        np.testing.assert_array_equal(obs[6 * 144 + 8:6 * 144 + 12], np.eye(4)[g])
    goals = {u.goal_of(u.task_state) for _ in range(40) if env.reset()}
    assert len(goals) == 4  # drawn at random without options
    for bad in ({"axis": 2}, {"axis": True}, {"axis": 0.0}, {"side": 0}, {"fold": 1}):
        with pytest.raises(ValueError, match=r"axis|side|unknown reset options"):
            env.reset(options=bad)


def _vector_run(mode: gym.vector.AutoresetMode, steps: int = 70, limit: int = 40) -> None:
    """Scripted actions with noise, through successes, time limits and autoresets: the vector
    env equals single envs seeded alike, bitwise."""
    noise = np.random.default_rng(0).normal(scale=0.1, size=(steps, 3, 8))
    ends = vector_matches_singles(
        ID, lambda obs, k: (SCRIPTED(obs) + noise[k]).astype(np.float32), n=3, steps=steps,
        limit=limit, mode=mode, kwargs=FAST)
    assert ends["success"] + ends["limit"] >= 3


def test_vector_env_equals_single_envs_next_step() -> None:
    _vector_run(gym.vector.AutoresetMode.NEXT_STEP)


def test_vector_env_equals_single_envs_same_step() -> None:
    _vector_run(gym.vector.AutoresetMode.SAME_STEP)


def test_vector_env_equals_single_envs_with_the_default_integrator() -> None:
    venv = gym.make_vec(ID, num_envs=2, vectorization_mode="vector_entry_point")
    singles = [gym.make(ID) for _ in range(2)]
    obs, _ = venv.reset(seed=5)
    for i, env in enumerate(singles):
        env.reset(seed=5 + i)
    for _ in range(14):  # the pickers reach their corners and grip
        a = SCRIPTED(obs).astype(np.float32)
        obs, rew, _, _, _ = venv.step(a)
        for i, env in enumerate(singles):
            o, r, *_ = env.step(a[i])
            assert np.array_equal(o, obs[i]) and r == rew[i]
    assert obs[:, [6 * 144 + 3, 6 * 144 + 7]].any()  # gripping


def test_seeded_runs_repeat() -> None:
    assert_seeded_runs_repeat(ID, 15, FAST)


def test_pickle_mid_grip_continues_identically() -> None:
    env = gym.make(ID)
    obs, _ = env.reset(seed=1_000_000)
    while not obs[6 * 144 + 3] > 0:  # until picker 0 grips
        obs = env.step(scripted(obs))[0]
    for _ in range(3):
        obs = env.step(scripted(obs))[0]
    clone = pickle.loads(pickle.dumps(env))
    assert np.array_equal(clone.unwrapped.task_state, env.unwrapped.task_state)
    o2 = obs
    for _ in range(5):
        obs, r, te, tr, _ = env.step(scripted(obs))
        o2, r2, te2, tr2, _ = clone.step(scripted(o2))
        assert np.array_equal(obs, o2) and (r, te, tr) == (r2, te2, tr2)
    assert np.array_equal(env.reset()[0], clone.reset()[0])


def test_vector_env_pickles_mid_grip() -> None:
    venv = gym.make_vec(ID, num_envs=2, vectorization_mode="vector_entry_point",
                        **FAST).unwrapped
    obs, _ = venv.reset(seed=7)
    for _ in range(15):
        obs = venv.step(SCRIPTED(obs).astype(np.float32))[0]
    assert venv.pickers.gripping.any()
    clone = pickle.loads(pickle.dumps(venv))
    o2 = obs
    for _ in range(10):
        obs, r, te, tr, _ = venv.step(SCRIPTED(obs).astype(np.float32))
        o2, r2, te2, tr2, _ = clone.step(SCRIPTED(o2).astype(np.float32))
        assert np.array_equal(obs, o2) and np.array_equal(r, r2)
        assert np.array_equal(te, te2) and np.array_equal(tr, tr2)


def _pixels(frame: np.ndarray, color: tuple[int, int, int]) -> np.ndarray:
    return np.argwhere(np.all(frame == color, axis=-1))


def test_rgb_array_shows_the_goal_and_the_pickers() -> None:
    env = gym.make(ID, render_mode="rgb_array")
    frames = {}
    for axis, side in ((0, 1), (1, 1)):
        env.reset(seed=0, options={"axis": axis, "side": side})
        frames[axis] = f = env.render()
        w, h = env.unwrapped.frame_size
        assert f.shape == (h, w, 3) and f.dtype == np.uint8
        assert len(_pixels(f, PICKER)) > 20
    # the moving half (sand) lies right of the fixed half (green) for axis x, above for axis y
    fx, mx = _pixels(frames[0], FIXED_SHADE).mean(0), _pixels(frames[0], MOVING_SHADE).mean(0)
    fy, my = _pixels(frames[1], FIXED_SHADE).mean(0), _pixels(frames[1], MOVING_SHADE).mean(0)
    assert mx[1] > fx[1] + 20 and abs(mx[0] - fx[0]) < 5
    assert my[0] < fy[0] - 20 and abs(my[1] - fy[1]) < 5
    venv = gym.make_vec(ID, num_envs=2, vectorization_mode="vector_entry_point",
                        render_mode="rgb_array")
    venv.reset(seed=0)
    assert all(len(_pixels(f, FIXED_SHADE)) > 100 for f in venv.render())


@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_non_finite_action_raises(bad: float) -> None:
    env = gym.make(ID)
    env.reset(seed=0)
    before = env.unwrapped.system.get_state()
    a = np.zeros(8)
    a[2] = bad
    with pytest.raises(ValueError, match="finite"):
        env.step(a)
    assert np.array_equal(before, env.unwrapped.system.get_state())
    venv = gym.make_vec(ID, num_envs=2, vectorization_mode="vector_entry_point")
    venv.reset(seed=0)
    with pytest.raises(ValueError, match="finite"):
        venv.step(np.stack([np.zeros(8), a]))


def test_divergence_truncates() -> None:
    env = gym.make(ID, stiffness=1e5, integrator="symplectic_euler", substeps=1)
    obs, _ = env.reset(seed=0)
    with pytest.warns(PhysicsDivergenceWarning, match="h\\*omega_max"):
        for _ in range(60):
            obs, _, terminated, truncated, info = env.step(scripted(obs))
            if truncated:
                break
    assert truncated and info["diverged"] and not terminated
    assert env.observation_space.contains(obs)


def test_scripted_controller_solves_and_random_policy_does_not() -> None:
    solved = rollout("ClothFold-v0", {}, SCRIPTED, 1, 1_000_000)  # the default integrator
    assert solved["success_rate"] == 1.0
    solved = rollout("ClothFold-v0", FAST, SCRIPTED, 4, 1_000_002)
    assert solved["success_rate"] == 1.0
    space = gym.make(ID).action_space
    rand = rollout("ClothFold-v0", FAST, random_policy(space, 0), 4, 1_000_000)
    assert rand["success_rate"] == 0.0
    assert solved["mean_return"] > rand["mean_return"]


@pytest.mark.parametrize(("kw", "name"), [
    ({"n_side": 5}, "n_side"), ({"n_side": 2}, "n_side"), ({"n_side": 12.0}, "n_side"),
    ({"spacing": 0.0}, "spacing"), ({"mass": -1.0}, "mass"), ({"stiffness": np.nan}, "stiffness"),
    ({"bend_stiffness": -1.0}, "bend_stiffness"), ({"friction": -0.1}, "friction"),
    ({"picker_speed": 0.0}, "picker_speed"), ({"grip_radius": np.inf}, "grip_radius"),
    ({"success_threshold": 0.0}, "success_threshold"),
    ({"fixed_tolerance": "1"}, "fixed_tolerance"), ({"substeps": 0}, "substeps"),
    ({"integrator": "rk45"}, "integrator"), ({"ctrl_cost": True}, "ctrl_cost")])
def test_bad_arguments_are_refused(kw: dict, name: str) -> None:
    with pytest.raises(ValueError, match=rf"\b{name}\b.*must"):
        particle_env.ClothFoldEnv(**kw)
