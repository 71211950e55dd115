"""Tests of the triaxial report (``bayesgran.report.triaxial``) on a small synthetic
InferenceData laid out as ``bayesgran.inference.triaxial.calibrate_triaxial`` writes it
(no sampling, no JAX): 2 chains x 500 draws, one drained and one undrained test, one
isotropic compression test."""

from __future__ import annotations

import json
import math
import re
import subprocess
import sys

import numpy as np
import pytest
import xarray as xr

from bayesgran._arviz import az
from bayesgran.constitutive import model as cm
from bayesgran.kinds import report as write_report
from bayesgran.report.triaxial import (
    e_lnp_figure,
    lag1_autocorrelation,
    measured_end_states,
    parameter_summary,
    residuals,
    run_facts,
    triaxial_params,
    triaxial_sections,
)
from bayesgran.report.triaxial_data import Programme, median_params

CHAINS, DRAWS, PRIOR_DRAWS = 2, 500, 1000
S, STEPS = 30, 21                      # stored predictive draws, steps per curve
TESTS = ["D200", "U600"]
P0 = np.array([200.0, 600.0])
DRAINED = np.array([1, 0], np.int8)
FREE = ["G0", "lam", "M", "N"]
FIXED = {"mu": 0.1, "e_cs_ref": 0.59, "a": 1.0, "b": 1055.0, "m": 0.3, "d0": 1.5,
         "n": 1.0, "H0": 0.35}
TRUTH = {"G0": 400.0, "mu": 0.1, "lam": 0.2, "M": 1.59, "N": 2.05, "e_cs_ref": 0.59,
         "a": 1.0, "b": 1055.0, "m": 0.3, "d0": 1.5, "n": 1.0, "H0": 0.35,
         "sd_rel_q": 0.02, "sd_rel_eps_v": 0.02, "sd_rel_u": 0.02, "sd_e": 0.002}


OEDOMETER = {
    "oed_sigma_v_kPa": (("oed_test", "oed_point"), np.array([[25.0, 50, 100, 200, 400, 800]])),
    "oed_e": (("oed_test", "oed_point"), np.array([[0.69, 0.66, 0.63, 0.59, 0.56, 0.52]])),
    "oed_mask": (("oed_test", "oed_point"), np.ones((1, 6), np.int8)),
    "oed_unload_sigma_v_kPa": (("oed_test", "oed_unload_point"),
                               np.array([[400.0, 100.0, 25.0, 0.0]])),
    "oed_unload_e": (("oed_test", "oed_unload_point"), np.array([[0.53, 0.54, 0.55, 0.0]])),
    "oed_unload_mask": (("oed_test", "oed_unload_point"), np.array([[1, 1, 1, 0]], np.int8)),
}
"""One oedometer test with 6 loading and 3 unloading points (one padded)."""


def _curves(rng, e1, p0, drained, scale):
    """Smooth stand-ins for the model curves of one test (S draws, STEPS)."""
    k = scale[:, None]
    q = 2.0 * p0 * k * (1 - np.exp(-e1[None, :] / 0.03))
    p = p0 + q / 3.0 if drained else p0 + q / 3.0 - 0.4 * p0 * k * np.tanh(e1 / 0.05)
    eps_v = 0.03 * k * np.sin(np.pi * e1[None, :] / 0.25) if drained else 0 * q
    u = 0 * q if drained else p0 + q / 3.0 - p
    e = 0.34 - (1.34 * eps_v if drained else 0 * q)
    b = 0.3 * k * e1[None, :] / e1[-1]
    return q, p, eps_v, u, e, b


