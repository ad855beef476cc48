"""Learning agents for the smc-gym tasks: the GP core (`smc_agents.gp`), the planners, GP-MPC, GP-Q, the visual forward model,
the deep predictive policy and EM guided RL,
and the torch pieces of the deep agents (`smc_agents.nets`, `smc_agents.policy_search`).

    from smc_agents import GPMPC, GPQ, ExactGP, GPForwardModel, VisualForwardModel
    from smc_agents import ConvEncoder, TrajectoryVAE, GaussianHead, BanditPolicySearch

The names are imported on first use (a module `__getattr__`), so `import smc_agents` stays
light: GP-MPC and GP-Q bring in torch and Stable-Baselines3, the GP core scipy.
"""

from __future__ import annotations

import importlib
from importlib import metadata
from typing import Any

try:
    __version__ = metadata.version("smc-gym")
except metadata.PackageNotFoundError:  # a source tree that is not installed
    __version__ = "0+unknown"

_EXPORTS = {  # public name -> the module that defines it
    "SMCAlgorithm": "smc_agents.base",
    "GPMPC": "smc_agents.gp_mpc",
    "GPQ": "smc_agents.gp_q",
    "GPQFunction": "smc_agents.q_function",
    "ExactGP": "smc_agents.gp.exact",
    "IncrementalGPDataset": "smc_agents.gp.data_manager",
    "GPForwardModel": "smc_agents.gp.forward_model",
    "ModelRRTStar": "smc_agents.planning",
    "optimise_actions": "smc_agents.planning",
    "VisualForwardModel": "smc_agents.visual_forward_model",
    "DeepPredictivePolicy": "smc_agents.dppt",
    "EMGuidedRL": "smc_agents.em_guided_rl",
    "BanditPolicySearch": "smc_agents.policy_search",
    "ConvEncoder": "smc_agents.nets.perception",
    "SpatialDecoder": "smc_agents.nets.perception",
    "SpatialSoftArgmax": "smc_agents.nets.spatial",
    "TrajectoryVAE": "smc_agents.nets.vae",
    "fit_trajectory_vae": "smc_agents.nets.vae",
    "GaussianHead": "smc_agents.nets.heads",
    "UnconditionalGaussian": "smc_agents.nets.heads",
    "count_parameters": "smc_agents.nets.heads",
}

__all__ = ["__version__", "gp", "nets", *_EXPORTS]


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        value = getattr(importlib.import_module(_EXPORTS[name]), name)
        globals()[name] = value
        return value
    if name in ("gp", "nets"):
        return importlib.import_module(f"smc_agents.{name}")
    raise AttributeError(f"module 'smc_agents' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
