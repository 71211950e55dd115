"""Stiff and extreme triaxial cases (issue 5): every scheme on every case, never NaN.

Matrix: Changhe rockfill and Cambria sand (table 8.1; Cambria's N = 96800,
lambda = 1.12), confining pressures 50 kPa and 70 MPa, dense drained paths through the
peak into softening (Psi0 < 0) and loose undrained paths toward liquefaction
(p -> 0, Psi0 > 0), plus a dense undrained and a loose drained path so the initial
state parameter spans -0.4 .. +0.4. Every path starts at eta = 0 (isotropic stress).

Schemes: the fixed-step ``thesis``, ``stiffness`` and ``stiffness_euler`` of
:mod:`bayesgran.constitutive.paths` (2000 steps) and the adaptive Dormand-Prince of
:mod:`bayesgran.constitutive.adaptive` (rtol 1e-8). For every case x scheme either
status == 0 and every output is finite, or status != 0 and every output is *still*
finite (the path is frozen at the last valid state). The adaptive scheme, when the SciPy
Radau reference (rtol 1e-10) succeeds, must match the final q within 1e-4 relative.

At 70 MPa isotropic compression with breakage pulls every e_init close to the RCL, so
the reachable Psi0 there is only about -0.12 .. +0.13 (Cambria) and -0.12 .. +0.01
(Changhe): the +-0.4 extremes are covered at 50 kPa. Shapes (n_steps, n_out,
max_steps) are the same for every case, so each scheme compiles once.
"""

from __future__ import annotations

import functools
import warnings

import numpy as np
import pytest

from bayesgran.constitutive import model as cm
from bayesgran.constitutive.cases import EXTREME_AXIAL_STRAIN, EXTREME_CASES
from bayesgran.constitutive.reference import reference_triaxial

jax = pytest.importorskip("jax")
paths = pytest.importorskip("bayesgran.constitutive.paths")
ad = pytest.importorskip("bayesgran.constitutive.adaptive")

N_STEPS = 2000
N_OUT = 101
AXIAL_STRAIN = EXTREME_AXIAL_STRAIN
ADAPTIVE_RTOL, ADAPTIVE_ATOL, MAX_STEPS = 1e-8, 1e-10, 20000
Q_END_RTOL = 1e-4

CASES = EXTREME_CASES
CASE_IDS = [c[0] for c in CASES]
SCHEMES = (*paths.SCHEMES, "adaptive")


def initial_state_parameter(theta, p0, e_init):
    """Psi at the start of shearing: e_s0 on the ICL, B_lambda from the isotropic W_p."""
    e_s0 = cm.shearing_void_ratio(p0, e_init, theta.N, theta.lam)
    w_p0 = cm.isotropic_plastic_work(p0, e_init, theta.N, theta.lam)
    e_cs0 = cm.critical_void_ratio(cm.breakage_index(w_p0, theta.b), theta.e_cs_ref, theta.a)
    return float(cm.state_parameter(e_s0, p0, e_cs0, theta.N, theta.lam))


@functools.cache
def _reference(case_id):
    """SciPy reference for a case, or None if it fails (e.g. liquefaction, p -> 0)."""
    _, theta, p0, e_init, drained, _, _ = CASES[CASE_IDS.index(case_id)]
    with warnings.catch_warnings(), np.errstate(all="ignore"):
        warnings.simplefilter("ignore")
        try:
            ref = reference_triaxial(theta, p0, e_init, AXIAL_STRAIN, drained, n_out=N_OUT)
        except (ValueError, FloatingPointError, ArithmeticError):
            return None
    if not ref.success or not np.all(np.isfinite(ref.q)):
        return None
    return ref


