"""The agreement checks of a PSD run (bayesgran.inference.psd_checks) against values
worked by hand, the informative log-likelihood layout, and the uniform-sand case that
the class floor fixes (a simulated sand with a few oversize grains)."""

import json

import arviz as az
import numpy as np
import pytest
import xarray as xr

from bayesgran.inference.calibrate import calibrate, informative_log_likelihood
from bayesgran.inference.psd_spec import CalibrationSpec
from bayesgran.inference.sampler import SamplerSettings
from bayesgran.inference.psd_checks import (index_agreement, predictive_coverage,
                                            psd_verdict, verdict_lines)
from bayesgran.inference.sieve import class_probabilities, sieve_arrays, simulate_passing
from bayesgran.io import sieve_curve
from bayesgran.psd.grading import sieve_indices, sieve_quantile
from bayesgran.psd.models import MODELS

SIZES = np.array([0.1, 1.0, 10.0])
PASSING = np.array([0.2, 0.5, 0.9])


def test_linear_interpolation_in_size_by_hand():
    """35 % lies halfway between 0.1 mm (20 %) and 1 mm (50 %): 0.55 mm linear in d
    (arithmetic mean) against sqrt(0.1) = 0.316 mm linear in log d (geometric mean);
    60 % a quarter of the way from 1 to 10 mm: 3.25 mm against 10^0.25 = 1.78 mm."""
    got = sieve_quantile(SIZES, PASSING, [0.35, 0.6], interp="linear")
    np.testing.assert_allclose(got, [0.55, 3.25], rtol=1e-14)
    with pytest.raises(ValueError, match="interp"):
        sieve_quantile(SIZES, PASSING, 0.5, interp="cubic")


def test_the_two_readings_differ_by_a_few_per_cent_on_a_real_grading():
    """On the Dobrany grading (sieve sizes halving) the two conventions differ by a few
    per cent, the reading linear in d the larger (arithmetic >= geometric mean)."""
    size = np.array([0.125, 0.25, 0.5, 1.0, 2.0, 4.0, 8.0, 16.0])
    passing = np.array([9.597, 19.99, 55.03, 87.68, 96.29, 97.98, 98.95, 100.0]) / 100
    log, lin = sieve_indices(size, passing, "log"), sieve_indices(size, passing, "linear")
    for name in ("d10", "d30", "d60"):
        assert 1.0 < lin[name] / log[name] < 1.1
    coarse = sieve_indices(size[1:], passing[1:], "linear")  # finest sieve passes 20 %
    assert np.isnan(coarse["d10"]) and np.isfinite(coarse["d30"])


def _idata(d10_draws, rep, obs, size, dmax=2.0):
    """A minimal result: posterior d10 draws (chain, draw), replicated and observed
    passing (sample 'a', sieves ``size``)."""
    n_chain, n_draw = d10_draws.shape
    coords = {"chain": np.arange(n_chain), "draw": np.arange(n_draw), "sample": ["a"],
              "sieve": size}
    post = xr.Dataset({"d10": (("chain", "draw", "sample"), d10_draws[..., None])},
                      coords=coords)
    pp = xr.Dataset({"passing": (("chain", "draw", "sample", "sieve"), rep)}, coords=coords)
    od = xr.Dataset({"passing_obs": (("sample", "sieve"), obs[None])}, coords=coords)
    cd = xr.Dataset({"size_mm": (("sample", "sieve"), size[None]),
                     "dmax": ("sample", [dmax])}, coords=coords)
    return az.InferenceData(posterior=post, posterior_predictive=pp, observed_data=od,
                            constant_data=cd)


