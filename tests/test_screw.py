"""SMC/Screw-v0: the thread, the grasp reflex, the expert, rewards, perturbations and bad input."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import smc_envs  # noqa: F401  (registers the SMC/ ids)
from smc_envs.experts import ScrewExpert, joint_path
from smc_envs.screw import SEATED, START_POSE

SCREW = "SMC/Screw-v0"


def run(env: gym.Env, actions: np.ndarray) -> tuple[list, list, list]:
    observations, rewards, infos = [], [], []
    for action in actions:
        obs, reward, terminated, truncated, info = env.step(action)
        observations.append(obs), rewards.append(reward), infos.append(info)
        if terminated or truncated:
            break
    return observations, rewards, infos


def expert_episode(env: gym.Env, seed: int, options: dict | None = None) -> tuple[np.ndarray, list, list, list]:
    _, info = env.reset(seed=seed, options=options)
    actions, _ = ScrewExpert(env.unwrapped).trajectory(info["task_state"], np.random.default_rng(seed))
    return (info["task_state"], *run(env, actions))


def tilted_approach(env: gym.Env, task_state: np.ndarray, tilt: float, offset: float = 0.0, height: float = 0.0,
                    turn: bool = True) -> np.ndarray:
    """The expert's motion onto the cap and its turning, with the hand tilted `tilt` rad off the cap's axis,
    the grip point `offset` m off the axis (along x) and `height` m above the grasp point; no turn if not `turn`."""
    arm, model = env.unwrapped._arm, env.unwrapped.model
    pointing = {0: np.array([math.sin(tilt), 0.0, -math.cos(tilt)])}
    target = task_state[14:17] + (offset, 0.0, height)
    above, _ = arm.solve_pose(model, target + (0.0, 0.0, 0.06), pointing, start=START_POSE)
    grasp, _ = arm.solve_pose(model, target, pointing, start=above)
    above[6] = grasp[6] = -3.0
    turned = grasp.copy()
    turned[6] = 3.0 if turn else -3.0
    return joint_path(task_state[0:7], [(above, 8), (grasp, 2), (grasp, 1), (turned, 18)], env.unwrapped.max_step, 40)


def test_the_state_observation_and_the_start():
    env = gym.make(SCREW, obs_mode="state")
    obs, info = env.reset(seed=0)
    assert env.action_space.shape == (7,) and obs.shape == (24,) and info["task_state"].shape == (28,)
    assert obs[20] == 0.0 and 0.5 <= obs[21] <= 1.0 and obs[22] == obs[23] == 0.0
    assert info["task_error"] == obs[21] and info["qualitative_reward"] == 0 and not info["is_success"]
    np.testing.assert_allclose(info["task_state"][27], obs[21], atol=1e-9)  # the turns needed, at the start
    pixels = gym.make(SCREW)
    image, _ = pixels.reset(seed=0)
    assert image.shape == (64, 64, 3) and image.dtype == np.uint8


def test_the_expert_seats_the_cap_and_that_is_excellent():
    env = gym.make(SCREW, obs_mode="state", reward_mode="terminal")
    start, observations, rewards, infos = expert_episode(env, seed=3)
    final = observations[-1]
    assert infos[-1]["is_success"] and infos[-1]["qualitative_reward"] == 3 and final[21] <= SEATED
    assert len(observations) < 40  # a seated cap ends the episode
    assert final[20] == pytest.approx(start[27], abs=SEATED) and final[23] == 1.0
    assert sum(rewards[:-1]) == 0.0 and rewards[-1] == pytest.approx(2.0, abs=SEATED)


def test_the_fingers_close_by_themselves_at_the_cap_and_the_thread_engages_when_aligned():
    env = gym.make(SCREW, obs_mode="state")
    _, observations, _, _ = expert_episode(env, seed=1)
    grasped = np.array([obs[23] for obs in observations])
    engaged = np.array([obs[22] for obs in observations])
    first = int(np.argmax(grasped))
    assert grasped[0] == 0 and grasped[first:].all()  # closed once, and for good
    distance = np.linalg.norm(observations[first - 1][17:20] - observations[first - 1][14:17])
    assert distance <= 0.015  # the reflex fired where the grip point was near the cap's top
    assert engaged[first:].all()


def test_the_thread_engages_with_the_grip_point_10_mm_off_the_axis():
    """Within the 15 mm tolerance (a hand tilted off the axis never engages: tests/test_physics.py)."""
    env = gym.make(SCREW, obs_mode="state")
    _, info = env.reset(seed=5)
    observations, _, _ = run(env, tilted_approach(env, info["task_state"], tilt=0.0, offset=0.010))
    assert observations[-1][23] == 1.0 and any(obs[22] for obs in observations) and observations[-1][20] > 0.2


def test_the_qualitative_categories_grade_the_approach():
    """Seated 3 (the expert's test); grasped, or within 3 cm of the grasp point, 2; within 8 cm 1; never that near 0."""
    env = gym.make(SCREW, obs_mode="state", reward_mode="qualitative")
    outcomes = {}
    approaches = {"grasped": {}, "close": {"height": 0.022}, "near": {"height": 0.05}, "far": {"height": 0.12}}
    for name, kwargs in approaches.items():
        _, info = env.reset(seed=6)
        observations, rewards, infos = run(env, tilted_approach(env, info["task_state"], tilt=0.0, turn=False, **kwargs))
        closest = min(np.linalg.norm(obs[17:20] - obs[14:17]) for obs in observations)
        outcomes[name] = (rewards[-1], infos[-1]["qualitative_reward"], observations[-1][23], closest)
    assert outcomes["grasped"][:3] == (2.0, 2, 1.0)
    assert outcomes["close"][:3] == (2.0, 2, 0.0) and 0.015 < outcomes["close"][3] <= 0.03
    assert outcomes["near"][:3] == (1.0, 1, 0.0) and 0.03 < outcomes["near"][3] <= 0.08
    assert outcomes["far"][:3] == (0.0, 0, 0.0) and outcomes["far"][3] > 0.08


def test_a_stiff_cap_and_a_weak_motor_leave_it_short_of_the_seat():
    env = gym.make(SCREW, obs_mode="state")
    _, observations, _, infos = expert_episode(env, seed=2, options={"cap_friction": 300.0})
    assert not infos[-1]["is_success"] and observations[-1][21] > 0.1 and infos[-1]["perturbation_active"]
    _, observations, _, infos = expert_episode(env, seed=2, options={"motor_gain": 0.5})
    assert not infos[-1]["is_success"]


def test_dense_reward_counts_the_approach_and_the_turns():
    env = gym.make(SCREW, obs_mode="state")
    _, observations, rewards, infos = expert_episode(env, seed=4)
    turns = sum(info["reward_turn"] for info in infos) / env.unwrapped.reward_turn_weight
    assert turns == pytest.approx(observations[-1][20], abs=1e-9)
    assert infos[0]["reward_dist"] == pytest.approx(-np.linalg.norm(observations[0][17:20] - observations[0][14:17]))
    assert infos[-1]["reward_dist"] > -0.01  # the grip point at the cap's top at the end


def test_bad_input_is_refused_with_the_accepted_values():
    env = gym.make(SCREW, obs_mode="state")
    with pytest.raises(ValueError, match="'bottle'"):
        env.reset(options={"bottle": [2.0, 0.0]})
    with pytest.raises(ValueError, match="'turns' must be a number from 0.05 to 1.5"):
        env.reset(options={"turns": 3})
    with pytest.raises(ValueError, match="'cap_friction' must be > 0"):
        env.reset(options={"cap_friction": 0})
    with pytest.raises(ValueError, match="max_step"):
        gym.make(SCREW, max_step=2.0)
    bandit = gym.make("SMC/ScrewBandit-v0", obs_mode="state")
    bandit.reset(seed=0)
    assert bandit.action_space.shape == (40, 7)
    with pytest.raises(ValueError, match="Expected"):
        bandit.step(np.zeros((20, 7)))