def make_idata(rng, truth=TRUTH, old_layout=False, attrs_extra=None, oedometer=False,
               isotropic=True, e_shear=None):
    post_shape = (CHAINS, DRAWS)
    prior = {"G0": rng.normal(300.0, 60.0, (1, PRIOR_DRAWS)),
             "lam": rng.lognormal(np.log(0.4), 1.0, (1, PRIOR_DRAWS)),
             "M": rng.normal(1.4, 0.2, (1, PRIOR_DRAWS)),
             "N": rng.lognormal(np.log(3.0), 1.0, (1, PRIOR_DRAWS)),
             **{s: np.abs(rng.normal(0.0, 0.05, (1, PRIOR_DRAWS)))
                for s in ("sigma_q", "sigma_eps_v", "sigma_u")},
             "sigma_e": np.abs(rng.normal(0.0, 0.01, (1, PRIOR_DRAWS)))}
    posterior = {
        # the prior returned: the very same draws
        "G0": prior["G0"].reshape(post_shape),
        "lam": rng.normal(0.2, 0.002, post_shape),          # tight around the truth
        "M": rng.normal(1.40, 0.02, post_shape),            # truth 1.59 far outside
        "N": rng.normal(2.05, 0.05, post_shape),            # covers the truth
        "sigma_q": rng.normal(0.02, 0.002, post_shape),
        "sigma_eps_v": rng.normal(0.02, 0.002, post_shape),
        "sigma_u": rng.normal(0.02, 0.002, post_shape),
        "sigma_e": rng.normal(0.002, 0.0002, post_shape)}
    attrs = {"scene_kind": "triaxial", "free": json.dumps(FREE), "fixed": json.dumps(FIXED),
             "truth": json.dumps(truth) if truth else "", "rtol": 1e-6, "atol": 1e-9,
             "max_steps": 10000, "scheme": "adaptive Dormand-Prince 5(4)",
             "run_seconds": 321.5, "divergences": 3, **(attrs_extra or {})}
    stats = {"diverging": np.zeros(post_shape, bool),
             "simulations": np.full(post_shape, 7, np.int64),
             "simulation_failures": np.zeros(post_shape, np.int64),
             "lp": rng.normal(size=post_shape)}
    stats["diverging"][0, :3] = True
    stats["simulation_failures"][1, :5] = 2

    axial = np.array([0.25, 0.25])
    e1 = np.linspace(0.0, 1.0, STEPS)[None, :] * axial[:, None]
    arrays = {k: np.zeros((1, S, 2, STEPS)) for k in ("q", "p", "eps_v", "u", "e", "b_lambda")}
    for i in range(2):
        scale = rng.normal(1.0, 0.03, S)
        for k, v in zip(arrays, _curves(rng, e1[i], P0[i], bool(DRAINED[i]), scale)):
            arrays[k][0, :, i] = v
    status = np.zeros((1, S, 2), np.int32)
    status[0, 4, 1] = 2                    # one failed predictive simulation (NaNs)
    for a in arrays.values():
        a[0, 4, 1] = np.nan
    second = np.where(DRAINED[None, None, :, None] == 1, arrays["eps_v"], arrays["u"])
    scale_q = np.nanmax(np.abs(arrays["q"][0]), axis=(0, 2))
    scale_2 = np.nanmax(np.abs(second[0]), axis=(0, 2))
    noise = rng.standard_normal((1, S, 2, STEPS))
    p_iso = np.geomspace(25.0, 8000.0, 41)
    p_icl = cm.icl_pressure(0.35, 2.05, 0.2)
    e_iso = cm.icl_void_ratio(p_iso, p_icl, 2.05 * rng.normal(1, 0.005, (1, S, 1, 1)), 0.2)
    dims4, dims_iso = ("chain", "draw", "test", "step"), ("chain", "draw", "iso_test",
                                                         "iso_step")
    pred = {k: (dims4, v) for k, v in arrays.items()}
    pred.update(
        q_rep=(dims4, arrays["q"] + 0.02 * scale_q[None, None, :, None] * noise),
        second_rep=(dims4, second + 0.02 * scale_2[None, None, :, None] * noise),
        status=(("chain", "draw", "test"), status),
        e1=(("chain", "test", "step"), e1[None]) if old_layout else (("test", "step"), e1),
        e_iso=(dims_iso, e_iso),
        e_iso_rep=(dims_iso, e_iso + 0.002 * rng.standard_normal(e_iso.shape)),
        p_iso=(("chain", "iso_step"), p_iso[None]) if old_layout else (("iso_step",), p_iso))

    npt = 12                                      # test 1 has 10 real points, 2 padded
    e1_obs = np.tile(np.linspace(0.02, 0.25, npt), (2, 1))
    mask = np.ones((2, npt), np.int8)
    mask[1, 10:] = 0
    e1_obs[1, 10:] = e1_obs[1, 9]
    idx = np.clip(np.rint(e1_obs / 0.25 * (STEPS - 1)).astype(int), 0, STEPS - 1)
    q_obs = np.take_along_axis(np.nanmedian(arrays["q"][0], axis=0), idx, 1) * mask
    s_obs = np.take_along_axis(np.nanmedian(second[0], axis=0), idx, 1) * mask
    iso_p = np.geomspace(50.0, 4000.0, 15)[None]
    constant = {"p0": ("test", P0), "e_init": ("test", np.full(2, 0.35)),
                "drained": ("test", DRAINED), "axial_strain": ("test", axial),
                "e1_obs": (("test", "point"), e1_obs), "mask": (("test", "point"), mask),
                "q_kPa": (("test", "point"), q_obs), "second": (("test", "point"), s_obs),
                "scale_q": ("test", scale_q), "scale_second": ("test", scale_2),
                "iso_e_init": ("iso_test", np.array([0.35])),
                "iso_p_kPa": (("iso_test", "iso_point"), iso_p),
                "iso_e": (("iso_test", "iso_point"),
                          cm.icl_void_ratio(iso_p, p_icl, 2.05, 0.2) + 0.001),
                "iso_mask": (("iso_test", "iso_point"), np.ones((1, 15), np.int8))}
    if e_shear is not None:                       # the file gave e at the start of shear
        constant["e_shear"] = ("test", np.asarray(e_shear, float))
        constant["e_init"] = ("test", np.where(np.isfinite(e_shear), np.nan, 0.35))
    coords = {"test": TESTS, "iso_test": ["ICL"]}
    if not isotropic:
        constant = {k: v for k, v in constant.items() if not k.startswith("iso_")}
        pred = {k: v for k, v in pred.items() if "iso" not in k}
        coords = {"test": TESTS}
    if oedometer:
        constant.update(OEDOMETER)
        sv = np.geomspace(20.0, 3000.0, STEPS)[None]
        e_oed = 0.70 - 0.05 * np.log(sv / 20.0)[None, None] * rng.normal(1, 0.01, (1, S, 1, 1))
        pred.update(sigma_v_oed=(("oed_test", "oed_step"), sv),
                    e_oed=(("chain", "draw", "oed_test", "oed_step"), e_oed),
                    e_oed_rep=(("chain", "draw", "oed_test", "oed_step"),
                               e_oed + 0.002 * rng.standard_normal(e_oed.shape)))
        coords["oed_test"] = ["OED1"]
    cd = ("chain", "draw")
    return az.InferenceData(
        posterior=xr.Dataset({k: (cd, v) for k, v in posterior.items()},
                             coords={"chain": np.arange(CHAINS), "draw": np.arange(DRAWS)},
                             attrs=attrs),
        prior=xr.Dataset({k: (cd, v) for k, v in prior.items()}),
        sample_stats=xr.Dataset({k: (cd, v) for k, v in stats.items()},
                                attrs={"nuts_sampler": "pymc", "map_evaluations": 11,
                                       "map_starts": 16, "map_logps": [-1500.5, -120.25],
                                       "sampling_time": 300.25, "tuning_steps": 500}),
        predictions=xr.Dataset(pred, coords=coords),
        constant_data=xr.Dataset(constant, coords=coords))


