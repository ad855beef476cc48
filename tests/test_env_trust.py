"""Defects a review and Gymnasium's own env tests found (issue 9 sections 1, 2, 5; issue 15 section 4).

Each test fails on the code before its fix: the set-point redrawn on the last step, terminal
rewards lost when max_episode_steps differs from the task's length, a NaN gradient of
task_cost at the goal, random starts with reset_noise_scale=0, a free-falling first
BallBalance step, MuJoCo writing MUJOCO_LOG.TXT, and no goal-conditioned interface.
"""

from __future__ import annotations

import pickle
import subprocess
import sys
import warnings

import gymnasium as gym
import mujoco
import numpy as np
import pytest
import torch
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import smc_envs
from conftest import EPISODIC_IDS
from smc_envs.base import MujocoWarning
from test_conformance import untolerated

ZERO = np.zeros(1)


# ---- the episode's length: the set-point and the final reward ---------------------------------

def setpoints_over_an_episode(**make_kwargs) -> tuple[list[float], dict]:
    """Set-points observed at reset and after every step of one episode (the ball held in place), and the last info."""
    env = gym.make("SMC/BallBalance-v0", **make_kwargs)
    obs, _ = env.reset(seed=0, options={"rolling_damping": 50.0})  # the ball creeps: it stays on the plank
    setpoints, truncated, terminated = [obs[7]], False, False
    while not (terminated or truncated):
        obs, _, terminated, truncated, info = env.step(ZERO)
        setpoints.append(obs[7])
    assert truncated and not terminated
    return setpoints, info


@pytest.mark.parametrize("interval, length", [(5, 10), (5, 15), (4, 12), (100, None)])
def test_setpoint_is_never_redrawn_on_the_last_step(interval, length):
    setpoints, info = setpoints_over_an_episode(setpoint_interval=interval, max_episode_steps=length)
    steps = len(setpoints) - 1
    assert steps == (length or 300)
    assert setpoints[-1] == setpoints[-2]  # the last step measures the set-point the robot was working to
    changed = [step for step in range(1, steps + 1) if setpoints[step] != setpoints[step - 1]]
    assert changed == list(range(interval, steps, interval))  # every other multiple of the interval redraws
    assert info["task_error"] == pytest.approx(abs(info["task_state"][0] - setpoints[-2]), abs=1e-15)


def test_bandit_rollout_ends_on_the_setpoint_it_saw():
    bandit = gym.make("SMC/BallBalanceBandit-v0", horizon=10, setpoint_interval=5, record_rollout=True)
    bandit.reset(seed=0, options={"rolling_damping": 50.0})
    _, reward, _, _, info = bandit.step(np.zeros(bandit.action_space.shape, dtype=np.float32))
    states = info["rollout_states"]
    assert states[4, 7] != states[3, 7] and states[-1, 7] == states[-2, 7]
    assert reward == -info["task_error"] == -abs(states[-1, 0] - states[-1, 7])


@pytest.mark.parametrize("env_id", EPISODIC_IDS)
def test_without_a_time_limit_the_task_uses_its_own_length(env_id):
    env = gym.make(env_id, reward_mode="terminal", max_episode_steps=-1)  # no TimeLimit at all
    length = type(env.unwrapped).default_episode_steps
    env.reset(seed=0, options={"rolling_damping": 50.0} if "Ball" in env_id else None)
    rewards = []
    for _ in range(length):  # a task may end sooner (Throw: when the ball lands); its terminal reward comes then
        _, reward, terminated, _, _ = env.step(np.zeros(env.action_space.shape))
        rewards.append(reward)
        if terminated:
            break
    assert env.unwrapped.episode_steps == length
    assert all(reward == 0.0 for reward in rewards[:-1]) and rewards[-1] != 0.0


def test_the_episode_length_follows_each_make_and_survives_pickling():
    for length in (3, 8):
        env = gym.make("SMC/ArmDynamics-v0", reward_mode="terminal", max_episode_steps=length)
        env = pickle.loads(pickle.dumps(env))
        env.reset(seed=0)
        rewards = [env.step(np.zeros(3))[1] for _ in range(length)]
        assert env.unwrapped.episode_steps == length and rewards[-1] != 0.0 and rewards[:-1] == [0.0] * (length - 1)


