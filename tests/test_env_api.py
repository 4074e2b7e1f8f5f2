"""The Gymnasium contract of every registered particle env: checkers, seeding, pickling,
rendering, action validation, divergence and the exposed simulator."""

from __future__ import annotations

import os
import pickle
import subprocess
import sys
import warnings
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import particle_env
import sim
from particle_env import PhysicsDivergenceWarning

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("SDL_AUDIODRIVER", "dummy")

IDS = particle_env.FORCE_ENV_IDS
ROOT = Path(__file__).resolve().parents[1]


def rollout(env: gym.Env, seed: int, steps: int = 60) -> list[np.ndarray]:
    obs, _ = env.reset(seed=seed)
    env.action_space.seed(seed)
    out = [obs]
    for _ in range(steps):
        obs, reward, terminated, truncated, _ = env.step(env.action_space.sample())
        out += [obs, np.array([reward, terminated, truncated])]
        if terminated or truncated:
            out.append(env.reset()[0])
    return out


@pytest.mark.parametrize("env_id", IDS)
def test_checkers_pass_without_warnings(env_id: str) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(gym.make(env_id, render_mode="rgb_array").unwrapped)
        sb3_check_env(gym.make(env_id), warn=True)


def test_checkers_pass_for_chain_variants() -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for kw in ({"dim": 3}, {"control": "all"}, {"n_particles": 3, "stiffness": (100, 300)}):
            check_env(gym.make("particle_env/ChainReach-v0", **kw).unwrapped)


@pytest.mark.parametrize("env_id", IDS)
def test_same_seed_same_rollout(env_id: str) -> None:
    a = rollout(gym.make(env_id), 3)
    b = rollout(gym.make(env_id), 3)
    assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))
    c = rollout(gym.make(env_id), 4)
    assert not np.array_equal(a[0], c[0])


@pytest.mark.parametrize("env_id", IDS)
def test_pickle_round_trip_continues_identically(env_id: str) -> None:
    env = gym.make(env_id)
    env.reset(seed=5)
    for _ in range(7):
        env.step(env.action_space.sample())
    clone = pickle.loads(pickle.dumps(env))
    assert np.array_equal(clone.unwrapped.system.x, env.unwrapped.system.x)
    action = np.full(env.action_space.shape, 0.3, dtype=np.float32)
    for _ in range(5):
        assert np.array_equal(env.step(action)[0], clone.step(action)[0])
    assert np.array_equal(env.reset()[0], clone.reset()[0])  # the random stream travels too


@pytest.mark.parametrize("env_id", IDS)
def test_rgb_array_frames(env_id: str) -> None:
    env = gym.make(env_id, render_mode="rgb_array")
    env.reset(seed=0)
    first = env.render()
    w, h = env.unwrapped.frame_size
    assert first.shape == (h, w, 3) and first.dtype == np.uint8
    for _ in range(15):
        env.step(np.ones(env.action_space.shape, dtype=np.float32))
    assert not np.array_equal(first, env.render())


def test_rgb_array_needs_no_pygame() -> None:
    code = ("import sys, gymnasium as gym, particle_env\n"
            "env = gym.make('particle_env/VortexNav-v0', render_mode='rgb_array')\n"
            "env.reset(seed=0)\n"
            "assert env.render().shape == (256, 256, 3)\n"
            "assert 'pygame' not in sys.modules\n")
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    subprocess.run([sys.executable, "-c", code], check=True, env=env, cwd=ROOT)


def test_human_mode_opens_a_window() -> None:
    pytest.importorskip("pygame")
    env = gym.make("particle_env/ParticleReach-v0", render_mode="human")
    env.reset(seed=0)
    env.step(env.action_space.sample())
    env.close()


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
@pytest.mark.parametrize("env_id", IDS)
def test_non_finite_action_raises_and_leaves_state(env_id: str, bad: float) -> None:
    env = gym.make(env_id)
    env.reset(seed=1)
    env.step(env.action_space.sample())
    ps = env.unwrapped.system
    before = (ps.get_state(), ps.t, ps.control.copy())
    action = np.zeros(env.action_space.shape)
    action[0] = bad
    with pytest.raises(ValueError, match="finite"):
        env.step(action)
    with pytest.raises(ValueError, match="finite"):
        env.step(action.tolist())
    assert np.array_equal(before[0], ps.get_state()) and before[1] == ps.t
    assert np.array_equal(before[2], ps.control)


def test_out_of_range_actions_are_clipped() -> None:
    a, b = gym.make("particle_env/ParticleReach-v0"), gym.make("particle_env/ParticleReach-v0")
    a.reset(seed=2)
    b.reset(seed=2)
    oa = a.step(np.array([5.0, -7.0]))[0]
    ob = b.step(np.array([1.0, -1.0], dtype=np.float32))[0]
    assert np.array_equal(oa, ob)