@pytest.fixture
def idata(tmp_path):
    """The synthetic result after a round trip through NetCDF (the report's input)."""
    path = tmp_path / "posterior.nc"
    make_idata(np.random.default_rng(0)).to_netcdf(path)
    return az.from_netcdf(path)


def _rows(page: str) -> dict[str, list[str]]:
    """The rows of the parameter table, by parameter name: the cell texts."""
    tab = re.search(r'<table class="params"><thead><tr><th class="name">parameter</th>'
                    r'(.*?)</table>', page, re.DOTALL).group(1)
    tab = '<th class="name">parameter</th>' + tab
    head = re.findall(r"<th[^>]*>(.*?)</th>", tab)
    rows = {}
    for tr in re.findall(r"<tr>(.*?)</tr>", tab.split("</thead>")[1], re.DOTALL):
        cells = [re.sub(r"<[^>]+>", "", c) for c in re.findall(r"<td[^>]*>(.*?)</td>", tr)]
        rows[cells[0]] = dict(zip(head, cells))
    return rows


def test_report_has_sections_figures_and_parameter_table(tmp_path, idata):
    out = tmp_path / "report"
    path = write_report(idata, out, "synthetic triaxial")
    page = path.read_text()
    for heading in ("Triaxial tests: observed curves and posterior predictive bands",
                    "Residuals: observed minus the posterior median model",
                    "e - ln p: compression lines and end-of-test states",
                    "Parameters: truth, intervals and contraction", "Identifiability",
                    "Data cleaning", "Run facts", "Traces"):
        assert f"<h2>{heading}</h2>" in page
    names = ("triaxial_paths", "triaxial_residuals", "triaxial_e_lnp", "trace", "trace_2")
    for name in names:
        png = (out / "figures" / f"{name}.png").read_bytes()
        assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 20_000
        assert f'alt="{name}"' in page
    assert page.count("data:image/png;base64,") == len(names)
    # the generic summary lists the free parameters and the noise sds, not the fixed ones
    summary = page.split("<h2>Parameters (90 % HDI)</h2>")[1].split("<h2>")[0]
    for name in FREE + ["sigma_q", "sigma_eps_v", "sigma_u", "sigma_e"]:
        assert f"<th>{name}</th>" in summary
    assert "<th>mu</th>" not in summary and "<th>H0</th>" not in summary

    rows = _rows(page)
    assert list(rows) == triaxial_params(idata)
    assert rows["M"]["90 % covers truth"] == "no"
    assert rows["N"]["90 % covers truth"] == "yes"
    assert rows["lam"]["90 % covers truth"] == "yes"
    assert float(rows["M"]["truth"]) == 1.59
    assert abs(float(rows["G0"]["contraction"])) < 1e-9
    assert float(rows["lam"]["contraction"]) > 0.999
    assert "1 means the data alone fix" in page and "Coverage: whether" in page
    assert "Fixed (not calibrated): mu = 0.1" in page


