"""The AR(1) residual sd sampled through sigma / sqrt(ell): the same prior, by change of
variables and by prior draws, and the sampled names in a triaxial model."""

from pathlib import Path

import numpy as np
import pymc as pm
import pytest
from scipy import stats

from bayesgran.constitutive import CHANGHE_ROCKFILL, PARAM_NAMES
from bayesgran.errors import SceneError
from bayesgran.inference import triaxial as tx
from bayesgran.io.triaxial import read_triaxial_csv
from bayesgran.inference.ou_scale import per_root_ell_name, residual_sd

PRIORS = [{"dist": "HalfNormal", "sigma": 0.05},
          {"dist": "LogNormal", "mu": -3.0, "sigma": 0.4}]
ELL = {"dist": "LogNormal", "mu": float(np.log(0.02)), "sigma": 1.0}


def _model(prior, ell_prior=ELL):
    with pm.Model() as model:
        ell = pm.LogNormal("ell_q", mu=ell_prior["mu"], sigma=ell_prior["sigma"])
        sd = residual_sd("sigma_q", prior, ell)
    sampled = per_root_ell_name("sigma_q") if per_root_ell_name("sigma_q") in model else None
    return model, sd, sampled


@pytest.mark.parametrize("prior", PRIORS, ids=lambda p: p["dist"])
def test_the_density_of_w_is_the_prior_of_sigma_by_change_of_variables(prior):
    model, _, sampled = _model(prior)
    assert sampled == per_root_ell_name("sigma_q") == "sigma_q_per_root_ell"
    w = model[sampled]
    values = [model.rvs_to_values[model["ell_q"]], model.rvs_to_values[w]]  # log-transformed
    density = model.compile_fn(model.logp(vars=[w], jacobian=False), inputs=values)

    def logp(ell, w_at):
        return density({values[0].name: np.log(ell), values[1].name: np.log(w_at)})
    frozen = (stats.halfnorm(scale=prior["sigma"]) if prior["dist"] == "HalfNormal" else
              stats.lognorm(s=prior["sigma"], scale=np.exp(prior["mu"])))
    for ell in (1e-3, 0.02, 0.3):
        for sigma in (0.01, 0.05, 0.2):
            w_at = sigma / np.sqrt(ell)  # p_w(w | ell) = p_sigma(sqrt(ell) w) sqrt(ell)
            expected = frozen.logpdf(sigma) + 0.5 * np.log(ell)
            np.testing.assert_allclose(logp(ell, w_at), expected, rtol=1e-12)


@pytest.mark.parametrize("prior", PRIORS, ids=lambda p: p["dist"])
def test_prior_draws_of_sigma_follow_its_prior_and_are_independent_of_ell(prior):
    model, _, _ = _model(prior)
    draws = pm.draw([model["sigma_q"], model["ell_q"]], draws=20000, random_seed=3)
    sigma, ell = (np.asarray(d) for d in draws)
    cdf = (stats.halfnorm(scale=prior["sigma"]).cdf if prior["dist"] == "HalfNormal" else
           stats.lognorm(s=prior["sigma"], scale=np.exp(prior["mu"])).cdf)
    assert stats.kstest(sigma, cdf).pvalue > 1e-3
    assert abs(stats.spearmanr(sigma, ell).statistic) < 0.03  # 0.03 ~ 4 sd of r at 20000


def test_other_families_and_iid_residuals_keep_sigma_sampled_as_it_is():
    gamma = {"dist": "Gamma", "alpha": 2.0, "beta": 40.0}
    model, _, sampled = _model(gamma)
    assert sampled is None and "sigma_q" in {v.name for v in model.free_RVs}
    with pm.Model() as iid:
        residual_sd("sigma_q", PRIORS[0], None)
    assert {v.name for v in iid.free_RVs} == {"sigma_q"}


def test_a_bad_prior_is_refused_as_written_in_the_scene():
    with pytest.raises(SceneError, match="priors.sigma_q"):
        _model({"dist": "HalfNormal", "sigma": -1.0})


def test_an_ar1_triaxial_model_samples_each_sd_through_sigma_per_root_ell():
    data = Path(__file__).resolve().parents[1] / "data" / "changhe_rockfill_triaxial.csv"
    prog = tx.programme([t for t in read_triaxial_csv(data) if t.name in ("D1200", "U1200")])
    free = ("G0", "H0")
    fixed = {n: getattr(CHANGHE_ROCKFILL, n) for n in PARAM_NAMES if n not in free}
    for residuals, expected in (("ar1", {"sigma_q": "sigma_q_per_root_ell",
                                         "sigma_eps_v": "sigma_eps_v_per_root_ell",
                                         "sigma_u": "sigma_u_per_root_ell"}),
                                ("iid", {})):
        spec = tx.TriaxialSpec(free=free, fixed=fixed, residuals=residuals)
        model = tx.build_triaxial_model(prog, spec)
        assert tx.sampled_as(model, None) == expected
        sampled = {v.name for v in model.free_RVs}
        assert set(expected.values()) <= sampled and not set(expected) & sampled
        assert {"sigma_q", "sigma_eps_v", "sigma_u"} <= set(model.named_vars)
    assert tx.sampled_as(model, 680.0) == {"N": "e_lcl_ref"}
