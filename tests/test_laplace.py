"""The Laplace approximation corrected by PSIS (bayesgran.inference.laplace) and the
``method = "laplace"`` choice of triaxial scenes."""

import numpy as np
import pymc as pm
import pytest

from bayesgran.errors import SceneError
from bayesgran.inference.laplace import PARETO_K_MAX, laplace_psis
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
