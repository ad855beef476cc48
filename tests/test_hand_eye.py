"""HandEyeReach: image-space reaching is solvable, its features agree with the camera, its perturbations act."""

from __future__ import annotations

import gymnasium as gym
import mujoco
import numpy as np
import pytest

import smc_envs  # noqa: F401  (registers the ids)

REACH = "SMC/HandEyeReach-v0"


def marker_image_jacobian(unwrapped) -> np.ndarray:
    """d(marker pixel)/d(arm joint angles), by central differences on a copy of the kinematics."""
    data = mujoco.MjData(unwrapped.model)
    jacobian = np.zeros((2, 4))
    for column, address in enumerate(unwrapped._arm_qpos):
        ends = []
        for delta in (1e-4, -1e-4):
            data.qpos[:] = unwrapped.data.qpos
            data.qpos[address] += delta
            mujoco.mj_kinematics(unwrapped.model, data)
            mujoco.mj_camlight(unwrapped.model, data)
            ends.append(unwrapped.eye_camera.project(data.geom_xpos[unwrapped._marker_geom], unwrapped.eye_camera.pose(data))[0])
        jacobian[:, column] = (ends[0] - ends[1]) / 2e-4
    return jacobian


def test_visual_servoing_reaches_every_target():
    """A damped least-squares image servo (it knows the camera, a learner must not) succeeds: the task is solvable."""
    env = gym.make(REACH)
    for seed in range(3):
        env.reset(seed=seed)
        unwrapped = env.unwrapped
        for _ in range(50):
            state = unwrapped._last_state
            jacobian = marker_image_jacobian(unwrapped)
            step = jacobian.T @ np.linalg.solve(jacobian @ jacobian.T + 1e-2 * np.eye(2), state[14:16] - state[12:14])
            _, _, terminated, truncated, info = env.step(np.clip(step / unwrapped.max_step, -1, 1))
            if terminated or truncated:
                break
        assert info["is_success"] and info["task_error"] < 1.0 and info["distance_3d"] < 0.3
    env.close()


def test_features_are_the_camera_projection_and_the_state_agrees():
    env = gym.make(REACH, obs_mode="dict")
    for seed in range(5):
        obs, info = env.reset(seed=seed)
        features, state = obs["features"], obs["state"]
        assert features[2] == features[5] == 1.0  # both points seen at the start
        assert np.allclose(features[[0, 1]], state[12:14]) and np.allclose(features[[3, 4]], state[14:16])
        assert info["task_error"] == pytest.approx(np.linalg.norm(state[12:14] - state[14:16]))
        assert info["distance_3d"] == pytest.approx(np.linalg.norm(state[6:9] - state[9:12]))
        u, v = np.rint(features[3:5]).astype(int)
        red = obs["pixels"][max(v - 1, 0):v + 2, max(u - 1, 0):u + 2].reshape(-1, 3)
        assert ((red[:, 0] > 150) & (red[:, 1] < 90)).any()  # the red target is drawn where it projects
    env.close()


def test_head_control_moves_the_camera_and_the_features():
    env = gym.make(REACH, head_control=True)
    assert env.action_space.shape == (6,)
    obs, _ = env.reset(seed=0)
    moved, _, _, _, _ = env.step(np.array([0, 0, 0, 0, 1.0, 0]))
    assert moved[10] == pytest.approx(0.1, abs=0.005)  # pan by max_head_step
    assert moved[3] > obs[3] + 3  # the target moves right in the image when the head turns left
    fixed = gym.make(REACH)
    assert fixed.action_space.shape == (4,)


def test_perturbations_act():
    env = gym.make(REACH, obs_mode="state")
    nominal, _ = env.reset(seed=0)
    longer, _ = env.reset(seed=0, options={"forearm_scale": 1.2})
    assert np.linalg.norm(longer[6:9] - nominal[6:9]) > 0.05  # the marker moved with the longer forearm
    rolled, _ = env.reset(seed=0, options={"camera_offset": 15.0})
    before, after = nominal[14:16] - nominal[12:14], rolled[14:16] - rolled[12:14]  # marker-to-target in the image
    turned = np.degrees(np.arctan2(after[1], after[0]) - np.arctan2(before[1], before[0]))
    assert abs(turned) == pytest.approx(15.0, abs=0.5) and np.linalg.norm(after) == pytest.approx(np.linalg.norm(before), rel=0.01)
    angles = [env.reset(seed=0, options={"motor_gain": 0.5})[0][1]]
    angles.append(env.step(np.array([0, 1.0, 0, 0]))[0][1])
    assert angles[1] - angles[0] == pytest.approx(0.05, abs=0.005)
    again, _ = env.reset(seed=0)
    np.testing.assert_array_equal(again, nominal)  # perturbations end with the episode
    env.close()


def test_target_option_and_bad_input():
    env = gym.make(REACH, obs_mode="state")
    obs, _ = env.reset(seed=0, options={"target": [0.6, 0.1, 0.6]})
    np.testing.assert_allclose(obs[9:12], [0.6, 0.1, 0.6])
    with pytest.raises(ValueError, match="'target'"):
        env.reset(seed=0, options={"target": [0.6, 0.1]})
    with pytest.raises(ValueError, match="forearm_scale"):
        env.reset(seed=0, options={"forearm_scale": 3.0})
    env.close()
    with pytest.raises(ValueError, match="max_step"):
        gym.make(REACH, max_step=0.0)
    with pytest.raises(ValueError, match="obs_mode"):
        gym.make(REACH, obs_mode="rgb")


def test_task_cost_on_features_is_minus_the_reward():
    import torch

    env = gym.make(REACH)  # features, the default
    env.action_space.seed(0)
    obs, _ = env.reset(seed=0)
    rows, rewards = [], []
    for _ in range(30):
        action = env.action_space.sample()
        next_obs, reward, *_ = env.step(action)
        rows.append((obs, action, next_obs))
        rewards.append(reward)
        obs = next_obs
    batch = [torch.tensor(np.array(column), dtype=torch.float64, requires_grad=True) for column in zip(*rows)]
    cost = env.unwrapped.task_cost(*batch)
    np.testing.assert_allclose(cost.detach().numpy(), -np.array(rewards), rtol=1e-12, atol=1e-12)
    cost.sum().backward()
    assert torch.isfinite(batch[2].grad).all() and batch[2].grad.abs().sum() > 0
    assert env.unwrapped.has_features_cost
    gaze = gym.make("SMC/GazeForwardModel-v0", obs_mode="features").unwrapped  # its features do not carry its reward
    with pytest.raises(ValueError, match="obs_mode='state'"):
        gaze.task_cost(np.zeros(5), np.zeros(2), np.zeros(5))
