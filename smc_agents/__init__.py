"""Learning agents for the smc-gym tasks: the GP core (`smc_agents.gp`) and GP-MPC (`smc_agents.gp_mpc`)."""

from smc_agents import gp

__all__ = ["gp"]
