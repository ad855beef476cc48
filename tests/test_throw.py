"""SMC/Throw-v0: the 7-joint arm, the release, ballistic flight, landing in a bin, rewards and bad input."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import smc_envs  # noqa: F401  (registers the SMC/ ids)
from smc_envs.arm7 import ARM7_JOINTS
from smc_envs.throw import BALL_RADIUS, IN_BIN

THROW = "SMC/Throw-v0"
GRAVITY = 9.81


def underarm_throw(speed: float, pan: float = 0.0, start: int = 4) -> list[np.ndarray]:
    """A 20-step trajectory: turn to `pan`, then swing the shoulder up at `speed` (action units) from step `start`."""
    actions = []
    for step in range(20):
        action = np.zeros(7)
        action[0] = np.clip(pan / 0.4 - step, -1.0, 1.0) if step < 3 and pan else 0.0  # pan over the first steps, 0.4 rad a step
        action[1] = -speed if step >= start else 0.0
        actions.append(action)
    return actions


def run(env: gym.Env, actions: list[np.ndarray], seed: int, options: dict | None = None) -> tuple[list, list, list]:
    observations, rewards, infos = [env.reset(seed=seed, options=options)[0]], [], []
    for action in actions:
        obs, reward, terminated, truncated, info = env.step(action)
        observations.append(obs), rewards.append(reward), infos.append(info)
        if terminated or truncated:
            break
    return observations, rewards, infos


def predicted_touchdown(position: np.ndarray, velocity: np.ndarray) -> np.ndarray:
    """Where a ball released at `position` with `velocity` first reaches the floor (its centre at BALL_RADIUS), no drag."""
    height = position[2] - BALL_RADIUS
    time = (velocity[2] + math.sqrt(velocity[2] ** 2 + 2 * GRAVITY * height)) / GRAVITY
    return position[:2] + velocity[:2] * time


def test_the_arm_has_the_pr2_joints_and_the_ball_starts_in_the_hand():
    env = gym.make(THROW, obs_mode="state", reset_noise_scale=0.0)
    obs, info = env.reset(seed=0)
    unwrapped = env.unwrapped
    assert [unwrapped.model.joint(name).qposadr[0] for name in ARM7_JOINTS] == list(unwrapped._arm.qpos)
    assert env.action_space.shape == (7,) and obs.shape == (26,)
    np.testing.assert_allclose(obs[14:17], unwrapped._arm.grip_position(unwrapped.data), atol=1e-9)
    assert obs[24] == obs[25] == 0 and info["task_error"] > 0.9 and not info["is_success"]
    assert info["task_state"].shape == (26 + 6,)
    np.testing.assert_array_equal(info["task_state"][26:28], obs[20:22])  # the target bin comes first
    for _ in range(9):  # held through the first 9 steps of a swing
        obs, *_ = env.step(np.array([0, -0.3, 0, 0, 0, 0, 0]))
        np.testing.assert_allclose(obs[14:17], unwrapped._arm.grip_position(unwrapped.data), atol=0.02)
        assert obs[24] == 0


def test_a_ball_thrown_into_the_red_bin_is_a_success_and_excellent():
    env = gym.make(THROW, obs_mode="state", reward_mode="qualitative")
    observations, _, _ = run(env, underarm_throw(0.35), seed=3)
    touchdown = observations[-1][22:24]
    observations, rewards, infos = run(env, underarm_throw(0.35), seed=3, options={"target": touchdown.tolist()})
    final = observations[-1]
    assert final[25] == 1 and infos[-1]["is_success"] and infos[-1]["qualitative_reward"] == 3
    assert rewards[-1] == 3.0 and sum(rewards[:-1]) == 0.0
    assert np.linalg.norm(final[14:16] - final[20:22]) <= IN_BIN
    # elsewhere: not a success, and the category follows the touchdown distance
    observations, rewards, infos = run(env, underarm_throw(0.35), seed=3, options={"target": (touchdown + [0.0, 0.8]).tolist()})
    assert not infos[-1]["is_success"] and infos[-1]["qualitative_reward"] == 1 and rewards[-1] == 1.0


def test_terminal_and_dense_rewards_count_the_landing_distance_once():
    terminal = gym.make(THROW, obs_mode="state", reward_mode="terminal")
    _, rewards, infos = run(terminal, underarm_throw(0.35), seed=5)
    assert sum(rewards[:-1]) == 0.0 and rewards[-1] == pytest.approx(-infos[-1]["task_error"])
    dense = gym.make(THROW, obs_mode="state")
    _, rewards, infos = run(dense, underarm_throw(0.35), seed=5)
    distance = sum(info["reward_dist"] for info in infos)
    assert distance == pytest.approx(-infos[-1]["task_error"]) and sum(info["reward_dist"] != 0 for info in infos) == 1
    assert sum(rewards) == pytest.approx(distance + sum(info["reward_ctrl"] for info in infos))


def test_release_by_action_and_a_weak_motor():
    env = gym.make(THROW, obs_mode="state", release="action")
    assert env.action_space.shape == (8,)
    env.reset(seed=0)
    for step in range(6):
        obs, *_ = env.step(np.array([0, -0.35 if step >= 4 else 0, 0, 0, 0, 0, 0, -1.0]))
        assert obs[24] == 0  # not released while the eighth value stays negative
    obs, *_ = env.step(np.array([0, -0.35, 0, 0, 0, 0, 0, 1.0]))
    assert obs[24] == 1
    normal = gym.make(THROW, obs_mode="state")
    strong, _, _ = run(normal, underarm_throw(0.35), seed=7)
    weak, _, _ = run(normal, underarm_throw(0.35), seed=7, options={"motor_gain": 0.5})
    assert np.linalg.norm(weak[10][17:20]) < 0.8 * np.linalg.norm(strong[10][17:20])  # a slower swing releases the ball slower


def test_bad_input_raises_clearly():
    with pytest.raises(ValueError, match="release"):
        gym.make(THROW, release="throw")
    with pytest.raises(ValueError, match="release_step"):
        gym.make(THROW, release_step=0)
    with pytest.raises(ValueError, match="max_step"):
        gym.make(THROW, max_step=0.0)
    with pytest.raises(ValueError, match="obs_mode"):
        gym.make(THROW, obs_mode="features")
    env = gym.make(THROW, obs_mode="state")
    with pytest.raises(ValueError, match="target"):
        env.reset(seed=0, options={"target": [0.1, 0.0]})
    with pytest.raises(ValueError, match="ball_mass"):
        env.reset(seed=0, options={"ball_mass": 0.0})
    with pytest.raises(ValueError, match="camera_offset"):
        env.reset(seed=0, options={"camera_offset": 45})
    bandit = gym.make("SMC/ThrowBandit-v0", obs_mode="state")
    bandit.reset(seed=0)
    with pytest.raises(ValueError, match="shape"):
        bandit.step(np.zeros((20, 6)))


def test_the_scripted_expert_puts_the_ball_in_the_red_bin():
    """ThrowExpert, calibrated in simulation, on seeds it was not developed on (development used 100-199)."""
    from smc_envs.experts import ThrowExpert

    expert = ThrowExpert(gym.make(THROW, obs_mode="state").unwrapped)
    env = gym.make(THROW, obs_mode="state")
    rng = np.random.default_rng(0)
    successes, angles = [], []
    for seed in range(300, 310):
        _, info = env.reset(seed=seed)
        actions, parameters = expert.trajectory(info["task_state"], rng)
        assert actions.shape == (20, 7) and np.abs(actions).max() <= 1.0
        for action in actions:
            _, _, terminated, truncated, info = env.step(action)
            if terminated or truncated:
                break
        successes.append(info["is_success"])
        angles.append(parameters["release_angle"])
    assert sum(successes) >= 9, successes
    assert np.ptp(angles) > 0.1  # the free parameter is drawn: the trajectories differ
    with pytest.raises(ValueError, match="release='step'"):
        ThrowExpert(gym.make(THROW, obs_mode="state", release="action").unwrapped)