def test_index_agreement_allows_for_either_interpolation():
    """d10 of the curve (0.05 mm 5 %, 0.2 mm 15 %) is 0.1 mm in log d and 0.125 mm in d:
    a posterior interval reaching anywhere into [0.1, 0.125] agrees, one below 0.1 or
    above 0.125 misses."""
    size, obs = np.array([0.05, 0.2, 1.0]), np.array([0.05, 0.15, 0.8])
    rep = np.broadcast_to(obs, (1, 200, 1, 3)).copy()
    log = sieve_quantile(np.append(size, 2.0), np.append(obs, 1.0), 0.1)[0]
    assert log == pytest.approx(0.1)
    assert sieve_quantile(size, obs, 0.1, "linear")[0] == pytest.approx(0.125)
    for centre, status in ((0.120, "brackets"), (0.095, "brackets"), (0.080, "misses"),
                           (0.140, "misses")):
        draws = np.linspace(centre - 0.01, centre + 0.01, 200)[None]
        row, = index_agreement(_idata(draws, rep, obs, size))
        assert row["status"] == status, centre
        assert row["log"] == pytest.approx(0.1) and row["linear"] == pytest.approx(0.125)


def test_coverage_counts_points_inside_the_band_and_the_verdict_names_the_curve():
    """Replicates spread +-0.02 around the model: the point 0.05 above fails; 1 of 3
    points outside is 67 % < 75 %, so the curve fails; the d10 miss is named too."""
    size, obs = np.array([0.05, 0.2, 1.0]), np.array([0.05, 0.15, 0.8])
    model = np.array([0.05, 0.10, 0.8])
    rep = model + np.linspace(-0.02, 0.02, 200)[:, None]
    idata = _idata(np.full((1, 200), 0.3), rep[None, :, None], obs, size)
    assert predictive_coverage(idata) == {"a": (2, 3)}
    verdict = psd_verdict(idata)
    assert not verdict["ok"] and verdict["coverage_total"] == [2, 3]
    reasons = verdict["failing"]["a"]
    assert reasons[0].startswith("2 of 3 sieve points")
    assert any(r.startswith("d10 of the data 0.1 - 0.125 outside") for r in reasons)
    lines = verdict_lines(json.dumps(verdict))
    assert "1 of 1 curve(s) fail the agreement checks" in lines[0]
    assert lines[1].startswith("  a: ")


def test_informative_log_likelihood_drops_padding_and_empty_sieves():
    """Curve b lacks two sieves; curve c passes 0 % at its two finest sieves, so its
    0.075 mm sieve has 0 units above it to split: only the 9 informative terms stay."""
    full = sieve_curve([0.075, 0.15, 0.3, 2.36], [0.05, 0.2, 0.6, 1.0], "a")
    short = sieve_curve([0.15, 2.36, 4.0], [0.1, 0.9, 1.0], "b")
    empty = sieve_curve([0.075, 0.15, 0.3, 2.36], [0.0, 0.0, 0.4, 1.0], "c")
    arr = sieve_arrays([full, short, empty])
    ll = xr.Dataset({"retained": (("chain", "draw", "sample", "sieve"),
                                  np.random.default_rng(0).normal(size=(2, 5, 3, 4)))},
                    coords={"chain": [0, 1], "draw": np.arange(5), "sample": ["a", "b", "c"],
                            "sieve": arr.sieve_mm})
    idata = az.InferenceData(log_likelihood=ll)
    before = ll["retained"].values.copy()
    informative_log_likelihood(idata, arr)
    kept = idata.log_likelihood["retained"]
    assert kept.dims == ("chain", "draw", "point")
    pairs = list(zip(kept["point_sample"].values, kept["point_sieve"].values))
    assert pairs == [("a", 0.075), ("a", 0.15), ("a", 0.3), ("b", 0.15), ("b", 2.36),
                     ("c", 0.15), ("c", 0.3)]
    np.testing.assert_array_equal(kept.values[..., 3], before[:, :, 1, 1].astype(np.float32))


