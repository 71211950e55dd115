"""Tests of bayesgran.report: the HTML report and the PSD band plot, on a small
synthetic InferenceData laid out as ``bayesgran.inference.calibrate`` writes it."""

from __future__ import annotations

import base64
import re

import matplotlib.pyplot as plt
import numpy as np
import pytest
import xarray as xr
from scipy.special import ndtri

from bayesgran._arviz import az
from bayesgran.psd.grading import grading_indices
from bayesgran.psd.models import get_model
from bayesgran.report import build_report, plot_psd_bands

SIEVES = np.array([0.075, 0.15, 0.3, 0.6, 1.18, 2.0])
DMAX = 2.36
SAMPLES = ["A", "B"]
TRUE = {"lambda_p": np.array([1.2, 0.3]), "kappa_p": np.array([0.8, 0.7])}
SECTIONS = ("1. Run", "2. PSD fits", "3. Parameter summary", "Grading indices",
            "4. Sampler diagnostics", "Posterior predictive check")


def _attrs(long_name, units):
    return {"long_name": long_name, "units": units}


def mixed_draws(rng):
    """Standard-normal-like draws (chain 2, draw 50, sample) of lambda_p, kappa_p and
    concentration whose four half-chains hold the same 25 parameter sets in different
    orders, so that R-hat <= 1 exactly (random draws this short often exceed 1.01)."""
    z = ndtri((np.arange(25) + 0.5) / 25)
    base = {"lambda_p": z, "kappa_p": rng.permutation(z), "concentration": rng.permutation(z)}
    order = np.array([[rng.permutation(25) for _ in SAMPLES] for _ in range(4)])
    return {k: v[order].transpose(0, 2, 1).reshape(2, 50, len(SAMPLES))
            for k, v in base.items()}


def make_idata(chain_offset=0.0, divergent=0, comparison=False, missing_sieve=False):
    """2 chains x 50 draws, 2 samples, 6 sieves; ``chain_offset`` shifts chain 1 of
    lambda_p (bad R-hat); ``missing_sieve`` pads sample B's 0.3 mm sieve."""
    rng = np.random.default_rng(1)
    tong = get_model("tong")
    z = mixed_draws(rng)
    theta = {k: v * np.exp(0.03 * z[k]) for k, v in TRUE.items()}
    theta["lambda_p"][1] += chain_offset
    dims = ("chain", "draw", "sample")
    post = {k: (dims, v, {"units": "1"}) for k, v in theta.items()}
    post["concentration"] = (("chain", "draw"), 500 * np.exp(0.2 * z["concentration"][..., 0]),
                             {"units": "1"})
    dmax = np.full(2, DMAX)
    for name, value in grading_indices(tong, theta, dmax).items():
        post[name] = (dims, value, _attrs(name, "mm" if name.startswith("d") else "1"))
    grid = np.geomspace(0.5 * SIEVES[0], DMAX, 40)
    th4 = {k: v[..., None] for k, v in theta.items()}
    model_grid = tong.cdf(grid, th4, dmax[:, None])
    post["passing_model"] = (dims + ("size",), model_grid, _attrs("model passing fraction", "1"))
    noise = lambda a: np.clip(a + 0.02 * rng.standard_normal(a.shape), 0, 1)  # noqa: E731
    present = np.ones((2, SIEVES.size), bool)
    present[1, 2] = not missing_sieve
    rep = np.where(present, noise(tong.cdf(SIEVES, th4, dmax[:, None])), np.nan)
    true = {k: v[:, None] for k, v in TRUE.items()}
    observed = np.where(present, tong.cdf(SIEVES, true, dmax[:, None]), np.nan)
    coords = {"chain": [0, 1], "draw": np.arange(50), "sample": SAMPLES, "sieve": SIEVES,
              "size": grid}
    groups = {
        "posterior": xr.Dataset(post, coords=coords),
        "posterior_predictive": xr.Dataset(
            {"passing": (dims + ("sieve",), rep), "passing_grid": (dims + ("size",),
                                                                   noise(model_grid))},
            coords=coords),
        "sample_stats": xr.Dataset(
            {"diverging": (("chain", "draw"), np.arange(100).reshape(2, 50) < divergent)},
            coords=coords),
        "observed_data": xr.Dataset(
            {"passing_obs": (("sample", "sieve"), observed,
                             _attrs("observed passing fraction", "1"))}, coords=coords),
        "constant_data": xr.Dataset(
            {"size_mm": (("sample", "sieve"), np.where(present, SIEVES, np.nan)),
             "dmax": ("sample", dmax)}, coords=coords,
            attrs={"spec_model": "tong", "spec_likelihood": "dirichlet_multinomial",
                   "resolution": 1e-3}),
    }
    if comparison:
        groups["model_comparison"] = xr.Dataset(
            {"rank": ("psd_model", [0, 1]), "elpd_loo": ("psd_model", [-40.0, -55.0]),
             "p_loo": ("psd_model", [3.1, 2.2]), "elpd_diff": ("psd_model", [0.0, 15.0]),
             "weight": ("psd_model", [0.95, 0.05]), "se": ("psd_model", [4.0, 5.0]),
             "dse": ("psd_model", [0.0, 3.0]), "warning": ("psd_model", [False, True])},
            coords={"psd_model": ["tong", "ggsm"]}, attrs={"ic": "loo", "scale": "log"})
    return az.InferenceData(**groups)


