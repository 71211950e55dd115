"""Tests of ``bayesgran.inference.identifiability`` on hand-built InferenceData with known
correlations and contractions, and of its validate-time rules on made-up and shipped
programmes."""

from __future__ import annotations

import json
import math
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

from bayesgran._arviz import az
from bayesgran.inference.identifiability import (
    BREAKAGE_REACH,
    breakage_reach,
    correlated_pairs,
    format_warnings,
    identifiability_report,
    posterior_contraction,
    remedy,
    uninformed_parameters,
    weak_contraction,
)
from bayesgran.io.triaxial import read_triaxial_csv

ROOT = Path(__file__).resolve().parents[1]
CHAINS, DRAWS = 4, 1000


def _idata(posterior: dict, prior: dict | None = None):
    def ds(d, chains):
        return xr.Dataset({k: (("chain", "draw"), np.reshape(v, (chains, -1)))
                           for k, v in d.items()})

    groups = {"posterior": ds(posterior, CHAINS)}
    if prior is not None:
        groups["prior"] = ds(prior, 1)
    return az.InferenceData(**groups)


def _lognormal_pair(rng, rho, sigma, n=CHAINS * DRAWS):
    cov = sigma**2 * np.array([[1.0, rho], [rho, 1.0]])
    z = rng.multivariate_normal([math.log(300.0), math.log(0.4)], cov, size=n)
    return np.exp(z[:, 0]), np.exp(z[:, 1])


def test_strong_log_space_correlation_is_flagged_and_a_moderate_one_is_not():
    rng = np.random.default_rng(1)
    g0, h0 = _lognormal_pair(rng, -0.99, 1.5)
    m, n = _lognormal_pair(rng, 0.5, 1.5)
    idata = _idata({"G0": g0, "H0": h0, "M": m, "n": n})
    pairs = correlated_pairs(idata, ["G0", "H0", "M", "n"])
    assert [(a, b) for a, b, _ in pairs] == [("G0", "H0")]
    # the sample correlation of the log draws (sd of r near -0.99 with 4000 draws: 3e-4)
    assert pairs[0][2] == pytest.approx(np.corrcoef(np.log(g0), np.log(h0))[0, 1], abs=1e-12)
    assert pairs[0][2] == pytest.approx(-0.99, abs=2e-3)
    # in the parameters' own units the same pair correlates at only about -0.1
    # (closed form of two lognormals): the sampled (log) space is what finds it
    raw = (math.exp(-0.99 * 1.5**2) - 1) / (math.exp(1.5**2) - 1)
    assert abs(raw) < 0.15 and abs(np.corrcoef(g0, h0)[0, 1]) < 0.5
    assert correlated_pairs(idata, ["M", "n"], threshold=0.45)[0][2] == pytest.approx(0.5, abs=0.03)


def test_a_parameter_with_negative_draws_is_correlated_in_its_own_units():
    rng = np.random.default_rng(2)
    x = rng.normal(0.0, 1.0, CHAINS * DRAWS)
    y = 0.98 * x + math.sqrt(1 - 0.98**2) * rng.normal(size=x.size)
    pairs = correlated_pairs(_idata({"x": x, "y": y}), ["x", "y"])
    assert pairs[0][:2] == ("x", "y")
    assert pairs[0][2] == pytest.approx(np.corrcoef(x, y)[0, 1], abs=1e-12)


def test_contraction_in_the_sampled_space_and_the_weak_flag():
    rng = np.random.default_rng(3)
    n_post = CHAINS * DRAWS
    prior = {name: rng.lognormal(0.0, 1.0, 4000) for name in ("G0", "lam", "H0")}
    posterior = {"G0": prior["G0"],                               # the prior returned
                 "lam": rng.lognormal(0.3, 0.5, n_post),          # 1 - 0.5^2 = 0.75
                 "H0": rng.lognormal(-0.2, 0.8, n_post)}          # 1 - 0.8^2 = 0.36
    idata = _idata(posterior, prior)
    c = posterior_contraction(idata, ["G0", "lam", "H0"])
    assert c["G0"] == pytest.approx(0.0, abs=1e-12)
    assert c["lam"] == pytest.approx(0.75, abs=0.04)   # Monte Carlo error of two variances
    assert c["H0"] == pytest.approx(0.36, abs=0.06)
    weak = weak_contraction(idata, ["G0", "lam", "H0"])
    assert [n for n, _ in weak] == ["G0", "H0"]       # least contracted first
    assert weak_contraction(idata, ["G0", "lam", "H0"], threshold=0.2)[0][0] == "G0"
    assert posterior_contraction(_idata(posterior), ["G0"]) == {}   # no prior group


