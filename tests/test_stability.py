"""Kenney & Lau internal stability (bayesgran.psd.stability) against hand-built curves,
closed forms and a formula for the Tong H/F written out here."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
from matplotlib.figure import Figure

from bayesgran.io import sieve_curve
from bayesgran.psd.models import MODELS
from bayesgran.psd.stability import (
    STABLE, UNDETERMINED, UNSTABLE, VERDICTS, kenney_lau, probability_unstable, stability_map,
    verdict_names)
from bayesgran.report.stability_figures import plot_stability_map

TONG = MODELS["tong"]
GGSM = MODELS["ggsm"]
DMAX = 20.0
THRESHOLD_M = math.log(2.0) / math.log(4.0)  # power law: H/F = 4^m - 1 >= 1 iff m >= 1/2


@pytest.fixture(autouse=True)
def _runtime_warnings_are_errors():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        yield


def tong_hf_min(lam, kap, f_lim, y_min=4.0, y_max=1600.0, n=200_001):
    """min H/F of the Tong model over F <= f_lim, written out from T3.13-T3.14.

    With y = dmax/d: P(d) = 1 - exp(-[1/(lambda (y-1))]^kappa) and
    P(4d) = 1 - exp(-[4/(lambda (y-4))]^kappa); dense grid in y, y = 4 left out
    (there H/F = 1/F - 1 >= 1/f_lim - 1 never binds). NaN if no F <= f_lim.
    """
    y = np.geomspace(y_min * (1 + 1e-9), y_max, n)
    F = -np.expm1(-((1.0 / (lam * (y - 1.0))) ** kap))
    P4 = -np.expm1(-((4.0 / (lam * (y - 4.0))) ** kap))
    keep = F <= f_lim
    return float(np.min(P4[keep] / F[keep] - 1.0)) if keep.any() else math.nan


def tong_cu(lam, kap):
    """Cu of the Tong model from the closed-form quantile (theory.md 1.1)."""
    f = [lam * (-math.log(1 - x)) ** (1 / kap) for x in (0.1, 0.6)]
    d10, d60 = (v / (1 + v) for v in f)
    return d60 / d10


# ------------------------------------------------------------------ hand-built curves

@pytest.mark.parametrize("m", [0.40, THRESHOLD_M - 0.01, THRESHOLD_M + 0.01, 0.8])
def test_power_law_hf_is_4_to_the_m_minus_1(m):
    """P = (d/dmax)^m: H/F = 4^m - 1 at every d <= dmax/4, so stable iff m >= ln2/ln4."""
    expected = 4.0 ** m - 1.0
    verdict = STABLE if m >= THRESHOLD_M else UNSTABLE
    model = kenney_lau(GGSM, {"m": m}, DMAX)
    func = kenney_lau(lambda d: np.minimum(d / DMAX, 1.0) ** m, dmax=DMAX)
    sizes = DMAX * 2.0 ** -np.arange(14.0)[::-1]    # ratio-2 sieves: 4d is a sieve too
    data = kenney_lau((sizes, (sizes / DMAX) ** m))
    for result in (model, func, data):
        assert result.min_hf == pytest.approx(expected, rel=1e-12)
        assert result.verdict == verdict
        assert result.f_limit == 0.2                # Cu = 6^(1/m) > 3
        assert result.f_at_min <= 0.2


def test_gap_graded_curve_is_unstable():
    """Flat 0.25 between 0.3 and 2.36 mm: for 4d on the flat, H/F = 0.25/F - 1, lowest
    at F = F_lim = 0.20 (Cu >> 3): min H/F = 0.25 at d = 0.15 * 2^0.8 mm."""
    sizes = [0.075, 0.15, 0.3, 0.6, 1.18, 2.36, 4.75, 9.5, 19.0]
    passing = [0.05, 0.12, 0.22, 0.25, 0.25, 0.25, 0.40, 0.75, 1.0]
    result = kenney_lau(sieve_curve(sizes, passing, "gap"))
    assert result.verdict == UNSTABLE
    assert result.names == "unstable"
    assert result.f_limit == 0.2
    assert result.min_hf == pytest.approx(0.25, rel=1e-12)
    assert result.d_min == pytest.approx(0.15 * 2.0 ** 0.8, rel=1e-12)
    assert result.f_at_min == pytest.approx(0.20, rel=1e-12)
    # the same curve without its gap (straight in log d) is stable
    smooth = np.interp(np.log(sizes), np.log([0.075, 19.0]), [0.05, 1.0])
    assert kenney_lau((sizes, smooth)).verdict == STABLE


def test_narrowly_graded_curve_scans_to_30_percent():
    """Cu <= 3 -> F_lim = 0.30 (Kenney & Lau); here d10 = 2, d60 = 4 mm, Cu = 2."""
    sizes = np.array([1.0, 2.0, 4.0, 8.0])
    passing = np.array([0.0, 0.10, 0.60, 1.0])
    result = kenney_lau((sizes, passing))
    assert result.f_limit == 0.3
    # scan ends at F = 0.3 (d = 2 * 2^0.4); 4d > 8 mm there, where P = 1
    assert result.min_hf == pytest.approx(1.0 / 0.3 - 1.0, rel=1e-12)
    assert result.verdict == STABLE
    assert kenney_lau((sizes, passing), f_limit=0.2).f_limit == 0.2


def test_tong_f_limit_follows_cu():
    for lam, kap in [(0.8, 0.7), (1.0, 3.0), (5.0, 1.6), (0.3, 2.2)]:
        result = kenney_lau(TONG, {"lambda_p": lam, "kappa_p": kap}, DMAX)
        assert result.f_limit == (0.2 if tong_cu(lam, kap) > 3 else 0.3)


# ------------------------------------------------------------------ undetermined

def test_undetermined_when_scan_is_empty():
    # finest sieve already passes 40 % > F_lim
    result = kenney_lau(([0.1, 1.0, 10.0], [0.4, 0.7, 1.0]))
    assert result.verdict == UNDETERMINED
    assert np.isnan(result.min_hf) and np.isnan(result.d_min) and np.isnan(result.f_at_min)
    # Tong curve with more than F_lim finer than dmax/1600
    lam, kap = 1e-3, 1.0
    assert -math.expm1(-(1 / (lam * 1599)) ** kap) > 0.3
    assert kenney_lau(TONG, {"lambda_p": lam, "kappa_p": kap}, DMAX).verdict == UNDETERMINED


def test_undetermined_when_stable_minimum_sits_at_the_finest_sieve():
    """Tong kappa_p = 1: H/F falls toward the fines (to 4^1 - 1 = 3). Cut at dmax/50, the
    data's minimum sits at the finest sieve, which passes material: undetermined. Sieved
    down to dmax/1600 (the end of the y range) the same curve is stable."""
    theta = {"lambda_p": 1.0, "kappa_p": 1.0}
    cut = np.geomspace(DMAX / 50, DMAX, 60)
    truncated = kenney_lau((cut, TONG.cdf(cut, theta, DMAX)))
    assert truncated.verdict == UNDETERMINED and truncated.fine_edge
    assert truncated.min_hf > 1
    full = np.geomspace(DMAX / 1600, DMAX, 60)
    assert kenney_lau((full, TONG.cdf(full, theta, DMAX)), dmax=DMAX).verdict == STABLE
    assert kenney_lau(TONG, theta, DMAX).verdict == STABLE


def test_undetermined_when_top_sieve_is_below_100_percent():
    # P(4d) is known only for 4d <= 8 mm; the single usable size d = 2 mm has H/F = 9
    result = kenney_lau(([1.0, 2.0, 4.0, 8.0], [0.0, 0.05, 0.15, 0.5]))
    assert result.verdict == UNDETERMINED and result.min_hf == pytest.approx(9.0)
    # ...but a failing size is a verdict wherever it is
    unstable = kenney_lau(([1.0, 2.0, 4.0, 8.0], [0.05, 0.08, 0.09, 0.5]))
    assert unstable.verdict == UNSTABLE


# ------------------------------------------------------------------ model vs data

@pytest.mark.parametrize("lam, kap", [(0.8, 0.7), (5.0, 0.4), (0.123, 0.726), (0.02, 0.62)])
def test_model_and_finely_sieved_model_agree(lam, kap):
    theta = {"lambda_p": lam, "kappa_p": kap}
    model = kenney_lau(TONG, theta, DMAX)
    sizes = np.geomspace(DMAX / 1600, DMAX, 400)
    data = kenney_lau((sizes, TONG.cdf(sizes, theta, DMAX)), dmax=DMAX)
    assert data.verdict == model.verdict != UNDETERMINED
    assert data.f_limit == model.f_limit
    assert data.min_hf == pytest.approx(model.min_hf, rel=1e-4)
    assert data.d_min == pytest.approx(model.d_min, rel=0.05)
    # and both agree with the formula written out above
    assert model.min_hf == pytest.approx(tong_hf_min(lam, kap, float(model.f_limit)), rel=1e-4)


# ------------------------------------------------------------------ vectorisation

def test_draw_array_equals_loop():
    rng = np.random.default_rng(7)
    lam = np.exp(rng.uniform(np.log(1e-3), np.log(50.0), (4, 6)))
    kap = rng.uniform(0.25, 1.5, (4, 6))
    dmax = np.linspace(5.0, 60.0, 6)                 # broadcasts over the last axis
    batch = kenney_lau(TONG, {"lambda_p": lam, "kappa_p": kap}, dmax)
    assert batch.verdict.shape == batch.min_hf.shape == batch.f_limit.shape == (4, 6)
    assert len(set(batch.verdict.ravel().tolist())) == 3  # all three verdicts occur
    for i in range(4):
        for j in range(6):
            one = kenney_lau(TONG, {"lambda_p": lam[i, j], "kappa_p": kap[i, j]}, dmax[j])
            assert one.verdict.shape == ()
            assert one.verdict == batch.verdict[i, j]
            assert one.f_limit == batch.f_limit[i, j]
            np.testing.assert_allclose([one.min_hf, one.d_min, one.f_at_min],
                                       [batch.min_hf[i, j], batch.d_min[i, j],
                                        batch.f_at_min[i, j]], rtol=1e-12)
    assert batch.names.shape == (4, 6)


def test_function_with_parameter_batch_equals_model():
    """A function P(d) whose parameters carry a trailing axis is scanned as a batch."""
    lam = np.array([[0.05, 0.8], [5.0, 30.0]])
    kap = np.array([[0.45, 0.7], [0.4, 1.2]])
    theta = {"lambda_p": lam[..., None], "kappa_p": kap[..., None]}
    func = kenney_lau(lambda d: TONG.cdf(d, theta, DMAX), dmax=DMAX)
    model = kenney_lau(TONG, {"lambda_p": lam, "kappa_p": kap}, DMAX)
    assert func.verdict.shape == (2, 2)
    np.testing.assert_array_equal(func.verdict, model.verdict)
    np.testing.assert_array_equal(func.f_limit, model.f_limit)
    np.testing.assert_allclose(func.min_hf, model.min_hf, rtol=1e-9)


# ------------------------------------------------------------------ map

def test_map_shapes_and_known_points():
    lam = np.array([1e-3, 0.05, 0.8, 5.0, 50.0, 1e4])
    kap = np.array([0.3, 0.4, 0.55, 0.7, 1.0])
    m = stability_map(lam, kap, f_limit=0.2)
    assert m.verdict.shape == m.min_hf.shape == m.thesis_area.shape == (5, 6)
    for i, k in enumerate(kap):
        for j, lp in enumerate(lam):
            expected = tong_hf_min(lp, k, 0.2)
            if math.isnan(expected):
                assert m.verdict[i, j] == UNDETERMINED and np.isnan(m.min_hf[i, j])
            else:
                assert m.min_hf[i, j] == pytest.approx(expected, rel=1e-4)
                assert m.verdict[i, j] == (UNSTABLE if expected < 1 else STABLE)
    # power-law limit: lambda_p large -> P ~ (d/(lambda dmax))^kappa, H/F -> 4^kappa - 1
    # (to O(F) and O(1/y_max): within 1 % at lambda_p = 1e4)
    np.testing.assert_allclose(m.min_hf[:, -1], 4.0 ** kap - 1.0, rtol=1e-2)
    assert (m.verdict[:, -1] == np.where(kap < THRESHOLD_M, UNSTABLE, STABLE)).all()
    assert m.verdict[-1, 0] == UNDETERMINED          # lambda 1e-3, kappa 1: F(dmax/1600) = 0.46
    # thesis areas (no F limit): 1 unstable at every y, 2 stable at every y, 0 mixed
    assert m.thesis_area[0, 1] == 1                   # lambda 0.05, kappa 0.3
    assert m.thesis_area[4, 3] == 2                   # lambda 5, kappa 1
    assert m.thesis_area[4, 1] == 0                   # lambda 0.05, kappa 1
    # area 0 points get a verdict from the F limit: this one is stable
    assert m.verdict[4, 1] == STABLE


def test_plot_stability_map_saves_png(tmp_path):
    rng = np.random.default_rng(3)
    post_l = np.exp(rng.normal(np.log(1.3), 0.15, (2, 100)))
    post_k = np.exp(rng.normal(np.log(0.6), 0.08, (2, 100)))
    smap = stability_map(np.geomspace(1e-3, 1e2, 40), np.geomspace(0.1, 4.0, 40), n_grid=129)
    ax = plot_stability_map(posterior_lambda=post_l, posterior_kappa=post_k, stability=smap)
    assert ax.get_xlabel() == "lambda_p" and ax.get_ylabel() == "kappa_p"
    assert ax.get_xscale() == ax.get_yscale() == "log"
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert labels[:3] == list(VERDICTS)
    assert any("posterior" in text for text in labels)
    path = tmp_path / "map.png"
    ax.figure.savefig(path, dpi=80)
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # on a given axes, without a posterior
    fig = Figure()
    ax2 = fig.add_subplot()
    assert plot_stability_map(ax2, stability=smap) is ax2
    fig.savefig(tmp_path / "map2.png", dpi=60)


# ------------------------------------------------------------------ probability

def test_probability_unstable_matches_loop():
    rng = np.random.default_rng(11)
    shape = (2, 50)                                   # (chain, draw)
    lam = np.exp(rng.normal(np.log(5.0), 0.3, shape))
    kap = rng.uniform(0.40, 0.62, shape)              # straddles the boundary near 0.51
    lam[0, :5] = 1e-3                                 # a few undetermined draws
    theta = {"lambda_p": lam, "kappa_p": kap}
    prob = probability_unstable("tong", theta, DMAX, n_grid=129)
    loop = [int(kenney_lau(TONG, {"lambda_p": lam[c, d], "kappa_p": kap[c, d]}, DMAX,
                           n_grid=129).verdict)
            for c in range(shape[0]) for d in range(shape[1])]
    n = len(loop)
    assert prob.n_draws == n
    assert prob.n_unstable == loop.count(UNSTABLE)
    assert prob.n_stable == loop.count(STABLE)
    assert prob.n_undetermined == loop.count(UNDETERMINED) >= 5
    p = loop.count(UNSTABLE) / n
    assert 0.2 < p < 0.8
    assert prob.p_unstable == pytest.approx(p)
    assert prob.se == pytest.approx(math.sqrt(p * (1 - p) / n))
    assert prob.interval[0] < p < prob.interval[1]
    assert prob.p_unstable_max == pytest.approx((loop.count(UNSTABLE) + 5) / n)
    assert prob.stability.verdict.shape == shape
    assert "undetermined" in str(prob)
    # an effective sample size widens the error
    assert probability_unstable("tong", theta, DMAX, ess=25.0, n_grid=129).se == \
        pytest.approx(math.sqrt(p * (1 - p) / 25.0))


# ------------------------------------------------------------------ errors, names

def test_verdict_names():
    assert VERDICTS == ("stable", "unstable", "undetermined")
    assert verdict_names([[0, 1], [2, 0]]).tolist() == [["stable", "unstable"],
                                                         ["undetermined", "stable"]]
    with pytest.raises(ValueError, match="verdict codes"):
        verdict_names([3])


def test_bad_inputs():
    sizes = [0.1, 1.0, 10.0]
    with pytest.raises(ValueError, match="must not decrease"):
        kenney_lau((sizes, [0.2, 0.1, 1.0]))
    with pytest.raises(ValueError, match="strictly increasing"):
        kenney_lau(([1.0, 0.1, 10.0], [0.0, 0.1, 1.0]))
    with pytest.raises(ValueError, match="not percent"):
        kenney_lau((sizes, [5.0, 50.0, 100.0]))
    for bad in (0.0, 1.0, 20.0, -0.1):
        with pytest.raises(ValueError, match=r"f_limit must lie in \(0, 1\)"):
            kenney_lau((sizes, [0.0, 0.1, 1.0]), f_limit=bad)
    with pytest.raises(ValueError, match="'auto'"):
        kenney_lau((sizes, [0.0, 0.1, 1.0]), f_limit="wide")
    with pytest.raises(ValueError, match="y_range"):
        kenney_lau(GGSM, {"m": 0.6}, DMAX, y_range=(1600, 4))
    with pytest.raises(ValueError, match="dmax"):
        kenney_lau(GGSM, {"m": 0.6})
    with pytest.raises(ValueError, match="lacks parameter"):
        kenney_lau(TONG, {"lambda_p": 1.0}, DMAX)
    with pytest.raises(ValueError, match="non-decreasing"):
        kenney_lau(lambda d: 1.0 - d / DMAX, dmax=DMAX)
    with pytest.raises(ValueError, match="smaller than"):
        kenney_lau((sizes, [0.0, 0.1, 0.9]), dmax=5.0)
    for grid in ([0.0, 1.0], [-1.0, 2.0], [1.0]):
        with pytest.raises(ValueError, match="lambda_grid"):
            stability_map(grid, [0.5, 1.0])
    with pytest.raises(ValueError, match="kappa_grid grid must be strictly increasing"):
        stability_map([0.5, 1.0], [1.0, 0.5])
    with pytest.raises(ValueError, match="both"):
        plot_stability_map(posterior_lambda=[1.0])
    with pytest.raises(ValueError, match="ess"):
        probability_unstable(TONG, {"lambda_p": 1.0, "kappa_p": 1.0}, DMAX, ess=0)
