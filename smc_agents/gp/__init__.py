"""Exact Gaussian-process regression core (numpy, float64) for model-based agents.

``ExactGP`` is a multi-output GP (one SE-ARD GP per output, shared inputs) with cached
Cholesky factors, O(n^2) append/remove, analytic input gradients of the predictive
mean/variance, LML hyperparameter fitting and pickle-free serialisation.
"""

from smc_agents.gp.exact import ExactGP, log_marginal_likelihood, pairwise_sq_diffs
from smc_agents.gp.kernel import scaled_sq_dist, se_kernel
from smc_agents.gp.linalg import chol_append, chol_delete, chol_update, robust_cholesky

__all__ = [
    "ExactGP",
    "log_marginal_likelihood",
    "pairwise_sq_diffs",
    "se_kernel",
    "scaled_sq_dist",
    "robust_cholesky",
    "chol_append",
    "chol_delete",
    "chol_update",
]