def test_contraction_and_coverage(idata):
    rows = {r["name"]: r for r in parameter_summary(idata)}
    assert rows["G0"]["contraction"] == pytest.approx(0.0, abs=1e-12)   # prior returned
    assert rows["lam"]["contraction"] > 0.999                          # identified
    assert 0.9 < rows["N"]["contraction"] < 1.0
    assert rows["M"]["covered"] is False and rows["M"]["q95"] < 1.59
    assert rows["N"]["covered"] is True
    assert rows["sigma_q"]["truth"] == 0.02 and rows["sigma_e"]["truth"] == 0.002
    x = idata.posterior["N"].values.ravel()
    assert rows["N"]["mean"] == pytest.approx(x.mean())
    assert rows["N"]["q5"] == pytest.approx(np.quantile(x, 0.05))


RUN_ATTRS = {"scene": "rockfill_triaxial", "scene_file": "/home/someone/bg/models/x.toml",
             "data_file": "/home/someone/bg/data/y.csv", "complete": 1,
             "draws_planned": 500, "spec_priors": "{}", "spec_free": "('G0', 'M')",
             "residuals": "ar1", "stopped_early": "False"}


def _facts_table(page: str) -> dict[str, str]:
    tab = re.search(r'<table class="facts">(.*?)</table>', page, re.DOTALL).group(1)
    return dict(re.findall(r"<tr><td[^>]*>(.*?)</td><td[^>]*>(.*?)</td></tr>", tab))


