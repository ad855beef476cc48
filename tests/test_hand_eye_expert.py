"""HandEyeReach's scripted expert, the shared inverse kinematics it uses, and its labeled images."""

from __future__ import annotations

import gymnasium as gym
import mujoco
import numpy as np
import pytest

import smc_envs  # noqa: F401  (registers the SMC/ ids)
from smc_envs.datasets import labeled_images, read_trajectories, write_trajectories
from smc_envs.experts import EXPERTS, HandEyeReachExpert
from smc_envs.hand_eye import ARM_JOINTS, HOME
from smc_envs.kinematics import point_position, solve_ik

HAND_EYE = "SMC/HandEyeReach-v0"


@pytest.fixture(scope="module")
def expert() -> HandEyeReachExpert:
    return EXPERTS[HAND_EYE](gym.make(HAND_EYE, obs_mode="state").unwrapped)


def test_the_shared_ik_reaches_a_reachable_point_within_a_millimetre_and_leaves_the_simulation_alone():
    env = gym.make(HAND_EYE, obs_mode="state").unwrapped
    env.reset(seed=0)
    model, before = env.model, env.data.qpos.copy()
    joints = [model.joint(name).id for name in ARM_JOINTS]
    check = mujoco.MjData(model)
    check.qpos[env._arm_qpos] = (0.5, 0.6, -0.4, 1.2)  # a configuration in range: its marker is reachable
    mujoco.mj_kinematics(model, check)
    target = point_position(model, check, ("geom", "hand_marker"))
    qpos0 = model.qpos0.copy()
    qpos0[env._arm_qpos] = HOME
    angles, error = solve_ik(model, qpos0, ("geom", "hand_marker"), joints, target, bounds=(env._arm_low, env._arm_high))
    np.testing.assert_array_equal(env.data.qpos, before)
    assert error < 1e-3 and np.all(angles >= env._arm_low) and np.all(angles <= env._arm_high)
    check.qpos[env._arm_qpos] = angles
    mujoco.mj_kinematics(model, check)
    assert np.linalg.norm(point_position(model, check, ("geom", "hand_marker")) - target) < 1e-3
    # the joint ranges hold: with the elbow's range shut at 0 the same point is out of reach
    low, high = env._arm_low.copy(), env._arm_high.copy()
    low[3] = high[3] = 0.0
    angles, error = solve_ik(model, qpos0, ("geom", "hand_marker"), joints, target, bounds=(low, high))
    assert angles[3] == 0.0 and error > 0.01


def test_the_expert_reaches_every_target_in_the_image_and_the_bandit_counts_it_a_success(expert):
    """20 seeds it was not developed on (development: 100-139 and 1000-1599), replayed through the bandit."""
    bandit = gym.make("SMC/HandEyeReachBandit-v0", obs_mode="state", reward_mode="qualitative")
    rng = np.random.default_rng(0)
    arrivals = set()
    for seed in range(300, 320):
        _, info = bandit.reset(seed=seed)
        actions, parameters = expert.trajectory(info["task_state"], rng)
        assert actions.shape == (50, 4) and np.abs(actions).max() <= 1.0
        assert 15 <= parameters["arrival_step"] <= 35 and parameters["image_error"] < 0.5
        arrivals.add(parameters["arrival_step"])
        _, reward, _, _, info = bandit.step(actions)
        assert info["is_success"] and info["task_error"] < 1.0 and reward == 3, (seed, info["task_error"])
    assert len(arrivals) > 5  # the arrival step is drawn


def test_out_of_reach_targets_are_covered_along_the_camera_ray(expert):
    env = gym.make(HAND_EYE, obs_mode="state")
    _, info = env.reset(seed=3, options={"target": [1.2, 0.0, 0.6]})  # beyond the arm's 0.83 m from the shoulder
    actions, parameters = expert.trajectory(info["task_state"], np.random.default_rng(1))
    for action in actions:
        _, _, _, _, info = env.step(action)
    assert info["is_success"] and info["distance_3d"] > 0.3


