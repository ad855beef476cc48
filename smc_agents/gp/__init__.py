"""Exact Gaussian-process regression core (numpy, float64) for model-based agents.

``ExactGP`` is a multi-output GP (one SE-ARD GP per output, shared inputs) with cached
Cholesky factors, O(n^2) append/remove, analytic input gradients of the predictive
mean/variance, LML hyperparameter fitting and pickle-free serialisation;
``IncrementalGPDataset`` keeps its data small and current (add / replace / adapt / forget);
``GPForwardModel`` is the state-delta model GP-MPC plans with (imported on first use: it
needs torch).
"""

from typing import Any

from smc_agents.gp.data_manager import RULES, Decision, IncrementalGPDataset
from smc_agents.gp.exact import ExactGP, log_marginal_likelihood, pairwise_sq_diffs
from smc_agents.gp.kernel import scaled_sq_dist, se_kernel
from smc_agents.gp.linalg import chol_append, chol_delete, chol_update, robust_cholesky

__all__ = [
    "ExactGP",
    "IncrementalGPDataset",
    "Decision",
    "RULES",
    "GPForwardModel",
    "log_marginal_likelihood",
    "pairwise_sq_diffs",
    "se_kernel",
    "scaled_sq_dist",
    "robust_cholesky",
    "chol_append",
    "chol_delete",
    "chol_update",
]


def __getattr__(name: str) -> Any:
    if name == "GPForwardModel":  # torch is imported only when the forward model is asked for
        from smc_agents.gp.forward_model import GPForwardModel

        return GPForwardModel
    raise AttributeError(f"module 'smc_agents.gp' has no attribute {name!r}")