def test_run_facts(tmp_path):
    idata = make_idata(np.random.default_rng(0), attrs_extra=RUN_ATTRS)
    facts = run_facts(idata)
    assert (facts["chains"], facts["draws"]) == (CHAINS, DRAWS)
    assert facts["divergences"] == 3
    assert facts["simulations"] == 7 * CHAINS * DRAWS and facts["simulation_failures"] == 10
    assert facts["r_hat_max"] < 1.02 and facts["ess_bulk_min"] > 100
    assert facts["rtol"] == 1e-6 and facts["sampler"] == "pymc NUTS"
    page = dict(triaxial_sections(idata, tmp_path))["Run facts"]
    rows = _facts_table(page)
    assert rows["simulations, failed"] == "7000, 10"
    assert rows["chains &times; draws"] == "2 &times; 500, after 500 tuning steps"
    assert rows["wall time of the run"] == "321.5 s = 5.36 min; sampling 300.2 s = 5 min"
    assert rows["predictive draws, failed test simulations"] == "30, 1"
    assert rows["start: posterior mode by L-BFGS-B, Laplace covariance"] == (
        "11 evaluations from 16 starts; log posterior of the refined optima: -120.25, -1500.5")
    assert rows["residual model"].startswith("ar1: first-order autoregressive")
    # the run's attributes as readable text: no reprs, yes/no, paths usable elsewhere
    assert rows["complete"] == "yes" and rows["stopped early"] == "no"
    assert rows["spec priors"] == "none" and rows["spec free"] == "G0, M"
    assert rows["scene file"] == "x.toml" and rows["data file"] == "../data/y.csv"
    assert rows["draws planned"] == "500" and rows["scene"] == "rockfill_triaxial"
    for item, value in rows.items():
        text = item + value
        assert not any(c in text for c in "{}[]"), item
        assert "(" not in text or item == "integrator", item   # "Dormand-Prince 5(4)"
        assert "/home/" not in text and "True" not in text and "False" not in text, item
    assert "adaptive Dormand-Prince 5(4) at rtol 1e-6" in page
    assert "benchmarks/work_precision.py" in page


def test_failed_predictive_draw_is_left_out_of_the_bands(tmp_path, idata):
    prog = Programme(idata)
    assert prog.failed == 1 and np.all(np.isfinite(prog.q)) and np.all(np.isfinite(prog.p))
    q = idata.predictions["q"].values[0, :, 1]
    ok = np.arange(S) != 4
    assert np.allclose(prog.q[1, 1], np.median(q[ok], axis=0))


def test_older_layout_and_unknown_truth(tmp_path):
    idata = make_idata(np.random.default_rng(1), truth=None, old_layout=True)
    page = write_report(idata, tmp_path, None).read_text()
    rows = _rows(page)
    assert "truth" not in rows["M"] and "90 % covers truth" not in rows["M"]
    assert all(r["truth"] is None and r["covered"] is None for r in parameter_summary(idata))
    assert (tmp_path / "figures" / "triaxial_e_lnp.png").exists()
    # no truth: no truth heading, column or coverage text anywhere
    assert "<h2>Parameters: intervals and contraction</h2>" in page
    assert "truth" not in page.lower() and "coverage" not in page.lower()


def test_every_calibrated_quantity_is_traced(tmp_path, idata, monkeypatch):
    traced = []
    real = az.plot_trace

    def spy(data, var_names, **kw):
        traced.extend(var_names)
        return real(data, var_names=var_names, **kw)

    monkeypatch.setattr(az, "plot_trace", spy)
    page = write_report(idata, tmp_path, None).read_text()
    params = triaxial_params(idata)
    assert len(params) == 8 and traced == params
    assert "Traces of all 8 calibrated quantities, in 2 figures of up to 6: " in page
    assert (tmp_path / "figures" / "trace_2.png").exists()


def test_lag1_autocorrelation_against_closed_forms():
    alternating = (-1.0) ** np.arange(10)          # mean 0: -(n - 1)/n
    assert lag1_autocorrelation(alternating) == pytest.approx(-0.9, abs=1e-14)
    assert math.isnan(lag1_autocorrelation(np.ones(5)))
    assert math.isnan(lag1_autocorrelation([1.0, 2.0]))
    rng = np.random.default_rng(5)                 # AR(1), phi = 0.8: sd of r1 ~ 0.006
    x = np.zeros(20_000)
    for t in range(1, x.size):
        x[t] = 0.8 * x[t - 1] + rng.normal()
    assert lag1_autocorrelation(x) == pytest.approx(0.8, abs=0.03)


