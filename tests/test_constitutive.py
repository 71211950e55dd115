"""Constitutive model (thesis ch. 8): closed forms, elastic limit, JAX paths vs SciPy.

e_init for Changhe rockfill is not given in the thesis; these tests use e_init = 0.35
(recorded here and in the report). Cambria sand: e_init = 0.52 (thesis).
"""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from bayesgran.constitutive import model as cm
from bayesgran.errors import DataError
from bayesgran.constitutive.reference import (
    isotropic_plastic_work_quad,
    reference_triaxial,
)

jax = pytest.importorskip("jax")
jnp = pytest.importorskip("jax.numpy")
paths = pytest.importorskip("bayesgran.constitutive.paths")

CH, CA = cm.CHANGHE_ROCKFILL, cm.CAMBRIA_SAND
E_INIT_CHANGHE = 0.35
E_INIT_CAMBRIA = 0.52

# (id, params, p0 kPa, e_init, final axial strain, drained)
PATHS = [
    ("changhe-drained-400", CH, 400.0, E_INIT_CHANGHE, 0.25, True),
    ("changhe-drained-2000", CH, 2000.0, E_INIT_CHANGHE, 0.25, True),
    ("changhe-undrained-400", CH, 400.0, E_INIT_CHANGHE, 0.25, False),
    ("changhe-undrained-2000", CH, 2000.0, E_INIT_CHANGHE, 0.25, False),
    ("cambria-drained-4000", CA, 4000.0, E_INIT_CAMBRIA, 0.40, True),
    ("cambria-undrained-16700", CA, 16700.0, E_INIT_CAMBRIA, 0.40, False),
]
N_STEPS_TIGHT = 4000


# --- closed forms --------------------------------------------------------------------

@pytest.mark.parametrize("theta", [CH, CA], ids=["changhe", "cambria"])
@pytest.mark.parametrize("xp", [np, jnp], ids=["numpy", "jax"])
def test_rcl_at_zero_pressure_is_e_cs0(theta, xp):
    for b_lambda in (0.0, 0.3, 1.0):
        e_cs0 = cm.critical_void_ratio(b_lambda, theta.e_cs_ref, theta.a, xp)
        e0 = cm.rcl_void_ratio(xp.asarray(0.0), e_cs0, theta.N, theta.lam, xp)
        np.testing.assert_allclose(float(e0), float(e_cs0), rtol=1e-14)
        np.testing.assert_allclose(float(e_cs0), theta.e_cs_ref * np.exp(-theta.a * b_lambda),
                                   rtol=1e-14)


def test_rcl_matches_direct_power_form():
    p = np.array([0.0, 1.0, 400.0, 4000.0, 52000.0])
    for theta in (CH, CA):
        e_cs0 = 0.5
        direct = theta.N / (p + (theta.N / e_cs0) ** (1.0 / theta.lam)) ** theta.lam
        np.testing.assert_allclose(cm.rcl_void_ratio(p, e_cs0, theta.N, theta.lam), direct,
                                   rtol=1e-12)
        psi = cm.state_parameter(0.4, p, e_cs0, theta.N, theta.lam)
        np.testing.assert_allclose(psi, 0.4 - direct, rtol=1e-12, atol=1e-14)