def test_lam_and_n_without_compression_data():
    found = uninformed_parameters(["G0", "lam", "N", "M"], has_compression_data=False)
    assert [f.params for f in found] == [("lam", "N")]
    assert "add an isotropic or oedometer test" in found[0].remedy
    assert "trade off" in found[0].reason
    assert uninformed_parameters(["G0", "lam", "N"], has_compression_data=True) == []
    only_n = uninformed_parameters(["N", "M"], has_compression_data=False)
    assert [f.params for f in only_n] == [("N",)]
    assert uninformed_parameters(["G0", "M"], has_compression_data=False) == []


def test_breakage_reach_is_the_work_bound_over_b_plus_it():
    b_lam = breakage_reach([100.0, 4000.0], [300.0, -15000.0], [0.15, 0.25], b_kPa=1055.0,
                           consolidation_strain=0.02)
    w = np.array([100 * 0.17 + 300 * 0.15, 4000 * 0.27 + 15000 * 0.25])
    assert np.allclose(b_lam, w / (1055.0 + w), rtol=1e-14)
    # default b: the median of the default LogNormal(ln 2000, 1.5) prior
    assert breakage_reach([100.0], [300.0], [0.15])[0] == pytest.approx(65 / 2065, rel=1e-14)


def test_breakage_parameters_of_low_pressure_tests_are_flagged():
    p0 = np.array([50.0, 100.0, 100.0])
    found = uninformed_parameters(["a", "b", "M"], has_compression_data=True, p0_kPa=p0,
                                  q_max_kPa=3 * p0, final_axial_strain=np.full(3, 0.15))
    assert [f.params for f in found] == [("a", "b")]
    assert "0.0315" in found[0].reason and "joint_triaxial_psd" in found[0].remedy
    # a alone free (b fixed at the value the check is told) is flagged too
    only_a = uninformed_parameters(["a"], has_compression_data=True, p0_kPa=p0,
                                   q_max_kPa=3 * p0, final_axial_strain=np.full(3, 0.15),
                                   b_kPa=5000.0)
    assert [f.params for f in only_a] == [("a",)]
    # the same tests to 60 % strain at p0 = 1 MPa do reach breakage
    assert uninformed_parameters(["a", "b"], has_compression_data=True, p0_kPa=[1000.0],
                                 q_max_kPa=[3000.0], final_axial_strain=[0.6]) == []


def _rockfill():
    tests = read_triaxial_csv(ROOT / "data" / "changhe_rockfill_triaxial.csv")
    return {"p0_kPa": [t.p0_kPa for t in tests],
            "q_max_kPa": [np.max(np.abs(t.q_kPa)) for t in tests],
            "final_axial_strain": [t.axial_strain[-1] for t in tests]}


def test_the_shipped_rockfill_programme_raises_nothing():
    data = _rockfill()
    assert max(data["p0_kPa"]) == 4000.0 and max(data["final_axial_strain"]) == 0.25
    reach = breakage_reach(b_kPa=1055.0, **data)
    assert reach.min() > 0.3 > BREAKAGE_REACH
    # every parameter free, with the isotropic test: nothing is uninformed
    assert uninformed_parameters(["G0", "mu", "lam", "M", "N", "e_cs_ref", "a", "b", "m",
                                  "d0", "n", "H0"], has_compression_data=True,
                                 b_kPa=1055.0, **data) == []
    # the shipped scene as written (a and b fixed there)
    scene = tomllib.loads((ROOT / "models" / "rockfill_triaxial.toml").read_text())
    assert {"a", "b"} <= set(scene["triaxial"]["fixed"])
    assert uninformed_parameters(scene["triaxial"]["free"],
                                 has_compression_data="isotropic" in scene["data"],
                                 **data) == []


