"""The GP against scikit-learn's GaussianProcessRegressor (an independent implementation)."""

import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from sklearn.gaussian_process import GaussianProcessRegressor
from sklearn.gaussian_process.kernels import RBF, ConstantKernel, WhiteKernel

from stmcts.gp import GaussianProcess


def _data(n, seed=0):
    rng = np.random.default_rng(seed)
    X = rng.uniform(-20, 20, (n, 2))
    y = np.exp(-np.sum((X - 3) ** 2, axis=1) / 50) + 0.05 * rng.standard_normal(n)
    return X, y


def _sk(ell, sf2, sn2, normalize_y=False):
    """sklearn's GP at these hyperparameters (kernel theta free, so its LML(theta) is callable)."""
    b = (1e-12, 1e12)
    k = ConstantKernel(sf2, b) * RBF(ell, b) + WhiteKernel(sn2, b)
    return GaussianProcessRegressor(k, alpha=0.0, optimizer=None, normalize_y=normalize_y)


@pytest.mark.parametrize("normalize", [False, True])
def test_predictions_match_sklearn(normalize):
    X, y = _data(40)
    Xs = np.random.default_rng(1).uniform(-25, 25, (30, 2))
    ell, sf2, sn2 = 6.0, 1.3, 0.02
    gp = GaussianProcess(ell, sf2, sn2, normalize_y=normalize, center_y=normalize).fit(X, y)
    sk = _sk(ell, sf2, sn2, normalize).fit(X, y)
    mu_sk, cov_sk = sk.predict(Xs, return_cov=True)
    # sklearn's predictive covariance includes the WhiteKernel at the test points; ours is latent f.
    cov_sk = cov_sk - sn2 * (np.std(y) ** 2 if normalize else 1.0) * np.eye(len(Xs))
    mu, cov = gp.predict(Xs, full_cov=True)
    _, var = gp.predict(Xs)
    np.testing.assert_allclose(mu, mu_sk, rtol=1e-8, atol=1e-12)
    np.testing.assert_allclose(gp.predict_mean(Xs), mu_sk, rtol=1e-8, atol=1e-12)
    np.testing.assert_allclose(cov, cov_sk, rtol=1e-7, atol=1e-11)
    np.testing.assert_allclose(var, np.diag(cov_sk), rtol=1e-7, atol=1e-11)
    assert gp.log_marginal_likelihood() == pytest.approx(sk.log_marginal_likelihood_value_, rel=1e-8)


