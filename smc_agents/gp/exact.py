"""Exact multi-output GP regression with an SE-ARD kernel (numpy, float64).

One independent GP per output dimension, all sharing the training inputs ``X`` (n, d);
this is the usual forward model of GP-MPC / PILCO-style agents (inputs = state and
action, outputs = state deltas). Everything that the planner calls per step is
vectorised over outputs by stacking per-output matrices into (D, n, n) arrays.

Cached per output: the upper Cholesky factor ``R`` of ``K + sn2 I (+ jitter)``
(``K = R^T R``), the inverse ``K^-1`` (one symmetric mat-vec per output gives the
predictive variance and its gradient) and ``alpha = K^-1 (y - mean)``. ``append`` and
``remove`` update all three in O(n^2).

Hyperparameters are stored in log space: ``log_lengthscales`` (D, d), ``log_signal_var``
(D,) = log sf^2, ``log_noise_var`` (D,) = log sn^2.
"""

from __future__ import annotations

from typing import Any, Mapping, Sequence

import numpy as np
import scipy.linalg
import scipy.linalg.lapack
import scipy.optimize
from scipy.linalg import blas

from smc_agents.gp.kernel import se_kernel
from smc_agents.gp.linalg import chol_append, chol_delete, robust_cholesky

_LOG_2PI = float(np.log(2.0 * np.pi))
STATE_DICT_VERSION = 1
# For at most this many queries and at least _SYMV_MIN_POINTS training points, K^-1 k
# uses one BLAS symv per output and query (reads half of K^-1; the single-query cost is
# memory bound); otherwise one batched matmul is faster.
_SYMV_MAX_QUERIES = 2
_SYMV_MIN_POINTS = 200


def _chol_inverse(R: np.ndarray) -> np.ndarray:
    """Symmetric ``K^-1`` from the upper factor ``R`` (``K = R^T R``) via LAPACK potri."""
    # R.T is a Fortran-ordered view of the lower factor, so potri works without a copy.
    inv_lower, info = scipy.linalg.lapack.dpotri(R.T, lower=1)
    if info != 0:
        raise np.linalg.LinAlgError(f"dpotri failed (info={info})")
    lower = np.tril(inv_lower)
    return lower + np.tril(lower, -1).T


def pairwise_sq_diffs(X: np.ndarray) -> np.ndarray:
    """Per-dimension squared differences ``(x_ij - x_kj)^2``, shape (d, n, n).

    Precomputed once per hyperparameter fit (d * n^2 floats) and shared by all outputs,
    restarts and iterations.
    """
    X = np.asarray(X, dtype=np.float64)
    return np.stack([np.square(np.subtract.outer(X[:, j], X[:, j])) for j in range(X.shape[1])])


def log_marginal_likelihood(
    X: np.ndarray | None,
    y: np.ndarray,
    log_lengthscales: np.ndarray,
    log_signal_var: float,
    log_noise_var: float,
    max_jitter: float = 1e-4,
    sq_diffs: np.ndarray | None = None,
) -> tuple[float, np.ndarray]:
    """Log marginal likelihood of a single-output SE-ARD GP and its analytic gradient.

    ``X`` is (n, d), ``y`` is (n,) (already centred if you want a zero-mean prior).
    Returns ``(lml, grad)`` with ``grad`` w.r.t. ``[log_lengthscales (d), log_signal_var,
    log_noise_var]``, using ``dlml/dtheta = 0.5 tr((alpha alpha^T - K^-1) dK/dtheta)``.
    A jitter needed for the Cholesky is treated as a constant (no gradient).
    ``sq_diffs`` (from ``pairwise_sq_diffs(X)``) avoids recomputing the distances; ``X``
    is then unused and may be None.
    """
    if sq_diffs is None:
        sq_diffs = pairwise_sq_diffs(X)
    y = np.asarray(y, dtype=np.float64).reshape(-1)
    d, n, _ = sq_diffs.shape
    inv_l2 = np.exp(-2.0 * np.asarray(log_lengthscales, dtype=np.float64).reshape(d))
    sf2 = float(np.exp(log_signal_var))
    sn2 = float(np.exp(log_noise_var))

    sq = np.tensordot(inv_l2, sq_diffs, axes=1)  # (n, n)
    Ksig = np.exp(-0.5 * sq)
    Ksig *= sf2
    K = Ksig.copy()
    K.flat[:: n + 1] += sn2
    R, _ = robust_cholesky(K, sf2 + sn2, max_jitter)
    z = scipy.linalg.solve_triangular(R, y, trans="T", check_finite=False)
    alpha = scipy.linalg.solve_triangular(R, z, check_finite=False)
    lml = -0.5 * z @ z - np.sum(np.log(np.diag(R))) - 0.5 * n * _LOG_2PI

    W = np.outer(alpha, alpha)
    W -= _chol_inverse(R)
    M = W * Ksig
    grad = np.empty(d + 2)
    grad[:d] = 0.5 * np.tensordot(sq_diffs, M, axes=([1, 2], [0, 1])) * inv_l2
    grad[d] = 0.5 * np.sum(M)
    grad[d + 1] = 0.5 * sn2 * np.trace(W)
    return float(lml), grad


