"""The shared 7-joint arm (smc_envs/arm7.py): its inverse kinematics reach poses and leave the simulation alone."""

from __future__ import annotations

import gymnasium as gym
import mujoco
import numpy as np

import smc_envs  # noqa: F401  (registers the SMC/ ids)


def test_solve_pose_reaches_a_point_with_the_hand_pointing_down_without_touching_the_simulation():
    env = gym.make("SMC/Throw-v0", obs_mode="state").unwrapped
    env.reset(seed=0)
    arm, before = env._arm, env.data.qpos.copy()
    target = np.array([0.6, 0.25, 0.9])
    angles, error = arm.solve_pose(env.model, target, {0: [0.0, 0.0, -1.0]}, start=np.array([0, 0.5, 0, 1.0, 0, 0.5, 0]))
    np.testing.assert_array_equal(env.data.qpos, before)
    assert error < 1e-4 and np.all(angles >= arm.low) and np.all(angles <= arm.high)
    check = mujoco.MjData(env.model)
    check.qpos[arm.qpos] = angles
    mujoco.mj_kinematics(env.model, check)
    np.testing.assert_allclose(arm.grip_position(check), target, atol=1e-4)
    np.testing.assert_allclose(arm.hand_axes(check)[:, 0], [0.0, 0.0, -1.0], atol=1e-4)


def test_solve_pose_reports_an_unreachable_point():
    env = gym.make("SMC/Throw-v0", obs_mode="state").unwrapped
    env.reset(seed=0)
    _, error = env._arm.solve_pose(env.model, np.array([3.0, 0.0, 1.3]))
    assert error > 1.0  # the arm reaches about 0.95 m from the shoulder
