"""``TornadoHerd-v0``: the tornado's motion and strength and how the swirl moves the particles,
the success count and the progress rewards, the vector env through autoresets, pickling mid-
episode, rendering, bad input, divergence, and that the task is solvable by the scripted
controller but not by chance."""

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
import sim
from particle_env import PhysicsDivergenceWarning
from particle_env import tornado_herd as th
from particle_env._render import TARGET
from train.controllers import CONTROLLERS
from train.evaluate import random_policy, rollout

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("SDL_AUDIODRIVER", "dummy")

ID = particle_env.TORNADO_HERD_ID
SCRIPTED = CONTROLLERS["TornadoHerd-v0"]  # obs (B, O) -> actions (B, 3)
G = 9.81
CALM = np.array([0.0, 0.0, -1.0], dtype=np.float32)  # stand still at the lowest magnitude
FULL = np.array([0.0, 0.0, 1.0], dtype=np.float32)  # stand still at the highest
#: a small, quick variant for the vector-vs-single runs: successes within ~100 steps
QUICK = {"n_particles": 8, "min_goal_distance": 0.6, "max_speed": 1.0, "spawn_half_size": 1.0,
         "half_size": 1.2}


def scripted(obs: np.ndarray, max_speed: float = 0.5) -> np.ndarray:
    """The scripted controller on one observation."""
    return SCRIPTED(obs[None], max_speed=max_speed)[0]


def vortex_of(env: gym.Env) -> sim.Tornado:
    """The tornado the single env's simulator holds now (read back from its batch)."""
    u = env.unwrapped
    tornado = sim.Tornado.from_row(u._batch.vort[0, 0], 3)
    assert isinstance(tornado, sim.Tornado)
    return tornado


def place(env: gym.Env, xy: np.ndarray) -> None:
    """Put the particles at rest on the floor at ``xy`` ``(n, 2)``."""
    u = env.unwrapped
    x = np.zeros((u.n_particles, 3))
    x[:, :2] = xy
    u.system.x = x
    u.system.v = np.zeros_like(x)


def test_checkers_and_human_mode() -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(gym.make(ID, render_mode="rgb_array").unwrapped)
        sb3_check_env(gym.make(ID), warn=True)
        check_env(gym.make(ID, n_particles=3, min_magnitude=0.05, pull=-0.01).unwrapped)
    assert_human_mode_runs(ID)


def test_spaces_defaults_and_start() -> None:
    env = gym.make(ID)
    u = env.unwrapped
    n = u.n_particles
    assert n == 24 and u.needed == 20  # 80% of 24, rounded up
    assert env.observation_space.shape == (4 * n + 8,) and env.action_space.shape == (3,)
    assert env.observation_space.dtype == np.float32
    assert np.isfinite(env.observation_space.low).all()
    assert np.isfinite(env.observation_space.high).all()
    assert env.spec.max_episode_steps == u.default_max_episode_steps == 400  # 20 s
    venv = gym.make_vec(ID, num_envs=1, vectorization_mode="vector_entry_point")
    assert venv.unwrapped.max_episode_steps == 400
    assert u.pull == pytest.approx(0.5 * u.mass * G * u.core)  # half the lift-off pull
    for seed in range(20):
        obs, info = env.reset(seed=seed)
        x = u.system.x
        assert np.all(x[:, 2] == 0.0) and np.all(u.system.v == 0.0)  # at rest on the floor
        tornado, goal = u.task_state[[th.T_CX, th.T_CY]], u.target
        centroid = x[:, :2].mean(axis=0)
        assert np.abs(tornado).max() <= u.half_size
        assert np.abs(goal[:2]).max() <= u.spawn_half_size and goal[2] == 0.0
        # the cluster's centre is unknown here; the particles lie within 2 scatter radii of
        # one another and the goal at least min_goal_distance - scatter_radius from them
        assert np.linalg.norm(x[:, None, :2] - x[None, :, :2], axis=2).max() <= 0.7
        assert np.linalg.norm(goal[:2] - centroid) >= 1.5 - 0.35
        assert np.allclose(obs[0:2], tornado) and obs[2] == 0.0  # calm at the start
        assert np.allclose(obs[3:5], goal[:2] - tornado, atol=1e-6)
        assert np.allclose(obs[5:7], centroid - tornado, atol=1e-6)
        assert obs[7] == 0.0 and info["distance"] > 1.0
        assert np.allclose(obs[8:8 + 2 * n].reshape(n, 2), x[:, :2] - tornado, atol=1e-6)
        assert np.all(obs[8 + 2 * n:] == 0.0)
        assert env.observation_space.contains(obs)
    env.reset(seed=0, options={"cluster": [1.0, -1.0], "goal": [-1.0, 1.0],
                               "tornado": [0.5, 0.5]})
    x = u.system.x
    assert np.linalg.norm(x[:, :2] - [1.0, -1.0], axis=1).max() <= u.scatter_radius
    assert np.array_equal(u.target, [-1.0, 1.0, 0.0])
    assert np.array_equal(u.task_state[:2], [0.5, 0.5])
    assert np.array_equal(vortex_of(env).center, [0.5, 0.5, 0.0])
    assert vortex_of(env).magnitude == 0.0