def html_text(path):
    return path.read_text(encoding="utf-8")


@pytest.fixture(scope="module")
def good_report(tmp_path_factory):
    out = tmp_path_factory.mktemp("good")
    return build_report(make_idata(), out), out


def test_report_files_and_sections(good_report):
    path, out = good_report
    assert path == out / "report.html" and path.is_file()
    text = html_text(path)
    for heading in SECTIONS:
        assert heading in text
    assert "Model comparison" not in text
    for absent in ("Breakage indices", "Internal stability", "Evolution law"):
        assert absent not in text  # sections only for results that have their variables
    images = re.findall(r'src="data:image/png;base64,([A-Za-z0-9+/=]+)"', text)
    assert len(images) == 4
    assert all(base64.b64decode(img).startswith(b"\x89PNG") for img in images)
    assert sorted(p.name for p in (out / "figures").iterdir()) == [
        "pair.png", "ppc.png", "psd.png", "trace.png"]
    assert plt.get_fignums() == []


def test_report_tables(good_report):
    text = html_text(good_report[0])
    for label in ("lambda_p[A]", "kappa_p[B]", "concentration", "d10[A]", "Cc[B]"):
        assert f">{label}<" in text
    assert "least squares" in text
    assert "sieve data, linear in log d (scene)" in text and "sieve data, linear in d" in text
    assert "Agreement with the data" in text
    assert "0 divergent transitions" in text
    assert "r_hat &gt; 1.01" not in text
    assert "observed sieve points" in text and "90 % posterior predictive" in text


def test_report_flags_and_model_comparison(tmp_path):
    idata = make_idata(chain_offset=0.5, divergent=3, comparison=True)
    text = html_text(build_report(idata, tmp_path, title="Bad & unconverged"))
    assert "<h1>Bad &amp; unconverged</h1>" in text
    assert "r_hat &gt; 1.01" in text and "lambda_p[A]" in text
    assert 'class="flag"' in text
    assert "3 divergent transitions" in text and "target_accept" in text
    assert "5. Model comparison" in text and ">ggsm<" in text and "ic: loo" in text
    assert (tmp_path / "figures" / "model_comparison.png").is_file()
    assert len(re.findall(r"data:image/png;base64,", text)) == 5


@pytest.mark.parametrize("missing", [False, True])
def test_plot_psd_bands_points(missing):
    idata = make_idata(missing_sieve=missing)
    ax = plot_psd_bands(idata, "B")
    observed = [line for line in ax.get_lines() if line.get_label().startswith("observed")]
    assert len(observed) == 1
    x, y = observed[0].get_data()
    assert len(x) == SIEVES.size - missing + 1
    assert x[-1] == DMAX and y[-1] == 100.0
    assert ax.get_xscale() == "log" and ax.get_ylim() == (0.0, 100.0)
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert any(t.startswith("least-squares fit") for t in labels)
    assert plot_psd_bands(idata, 0).get_title() == "sample A"


def test_per_sample_figures_are_paged(tmp_path):
    """Hundreds of curves give pages of PANELS_PER_PAGE panels, not one huge image."""
    from matplotlib.figure import Figure

    from bayesgran.report._html import PANELS_PER_PAGE, Figures

    assert PANELS_PER_PAGE == 12
    drawn = []

    def draw(labels):
        drawn.append(list(labels))
        return Figure(figsize=(1, 1))

    labels = [f"S{i}" for i in range(30)]
    html = Figures(tmp_path / "many").embed_pages("psd", draw, labels, "Cap.")
    assert drawn == [labels[:12], labels[12:24], labels[24:]]
    assert sorted(p.name for p in (tmp_path / "many").iterdir()) == [
        "psd_1.png", "psd_2.png", "psd_3.png"]
    assert html.count("<figure>") == 3 and "Cap. Page 3 of 3: S24 to S29." in html
    html = Figures(tmp_path / "few").embed_pages("psd", draw, labels[:5], "Cap.")
    assert [p.name for p in (tmp_path / "few").iterdir()] == ["psd.png"]
    assert drawn[-1] == labels[:5] and "Page" not in html


def test_report_of_a_result_in_the_earlier_layout():
    """make_idata keeps passing_model in the posterior and passing_grid in the posterior
    predictive, as results written before the predictive groups were thinned did."""
    from bayesgran.report.results import grid_curves

    idata = make_idata()
    assert "predictions" not in idata.groups()
    assert grid_curves(idata, "passing_model").dims[-1] == "size"
    assert grid_curves(idata, "passing_grid") is not None
    with pytest.raises(KeyError, match="passing_law"):
        grid_curves(idata, "passing_law")