def test_compression_lines():
    N, lam = CH.N, CH.lam
    np.testing.assert_allclose(cm.lcl_void_ratio(cm.PR, N, lam), N, rtol=1e-15)
    np.testing.assert_allclose(cm.lcl_void_ratio(100.0, N, lam), N * 100.0 ** -lam, rtol=1e-14)
    p_icl = cm.icl_pressure(0.35, N, lam)
    np.testing.assert_allclose(p_icl, (N / 0.35) ** (1 / lam), rtol=1e-13)
    np.testing.assert_allclose(cm.icl_void_ratio(0.0, p_icl, N, lam), 0.35, rtol=1e-13)
    np.testing.assert_allclose(cm.icl_void_ratio(400.0, p_icl, N, lam),
                               N * (400.0 + p_icl) ** -lam, rtol=1e-13)
    np.testing.assert_allclose(cm.shearing_void_ratio(400.0, 0.35, N, lam),
                               N * (400.0 + p_icl) ** -lam, rtol=1e-13)
    np.testing.assert_allclose(cm.csl_void_ratio(50.0, 0.9, 10.0, 0.1), 0.9 * 60.0 ** -0.1,
                               rtol=1e-14)
    # Cambria: p_ICL = (96800/0.52)^(1/1.12) without overflow, ICL through e_init
    p_icl = cm.icl_pressure(0.52, CA.N, CA.lam)
    np.testing.assert_allclose(cm.icl_void_ratio(0.0, p_icl, CA.N, CA.lam), 0.52, rtol=1e-13)


def test_breakage_index_and_moduli():
    np.testing.assert_allclose(cm.breakage_index(1055.0, 1055.0), 0.5)
    assert cm.breakage_index(0.0, 1055.0) == 0.0
    G = cm.shear_modulus(400.0, 0.35, 400.0)
    np.testing.assert_allclose(G, 400.0 * (2.97 - 0.35) ** 2 / 1.35 * 20.0, rtol=1e-14)
    for mu in (0.1, 0.25, 0.3):
        K = cm.bulk_modulus(1.0, mu)
        # Poisson ratio recovered from K and G (isotropic elasticity)
        np.testing.assert_allclose((3 * K - 2.0) / (2 * (3 * K + 1.0)), mu, rtol=1e-14)


def test_critical_stress_ratio():
    np.testing.assert_allclose(cm.critical_stress_ratio(np.pi / 6), 1.2, rtol=1e-14)
    # table 8.1 gives M directly: M = 1.35 <-> phi_cs ~ 33.5 degrees
    phi = np.arcsin(3 * 1.35 / (6 + 1.35))
    np.testing.assert_allclose(cm.critical_stress_ratio(phi), 1.35, rtol=1e-14)


def test_plasticity_functions():
    nfv, nfs = cm.loading_direction(0.5)
    np.testing.assert_allclose([nfv, nfs], np.array([-0.5, 1.0]) / np.sqrt(1.25))
    d_g = cm.dilatancy(-0.1, 0.5, 1.5, 0.3, 1.59)
    np.testing.assert_allclose(d_g, 1.5 * (np.exp(-0.03) - 0.5 / 1.59))
    ngv, ngs = cm.flow_direction(d_g)
    np.testing.assert_allclose(ngv ** 2 + ngs ** 2, 1.0)
    h_p = cm.plastic_modulus(100.0, 0.5, -0.1, 1.59, 1.0, 0.35)
    np.testing.assert_allclose(h_p, 0.35 * 100 * ((1.59 * np.exp(0.1)) ** 2 - 0.25) / 0.5)
    # the thesis' "large H_p" at eta = 0
    assert cm.plastic_modulus(100.0, 0.0, 0.0, 1.59, 1.0, 0.35) > 1e9


def _state(theta, eta):
    p, e, w_p = 1000.0, 0.4, 200.0
    return cm.material_state(p, eta * p, e, w_p, theta)


@pytest.mark.parametrize("eta", [0.2, 0.9, 1.5, 2.1])
@pytest.mark.parametrize("theta", [CH, CA], ids=["changhe", "cambria"])
def test_stiffness_is_inverse_of_compliance(theta, eta):
    ms = _state(theta, eta)
    d = np.array(cm.elastoplastic_stiffness(ms.K, ms.G, ms.nf, ms.ng, ms.eta, ms.L)).reshape(2, 2)
    c = np.array(cm.compliance(ms.K, ms.G, ms.nf, ms.ng, ms.L / ms.eta)).reshape(2, 2)
    np.testing.assert_allclose(d @ c, np.eye(2), atol=1e-10)
    np.testing.assert_allclose(c @ d, np.eye(2), atol=1e-10)