def test_divergence_truncates_with_warning() -> None:
    env = gym.make("particle_env/ChainReach-v0", stiffness=1e6, integrator="symplectic_euler")
    env.reset(seed=0)
    with pytest.warns(PhysicsDivergenceWarning, match="h\\*omega_max"):
        for _ in range(50):
            obs, _, terminated, truncated, info = env.step(env.action_space.sample())
            if truncated:
                break
    assert truncated and info["diverged"] and not terminated
    assert np.isfinite(obs).all() and env.observation_space.contains(obs)


def test_implicit_euler_stays_stable_where_explicit_diverges() -> None:
    if "implicit_euler" not in sim.METHODS:
        pytest.skip("implicit_euler not in sim.METHODS yet")
    env = gym.make("particle_env/ChainReach-v0", stiffness=1e6, integrator="implicit_euler")
    env.reset(seed=0)
    with warnings.catch_warnings():
        warnings.simplefilter("error", PhysicsDivergenceWarning)
        for _ in range(40):
            obs, _, _, truncated, info = env.step(env.action_space.sample())
            assert not info["diverged"] and not truncated
    assert np.isfinite(obs).all()


@pytest.mark.parametrize("env_id", IDS)
def test_unwrapped_exposes_the_simulator_and_info(env_id: str) -> None:
    env = gym.make(env_id)
    env.reset(seed=0)
    ps = env.unwrapped.system
    assert isinstance(ps, sim.ParticleSystem)
    x0 = ps.x.copy()
    _, reward, _, _, info = env.step(np.ones(env.action_space.shape, dtype=np.float32))
    assert not np.array_equal(x0, ps.x) and ps.t == pytest.approx(env.unwrapped.dt)
    terms = info["reward_dist"] + info["reward_ctrl"] + info["reward_success"]
    assert reward == pytest.approx(terms)
    assert {"is_success", "distance", "diverged"} <= set(info)


def test_reset_options_and_domain_randomisation() -> None:
    env = gym.make("particle_env/ChainReach-v0", stiffness=(100.0, 400.0))
    env.reset(seed=0, options={"target": [0.5, 0.0]})
    assert np.array_equal(env.unwrapped.target, [0.5, 0.0])
    ks = {float(env.unwrapped._batch.sp_par[0, 0, 0]) for _ in range(3) if env.reset()}
    assert len(ks) == 3 and all(100.0 <= k <= 400.0 for k in ks)
    env.reset(options={"stiffness": 250.0})
    assert env.unwrapped._batch.sp_par[0, 0, 0] == 250.0
    with pytest.raises(ValueError, match="unknown reset options"):
        env.reset(options={"gravity": 1.0})
    # a target the observation would show clipped (its bound is 10 m) is refused, not rewarded
    before = env.unwrapped.target.copy()
    with pytest.raises(ValueError, match=r"options\['target'\] must lie within \[-10, 10\] m"):
        env.reset(options={"target": [50.0, 0.0]})
    np.testing.assert_array_equal(env.unwrapped.target, before)  # a refused reset changes nothing
    venv = gym.make_vec("particle_env/ChainReach-v0", num_envs=2,
                        vectorization_mode="vector_entry_point")
    with pytest.raises(ValueError, match=r"options\['target'\]"):
        venv.reset(options={"target": [1e200, 0.0]})


@pytest.mark.parametrize("seed", [1.5, True, "ab", [1], [1, 2.0], -1, [0, -2]])
def test_vector_env_refuses_bad_seeds(seed: object) -> None:
    venv = gym.make_vec("particle_env/ParticleReach-v0", num_envs=2,
                        vectorization_mode="vector_entry_point")
    with pytest.raises(ValueError, match=r"\bseed\b.*(list of 2 ints|>= 0)"):
        venv.reset(seed=seed)  # type: ignore[arg-type]
    obs, _ = venv.reset(seed=[None, 3])
    again, _ = venv.reset(seed=(4, 3))
    np.testing.assert_array_equal(obs[1], again[1])  # copy 1 seeded 3 both times


def test_success_terminates() -> None:
    env = gym.make("particle_env/ParticleReach-v0")
    env.reset(seed=0)
    ps = env.unwrapped.system
    ps.x = env.unwrapped.target[None]
    ps.v = np.zeros((1, 2))
    # hover: thrust cancels the weight (m g / max_thrust)
    _, _, terminated, _, info = env.step(np.array([0.0, 9.81 / 20.0]))
    assert terminated and info["is_success"] and info["reward_success"] == 10.0