# ---- task_cost's gradient at the goal ------------------------------------------------------------

def test_arm_task_cost_gradient_is_finite_at_the_goal():
    env = gym.make("SMC/ArmDynamics-v0").unwrapped
    obs, _ = env.reset(seed=0)
    at_goal = obs.copy()
    at_goal[0:3] = at_goal[6:9]  # zero offset to the target
    next_obs = torch.tensor(np.stack([at_goal, obs]), requires_grad=True)
    cost = env.task_cost(torch.tensor(np.stack([obs, obs])), torch.zeros(2, 3, dtype=torch.float64), next_obs)
    cost.sum().backward()
    assert torch.isfinite(next_obs.grad).all()
    assert torch.equal(next_obs.grad[0, 0:3], torch.zeros(3, dtype=torch.float64))  # the norm's minimum
    # the value is the plain norm's, bit for bit
    offset = next_obs.detach()[1, 0:3] - next_obs.detach()[1, 6:9]
    assert cost[1].item() == (env.reward_dist_weight * ((offset**2).sum()) ** 0.5 + env.reward_vel_weight * (next_obs[1, 3:6] ** 2).sum()).item()
    closed_form = env.task_cost_gradient(np.stack([obs, obs]), np.zeros((2, 3)), next_obs.detach().numpy())  # the planners' fast path
    np.testing.assert_array_equal(closed_form[3][0, 0:3], np.zeros(3))
    np.testing.assert_allclose(closed_form[3], next_obs.grad.numpy(), rtol=1e-12, atol=1e-15)


# ---- reset_noise_scale=0 -----------------------------------------------------------------------------

GOAL_OPTIONS = {"SMC/ArmDynamics-v0": {"target": [0.3, -0.2, 0.1]}, "SMC/BallBalance-v0": {"setpoint": 0.1},
                "SMC/GazeForwardModel-v0": {"target_offset": [3.0, -2.0, 2.0]}, "SMC/HandEyeReach-v0": {"target": [0.6, 0.1, 0.6]},
                "SMC/Throw-v0": {"target": [2.0, 0.3]}, "SMC/Screw-v0": {"bottle": [0.55, 0.1], "turns": 0.8},
                "SMC/Pour-v0": {"mug": 1, "mug_position": [0.55, 0.05]}}


@pytest.mark.parametrize("env_id", EPISODIC_IDS)
def test_zero_reset_noise_gives_the_same_start_for_every_seed(env_id):
    env = gym.make(env_id, reset_noise_scale=0.0, obs_mode="state")  # a camera task's scene is re-drawn per seed: not its state
    unwrapped = env.unwrapped
    size = mujoco.mj_stateSize(unwrapped.model, mujoco.mjtState.mjSTATE_INTEGRATION)
    states, observations = [], []
    for seed in range(5):
        obs, _ = env.reset(seed=seed, options=GOAL_OPTIONS[env_id])
        state = np.empty(size)
        mujoco.mj_getState(unwrapped.model, unwrapped.data, state, mujoco.mjtState.mjSTATE_INTEGRATION)
        states.append(state)
        observations.append(obs)
    for state, obs in zip(states[1:], observations[1:]):
        np.testing.assert_array_equal(state, states[0])
        np.testing.assert_array_equal(obs, observations[0])


def test_ball_balance_default_start_keeps_the_documented_distribution():
    env = gym.make("SMC/BallBalance-v0")
    balls = np.array([env.reset(seed=seed)[0] for seed in range(40)])
    assert np.abs(balls[:, 0]).max() <= 0.2 and np.ptp(balls[:, 0]) > 0.25  # uniform in +-0.2 m
    assert np.all(balls[:, 1] == 0.0)  # at rest
    assert np.abs(balls[:, 7]).max() <= 0.3 and np.ptp(balls[:, 7]) > 0.3  # set-points uniform in +-0.3 m
    narrow = gym.make("SMC/BallBalance-v0", reset_noise_scale=0.05)
    assert max(abs(narrow.reset(seed=seed)[0][0]) for seed in range(20)) <= 0.05
    with pytest.raises(ValueError, match="reset_noise_scale"):
        gym.make("SMC/BallBalance-v0", reset_noise_scale=0.6)