def test_residuals_are_observed_minus_the_median_curve(tmp_path):
    idata = make_idata(np.random.default_rng(2))
    prog = Programme(idata)
    # observed = the median model curve at the recorded strains + a known pattern
    cd = idata.constant_data
    mask = cd["mask"].values.astype(bool)
    pattern = np.where(np.arange(12) % 2 == 0, 1.0, -1.0)
    for i in range(2):
        median_q = np.interp(cd["e1_obs"].values[i], prog.e1[i], prog.q[1, i])
        cd["q_kPa"].values[i] = np.where(mask[i], median_q + 5.0 * pattern, 0.0)
    rows = {(r["test"], r["channel"]): r for r in residuals(Programme(idata))}
    assert set(rows) == {("D200", "q"), ("D200", "eps_v"), ("U600", "q"), ("U600", "u")}
    assert np.allclose(rows["D200", "q"]["residual"], 5.0 * pattern, atol=1e-9)
    assert np.allclose(rows["U600", "q"]["residual"], 5.0 * pattern[:10], atol=1e-9)
    assert rows["D200", "q"]["lag1"] == pytest.approx(-11 / 12, abs=1e-9)
    assert rows["U600", "q"]["lag1"] == pytest.approx(-9 / 10, abs=1e-9)
    # noise sd: the replicates carry 0.02 x scale_q of standard normal noise
    for i, test in enumerate(TESTS):
        sd = 0.02 * cd["scale_q"].values[i]
        assert rows[test, "q"]["sd"] == pytest.approx(sd, rel=0.1)
    page = dict(triaxial_sections(idata, tmp_path))[
        "Residuals: observed minus the posterior median model"]
    assert 'alt="triaxial_residuals"' in page
    assert "<td>-0.92</td>" in page and "<td>-0.90</td>" in page
    assert page.count("<tr>") == 5                 # header + 4 test-channel rows


def test_cleaning_records_are_listed(tmp_path):
    records = [{"path": "/lab/machine/data/dobrany_D50.tsv", "line": 188,
                "rule": "repeated reading", "action": "merged",
                "detail": "6 rows at axial strain 24.13 %"},
               {"path": "/lab/machine/data/dobrany_D50.tsv", "line": 97,
                "rule": "backward strain step within 0.002 %", "action": "dropped",
                "detail": "0.2413 % after 0.2426 %"}]
    idata = make_idata(np.random.default_rng(3),
                       attrs_extra={"cleaning": json.dumps(records)})
    page = dict(triaxial_sections(idata, tmp_path))["Data cleaning"]
    assert "2 row(s) changed" in page and "/lab/machine" not in page
    cells = re.findall(r"<td[^>]*>(.*?)</td>", page)
    assert cells[:5] == ["dobrany_D50.tsv", "188", "repeated reading", "merged",
                         "6 rows at axial strain 24.13 %"]
    assert cells[5:8] == ["dobrany_D50.tsv", "97", "backward strain step within 0.002 %"]
    clean = dict(triaxial_sections(make_idata(np.random.default_rng(3)), tmp_path))
    assert "No rows were dropped or merged" in clean["Data cleaning"]


IDENTIFICATION = {
    "parameters": FREE, "groups": ["D200", "U600", "all drained", "all undrained",
                                   "isotropic", "all"], "at": "posterior mean",
    #                 G0    lam   M     N
    "contraction": [[0.70, 0.10, 0.90, 0.20],
                    [0.60, 0.20, 0.10, 0.10],
                    [0.70, 0.10, 0.90, 0.60],
                    [0.60, 0.20, 0.10, 0.10],
                    [0.00, 0.99, 0.00, 0.30],
                    [0.80, 0.99, 0.90, 0.45]],
    "posterior_log_contraction": [0.0, 0.99, 0.9, 0.9]}


