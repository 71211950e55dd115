"""The Laplace approximation corrected by PSIS (bayesgran.inference.laplace) and the
``method = "laplace"`` choice of triaxial scenes."""

from dataclasses import replace

import numpy as np
import pymc as pm
import pytest
from pymc.exceptions import SamplingError
from scipy import special, stats
from scipy.optimize import minimize

from bayesgran.errors import SceneError
from bayesgran.inference.laplace import (PARETO_K_MAX, _newton, _t_log_density,
                                        laplace_covariance, laplace_psis, laplace_start)
from bayesgran.inference.sampler import SamplerSettings
from bayesgran.inference.triaxial import sample_triaxial

SETTINGS = SamplerSettings(draws=500, tune=100, chains=2, cores=1, random_seed=5,
                           progressbar=False, method="laplace")


def _normal_model():
    """mu ~ N(0, 10), 20 observations ~ N(mu, 1): the posterior is normal, with mean
    sum(y) / (n + 1/100) and sd 1 / sqrt(n + 1/100)."""
    y = np.random.default_rng(1).normal(3.0, 1.0, 20)
    with pm.Model(coords={"obs": range(20)}) as model:
        mu = pm.Normal("mu", 0.0, 10.0)
        pm.Deterministic("two_mu", 2 * mu)
        pm.Normal("y", mu, 1.0, observed=y, dims="obs")
    precision = y.size + 1 / 100
    return model, y.sum() / precision, 1 / np.sqrt(precision)


def test_a_normal_posterior_is_recovered_with_a_small_pareto_k():
    model, mean, sd = _normal_model()
    idata, info = laplace_psis(model, SETTINGS)
    assert info["pareto_k"] < 0.5 and info["importance_ess"] > 500
    mu = idata.posterior["mu"]
    assert mu.shape == (2, 500)
    assert float(mu.mean()) == pytest.approx(mean, abs=4 * sd / np.sqrt(500))
    assert float(mu.std()) == pytest.approx(sd, rel=0.15)
    np.testing.assert_allclose(idata.posterior["two_mu"], 2 * mu)
    assert idata.log_likelihood["y"].shape == (2, 500, 20)
    assert set(np.unique(idata.sample_stats["proposal"])) <= set(range(1000))


def _two_modes():
    """Half the mass at -3, half at +3: the Laplace normal sits on one of them."""
    with pm.Model() as model:
        pm.NormalMixture("x", w=[0.5, 0.5], mu=[-3.0, 3.0], sigma=[1.0, 1.0])
    return model


def test_a_missed_mode_gives_a_large_pareto_k_and_no_draws():
    """The weights' Pareto k is far above 0.7 (2.0 measured; a Cauchy posterior gave
    0.65 from 1000 proposals, whose tails they do not reach), and no draws are
    returned."""
    idata, info = laplace_psis(_two_modes(), SETTINGS)
    assert idata is None and info["pareto_k"] > PARETO_K_MAX


def test_sample_triaxial_falls_back_to_nuts_where_k_is_large():
    idata = sample_triaxial(_two_modes(), SETTINGS)
    attrs = idata.sample_stats.attrs
    assert "diverging" in idata.sample_stats            # NUTS ran
    assert attrs["method"].startswith("nuts (pymc): the Laplace approximation's Pareto k")
    assert attrs["pareto_k"] > PARETO_K_MAX


def test_sample_triaxial_keeps_a_good_laplace_result():
    model, mean, _ = _normal_model()
    idata = sample_triaxial(model, SETTINGS)
    assert idata.sample_stats.attrs["method"] == "laplace + psis"
    assert "diverging" not in idata.sample_stats
    assert idata.sample_stats.attrs["start_seconds"] >= 0


def test_sample_triaxial_refuses_other_methods():
    model, _, _ = _normal_model()
    smc = SamplerSettings(draws=10, tune=10, chains=1, method="smc")
    with pytest.raises(SceneError, match="method must be one of"):
        sample_triaxial(model, smc)