# ---- BallBalance starts in static equilibrium --------------------------------------------------------

@pytest.mark.parametrize("ball_position, ball_mass", [(0.0, 0.1), (0.4, 1.0), (-0.3, 0.5)])
def test_ball_balance_wrist_force_on_reset_is_the_static_load(ball_position, ball_mass):
    env = gym.make("SMC/BallBalance-v0", tremor_std=0.0)
    unwrapped = env.unwrapped
    obs, info = env.reset(seed=0, options={"ball_position": ball_position, "ball_mass": ball_mass})
    # plank 1 kg with its centre 0.5 m out, the ball at 0.5 + x: the gripper carries the rest of the moments
    expected = 9.81 * (0.5 * 1.0 + (0.5 - ball_position) * ball_mass)
    assert obs[6] == pytest.approx(expected, rel=0.02) and info["wrist_force"] == obs[6]
    robot, pitch = unwrapped.model.joint("robot_lift").dofadr[0], unwrapped.model.joint("plank_pitch").dofadr[0]
    assert abs(unwrapped.data.qacc[robot]) < 1e-6 and abs(unwrapped.data.qacc[pitch]) < 1e-6  # at rest, not falling
    after, *_ = env.step(ZERO)
    assert after[6] == pytest.approx(obs[6], rel=2e-3)  # the first transition is smooth
    assert abs(after[4] - obs[4]) < 1e-4 and abs(after[5] - obs[5]) < 1e-4


# ---- BallBalance's pixels show the task ------------------------------------------------------------

def test_ball_balance_pixels_show_the_ball_and_the_setpoint():
    env = gym.make("SMC/BallBalance-v0", obs_mode="pixels")
    columns = {}
    for setpoint in (-0.25, 0.25):
        obs, _ = env.reset(seed=0, options={"setpoint": setpoint, "ball_position": -setpoint})
        pixels = obs.astype(int)
        green = (pixels[..., 1] > 150) & (pixels[..., 0] < 100)  # the set-point marker
        red = (pixels[..., 0] > 170) & (pixels[..., 1] < 110) & (pixels[..., 2] < 110)  # the ball
        assert obs.shape == (64, 64, 3) and green.sum() >= 8 and red.sum() >= 12  # legible at 64x64
        columns[setpoint] = (np.nonzero(green)[1].mean(), np.nonzero(red)[1].mean())
    assert columns[0.25][0] - columns[-0.25][0] > 20  # the marker follows the set-point
    assert columns[-0.25][1] - columns[0.25][1] > 20  # and the ball the ball


def test_setpoint_marker_follows_every_new_setpoint():
    env = gym.make("SMC/BallBalance-v0", setpoint_interval=2)
    unwrapped = env.unwrapped
    site = unwrapped.model.site("setpoint_marker").id
    obs, _ = env.reset(seed=1)
    for _ in range(6):
        assert unwrapped.model.site_pos[site, 0] == 0.5 + obs[7]
        obs, *_ = env.step(ZERO)


# ---- Gymnasium v5 conventions ---------------------------------------------------------------------------

@pytest.mark.parametrize("env_id", EPISODIC_IDS)
def test_human_render_mode_without_a_display_raises_at_construction(env_id, monkeypatch):
    monkeypatch.setenv("MUJOCO_GL", "egl")
    with pytest.raises(RuntimeError, match=r"render_mode='human'.*MUJOCO_GL=egl"):
        gym.make(env_id, render_mode="human")
    monkeypatch.setenv("MUJOCO_GL", "glfw")
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setattr(sys, "platform", "linux")
    with pytest.raises(RuntimeError, match="no display"):
        gym.make(env_id, render_mode="human")
    with pytest.raises(RuntimeError, match="no display"):
        gym.make(env_id.replace("-v0", "Bandit-v0"), render_mode="human")