@functools.cache
def run_case(case_id, scheme):
    """(status, dict of float output arrays) for one case x scheme (cached)."""
    _, theta, p0, e_init, drained, _, _ = CASES[CASE_IDS.index(case_id)]
    if scheme == "adaptive":
        out = ad.simulate_triaxial_adaptive(theta, p0, e_init, AXIAL_STRAIN, drained,
                                            n_out=N_OUT, rtol=ADAPTIVE_RTOL,
                                            atol=ADAPTIVE_ATOL, max_steps=MAX_STEPS)
    else:
        out = paths.simulate_triaxial(theta, p0, e_init, AXIAL_STRAIN, drained,
                                      n_steps=N_STEPS, scheme=scheme)
    arrays = {k: np.asarray(v) for k, v in out._asdict().items() if k != "status"}
    return int(out.status), arrays


def test_cambria_parameters_are_the_stiff_ones():
    assert cm.CAMBRIA_SAND.N == 96800.0 and cm.CAMBRIA_SAND.lam == 1.12


def test_matrix_covers_psi_range():
    psis = [initial_state_parameter(c[1], c[2], c[3]) for c in CASES]
    assert min(psis) <= -0.35 and max(psis) >= 0.35
    assert min(psis) >= -0.4 and max(psis) <= 0.4


@pytest.mark.parametrize("case", CASES, ids=CASE_IDS)
def test_initial_state_parameter_in_intended_range(case):
    name, theta, p0, e_init, _, (lo, hi), _ = case
    psi0 = initial_state_parameter(theta, p0, e_init)
    assert lo <= psi0 <= hi, (name, psi0)


@pytest.mark.parametrize("scheme", SCHEMES)
@pytest.mark.parametrize("case", CASES, ids=CASE_IDS)
def test_extreme_case_finite_or_clean_failure(case, scheme):
    name, _theta, p0, _e_init, drained, _, kind = case
    status, out = run_case(name, scheme)

    # never NaN / inf, whatever the status
    for key, arr in out.items():
        assert np.all(np.isfinite(arr)), (name, scheme, status, key)
    allowed = (0, 1, 2) if scheme == "adaptive" else (0, 1)
    assert status in allowed

    p, q = out["p"], out["q"]
    # every test starts at eta = 0 (isotropic p0)
    assert q[0] == 0.0 and p[0] == pytest.approx(p0, rel=1e-14)
    assert np.all(p > 0.0)
    if not drained:
        np.testing.assert_allclose(out["eps_v"], 0.0, atol=1e-12)

    ref = _reference(name)
    if status == 0:
        if kind == "softening":             # through the peak into softening
            k = int(np.argmax(q))
            assert 0 < k < len(q) - 1 and q[-1] < 0.9 * q[k], (name, scheme)
        elif kind == "liquefaction":
            assert p[-1] < p0
        elif kind == "dilative":
            assert p[-1] > p0
        if scheme == "adaptive" and ref is not None:
            err = abs(q[-1] - ref.q[-1]) / abs(ref.q[-1])
            assert err < Q_END_RTOL, (name, q[-1], ref.q[-1], err)
    else:
        # a clean failure is expected only where the path heads for p -> 0
        assert kind == "liquefaction", (name, scheme, status)
        assert p.min() < 0.01 * p0, (name, scheme, p.min())


# A prior draw (benchmarks/work_precision.py, draw-03) whose drained test at 400 kPa
# meets a limit point at e1 ~ 0.018: the Radau reference and the adaptive scheme stop
# there; the fixed-step schemes stepped over it with status 0 before the guard.
LIMIT_POINT = cm.Params(
    G0=403.94366811979853, mu=0.20849118354272697, lam=0.28219608277224967,
    M=1.2414224111609529, N=6.319628918347618, e_cs_ref=0.7110627291074096,
    a=0.31763583852384264, b=890.8157377836229, m=1.015791172838104,
    d0=4.349143677452398, n=1.5269566394152851, H0=0.8971821677442802)


