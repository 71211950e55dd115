"""EIG estimators against the closed form of a linear-Gaussian model: the Laplace
(Fisher) estimator exactly, nested Monte Carlo converging to it as its inner sample grows."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats
from scipy.special import logsumexp

from bayesgran.design.eig import (laplace_eig, laplace_is_eig, linear_gaussian_eig,
                                  nested_mc_eig, nested_mc_eig_gaussian)

A = np.array([[1.0, 0.5], [0.2, -1.0], [2.0, 0.3]])
SD = np.array([0.5, 0.8, 1.5])
MEAN = np.array([0.3, -0.2])
COV = np.array([[0.6, 0.25], [0.25, 0.4]])


def _fisher(n_draws=7):
    f = A.T @ np.diag(SD ** -2) @ A  # J' D^-1 J: the same at every draw of a linear model
    return np.broadcast_to(f, (n_draws, 2, 2))


def test_closed_form_by_hand_for_one_observation_of_one_parameter():
    """y = theta + e: EIG = 1/2 log(1 + s0^2 / s^2)."""
    assert linear_gaussian_eig([[1.0]], 0.5, np.array([[2.0]])) == pytest.approx(
        0.5 * np.log(1 + 2.0 / 0.25), rel=1e-12)


@pytest.mark.parametrize("target", [None, [0], [1], np.array([1.0, -2.0])],
                         ids=["all", "first", "second", "prediction"])
def test_laplace_eig_is_exact_for_a_linear_gaussian_model(target):
    got = laplace_eig(_fisher(), COV, target)
    assert got.eig == pytest.approx(linear_gaussian_eig(A, SD, COV, target), rel=1e-12)
    assert got.se == pytest.approx(0.0, abs=1e-12)  # the same information at every draw


def test_subset_eig_does_not_exceed_the_eig_about_all():
    every = linear_gaussian_eig(A, SD, COV)
    assert linear_gaussian_eig(A, SD, COV, [0]) < every
    assert linear_gaussian_eig(A, SD, COV, [1]) < every


def _nmc(n_inner, seed=4, n_outer=3000):
    rng = np.random.default_rng(0)
    draws = rng.multivariate_normal(MEAN, COV, size=40000)

    def simulate(theta, rng):
        return A @ theta + SD * rng.standard_normal(SD.size)

    def log_likelihood(y, thetas):
        return stats.norm.logpdf(y, thetas @ A.T, SD).sum(axis=1)

    return nested_mc_eig(draws, simulate, log_likelihood, n_outer, n_inner,
                         np.random.default_rng(seed))


def test_nested_monte_carlo_converges_to_the_closed_form():
    """Its O(1/M) upward bias shrinks with M (common random numbers), and at M = 2000
    the estimate is within 3 se (plus 1 % for the remaining bias) of the closed form."""
    exact = linear_gaussian_eig(A, SD, COV)
    runs = {m: _nmc(m) for m in (5, 50, 2000)}
    bias = {m: r.eig - exact for m, r in runs.items()}
    # measured: bias 0.66 (se 0.05) at M = 5, 0.067 (0.023) at 50, 0.019 (0.019) at 2000
    assert bias[5] > bias[50] + 0.3 and bias[50] > -3 * runs[50].se
    assert abs(bias[2000]) < 3 * runs[2000].se + 0.01 * exact
    assert 0 < runs[2000].se < 0.05 * exact


def test_nested_monte_carlo_of_precomputed_simulations_converges_to_the_closed_form():
    """The form the triaxial designs use: one simulation per belief draw, reused."""
    rng = np.random.default_rng(0)
    draws = rng.multivariate_normal(MEAN, COV, size=20000)
    mean, sd = draws @ A.T, np.broadcast_to(SD, (len(draws), SD.size))
    exact = linear_gaussian_eig(A, SD, COV)
    got = nested_mc_eig_gaussian(mean, sd, 3000, 2000, np.random.default_rng(1))
    assert abs(got.eig - exact) < 3 * got.se + 0.01 * exact
    few = nested_mc_eig_gaussian(mean, sd, 3000, 5, np.random.default_rng(1))
    assert few.eig > exact + 0.3  # the O(1/M) upward bias


@pytest.mark.parametrize("target", [None, [1], np.array([1.0, -2.0])],
                         ids=["all", "second", "prediction"])
def test_laplace_eig_stays_exact_for_a_test_far_more_informative_than_the_belief(target):
    """Noise sds 1e-6: the Fisher information is 1e12 times the belief's precision (the
    closed form itself loses ~6 digits there to cancellation in det(A S A' + D))."""
    tiny = SD * 1e-6
    f = np.broadcast_to(A.T @ np.diag(tiny ** -2) @ A, (3, 2, 2))
    got = laplace_eig(f, COV, target).eig
    assert np.isfinite(got) and got > 13.0
    assert got == pytest.approx(linear_gaussian_eig(A, tiny, COV, target), rel=1e-5)


@pytest.mark.parametrize("target", [[0], [1], np.array([1.0, -2.0])],
                         ids=["theta0", "theta1", "prediction"])
def test_nested_estimate_about_a_target_converges_to_the_closed_form(target):
    """The importance-weighted contraction of a target (a parameter, or a prediction
    g = b' theta) against the closed form I(g; y), both nested forms. What is left of its
    bias after the weights correction is upward: measured with the reuse form, theta0
    0.817 / 0.788 / 0.788 +- 0.001 at M = 5 / 50 / 2000 against 0.787 exact, theta1
    0.458 at M = 50 against 0.433, the prediction 0.398 / 0.208 / 0.180 against 0.177
    (without the correction theta0 1.503 / 0.847 / 0.790, the prediction 1.084 / 0.266
    / 0.182)."""
    exact = linear_gaussian_eig(A, SD, COV, target)
    rng = np.random.default_rng(0)
    draws = rng.multivariate_normal(MEAN, COV, size=20000)
    values = (draws[:, target] if np.asarray(target).dtype.kind in "iu"
              else draws @ np.asarray(target))
    mean, sd = draws @ A.T, np.broadcast_to(SD, (len(draws), SD.size))

    def simulate(theta, rng):
        return A @ theta + SD * rng.standard_normal(SD.size)

    def log_likelihood(y, thetas):
        return stats.norm.logpdf(y, thetas @ A.T, SD).sum(axis=1)

    generic = nested_mc_eig(draws, simulate, log_likelihood, 2000, 2000,
                            np.random.default_rng(3), target=values).target
    reuse = nested_mc_eig_gaussian(mean, sd, 2000, 2000, np.random.default_rng(1),
                                   target=values).target
    few = nested_mc_eig_gaussian(mean, sd, 2000, 5, np.random.default_rng(1),
                                 target=values).target
    mid = nested_mc_eig_gaussian(mean, sd, 2000, 50, np.random.default_rng(1),
                                 target=values).target
    # at M = 50 the corrected bias is 0.001-0.031 (uncorrected: 0.06-0.09)
    assert mid.eig - exact < 0.035 + 3 * mid.se
    for got in (generic, reuse):
        assert abs(got.eig - exact) < 3 * got.se + 0.02 * exact, (got, exact)
    assert few.eig - exact > abs(reuse.eig - exact) + 0.01
    assert nested_mc_eig_gaussian(mean, sd, 50, 50, np.random.default_rng(1)).target is None


def test_laplace_importance_sampling_holds_where_plain_nested_monte_carlo_fails():
    """Ten parameters, a test that teaches 44 nats: drawn from the belief, no inner draw
    of 2000 comes near an outcome's posterior (inner ESS 1, estimate several times the
    closed form); with Laplace importance sampling the inner ESS is about half of M and
    the estimate holds the closed form, about all parameters and about a prediction."""
    rng = np.random.default_rng(5)
    p, n = 10, 40
    a, sd = rng.standard_normal((n, p)), np.full(n, 0.05)
    half = rng.standard_normal((p, p)) * 0.3
    cov, b = half @ half.T + 0.1 * np.eye(p), rng.standard_normal(p)

    def curves(thetas):
        return thetas @ a.T, np.broadcast_to(sd, (len(thetas), n)), thetas @ b

    got = laplace_is_eig(np.zeros(p), cov, curves,
                         lambda thetas: np.broadcast_to(a, (len(thetas), n, p)), 300, 100,
                         np.random.default_rng(1))
    # measured: 44.45 +- 0.18 (ESS 51 of 100) and 4.528 +- 0.024 against 44.35 and 4.525
    assert abs(got.eig - linear_gaussian_eig(a, sd, cov)) < 3 * got.se
    assert abs(got.target.eig - linear_gaussian_eig(a, sd, cov, b)) < 3 * got.target.se
    assert got.inner_ess > 30 and got.n == 300
    draws = rng.multivariate_normal(np.zeros(p), cov, size=2000)
    plain = nested_mc_eig_gaussian(draws @ a.T, np.broadcast_to(sd, (2000, n)), 100, 2000,
                                   np.random.default_rng(1))
    assert plain.inner_ess < 2 and plain.eig > 2 * linear_gaussian_eig(a, sd, cov)


# a nonlinear test (an exponential curve at three points) and a skewed prediction
NL_MEAN, NL_COV = np.array([0.0, 0.3]), np.array([[0.25, -0.05], [-0.05, 0.15]])
NL_X, NL_SD, NL_B = np.array([0.0, 0.5, 1.0]), np.array([0.15, 0.15, 0.15]), np.array([1, 2])


def _nl_curve(thetas):
    return np.exp(thetas[:, :1] + thetas[:, 1:] * NL_X)


def _nl_jacobian(thetas):
    y = _nl_curve(thetas)
    return np.stack([y, y * NL_X], axis=-1)


def _nl_quadrature(n_outer, rng, half_width=7.0, nodes=41):
    """EIG about all parameters and about g = exp(b' theta) by quadrature: per outcome, a
    grid of nodes^2 points over +- half_width sds of the linearised posterior (converged:
    2.7824 and 1.6943 at 41 nodes, 2.7823 and 1.6942 at 161 out to 16 sds, 4000
    outcomes); C_before of the lognormal g in closed form."""
    prior = stats.multivariate_normal(NL_MEAN, NL_COV)
    s2, mu = NL_B @ NL_COV @ NL_B, NL_B @ NL_MEAN
    log_var_before = np.log(np.expm1(s2)) + 2 * mu + s2
    u = np.linspace(-half_width, half_width, nodes)
    grid = np.stack(np.meshgrid(u, u), -1).reshape(-1, 2)
    every, target = [], []
    for theta in prior.rvs(n_outer, random_state=rng):
        y0 = _nl_curve(theta[None])[0]
        y = y0 + NL_SD * rng.standard_normal(y0.size)
        white = _nl_jacobian(theta[None])[0] / NL_SD[:, None]
        lam, vec = np.linalg.eigh(np.linalg.inv(np.linalg.inv(NL_COV) + white.T @ white))
        points = theta + (grid * np.sqrt(lam)) @ vec.T
        log_f = (stats.norm.logpdf(y, _nl_curve(points), NL_SD).sum(axis=1)
                 + prior.logpdf(points))
        log_cell = np.log((u[1] - u[0]) ** 2 * np.sqrt(lam.prod()))
        every.append(stats.norm.logpdf(y, y0, NL_SD).sum() - logsumexp(log_f) - log_cell)
        w = np.exp(log_f - log_f.max())
        g = np.exp(points @ NL_B)
        after = w @ (g - w @ g / w.sum()) ** 2 / w.sum()
        target.append(0.5 * (log_var_before - np.log(after)))
    return [(np.mean(v), np.std(v, ddof=1) / np.sqrt(len(v))) for v in (every, target)]


def test_laplace_importance_sampling_agrees_with_quadrature_on_a_nonlinear_test():
    """Where the Laplace estimator's linearisation misses much (about the prediction 1.22
    against 1.69 by quadrature), the importance-sampling reference holds the quadrature
    (measured at 4000 outcomes: 2.826 +- 0.026 against 2.782 +- 0.025, and 1.673 +- 0.016
    against 1.694 +- 0.007)."""
    (every, every_se), (target, target_se) = _nl_quadrature(2000, np.random.default_rng(7))

    def curves(thetas):
        return (_nl_curve(thetas), np.broadcast_to(NL_SD, (len(thetas), NL_X.size)),
                np.exp(thetas @ NL_B))

    got = laplace_is_eig(NL_MEAN, NL_COV, curves, _nl_jacobian, 2000, 100,
                         np.random.default_rng(8), n_before=20000)
    assert abs(got.eig - every) < 3 * np.hypot(got.se, every_se)
    assert abs(got.target.eig - target) < 3 * np.hypot(got.target.se, target_se)
    assert got.inner_ess > 50
    draws = np.random.default_rng(0).multivariate_normal(NL_MEAN, NL_COV, 1000)
    white = _nl_jacobian(draws) / NL_SD[:, None]
    fisher = np.einsum("sni,snj->sij", white, white)
    gradient = np.exp(draws @ NL_B)[:, None] * NL_B
    assert target - laplace_eig(fisher, NL_COV, gradient).eig > 0.3
