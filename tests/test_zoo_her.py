"""SAC + HER in the zoo: goal-conditioned Dict observations through train, evaluate, compare and the report."""

import json

import gymnasium as gym
import numpy as np
import pytest

from conftest import run_cli

POINT = "ZooTest/PointGoal-v0"
POINT_DIR = "ZooTest-PointGoal-v0"


class PointGoalEnv(gym.Env):
    """A point on a plane moved by its velocity command toward a goal: gymnasium-robotics' GoalEnv
    interface (observation / achieved_goal / desired_goal, vectorised compute_reward), sparse reward."""

    metadata = {"render_modes": []}

    def __init__(self) -> None:
        box = gym.spaces.Box(-1.0, 1.0, (2,), np.float64)
        self.observation_space = gym.spaces.Dict({"observation": box, "achieved_goal": box, "desired_goal": box})
        self.action_space = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)

    def compute_reward(self, achieved_goal, desired_goal, info):
        return -(np.linalg.norm(np.asarray(achieved_goal) - np.asarray(desired_goal), axis=-1) > 0.1).astype(np.float64)

    def _obs(self):
        return {"observation": self.position.copy(), "achieved_goal": self.position.copy(), "desired_goal": self.goal.copy()}

    def _info(self):
        error = float(np.linalg.norm(self.position - self.goal))
        return {"is_success": error <= 0.1, "task_error": error}

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.position = self.np_random.uniform(-0.5, 0.5, 2)
        self.goal = self.np_random.uniform(-0.8, 0.8, 2)
        return self._obs(), self._info()

    def step(self, action):
        self.position = np.clip(self.position + 0.1 * np.clip(action, -1, 1), -1.0, 1.0)
        info = self._info()
        return self._obs(), float(self.compute_reward(self.position, self.goal, info)), False, False, info


if POINT not in gym.registry:
    gym.register(POINT, entry_point=PointGoalEnv, max_episode_steps=20)

SMALL = ["-n", "150", "--eval-freq", "50", "--eval-episodes", "2", "--hyperparams", "learning_starts:40", "batch_size:32",
         "policy_kwargs:{net_arch: [16]}"]


def test_her_trains_and_evaluates_on_a_goal_env(tmp_path, capsys):
    from stable_baselines3 import SAC, HerReplayBuffer

    status, out, err = run_cli(capsys, "train", "--algo", "her", "--env", POINT, "-f", str(tmp_path), *SMALL)
    assert status == 0, err
    run_dir = tmp_path / "her" / f"{POINT_DIR}_1"
    record = json.loads((run_dir / "run.json").read_text())
    assert record["status"] == "finished" and record["timesteps"] == 150 and record["episodes"] == 7 and record["baseline"]
    assert record["final"]["success_rate"] is not None and record["final"]["task_error_mean"] is not None  # is_success from info
    model = SAC.load(run_dir / f"{POINT_DIR}.zip", env=gym.make(POINT))  # HER loads with an env
    assert isinstance(model.observation_space, gym.spaces.Dict) and model.replay_buffer_class is HerReplayBuffer
    status, out, err = run_cli(capsys, "evaluate", "--algo", "her", "--env", POINT, "-f", str(tmp_path), "--episodes", "3")
    assert status == 0, err
    assert "3 episodes, 60 steps" in out and "success rate" in out and "task error" in out


def test_compare_treats_her_as_a_baseline(tmp_path, capsys):
    status, out, err = run_cli(capsys, "compare", "--algos", "her", "--envs", POINT, "--seeds", "1", "-f", str(tmp_path), "--no-progress",
                               *SMALL)
    assert status == 0, err
    assert out.startswith("1 run: her on ZooTest/PointGoal-v0") and "1 of 1 run finished" in out
    result = json.loads((tmp_path / "report.json").read_text())
    assert result["envs"][POINT]["best_baseline"] == "her" and result["envs"][POINT]["per_algo"]["her"]["baseline"]


def _arm_goal_mode() -> bool:
    try:
        gym.make("SMC/ArmDynamics-v0", obs_mode="goal").close()
    except (TypeError, ValueError):
        return False
    return True


@pytest.mark.skipif(not _arm_goal_mode(), reason="SMC/ArmDynamics-v0 does not offer obs_mode='goal' yet (the env side of issue 9)")
def test_her_on_the_arm_in_goal_mode(tmp_path, capsys):
    status, out, err = run_cli(capsys, "train", "--algo", "her", "--env", "SMC/ArmDynamics-v0", "-n", "300", "--eval-freq", "150",
                               "--eval-episodes", "1", "-f", str(tmp_path))
    assert status == 0, err
    record = json.loads((tmp_path / "her" / "SMC-ArmDynamics-v0_1" / "run.json").read_text())
    assert record["status"] == "finished" and record["timesteps"] == 300 and record["final"]["success_rate"] is not None