def test_stiffness_finite_at_eta_zero_and_peak():
    ms = _state(CH, 0.0)
    d = cm.elastoplastic_stiffness(ms.K, ms.G, ms.nf, ms.ng, ms.eta, ms.L)
    np.testing.assert_allclose(d, [ms.K, 0.0, 0.0, 3 * ms.G], rtol=1e-15)
    # at the virtual peak L = 0 (H_p = 0): compliance is singular, D_ep is finite
    ms = _state(CH, 1.0)
    d = cm.elastoplastic_stiffness(ms.K, ms.G, ms.nf, ms.ng, ms.eta, 0.0)
    assert np.all(np.isfinite(d))
    rates = cm.triaxial_rates(1000.0, 0.0, 0.4, 200.0, CH, 0.4, True)
    assert np.all(np.isfinite(rates))
    rates = cm.triaxial_rates_compliance(1000.0, 0.0, 0.4, 200.0, CH, 0.4, False)
    assert np.all(np.isfinite(rates))


@pytest.mark.parametrize("theta,p0,e_init", [(CH, 400.0, 0.35), (CH, 4000.0, 0.35),
                                             (CA, 4000.0, 0.52), (CA, 68900.0, 0.52)])
def test_isotropic_plastic_work_quadrature(theta, p0, e_init):
    gl = cm.isotropic_plastic_work(p0, e_init, theta.N, theta.lam)
    np.testing.assert_allclose(gl, isotropic_plastic_work_quad(p0, e_init, theta.N, theta.lam),
                               rtol=1e-11)
    assert gl > 0


# --- JAX paths -----------------------------------------------------------------------

def test_elastic_limit():
    theta = CH._replace(H0=1e12)
    p0, ea = 400.0, 0.01
    e_s0 = cm.shearing_void_ratio(p0, E_INIT_CHANGHE, theta.N, theta.lam)
    G = cm.shear_modulus(p0, e_s0, theta.G0)
    K = cm.bulk_modulus(G, theta.mu)
    for scheme in ("stiffness", "thesis"):
        # undrained elastic: p, e (hence G) constant, so q = 3 G e1 exactly
        out = paths.simulate_triaxial(theta, p0, E_INIT_CHANGHE, ea, False, n_steps=200,
                                      scheme=scheme)
        np.testing.assert_allclose(np.asarray(out.q), 3 * G * np.asarray(out.e1), rtol=1e-8)
        np.testing.assert_allclose(np.asarray(out.p), p0, rtol=1e-10)
        # drained elastic: initial slope dq/de1 = E = 9KG/(3K + G)
        out = paths.simulate_triaxial(theta, p0, E_INIT_CHANGHE, 1e-9, True, n_steps=1,
                                      scheme=scheme)
        np.testing.assert_allclose(float(out.q[1] / out.e1[1]), 9 * K * G / (3 * K + G),
                                   rtol=1e-7)
        np.testing.assert_allclose(np.asarray(out.w_p), float(out.w_p[0]), rtol=1e-9)


@pytest.fixture(scope="module")
def references():
    out = {}
    for name, theta, p0, e_init, ea, drained in PATHS:
        e1 = np.linspace(0.0, ea, N_STEPS_TIGHT + 1)
        ref = reference_triaxial(theta, p0, e_init, ea, drained, e1_eval=e1)
        assert ref.success
        out[name] = ref
    return out


@pytest.mark.parametrize("name,theta,p0,e_init,ea,drained", PATHS, ids=[c[0] for c in PATHS])
def test_stiffness_scheme_matches_reference(references, name, theta, p0, e_init, ea, drained):
    ref = references[name]
    out = paths.simulate_triaxial(theta, p0, e_init, ea, drained, n_steps=N_STEPS_TIGHT,
                                  scheme="stiffness")
    assert int(out.status) == 0
    q = np.asarray(out.q)
    np.testing.assert_allclose(q[-1], ref.q[-1], rtol=1e-4)
    np.testing.assert_allclose(q.max(), ref.q.max(), rtol=1e-4)
    np.testing.assert_allclose(np.asarray(out.p), ref.p, rtol=1e-4)
    np.testing.assert_allclose(np.asarray(out.e), ref.e, rtol=1e-5)
    np.testing.assert_allclose(np.asarray(out.u), ref.u, atol=1e-4 * p0)


