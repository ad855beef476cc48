"""The bandit interface: any episodic SMC task as a one-step decision over a whole trajectory.

`SMC/<Name>Bandit-v0` wraps `SMC/<Name>-v0`. Its one action is an open-loop motor
trajectory of shape `(horizon, action_dim)` (row t is the episodic action of step t, in the
same [-1, 1] units); the observation is the task's initial observation; `step` rolls the
episodic task internally for `horizon` steps (or until it terminates) and returns the
terminal reward with `terminated=True`. Reset with the same seed and replay the rows step
by step in the episodic task made with `max_episode_steps=horizon`, and you get the same
outcome.
"""

from __future__ import annotations

import importlib
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.utils import EzPickle

from smc_envs.base import SMCMujocoEnv


def load_task_class(task: str | type) -> type[SMCMujocoEnv]:
    """Resolve `"module:Class"` (or a class) to an SMC task class."""
    if isinstance(task, str):
        module_name, _, class_name = task.partition(":")
        try:
            cls = getattr(importlib.import_module(module_name), class_name)
        except (ImportError, AttributeError, ValueError) as error:
            raise ValueError(f"task={task!r} is not an importable 'module:Class' SMC task") from error
    else:
        cls = task
    if not (isinstance(cls, type) and issubclass(cls, SMCMujocoEnv)):
        raise ValueError(f"task={task!r} is not a subclass of SMCMujocoEnv")
    return cls


class BanditEnv(gym.Env, EzPickle):
    """One decision per episode: a whole open-loop trajectory for an episodic SMC task.

    Args:
        task: the episodic task, as `"module:Class"` or a class.
        horizon: trajectory length T (default: `episode_steps` if given, else the task's
            `bandit_horizon` where it has one (one saccade for GazeForwardModel), else its
            `default_episode_steps`, the length of its episodic id).
        reward_mode: passed to the task (default `"terminal"`). The bandit reward is the
            sum of the task's rewards over the rollout, which in `"terminal"` and
            `"qualitative"` mode is the terminal reward and in `"dense"` mode the return.
        record_rollout: put the rollout's state observations and rewards in `info`.
        **task_kwargs: every other argument goes to the task.

    `info` after the step: the final step's task info (`is_success`, `task_error`,
    `qualitative_reward`, `task_state`, `sim_unstable`, ...), every `reward_<term>` summed
    over the rollout (they sum to the reward exactly), `rollout_steps` and
    `rollout_terminated` (the task ended before the horizon).
    """

    metadata = {"render_modes": ["rgb_array", "depth_array", "rgbd_tuple", "human"]}

    def __init__(
        self,
        task: str | type,
        horizon: int | None = None,
        reward_mode: str = "terminal",
        record_rollout: bool = False,
        **task_kwargs: Any,
    ) -> None:
        EzPickle.__init__(self, task, horizon, reward_mode, record_rollout, **task_kwargs)
        task_cls = load_task_class(task)
        if horizon is not None and not (isinstance(horizon, (int, np.integer)) and horizon >= 1):
            raise ValueError(f"horizon must be an integer >= 1 or None, got {horizon!r}")
        episode_steps = task_kwargs.pop("episode_steps", None)
        if horizon is not None and episode_steps is not None and episode_steps != horizon:
            raise ValueError(f"horizon={horizon!r} and episode_steps={episode_steps!r} disagree; give one of them (the trajectory length)")
        horizon = horizon if horizon is not None else episode_steps if episode_steps is not None else task_cls.bandit_horizon
        # The task knows the rollout's length, so its terminal reward comes on the rollout's last step.
        self.task = task_cls(reward_mode=reward_mode, episode_steps=horizon, **task_kwargs)
        self.horizon = self.task.episode_steps
        self.record_rollout = bool(record_rollout)
        inner = self.task.action_space
        self.action_space = spaces.Box(
            np.broadcast_to(inner.low, (self.horizon, *inner.shape)).copy(),
            np.broadcast_to(inner.high, (self.horizon, *inner.shape)).copy(),
            dtype=inner.dtype,
        )
        self.observation_space = self.task.observation_space
        self.render_mode = self.task.render_mode
        self.metadata = {**self.metadata, "render_fps": self.task.metadata["render_fps"]}

    @property
    def np_random(self) -> np.random.Generator:  # the task's generator is the one that matters
        return self.task.np_random

    @np_random.setter
    def np_random(self, value: np.random.Generator) -> None:
        self.task.np_random = value

    @property
    def _np_random(self) -> np.random.Generator | None:
        return self.task._np_random

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[Any, dict[str, Any]]:
        return self.task.reset(seed=seed, options=options)

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        try:
            trajectory = np.asarray(action, dtype=np.float64)
        except (TypeError, ValueError) as error:
            raise ValueError(f"action must be a numeric trajectory of shape {self.action_space.shape}") from error
        if trajectory.shape != self.action_space.shape:
            raise ValueError(f"Action dimension mismatch. Expected {self.action_space.shape}, found {trajectory.shape}: "
                             f"the bandit's action is a whole trajectory of shape (horizon, action_dim) = {self.action_space.shape}")
        if not np.isfinite(trajectory).all():
            raise ValueError("action trajectory contains NaN or infinite values; expected finite values in [-1, 1]")

        totals: dict[str, float] = {}
        states, rewards = [], []
        obs, info, terminated, steps = None, {}, False, 0
        # Only the final observation is returned: images and features are made once, after the last step.
        self.task._defer_observation = self.task.obs_mode not in ("state", "goal")
        try:
            for row in trajectory:
                obs, reward, terminated, _, info = self.task.step(row)
                steps += 1
                for key, value in info.items():
                    if key.startswith("reward_"):
                        totals[key] = totals.get(key, 0.0) + value
                if self.record_rollout:
                    states.append(self.task._last_state.copy())
                    rewards.append(reward)
                if terminated:
                    break
        finally:
            self.task._defer_observation = False
        if obs is None:
            obs = self.task.observe()
        summary = {key: value for key, value in info.items() if not key.startswith("reward_")}
        summary.update(totals)
        summary["rollout_steps"] = steps
        summary["rollout_terminated"] = bool(terminated)
        if self.record_rollout:
            summary["rollout_states"] = np.array(states)
            summary["rollout_rewards"] = np.array(rewards)
        reward = sum(totals.values())
        return obs, float(reward), True, False, summary

    def render(self) -> Any:
        return self.task.render()

    def close(self) -> None:
        self.task.close()

    def task_cost(self, obs: Any, action: Any, next_obs: Any) -> Any:
        """The episodic task's per-step cost (the bandit has no per-step transitions of its own)."""
        return self.task.task_cost(obs, action, next_obs)

    @property
    def goal(self) -> np.ndarray:
        return self.task.goal