@pytest.mark.parametrize("scheme", ["thesis", "stiffness", "stiffness_euler"])
@pytest.mark.parametrize("n_steps", [200, 3200])
def test_fixed_step_schemes_refuse_to_cross_a_drained_limit_point(scheme, n_steps):
    from bayesgran.constitutive.adaptive import simulate_triaxial_adaptive
    from bayesgran.constitutive.paths import simulate_triaxial

    path = simulate_triaxial(LIMIT_POINT, 400.0, 0.35, 0.25, True, n_steps=n_steps,
                             scheme=scheme)
    assert int(path.status) == 1
    e1_stop = float(path.e1[np.argmax(np.asarray(path.q) == float(path.q[-1]))])
    assert 0.005 < e1_stop < 0.03                       # frozen near the limit point
    assert np.all(np.isfinite(np.asarray(path.q)))
    for rtol in (1e-3, 1e-6):        # a loose tolerance stepped over it before the guard
        adaptive = simulate_triaxial_adaptive(LIMIT_POINT, 400.0, 0.35, 0.25, True, rtol=rtol,
                                              atol=rtol / 100)
        assert int(adaptive.status) == 2


# --- liquefaction, a property of the model (issue 16, hole 11) -------------------------------

LIQUEFYING = [c for c in CASES if c[-1] == "liquefaction" and c[2] == 50.0]


@pytest.mark.parametrize("case", LIQUEFYING, ids=[c[0] for c in LIQUEFYING])
def test_liquefaction_is_an_event_that_does_not_move_with_rtol(case):
    """The loose undrained 50 kPa paths followed p -> 0: Changhe's succeeded at rtol 1e-4
    and 1e-6 (p = 2e-10 kPa, a spurious q tail) and failed at 1e-8. Now every rtol and the
    SciPy reference stop at p = LIQUEFIED_P_RATIO p0, at the same strain and q."""
    name, theta, p0, e_init, drained, _, _ = case
    floor = cm.LIQUEFIED_P_RATIO * p0
    ref = reference_triaxial(theta, p0, e_init, AXIAL_STRAIN, drained, n_out=N_OUT)
    assert ref.success and ref.liquefied
    k_ref = int(np.argmax(ref.p <= floor * (1 + 1e-9)))
    assert ref.p[-1] == pytest.approx(floor, rel=1e-9) and 0 < k_ref < N_OUT - 1
    for rtol in (1e-4, 1e-6, 1e-8):
        out = ad.simulate_triaxial_adaptive(theta, p0, e_init, AXIAL_STRAIN, drained,
                                            n_out=N_OUT, rtol=rtol, atol=1e-3 * rtol,
                                            max_steps=MAX_STEPS)
        p, q = np.asarray(out.p), np.asarray(out.q)
        assert int(out.status) == 0 and bool(out.liquefied), (name, rtol)
        assert p[-1] == pytest.approx(floor, rel=1e-9)
        assert np.all(p >= floor * (1 - 1e-9))
        k = int(np.argmax(p <= floor * (1 + 1e-9)))
        assert abs(k - k_ref) <= 1                      # the same output strain (0.125 %)
        np.testing.assert_array_equal(q[k + 1:], q[-1])  # the state is held after it
        assert abs(q[-1] - ref.q[-1]) <= 10 * rtol * abs(ref.q[-1]), (name, rtol)


def test_paths_that_do_not_reach_the_criterion_are_unchanged():
    """Cambria at 70 MPa falls to 2.0 % of p0 (at the end of the path) and Changhe to 47 %:
    not liquefied."""
    for case in CASES:
        if case[-1] == "liquefaction" and case[2] > 50.0:
            status, out = run_case(case[0], "adaptive")
            assert status == 0 and not out["liquefied"]
            assert out["p"].min() > 1.5 * cm.LIQUEFIED_P_RATIO * case[2]


def test_the_reference_reports_a_solver_failure_instead_of_raising(monkeypatch):
    from bayesgran.constitutive import reference

    def broken(p, q, e, w_p, theta, e_s0, drained):
        raise ValueError("array must not contain infs or NaNs")
    monkeypatch.setattr(reference, "triaxial_rates", broken)
    ref = reference.reference_triaxial(cm.CHANGHE_ROCKFILL, 50.0, 0.2, 0.1, True, n_out=5)
    assert not ref.success and not ref.liquefied and np.all(np.isnan(ref.q))