@pytest.mark.parametrize("name,theta,p0,e_init,ea,drained", PATHS, ids=[c[0] for c in PATHS])
def test_thesis_scheme_close_to_reference(references, name, theta, p0, e_init, ea, drained):
    # first-order Euler on the compliance form: same equations, looser agreement
    ref = references[name]
    out = paths.simulate_triaxial(theta, p0, e_init, ea, drained, n_steps=N_STEPS_TIGHT,
                                  scheme="thesis")
    assert int(out.status) == 0
    q = np.asarray(out.q)
    np.testing.assert_allclose(q[-1], ref.q[-1], rtol=5e-3)
    np.testing.assert_allclose(q.max(), ref.q.max(), rtol=5e-3)


def test_convergence_orders(references):
    name, theta, p0, e_init, ea, drained = PATHS[4]
    ref_end = references[name].q[-1]

    def err(scheme, n):
        q = paths.simulate_triaxial(theta, p0, e_init, ea, drained, n_steps=n, scheme=scheme).q
        return abs(float(q[-1]) / ref_end - 1.0)

    for scheme, order in (("stiffness", 2.0), ("stiffness_euler", 1.0), ("thesis", 1.0)):
        rate = np.log2(err(scheme, 500) / err(scheme, 1000))
        assert abs(rate - order) < 0.3, (scheme, rate)


def test_eta_zero_start_no_nan():
    for scheme in paths.SCHEMES:
        out = paths.simulate_triaxial(CA, 4000.0, 0.52, 0.4, True, n_steps=300, scheme=scheme)
        assert int(out.status) == 0
        for field in out:
            assert np.all(np.isfinite(np.asarray(field)))
        assert float(out.q[0]) == 0.0 and float(out.q[1]) > 0.0


def test_failure_status_keeps_outputs_finite():
    # one step of 40 % axial strain overshoots; a very loose sand liquefies (p -> 0)
    for args in ((CA, 16700.0, 0.52, 0.4, False, 1), (CA, 2000.0, 0.9, 0.4, False, 4000)):
        theta, p0, e_init, ea, drained, n = args
        out = paths.simulate_triaxial(theta, p0, e_init, ea, drained, n_steps=n)
        assert int(out.status) == 1
        for field in out:
            assert np.all(np.isfinite(np.asarray(field)))
        assert np.all(np.asarray(out.p) > 0)


