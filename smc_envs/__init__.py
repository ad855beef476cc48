"""SMC Gym tasks: the thesis's sensorimotor-contingency robot experiments as Gymnasium envs.

Importing this package registers every task under the `SMC/` namespace:
`SMC/<Name>-v0` (episodic) and `SMC/<Name>Bandit-v0` (one open-loop trajectory per
episode). Use `gymnasium.make("SMC/ArmDynamics-v0")` after `import smc_envs`, or
`gymnasium.make("smc_envs:SMC/ArmDynamics-v0")` without the import.

The import is light (gymnasium's registry only): MuJoCo and the task classes load when a
task is first made or one of the classes below is first used, torch when `task_cost` is
first called.
"""

from __future__ import annotations

import importlib
from typing import Any

from gymnasium.envs.registration import WrapperSpec, register, registry

from smc_envs.wrappers import EpisodeLengthFromTimeLimit, PersistentResetOptions

__all__ = [
    "ArmDynamicsEnv", "BallBalanceEnv", "BanditEnv", "EpisodeLengthFromTimeLimit", "GazeForwardModelEnv", "HandEyeReachEnv",
    "PersistentResetOptions", "PourEnv",
    "SMCMujocoEnv", "ScrewEnv", "TASKS", "ThrowEnv", "registered_ids",
]

# name -> (entry point of the episodic class, episode length in control steps: the class's default_episode_steps)
TASKS = {
    "ArmDynamics": ("smc_envs.arm_dynamics:ArmDynamicsEnv", 100),
    "BallBalance": ("smc_envs.ball_balance:BallBalanceEnv", 300),
    "GazeForwardModel": ("smc_envs.gaze:GazeForwardModelEnv", 10),
    "HandEyeReach": ("smc_envs.hand_eye:HandEyeReachEnv", 50),
    "Throw": ("smc_envs.throw:ThrowEnv", 20),
    "Screw": ("smc_envs.screw:ScrewEnv", 40),
    "Pour": ("smc_envs.pour:PourEnv", 50),
}

# Public names loaded on first use (they import MuJoCo): name -> module.
_LAZY = {
    "ArmDynamicsEnv": "smc_envs.arm_dynamics",
    "BallBalanceEnv": "smc_envs.ball_balance",
    "BanditEnv": "smc_envs.bandit",
    "GazeForwardModelEnv": "smc_envs.gaze",
    "HandEyeReachEnv": "smc_envs.hand_eye",
    "ThrowEnv": "smc_envs.throw",
    "ScrewEnv": "smc_envs.screw",
    "PourEnv": "smc_envs.pour",
    "SMCMujocoEnv": "smc_envs.base",
}
_SUBMODULES = ("arm7", "arm_dynamics", "ball_balance", "bandit", "base", "gaze", "hand_eye", "pour", "screw", "throw", "vision")


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    if name in _SUBMODULES:
        return importlib.import_module(f"smc_envs.{name}")
    raise AttributeError(f"module 'smc_envs' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY) | set(_SUBMODULES))


def registered_ids() -> list[str]:
    """Every environment id this package registers, episodic and bandit."""
    return [env_id for name in TASKS for env_id in (f"SMC/{name}-v0", f"SMC/{name}Bandit-v0")]


_EPISODE_LENGTH_WRAPPER = WrapperSpec(
    name=EpisodeLengthFromTimeLimit.__name__,
    entry_point=f"{EpisodeLengthFromTimeLimit.__module__}:{EpisodeLengthFromTimeLimit.__name__}",
    kwargs={},
)

for _name, (_entry_point, _steps) in TASKS.items():
    if f"SMC/{_name}-v0" not in registry:
        register(
            id=f"SMC/{_name}-v0",
            entry_point=_entry_point,
            max_episode_steps=_steps,
            additional_wrappers=(_EPISODE_LENGTH_WRAPPER,),
        )
        register(
            id=f"SMC/{_name}Bandit-v0",
            entry_point="smc_envs.bandit:BanditEnv",
            max_episode_steps=1,
            kwargs={"task": _entry_point},
        )