def test_axis_moves_by_max_speed_dt_clamped_and_strength_sets_the_magnitude() -> None:
    env = gym.make(ID)
    u = env.unwrapped
    env.reset(seed=0, options={"tornado": [1.98, 0.0]})
    step = u.max_speed * u.dt  # 2.5 cm per step at full speed
    env.step(np.array([0.5, -1.0, 0.0], dtype=np.float32))
    assert u.task_state[th.T_CX] == 1.98 + 0.5 * step  # 1.9925: inside the workspace
    assert u.task_state[th.T_CY] == -step
    assert u.task_state[th.T_MAG] == pytest.approx(0.5 * u.max_magnitude)
    env.step(np.array([3.0, 0.0, 7.0], dtype=np.float32))  # clipped to (1, 0, 1)
    assert u.task_state[th.T_CX] == u.half_size  # clamped to the workspace
    assert u.task_state[th.T_MAG] == u.max_magnitude
    tornado = vortex_of(env)  # the simulator's tornado is the task state's
    assert np.array_equal(tornado.center, [u.half_size, -step, 0.0])
    assert tornado.magnitude == u.max_magnitude and tornado.pull == u.pull
    assert tornado.core == u.core
    obs, *_ = env.step(CALM)
    assert u.task_state[th.T_MAG] == 0.0 == vortex_of(env).magnitude and obs[2] == 0.0


def test_calm_tornado_leaves_the_particles_where_they_are() -> None:
    env = gym.make(ID)
    u = env.unwrapped
    env.reset(seed=2, options={"cluster": [0.0, 0.0], "tornado": [0.1, 0.0]})
    before = u.system.x.copy()
    for _ in range(10):
        env.step(CALM)
    assert np.array_equal(u.system.x, before) and np.all(u.system.v == 0.0)


def test_swirl_turns_a_particle_counter_clockwise_at_its_terminal_speed() -> None:
    """On the floor the drag holds a sliding particle at the speed where the swirl's force
    ``magnitude R / (R^2 + core^2)`` balances drag and friction ``mu (m g - pull / R_c)``:
    at R = 0.3 m, 0.465 m/s at the defaults; it moves round the axis, drifting out only as
    the centrifugal force makes it, and stays on the floor (the pull is below its weight)."""
    env = gym.make(ID, n_particles=1)
    u = env.unwrapped
    env.reset(seed=0, options={"tornado": [0.0, 0.0]})
    R = 0.3
    place(env, np.array([[R, 0.0]]))

    def terminal_speed(r: float) -> float:
        rc = math.hypot(r, u.core)
        force = u.max_magnitude * r / rc**2
        grip = u.friction * (u.mass * G - u.pull / rc)
        return (force - grip) / u.drag

    assert terminal_speed(R) == pytest.approx(0.465, abs=1e-3)
    for _ in range(10):  # 0.5 s: about a quarter of a turn
        env.step(FULL)
    x, v = u.system.x[0], u.system.v[0]
    r = math.hypot(x[0], x[1])
    speed = terminal_speed(r)
    assert np.linalg.norm(v) == pytest.approx(speed, rel=0.01)
    assert x[1] > 0.15 and x[0] > 0.0  # turned counter-clockwise, by ~0.8 rad
    # it drifts outwards slowly: the centrifugal force m v^2 / r against the drag and the
    # friction, whose damping of a radial motion across the sliding is mu N / v (kg/s)
    normal = u.mass * G - u.pull / math.hypot(r, u.core)
    drift = u.mass * speed**2 / r / (u.drag + u.friction * normal / speed)
    assert drift == pytest.approx(0.02, abs=0.001)
    assert np.dot(v[:2], x[:2]) / r == pytest.approx(drift, rel=0.1)
    assert r == pytest.approx(R, abs=0.02) and x[2] == 0.0