def test_vmap_equals_loop():
    p0 = np.array([400.0, 1200.0, 2000.0])
    drained = np.array([True, False, True])
    prog = paths.simulate_programme(CH, p0, E_INIT_CHANGHE, 0.25, drained, n_steps=300)
    assert prog.q.shape == (3, 301)
    for i in range(3):
        one = paths.simulate_triaxial(CH, p0[i], E_INIT_CHANGHE, 0.25, bool(drained[i]),
                                      n_steps=300)
        for a, b in zip(prog, one):
            np.testing.assert_allclose(np.asarray(a)[i], np.asarray(b), rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("drained", [True, False], ids=["drained", "undrained"])
def test_gradient_matches_finite_differences(drained):
    theta = cm.Params(*(float(v) for v in CH))
    n = 200

    def final_q(t):
        return paths.simulate_triaxial(t, 800.0, E_INIT_CHANGHE, 0.1, drained, n_steps=n).q[-1]

    grad = jax.jit(jax.grad(final_q))(theta)
    f = jax.jit(final_q)
    for name in cm.PARAM_NAMES:
        v = getattr(theta, name)
        h = 1e-6 * abs(v)
        fd = (float(f(theta._replace(**{name: v + h}))) -
              float(f(theta._replace(**{name: v - h})))) / (2 * h)
        g = float(getattr(grad, name))
        assert np.isfinite(g), name
        np.testing.assert_allclose(g, fd, rtol=1e-4, atol=1e-6 * abs(float(f(theta))) / abs(v),
                                   err_msg=name)


def test_package_import_is_jax_free():
    code = ("import sys, bayesgran, bayesgran.constitutive, bayesgran.constitutive.model, "
            "bayesgran.constitutive.reference; "
            "assert 'jax' not in sys.modules, 'jax imported'")
    subprocess.run([sys.executable, "-c", code], check=True)


# --- void ratio at the start of shear -> initial state (issue 13) ---------------------

@pytest.mark.parametrize("theta, p0, e_shear", [(CH, 400.0, 0.30), (CH, 4000.0, 0.25),
                                                (CA, 4000.0, 0.45), (CA, 52000.0, 0.30)],
                         ids=["changhe-400", "changhe-4000", "cambria-4000", "cambria-52000"])
@pytest.mark.parametrize("xp", [np, jnp], ids=["numpy", "jax"])
def test_initial_void_ratio_inverts_the_forward_isotropic_stage(theta, p0, e_shear, xp):
    e_init = cm.initial_void_ratio(xp.asarray(e_shear), p0, theta.N, theta.lam, xp)
    assert float(e_init) > e_shear
    back = cm.shearing_void_ratio(p0, e_init, theta.N, theta.lam, xp)
    assert abs(float(back) - e_shear) < 1e-12
    # the direct power form p_ICL = pr (N/e_c)^(1/lam) - p0, e_init = N p_ICL^-lam
    p_icl = (theta.N / e_shear) ** (1.0 / theta.lam) - p0
    np.testing.assert_allclose(float(e_init), theta.N * p_icl ** (-theta.lam), rtol=1e-10)


def test_initial_void_ratio_derivatives_match_central_differences():
    args = np.array([0.30, 400.0, CH.N, CH.lam])        # e_shear, p0, N, lam

    def f(a):
        return cm.initial_void_ratio(a[0], a[1], a[2], a[3], jnp)

    grad = np.asarray(jax.grad(f)(jnp.asarray(args)))
    for i in range(4):
        h = 1e-6 * args[i]
        up, down = args.copy(), args.copy()
        up[i] += h
        down[i] -= h
        fd = (cm.initial_void_ratio(*up) - cm.initial_void_ratio(*down)) / (2 * h)
        assert grad[i] == pytest.approx(fd, rel=1e-7), i
    assert np.all(np.isfinite(grad)) and np.all(grad != 0)


def test_initial_void_ratio_above_the_lcl_is_refused_or_nan():
    e_lcl = cm.lcl_void_ratio(400.0, CH.N, CH.lam)
    for xp in (np, jnp):
        assert np.isnan(float(cm.initial_void_ratio(xp.asarray(e_lcl * 1.01), 400.0, CH.N,
                                                    CH.lam, xp)))
    # the NaN branch leaves a finite (zero) derivative: no NaN reaches a sampler
    g = jax.grad(lambda n: jnp.where(jnp.isfinite(cm.initial_void_ratio(0.7, 400.0, n, CH.lam,
                                                                        jnp)), 1.0, 0.0))(CH.N)
    assert np.isfinite(float(g))
    with pytest.raises(DataError, match=r"test 'D400': e_shear = 0\.7 at p0 = 400 kPa is not "
                                        r"below the LCL there \(e_LCL = 0\.61"):
        cm.initial_void_ratios(["D100", "D400"], [0.3, 0.7], [100.0, 400.0], CH.N, CH.lam,
                               "lab.csv")
    ok = cm.initial_void_ratios(["D100"], [0.3], [100.0], CH.N, CH.lam)
    assert cm.shearing_void_ratio(100.0, ok, CH.N, CH.lam)[0] == pytest.approx(0.3, abs=1e-12)
