"""Sampler choice of a calibration (issue 6): PyMC NUTS, a JAX NUTS, and sequential Monte
Carlo with its log marginal likelihood, checked against closed forms."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import special, stats

from bayesgran._arviz import az
from bayesgran.inference.sampler import ReusableNuts, SamplerSettings, smc_sample_stats
from bayesgran.inference.store import read_netcdf, write_netcdf

Y = np.array([2.1, 3.3, 2.8, 3.9, 2.5])  # observations, sd 1 known
PRIOR_SD = 2.0                          # mu ~ Normal(0, PRIOR_SD)
K, N, A, B = 37, 120, 2.0, 5.0          # k retained of n mass units, p ~ Beta(A, B)


def _normal_model():
    import pymc as pm

    with pm.Model() as model:
        mu = pm.Normal("mu", 0.0, PRIOR_SD)
        pm.Normal("y", mu, 1.0, observed=Y)
    return model


def _normal_evidence() -> float:
    """log p(y) of the conjugate normal model: y ~ N(0, I + PRIOR_SD^2 11^T)."""
    cov = np.eye(Y.size) + PRIOR_SD**2 * np.ones((Y.size, Y.size))
    return float(stats.multivariate_normal(np.zeros(Y.size), cov).logpdf(Y))


def _binomial_model():
    import pymc as pm

    with pm.Model() as model:
        p = pm.Beta("p", A, B)
        pm.Binomial("k", n=N, p=p, observed=K)
    return model


def _binomial_evidence() -> float:
    """log p(k) of the beta-binomial: C(n, k) B(k + A, n - k + B) / B(A, B)."""
    return float(math.log(math.comb(N, K)) + special.betaln(K + A, N - K + B)
                 - special.betaln(A, B))


SMC = SamplerSettings(method="smc", draws=1000, chains=2, cores=1, random_seed=11,
                      progressbar=False)


@pytest.mark.slow
@pytest.mark.parametrize("model, evidence", [(_normal_model, _normal_evidence),
                                             (_binomial_model, _binomial_evidence)],
                         ids=["conjugate normal", "beta-binomial"])
def test_smc_log_marginal_likelihood_matches_the_closed_form(model, evidence):
    idata = SMC.sample(model())
    lml = idata.sample_stats["log_marginal_likelihood"]
    assert lml.dims == ("chain",) and lml.size == 2
    exact = evidence()
    assert np.all(np.abs(lml.values - exact) < 0.15), (lml.values, exact)
    attrs = idata.posterior.attrs
    assert abs(attrs["log_marginal_likelihood_mean"] - exact) < 0.1
    assert attrs["log_marginal_likelihood_sd"] == pytest.approx(float(lml.std(ddof=1)))
    assert idata.sample_stats.attrs["sampler"] == "smc"
    assert (idata.sample_stats["smc_stages"] >= 1).all()


@pytest.mark.slow
def test_smc_result_keeps_the_pointwise_likelihood_and_round_trips(tmp_path):
    idata = SMC.sample(_normal_model())
    post_var = 1.0 / (1.0 / PRIOR_SD**2 + Y.size)
    assert float(idata.posterior["mu"].mean()) == pytest.approx(post_var * Y.sum(), abs=0.05)
    assert idata.log_likelihood["y"].shape == (2, 1000, Y.size)
    loo = az.loo(idata)
    assert np.isfinite(loo.elpd_loo) and float(loo.pareto_k.max()) < 0.7
    back = read_netcdf(write_netcdf(idata, tmp_path / "smc.nc"))
    np.testing.assert_allclose(back.sample_stats["log_marginal_likelihood"].values,
                               idata.sample_stats["log_marginal_likelihood"].values)
    assert back.posterior.attrs["log_marginal_likelihood_mean"] == pytest.approx(
        idata.posterior.attrs["log_marginal_likelihood_mean"])


def test_smc_stats_of_chains_with_different_stage_counts():
    """PyMC stores stage-wise stats as (1, chain) lists when the chains took different
    numbers of tempering stages: the value of each chain is its last stage's."""
    ragged = np.empty(2, dtype=object)
    ragged[:] = [[np.nan, np.nan, -7.5], [np.nan, -7.25]]
    accept = np.empty(2, dtype=object)
    accept[:] = [[0.9, 0.8, 0.7], [0.95, 0.6]]
    raw = az.dict_to_dataset({"log_marginal_likelihood": ragged, "accept_rate": accept},
                             attrs={"_n_draws": 500, "_t_sampling": 1.5, "threshold": 0.5})
    assert raw["log_marginal_likelihood"].shape == (1, 2)
    out = smc_sample_stats(raw, chains=2)
    np.testing.assert_array_equal(out["log_marginal_likelihood"].values, [-7.5, -7.25])
    np.testing.assert_array_equal(out["smc_stages"].values, [3, 2])
    np.testing.assert_array_equal(out["final_accept_rate"].values, [0.7, 0.6])
    assert {k: out.attrs[k] for k in ("threshold", "sampler", "draws", "sampling_time")} == {
        "threshold": 0.5, "sampler": "smc", "draws": 500, "sampling_time": 1.5}
    assert not [k for k in out.attrs if k.startswith("_")]  # NetCDF reserves _ names