class ExactGP:
    """Exact GP regression with D outputs, shared inputs and per-output SE-ARD hyperparameters.

    Parameters
    ----------
    input_dim, output_dim:
        ``d`` and ``D``.
    subtract_mean:
        If True (default) the per-output training-target mean is subtracted before
        fitting/conditioning, stored in ``y_mean`` and added back by ``predict``; the GP
        prior is then zero-mean around the data mean. If False the prior mean is 0.
    snr_max:
        Bound on the signal-to-noise ratio sf/sn used by ``fit`` (PILCO uses 500):
        ``|log(sf/sn)| <= log(snr_max)``. Keeps ``K`` well conditioned.
    lengthscale_bounds:
        ``fit`` keeps each lengthscale within these multiples of that input's spread
        (std of the training inputs), as PILCO's hyperparameter curb does (1/100..100).
    signal_var_bounds:
        ``fit`` keeps sf^2 within these multiples of the target variance.
    max_jitter:
        Largest relative jitter tried when a Cholesky fails (see ``robust_cholesky``).

    Notes
    -----
    Defaults before fitting: l = 1, sf^2 = 1, sn^2 = 0.01. After assigning the
    ``log_*`` attributes directly call ``refactor()`` (``set_hyperparameters`` does it).
    ``append``/``remove`` keep the current jitter and hyperparameters; the cached
    ``K^-1`` accumulates rounding over very many updates, so an occasional
    ``refactor()`` (or a ``fit``) resets it.

    PILCO enforces its bounds with a soft penalty; here they are hard L-BFGS-B box bounds
    on ``(log l, log sf^2, log(sn^2/sf^2))``, so inside the bounds the objective is the
    exact log marginal likelihood.
    """

    def __init__(
        self,
        input_dim: int,
        output_dim: int = 1,
        *,
        subtract_mean: bool = True,
        snr_max: float = 500.0,
        lengthscale_bounds: tuple[float, float] = (1e-2, 1e2),
        signal_var_bounds: tuple[float, float] = (1e-6, 1e6),
        max_jitter: float = 1e-4,
    ) -> None:
        self.input_dim = int(input_dim)
        self.output_dim = int(output_dim)
        self.subtract_mean = bool(subtract_mean)
        self.snr_max = float(snr_max)
        self.lengthscale_bounds = (float(lengthscale_bounds[0]), float(lengthscale_bounds[1]))
        self.signal_var_bounds = (float(signal_var_bounds[0]), float(signal_var_bounds[1]))
        self.max_jitter = float(max_jitter)

        D, d = self.output_dim, self.input_dim
        self.log_lengthscales = np.zeros((D, d))
        self.log_signal_var = np.zeros(D)
        self.log_noise_var = np.full(D, np.log(1e-2))
        # Training data; treat as read-only and change it via set_data/append/remove.
        self.X = np.empty((0, d))
        self.Y = np.empty((0, D))
        self.y_mean = np.zeros(D)
        self._refactor()

    # ------------------------------------------------------------------ properties
    @property
    def n_points(self) -> int:
        return self.X.shape[0]

    @property
    def lengthscales(self) -> np.ndarray:
        return np.exp(self.log_lengthscales)

    @property
    def signal_var(self) -> np.ndarray:
        return np.exp(self.log_signal_var)

    @property
    def noise_var(self) -> np.ndarray:
        return np.exp(self.log_noise_var)

    @property
    def cholesky(self) -> np.ndarray:
        """Cached lower Cholesky factors ``L`` of ``K + sn2 I + jitter I``, shape (D, n, n).

        A transposed view of the stored upper factor ``R = L^T``.
        """
        return np.swapaxes(self._R, 1, 2)

    @property
    def alpha(self) -> np.ndarray:
        """Cached ``K^-1 (Y - y_mean)``, shape (D, n)."""
        return self._alpha

    @property
    def jitter(self) -> np.ndarray:
        """Absolute diagonal jitter used in each output's factorisation, shape (D,)."""
        return self._jitter

    @property
    def input_spread(self) -> np.ndarray:
        """Per-input std of the training inputs (1.0 where undefined), shape (d,)."""
        if self.n_points < 2:
            return np.ones(self.input_dim)
        s = self.X.std(axis=0)
        return np.where(s > 0.0, s, 1.0)

    # ------------------------------------------------------------------ data
    def set_data(self, X: np.ndarray, Y: np.ndarray) -> "ExactGP":
        """Replace the training data and re-factor at the current hyperparameters."""
        self.X, self.Y = self._check_xy(X, Y)
        self._refactor()
        return self

    def set_hyperparameters(
        self,
        log_lengthscales: np.ndarray | None = None,
        log_signal_var: np.ndarray | None = None,
        log_noise_var: np.ndarray | None = None,
    ) -> "ExactGP":
        """Set any of the (log) hyperparameters, broadcast to their shapes, and re-factor."""
        D, d = self.output_dim, self.input_dim
        if log_lengthscales is not None:
            self.log_lengthscales = np.broadcast_to(
                np.asarray(log_lengthscales, dtype=np.float64), (D, d)
            ).copy()
        if log_signal_var is not None:
            self.log_signal_var = np.broadcast_to(
                np.asarray(log_signal_var, dtype=np.float64), (D,)
            ).copy()
        if log_noise_var is not None:
            self.log_noise_var = np.broadcast_to(
                np.asarray(log_noise_var, dtype=np.float64), (D,)
            ).copy()
        self._refactor()
        return self

    def refactor(self) -> "ExactGP":
        """Recompute all caches from scratch (e.g. after many incremental updates)."""
        self._refactor()
        return self

    def append(self, x: np.ndarray, y: np.ndarray) -> "ExactGP":
        """Add one point (``x`` (d,), ``y`` (D,)) or several ((k, d), (k, D)).

        Bordered Cholesky and block-inverse updates, O(n^2 k). Hyperparameters are kept.
        If the new Schur complement is not positive definite, falls back to a full
        re-factor with jitter escalation.
        """
        x, y = self._check_xy(x, y)
        if x.shape[0] == 0:
            return self
        if self.n_points == 0:
            return self.set_data(x, y)
        n, k, D = self.n_points, x.shape[0], self.output_dim
        K12 = se_kernel(self.X, x, self.log_lengthscales, self.log_signal_var)  # (D, n, k)
        K22 = se_kernel(x, x, self.log_lengthscales, self.log_signal_var)
        K22 += (self.noise_var + self._jitter)[:, None, None] * np.eye(k)
        R_new = np.zeros((D, n + k, n + k))
        Kinv_new = np.empty((D, n + k, n + k))
        for o in range(D):
            blocks = chol_append(self._R[o], K12[o], K22[o])
            if blocks is None:
                self.X = np.vstack([self.X, x])
                self.Y = np.vstack([self.Y, y])
                self._refactor()
                return self
            R12, R22 = blocks
            R_new[o, :n, :n] = self._R[o]
            R_new[o, :n, n:] = R12
            R_new[o, n:, n:] = R22
            # Block inverse with Schur complement S = R22^T R22 and B = K11^-1 K12:
            # K^-1 = [[K11^-1 + W W^T, -W T^T], [-T W^T, T T^T]], W = B R22^-1, T = R22^-1.
            B = scipy.linalg.solve_triangular(self._R[o], R12, lower=False, check_finite=False)
            T = scipy.linalg.solve_triangular(R22, np.eye(k), lower=False, check_finite=False)
            W = B @ T
            # (numpy's matmul is slow for a thin inner dimension, hence np.outer for k = 1)
            WWt = np.outer(W[:, 0], W[:, 0]) if k == 1 else W @ W.T
            np.add(self._Kinv[o], WWt, out=Kinv_new[o, :n, :n])
            Kinv_new[o, :n, n:] = -(W @ T.T)
            Kinv_new[o, n:, :n] = Kinv_new[o, :n, n:].T
            Kinv_new[o, n:, n:] = T @ T.T
        self.X = np.vstack([self.X, x])
        self.Y = np.vstack([self.Y, y])
        self._R, self._Kinv = R_new, Kinv_new
        self._update_targets()
        self._update_query_cache()
        return self

    def remove(self, index: int | Sequence[int]) -> "ExactGP":
        """Remove the training point(s) at ``index`` (int or sequence of ints).

        Uses a Cholesky row/column deletion (rank-1 update of the trailing block) and the
        matching inverse downdate, O(n^2) per point. Hyperparameters are kept.
        """
        n = self.n_points
        idx = np.asarray(index, dtype=np.int64).reshape(-1)
        if idx.size == 0:
            return self
        if np.any(idx >= n) or np.any(idx < -n):
            raise IndexError(f"index {index} out of range for a GP with {n} points")
        idx = np.unique(idx % n)
        R, Kinv = self._R, self._Kinv
        for i in idx[::-1]:  # descending, so earlier indices stay valid
            i = int(i)
            R = chol_delete(R, i)
            # Inverse of a principal submatrix: drop row/col i, then subtract a a^T / c.
            m = Kinv.shape[-1]
            out = np.empty((self.output_dim, m - 1, m - 1))
            for o in range(self.output_dim):
                Ko = Kinv[o]
                a = np.delete(Ko[:, i], i)
                c = Ko[i, i]
                blk = out[o]
                blk[:i, :i] = Ko[:i, :i]
                blk[:i, i:] = Ko[:i, i + 1 :]
                blk[i:, :i] = Ko[i + 1 :, :i]
                blk[i:, i:] = Ko[i + 1 :, i + 1 :]
                blk -= np.outer(a / c, a)
            Kinv = out
        self.X = np.delete(self.X, idx, axis=0)
        self.Y = np.delete(self.Y, idx, axis=0)
        self._R, self._Kinv = R, Kinv
        self._update_targets()
        self._update_query_cache()
        return self

    # ------------------------------------------------------------------ prediction
    def predict(
        self, Xq: np.ndarray, include_noise: bool = False
    ) -> tuple[np.ndarray, np.ndarray]:
        """Predictive mean and variance at ``Xq`` (m, d) (or (d,)): two (m, D) arrays.

        The variance is the latent (noise-free) one unless ``include_noise``.
        """
        _, k = self._cross_kernel(Xq)
        mean = np.einsum("omn,on->mo", k, self._alpha) + self.y_mean
        var = self.signal_var[:, None] - np.sum(k * self._kinv_times(k), axis=-1)
        np.maximum(var, 0.0, out=var)
        if include_noise:
            var += self.noise_var[:, None]
        return mean, var.T

    def predict_with_grad(
        self, Xq: np.ndarray, include_noise: bool = False
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Mean (m, D), variance (m, D) and their analytic input gradients (m, D, d).

        ``dmean_dx[i, o, j] = d mean[i, o] / d Xq[i, j]``, likewise ``dvar_dx``; the
        noise option shifts the variance only.
        """
        Zq, k = self._cross_kernel(Xq)  # (D, m, d), (D, m, n)
        inv_ls = self._inv_ls[:, None, :]
        ka = k * self._alpha[:, None, :]
        mean = ka.sum(axis=-1)  # (D, m)
        dmean = -(Zq * mean[..., None] - ka @ self._Z) * inv_ls
        kb = k * self._kinv_times(k)
        kb_sum = kb.sum(axis=-1)
        var = self.signal_var[:, None] - kb_sum
        dvar = 2.0 * (Zq * kb_sum[..., None] - kb @ self._Z) * inv_ls
        np.maximum(var, 0.0, out=var)
        if include_noise:
            var += self.noise_var[:, None]
        mean = mean.T + self.y_mean
        return mean, var.T, np.swapaxes(dmean, 0, 1), np.swapaxes(dvar, 0, 1)

    def predict_mean(self, Xq: np.ndarray) -> np.ndarray:
        """Predictive mean (m, D) only: O(D n) per query, no variance, no gradient."""
        _, k = self._cross_kernel(Xq)
        return np.einsum("omn,on->mo", k, self._alpha) + self.y_mean

    def predict_mean_with_grad(self, Xq: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Mean (m, D) and its input gradient (m, D, d) only: O(D n) per query instead of O(D n^2)."""
        Zq, k = self._cross_kernel(Xq)
        ka = k * self._alpha[:, None, :]
        mean = ka.sum(axis=-1)
        dmean = -(Zq * mean[..., None] - ka @ self._Z) * self._inv_ls[:, None, :]
        return mean.T + self.y_mean, np.swapaxes(dmean, 0, 1)

    def predict_mean_uncertain(self, means: np.ndarray, input_vars: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Expected predictive mean under Gaussian inputs, and its gradient with respect to the input mean.

        For a query x ~ N(m, diag(v)) (``means`` and ``input_vars`` both (m, d)), returns
        E[mean(x)] (m, D) and d E[mean(x)] / d m (m, D, d). Exact for the SE kernel (the
        moment matching of PILCO): E[k(x, x_i)] = sf^2 prod_j (l_j^2 / (l_j^2 + v_j))^(1/2)
        exp(-1/2 sum_j (m_j - x_ij)^2 / (l_j^2 + v_j)). With ``input_vars`` zero it is ``predict``'s mean.
        """
        M = np.atleast_2d(np.asarray(means, dtype=np.float64)) - self._center
        V = np.broadcast_to(np.asarray(input_vars, dtype=np.float64), M.shape)
        if np.any(V < 0.0):
            raise ValueError("input_vars must be >= 0")
        X = self.X - self._center
        mean = np.empty((M.shape[0], self.output_dim))
        grad = np.empty((M.shape[0], self.output_dim, self.input_dim))
        for o in range(self.output_dim):
            widths = np.exp(2.0 * self.log_lengthscales[o])[None, :] + V  # (m, d): l^2 + v per query
            scale = self.signal_var[o] * np.sqrt(np.prod(np.exp(2.0 * self.log_lengthscales[o])[None, :] / widths, axis=1))
            inv = 1.0 / widths
            sq = np.sum(M * M * inv, axis=1)[:, None] - 2.0 * (M * inv) @ X.T + inv @ (X * X).T  # (m, n)
            np.maximum(sq, 0.0, out=sq)
            weights = scale[:, None] * np.exp(-0.5 * sq) * self._alpha[o][None, :]  # (m, n)
            total = weights.sum(axis=1)
            mean[:, o] = total + self.y_mean[o]
            grad[:, o, :] = -(M * total[:, None] - weights @ X) * inv
        return mean, grad

    def set_targets(self, Y: np.ndarray) -> "ExactGP":
        """Replace the training targets, keeping the inputs and the factorisation: O(D n^2).

        For targets that change while the inputs stay (the bootstrapped targets of a GP
        Q-function after a fitted-Q sweep).
        """
        Y = np.array(Y, dtype=np.float64, order="C").reshape(self.n_points, self.output_dim)
        if not np.all(np.isfinite(Y)):
            raise ValueError("training targets must be finite")
        self.Y = Y
        self._update_targets()
        return self

    def log_marginal_likelihood(self) -> np.ndarray:
        """Log marginal likelihood of each output at the current hyperparameters, (D,)."""
        n = self.n_points
        Yc = self.Y - self.y_mean
        logdet_half = np.sum(np.log(np.diagonal(self._R, axis1=1, axis2=2)), axis=1)
        return -0.5 * np.sum(Yc.T * self._alpha, axis=1) - logdet_half - 0.5 * n * _LOG_2PI

    # ------------------------------------------------------------------ fitting
    def fit(
        self,
        X: np.ndarray,
        Y: np.ndarray,
        *,
        n_restarts: int = 3,
        rng: np.random.Generator | int | None = None,
        init_from_data: bool = True,
        perturb_scale: float = 1.0,
        maxiter: int = 500,
    ) -> "ExactGP":
        """Set the data and fit hyperparameters by maximising the log marginal likelihood.

        Each output is fitted independently with L-BFGS-B and the analytic gradient.
        Initialisation (``init_from_data``, as in PILCO): lengthscale = std of each input,
        sf^2 = target variance, sn = sf / 10 (so sn^2 = sf^2 / 100). Otherwise the current
        hyperparameters are the start (warm start). ``n_restarts`` extra starts perturb
        the init by ``perturb_scale * N(0, 1)`` in log space, drawn from ``rng``; the best
        LML per output is kept.
        """
        self.X, self.Y = self._check_xy(X, Y)
        if self.n_points < 2:
            self._refactor()
            return self
        rng = np.random.default_rng(rng)
        D, d = self.output_dim, self.input_dim
        spread = self.input_spread
        Yc = self.Y - self.Y.mean(axis=0) if self.subtract_mean else self.Y
        y_var = Yc.var(axis=0)
        y_var = np.where(y_var > 0.0, y_var, 1.0)
        log_snr2 = 2.0 * np.log(self.snr_max)
        sq_diffs = pairwise_sq_diffs(self.X)

        for o in range(D):
            bounds = np.empty((d + 2, 2))
            bounds[:d, 0] = np.log(spread * self.lengthscale_bounds[0])
            bounds[:d, 1] = np.log(spread * self.lengthscale_bounds[1])
            bounds[d] = np.log(y_var[o] * np.asarray(self.signal_var_bounds))
            bounds[d + 1] = (-log_snr2, log_snr2)  # log(sn^2 / sf^2)
            if init_from_data:
                theta0 = np.concatenate([np.log(spread), [np.log(y_var[o]), np.log(1e-2)]])
            else:
                theta0 = np.concatenate(
                    [
                        self.log_lengthscales[o],
                        [self.log_signal_var[o], self.log_noise_var[o] - self.log_signal_var[o]],
                    ]
                )
            starts = [theta0] + [
                theta0 + perturb_scale * rng.standard_normal(d + 2) for _ in range(n_restarts)
            ]
            best_f, best_theta = np.inf, None
            for t0 in starts:
                t0 = np.clip(t0, bounds[:, 0], bounds[:, 1])
                try:
                    res = scipy.optimize.minimize(
                        self._objective,
                        t0,
                        args=(sq_diffs, Yc[:, o]),
                        jac=True,
                        method="L-BFGS-B",
                        bounds=bounds,
                        options={"maxiter": maxiter},
                    )
                except np.linalg.LinAlgError:
                    continue
                if np.isfinite(res.fun) and res.fun < best_f:
                    best_f, best_theta = res.fun, res.x
            if best_theta is None:
                raise np.linalg.LinAlgError(f"hyperparameter fit failed for output {o}")
            self.log_lengthscales[o] = best_theta[:d]
            self.log_signal_var[o] = best_theta[d]
            self.log_noise_var[o] = best_theta[d] + best_theta[d + 1]
        self._refactor()
        return self

    def _objective(self, theta: np.ndarray, sq_diffs: np.ndarray, y: np.ndarray):
        """Negative LML in the fit parametrisation ``(log l, log sf^2, log(sn^2/sf^2))``."""
        d = self.input_dim
        lml, g = log_marginal_likelihood(
            None, y, theta[:d], theta[d], theta[d] + theta[d + 1], self.max_jitter, sq_diffs
        )
        grad = np.concatenate([g[:d], [g[d] + g[d + 1], g[d + 1]]])
        return -lml, -grad

    # ------------------------------------------------------------------ relevance
    def relevant_inputs(self, threshold: float = 10.0, per_output: bool = False) -> np.ndarray:
        """Boolean mask of input dimensions that matter (automatic relevance determination).

        An input is irrelevant for an output when its lengthscale exceeds ``threshold``
        times that input's spread (the function is then nearly constant along it over the
        data); constant inputs are always irrelevant. Returns (d,) (relevant for any
        output) or (D, d) with ``per_output``.
        """
        mask = self.lengthscales <= threshold * self.input_spread[None, :]
        if self.n_points >= 2:
            mask &= (self.X.std(axis=0) > 0.0)[None, :]
        return mask if per_output else mask.any(axis=0)

    # ------------------------------------------------------------------ serialisation
    def state_dict(self, include_factors: bool = False) -> dict[str, Any]:
        """Plain dict (numpy arrays, floats, ints) that ``from_state_dict`` rebuilds from.

        Suitable for ``np.savez(path, **gp.state_dict())``. Without ``include_factors`` the
        caches are not stored and are re-factored on load, which agrees with the saved GP to
        rounding only (incremental updates accumulate it). ``include_factors`` also stores
        the Cholesky factors, ``K^-1`` (2 D n^2 floats), the jitter and the input centre,
        so that the rebuilt GP predicts bit for bit what this one does (an exact resume).
        """
        state = {
            "version": STATE_DICT_VERSION,
            "input_dim": self.input_dim,
            "output_dim": self.output_dim,
            "subtract_mean": int(self.subtract_mean),
            "snr_max": self.snr_max,
            "lengthscale_bounds": np.array(self.lengthscale_bounds),
            "signal_var_bounds": np.array(self.signal_var_bounds),
            "max_jitter": self.max_jitter,
            "X": self.X.copy(),
            "Y": self.Y.copy(),
            "log_lengthscales": self.log_lengthscales.copy(),
            "log_signal_var": self.log_signal_var.copy(),
            "log_noise_var": self.log_noise_var.copy(),
        }
        if include_factors:
            state.update(factor_R=self._R.copy(), factor_Kinv=self._Kinv.copy(), factor_jitter=self._jitter.copy(),
                         factor_center=self._center.copy())
        return state

    @classmethod
    def from_state_dict(cls, state: Mapping[str, Any]) -> "ExactGP":
        """Rebuild a GP from ``state_dict()`` output (or the ``np.load`` of its ``.npz``)."""
        version = int(np.asarray(state["version"]))
        if version != STATE_DICT_VERSION:
            raise ValueError(f"unsupported ExactGP state_dict version {version}")
        gp = cls(
            int(np.asarray(state["input_dim"])),
            int(np.asarray(state["output_dim"])),
            subtract_mean=bool(np.asarray(state["subtract_mean"])),
            snr_max=float(np.asarray(state["snr_max"])),
            lengthscale_bounds=tuple(np.asarray(state["lengthscale_bounds"], dtype=float)),
            signal_var_bounds=tuple(np.asarray(state["signal_var_bounds"], dtype=float)),
            max_jitter=float(np.asarray(state["max_jitter"])),
        )
        gp.log_lengthscales = np.array(state["log_lengthscales"], dtype=np.float64)
        gp.log_signal_var = np.array(state["log_signal_var"], dtype=np.float64)
        gp.log_noise_var = np.array(state["log_noise_var"], dtype=np.float64)
        if "factor_R" not in state:
            return gp.set_data(np.array(state["X"]), np.array(state["Y"]))
        gp.X, gp.Y = gp._check_xy(state["X"], state["Y"])
        n, D = gp.n_points, gp.output_dim
        gp._R = np.array(state["factor_R"], dtype=np.float64).reshape(D, n, n)
        gp._Kinv = np.array(state["factor_Kinv"], dtype=np.float64).reshape(D, n, n)
        gp._jitter = np.array(state["factor_jitter"], dtype=np.float64).reshape(D)
        gp._center = np.array(state["factor_center"], dtype=np.float64).reshape(gp.input_dim)
        gp._update_targets()
        gp._update_query_cache()
        return gp

    # ------------------------------------------------------------------ internals
    def _check_xy(self, X: np.ndarray, Y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        # C order whatever the caller's layout: reductions over rows then give the same bits
        # for the same values (a GP rebuilt from a saved one predicts exactly as the original).
        X = np.array(X, dtype=np.float64, ndmin=2, order="C")
        Y = np.array(Y, dtype=np.float64, order="C")
        if X.shape[1] != self.input_dim:
            raise ValueError(f"X has {X.shape[1]} columns, expected {self.input_dim}")
        Y = Y.reshape(X.shape[0], self.output_dim)
        if not (np.all(np.isfinite(X)) and np.all(np.isfinite(Y))):
            raise ValueError("training data must be finite")
        return X, Y

    def _refactor(self) -> None:
        n, D = self.n_points, self.output_dim
        self._center = self.X.mean(axis=0) if n else np.zeros(self.input_dim)
        self._R = np.empty((D, n, n))
        self._Kinv = np.empty((D, n, n))
        self._jitter = np.zeros(D)
        if n:
            sf2, sn2 = self.signal_var, self.noise_var
            K = se_kernel(self.X, self.X, self.log_lengthscales, self.log_signal_var)
            for o in range(D):
                K[o].flat[:: n + 1] += sn2[o]
                self._R[o], self._jitter[o] = robust_cholesky(K[o], sf2[o] + sn2[o], self.max_jitter)
                self._Kinv[o] = _chol_inverse(self._R[o])
        self._update_targets()
        self._update_query_cache()

    def _update_targets(self) -> None:
        """Target mean and ``alpha = K^-1 (Y - y_mean)`` from the cached Cholesky, O(D n^2)."""
        n = self.n_points
        self.y_mean = self.Y.mean(axis=0) if (self.subtract_mean and n) else np.zeros(self.output_dim)
        Yc = self.Y - self.y_mean
        self._alpha = np.empty((self.output_dim, n))
        for o in range(self.output_dim):
            # Two triangular solves (no copy of the C-ordered R, unlike cho_solve).
            z = scipy.linalg.solve_triangular(self._R[o], Yc[:, o], trans="T", check_finite=False)
            self._alpha[o] = scipy.linalg.solve_triangular(self._R[o], z, check_finite=False)

    def _update_query_cache(self) -> None:
        """Scaled, centred training inputs used by the fast cross-kernel."""
        self._inv_ls = np.exp(-self.log_lengthscales)  # (D, d)
        self._Z = (self.X - self._center)[None] * self._inv_ls[:, None, :]  # (D, n, d)
        self._Zt = np.ascontiguousarray(np.swapaxes(self._Z, 1, 2))  # (D, d, n)
        self._z2 = np.sum(self._Z**2, axis=-1)  # (D, n)
        self._half_z2 = 0.5 * self._z2
        self._log_signal_var = np.log(self.signal_var)

    def prediction_arrays(self) -> tuple[np.ndarray, ...]:
        """The cached arrays prediction reads, for a compiled predictor (`compiled.mean_rollout`), in its
        argument order: input centre, inverse lengthscales, log signal variance, signal variance,
        scaled inputs (D, n, d) and their transpose, half their squared norms, alpha, target mean, K^-1."""
        return (self._center, self._inv_ls, self._log_signal_var, self.signal_var, self._Z, self._Zt, self._half_z2,
                self._alpha, self.y_mean, self._Kinv)

    def _cross_kernel(self, Xq: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Scaled queries (D, m, d) and ``k(Xq, X)`` (D, m, n) via the |a|^2+|b|^2-2ab form.

        k = exp(log sf^2 + a.b - |a|^2/2 - |b|^2/2), built in one array in place (the squared
        distance clamped at 0, so the exponent at log sf^2): the look-aheads of GP-Q call this
        for every step of every candidate, and temporaries dominated its time."""
        Xq = np.asarray(Xq, dtype=np.float64)
        if Xq.ndim == 1:
            Xq = Xq[None]
        Zq = (Xq - self._center)[None] * self._inv_ls[:, None, :]
        k = Zq @ self._Zt
        k += (self._log_signal_var[:, None] - 0.5 * np.sum(Zq * Zq, axis=-1))[:, :, None]
        k -= self._half_z2[:, None, :]
        np.minimum(k, self._log_signal_var[:, None, None], out=k)
        np.exp(k, out=k)
        return Zq, k

    def _kinv_times(self, k: np.ndarray) -> np.ndarray:
        """``k K^-1`` for cross-kernel rows ``k`` (D, m, n), per output."""
        m = k.shape[1]
        if m > _SYMV_MAX_QUERIES or self.n_points < _SYMV_MIN_POINTS:
            return k @ self._Kinv
        out = np.empty_like(k)
        for o in range(self.output_dim):
            KinvF = self._Kinv[o].T  # Fortran-ordered view (K^-1 is symmetric), no copy
            for i in range(m):
                out[o, i] = blas.dsymv(1.0, KinvF, k[o, i])
        return out