@pytest.mark.slow
def test_uniform_sand_with_oversize_grains_brackets_its_cu_only_with_the_class_floor():
    """A uniform sand (Tong, kappa_p = 2, dmax 4.75 mm: Cu = 2.75) with 0.3 % oversize
    grains between 2.36 and 4.75 mm, where the model holds ~1e-5: without the class floor
    the top class drags kappa_p to ~1 and the 90 % interval of Cu (~4-20) misses the
    truth; with the default floor it brackets it, and the verdict says which is which."""
    psd, theta = MODELS["tong"], {"lambda_p": 0.12, "kappa_p": 2.0}
    sizes = np.array([0.075, 0.15, 0.3, 0.425, 0.6, 0.85, 1.18, 2.36])
    cp = class_probabilities(psd, theta, sizes, 4.75)
    cp[-1] += 0.003
    cp /= cp.sum()
    q10, q60 = psd.quantile(np.array([0.1, 0.6]), theta, 4.75)
    cu_true = q60 / q10
    assert cu_true == pytest.approx(2.748, abs=1e-3)
    curve = sieve_curve(np.append(sizes, 4.75), np.append(simulate_passing(cp, 2000.0,
                                                                          1e-3, 0), 1.0))
    sampler = SamplerSettings(draws=300, tune=300, chains=2, cores=1, random_seed=0,
                              progressbar=False)
    low, high = {}, {}
    for floor in (0.0, None):
        idata = calibrate([curve], CalibrationSpec(class_floor=floor), sampler)
        low[floor], high[floor] = np.quantile(idata.posterior["Cu"].values, [0.05, 0.95])
    assert not low[0.0] <= cu_true <= high[0.0]
    assert low[None] <= cu_true <= high[None]
    assert high[None] - low[None] < 1.0


def test_high_pareto_k_is_a_note_not_a_failure():
    verdict = {"coverage": {"a": [9, 10], "b": [10, 10]}, "coverage_total": [19, 20],
               "pareto_k_max": {"a": 0.5, "b": 1.2}, "pareto_k_bad": {"a": 0, "b": 2},
               "failing": {}, "agreement": [], "ok": True}
    (line,) = verdict_lines(verdict)
    assert line.startswith("bayesgran: note: PSIS-LOO is unreliable (Pareto k > 0.7, max 1.20)")
    assert line.endswith("at 2 sieve(s) of 1 curve(s): b")


def test_fredlund_below_its_minimum_size_is_a_scene_error_naming_the_key():
    """A clay curve passing 1.6 % at 0.8 um: the Fredlund model with dm = 1 um passes
    nothing there, at any parameter value (this crashed the sampler after validate)."""
    from bayesgran.errors import SceneError
    from bayesgran.inference.calibrate import build_model

    clay = sieve_curve([0.0008, 0.002, 0.02, 0.075, 0.425, 2.0],
                       [0.016, 0.08, 0.4, 0.7, 0.95, 1.0], "C1")
    with pytest.raises(SceneError, match="passes 1.6 % at 0.0008 mm.*below 0.0008 mm") as info:
        build_model([clay], CalibrationSpec(model="fredlund"))
    assert info.value.key == "model.fredlund_dm_mm"
    build_model([clay], CalibrationSpec(model="fredlund", fredlund_dm_mm=0.0005))


def test_a_start_with_minus_inf_log_density_is_refused_before_sampling():
    import pymc as pm

    from bayesgran.kinds.psd import check_start
    from bayesgran.errors import SceneError

    with pm.Model() as model:
        x = pm.Normal("x", 0.0, 1.0)
        pm.Potential("impossible", pm.math.switch(x > -1.0, -np.inf, 0.0))
    with pytest.raises(SceneError, match="start gives log density -inf for impossible"):
        check_start(model, CalibrationSpec())


def test_informative_log_likelihood_keeps_the_other_terms_of_a_joint_model():
    curve = sieve_curve([0.075, 0.15, 0.3, 2.36], [0.05, 0.2, 0.6, 1.0], "a")
    arr = sieve_arrays([curve])
    ll = xr.Dataset({"retained": (("chain", "draw", "sample", "sieve"), np.zeros((1, 3, 1, 3))),
                     "q_obs": (("chain", "draw", "q_point"), np.ones((1, 3, 5)))},
                    coords={"chain": [0], "draw": np.arange(3), "sample": ["a"],
                            "sieve": arr.sieve_mm})
    idata = az.InferenceData(log_likelihood=ll)
    informative_log_likelihood(idata, arr)
    out = idata.log_likelihood
    assert set(out.data_vars) == {"retained", "q_obs"}
    assert out["q_obs"].shape == (1, 3, 5) and out["retained"].dims == ("chain", "draw", "point")
