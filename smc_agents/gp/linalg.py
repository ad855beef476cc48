"""Cholesky helpers: jitter escalation, bordered append and row/column deletion.

Convention (scipy's default): the *upper* factor ``R`` with ``K = R^T R``. Rows of ``R``
are contiguous in C order, which is what the deletion sweep needs.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg

# Relative jitters tried in turn (times the kernel scale) when a Cholesky fails.
JITTER_LADDER = (0.0, 1e-10, 1e-9, 1e-8, 1e-7, 1e-6, 1e-5, 1e-4)


def robust_cholesky(
    K: np.ndarray, scale: float, max_jitter: float = 1e-4
) -> tuple[np.ndarray, float]:
    """Upper Cholesky factor of ``K + jitter * I``, escalating the jitter on failure.

    Tries no jitter first, then ``1e-10 * scale``, ``1e-9 * scale``, ... up to
    ``max_jitter * scale``. Returns ``(R, jitter)`` with the absolute jitter used, so a
    duplicated input (singular noise-free kernel) degrades gracefully instead of raising.
    """
    n = K.shape[0]
    for rel in JITTER_LADDER:
        if rel > max_jitter:
            break
        jitter = rel * scale
        Kj = K + jitter * np.eye(n) if jitter > 0.0 else K
        try:
            R = scipy.linalg.cholesky(Kj, lower=False, check_finite=False)
        except np.linalg.LinAlgError:
            continue
        if np.all(np.diag(R) > 0.0):
            return R, jitter
    raise np.linalg.LinAlgError(
        f"Cholesky failed even with relative jitter {max_jitter:g} (scale {scale:g})"
    )


def chol_append(
    R: np.ndarray, K12: np.ndarray, K22: np.ndarray
) -> tuple[np.ndarray, np.ndarray] | None:
    """Bordered Cholesky of ``[[K11, K12], [K12^T, K22]]`` given ``R = chol(K11)`` (upper).

    Returns the new blocks ``(R12, R22)`` of the factor ``[[R, R12], [0, R22]]``, in
    O(n^2 k) for k new points, or None if the Schur complement is not positive definite.
    """
    R12 = scipy.linalg.solve_triangular(R, K12, trans="T", lower=False, check_finite=False)
    S = K22 - R12.T @ R12
    try:
        R22 = scipy.linalg.cholesky(S, lower=False, check_finite=False)
    except np.linalg.LinAlgError:
        return None
    if not np.all(np.diag(R22) > 0.0):
        return None
    return R12, R22


def chol_update(R: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Rank-1 update in place: ``R' ^T R' = R^T R + x x^T``, batched over a leading axis.

    ``R`` is (B, p, p) upper triangular with contiguous rows (a view is fine; it is
    overwritten and returned), ``x`` is (B, p). Givens-style sweep, O(p^2); an update, so numerically stable.
    """
    x = np.array(x, dtype=np.float64, copy=True)
    p = R.shape[-1]
    for j in range(p):
        rjj = R[:, j, j]
        xj = x[:, j]
        r = np.hypot(rjj, xj)
        c = (r / rjj)[:, None]
        s = (xj / rjj)[:, None]
        R[:, j, j] = r
        if j + 1 < p:
            row = R[:, j, j + 1 :]
            row += s * x[:, j + 1 :]
            row /= c
            xr = x[:, j + 1 :]
            xr *= c
            xr -= s * row
    return R


def chol_delete(R: np.ndarray, i: int) -> np.ndarray:
    """Factor of ``K`` with row/column ``i`` removed, from ``R = chol(K)``; batched (B, n, n).

    Rows above ``i`` only lose column ``i``; the trailing block absorbs the removed row
    ``R[i, i+1:]`` through a rank-1 update, O((n - i)^2) instead of a fresh O(n^3) factor.
    """
    B, n, _ = R.shape
    out = np.zeros((B, n - 1, n - 1))
    out[:, :i, :i] = R[:, :i, :i]
    out[:, :i, i:] = R[:, :i, i + 1 :]
    if i < n - 1:
        out[:, i:, i:] = R[:, i + 1 :, i + 1 :]
        chol_update(out[:, i:, i:], R[:, i, i + 1 :])
    return out
