"""Tests for smc_agents.gp (exact GP core) against scikit-learn and finite differences.

scikit-learn is in the test extra: the tests that compare with it import it themselves and must run in CI.
"""

from __future__ import annotations

import numpy as np
import pytest

from smc_agents.gp import ExactGP, log_marginal_likelihood



def _random_gp(rng, n=40, d=3, D=2, subtract_mean=False):
    X = rng.uniform(-2.0, 2.0, size=(n, d))
    Y = np.stack([np.sin(X @ rng.normal(size=d)) + 0.3 * o for o in range(D)], axis=1)
    Y += 0.05 * rng.normal(size=Y.shape)
    gp = ExactGP(d, D, subtract_mean=subtract_mean)
    gp.set_hyperparameters(
        log_lengthscales=np.log(rng.uniform(0.5, 2.0, size=(D, d))),
        log_signal_var=np.log(rng.uniform(0.5, 2.0, size=D)),
        log_noise_var=np.log(rng.uniform(0.01, 0.1, size=D)),
    )
    return gp.set_data(X, Y)


def _sklearn_oracle(gp: ExactGP, o: int, y: np.ndarray):
    from sklearn import gaussian_process as sklearn_gp
    from sklearn.gaussian_process import kernels

    kernel = kernels.ConstantKernel(gp.signal_var[o], "fixed") * kernels.RBF(
        gp.lengthscales[o], "fixed"
    ) + kernels.WhiteKernel(gp.noise_var[o], "fixed")
    sk = sklearn_gp.GaussianProcessRegressor(
        kernel=kernel, optimizer=None, normalize_y=False, alpha=0.0
    )
    return sk.fit(gp.X, y)


@pytest.mark.parametrize("subtract_mean", [False, True])
def test_predict_matches_sklearn(subtract_mean):
    rng = np.random.default_rng(0)
    gp = _random_gp(rng, subtract_mean=subtract_mean)
    Xq = rng.uniform(-2.5, 2.5, size=(25, gp.input_dim))
    Xq[:3] = gp.X[:3]  # include training inputs
    mean, var = gp.predict(Xq)
    _, var_noisy = gp.predict(Xq, include_noise=True)
    for o in range(gp.output_dim):
        offset = gp.Y[:, o].mean() if subtract_mean else 0.0
        sk = _sklearn_oracle(gp, o, gp.Y[:, o] - offset)
        sk_mean, sk_std = sk.predict(Xq, return_std=True)
        # sklearn's std includes the WhiteKernel noise.
        np.testing.assert_allclose(mean[:, o], sk_mean + offset, rtol=1e-8, atol=1e-10)
        np.testing.assert_allclose(var_noisy[:, o], sk_std**2, rtol=1e-8, atol=1e-10)
        np.testing.assert_allclose(var[:, o] + gp.noise_var[o], sk_std**2, rtol=1e-8, atol=1e-10)


def test_lml_and_gradient_match_sklearn():
    from sklearn import gaussian_process as sklearn_gp
    from sklearn.gaussian_process import kernels

    rng = np.random.default_rng(1)
    gp = _random_gp(rng, subtract_mean=True)
    lml_cached = gp.log_marginal_likelihood()
    for o in range(gp.output_dim):
        yc = gp.Y[:, o] - gp.y_mean[o]
        kernel = kernels.ConstantKernel(1.0) * kernels.RBF(np.ones(gp.input_dim)) + kernels.WhiteKernel(
            1.0
        )
        sk = sklearn_gp.GaussianProcessRegressor(kernel=kernel, optimizer=None, alpha=0.0).fit(gp.X, yc)
        # sklearn's theta: [log sf2, log l_1..l_d, log sn2]; ours: [log l, log sf2, log sn2].
        theta = np.concatenate([[gp.log_signal_var[o]], gp.log_lengthscales[o], [gp.log_noise_var[o]]])
        sk_lml, sk_grad = sk.log_marginal_likelihood(theta, eval_gradient=True)
        lml, grad = log_marginal_likelihood(
            gp.X, yc, gp.log_lengthscales[o], gp.log_signal_var[o], gp.log_noise_var[o]
        )
        np.testing.assert_allclose(lml, sk_lml, rtol=1e-10)
        np.testing.assert_allclose(lml_cached[o], sk_lml, rtol=1e-10)
        ours_in_sk_order = np.concatenate([[grad[-2]], grad[:-2], [grad[-1]]])
        np.testing.assert_allclose(ours_in_sk_order, sk_grad, rtol=1e-8, atol=1e-10)


