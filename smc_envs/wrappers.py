"""Wrappers for experiments with SMC tasks."""

from __future__ import annotations

from typing import Any

import gymnasium as gym


class PersistentResetOptions(gym.Wrapper):
    """Pass the same `reset(options=...)` on every reset, e.g. a perturbation for a whole run.

    Learners reset their envs themselves (SB3's vector envs auto-reset without options), so
    a perturbation meant to last across episodes has to live in the env. Options given to
    `reset` directly are merged over the persistent ones.

        env = PersistentResetOptions(gym.make("SMC/ArmDynamics-v0"), {"payload_mass": 0.5})
    """

    def __init__(self, env: gym.Env, options: dict[str, Any]) -> None:
        super().__init__(env)
        if not isinstance(options, dict):
            raise ValueError(f"options must be a dict, got {type(options).__name__}")
        self.options = dict(options)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[Any, dict[str, Any]]:
        return self.env.reset(seed=seed, options={**self.options, **(options or {})})


class EpisodeLengthFromTimeLimit(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Tell the SMC task the episode length of the TimeLimit inside this wrapper, at every reset.

    The terminal and qualitative rewards come on an episode's last step, so the task must
    know its length; `gymnasium.make(id, max_episode_steps=N)` gives it only to the TimeLimit
    wrapper (the task's own `spec` has `max_episode_steps=None`). Every episodic `SMC/` id
    registers this wrapper (the spec's `additional_wrappers`), so `gymnasium.make` puts it
    right outside the TimeLimit. Without a TimeLimit inside (`max_episode_steps=-1`) the task
    uses its own length. A TimeLimit added outside this wrapper is not seen: give the task
    `episode_steps` as well.
    """

    def __init__(self, env: gym.Env) -> None:
        gym.utils.RecordConstructorArgs.__init__(self)
        gym.Wrapper.__init__(self, env)
        # The task's spaces never change: held here, `env.action_space` need not walk the wrappers each call.
        self.action_space, self.observation_space = env.action_space, env.observation_space

    def time_limit(self) -> int | None:
        """`max_episode_steps` of the nearest TimeLimit inside this wrapper, or None."""
        env = self.env
        while isinstance(env, gym.Wrapper):
            if isinstance(env, gym.wrappers.TimeLimit):
                return env._max_episode_steps  # its constructor argument; gymnasium has no public getter
            env = env.env
        return None

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[Any, dict[str, Any]]:
        self.env.unwrapped.set_time_limit(self.time_limit())
        return self.env.reset(seed=seed, options=options)