def test_a_tornado_beside_the_cluster_rolls_it_along() -> None:
    """Inside the core the swirl turns the particles nearly rigidly: a tornado standing still
    0.2 m to the left of the cluster (+y of it) moves its centroid the way the controller
    uses, towards +x (ccw: the velocity at r = (0, -0.2) is along +x)."""
    env = gym.make(ID)
    u = env.unwrapped
    env.reset(seed=4, options={"cluster": [0.0, 0.0], "tornado": [0.0, 0.2]})
    start = u.system.x[:, :2].mean(axis=0)
    for _ in range(10):
        env.step(FULL)
    moved = u.system.x[:, :2].mean(axis=0) - start
    assert moved[0] > 0.08 and abs(moved[1]) < 0.5 * moved[0]  # 0.12 m, (0.12, 0.01)


def test_success_counts_the_particles_inside_the_goal_disc() -> None:
    env = gym.make(ID, n_particles=10)  # 8 of 10 make a success
    u = env.unwrapped
    env.reset(seed=0, options={"goal": [0.0, 0.0], "tornado": [1.5, 1.5]})
    radius = u.goal_radius
    inside = np.stack([np.full(10, 0.99 * radius), np.zeros(10)], axis=1)  # on the x axis
    outside = inside + np.array([1.02 * radius - inside[0, 0], 0.0])  # just beyond the rim
    for k in range(11):
        xy = np.where(np.arange(10)[:, None] < k, inside, outside)
        place(env, xy)
        obs, _, terminated, truncated, info = env.step(CALM)
        assert info["fraction_inside"] == k / 10 and obs[7] == np.float32(k / 10)
        assert terminated == info["is_success"] == (k >= 8) and not truncated
        assert info["reward_success"] == (10.0 if k >= 8 else 0.0)


def test_rewards_are_the_progress_of_distance_fraction_and_approach() -> None:
    env = gym.make(ID, n_particles=4)
    u = env.unwrapped
    env.reset(seed=0, options={"goal": [0.0, 0.0], "tornado": [-1.0, 0.0]})
    ring = np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0]])
    place(env, 1.2 * ring)  # mean distance 1.2 m, centroid at the goal
    env.step(CALM)
    assert u.task_state[th.T_DIST] == pytest.approx(1.2)
    place(env, np.concatenate([0.3 * ring[:2], 1.2 * ring[2:]]))  # 2 of 4 now inside
    _, reward, terminated, _, info = env.step(np.array([1.0, 0.0, -1.0]))
    d = (2 * 0.3 + 2 * 1.2) / 4
    assert info["distance"] == pytest.approx(d)
    assert info["reward_dist"] == pytest.approx(10.0 * (1.2 - d))  # progress_weight 10 / m
    assert info["reward_inside"] == pytest.approx(10.0 * 0.5)  # inside_weight 10
    gap_before = 1.0
    centroid = np.array([0.3 - 1.2, 0.3 - 1.2]) / 4
    gap_after = np.linalg.norm(centroid - [-1.0 + 0.025, 0.0])
    assert info["reward_approach"] == pytest.approx(gap_before - gap_after)
    assert info["reward_ctrl"] == 0.0 and not terminated
    parts = ("reward_dist", "reward_inside", "reward_approach", "reward_ctrl", "reward_success")
    assert reward == pytest.approx(sum(info[k] for k in parts))
    _, reward, *_ = env.step(CALM)  # nothing moves: no progress, no reward
    assert reward == 0.0


