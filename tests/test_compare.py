"""Model comparison in one table (issue 6): PSIS-LOO for every fit, and the log evidence
with the log Bayes factor where SMC was run."""

from __future__ import annotations

import json
import warnings
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import xarray as xr

from bayesgran._arviz import az
from bayesgran.inference.compare import comparison_dataset, compare_models, with_evidence
from bayesgran.inference.store import read_netcdf, write_netcdf
from bayesgran.kinds import load_data
from bayesgran.report import build_report
from bayesgran.scene import load_scene

DATA = Path(__file__).resolve().parents[1] / "data"


def _fit(log_marginal_likelihood=None):
    """An InferenceData with only the sample_stats the table reads."""
    stats = {"diverging": (("chain", "draw"), np.zeros((2, 3), dtype=bool))}
    if log_marginal_likelihood is not None:
        stats = {"log_marginal_likelihood": ("chain", np.asarray(log_marginal_likelihood))}
    return az.InferenceData(sample_stats=xr.Dataset(stats))


def _loo_table(names):
    n = len(names)
    return pd.DataFrame({"rank": range(n), "elpd_loo": -10.0 - np.arange(n),
                         "p_loo": np.full(n, 2.0), "elpd_diff": np.arange(n, dtype=float),
                         "weight": np.full(n, 1.0 / n), "se": np.ones(n), "dse": np.ones(n),
                         "warning": [False] * n, "scale": ["log"] * n}, index=names)


def test_evidence_columns_and_bayes_factor_against_the_best():
    fits = {"tong": _fit([-50.0, -50.2]), "ggsm": _fit([-53.0, -52.8]),
            "fredlund": _fit()}  # NUTS: no evidence
    table = with_evidence(_loo_table(list(fits)), fits)
    assert table.loc["tong", "log_evidence"] == pytest.approx(-50.1)
    assert table.loc["ggsm", "log_evidence_sd"] == pytest.approx(np.std([-53.0, -52.8], ddof=1))
    assert table.loc["tong", "log_bayes_factor"] == 0.0
    assert table.loc["ggsm", "log_bayes_factor"] == pytest.approx(-2.8)
    assert np.isnan(table.loc["fredlund", ["log_evidence", "log_bayes_factor"]]).all()
    assert list(table["elpd_loo"]) == [-10.0, -11.0, -12.0]  # the LOO columns untouched


def test_without_smc_the_table_has_no_evidence():
    fits = {"tong": _fit(), "ggsm": _fit()}
    table = with_evidence(_loo_table(list(fits)), fits)
    assert "log_evidence" not in table
    ds = comparison_dataset(table)
    assert "log_evidence" not in ds and "evidence" not in ds.attrs


def test_comparison_dataset_keeps_the_whole_table():
    fits = {"tong": _fit([-50.0]), "ggsm": _fit([-53.0])}
    table = with_evidence(_loo_table(list(fits)), fits)
    table["pareto_k_max"] = [0.4, 0.9]
    ds = comparison_dataset(table)
    assert list(ds.psd_model.values) == ["tong", "ggsm"]
    for col in ("elpd_loo", "se", "p_loo", "weight", "pareto_k_max", "log_evidence",
                "log_evidence_sd", "log_bayes_factor"):
        assert ds[col].dims == ("psd_model",)
    np.testing.assert_array_equal(ds["log_bayes_factor"].values, [0.0, -3.0])
    assert np.isnan(ds["log_evidence_sd"].values).all()  # one chain: no sd
    assert "largest" in ds.attrs["evidence"]


SCENE = f"""
[data]
path = "{DATA}/bard1993_synthetic.csv"
samples = ["VS=20MPa"]
[sampler]
method = "smc"
draws = 300
chains = 2
cores = 1
random_seed = 7
[compare]
models = ["tong", "ggsm"]
"""


@pytest.mark.slow
def test_smc_comparison_table_of_a_tiny_scene(tmp_path):
    path = tmp_path / "tiny.toml"
    path.write_text(SCENE, encoding="utf-8")
    scene = load_scene(path)
    sampler = replace(scene.sampler, progressbar=False)
    table, fits = compare_models(load_data(scene), ["tong", "ggsm"], scene.spec, sampler)
    assert set(table.index) == {"tong", "ggsm"}
    for name, fit in fits.items():
        lml = fit.sample_stats["log_marginal_likelihood"].values
        assert table.loc[name, "log_evidence"] == pytest.approx(lml.mean())
        with warnings.catch_warnings():  # high Pareto k: the table's warning column
            warnings.simplefilter("ignore", UserWarning)
            loo = az.loo(fit, var_name="retained")
        assert table.loc[name, "elpd_loo"] == pytest.approx(loo.elpd_loo)
        assert np.isfinite(table.loc[name, "pareto_k_max"])
        verdict = json.loads(fit.posterior.attrs["verdict"])
        inside, n = verdict["coverage_total"]
        assert table.loc[name, "coverage"] == pytest.approx(inside / n)
        assert 0 <= table.loc[name, "indices_agree"] <= 1
    assert table["log_bayes_factor"].max() == 0.0
    assert (table["log_evidence_sd"] > 0).all()
    idata = fits["tong"]
    idata.add_groups(model_comparison=comparison_dataset(table), warn_on_custom_groups=False)
    back = read_netcdf(write_netcdf(idata, tmp_path / "posterior.nc"))
    ds = back["model_comparison"]
    assert {"elpd_loo", "pareto_k_max", "coverage", "indices_agree", "log_evidence",
            "log_bayes_factor"} <= set(ds)
    html = build_report(back, tmp_path / "report").read_text(encoding="utf-8")
    assert "log_bayes_factor" in html and "sequential Monte Carlo" in html
    assert "pareto_k_max" in html


@pytest.mark.slow
def test_smc_scene_runs_from_the_command_line(tmp_path):
    """``bayesgran run`` of an SMC scene (no sample_stats.diverging) writes and reports."""
    from bayesgran.cli import main
    from bayesgran.inference.store import read_netcdf

    path = tmp_path / "tiny.toml"
    path.write_text(SCENE.replace("chains = 2", "chains = 1"), encoding="utf-8")
    assert main(["run", str(path), "--out", str(tmp_path / "out"), "--quiet"]) == 0
    idata = read_netcdf(tmp_path / "out" / "posterior.nc")
    assert "divergences" not in idata.posterior.attrs
    assert "log_marginal_likelihood" in idata.sample_stats
    assert "log_evidence" in idata.model_comparison
    assert (tmp_path / "out" / "report.html").is_file()
