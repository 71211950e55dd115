"""Tests of the triaxial report (``bayesgran.report.triaxial``) on a small synthetic
InferenceData laid out as ``bayesgran.inference.triaxial.calibrate_triaxial`` writes it
(no sampling, no JAX): 2 chains x 500 draws, one drained and one undrained test, one
isotropic compression test."""

from __future__ import annotations

import json
import re
import subprocess
import sys

import numpy as np
import pytest
import xarray as xr

from bayesgran._arviz import az
from bayesgran.constitutive import model as cm
from bayesgran.report.kinds import build_kind_report
from bayesgran.report.triaxial import (
    parameter_summary,
    run_facts,
    triaxial_params,
    triaxial_sections,
)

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


def make_idata(rng, truth=TRUTH, old_layout=False):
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
             "run_seconds": 321.5, "divergences": 3}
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
        predictions=xr.Dataset(pred, coords={"test": TESTS, "iso_test": ["ICL"]}),
        constant_data=xr.Dataset(constant, coords={"test": TESTS, "iso_test": ["ICL"]}))


@pytest.fixture
def idata(tmp_path):
    """The synthetic result after a round trip through NetCDF (the report's input)."""
    path = tmp_path / "posterior.nc"
    make_idata(np.random.default_rng(0)).to_netcdf(path)
    return az.from_netcdf(path)


def _rows(page: str) -> dict[str, list[str]]:
    """The rows of the parameter table, by parameter name: the cell texts."""
    tab = re.search(r'<table class="params">(.*?)</table>', page, re.DOTALL).group(1)
    head = re.findall(r"<th[^>]*>(.*?)</th>", tab)
    rows = {}
    for tr in re.findall(r"<tr>(.*?)</tr>", tab.split("</thead>")[1], re.DOTALL):
        cells = [re.sub(r"<[^>]+>", "", c) for c in re.findall(r"<td[^>]*>(.*?)</td>", tr)]
        rows[cells[0]] = dict(zip(head, cells))
    return rows


def test_report_has_sections_figures_and_parameter_table(tmp_path, idata):
    out = tmp_path / "report"
    path = build_kind_report(idata, out, "synthetic triaxial")
    page = path.read_text()
    for heading in ("Triaxial tests: observed curves and posterior predictive bands",
                    "e - ln p: compression lines and end-of-test states",
                    "Parameters: truth, intervals and contraction", "Run facts", "Traces"):
        assert f"<h2>{heading}</h2>" in page
    for name in ("triaxial_paths", "triaxial_e_lnp", "trace"):
        png = (out / "figures" / f"{name}.png").read_bytes()
        assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 20_000
        assert f'alt="{name}"' in page
    assert page.count("data:image/png;base64,") == 3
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
    assert "1 means the data alone fix" in page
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


def test_run_facts(tmp_path, idata):
    facts = run_facts(idata)
    assert (facts["chains"], facts["draws"]) == (CHAINS, DRAWS)
    assert facts["divergences"] == 3
    assert facts["simulations"] == 7 * CHAINS * DRAWS and facts["simulation_failures"] == 10
    assert facts["r_hat_max"] < 1.02 and facts["ess_bulk_min"] > 100
    assert facts["rtol"] == 1e-6 and facts["sampler"] == "NUTS (pymc)"
    page = dict(triaxial_sections(idata, tmp_path))["Run facts"]
    assert "7000 (10)" in page and "2 &times; 500" in page and "321.5 s" in page
    assert "adaptive Dormand-Prince 5(4) at rtol 1e-6" in page
    assert "benchmarks/work_precision.py" in page
    assert "11 evaluations from 16 starts" in page and "-120.25, -1500.5" in page
    assert "predictive draws (failed test simulations)</td><td>30 (1)" in page


def test_failed_predictive_draw_is_left_out_of_the_bands(tmp_path, idata):
    from bayesgran.report.triaxial import _Programme

    prog = _Programme(idata)
    assert prog.failed == 1 and np.all(np.isfinite(prog.q)) and np.all(np.isfinite(prog.p))
    q = idata.predictions["q"].values[0, :, 1]
    ok = np.arange(S) != 4
    assert np.allclose(prog.q[1, 1], np.median(q[ok], axis=0))


def test_older_layout_and_unknown_truth(tmp_path):
    idata = make_idata(np.random.default_rng(1), truth=None, old_layout=True)
    page = build_kind_report(idata, tmp_path, None).read_text()
    rows = _rows(page)
    assert "truth" not in rows["M"] and "90 % covers truth" not in rows["M"]
    assert all(r["truth"] is None and r["covered"] is None for r in parameter_summary(idata))
    assert (tmp_path / "figures" / "triaxial_e_lnp.png").exists()


def test_report_module_does_not_import_jax():
    code = ("import sys, bayesgran.report.kinds, bayesgran.report.triaxial; "
            "sys.exit('jax' in sys.modules)")
    assert subprocess.run([sys.executable, "-c", code], check=False).returncode == 0
