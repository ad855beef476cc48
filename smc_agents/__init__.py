"""Learning agents for the smc-gym tasks."""

from smc_agents import gp
