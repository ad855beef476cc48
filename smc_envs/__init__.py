"""SMC Gym tasks: the thesis's sensorimotor-contingency robot experiments as Gymnasium envs.

Importing this package registers every task under the `SMC/` namespace:
`SMC/<Name>-v0` (episodic) and `SMC/<Name>Bandit-v0` (one open-loop trajectory per
episode). Use `gymnasium.make("SMC/ArmDynamics-v0")` after `import smc_envs`, or
`gymnasium.make("smc_envs:SMC/ArmDynamics-v0")` without the import.
"""

from gymnasium.envs.registration import register, registry

from smc_envs.arm_dynamics import ArmDynamicsEnv
from smc_envs.ball_balance import BallBalanceEnv
from smc_envs.bandit import BanditEnv
from smc_envs.base import SMCMujocoEnv
from smc_envs.wrappers import PersistentResetOptions

__all__ = ["ArmDynamicsEnv", "BallBalanceEnv", "BanditEnv", "PersistentResetOptions", "SMCMujocoEnv", "TASKS", "registered_ids"]

# name -> (entry point of the episodic class, episode length in control steps)
TASKS = {
    "ArmDynamics": ("smc_envs.arm_dynamics:ArmDynamicsEnv", 100),
    "BallBalance": ("smc_envs.ball_balance:BallBalanceEnv", 300),
}


def registered_ids() -> list[str]:
    """Every environment id this package registers, episodic and bandit."""
    return [env_id for name in TASKS for env_id in (f"SMC/{name}-v0", f"SMC/{name}Bandit-v0")]


for _name, (_entry_point, _steps) in TASKS.items():
    if f"SMC/{_name}-v0" not in registry:
        register(id=f"SMC/{_name}-v0", entry_point=_entry_point, max_episode_steps=_steps)
        register(
            id=f"SMC/{_name}Bandit-v0",
            entry_point="smc_envs.bandit:BanditEnv",
            max_episode_steps=1,
            kwargs={"task": _entry_point},
        )