def test_labeled_images_box_the_red_target_and_the_marker_at_the_envs_own_pixels():
    data = labeled_images(HAND_EYE, range(8), seed=0)
    assert data["labeled_images"].shape == (8, 64, 64, 3) and data["labeled_boxes"].shape == (8, 2, 4)
    np.testing.assert_array_equal(data["labeled_classes"], np.tile([0, 1], (8, 1)))
    env = gym.make(HAND_EYE, obs_mode="state")
    red = data["labeled_images"][..., 0].astype(int) - data["labeled_images"][..., 1:].max(axis=-1)
    for index in range(8):
        state, _ = env.reset(seed=index)  # labeled image i is the scene of seed i (seed 0 x SEED_STRIDE + i)
        boxes, pixels = data["labeled_boxes"][index], data["labeled_pixels"][index]
        np.testing.assert_allclose(data["labeled_centres"][index], [state[14:16], state[12:14]], atol=1.0)
        for box, count, uv in zip(boxes, pixels, (state[14:16], state[12:14])):
            if count:  # the segmented geom's box is centred on the env's own projection
                np.testing.assert_allclose([(box[0] + box[2]) / 2, (box[1] + box[3]) / 2], uv, atol=1.0)
                assert count < 40  # the sphere alone: not the target's stand, not the forearm the marker is on
        assert pixels[0] > 0 and red[index, boxes[0, 1]:boxes[0, 3] + 1, boxes[0, 0]:boxes[0, 2] + 1].max() > 100


def test_a_data_set_of_reaches_with_labeled_images(tmp_path):
    write_trajectories(HAND_EYE, n=6, seed=0, path=str(tmp_path / "h.npz"), progress=False, labeled=4)
    meta, read = read_trajectories(str(tmp_path / "h.npz"))
    assert meta["expert"] == "HandEyeReachExpert" and meta["classes"] == ["target", "marker"]
    assert "arrival_step" in meta["parameters"] and read["success"].all()
    assert read["actions"].shape == (6, 50, 4) and read["images"].shape == (6, 64, 64, 3)
    assert read["labeled_images"].shape == (4, 64, 64, 3) and read["labeled_boxes"].shape == (4, 2, 4)
    assert read["labeled_centres"].shape == (4, 2, 2) and read["labeled_pixels"].shape == (4, 2)
    # the first image is the pixel observation of the episode's seed
    obs, _ = gym.make(HAND_EYE, obs_mode="pixels").reset(seed=int(read["seeds"][1]))
    np.testing.assert_array_equal(obs, read["images"][1])


def test_the_expert_refuses_other_envs():
    with pytest.raises(ValueError, match="HandEyeReachEnv"):
        HandEyeReachExpert(gym.make("SMC/Throw-v0", obs_mode="state").unwrapped)
    with pytest.raises(ValueError, match="head_control"):
        HandEyeReachExpert(gym.make(HAND_EYE, obs_mode="state", head_control=True).unwrapped)


def test_the_deep_predictive_policy_pretrains_and_runs_on_the_pixel_bandit(tmp_path):
    from smc_agents.dppt import DeepPredictivePolicy

    env = gym.make("SMC/HandEyeReachBandit-v0", obs_mode="pixels", reward_mode="qualitative")
    agent = DeepPredictivePolicy(env, data_dir=str(tmp_path), seed=0, n_trajectories=60, n_labeled=40, vae_epochs=5, perception_epochs=2,
                                 vae_hidden=(32, 16), perception_channels=(8, 8, 4), num_points=4, device="cpu")
    assert agent.task_id == HAND_EYE
    agent.learn(10)  # pretrains first
    assert agent.is_pretrained and np.isfinite(agent.pretraining_report["keypoint_rmse"])
    action, _ = agent.predict(env.reset(seed=5)[0])
    assert action.shape == (50, 4) and np.abs(action).max() <= 1.0
    _, reward, terminated, _, _ = env.step(action)
    assert terminated and reward in (0, 1, 2, 3)