def test_report_shape_warnings_and_remedies():
    rng = np.random.default_rng(4)
    g0, h0 = _lognormal_pair(rng, -0.99, 0.3)
    prior = {"G0": rng.lognormal(math.log(300), 0.7, 4000),
             "H0": rng.lognormal(math.log(0.4), 0.8, 4000),
             "mu": rng.uniform(0.0, 0.45, 4000)}
    posterior = {"G0": g0, "H0": h0, "mu": rng.uniform(0.0, 0.45, g0.size)}
    idata = _idata(posterior, prior)
    validate = uninformed_parameters(["lam"], has_compression_data=False)
    report = identifiability_report(idata, ["G0", "H0", "mu"], uninformed=validate)
    assert json.loads(json.dumps(report)) == report
    assert set(report) == {"correlated_pairs", "weak_contraction", "uninformed", "warnings"}
    (p1, p2, r), = report["correlated_pairs"]
    assert (p1, p2) == ("G0", "H0") and r < -0.95
    assert [n for n, _ in report["weak_contraction"]] == ["mu"]
    assert [u[0] for u in report["uninformed"]] == [["lam"], ["G0", "H0"]]
    warnings = report["warnings"]
    assert len(warnings) == 3 and all("; remedy: " in w for w in warnings)
    assert "reparameterise as G0*H0" in warnings[1] and "mu barely contracted" in warnings[2]
    lines = format_warnings(report)
    assert lines[0].startswith("bayesgran: warning: identifiability: lam free")
    assert format_warnings({}) == []


def test_remedies():
    assert remedy(["H0", "G0"]).startswith("fix G0 (e.g. from a bender-element")
    assert remedy(["lam", "e_lcl_ref"]) == remedy(["lam", "M"]) == remedy(["N", "M"])
    assert remedy(["lam", "e_lcl_ref"]).startswith("add an isotropic or oedometer test")
    # N and lam correlated in the sampled space: N was sampled as it is (a prior of
    # another family), which the reparameterisation through e_lcl_ref removes
    assert remedy(["N", "lam"]).startswith("give N a LogNormal prior")
    assert "sigma^2/ell" in remedy(["sigma_q", "ell_q"])
    assert "joint_triaxial_psd" in remedy(["a", "e_cs_ref"])
    assert "product or ratio" in remedy(["M", "n"])
    assert "another p0" in remedy(["n"])
    assert "k - 1 contrasts" in remedy(["tau_q"])


def test_module_imports_neither_jax_nor_pymc():
    code = ("import sys, bayesgran.inference.identifiability; "
            "sys.exit(bool({'jax', 'pymc'} & set(sys.modules)))")
    assert subprocess.run([sys.executable, "-c", code], check=False).returncode == 0


def test_b_reference():
    from bayesgran.inference.identifiability import b_reference

    assert b_reference({"b": 1055.0}, {}) == 1055.0
    assert b_reference({}, {}) == pytest.approx(2000.0, rel=1e-12)       # default prior
    assert b_reference({}, {"b": {"dist": "LogNormal", "mu": math.log(500.0),
                                  "sigma": 0.3}}) == pytest.approx(500.0, rel=1e-12)
    assert b_reference({}, {"b": {"dist": "Uniform", "lower": 1.0, "upper": 9.0}}) == \
        pytest.approx(2000.0, rel=1e-12)
    assert "iid" in remedy(["ell_q"])


def test_a_parameter_sampled_through_another_is_correlated_as_that_one():
    """N sampled as e_lcl_ref (``sampled_as``): the (ln N, ln lam) ridge is a property of
    the parameterisation, and the report judges the sampled pair; the contraction stays
    on N against N's prior."""
    rng = np.random.default_rng(5)
    lam = rng.lognormal(math.log(0.2), 0.05, CHAINS * DRAWS)
    e_ref = rng.lognormal(math.log(0.4), 0.01, lam.size)      # independent of lam
    n = e_ref * np.exp(lam * math.log(1000.0))                  # N at 1 kPa, p_ref 1000 kPa
    prior = {"lam": rng.lognormal(math.log(0.2), 1.0, 4000),
             "N": rng.lognormal(0.69, 0.5, 4000), "e_lcl_ref": rng.lognormal(0.0, 1.0, 4000)}
    idata = _idata({"lam": lam, "N": n, "e_lcl_ref": e_ref}, prior)
    assert correlated_pairs(idata, ["lam", "N"])[0][2] > 0.95          # the ridge
    assert identifiability_report(idata, ["lam", "N"])["correlated_pairs"] != []
    idata.posterior.attrs["sampled_as"] = json.dumps({"N": "e_lcl_ref"})
    report = identifiability_report(idata, ["lam", "N"])
    assert report["correlated_pairs"] == [] and report["warnings"] == []
    assert posterior_contraction(idata, ["N"])["N"] > 0.9