def test_reset_options_and_validation() -> None:
    env = gym.make(ID)
    with pytest.raises(ValueError, match="unknown reset options"):
        env.reset(options={"target": [0.0, 0.0, 0.0]})
    with pytest.raises(ValueError, match=r"options\['goal'\] must lie in the workspace"):
        env.reset(options={"goal": [2.5, 0.0]})
    with pytest.raises(ValueError, match=r"options\['tornado'\]"):
        env.reset(options={"tornado": [0.0, np.nan]})
    with pytest.raises(ValueError, match=r"options\['cluster'\]"):
        env.reset(options={"cluster": [0.0, 0.0, 0.0]})
    lift_off = 0.01 * G * 0.6
    for kw, name in (({"n_particles": 0}, "n_particles"), ({"n_particles": 2.0}, "n_particles"),
                     ({"mass": 0.0}, "mass"), ({"drag": -0.1}, "drag"),
                     ({"friction": np.nan}, "friction"), ({"core": 0.0}, "core"),
                     ({"tightness": -1.0}, "tightness"), ({"pull": lift_off}, "pull"),
                     ({"pull": True}, "pull"), ({"min_magnitude": -0.1}, "min_magnitude"),
                     ({"max_magnitude": -0.1}, "max_magnitude"),
                     ({"max_speed": 0.0}, "max_speed"), ({"half_size": -1.0}, "half_size"),
                     ({"spawn_half_size": 2.5}, "spawn_half_size"),
                     ({"scatter_radius": 0.0}, "scatter_radius"),
                     ({"goal_radius": math.inf}, "goal_radius"),
                     ({"min_goal_distance": 3.5}, "min_goal_distance"),
                     ({"success_fraction": 0.0}, "success_fraction"),
                     ({"success_fraction": 1.5}, "success_fraction"),
                     ({"progress_weight": -1.0}, "progress_weight"),
                     ({"success_bonus": "10"}, "success_bonus"),
                     ({"dt": 0.0}, "dt"), ({"substeps": 0}, "substeps"),
                     ({"integrator": "rk45"}, "integrator")):
        with pytest.raises(ValueError, match=rf"\b{name}\b.*must"):
            th.TornadoHerdEnv(**kw)
    with pytest.raises(ValueError, match=r"pull must be finite and < mass g core = 0\.05886"):
        th.TornadoHerdEnv(pull=0.06)


@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_non_finite_action_raises_and_changes_nothing(bad: float) -> None:
    env = gym.make(ID)
    env.reset(seed=0)
    env.step(np.array([0.3, 0.2, 0.5], dtype=np.float32))
    u = env.unwrapped
    before = (u.system.get_state(), u.task_state, u._batch.vort.copy())
    with pytest.raises(ValueError, match="finite"):
        env.step(np.array([0.0, bad, 0.0]))
    assert np.array_equal(before[0], u.system.get_state())
    assert np.array_equal(before[1], u.task_state) and np.array_equal(before[2], u._batch.vort)
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros(2))
    venv = gym.make_vec(ID, num_envs=3, vectorization_mode="vector_entry_point")
    venv.reset(seed=0)
    a = np.zeros((3, 3))
    a[1, 2] = bad
    with pytest.raises(ValueError, match="finite"):
        venv.step(a)


def test_divergence_truncates() -> None:
    """Drag 10 kg/s on 10 g (rate 1000 1/s) at h = 25 ms: h * rate = 25, far beyond the bound
    2; without friction (which would stop the reversing particles) the first swirl diverges."""
    env = gym.make(ID, drag=10.0, friction=0.0)
    env.reset(seed=0, options={"cluster": [0.0, 0.0], "tornado": [0.0, 0.0]})
    with pytest.warns(PhysicsDivergenceWarning, match="h\\*rate = 25"):
        for _ in range(20):
            obs, _, terminated, truncated, info = env.step(FULL)
            if truncated:
                break
    assert truncated and info["diverged"] and not terminated
    assert env.observation_space.contains(obs)


def _scripted_vector_run(autoreset_mode: gym.vector.AutoresetMode, steps: int = 200,
                         limit: int = 110) -> None:
    """The vector env, driven by the scripted controller with a little noise through successes,
    time limits and autoresets, equals single envs seeded alike, task states included."""
    noise = np.random.default_rng(0).normal(scale=0.05, size=(steps, 4, 3))
    ends = vector_matches_singles(
        ID, lambda obs, k: (SCRIPTED(obs, max_speed=1.0) + noise[k]).astype(np.float32),
        n=4, steps=steps, limit=limit, mode=autoreset_mode, kwargs=QUICK)
    assert ends["success"] >= 2 and ends["limit"] >= 1