def test_identified_by_is_computed_from_the_file(tmp_path):
    rng = np.random.default_rng(4)
    idata = make_idata(rng, attrs_extra={"identification": json.dumps(IDENTIFICATION)})
    lam = idata.posterior["lam"].values
    # N correlated with lam at about -0.99 (in log space): a run-time finding
    z = (np.log(lam) - np.log(lam).mean()) / np.log(lam).std()
    w = rng.standard_normal(lam.shape)
    idata.posterior["N"] = (("chain", "draw"),
                            2.05 * np.exp(0.01 * (-0.99 * z + math.sqrt(1 - 0.99**2) * w)))
    page = dict(triaxial_sections(idata, tmp_path))["Parameters: truth, intervals and contraction"]
    rows = _rows(page)
    by = {name: rows[name]["identified by (computed)"] for name in FREE}
    assert by["G0"].startswith("each test alone (0.60-0.70)")
    assert "barely contracted: 0.00" in by["G0"]
    assert by["lam"].startswith("isotropic 0.99; correlated with N at r = -0.99")
    assert by["M"] == "D200 0.90"
    assert by["N"].startswith("only all drained together 0.60; correlated with lam")
    assert rows["sigma_q"]["identified by (computed)"] == "&mdash;"
    assert rows["G0"]["meaning"] == "elastic shear modulus constant (Richart)"
    assert "initial slope" not in page           # no hand-written beliefs
    section = dict(triaxial_sections(idata, tmp_path))["Identifiability"]
    assert "computed when this report was built" in section
    assert "lam and N correlate at r = -0.99" in section
    assert "remedy: give N a LogNormal prior" in section     # N was sampled directly
    assert "G0 barely contracted" in section and "bender-element" in section


def test_stored_identifiability_record_is_shown(tmp_path):
    record = {"correlated_pairs": [["G0", "H0", -0.99]], "weak_contraction": [],
              "uninformed": [[["G0", "H0"], "G0 and H0 correlate", "fix G0"]],
              "warnings": ["G0 and H0 correlate at r = -0.990; remedy: fix G0 (e.g. from a "
                           "bender-element or small-strain test) or reparameterise as G0*H0"]}
    idata = make_idata(np.random.default_rng(5),
                       attrs_extra={"identifiability": json.dumps(record)})
    sections = dict(triaxial_sections(idata, tmp_path))
    assert "1 finding(s)." in sections["Identifiability"]
    assert "reparameterise as G0*H0</li>" in sections["Identifiability"]
    rows = _rows(sections["Parameters: truth, intervals and contraction"])
    assert rows["G0"]["identified by (computed)"] == "correlated with H0 at r = -0.99"


def test_e_lnp_measured_end_states(tmp_path):
    idata = make_idata(np.random.default_rng(6))
    prog, theta = Programme(idata), median_params(idata)
    p_end, e_end, given = measured_end_states(prog, theta)
    assert not given.any() and np.isnan(p_end[1]) and np.isnan(e_end[1])  # U600 undrained
    # e_s0 on the ICL through e_init (T8.4), written out here
    N, lam = theta["N"], theta["lam"]
    p_icl = (N / 0.35) ** (1 / lam)
    e_s0 = N * (200.0 + p_icl) ** -lam
    _, q_o, eps_o = prog.obs[0]
    assert e_end[0] == pytest.approx(e_s0 - (1 + e_s0) * eps_o[-1], rel=1e-12)
    assert p_end[0] == pytest.approx(200.0 + q_o[-1] / 3, rel=1e-12)
    fig, caption = e_lnp_figure(prog, theta)
    labels = fig.axes[0].get_legend_handles_labels()[1]
    assert "measured end of a drained test" in labels
    assert "Stars: measured end-of-test states" in caption and "ICL through e_init" in caption
    assert "Isotropic compression data" in caption and "Oedometer" not in caption
    # e at the start of shear given in the file: e_s0 is that value
    shear = make_idata(np.random.default_rng(6), e_shear=[0.31, np.nan])
    p2, e2, given2 = measured_end_states(Programme(shear), theta)
    assert given2.tolist() == [True, False]
    assert e2[0] == pytest.approx(0.31 - 1.31 * eps_o[-1], rel=1e-12)
    assert "given in the file" in e_lnp_figure(Programme(shear), theta)[1]