def test_smc_stats_of_chains_with_equal_stage_counts():
    even = np.array([[np.nan, -3.0], [np.nan, -3.5]], dtype=object)
    raw = az.dict_to_dataset({"log_marginal_likelihood": even},
                             attrs={"_n_draws": 10, "_t_sampling": 0.1})
    out = smc_sample_stats(raw, chains=2)
    np.testing.assert_array_equal(out["log_marginal_likelihood"].values, [-3.0, -3.5])
    np.testing.assert_array_equal(out["smc_stages"].values, [2, 2])


@pytest.mark.parametrize("settings, fragment", [
    (SamplerSettings(method="mcmc"), "method must be one of"),
    (SamplerSettings(nuts_sampler="nutpie"), "nuts_sampler must be one of"),
])
def test_unknown_sampler_is_refused(settings, fragment):
    with pytest.raises(ValueError, match=fragment):
        settings.sample(_normal_model())


@pytest.mark.slow
def test_numpyro_nuts_samples_the_conjugate_posterior():
    sampler = SamplerSettings(draws=300, tune=300, chains=2, cores=1, random_seed=3,
                              progressbar=False, nuts_sampler="numpyro")
    idata = sampler.sample(_normal_model())
    assert idata.sample_stats.attrs["sampler"] == "nuts (numpyro)"
    assert idata.posterior.sizes["chain"] == 2 and idata.posterior.sizes["draw"] == 300
    assert idata.log_likelihood["y"].shape == (2, 300, Y.size)
    post_var = 1.0 / (1.0 / PRIOR_SD**2 + Y.size)
    mean = float(idata.posterior["mu"].mean())
    assert abs(mean - post_var * Y.sum()) < 4 * math.sqrt(post_var / 100)


def _binomial_data_model(k):
    """:func:`_binomial_model` with the count in ``pm.Data`` (``k_obs``)."""
    import pymc as pm

    with pm.Model() as model:
        p = pm.Beta("p", A, B)
        pm.Binomial("k", n=N, p=p, observed=pm.Data("k_obs", k))
    return model


@pytest.mark.slow
def test_reusable_nuts_gives_pm_sample_draws_for_each_data_set():
    """One compiled model, two data sets: each run's draws are those of pm.sample on a
    model built for that data set, and their mean is the Beta posterior's."""
    settings = SamplerSettings(draws=300, tune=300, chains=2, cores=1, random_seed=5,
                               progressbar=False)
    nuts = ReusableNuts(_binomial_data_model(K))
    for k in (K, 90):
        ours = nuts.sample(settings, {"k_obs": k}).posterior["p"].values
        ref = settings.sample(_binomial_data_model(k)).posterior["p"].values
        np.testing.assert_array_equal(ours, ref)
        a, b = k + A, N - k + B
        exact_sd = math.sqrt(a * b / ((a + b) ** 2 * (a + b + 1)))
        assert abs(ours.mean() - a / (a + b)) < 4 * exact_sd / math.sqrt(150)


def test_reusable_nuts_refuses_other_samplers():
    with pytest.raises(ValueError, match="SamplerSettings.sample"):
        ReusableNuts(_binomial_data_model(K)).sample(SamplerSettings(method="smc"))