@pytest.mark.parametrize("mode", [gym.vector.AutoresetMode.NEXT_STEP,
                                  gym.vector.AutoresetMode.SAME_STEP])
def test_vector_env_equals_single_envs_through_successes_and_autoresets(
        mode: gym.vector.AutoresetMode) -> None:
    _scripted_vector_run(mode)


def test_seeded_runs_repeat() -> None:
    assert_seeded_runs_repeat(ID, 40)


def test_pickle_mid_episode_continues_identically() -> None:
    env = gym.make(ID)
    obs, _ = env.reset(seed=1_000_000)
    for _ in range(100):  # under way: the tornado at the cluster, rolling it
        obs, _, terminated, truncated, _ = env.step(scripted(obs))
        assert not (terminated or truncated)
    assert env.unwrapped.task_state[th.T_MAG] > 0.0
    clone = pickle.loads(pickle.dumps(env))  # carries the scene the actions set
    assert np.array_equal(clone.unwrapped._batch.vort, env.unwrapped._batch.vort)
    assert_pickle_continues_to_success(env, obs, scripted)  # on to a success, alike


def test_vector_env_pickles_mid_episode() -> None:
    venv = gym.make_vec(ID, num_envs=3, vectorization_mode="vector_entry_point").unwrapped
    obs, _ = venv.reset(seed=7)
    for _ in range(60):
        obs = venv.step(SCRIPTED(obs))[0]
    assert_vector_pickle_continues(venv, obs, SCRIPTED, 30)


def _pixels(frame: np.ndarray, colour: tuple[int, ...]) -> np.ndarray:
    """(row, column) of the pixels of exactly ``colour``."""
    return np.argwhere(np.all(frame == colour, axis=-1))


def test_rgb_array_shows_goal_and_tornado_where_they_are_and_its_strength() -> None:
    env = gym.make(ID, render_mode="rgb_array")
    u = env.unwrapped
    env.reset(seed=0, options={"goal": [-1.0, 1.0], "tornado": [0.5, -0.5],
                               "cluster": [1.0, 1.0]})
    calm = env.render()
    w, h = u.frame_size
    assert calm.shape == (h, w, 3) and calm.dtype == np.uint8
    canvas = u._canvas
    col, row = canvas.to_px(np.array([-1.0, 1.0]))
    goal = _pixels(calm, TARGET).mean(axis=0)
    assert goal == pytest.approx([row, col], abs=1.5)  # the goal's ring and centre dot
    col, row = canvas.to_px(np.array([0.5, -0.5]))
    grey = _pixels(calm, th.TORNADO_OFF)
    assert len(grey) > 100 and grey.mean(axis=0) == pytest.approx([row, col], abs=2.0)
    assert len(_pixels(calm, th.TORNADO_ON)) == 0
    env.step(FULL)
    full = env.render()
    red = _pixels(full, th.TORNADO_ON)
    assert len(red) > len(grey) and len(_pixels(full, th.TORNADO_OFF)) == 0  # thicker, red
    assert red.mean(axis=0) == pytest.approx([row, col], abs=2.0)
    assert u.tornado_colour(0.5) == (182, 95, 95)
    venv = gym.make_vec(ID, num_envs=2, vectorization_mode="vector_entry_point",
                        render_mode="rgb_array")
    venv.reset(seed=0)
    frames = venv.render()
    assert len(frames) == 2 and all(len(_pixels(f, TARGET)) > 20 for f in frames)
    assert not np.array_equal(frames[0], frames[1])


def test_scripted_controller_solves_and_random_policy_does_not() -> None:
    """The issue's evaluation: 100 episodes from seed 1_000_000 (about 2 s)."""
    episodes, seed = 100, 1_000_000
    solved = rollout("TornadoHerd-v0", {}, SCRIPTED, episodes, seed)
    assert solved["success_rate"] >= 0.95
    space = gym.make(ID).action_space
    rand = rollout("TornadoHerd-v0", {}, random_policy(space, seed), episodes, seed)
    assert rand["success_rate"] < 0.05
    assert solved["mean_return"] > rand["mean_return"] + 20.0
