"""Synthetic-data recovery (fast subset) and model selection on synthetic data.

The full recovery study is benchmarks/recovery_study.py; this subset keeps CI short.
"""

import numpy as np
import pytest

from bayesgran.inference.psd_spec import CalibrationSpec
from bayesgran.inference.sampler import SamplerSettings
from bayesgran.inference.compare import compare_models
from bayesgran.inference.recovery import recovery_study, simulate_curves

SIZES = [0.063, 0.075, 0.15, 0.212, 0.3, 0.425, 0.6, 0.85, 1.18, 1.7, 2.0]
DMAX = 2.36
FAST = SamplerSettings(draws=300, tune=400, chains=4, cores=2, progressbar=False,
                       random_seed=7)


def _truths(n, seed):
    rng = np.random.default_rng(seed)
    logu = lambda lo, hi: float(np.exp(rng.uniform(np.log(lo), np.log(hi))))
    return [{"lambda_p": logu(0.1, 8.0), "kappa_p": logu(0.4, 2.5),
             "concentration": logu(300.0, 5000.0)} for _ in range(n)]


@pytest.mark.slow
@pytest.mark.long
def test_tong_90_percent_intervals_cover_the_truth():
    n = 40
    result, idata = recovery_study("tong", _truths(n, 11), SIZES, DMAX, sampler=FAST,
                                   random_seed=3)
    assert idata.posterior["lambda_p"].sizes["sample"] == n
    rate = result["covered"].mean("sample")
    # Binomial(40, 0.9): P(rate < 0.75) ~ 0.4 %; P(rate == 1.0) ~ 1.5 %
    for name in ("lambda_p", "kappa_p", "concentration"):
        assert 0.75 <= float(rate.sel(parameter=name)) <= 1.0, (name, float(rate.sel(parameter=name)))
    # the intervals must also be informative: far narrower than the truth box
    width = np.log(result["upper"] / result["lower"]).sel(parameter="kappa_p").median()
    assert float(width) < 0.3 * np.log(2.5 / 0.4)
    assert result.attrs["divergences"] == 0


@pytest.mark.slow
@pytest.mark.long
@pytest.mark.parametrize("generator, thetas", [
    ("tong", [{"lambda_p": 0.5, "kappa_p": 0.7}, {"lambda_p": 2.0, "kappa_p": 1.2}]),
    ("fredlund", [{"a": 0.3, "n": 3.0, "m": 0.7, "dr": 0.05},
                  {"a": 0.8, "n": 2.0, "m": 1.5, "dr": 0.1}]),
])
def test_loo_picks_the_generating_model(generator, thetas):
    curves = simulate_curves(generator, thetas, SIZES, DMAX, 2000.0, 1e-3, random_seed=5)
    table, fits = compare_models(curves, ["tong", "fredlund"], CalibrationSpec(), FAST)
    assert table.index[0] == generator
    other = "fredlund" if generator == "tong" else "tong"
    # the win is decisive: elpd difference larger than twice its standard error
    assert table.loc[other, "elpd_diff"] > 2 * table.loc[other, "dse"]
    assert set(fits) == {"tong", "fredlund"}
