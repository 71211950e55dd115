"""Weibull particle strength against independent values: closed forms, scipy's
weibull_min, finite differences, the McDowell & Amon (2000) line printed in the thesis,
the naive formula's overflow, a finiteness sweep of values and PyTensor gradients, the
PyMC likelihood, the simulator, the plot, and (slow) posterior recovery."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

from bayesgran._math import pytensor_namespace
from bayesgran.errors import DataError, SceneError
from bayesgran.inference.sampler import SamplerSettings
from bayesgran.inference.strength import (StrengthSpec, build_strength_model, calibrate_weibull,
                                          default_priors, simulate_crushing)
from bayesgran.io.crushing import crushing_tests, read_crushing_csv
from bayesgran.strength import weibull as W


def naive_h(C, xi, k_c):
    """T5.10 as printed: h = xi (C - 1) exp(k_c (C - 2)(C - 3))."""
    return xi * (C - 1) * np.exp(k_c * (C - 2) * (C - 3))


def scale(d, m, sigma0, d0, C=None, xi=1.0, k_c=0.25):
    """Weibull scale of the strength of a d-sized particle, computed directly."""
    h = 1.0 if C is None else naive_h(C, xi, k_c)
    return sigma0 * h * (d / d0) ** (-3.0 / m)


# --- closed forms ------------------------------------------------------------------------------

def test_log_h_closed_form():
    assert W.log_h(2.0) == 0.0  # C = 2, xi = 1: h = 1
    assert W.log_h(3.0, xi=0.75) == pytest.approx(math.log(0.75 * 2.0))
    for C, xi, k_c in [(1.5, 0.65, 0.25), (5.0, 1.0, 0.25), (8.0, 0.75, 0.1), (4.0, 1.0, -0.2)]:
        assert W.log_h(C, xi, k_c) == pytest.approx(math.log(naive_h(C, xi, k_c)), rel=1e-14)


def test_coordination_two_with_xi_one_gives_back_t58():
    """T5.10 with C = 2 and xi = 1 is T5.8, whatever k_c."""
    d, sigma = np.geomspace(0.1, 10, 7), np.geomspace(0.5, 80, 7)
    plain = W.log_survival(d, sigma, 4.2, 18.5, 1.5)
    for k_c in (0.0, 0.25, 1.0):
        np.testing.assert_array_equal(W.log_survival(d, sigma, 4.2, 18.5, 1.5, C=2.0, k_c=k_c),
                                      plain)
        np.testing.assert_array_equal(W.log_density(sigma, d, 4.2, 18.5, 1.5, C=2.0, k_c=k_c),
                                      W.log_density(sigma, d, 4.2, 18.5, 1.5))


def test_survival_closed_form_t512_and_t510():
    d, sigma = np.array([0.7, 1.5, 3.0]), np.array([10.0, 18.5, 30.0])
    expected = np.exp(-(d / 1.5) ** 3 * (sigma / 18.5) ** 4.2)  # T2.12
    # exp(-t) turns an absolute error of t into a relative one: t = 61 here, so 1e-12
    np.testing.assert_allclose(W.survival(d, sigma, 4.2, 18.5, 1.5), expected, rtol=1e-12)
    assert W.survival(1.5, 18.5, 4.2, 18.5, 1.5) == pytest.approx(math.exp(-1.0))  # 1/e at d0
    C = np.array([2.5, 4.0, 6.0])
    h = naive_h(C, 0.75, 0.25)
    expected = np.exp(-(d / 1.5) ** 3 * (sigma / (18.5 * h)) ** 4.2)  # T5.10
    np.testing.assert_allclose(W.survival(d, sigma, 4.2, 18.5, 1.5, C, 0.75), expected,
                               rtol=1e-13)


PARAMS = [  # d, sigma, m, sigma0, d0, C, xi, k_c
    (1.5, 18.5, 4.2, 18.5, 1.5, None, 1.0, 0.25),
    (0.62, 140.0, 8.0, 150.0, 0.7, None, 1.0, 0.25),
    (3.0, 2.0, 1.32, 109.3, 1.0, None, 1.0, 0.25),
    (1.0, 40.0, 3.0, 8.0, 1.0, 4.0, 0.65, 0.25),
    (2.0, 5.0, 10.0, 3.0, 3.0, 1.3, 1.0, 0.5),
]


@pytest.mark.parametrize("d, sigma, m, sigma0, d0, C, xi, k_c", PARAMS)
def test_density_survival_and_failure_match_scipy_weibull_min(d, sigma, m, sigma0, d0, C, xi,
                                                              k_c):
    law = stats.weibull_min(c=m, scale=scale(d, m, sigma0, d0, C, xi, k_c))
    args = (m, sigma0, d0, C, xi, k_c)
    assert W.log_density(sigma, d, *args) == pytest.approx(law.logpdf(sigma), rel=1e-12)
    assert W.log_survival(d, sigma, *args) == pytest.approx(law.logsf(sigma), rel=1e-12)
    assert W.log_failure(d, sigma, *args) == pytest.approx(law.logcdf(sigma), rel=1e-12)
    broken = W.log_likelihood(np.array([sigma] * 2), np.array([True, False]), d, *args)
    np.testing.assert_allclose(broken, [law.logpdf(sigma), law.logsf(sigma)], rtol=1e-12)


@pytest.mark.parametrize("d, sigma, m, sigma0, d0, C, xi, k_c", PARAMS)
def test_density_is_minus_the_derivative_of_survival(d, sigma, m, sigma0, d0, C, xi, k_c):
    """f = -dPs/dsigma = -Ps d(ln Ps)/dsigma, by central differences of log_survival."""
    step = 1e-5 * sigma
    args = (m, sigma0, d0, C, xi, k_c)
    slope = (W.log_survival(d, sigma + step, *args)
             - W.log_survival(d, sigma - step, *args)) / (2 * step)
    fd = math.log(-slope) + W.log_survival(d, sigma, *args)
    assert W.log_density(sigma, d, *args) == pytest.approx(fd, abs=1e-8)


def test_log_failure_is_accurate_where_survival_rounds_to_one():
    log_t = np.array([-700.0, -50.0, -20.0, -1.0, 0.0, 2.0])
    sigma = 18.5 * np.exp(log_t / 4.2)  # d = d0, so log_t = m ln(sigma / sigma0)
    got = W.log_failure(1.5, sigma, 4.2, 18.5, 1.5)
    t = np.exp(log_t)
    np.testing.assert_allclose(got, np.log(-np.expm1(-t)), rtol=1e-12)
    deep = W.log_failure(1.5, 18.5 * np.exp(-2000 / 4.2), 4.2, 18.5, 1.5)  # t = e^-2000
    assert deep == pytest.approx(-2000.0, rel=1e-12)


def test_characteristic_strength_t246_and_yield_stress_t247():
    d = np.array([0.5, 1.5, 4.0])
    for m in (1.32, 4.2, 20.0):
        sn = W.characteristic_strength(d, 18.5, 1.5, m)
        np.testing.assert_allclose(sn, 18.5 * (d / 1.5) ** (-3 / m), rtol=1e-14)
        np.testing.assert_allclose(W.survival(d, sn, m, 18.5, 1.5), math.exp(-1), rtol=1e-13)
        np.testing.assert_allclose(W.yield_stress(d, 18.5, 1.5, m), 0.25 * sn, rtol=1e-14)
    np.testing.assert_allclose(W.yield_stress(d, 18.5, 1.5, 4.2, A=0.15),
                               0.15 * W.characteristic_strength(d, 18.5, 1.5, 4.2))
    sn = W.characteristic_strength(d, 18.5, 1.5, 4.2, C=5.0, xi=0.75)
    np.testing.assert_allclose(W.survival(d, sn, 4.2, 18.5, 1.5, C=5.0, xi=0.75), math.exp(-1),
                               rtol=1e-13)


def test_jaeger_stress_units():
    assert W.jaeger_stress(100.0, 2.0) == 25.0  # 100 N on 2 mm: 25 N/mm^2 = 25 MPa


# --- classical estimate ------------------------------------------------------------------------

def test_mean_rank_survival_t216():
    np.testing.assert_allclose(W.mean_rank_survival(4), [0.8, 0.6, 0.4, 0.2])
    with pytest.raises(ValueError):
        W.mean_rank_survival(0)


# Thesis fig. 2.3(b) (data after McDowell & Amon 2000): ln ln(1/Ps) = 1.32 ln sigma - 6.18,
# printed with "m = 1.32, sigma0 = 109.3" (MPa); theory reference §3 copies both.
MA_SLOPE, MA_INTERCEPT, MA_SIGMA0 = 1.32, -6.18, 109.3


def test_mcdowell_amon_golden_line():
    n = 25
    y = np.log(-np.log(W.mean_rank_survival(n)))
    sigma = np.exp((y - MA_INTERCEPT) / MA_SLOPE)  # points exactly on the printed line
    rng = np.random.default_rng(0)
    fit = W.weibull_regression(rng.permutation(sigma))
    assert fit.slope == pytest.approx(MA_SLOPE, rel=1e-12)
    assert fit.intercept == pytest.approx(MA_INTERCEPT, rel=1e-12)
    assert fit.r_squared == pytest.approx(1.0, abs=1e-12) and fit.n == n
    # From the two printed (rounded) coefficients: exp(6.18 / 1.32) = 107.97 MPa, not 109.3.
    assert fit.sigma0 == pytest.approx(math.exp(6.18 / 1.32), rel=1e-12)
    assert fit.sigma0 == pytest.approx(107.97, abs=0.005)
    # 109.3 is what an unrounded fit gives: slope in [1.315, 1.325) and intercept in
    # (6.175, 6.185] put sigma0 = exp(intercept / slope) anywhere in [105.7, 110.3] MPa
    # (e.g. slope 1.3166, intercept 6.18 -> 109.3). So the honest tolerance on 109.3 is
    # that rounding band: |ln(sigma0 / 109.3)| <= 0.005/1.315 + 6.185 * 0.005/1.315^2.
    low, high = math.exp(6.175 / 1.325), math.exp(6.185 / 1.315)
    assert low < MA_SIGMA0 < high
    assert math.exp(6.18 / 1.3166) == pytest.approx(MA_SIGMA0, abs=0.05)
    bound = 0.005 / 1.315 + 6.185 * 0.005 / 1.315**2
    assert abs(math.log(fit.sigma0 / MA_SIGMA0)) <= bound


def test_regression_matches_scipy_linregress():
    sigma = stats.weibull_min(c=4.2, scale=18.5).rvs(40, random_state=1)
    fit = W.weibull_regression(sigma)
    x, y = W.weibull_plot_points(sigma)
    ref = stats.linregress(x, y)
    assert fit.slope == pytest.approx(ref.slope, rel=1e-12)
    assert fit.intercept == pytest.approx(ref.intercept, rel=1e-12)
    assert fit.r_squared == pytest.approx(ref.rvalue**2, rel=1e-12)
    assert fit.sigma0 == pytest.approx(math.exp(-ref.intercept / ref.slope), rel=1e-12)
    np.testing.assert_array_equal(x, np.sort(np.log(sigma)))


def test_adjusted_ranks_with_censoring():
    # Johnson (1964) by hand, N = 5 in stress order F S F F S:
    # ranks 1, 1 + (6 - 1)/(1 + 3) = 2.25, 2.25 + (6 - 2.25)/(1 + 2) = 3.5
    sigma = np.array([1.0, 2.0, 3.0, 4.0, 5.0])
    x, y = W.weibull_plot_points(sigma, [True, False, True, True, False])
    np.testing.assert_allclose(np.exp(x), [1.0, 3.0, 4.0])
    np.testing.assert_allclose(np.exp(-np.exp(y)), 1 - np.array([1.0, 2.25, 3.5]) / 6)
    # survivors above the last failure (a machine limit): plain ranks i / (N + 1)
    _, y = W.weibull_plot_points(sigma, [True, True, True, False, False])
    np.testing.assert_allclose(np.exp(-np.exp(y)), W.mean_rank_survival(5)[:3])
    with pytest.raises(ValueError, match="at least 2 broken"):
        W.weibull_regression(sigma, [True, False, False, False, False])


# --- overflow of the naive form and the finiteness sweep ----------------------------------------

def test_naive_formula_overflows_where_the_log_form_stays_finite():
    """exp(-(d/d0)^3 (sigma/(sigma0 h))^m) breaks down; the log form does not."""
    cases = [  # d, sigma, m, sigma0, d0, C
        (1.5, 18.5, 8.0, 18.5, 1.5, 40.0),     # theory §3: C = 40, m = 8
        (1.0, 1e3, 20.0, 1e-3, 1.0, 60.0),     # h = inf in float64
        (100.0, 1e3, 20.0, 1e-3, 0.01, None),  # heavily loaded: Ps underflows to 0
    ]
    for d, sigma, m, sigma0, d0, C in cases:
        with np.errstate(all="ignore"):
            h = 1.0 if C is None else naive_h(C, 1.0, 0.25)
            t = (d / d0) ** 3 * (sigma / (sigma0 * h)) ** m
            ps = np.exp(-t)
            naive = [np.log(ps), np.log1p(-ps), np.log(m / sigma * t * ps)]
        assert not np.all(np.isfinite(naive)), (C, naive)
        logs = [W.log_survival(d, sigma, m, sigma0, d0, C),
                W.log_failure(d, sigma, m, sigma0, d0, C),
                W.log_density(sigma, d, m, sigma0, d0, C)]
        assert np.all(np.isfinite(logs)), (C, logs)
    # C = 40, m = 8: h = 39 e^351.5, so log_t = -8 ln h and Ps = 1 - e^log_t to float64;
    # the naive failure probability is exactly 0 (log -inf), the log form gives log_t.
    log_t = -8.0 * (math.log(39.0) + 0.25 * 38 * 37)
    assert W.log_failure(1.5, 18.5, 8.0, 18.5, 1.5, 40.0) == pytest.approx(log_t, rel=1e-14)
    assert W.log_density(18.5, 1.5, 8.0, 18.5, 1.5, 40.0) == pytest.approx(
        math.log(8.0 / 18.5) + log_t, rel=1e-14)
    # heavily loaded: ln Ps = -t = -1e132 exactly, where the naive Ps is 0
    assert W.log_survival(100.0, 1e3, 20.0, 1e-3, 0.01) == pytest.approx(-1e132, rel=1e-12)


# Sweep: C in {None, 1.01, 2, 3, 10, 40, 60}, m 0.5-20, stresses 1e-3-1e3 MPa (1 kPa-1 GPa),
# sigma0 1e-3-1e3 MPa, d 0.01-100 mm, d0 0.01-100 mm, k_c in {-0.25, 0, 0.25, 1},
# xi in {0.5, 1}.
SIGMA = np.geomspace(1e-3, 1e3, 5)
D = np.geomspace(0.01, 100.0, 5)
M = np.array([0.5, 1.0, 4.2, 20.0])
SIGMA0 = np.array([1e-3, 1.0, 1e3])
D0 = np.array([0.01, 1.0, 100.0])
COORD = np.array([1.01, 2.0, 3.0, 10.0, 40.0, 60.0])
K_C = np.array([-0.25, 0.0, 0.25, 1.0])
XI = np.array([0.5, 1.0])


def _grid(*axes):
    return [a.ravel() for a in np.meshgrid(*axes, indexing="ij")]


def test_sweep_numpy_values_are_finite():
    sigma, d, m, sigma0, d0, C, k_c, xi = _grid(SIGMA, D, M, SIGMA0, D0, COORD, K_C, XI)
    for c in (C, None):
        for f in (W.log_survival, W.log_failure, W.log_cumulative_hazard):
            assert np.isfinite(f(d, sigma, m, sigma0, d0, c, xi, k_c)).all(), f.__name__
        assert np.isfinite(W.log_density(sigma, d, m, sigma0, d0, c, xi, k_c)).all()
        for broken in (True, False):
            assert np.isfinite(W.log_likelihood(sigma, broken, d, m, sigma0, d0, c, xi,
                                                k_c)).all()


@pytest.mark.parametrize("with_c", [True, False])
def test_sweep_pytensor_values_and_gradients_are_finite(with_c):
    import pytensor
    import pytensor.tensor as pt

    xp = pytensor_namespace()
    sigma, d, m, sigma0, d0, C, k_c, xi = _grid(SIGMA, D, M, SIGMA0, D0, COORD, K_C, XI)
    broken = np.arange(sigma.size) % 2 == 0
    names = ("m", "sigma0", "k_c", "xi")
    inputs = [pt.dvector(n) for n in names]
    tm, ts0, tk, txi = inputs
    tC = pt.dvector("C")
    value = W.log_likelihood(pt.as_tensor(sigma), pt.as_tensor(broken), pt.as_tensor(d), tm,
                             ts0, pt.as_tensor(d0), tC if with_c else None, txi, tk, xp)
    failure = W.log_failure(pt.as_tensor(d), pt.as_tensor(sigma), tm, ts0, pt.as_tensor(d0),
                            tC if with_c else None, txi, tk, xp)
    grads = pt.grad(value.sum() + failure.sum(), inputs,
                    disconnected_inputs="raise" if with_c else "ignore")
    fn = pytensor.function([*inputs, tC], [value, failure, *grads],
                           on_unused_input="ignore")
    out = fn(m, sigma0, k_c, xi, C)
    c = C if with_c else None
    np.testing.assert_allclose(out[0], W.log_likelihood(sigma, broken, d, m, sigma0, d0, c, xi,
                                                        k_c), rtol=1e-12)
    np.testing.assert_allclose(out[1], W.log_failure(d, sigma, m, sigma0, d0, c, xi, k_c),
                               rtol=1e-12)
    for name, array in zip(("value", "failure", *names), out):
        assert np.isfinite(array).all(), (name, np.flatnonzero(~np.isfinite(array))[:5])


def test_pytensor_gradient_matches_finite_differences():
    import pytensor
    import pytensor.tensor as pt

    xp = pytensor_namespace()
    tm, ts0, tk, txi = (pt.dscalar(n) for n in ("m", "sigma0", "k_c", "xi"))
    sigma = np.array([5.0, 20.0, 40.0, 12.0])
    broken = np.array([True, True, False, False])
    d, C = np.array([1.0, 1.5, 2.0, 0.8]), np.array([2.0, 3.5, 5.0, 1.5])
    value = W.log_likelihood(sigma, broken, d, tm, ts0, 1.5, C, txi, tk, xp).sum()
    fn = pytensor.function([tm, ts0, tk, txi], pt.grad(value, [tm, ts0, tk, txi]))
    point = np.array([4.2, 18.5, 0.25, 0.75])

    def f(p):
        return W.log_likelihood(sigma, broken, d, p[0], p[1], 1.5, C, p[3], p[2]).sum()

    for i, g in enumerate(fn(*point)):
        e = np.zeros(4)
        e[i] = 1e-6 * point[i]
        fd = (f(point + e) - f(point - e)) / (2 * e[i])
        assert g == pytest.approx(fd, rel=1e-6)


# --- simulator and PyMC likelihood ------------------------------------------------------------

def test_simulated_strengths_follow_the_weibull_law():
    """Probability-integral transform: 1 - Ps(d, X) of uncensored draws is uniform."""
    sizes = np.geomspace(0.3, 10, 2000)
    tests = simulate_crushing(2000, sizes, 4.2, 18.5, 1.5, random_seed=7)
    assert tests.n_censored == 0
    u = -np.expm1(W.log_survival(sizes, tests.stress_MPa, 4.2, 18.5, 1.5))
    assert stats.kstest(u, "uniform").pvalue > 0.01
    np.testing.assert_allclose(tests.force_N, tests.stress_MPa * sizes**2, rtol=1e-14)
    assert tests.metadata == {"m_true": 4.2, "sigma0_true_MPa": 18.5, "d0_true_mm": 1.5}


def test_simulated_censoring_at_the_machine_limit():
    sizes = np.full(200, 1.5)
    by_stress = simulate_crushing(200, sizes, 4.2, 18.5, 1.5, censor_stress=20.0, random_seed=3)
    by_force = simulate_crushing(200, sizes, 4.2, 18.5, 1.5, censor_force_N=45.0,
                                 random_seed=3)
    np.testing.assert_array_equal(by_stress.stress_MPa[~by_stress.broken], 20.0)
    assert (by_stress.stress_MPa[by_stress.broken] <= 20.0).all()
    np.testing.assert_allclose(by_force.force_N[~by_force.broken], 45.0)
    expected = 200 * W.survival(1.5, 20.0, 4.2, 18.5, 1.5)  # ~29 survivors expected
    assert abs(by_stress.n_censored - expected) < 4 * math.sqrt(expected)
    with pytest.raises(ValueError, match="not both"):
        simulate_crushing(5, 1.0, 4.2, 18.5, 1.5, 10.0, censor_force_N=5.0)
    with pytest.raises(DataError, match="raise the machine limit"):
        simulate_crushing(10, 1.5, 4.2, 18.5, 1.5, censor_stress=1e-3, random_seed=0)
    with_c = simulate_crushing(50, 1.5, 4.2, 18.5, 1.5, coordination=4.0, random_seed=1)
    np.testing.assert_array_equal(with_c.coordination, 4.0)


def _pointwise_logp(model, point):
    fn = model.compile_logp(vars=[model["stress"]], sum=False)
    return fn(point)[0]


def test_model_logp_is_weibull_logpdf_and_logsf_per_particle():
    tests = crushing_tests([1.0, 1.4, 2.0, 1.2, 3.0], [20.0, 30.0, 60.0, 40.0, 150.0],
                           [True, True, True, False, False])
    model = build_strength_model(tests)
    d0 = 1.4  # default reference size: the median particle size
    m, sigma0 = 3.3, 17.0
    got = _pointwise_logp(model, {"m_log__": math.log(m), "sigma0_log__": math.log(sigma0)})
    law = stats.weibull_min(c=m, scale=sigma0 * (tests.size_mm / d0) ** (-3 / m))
    expected = np.where(tests.broken, law.logpdf(tests.stress_MPa), law.logsf(tests.stress_MPa))
    np.testing.assert_allclose(got, expected, rtol=1e-12)
    assert model.named_vars_to_dims["stress"] == ("particle",)
    assert {rv.name for rv in model.free_RVs} == {"m", "sigma0"}


def test_model_with_coordination_and_inferred_k_c_xi():
    C = np.array([2.0, 3.0, 6.0, 40.0, 60.0])
    tests = crushing_tests([1.0, 1.4, 2.0, 1.2, 3.0], [20.0, 30.0, 60.0, 40.0, 150.0],
                           [True, True, True, False, True], coordination=C)
    model = build_strength_model(tests, StrengthSpec(infer=("k_c", "xi"), d0_mm=1.5))
    assert {rv.name for rv in model.free_RVs} == {"m", "sigma0", "k_c", "xi"}
    m, sigma0, k_c, xi = 8.0, 5.0, 0.3, 0.8
    point = {"m_log__": math.log(m), "sigma0_log__": math.log(sigma0), "k_c": k_c,
             "xi_interval__": math.log((xi - 0.5) / (1.0 - xi))}
    got = _pointwise_logp(model, point)
    law = stats.weibull_min(c=m, scale=sigma0 * naive_h(C[:3], xi, k_c)
                            * (tests.size_mm[:3] / 1.5) ** (-3 / m))
    np.testing.assert_allclose(got[:3], law.logpdf(tests.stress_MPa[:3]), rtol=1e-10)
    assert np.isfinite(got).all()  # C = 40 and 60 would overflow the naive h^m
    grad = model.compile_dlogp()(point)
    assert np.isfinite(grad).all()


def test_default_priors_and_spec_errors():
    tests = crushing_tests([1.0, 1.0, 1.0, 1.0], [10.0, 20.0, 30.0, 40.0], [1, 1, 1, 0])
    priors = default_priors(tests)
    assert priors["m"] == {"dist": "LogNormal", "mu": math.log(3.0), "sigma": 0.75}
    assert priors["sigma0"]["mu"] == pytest.approx(math.log(25.0))  # median stress
    with pytest.raises(SceneError, match="coordination"):
        build_strength_model(tests, StrengthSpec(infer=("k_c",)))
    with pytest.raises(SceneError, match="can only infer"):
        build_strength_model(tests, StrengthSpec(infer=("A",)))
    with pytest.raises(SceneError, match="no inferred parameter 'k_c'"):
        build_strength_model(tests, StrengthSpec(priors={"k_c": {"dist": "Normal", "mu": 0,
                                                                  "sigma": 1}}))
    with pytest.raises(SceneError, match="d0_mm"):
        build_strength_model(tests, StrengthSpec(d0_mm=-1.0))
    model = build_strength_model(tests, StrengthSpec(priors={"m": {"dist": "Gamma",
                                                                   "alpha": 2, "beta": 0.5}}))
    assert type(model["m"].owner.op).__name__ == "GammaRV"


# --- plot --------------------------------------------------------------------------------------

def _fake_idata(tests, d0):
    from bayesgran._arviz import az

    rng = np.random.default_rng(0)
    idata = az.from_dict(posterior={"m": rng.normal(4.2, 0.2, (2, 50)),
                                    "sigma0": rng.normal(18.5, 0.5, (2, 50))})
    idata.posterior.attrs.update({"d0_mm": d0, "d_ref_mm": float(np.median(tests.size_mm)),
                                  "coordination_ref": "none"})
    return idata


def test_plot_weibull_draws_points_lines_and_band(tmp_path):
    from matplotlib.figure import Figure

    from bayesgran.report.strength_figures import plot_weibull

    tests = simulate_crushing(30, np.linspace(1.4, 1.7, 30), 4.2, 18.5, 1.5, censor_stress=22.0,
                              random_seed=4)
    fig = Figure(figsize=(7, 5), layout="constrained")
    ax = plot_weibull(fig.add_subplot(), tests, _fake_idata(tests, 1.5))
    x, y = W.weibull_plot_points(tests.stress_MPa, tests.broken)
    points = [line for line in ax.lines if line.get_marker() == "o"][0]
    np.testing.assert_allclose(points.get_xdata(), x)
    np.testing.assert_allclose(points.get_ydata(), y)
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert any(label.startswith("classical least squares") for label in labels)
    assert any(label.startswith("posterior median") for label in labels)
    assert any(label.startswith("unbroken") for label in labels)
    assert len(ax.collections) == 1  # the 90 % band
    fig.savefig(tmp_path / "weibull.png", dpi=60)
    fig = Figure()
    ax = plot_weibull(fig.add_subplot(), tests)  # data only
    assert not ax.collections
    fig.savefig(tmp_path / "data_only.png", dpi=60)


# --- recovery (slow) ---------------------------------------------------------------------------

FAST = SamplerSettings(draws=500, tune=500, chains=2, cores=1, progressbar=False,
                       random_seed=11)


def _interval(idata, name, prob=0.90):
    values = idata.posterior[name].values.ravel()
    return np.quantile(values, [(1 - prob) / 2, (1 + prob) / 2])


@pytest.mark.slow
def test_recovery_of_m_and_sigma0_with_censoring(tmp_path):
    m, sigma0, d0 = 5.0, 20.0, 1.5
    tests = simulate_crushing(60, np.geomspace(0.5, 5.0, 60), m, sigma0, d0, censor_stress=30.0,
                              random_seed=1)
    assert 3 <= tests.n_censored <= 15
    idata = calibrate_weibull(tests, StrengthSpec(d0_mm=d0, sizes_mm=[0.5, 1.5, 5.0]), FAST)
    for name, truth in (("m", m), ("sigma0", sigma0)):
        low, high = _interval(idata, name)
        assert low < truth < high, (name, low, high)
    assert float(idata.sample_stats["diverging"].sum()) == 0
    # groups, dims and units
    ll = idata.log_likelihood["stress"]
    assert ll.dims == ("chain", "draw", "particle") and ll.shape[-1] == 60
    post = idata.posterior
    draw = post.isel(chain=0, draw=7)
    expected = W.log_likelihood(tests.stress_MPa, tests.broken, tests.size_mm, float(draw["m"]),
                                float(draw["sigma0"]), d0)
    np.testing.assert_allclose(ll.isel(chain=0, draw=7).values, expected, rtol=1e-10)
    assert post["characteristic_strength"].dims == ("chain", "draw", "size")
    np.testing.assert_allclose(post["size"].values, [0.5, 1.5, 5.0])
    np.testing.assert_allclose(post["characteristic_strength"].sel(size=1.5), post["sigma0"])
    assert post["survival"].dims == ("chain", "draw", "stress")
    assert (np.diff(post["survival"].values, axis=-1) <= 0).all()
    assert post["sigma0"].attrs["units"] == "MPa" and post["stress"].attrs["units"] == "MPa"
    cd = idata.constant_data
    assert {v: cd[v].attrs["units"] for v in ("size_mm", "force_N", "broken")} == {
        "size_mm": "mm", "force_N": "N", "broken": "1"}
    assert idata.observed_data["stress"].attrs["units"] == "MPa"
    from bayesgran.inference.store import read_netcdf, write_netcdf

    back = read_netcdf(write_netcdf(idata, tmp_path / "strength.nc"))
    np.testing.assert_array_equal(back.posterior["m"].values, post["m"].values)


@pytest.mark.slow
def test_shipped_silica_sand_recovers_the_thesis_parameters():
    from pathlib import Path

    path = Path(__file__).resolve().parent.parent / "data" / "crushing_silica_sand_synthetic.csv"
    tests = read_crushing_csv(path)
    idata = calibrate_weibull(tests, StrengthSpec(d0_mm=tests.metadata["d0_true_mm"]), FAST)
    for name, key in (("m", "m_true"), ("sigma0", "sigma0_true_MPa")):
        low, high = _interval(idata, name)
        assert low < tests.metadata[key] < high, (name, low, high)