@pytest.mark.parametrize("center", [False, True])
def test_grid_mean_matches_sklearn(center):
    X, y = _data(40)
    y = y + 3.0  # a non-zero mean, so that centring matters
    gp = GaussianProcess(6.0, 1.3, 0.02, center_y=center).fit(X, y)
    axis = np.linspace(-30, 30, 41)
    gx, gy = np.meshgrid(axis, axis)  # row-major, y outer
    pts = np.column_stack([gx.ravel(), gy.ravel()])
    scale = np.std(y) if center else np.sqrt(np.mean(y**2))
    sk = GaussianProcessRegressor(ConstantKernel(1.3 * scale**2, "fixed") * RBF(6.0, "fixed")
                                  + WhiteKernel(0.02 * scale**2, "fixed"), optimizer=None, alpha=0.0)
    sk.fit(X, y - (np.mean(y) if center else 0.0))
    ref = sk.predict(pts) + (np.mean(y) if center else 0.0)
    np.testing.assert_allclose(gp.predict_mean_grid(axis).ravel(), ref, rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("center", [False, True])
def test_rank_m_updates_equal_a_fit_on_all_the_data(center):
    X, y = _data(60)
    inc = GaussianProcess(6.0, 1.3, 0.02, center_y=center).fit(X[:10], y[:10])
    inc.inverse_factor()  # from here on kept up to date by the updates
    for lo, hi in ((10, 16), (16, 16), (16, 40), (40, 60)):
        inc.update(X[lo:hi], y[lo:hi])
    full = GaussianProcess(6.0, 1.3, 0.02, center_y=center).fit(X, y)
    np.testing.assert_allclose(inc.L_, full.L_, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(inc.inverse_factor(), np.linalg.inv(full.L_), rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(inc.alpha_, full.alpha_, rtol=1e-9, atol=1e-12)
    Xs = np.random.default_rng(5).uniform(-25, 25, (30, 2))
    for a, b in zip(inc.predict(Xs, full_cov=True), full.predict(Xs, full_cov=True), strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-12)
    assert inc.y_scale_ == pytest.approx(full.y_scale_, rel=1e-15)
    # the O(n) LML from the model's factor is the LML recomputed from scratch
    assert inc.log_marginal_likelihood() == pytest.approx(full.log_marginal_likelihood(full.theta), rel=1e-10)
    assert full.log_marginal_likelihood() == pytest.approx(full.log_marginal_likelihood(full.theta), rel=1e-12)
    inc.lengthscale = 3.0  # θ changed behind the factor's back: the next update refits
    inc.update(X[:0], y[:0])
    ref = GaussianProcess(3.0, 1.3, 0.02, center_y=center).fit(X, y)
    np.testing.assert_allclose(inc.alpha_, ref.alpha_, rtol=1e-9, atol=1e-12)
    empty = GaussianProcess().update(X[:5], y[:5])  # the first update is a fit
    np.testing.assert_allclose(empty.alpha_, GaussianProcess().fit(X[:5], y[:5]).alpha_)


def test_lml_and_gradient_match_sklearn_and_finite_differences():
    X, y = _data(30, seed=2)
    gp = GaussianProcess(4.0, 0.7, 0.05, normalize_y=False).fit(X, y)
    sk = _sk(4.0, 0.7, 0.05).fit(X, y)
    lml, grad = gp.log_marginal_likelihood(gp.theta, eval_gradient=True)
    # sklearn's theta order for C * RBF + White is (log σ_f², log l, log σ_n²): the same as ours.
    lml_sk, grad_sk = sk.log_marginal_likelihood(gp.theta, eval_gradient=True)
    assert lml == pytest.approx(lml_sk, rel=1e-10)
    np.testing.assert_allclose(grad, grad_sk, rtol=1e-7)
    h = 1e-6
    fd = [(gp.log_marginal_likelihood(gp.theta + h * e) - gp.log_marginal_likelihood(gp.theta - h * e)) / (2 * h) for e in np.eye(3)]
    np.testing.assert_allclose(grad, fd, rtol=1e-5)


def test_the_optimisers_objective_matches_sklearn_over_many_thetas():
    """GaussianProcess._objective (LAPACK direct, trace identities) is what L-BFGS-B sees."""
    from stmcts.kernels import sq_dist

    X, y = _data(30, seed=2)
    gp = GaussianProcess(normalize_y=False).fit(X, y)
    sk = _sk(1.0, 1.0, 0.1).fit(X, y)
    D2 = sq_dist(X, X)
    rng = np.random.default_rng(7)
    for theta in np.log([1e-3, 0.5, 1e-6]) + rng.uniform(0, 1, (25, 3)) * np.log([1e6, 300.0, 1e7]):
        lml, grad, factor = gp._objective(theta, D2)
        lml_sk, grad_sk = sk.log_marginal_likelihood(theta, eval_gradient=True)
        K = _K(theta, X)
        tol = 1e-15 * np.linalg.cond(K) + 1e-13  # rounding grows with the conditioning (up to 4e8 here)
        assert lml == pytest.approx(lml_sk, rel=tol)
        np.testing.assert_allclose(grad, grad_sk, rtol=tol, atol=tol)
        L, alpha = factor
        np.testing.assert_allclose(L @ L.T, K, rtol=1e-12, atol=1e-12 * K.max())
        np.testing.assert_allclose(alpha, np.linalg.solve(K, y), rtol=100 * tol)
    assert gp._objective(theta, D2, keep_above=np.inf)[2] is None


def _K(theta, X):
    sf2, ell, sn2 = np.exp(theta)
    return sf2 * np.exp(-0.5 * ((X[:, None] - X[None]) ** 2).sum(-1) / ell**2) + sn2 * np.eye(len(X))


def test_optimum_is_a_local_optimum_of_sklearn_lml():
    X, y = _data(60, seed=3)
    gp = GaussianProcess(10.0, 1.0, 0.1, normalize_y=False)
    lml_before = GaussianProcess(10.0, 1.0, 0.1, normalize_y=False).fit(X, y).log_marginal_likelihood()
    gp.fit(X, y, optimize=True)
    assert gp.optimizer_ok_
    sk = _sk(1.0, 1.0, 1.0).fit(X, y)
    theta = gp.theta
    lml = sk.log_marginal_likelihood(theta)
    assert lml >= lml_before
    lo, hi = gp.bounds.log_array().T
    rng = np.random.default_rng(0)
    for _ in range(30):  # no nearby feasible point is better (to optimiser tolerance)
        cand = np.clip(theta + rng.normal(0, 0.02, 3), lo, hi)
        assert sk.log_marginal_likelihood(cand) <= lml + 1e-6
    # and it agrees with sklearn's own optimiser started from the same point
    k = ConstantKernel(1.0, (1e-3, 1e3)) * RBF(10.0, (0.5, 150.0)) + WhiteKernel(0.1, (1e-6, 10.0))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ref = GaussianProcessRegressor(k, alpha=0.0, n_restarts_optimizer=0).fit(X, y)
    assert lml >= ref.log_marginal_likelihood_value_ - 1e-4


def test_zero_variance_at_noise_free_training_points():
    X, y = _data(15)
    gp = GaussianProcess(5.0, 1.0, 1e-10, normalize_y=False).fit(X, y)
    mu, var = gp.predict(X)
    np.testing.assert_allclose(mu, y, atol=1e-4)
    assert np.all(var < 1e-6)


def test_scale_only_normalisation_keeps_zero_prior_mean():
    X, y = _data(20)
    y = y * 1e-3 + 5e-4  # all positive, like densities
    gp = GaussianProcess(3.0, 1.0, 0.01).fit(X, y)
    mu, var = gp.predict(np.array([[1e4, 1e4]]))
    assert mu[0] == pytest.approx(0.0, abs=1e-18)  # far from data: back to the prior mean 0
    assert var[0] == pytest.approx(gp.signal_var * gp.y_scale_**2, rel=1e-9)
    gpc = GaussianProcess(3.0, 1.0, 0.01, center_y=True).fit(X, y)
    assert gpc.predict(np.array([[1e4, 1e4]]))[0][0] == pytest.approx(np.mean(y), rel=1e-9)


@pytest.mark.parametrize(
    "X, y",
    [
        (np.zeros((0, 2)), np.zeros(0)),
        (np.array([[1.0, 2.0]]), np.array([3e-4])),
        (np.array([[1.0, 2.0]] * 5), np.full(5, 1e-3)),  # duplicates, constant y
        (np.random.default_rng(0).uniform(-5, 5, (10, 2)), np.full(10, 1e-20)),
        (np.random.default_rng(0).uniform(-5, 5, (10, 2)), np.zeros(10)),
    ],
)
@pytest.mark.parametrize("optimize", [False, True])
def test_degenerate_data_gives_finite_results(X, y, optimize):
    gp = GaussianProcess().fit(X, y, optimize=optimize)
    Xs = np.random.default_rng(2).uniform(-10, 10, (8, 2))
    mu, cov = gp.predict(Xs, full_cov=True)
    _, var = gp.predict(Xs)
    assert np.all(np.isfinite(mu)) and np.all(np.isfinite(cov)) and np.all(var >= 0)
    assert np.isfinite(gp.log_marginal_likelihood())
    if np.all(y == 0):
        np.testing.assert_array_equal(mu, 0.0)  # "predicts 0 before it has seen the hotspot"


@settings(max_examples=40, deadline=None)
@given(
    n=st.integers(0, 12),
    ell=st.floats(0.01, 1e3),
    sf2=st.floats(1e-6, 1e6),
    sn2=st.floats(1e-12, 1e2),
    scale=st.sampled_from([0.0, 1e-20, 1e-5, 1.0, 1e6]),
    dup=st.booleans(),
)
def test_never_nan_or_negative_variance(n, ell, sf2, sn2, scale, dup):
    rng = np.random.default_rng(n)
    X = rng.uniform(-10, 10, (n, 2))
    if dup and n > 1:
        X[1:] = X[0]
    y = scale * rng.standard_normal(n)
    gp = GaussianProcess(ell, sf2, sn2).fit(X, y)
    mu, cov = gp.predict(rng.uniform(-10, 10, (5, 2)), full_cov=True)
    assert np.all(np.isfinite(mu)) and np.all(np.isfinite(cov))
    assert np.all(np.diag(cov) >= 0)


def test_fantasised_conditioning_matches_sklearn_on_augmented_inputs():
    X, y = _data(12)
    G = np.random.default_rng(5).uniform(-20, 20, (6, 2))
    Xs = np.random.default_rng(6).uniform(-20, 20, (5, 2))
    gp = GaussianProcess(5.0, 1.0, 0.05, normalize_y=False).fit(X, y)
    got = gp.posterior_cov(Xs, given=G)
    # The posterior covariance never depends on y: fit sklearn on [X; G] with arbitrary targets.
    sk = _sk(5.0, 1.0, 0.05).fit(np.vstack([X, G]), np.concatenate([y, np.zeros(6)]))
    _, cov = sk.predict(Xs, return_cov=True)
    np.testing.assert_allclose(got, cov - 0.05 * np.eye(5), rtol=1e-7, atol=1e-12)


def test_failed_optimiser_keeps_previous_hyperparameters(monkeypatch):
    import scipy.optimize

    X, y = _data(20)
    gp = GaussianProcess(7.0, 2.0, 0.3, normalize_y=False)

    def boom(*a, **k):
        raise ValueError("optimiser exploded")

    monkeypatch.setattr(scipy.optimize, "minimize", boom)
    gp.fit(X, y, optimize=True)
    assert not gp.optimizer_ok_
    assert (gp.lengthscale, gp.signal_var, gp.noise_var) == pytest.approx((7.0, 2.0, 0.3))


def test_lower_times_is_the_product_with_a_lower_triangular_factor():
    """lower_times (BLAS trmm from TRIANGULAR_PRODUCT_MIN_N samples on) equals F @ B, also for
    a factor that is a view into a larger buffer (the long-memory models')."""
    from stmcts.factors import TRIANGULAR_PRODUCT_MIN_N, lower_times

    rng = np.random.default_rng(0)
    for n in (5, TRIANGULAR_PRODUCT_MIN_N + 44):
        F = np.tril(rng.standard_normal((n, n)))
        B = rng.standard_normal((n, 9))
        buf = np.zeros((n + 7, n + 7))
        buf[:n, :n] = F
        for f in (F, buf[:n, :n]):
            np.testing.assert_allclose(lower_times(f, B), F @ B, rtol=1e-12, atol=1e-12)


def test_lower_solve_and_the_factors_against_dense_inverses():
    """lower_solve (BLAS dtrsm on the factor where it lies) equals inv(L) @ B and inv(L).T @ B,
    for a factor that is a view into a larger buffer whose other entries are not zero, and for
    vectors; CholeskyFactor's products, rows and dense form equal those of inv(L) diag(w)."""
    from stmcts.factors import CholeskyFactor, InverseFactor, lower_solve

    rng = np.random.default_rng(1)
    n = 300
    A = rng.standard_normal((n, n))
    L = np.linalg.cholesky(A @ A.T / n + np.eye(n))
    buf = rng.standard_normal((n + 9, n + 5))  # garbage around and above the factor
    buf[:n, :n] = np.where(np.tri(n, dtype=bool), L, buf[:n, :n])
    view = buf[:n, :n]
    Linv = np.linalg.inv(L)
    B = rng.standard_normal((n, 7))
    for f in (L, view, np.asfortranarray(L)):  # the last through the fallback (no unit column stride)
        np.testing.assert_allclose(lower_solve(f, B), Linv @ B, rtol=1e-10, atol=1e-10)
        np.testing.assert_allclose(lower_solve(f, B, transpose=True), Linv.T @ B, rtol=1e-10, atol=1e-10)
        np.testing.assert_allclose(lower_solve(f, B[:, 0]), Linv @ B[:, 0], rtol=1e-10, atol=1e-10)
    w = rng.uniform(0.1, 1.0, n)
    F = Linv * w[None, :]
    for factor, dense in ((CholeskyFactor(view, w), F), (CholeskyFactor(view), Linv), (InverseFactor(F), F)):
        np.testing.assert_allclose(factor.times(B), dense @ B, rtol=1e-10, atol=1e-10)
        top = (dense @ B)[:200]
        np.testing.assert_allclose(factor.rows(200, B, top), (dense @ B)[200:], rtol=1e-10, atol=1e-10)
        np.testing.assert_allclose(factor.dense(), dense, rtol=1e-10, atol=1e-10)
    assert not np.array_equal(CholeskyFactor(view, w).signature(n), CholeskyFactor(view, 2 * w).signature(n))
    with pytest.raises(ValueError, match="do not match"):
        lower_solve(view, B[:-1])


def test_var_grid_far_from_the_data_is_the_prior_within_its_tolerance():
    """var_grid with a noise floor skips the points whose bound |k|²/σ_min² is below
    PRIOR_VARIANCE_TOL σ_f²: there it returns σ_f², elsewhere the same variance as without the
    skip; without it var_grid equals the dense inverse factor's variance at every point (the
    independent reference), with it within the tolerance of that, and some points are skipped."""
    from stmcts.factors import CholeskyFactor
    from stmcts.gp import PRIOR_VARIANCE_TOL, var_grid
    from stmcts.kernels import se_kernel

    rng = np.random.default_rng(2)
    X = rng.uniform(-70, -20, (300, 2))  # data in one corner of the grid
    noise = 0.01 * rng.uniform(1.0, 3.0, 300)  # at least 0.01 each
    K = se_kernel(X, X, 10.0, 1.0) + np.diag(noise)
    L = np.linalg.cholesky(K)
    w = rng.uniform(0.2, 1.0, 300)
    axis = np.linspace(-75, 75, 31)
    G = np.column_stack([np.tile(axis, axis.size), np.repeat(axis, axis.size)])  # the grid, x fastest
    for f, F in ((CholeskyFactor(L), np.linalg.inv(L)), (CholeskyFactor(L, w), np.linalg.inv(L) * w), (np.linalg.inv(L),) * 2):
        V = F @ se_kernel(X, G, 10.0, 1.0)  # the reference: the dense inverse factor, every point
        reference = np.maximum(1.0 - np.einsum("ij,ij->j", V, V), 0.0).reshape(axis.size, axis.size)
        full = var_grid(axis, X, f, 10.0, 1.0)
        np.testing.assert_allclose(full, reference, rtol=0, atol=1e-12)
        skip = var_grid(axis, X, f, 10.0, 1.0, noise_floor=0.01)
        assert np.abs(skip - full).max() <= PRIOR_VARIANCE_TOL
        assert np.abs(skip - reference).max() <= PRIOR_VARIANCE_TOL + 1e-12
        skipped = skip == 1.0
        assert skipped.sum() > (full == 1.0).sum() + 50 and skipped.mean() < 0.9  # it did skip
        np.testing.assert_allclose(skip[~skipped], full[~skipped], rtol=1e-12, atol=1e-15)