def test_import_is_light():
    code = "import sys, smc_envs; print(sorted({'torch', 'mujoco', 'gymnasium.envs.mujoco'} & set(sys.modules)))"
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == "[]"  # torch loads with the first task_cost, MuJoCo with the first task
    code = ("import sys, gymnasium as gym, smc_envs; env = gym.make('SMC/ArmDynamics-v0'); env.reset(seed=0)\n"
            "assert 'torch' not in sys.modules; env.unwrapped.task_cost([0.0] * 9, [0.0] * 3, [0.0] * 9)\n"
            "print(smc_envs.ArmDynamicsEnv.__name__, smc_envs.bandit.BanditEnv.__name__, 'torch' in sys.modules)")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == "ArmDynamicsEnv BanditEnv True"


def test_mujoco_warnings_become_python_warnings_and_no_log_file(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    env = gym.make("SMC/ArmDynamics-v0")
    env.reset(seed=0)
    env.unwrapped.data.qvel[:] = 1e30
    with pytest.warns(MujocoWarning, match="unstable"):
        _, reward, terminated, _, info = env.step(np.zeros(3))
    assert terminated and info["sim_unstable"] and np.isfinite(reward)  # the instability check still sees it
    assert not (tmp_path / "MUJOCO_LOG.TXT").exists()
    env.reset(seed=0)  # mj_resetData clears the counters: the next episode is stable again
    assert not env.step(np.zeros(3))[4]["sim_unstable"]


def test_a_pixel_bandit_whose_rollout_blows_up_returns_the_image_of_its_last_stable_step():
    """The bandit renders only after the rollout; if a step blows up, the image is made from the step before, as the episodic env's."""
    actions = np.random.default_rng(0).uniform(-1, 1, (20, 3))
    episodic = gym.make("SMC/ArmDynamics-v0", obs_mode="pixels")
    episodic.reset(seed=3)
    for action in actions[:4]:
        last_stable = episodic.step(action)[0]
    bandit = gym.make("SMC/ArmDynamicsBandit-v0", obs_mode="pixels", episode_steps=20)
    bandit.reset(seed=3)
    task = bandit.unwrapped.task
    simulate, calls = task._simulate, []

    def explode_on_the_fifth(action):
        calls.append(1)
        if len(calls) == 5:
            task.data.qvel[:] = 1e30
        simulate(action)

    task._simulate = explode_on_the_fifth
    with pytest.warns(MujocoWarning, match="unstable"):
        image, _, _, _, info = bandit.step(actions)
    assert info["sim_unstable"] and info["rollout_steps"] == 5
    np.testing.assert_array_equal(image, last_stable)


# ---- the goal-conditioned interface -------------------------------------------------------------------

GOAL_TASKS = ["SMC/ArmDynamics-v0", "SMC/HandEyeReach-v0"]


def goal_env(env_id: str = "SMC/ArmDynamics-v0", **kwargs) -> gym.Env:
    return gym.make(env_id, obs_mode="goal", **kwargs)


def test_goal_observation_splits_the_state():
    env, state_env = goal_env(distractor_dims=2), gym.make("SMC/ArmDynamics-v0", distractor_dims=2)
    obs, _ = env.reset(seed=4)
    state, _ = state_env.reset(seed=4)
    np.testing.assert_array_equal(obs["achieved_goal"], state[0:3])
    np.testing.assert_array_equal(obs["desired_goal"], state[6:9])
    np.testing.assert_array_equal(obs["observation"], np.concatenate((state[0:6], state[9:])))
    assert env.observation_space["observation"].shape == (8,) and env.observation_space.contains(obs)


def test_hand_eye_goal_observation_hides_the_target():
    """The goals are the marker's and the target's pixels; the target's world position is not in "observation"."""
    env, state_env = goal_env("SMC/HandEyeReach-v0"), gym.make("SMC/HandEyeReach-v0", obs_mode="state")
    obs, _ = env.reset(seed=4)
    state, _ = state_env.reset(seed=4)
    np.testing.assert_array_equal(obs["achieved_goal"], state[12:14])
    np.testing.assert_array_equal(obs["desired_goal"], state[14:16])
    np.testing.assert_array_equal(obs["observation"], np.concatenate((state[0:9], state[12:14])))
    assert env.observation_space["observation"].shape == (11,) and env.observation_space.contains(obs)


@pytest.mark.parametrize("env_id", GOAL_TASKS)
def test_goal_env_passes_both_checkers(env_id):
    env = goal_env(env_id).unwrapped
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        gym_check_env(env, skip_render_check=True)
        sb3_check_env(env, warn=True, skip_render_check=True)  # includes its GoalEnv checks of compute_reward
    assert untolerated(caught) == []


@pytest.mark.parametrize("env_id", GOAL_TASKS)
def test_compute_reward_is_vectorised_and_matches_the_step_reward(env_id):
    env = goal_env(env_id)
    unwrapped = env.unwrapped
    env.action_space.seed(0)
    env.reset(seed=0)
    achieved, desired, rewards, infos = [], [], [], []
    for _ in range(30):
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        assert reward == unwrapped.compute_reward(obs["achieved_goal"], obs["desired_goal"], info) == info["reward_dist"]
        assert unwrapped.compute_terminated(obs["achieved_goal"], obs["desired_goal"], info) is terminated is False
        assert unwrapped.compute_truncated(obs["achieved_goal"], obs["desired_goal"], info) is False
        achieved.append(obs["achieved_goal"]), desired.append(obs["desired_goal"]), rewards.append(reward), infos.append(info)
    batch = unwrapped.compute_reward(np.array(achieved), np.array(desired), np.array(infos))
    assert batch.shape == (30,) and batch.tolist() == rewards
    empty_infos = [{} for _ in range(30)]  # what SB3's HerReplayBuffer passes by default
    np.testing.assert_array_equal(unwrapped.compute_reward(np.array(achieved), np.array(desired), empty_infos), batch)
    relabelled = unwrapped.compute_reward(np.array(achieved), np.array(achieved), empty_infos)
    assert np.all(relabelled == 0.0)  # the achieved goal as the desired one: no distance left
    assert unwrapped.compute_terminated(np.array(achieved), np.array(desired), np.array(infos)).shape == (30,)
    assert not hasattr(gym.make(env_id).unwrapped, "compute_reward")  # other modes are not goal envs
    with pytest.raises(ValueError, match="obs_mode='goal' needs reward_mode='dense'"):
        goal_env(env_id, reward_mode="terminal")


@pytest.mark.parametrize("env_id", GOAL_TASKS)
def test_sac_with_her_runs_on_the_goal_env(env_id):
    from stable_baselines3 import SAC, HerReplayBuffer

    torch.manual_seed(0)
    env = goal_env(env_id)
    model = SAC("MultiInputPolicy", env, replay_buffer_class=HerReplayBuffer,
                replay_buffer_kwargs={"n_sampled_goal": 4, "goal_selection_strategy": "future"},
                learning_starts=100, batch_size=32, train_freq=4, policy_kwargs={"net_arch": [16, 16]}, seed=0, device="cpu")
    model.learn(total_timesteps=300)
    assert model.num_timesteps == 300 and model.replay_buffer.size() == 300
    sample = model.replay_buffer.sample(64)
    relabelled = sample.observations["desired_goal"].numpy()
    rewards = env.unwrapped.compute_reward(sample.next_observations["achieved_goal"].numpy(), relabelled, [{}] * 64)
    np.testing.assert_allclose(sample.rewards.numpy().ravel(), rewards, rtol=1e-6)
    assert np.isfinite(sample.rewards.numpy()).all()
    env.close()


def test_goal_mode_is_offered_only_by_goal_reaching_tasks():
    assert "goal" in smc_envs.ArmDynamicsEnv.obs_modes and smc_envs.ArmDynamicsEnv.goal_parts == ("qpos", "target")
    assert smc_envs.HandEyeReachEnv.goal_parts == ("hand_pixel", "target_pixel")
    with pytest.raises(ValueError, match="accepted values"):
        gym.make("SMC/BallBalance-v0", obs_mode="goal")
