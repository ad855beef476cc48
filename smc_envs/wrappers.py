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