@pytest.mark.parametrize("n", [40, 250])  # 250 exercises the single-query symv path
def test_gradients_match_finite_differences(n):
    rng = np.random.default_rng(2)
    gp = _random_gp(rng, n=n, d=4, D=3, subtract_mean=True)
    h = 1e-6
    for Xq in (rng.uniform(-2, 2, size=(1, 4)), rng.uniform(-2, 2, size=(5, 4))):
        mean, var, dmean, dvar = gp.predict_with_grad(Xq)
        m0, v0 = gp.predict(Xq)
        np.testing.assert_allclose(mean, m0, rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(var, v0, rtol=1e-12, atol=1e-14)
        assert dmean.shape == dvar.shape == (Xq.shape[0], 3, 4)
        fd_mean = np.empty_like(dmean)
        fd_var = np.empty_like(dvar)
        for j in range(4):
            e = np.zeros(4)
            e[j] = h
            mp, vp = gp.predict(Xq + e)
            mm, vm = gp.predict(Xq - e)
            fd_mean[:, :, j] = (mp - mm) / (2 * h)
            fd_var[:, :, j] = (vp - vm) / (2 * h)
        for an, fd in ((dmean, fd_mean), (dvar, fd_var)):
            np.testing.assert_allclose(an, fd, rtol=1e-5, atol=1e-5 * np.abs(an).max())


def test_single_query_path_equals_batched_path():
    rng = np.random.default_rng(3)
    gp = _random_gp(rng, n=260, d=3, D=2)
    Xq = rng.uniform(-2, 2, size=(4, 3))
    batched = gp.predict_with_grad(Xq)
    for i in range(4):
        single = gp.predict_with_grad(Xq[i])  # 1-D query is treated as (1, d)
        for a, b in zip(single, batched):
            np.testing.assert_allclose(a[0], b[i], rtol=1e-10, atol=1e-13)


def _assert_same_model(gp: ExactGP, ref: ExactGP, Xq: np.ndarray, tol: float = 1e-10):
    np.testing.assert_allclose(gp.X, ref.X, rtol=0, atol=0)
    np.testing.assert_allclose(gp.cholesky, ref.cholesky, rtol=tol, atol=tol)
    np.testing.assert_allclose(gp.alpha, ref.alpha, rtol=tol, atol=tol)
    for a, b in zip(gp.predict_with_grad(Xq), ref.predict_with_grad(Xq)):
        np.testing.assert_allclose(a, b, rtol=tol, atol=tol)


def test_append_and_remove_match_refit():
    rng = np.random.default_rng(4)
    gp = _random_gp(rng, n=30, d=3, D=2, subtract_mean=True)
    X_all = np.vstack([gp.X, rng.uniform(-2, 2, size=(6, 3))])
    Y_all = np.vstack([gp.Y, rng.normal(size=(6, 2))])
    Xq = rng.uniform(-2, 2, size=(7, 3))

    def refit(X, Y):
        ref = ExactGP(3, 2, subtract_mean=True)
        ref.set_hyperparameters(gp.log_lengthscales, gp.log_signal_var, gp.log_noise_var)
        return ref.set_data(X, Y)

    gp.append(X_all[30], Y_all[30])  # single point
    _assert_same_model(gp, refit(X_all[:31], Y_all[:31]), Xq)
    gp.append(X_all[31:36], Y_all[31:36])  # several points at once
    _assert_same_model(gp, refit(X_all, Y_all), Xq)
    gp.remove(5)
    keep = np.delete(np.arange(36), 5)
    _assert_same_model(gp, refit(X_all[keep], Y_all[keep]), Xq)
    gp.remove([0, 12, -1])
    keep = np.delete(keep, [0, 12, len(keep) - 1])
    _assert_same_model(gp, refit(X_all[keep], Y_all[keep]), Xq)
    # A long sequence of incremental updates still matches.
    for i in range(20):
        gp.append(rng.uniform(-2, 2, size=3), rng.normal(size=2))
        gp.remove(int(rng.integers(gp.n_points)))
    _assert_same_model(gp, refit(gp.X, gp.Y), Xq)


def test_fit_reaches_sklearn_optimum():
    from sklearn import gaussian_process as sklearn_gp
    from sklearn.gaussian_process import kernels

    rng = np.random.default_rng(5)
    n = 60
    X = rng.uniform(-3.0, 3.0, size=(n, 2))
    y = np.sin(X[:, 0]) * np.cos(0.7 * X[:, 1]) + 0.1 * rng.normal(size=n)
    yc = y - y.mean()

    kernel = kernels.ConstantKernel(1.0, (1e-5, 1e5)) * kernels.RBF(
        [1.0, 1.0], (1e-5, 1e5)
    ) + kernels.WhiteKernel(1e-2, (1e-8, 1e2))
    sk = sklearn_gp.GaussianProcessRegressor(
        kernel=kernel, normalize_y=False, n_restarts_optimizer=4, random_state=0, alpha=0.0
    ).fit(X, yc)
    sk_lml = sk.log_marginal_likelihood_value_

    gp = ExactGP(2, 1).fit(X, y, n_restarts=3, rng=np.random.default_rng(0))
    ours = gp.log_marginal_likelihood()[0]
    assert ours >= sk_lml - 1e-3, (ours, sk_lml)

    # sklearn's optimum is strictly inside our bounds (so the comparison is fair).
    k = sk.kernel_
    sf, sn = np.sqrt(k.k1.k1.constant_value), np.sqrt(k.k2.noise_level)
    spread = X.std(axis=0)
    assert sf / sn < gp.snr_max
    assert np.all(k.k1.k2.length_scale < 100 * spread)
    assert np.all(k.k1.k2.length_scale > 0.01 * spread)


def test_jitter_escalation_on_duplicates():
    rng = np.random.default_rng(6)
    X = np.repeat(rng.uniform(-1, 1, size=(15, 2)), 3, axis=0)
    Y = np.sin(X).sum(axis=1, keepdims=True)
    gp = ExactGP(2, 1)
    gp.set_hyperparameters(log_lengthscales=0.0, log_signal_var=0.0, log_noise_var=np.log(1e-30))
    gp.set_data(X, Y)  # singular without jitter: must not raise
    assert gp.jitter[0] > 0.0
    mean, var, dmean, dvar = gp.predict_with_grad(rng.uniform(-1, 1, size=(5, 2)))
    assert all(np.all(np.isfinite(a)) for a in (mean, var, dmean, dvar))
    gp.append(X[0], Y[0])  # another duplicate
    assert np.all(np.isfinite(gp.predict(X[:4])[0]))
    gp.fit(X, Y + 1e-3 * rng.normal(size=Y.shape), n_restarts=1, rng=0)
    assert np.all(np.isfinite(gp.predict(X[:4])[1]))


def test_relevant_inputs():
    rng = np.random.default_rng(7)
    n = 120
    X = rng.uniform(-2, 2, size=(n, 3))
    Y = np.stack(
        [np.sin(1.5 * X[:, 0]) + 0.5 * X[:, 1] ** 2, np.cos(X[:, 0])], axis=1
    ) + 0.05 * rng.normal(size=(n, 2))
    gp = ExactGP(3, 2).fit(X, Y, n_restarts=2, rng=np.random.default_rng(0))
    np.testing.assert_array_equal(gp.relevant_inputs(), [True, True, False])
    np.testing.assert_array_equal(
        gp.relevant_inputs(per_output=True), [[True, True, False], [True, False, False]]
    )


def test_state_dict_round_trip(tmp_path):
    rng = np.random.default_rng(8)
    X = rng.uniform(-2, 2, size=(50, 3))
    Y = np.stack([np.sin(X[:, 0]), X[:, 1] * X[:, 2]], axis=1) + 0.05 * rng.normal(size=(50, 2))
    gp = ExactGP(3, 2).fit(X, Y, n_restarts=1, rng=0)
    state = gp.state_dict()
    assert all(isinstance(v, (np.ndarray, int, float)) for v in state.values())
    np.savez(tmp_path / "gp.npz", **state)
    with np.load(tmp_path / "gp.npz", allow_pickle=False) as data:
        gp2 = ExactGP.from_state_dict(data)
    Xq = rng.uniform(-2, 2, size=(9, 3))
    for a, b in zip(gp.predict_with_grad(Xq), gp2.predict_with_grad(Xq)):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(gp.cholesky, gp2.cholesky)
    assert gp2.subtract_mean is True and gp2.snr_max == gp.snr_max


def test_prior_without_data():
    gp = ExactGP(2, 3)
    mean, var = gp.predict(np.zeros((4, 2)))
    np.testing.assert_allclose(mean, 0.0)
    np.testing.assert_allclose(var, np.broadcast_to(gp.signal_var, (4, 3)))
    gp.append(np.ones(2), np.arange(3.0))
    assert gp.n_points == 1
    np.testing.assert_allclose(gp.predict(np.ones(2))[0][0], np.arange(3.0))


def test_state_dict_with_factors_rebuilds_a_gp_that_predicts_bit_for_bit(tmp_path):
    """After incremental updates a refactor agrees with the caches only to rounding; the saved factors restore them exactly,
    whatever the memory layout of the inputs the GP was given."""
    rng = np.random.default_rng(9)
    X = np.asfortranarray(rng.uniform(-2, 2, size=(40, 3)))
    Y = np.stack([np.sin(X[:, 0]), X[:, 1] * X[:, 2]], axis=1)
    gp = ExactGP(3, 2).fit(X, Y, n_restarts=0, rng=0)
    for _ in range(15):
        gp.append(rng.uniform(-2, 2, size=3), rng.normal(size=2))
        gp.remove(int(rng.integers(gp.n_points)))
    np.savez(tmp_path / "gp.npz", **gp.state_dict(include_factors=True))
    with np.load(tmp_path / "gp.npz", allow_pickle=False) as data:
        exact = ExactGP.from_state_dict(data)
    refactored = ExactGP.from_state_dict(gp.state_dict())
    Xq = rng.uniform(-2, 2, size=(7, 3))
    for a, b in zip(gp.predict_with_grad(Xq), exact.predict_with_grad(Xq)):
        np.testing.assert_array_equal(a, b)
    for a, b in zip(gp.predict_with_grad(Xq[:1]), exact.predict_with_grad(Xq[:1])):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_allclose(refactored.predict(Xq)[0], gp.predict(Xq)[0], rtol=1e-7, atol=1e-9)
    exact.append(Xq[0], np.ones(2))
    gp.append(Xq[0], np.ones(2))
    np.testing.assert_array_equal(exact.predict(Xq)[1], gp.predict(Xq)[1])
