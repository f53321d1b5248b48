"""Correlated displacement errors (stmcts.models.displacement) against independent references: a
Monte Carlo of the forecast's own errors displacing the samples, whose predictor's mean squared
error must be the variance the model claims; the expected kernel against Gauss–Hermite
quadrature; the plain SE kernel at zero error; the bias model's closed form."""

import numpy as np
import pytest

from stmcts.components import ConfigError
from stmcts.factors import lower_solve
from stmcts.gp import GaussianProcess
from stmcts.kernels import se_kernel
from stmcts.models.displacement import age_table, error_correlation, expected_se
from stmcts.models.protocol import ModelContext
from stmcts.models.transport import TransportModel, position_variance_steps
from stmcts.world.currents import RotatingUniformCurrent
from stmcts.world.forecast import ForecastCurrent
from stmcts.world.grid import Grid

ELL, SF2, SN2 = 10.0, 1.0, 0.01
GRID = Grid(-75.0, 75.0, 1.0)


def transects(steps):
    """One transect of 21 samples, 0.5 m apart, per step in `steps`: (X (m, 2), t) pairs."""
    s = np.linspace(0.0, 10.0, 21)
    return [(np.column_stack([-10.0 + s + 3.0 * k, -40.0 + 2.0 * k + 0.0 * s]), t) for k, t in enumerate(steps)]


def fitted(displacement, forecast, data, now, memory=30):
    model = TransportModel(memory=memory, displacement=displacement)
    model.reset(ModelContext(lambda: GaussianProcess(ELL, SF2, SN2, normalize_y=False), False, GRID, forecast, 1e-5, 5))
    for X, t in data:
        model.observe(X, np.zeros(X.shape[0]), t)
    return model, model.at(now)


def carried_paths(forecast, data, now):
    """Each sample's positions p_ik at the start of steps k = t_i..now−1, as the model carried
    them with `forecast`: a list over steps k of (indices of the samples carried, positions)."""
    X = np.vstack([d[0] for d in data])
    t0 = np.concatenate([np.full(d[0].shape[0], d[1]) for d in data])
    out, P = [], X.copy()
    for k in range(int(t0.min()), now):
        on = t0 <= k
        out.append((k, np.flatnonzero(on), P[on].copy()))
        P[on] = P[on] + forecast(k, P[on])
    return out, P


def weights(post, Xq, correlated):
    """W (n, q): the model's posterior mean at Xq is Wᵀ y (normalize_y off)."""
    if correlated:
        return post.mean_weights(Xq)
    L = post.factor().L
    return lower_solve(L, lower_solve(L, se_kernel(post.X_, Xq, ELL, SF2)), transpose=True)


def field_errors(paths, n, std, rho, L, trials, rng):
    """(trials, n, 2) displacement errors ε_i = Σ_k e_k(p_ik) of the ``field`` model drawn exactly
    from its law, Cov(e_k(p), e_m(p')) = σ² ρ^|k−m| exp(−|p − p'|²/2L²) per component, at the
    path points (an independent re-implementation: ForecastCurrent draws the field on the whole
    grid, a second a trial here, and interpolates it)."""
    k = np.concatenate([np.full(idx.size, kk) for kk, idx, _ in paths])
    i = np.concatenate([idx for _, idx, _ in paths])
    P = np.vstack([pp for _, _, pp in paths])
    d2 = ((P[:, None, :] - P[None, :, :]) ** 2).sum(-1)
    C = std**2 * rho ** np.abs(k[:, None] - k[None, :]) * np.exp(-0.5 * d2 / L**2)
    lam, U = np.linalg.eigh(C)
    A = U * np.sqrt(np.maximum(lam, 0.0))
    e = np.einsum("pq,tqc->tpc", A, rng.standard_normal((trials, k.size, 2)))
    eps = np.zeros((trials, n, 2))
    np.add.at(eps, (slice(None), i), e)
    return eps


def monte_carlo(error, std, rho, displacement, trials, steps=(0, 3, 6), now=9, seed=0, spacing=2.5):
    """(claimed mean latent variance at the query points, its Monte Carlo MSE, the MSE's standard
    error): the forecast's own errors (ForecastCurrent, a new stream per trial; for ``field`` its
    law at the path points, :func:`field_errors`) along the paths the model carried its samples on
    displace the true positions, x_i = x̂_i − ε_i; f is a draw of the GP prior there and at the
    query points, y = f(x) + noise."""
    truth = RotatingUniformCurrent()
    grid = Grid(-75.0, 75.0, spacing)  # the forecast's: its cells, for ``cell``

    def make(s):
        return ForecastCurrent(truth, grid, np.random.SeedSequence([seed, s]), std, error, 30.0, rho)

    data = transects(steps)
    carrier = make(10**6)
    model, post = fitted(displacement, carrier, data, now)
    paths, Xhat = carried_paths(carrier, data, now)
    assert np.allclose(Xhat, post.X_)
    centre = Xhat[-21:].mean(axis=0)
    Xq = centre + np.array([[0.0, 0.0], [4.0, 0.0], [-6.0, 2.0], [0.0, -5.0], [8.0, 3.0]])
    claimed = post.predict(Xq)[1]
    W = weights(post, Xq, displacement == "correlated")
    rng = np.random.default_rng([seed, 1])
    n = Xhat.shape[0]
    err = np.empty(trials)
    exact = field_errors(paths, n, std, rho, 30.0, trials, rng) if error == "field" else None
    for j in range(trials):
        if exact is not None:
            eps = exact[j]
        else:
            fc = make(j)
            eps = np.zeros((n, 2))
            for k, idx, P in paths:
                eps[idx] += fc(k, P) - truth(k, P)
        Z = np.vstack([Xhat - eps, Xq])
        K = se_kernel(Z, Z, ELL, SF2) + 1e-10 * np.eye(Z.shape[0])
        f = np.linalg.cholesky(K) @ rng.standard_normal(Z.shape[0])
        y = f[:n] + np.sqrt(SN2) * rng.standard_normal(n)
        err[j] = np.mean((f[n:] - W.T @ y) ** 2)
    return float(claimed.mean()), float(err.mean()), float(err.std(ddof=1) / np.sqrt(trials))


