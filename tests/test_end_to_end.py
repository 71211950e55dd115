"""The default scene end to end, through the console entry point, as a new user runs it."""

import subprocess
import sys

import pytest

from bayesgran._arviz import az
from bayesgran.cli import main
from bayesgran.inference.calibrate import PREDICTIVE_DRAWS

DEMO = "models/demo.toml"


@pytest.fixture(scope="module")
def demo_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("demo")
    assert main(["run", DEMO, "--out", str(out), "--quiet"]) == 0
    return out


@pytest.mark.slow
def test_demo_writes_a_posterior_arviz_opens(demo_run):
    idata = az.from_netcdf(demo_run / "posterior.nc")
    for group in ("posterior", "posterior_predictive", "predictions", "observed_data",
                  "constant_data", "log_likelihood", "sample_stats"):
        assert group in idata.groups(), group
    post = idata.posterior
    assert post["lambda_p"].dims == ("chain", "draw", "sample")
    assert post["d60"].attrs["units"] == "mm"
    assert idata.posterior_predictive["passing"].dims[-2:] == ("sample", "sieve")
    # the curves on the size grid, and the replicates, at PREDICTIVE_DRAWS draws in float32
    for name in ("passing_model", "passing_grid"):
        da = idata.predictions[name]
        assert da.dims == ("chain", "draw", "sample", "size") and da.dtype == "float32"
        assert name not in post and name not in idata.posterior_predictive
    for da in (idata.predictions, idata.posterior_predictive):
        kept = da["draw"].values
        assert set(kept) <= set(post["draw"].values)
        assert da.sizes["chain"] * kept.size == PREDICTIVE_DRAWS
    # one LOO term per observed sieve (every sieve of the demo curve below dmax)
    ll = idata.log_likelihood["retained"]
    assert ll.dims == ("chain", "draw", "point") and set(ll["point_sample"].values) == {
        "VS=20MPa"}
    assert ll.sizes["point"] == int(idata.constant_data["present"].sum())
    assert ll.dtype == "float32" and post["d60"].dtype == "float32"   # compact storage
    assert idata.constant_data["size_mm"].attrs["units"] == "mm"
    # the demo curve was generated with lambda_p = 0.471, kappa_p = 0.676 (table 3.1)
    lam = post["lambda_p"].quantile([0.05, 0.95]).values
    kap = post["kappa_p"].quantile([0.05, 0.95]).values
    assert lam[0] < 0.471 < lam[1] and kap[0] < 0.676 < kap[1]
    assert float(az.rhat(post[["lambda_p", "kappa_p"]]).to_array().max()) < 1.01
    assert int(idata.sample_stats["diverging"].sum()) == 0
    comparison = idata["model_comparison"]
    assert str(comparison["psd_model"].values[0]) == "tong"


@pytest.mark.slow
def test_demo_report_and_rebuild_from_the_file_alone(demo_run, tmp_path):
    html = (demo_run / "report.html").read_text()
    assert "data:image/png;base64," in html and "Model comparison" in html
    code = subprocess.run([sys.executable, "-m", "bayesgran.cli", "report",
                           str(demo_run / "posterior.nc"), "--out", str(tmp_path)],
                          capture_output=True, text=True, timeout=300)
    assert code.returncode == 0, code.stderr
    assert (tmp_path / "report.html").stat().st_size > 10_000


@pytest.mark.slow
def test_rerun_refuses_to_overwrite(demo_run):
    before = (demo_run / "posterior.nc").read_bytes()
    assert main(["run", DEMO, "--out", str(demo_run), "--quiet"]) == 3
    assert (demo_run / "posterior.nc").read_bytes() == before
