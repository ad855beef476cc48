"""Squared-exponential (SE / RBF) kernel with ARD lengthscales, batched over outputs.

All functions work on a stack of ``D`` kernels (one per output dimension) that share
the inputs: lengthscales have shape ``(D, d)`` and signal variances shape ``(D,)``.
"""

from __future__ import annotations

import numpy as np


def scaled_sq_dist(X1: np.ndarray, X2: np.ndarray, lengthscales: np.ndarray) -> np.ndarray:
    """Squared distances ``sum_j ((x1_j - x2_j) / l_j)^2`` for each output, shape (D, n1, n2).

    Computed from coordinate differences (not the ``|a|^2 + |b|^2 - 2ab`` expansion) so
    that it is exact for nearby points; this is the training-matrix path.
    """
    X1 = np.asarray(X1, dtype=np.float64)
    X2 = np.asarray(X2, dtype=np.float64)
    inv_l2 = 1.0 / np.square(np.asarray(lengthscales, dtype=np.float64))  # (D, d)
    out = np.zeros((inv_l2.shape[0], X1.shape[0], X2.shape[0]))
    for j in range(X1.shape[1]):
        diff2 = np.square(np.subtract.outer(X1[:, j], X2[:, j]))
        out += diff2[None] * inv_l2[:, j, None, None]
    return out


def se_kernel(
    X1: np.ndarray,
    X2: np.ndarray,
    log_lengthscales: np.ndarray,
    log_signal_var: np.ndarray,
) -> np.ndarray:
    """SE kernel ``sf2 * exp(-0.5 * sum_j ((x1_j - x2_j) / l_j)^2)`` per output, shape (D, n1, n2).

    ``log_lengthscales`` is (D, d) (or (d,) for a single output), ``log_signal_var`` is
    (D,) (or a scalar). No noise term is added.
    """
    log_ls = np.atleast_2d(np.asarray(log_lengthscales, dtype=np.float64))
    sf2 = np.exp(np.atleast_1d(np.asarray(log_signal_var, dtype=np.float64)))
    sq = scaled_sq_dist(X1, X2, np.exp(log_ls))
    return sf2[:, None, None] * np.exp(-0.5 * sq)