#: (error, noise_std, ρ): each error model, where the shared error matters
SETTINGS = [("bias", 1.0, 0.9), ("field", 2.0, 0.9), ("cell", 2.0, 0.0)]


@pytest.mark.parametrize("error, std, rho", SETTINGS)
def test_correlated_claims_the_mean_squared_error_of_its_predictor(error, std, rho):
    """Three transects of different ages: the variance the model claims is its predictor's MSE
    over the forecast's errors, within 4 Monte Carlo standard errors; the age noise's claim is
    far below it (it takes the shared errors for independent ones)."""
    claimed, mse, se = monte_carlo(error, std, rho, "correlated", 600)
    assert abs(mse - claimed) < 4 * se, (claimed, mse, se)
    claimed_ind, mse_ind, se_ind = monte_carlo(error, std, rho, "independent", 600)
    assert mse_ind - claimed_ind > 8 * se_ind, (claimed_ind, mse_ind, se_ind)


def test_one_transect_sharing_one_error():
    """The motivating case: one transect, carried 6 steps by a forecast with one error a step
    (``bias``, independent steps): every sample is off by the same vector. The age noise claims
    less than half the MSE; the expected kernel claims the MSE."""
    claimed_ind, mse_ind, _ = monte_carlo("bias", 2.0, 0.0, "independent", 600, steps=(0,), now=6)
    assert mse_ind > 2.0 * claimed_ind
    claimed, mse, se = monte_carlo("bias", 2.0, 0.0, "correlated", 600, steps=(0,), now=6)
    assert abs(mse - claimed) < 4 * se, (claimed, mse, se)


@pytest.mark.parametrize("s2i, s2j, c", [(0.0, 0.0, 0.0), (4.0, 9.0, 0.0), (25.0, 16.0, 15.0), (30.0, 30.0, 30.0)])
def test_expected_kernel_against_gauss_hermite(s2i, s2j, c):
    """E[σ_f² exp(−|x̂_i + ε_i − x̂_j − ε_j|²/2l²)] by Gauss–Hermite quadrature over the 2-D
    difference δ = ε_i − ε_j ~ N(0, (s_i² + s_j² − 2c) I), and by Monte Carlo over (ε_i, ε_j)
    drawn jointly, against the closed form."""
    d = np.array([6.0, -3.0])
    v = s2i + s2j - 2 * c
    z, w = np.polynomial.hermite_e.hermegauss(60)  # probabilists': weight exp(−z²/2)
    w = w / w.sum()
    dx = d[0] + np.sqrt(v) * z[:, None]
    dy = d[1] + np.sqrt(v) * z[None, :]
    quad = float(np.sum(w[:, None] * w[None, :] * SF2 * np.exp(-0.5 * (dx**2 + dy**2) / ELL**2)))
    closed = float(expected_se(np.sum(d**2), v, ELL, SF2))
    assert closed == pytest.approx(quad, rel=1e-10, abs=1e-14)
    rng = np.random.default_rng(1)
    cov = np.array([[s2i, c], [c, s2j]])
    E = rng.multivariate_normal(np.zeros(2), cov + 1e-12 * np.eye(2), size=(200_000, 2))  # (m, component, sample)
    delta = E[:, :, 0] - E[:, :, 1]
    mc = SF2 * np.exp(-0.5 * np.sum((d + delta) ** 2, axis=1) / ELL**2)
    assert closed == pytest.approx(mc.mean(), abs=5 * mc.std() / np.sqrt(mc.size) + 1e-12)


def test_zero_error_is_the_plain_se_kernel():
    X = np.random.default_rng(0).uniform(-20, 20, (7, 2))
    d2 = ((X[:, None] - X[None]) ** 2).sum(-1)
    assert np.allclose(expected_se(d2, 0.0, ELL, SF2), se_kernel(X, X, ELL, SF2), rtol=0, atol=1e-15)


