"""The oedometer (1D, K0) loading branch of the constitutive model (issue 13)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from bayesgran.constitutive import model as cm

CH, CA = cm.CHANGHE_ROCKFILL, cm.CAMBRIA_SAND


def test_jaky_k0_is_one_minus_sin_phi_of_the_critical_stress_ratio():
    for phi_deg in (25.0, 33.0, 41.0):
        phi = np.radians(phi_deg)
        M = cm.critical_stress_ratio(phi)
        assert cm.jaky_k0(M) == pytest.approx(1.0 - np.sin(phi), rel=1e-14)
    assert cm.k0_mean_stress(300.0, 0.5) == pytest.approx(200.0, rel=1e-15)


@pytest.mark.parametrize("theta, sigma_v, e0", [
    (CH, np.array([25.0, 50.0, 100.0, 400.0, 1600.0, 6400.0]), 0.40),
    (CA, np.array([800.0, 2000.0, 10000.0, 60000.0]), 0.55),
    (cm.Params(*CH[:2], 0.05, 1.3, 0.9, *CH[5:]), np.array([12.5, 50.0, 200.0, 800.0]), 0.62),
], ids=["changhe", "cambria", "dobrany-like"])
def test_loading_branch_matches_an_independent_integration(theta, sigma_v, e0):
    """de/dsigma_v = -lam e/(p + p_ICL) dp/dsigma_v (the ICL in p) from the anchor."""
    k0 = cm.jaky_k0(theta.M)
    dp_dsv = (1.0 + 2.0 * k0) / 3.0
    p_anchor = sigma_v[0] * dp_dsv
    p_icl = (theta.N / e0) ** (1.0 / theta.lam) - p_anchor        # direct power form
    assert p_icl > 0

    def rate(sv, e):
        return -theta.lam * e / (sv * dp_dsv + p_icl) * dp_dsv

    ref = solve_ivp(rate, (sigma_v[0], sigma_v[-1]), [e0], t_eval=sigma_v, method="DOP853",
                    rtol=1e-11, atol=1e-14)
    assert ref.success
    model = cm.oedometer_void_ratio(sigma_v, sigma_v[0], e0, k0, theta.N, theta.lam)
    assert model[0] == pytest.approx(e0, rel=1e-15)                 # the anchor is exact
    np.testing.assert_allclose(model, ref.y[0], rtol=1e-9)
    # the same ICL as the isotropic stage through the inverted initial state
    e_init = cm.initial_void_ratio(e0, p_anchor, theta.N, theta.lam)
    via_icl = cm.icl_void_ratio(cm.k0_mean_stress(sigma_v, k0),
                                cm.icl_pressure(e_init, theta.N, theta.lam), theta.N, theta.lam)
    np.testing.assert_allclose(model, via_icl, rtol=1e-12)


def test_loading_branch_is_finite_above_the_lcl_and_flagged_by_the_margin():
    sigma_v = np.array([100.0, 200.0, 400.0])
    k0 = cm.jaky_k0(CH.M)
    e_lcl = cm.lcl_void_ratio(cm.k0_mean_stress(100.0, k0), CH.N, CH.lam)
    e = cm.oedometer_void_ratio(sigma_v, 100.0, 1.05 * e_lcl, k0, CH.N, CH.lam)
    assert np.all(np.isfinite(e)) and np.all(np.diff(e) < 0)
    assert cm.lcl_margin(1.05 * e_lcl, cm.k0_mean_stress(100.0, k0), CH.N, CH.lam) < 0
    assert cm.lcl_margin(0.95 * e_lcl, cm.k0_mean_stress(100.0, k0), CH.N, CH.lam) > 0


def test_k0_margin_is_the_lcl_margin_at_the_k0_mean_stress():
    k0 = cm.jaky_k0(CH.M)
    p = 100.0 * (1.0 + 2.0 * k0) / 3.0                      # p = sigma_v (1 + 2 K0) / 3
    e_lcl = CH.N * (p / cm.PR) ** -CH.lam                    # LCL (T8.3) at that p
    for factor in (0.9, 0.999, 1.001, 1.1):
        expected = np.log(1.0 / factor) / CH.lam           # ln(e_LCL / e) / lam
        assert cm.k0_lcl_margin(factor * e_lcl, 100.0, k0, CH.N, CH.lam) == pytest.approx(
            expected, rel=1e-10, abs=1e-12)