def test_e_lnp_oedometer_without_isotropic_data(tmp_path):
    from scipy.optimize import brentq

    idata = make_idata(np.random.default_rng(7), isotropic=False, oedometer=True,
                       attrs_extra={"k0": "jaky"})
    prog, theta = Programme(idata), median_params(idata)
    assert prog.iso is None and prog.oed is not None
    sections = dict(triaxial_sections(idata, tmp_path))
    caption = sections["e - ln p: compression lines and end-of-test states"]
    assert "Isotropic" not in caption and "isotropic" not in caption
    assert "Oedometer loading points" in caption and "Jaky" in caption
    assert "Hollow diamonds: unloading points, not in the likelihood" in caption
    # the points sit at p = sigma_v (1 + 2 K0)/3 with Jaky's K0 = 1 - sin phi_cs of the
    # median M (phi_cs solved here from M = 6 sin phi/(3 - sin phi))
    phi = brentq(lambda f: 6 * math.sin(f) / (3 - math.sin(f)) - theta["M"], 0.1, 1.2)
    k0 = 1 - math.sin(phi)
    fig, _ = e_lnp_figure(prog, theta, (k0, "K0"))
    lines = {ln.get_label(): ln for ln in fig.axes[0].get_lines()}
    load = lines["oedometer loading (observed)"]
    sv = OEDOMETER["oed_sigma_v_kPa"][1][0]
    assert np.allclose(load.get_xdata(), sv * (1 + 2 * k0) / 3, rtol=1e-12)
    unload = lines["oedometer unloading: not in the likelihood"]
    assert unload.get_markerfacecolor() == "none" and len(unload.get_xdata()) == 3
    facts = _facts_table(sections["Run facts"])
    assert facts["K0 of the oedometer loading branch"] == "Jaky, 1 - sin phi_cs from M"
    # the NetCDF round trip keeps it reportable
    path = tmp_path / "posterior.nc"
    idata.to_netcdf(path)
    assert write_report(az.from_netcdf(path), tmp_path / "r", None).exists()


def test_report_module_does_not_import_jax():
    code = ("import sys, bayesgran.report.kinds, bayesgran.report.triaxial; "
            "sys.exit('jax' in sys.modules)")
    assert subprocess.run([sys.executable, "-c", code], check=False).returncode == 0


def test_readable_values_and_paths():
    from bayesgran.report._html import display_path, meta_value, readable

    assert readable("{}") == "none" and readable([]) == "none"
    assert readable("('G0', 'M')") == "G0, M" and readable(("a", 2)) == "a, 2"
    assert readable('{"mu": 0.1, "a": 1.0}') == "mu = 0.1, a = 1"
    assert readable(np.int64(1), "complete") == readable(True) == "yes"
    assert readable("False") == readable(np.bool_(False)) == "no"
    assert readable(61.25, "run_seconds") == "61.25 s"
    assert readable(321.5, "sampling_time") == "321.5 s = 5.36 min"
    assert readable("a (b)") == "a (b)" and meta_value("x < y") == "x &lt; y"
    base = "/home/someone/bg/models"
    assert display_path("/home/someone/bg/models/s.toml", base) == "s.toml"
    assert display_path("/home/someone/bg/data/d.csv", base) == "../data/d.csv"
    assert display_path("/mnt/lab/d.csv", base) == "d.csv"      # far away: the name
    assert display_path("data/d.csv", base) == "data/d.csv"     # relative: as recorded
    assert readable("/home/someone/bg/data/d.csv", "data_file", base) == "../data/d.csv"


def test_provenance_paths_are_shown_relative_to_the_scene(tmp_path):
    from bayesgran.report.provenance import provenance_section

    idata = make_idata(np.random.default_rng(8), attrs_extra={
        "prov_scene_file": "/home/someone/bg/models/s.toml", "prov_scene_sha256": "ab12",
        "prov_data_file_data": "/home/someone/bg/data/d.csv", "prov_data_sha256_data": "cd34",
        "prov_working_dir": "/home/someone/bg", "prov_command": "bayesgran run models/s.toml"})
    page = provenance_section(idata, "<h2>Provenance</h2>")
    visible = re.sub(r"<[^>]+>", "|", page)
    assert "/home/someone" not in visible
    assert "|s.toml|" in visible and "|../data/d.csv|" in visible
    assert "bayesgran run models/s.toml (|bg|)" in visible
    assert 'title="/home/someone/bg/data/d.csv"' in page    # the recorded path kept