@pytest.mark.parametrize("error", ["bias", "field", "cell"])
def test_perfect_forecast_leaves_the_plain_gp(error):
    fc = ForecastCurrent(RotatingUniformCurrent(), GRID, np.random.SeedSequence(0), 0.0, error, 30.0, 0.5)
    data = transects((0, 2, 3))
    _, plain = fitted("independent", fc, data, 5)
    model, post = fitted("correlated", fc, data, 5)
    Xq = np.random.default_rng(1).uniform(-60, 60, (9, 2))
    for a, b in zip(plain.predict(Xq, full_cov=True), post.predict(Xq, full_cov=True)):
        assert np.allclose(a, b, rtol=0, atol=1e-12)
    ax = Grid(-75, 75, 5.0).axis
    assert np.allclose(plain.predict_mean_grid(ax), post.predict_mean_grid(ax), rtol=0, atol=1e-12)
    assert np.allclose(plain.predict_var_grid(ax), post.predict_var_grid(ax), rtol=0, atol=1e-12)


@pytest.mark.parametrize("rho", [0.0, 0.5, 0.9])
def test_bias_table_closed_form(rho):
    """T(a, b) of ``bias`` (r = 1): S(min) + ρ (1 − ρ^a)(1 − ρ^(b−a)) / (1 − ρ)², T(a, a) the age
    noise's S(a)."""
    T = age_table(np.random.default_rng(0).normal(0, 40, (12, 2)), rho, error_correlation("bias", 30.0, 1.0))
    for a in range(13):
        assert T[a, a] == pytest.approx(float(position_variance_steps(np.array([a]), "bias", rho)[0]), rel=1e-12)
        for b in range(a, 13):
            extra = rho * (1 - rho**a) * (1 - rho ** (b - a)) / (1 - rho) ** 2
            assert T[a, b] == pytest.approx(T[a, a] + extra, rel=1e-12) and T[b, a] == T[a, b]


@pytest.mark.parametrize("error", ["bias", "field", "cell"])
def test_grown_factor_and_grid_methods_agree_with_direct_ones(error):
    """Growing the factor by an action's fresh samples gives the factor of K̃ built anew; the grid
    methods give the pointwise ones; the look-ahead moves the data and keeps the blur."""
    fc = ForecastCurrent(RotatingUniformCurrent(), Grid(-75, 75, 2.5), np.random.SeedSequence(4), 1.5, error, 30.0, 0.7)
    data = transects((0, 1, 3, 4))
    model, post = fitted("correlated", fc, data[:3], 4)  # factor current at step 4
    model.observe(data[3][0], np.zeros(21), 4)
    grown = model.at(4)
    fresh = TransportModel(memory=30, displacement="correlated")
    fresh.reset(model.ctx)
    for X, t in data:
        fresh.observe(X, np.zeros(X.shape[0]), t)
    fresh.s.invalidate()
    fresh._post = None
    rebuilt = fresh.at(4)
    assert np.allclose(grown.L_, rebuilt.L_, rtol=0, atol=1e-10)
    ax = Grid(-75, 75, 3.0).axis
    P = np.column_stack([ax[[3, 20, 30]], ax[[10, 25, 40]]])
    assert np.allclose(grown.predict_mean_grid(ax)[[10, 25, 40], [3, 20, 30]], grown.predict_mean(P), atol=1e-12)
    assert np.allclose(grown.predict_var_grid(ax)[[10, 25, 40], [3, 20, 30]], grown.predict(P)[1], atol=1e-12)
    ahead = model.ahead(4, 2.0)
    assert np.array_equal(ahead.blur_, grown.blur_) and not np.allclose(ahead.X_, grown.X_)


def test_displacement_is_checked():
    with pytest.raises(ConfigError):
        TransportModel(displacement="shared")


def test_the_searchs_factor_gives_the_blurred_cross_covariance():
    """BlurredFactor.times(k(X, Z)) is L⁻¹ k̃(X, Z); its rows agree with times; dense() is a valid
    GP's (explained variance within the prior), as is the anchors' compression."""
    from stmcts.rewards import compress

    fc = ForecastCurrent(RotatingUniformCurrent(), Grid(-75, 75, 2.5), np.random.SeedSequence(4), 2.0, "bias", 30.0, 0.9)
    _, post = fitted("correlated", fc, transects((0, 2, 4, 6)), 8)
    Z = np.random.default_rng(2).uniform(-40, 0, (30, 2))
    F = post.factor()
    B = se_kernel(post.X_, Z, ELL, SF2)
    assert np.allclose(F.times(B), lower_solve(post.L_, post.cross(Z)), rtol=0, atol=1e-12)
    top = F.times(B)[:40]
    assert np.allclose(F.rows(40, B, top), F.times(B)[40:], rtol=0, atol=1e-10)
    V = F.dense() @ B
    assert np.all(np.einsum("ij,ij->j", V, V) <= SF2 + 1e-12)
    Zc, R = compress(post, Z.mean(axis=0))
    W = R @ se_kernel(Zc, Z, ELL, SF2)
    exact = np.einsum("ij,ij->j", F.times(B), F.times(B))
    assert np.allclose(np.einsum("ij,ij->j", W, W), exact, atol=1e-4)