def test_other_kinds_refuse_the_laplace_method():
    model, _, _ = _normal_model()
    with pytest.raises(ValueError, match="runs triaxial models"):
        SETTINGS.sample(model)


def test_sample_triaxial_stops_where_k_is_large_and_fallback_is_none():
    with pytest.raises(SamplingError, match=r"Pareto k \d\.\d\d > 0.7 .*fallback = \"none\""):
        sample_triaxial(_two_modes(), replace(SETTINGS, fallback="none"))


def test_newton_steps_reach_the_minimum_from_far_away():
    """f(x) = sum cosh(x - c) + (x0 - x1)^2 / 2, minimum where sinh(x - c) + (x0 - x1)
    (1, -1) = 0; from x = 0, 3 logp units and more above it."""
    c = np.array([1.5, -0.5])

    def objective(x):
        d = x[0] - x[1]
        return (float(np.sum(np.cosh(x - c)) + 0.5 * d * d),
                np.sinh(x - c) + d * np.array([1.0, -1.0]))

    x, hess, info = _newton(objective, np.zeros(2))
    best = minimize(objective, np.zeros(2), jac=True, method="BFGS", options={"gtol": 1e-12})
    assert objective(x)[0] - best.fun < 1e-8      # the Newton decrement's promise
    np.testing.assert_allclose(x, best.x, atol=1e-4)
    np.testing.assert_allclose(hess, np.diag(np.cosh(x - c)) + [[1, -1], [-1, 1]], rtol=1e-6)
    assert info["newton_steps"] >= 3 and info["map_gain"] > 0.5
    assert info["hessian_evaluations"] == 2 * 2 * (info["newton_steps"] + 1)


def test_laplace_start_finds_the_beta_posterior_mode_and_curvature():
    """p ~ Beta(2, 5), 37 of 120 retained: the posterior Beta(a, b), a = 39, b = 88, in
    PyMC's logit space has its mode at log(a / b) and curvature (a + b) p (1 - p)."""
    a, b = 37 + 2.0, 120 - 37 + 5.0
    with pm.Model() as model:
        p = pm.Beta("p", 2.0, 5.0)
        pm.Binomial("k", n=120, p=p, observed=37)
    _, mode, cov, info = laplace_start(model, chains=2, seed=3, n_starts=4)
    p_mode = a / (a + b)
    assert mode[0] == pytest.approx(np.log(a / b), abs=1e-7)
    assert cov[0, 0] == pytest.approx(1 / ((a + b) * p_mode * (1 - p_mode)), rel=1e-5)
    assert info["newton_decrement"] < 1e-8


def test_the_t_proposal_density_is_scipys_and_takes_stiff_scales():
    rng = np.random.default_rng(2)
    a = rng.normal(size=(3, 3))
    cov = a @ a.T + 0.5 * np.eye(3)
    chol = np.linalg.cholesky(cov)
    delta = rng.standard_normal((50, 3)) * 3
    centre = np.array([1.0, -2.0, 0.5])
    ref = stats.multivariate_t(centre, cov, df=7).logpdf(centre + delta @ chol.T)
    np.testing.assert_allclose(_t_log_density(delta, chol, 7), ref, rtol=1e-12)
    # curvatures 1, 1e6 and 1e12 (clipped to 1e10): sds 1, 1e-3 and 1e-5, which SciPy
    # calls singular; the density of a diagonal scale in closed form
    stiff = np.linalg.cholesky(laplace_covariance(np.diag([1.0, 1e6, 1e12]))[0])
    d2 = np.sum(delta ** 2, axis=1)
    exact = (special.gammaln(5.0) - special.gammaln(3.5) - 1.5 * np.log(7 * np.pi)
             - np.log(1e-3 * 1e-5) - 5.0 * np.log1p(d2 / 7))
    np.testing.assert_allclose(_t_log_density(delta, stiff, 7), exact, rtol=1e-12)
    with pytest.raises(np.linalg.LinAlgError):
        stats.multivariate_t(np.zeros(3), stiff @ stiff.T, df=7)
