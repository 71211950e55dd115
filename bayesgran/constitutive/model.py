"""Breakage-dependent critical-state model for triaxial paths (thesis ch. 8).

Every equation is written once over an array namespace ``xp`` (the ``numpy`` module,
``bayesgran._math.NUMPY`` extended with ``sin``, or ``jax.numpy``): it needs ``exp``,
``log``, ``log1p``, ``sqrt``, ``where``, ``maximum`` (and ``sin`` for
:func:`critical_stress_ratio`). Units: kPa, compression positive, reference pressure
``PR = 1 kPa``. Theory: theory.md section 6 (eqs. T8.3-T8.29, table 8.1, appendix 8.A).

Two equivalent forms of the incremental law are provided:

* the compliance form of the thesis (``A, B, C, D``), which divides by the plastic
  modulus ``H_p`` (infinite at ``eta = 0``, zero at the peak);
* the stiffness form ``D_ep = De - eta (De n_g)(n_f^T De) / (L + eta n_f^T De n_g)``
  with ``L = H_p eta = H0 G (M_p^2 - eta^2)``, finite at both ends. It is the
  Sherman-Morrison inverse of the compliance ``Ce + n_g n_f^T / H_p`` with numerator
  and denominator multiplied by ``eta``.

:func:`triaxial_rates` gives d(state)/d(e1) of a strain-controlled triaxial test
(drained ``dq = 3 dp`` or undrained ``d eps_v = 0``), shared by the JAX integrators
(:mod:`bayesgran.constitutive.paths`) and the SciPy reference
(:mod:`bayesgran.constitutive.reference`).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ..errors import DataError
from ..evolution.laws import b_lambda_from_work

__all__ = [
    "CAMBRIA_SAND",
    "CHANGHE_ROCKFILL",
    "H_P_ETA_FLOOR",
    "PARAM_NAMES",
    "PR",
    "MaterialState",
    "Params",
    "breakage_index",
    "bulk_modulus",
    "compliance",
    "critical_stress_ratio",
    "critical_void_ratio",
    "csl_void_ratio",
    "dilatancy",
    "drainage_determinant",
    "elastoplastic_stiffness",
    "flow_direction",
    "icl_pressure",
    "icl_void_ratio",
    "initial_void_ratio",
    "initial_void_ratios",
    "jaky_k0",
    "k0_lcl_margin",
    "k0_mean_stress",
    "lcl_margin",
    "isotropic_plastic_work",
    "lcl_void_ratio",
    "LIQUEFIED_P_RATIO",
    "loading_direction",
    "log_rcl_void_ratio",
    "material_state",
    "oedometer_void_ratio",
    "plastic_modulus",
    "plastic_modulus_times_eta",
    "rcl_void_ratio",
    "shear_modulus",
    "shearing_void_ratio",
    "state_parameter",
    "triaxial_rates",
    "triaxial_rates_and_determinant",
    "triaxial_rates_compliance",
    "virtual_peak_ratio",
]

PR = 1.0
"""Reference pressure pr (kPa)."""

LIQUEFIED_P_RATIO = 0.01
"""Liquefaction criterion of a strain-controlled path: the specimen has liquefied once the
mean effective stress falls to ``LIQUEFIED_P_RATIO * p0`` (1 % of the confining
pressure: 0.5 kPa at p0 = 50 kPa, below a triaxial cell's resolution of about 1 kPa,
and where the stiffnesses, which scale with p, vanish). From there the path stays at
that state (flow at zero effective stress, as a liquefied specimen does) instead of
following p -> 0, where the outcome would depend on the integrator's tolerance. It is a
property of the model, not of the step-size controller: the adaptive paths and the
SciPy reference locate the event and agree on it."""

H_P_ETA_FLOOR = 1e-9
"""The thesis' "large H_p" at eta = 0: ``H_p = L / max(eta, H_P_ETA_FLOOR)``, i.e.
about 1e9 L (plastic compliance ~1e-9 of the elastic one at the first step)."""


class Params(NamedTuple):
    """The 12 parameters of table 8.1 (a JAX pytree, so ``jax.grad`` returns a Params).

    G0 (-), mu Poisson ratio (-), lam compression index lambda (-), M critical stress
    ratio (-), N void ratio of the LCL at p = pr (-), e_cs_ref critical void ratio at
    p = 0 before breakage (-), a breakage sensitivity of e_CS0 (-), b plastic work
    scale of B_lambda (in units of pr, kPa), m dilatancy state exponent (-), d0
    dilatancy scale (-), n virtual-peak state exponent (-), H0 plastic modulus scale (-).
    """

    G0: float
    mu: float
    lam: float
    M: float
    N: float
    e_cs_ref: float
    a: float
    b: float
    m: float
    d0: float
    n: float
    H0: float


PARAM_NAMES = Params._fields

CAMBRIA_SAND = Params(G0=350.0, mu=0.25, lam=1.12, M=1.35, N=96800.0, e_cs_ref=0.58,
                      a=1.30, b=5408.0, m=0.50, d0=2.50, n=0.60, H0=0.45)
"""Table 8.1, Cambria sand."""

CHANGHE_ROCKFILL = Params(G0=400.0, mu=0.10, lam=0.20, M=1.59, N=2.05, e_cs_ref=0.59,
                          a=1.00, b=1055.0, m=0.30, d0=1.50, n=1.0, H0=0.35)
"""Table 8.1, Changhe rockfill."""


# --- compression lines (T8.3-T8.8), all in log space -------------------------------

def lcl_void_ratio(p, N, lam, xp=np):
    """LCL (T8.3): ``ln e = ln N - lambda ln(p/pr)``."""
    return xp.exp(xp.log(N) - lam * xp.log(p / PR))


def icl_pressure(e_init, N, lam, xp=np):
    """p_ICL of the ICL through e_init at p = 0: ``pr (N/e_init)^(1/lambda)`` (kPa)."""
    return PR * xp.exp((xp.log(N) - xp.log(e_init)) / lam)


def icl_void_ratio(p, p_icl, N, lam, xp=np):
    """ICL (T8.4): ``ln e = ln N - lambda ln((p + p_ICL)/pr)``."""
    return xp.exp(xp.log(N) - lam * xp.log((p + p_icl) / PR))


def lcl_margin(e_shear, p0, N, lam, xp=np):
    """``z = ln(e_LCL(p0) / e_shear) / lambda`` (-): > 0 where the ICL through (p0, e_shear)
    exists, i.e. the void ratio lies below the LCL (T8.3) at p0.

    ``exp(-z) = p0 / (p0 + p_ICL)`` on that ICL.
    """
    return ((xp.log(N) - xp.log(e_shear)) / lam) - xp.log(p0 / PR)


def initial_void_ratio(e_shear, p0, N, lam, xp=np):
    """e_init (at p = 0) of the ICL (T8.4) through ``(p0, e_shear)``; NaN where none exists.

    The inverse of :func:`shearing_void_ratio` in e_init: on the ICL
    ``p_ICL = pr (N/e_shear)^(1/lambda) - p0`` and ``e_init = N (p_ICL/pr)^(-lambda)``,
    which is ``ln e_init = ln e_shear - lambda ln(1 - exp(-z))`` with z of
    :func:`lcl_margin` (``1 - exp(-z) = p_ICL / (p0 + p_ICL)``, formed by ``-expm1``, so
    no difference of large powers is taken). Impossible where ``e_shear`` is on or above
    the LCL at p0 (``z <= 0``, ``p_ICL <= 0``): NaN there, computed on a safe argument,
    so the derivative of the selected branch stays finite under every namespace (JAX
    callers flag the NaN as a failed simulation; NumPy callers with known N and lam use
    :func:`initial_void_ratios`, which raises). p0 in kPa, void ratios (-).
    """
    z = lcl_margin(e_shear, p0, N, lam, xp)
    possible = z > 0.0
    z_safe = xp.where(possible, z, 1.0)
    log_e_init = xp.log(e_shear) - lam * xp.log(-xp.expm1(-z_safe))
    return xp.where(possible, xp.exp(log_e_init), np.nan)


def initial_void_ratios(names, e_shear, p0, N, lam, path=None) -> np.ndarray:
    """NumPy :func:`initial_void_ratio` of named tests at known N and lam.

    Raises :class:`~bayesgran.errors.DataError` naming every test whose ``e_shear``
    is on or above the LCL at its p0 (no ICL passes through it), with the LCL value.
    """
    e_shear, p0 = np.asarray(e_shear, dtype=float), np.asarray(p0, dtype=float)
    z = lcl_margin(e_shear, p0, N, lam)
    bad = [f"test '{n}': e_shear = {e:g} at p0 = {p:g} kPa is not below the LCL there "
           f"(e_LCL = {lcl_void_ratio(p, N, lam):.6g})"
           for n, e, p, zi in zip(names, e_shear, p0, z) if not zi > 0.0]
    if bad:
        raise DataError("; ".join(bad) + f" with N = {N:g}, lambda = {lam:g}: no isotropic "
                        "compression line of the model reaches that state; check the void "
                        "ratio (is it e at the start of shear?) or the compression line",
                        path, column="e_shear")
    return initial_void_ratio(e_shear, p0, N, lam)


def jaky_k0(M, xp=np):
    """Jaky's ``K0 = 1 - sin phi_cs`` with ``sin phi_cs = 3M/(6 + M)`` (the inverse of
    :func:`critical_stress_ratio`, M in triaxial compression); K0 (-)."""
    return 1.0 - 3.0 * M / (6.0 + M)


def k0_mean_stress(sigma_v, k0):
    """Mean stress of a K0 (1D) state, ``p = sigma_v (1 + 2 K0)/3`` (kPa)."""
    return sigma_v * (1.0 + 2.0 * k0) / 3.0


def k0_lcl_margin(e, sigma_v, k0, N, lam, xp=np):
    """:func:`lcl_margin` of a K0 (1D) state (e, sigma_v in kPa): > 0 where it lies below
    the LCL at its mean stress :func:`k0_mean_stress` (an oedometer anchor the loading
    branch can start from)."""
    return lcl_margin(e, k0_mean_stress(sigma_v, k0), N, lam, xp)


def oedometer_void_ratio(sigma_v, sigma_v_anchor, e_anchor, k0, N, lam, xp=np):
    """Void ratio on the loading branch of an oedometer test (1D, K0), kPa stresses.

    The branch follows the ICL (T8.4) in mean stress ``p = sigma_v (1 + 2 K0)/3``
    (:func:`k0_mean_stress`), anchored at ``(sigma_v_anchor, e_anchor)``: the ICL of
    e_init = :func:`initial_void_ratio` of the anchor, ``e = N ((p + p_ICL)/pr)^-lambda``
    with ``p_ICL = pr (N/e_anchor)^(1/lambda) - p_anchor``. Written as
    ``ln e = ln e_anchor - lambda log1p((p - p_anchor)/pr (e_anchor/N)^(1/lambda))``,
    which forms no e_init and stays finite (and differentiable) for ``p >= p_anchor``
    even where the anchor is above the LCL (``p_ICL <= 0``, no e_init): a caller flags
    that case with :func:`lcl_margin` of the anchor.
    """
    dp = k0_mean_stress(sigma_v, k0) - k0_mean_stress(sigma_v_anchor, k0)
    ratio = xp.exp((xp.log(e_anchor) - xp.log(N)) / lam)
    return xp.exp(xp.log(e_anchor) - lam * xp.log1p(dp / PR * ratio))


def csl_void_ratio(p, gamma, p_csl, lam, xp=np):
    """CSL (T8.5): ``ln e = ln Gamma - lambda ln((p + p_CSL)/pr)``."""
    return xp.exp(xp.log(gamma) - lam * xp.log((p + p_csl) / PR))


def log_rcl_void_ratio(p, e_cs0, N, lam, xp=np):
    """ln e_RCL (T8.6-T8.7), ``e_RCL = N / (p/pr + (N/e_CS0)^(1/lambda))^lambda``.

    With ``log_x = (ln N - ln e_CS0)/lambda`` (about 12 for Cambria sand, where the
    power itself would be ~1e5 and its lambda-th power ~1e6) this is
    ``ln N - lambda (log_x + log1p(p/pr exp(-log_x)))``: no large power is formed,
    and at p = 0 it is exactly ``ln e_CS0``.
    """
    log_x = (xp.log(N) - xp.log(e_cs0)) / lam
    return xp.log(N) - lam * (log_x + xp.log1p(p / PR * xp.exp(-log_x)))


def rcl_void_ratio(p, e_cs0, N, lam, xp=np):
    """e_RCL(p) (T8.6-T8.7), see :func:`log_rcl_void_ratio`."""
    return xp.exp(log_rcl_void_ratio(p, e_cs0, N, lam, xp))


def state_parameter(e, p, e_cs0, N, lam, xp=np):
    """Modified state parameter (T8.8): ``Psi = e - e_RCL(p)``."""
    return e - rcl_void_ratio(p, e_cs0, N, lam, xp)


def breakage_index(w_p, b, xp=np):
    """B_lambda (T8.15): ``W_p / (b pr + W_p)`` with pr = :data:`PR`; w_p in kPa."""
    return b_lambda_from_work(w_p, b, PR)


def critical_void_ratio(b_lambda, e_cs_ref, a, xp=np):
    """e_CS0 (T8.17): ``e_CS,ref exp(-a B_lambda)``."""
    return e_cs_ref * xp.exp(-a * b_lambda)


# --- elasticity (T8.20-T8.22) ------------------------------------------------------

def shear_modulus(p, e, G0, xp=np):
    """Richart: ``G = G0 (2.97 - e)^2/(1 + e) sqrt(p pr)`` (kPa)."""
    return G0 * (2.97 - e) ** 2 / (1.0 + e) * xp.sqrt(p * PR)


def bulk_modulus(G, mu):
    """``K = G 2(1 + mu)/(3(1 - 2 mu))`` (kPa)."""
    return G * 2.0 * (1.0 + mu) / (3.0 * (1.0 - 2.0 * mu))


# --- plasticity (T8.23-T8.29) ------------------------------------------------------

def critical_stress_ratio(phi_cs, xp=np):
    """``M = 6 sin phi_cs / (3 - sin phi_cs)`` (triaxial compression), phi_cs in radians."""
    s = xp.sin(phi_cs)
    return 6.0 * s / (3.0 - s)


def loading_direction(eta, xp=np):
    """Unit normal of ``f = q - eta p``: ``n_f = (-eta, 1)/sqrt(1 + eta^2)`` (v, s parts)."""
    r = xp.sqrt(1.0 + eta * eta)
    return -eta / r, 1.0 / r


def dilatancy(psi, eta, d0, m, M, xp=np):
    """``d_g = d0 (exp(m Psi) - eta/M)`` (positive = contractive)."""
    return d0 * (xp.exp(m * psi) - eta / M)


def flow_direction(d_g, xp=np):
    """``n_g = (d_g, 1)/sqrt(1 + d_g^2)`` (v, s parts)."""
    r = xp.sqrt(1.0 + d_g * d_g)
    return d_g / r, 1.0 / r


def virtual_peak_ratio(psi, M, n, xp=np):
    """``M_p = M exp(-n Psi)``."""
    return M * xp.exp(-n * psi)


def plastic_modulus_times_eta(G, eta, psi, M, n, H0, xp=np):
    """``L = H_p eta = H0 G (M_p^2 - eta^2)`` (kPa), finite at eta = 0."""
    m_p = virtual_peak_ratio(psi, M, n, xp)
    return H0 * G * (m_p * m_p - eta * eta)


def plastic_modulus(G, eta, psi, M, n, H0, xp=np):
    """``H_p = H0 G (M_p^2 - eta^2)/eta`` with the thesis' "large H_p" at eta = 0.

    The division uses ``max(eta, H_P_ETA_FLOOR)``, so at eta = 0 H_p ~= 1e9 L.
    """
    return plastic_modulus_times_eta(G, eta, psi, M, n, H0, xp) / xp.maximum(eta, H_P_ETA_FLOOR)


def elastoplastic_stiffness(K, G, nf, ng, eta, L):
    """``D_ep = De - eta (De n_g)(n_f^T De)/(L + eta n_f^T De n_g)``, ``De = diag(K, 3G)``.

    nf, ng are (v, s) pairs. Returns (D11, D12, D21, D22) with
    ``(dp, dq) = D_ep (d eps_v, d eps_s)``.
    """
    nfv, nfs = nf
    ngv, ngs = ng
    g3 = 3.0 * G
    ag_v, ag_s = K * ngv, g3 * ngs          # De n_g
    af_v, af_s = K * nfv, g3 * nfs          # De^T n_f = (n_f^T De)^T
    c = eta / (L + eta * (nfv * ag_v + nfs * ag_s))
    return K - c * ag_v * af_v, -c * ag_v * af_s, -c * ag_s * af_v, g3 - c * ag_s * af_s


def compliance(K, G, nf, ng, h_p):
    """Thesis compliance (appendix 8.A): ``(d eps_v, d eps_s) = [[A, B], [C, D]] (dp, dq)``.

    ``A = 1/K + n_fv n_gv/H_p``, ``B = n_fs n_gv/H_p``, ``C = n_fv n_gs/H_p``,
    ``D = 1/(3G) + n_fs n_gs/H_p``.
    """
    nfv, nfs = nf
    ngv, ngs = ng
    return (1.0 / K + nfv * ngv / h_p, nfs * ngv / h_p, nfv * ngs / h_p,
            1.0 / (3.0 * G) + nfs * ngs / h_p)


# --- isotropic compression stage (appendix 8.A step 1) -------------------------------

_GL_X, _GL_W = np.polynomial.legendre.leggauss(48)


def shearing_void_ratio(p0, e_init, N, lam, xp=np):
    """e_s0: void ratio at the start of shearing, on the ICL through e_init at p = p0."""
    return icl_void_ratio(p0, icl_pressure(e_init, N, lam, xp), N, lam, xp)


def isotropic_plastic_work(p0, e_init, N, lam, xp=np):
    """``W_p0 ~= int_{e_s0}^{e_init} p de/(1 + e)`` along the ICL (kPa).

    ``p(e) = pr (N/e)^(1/lambda) - p_ICL`` on the ICL; the integral is taken in
    ``u = ln e`` (``de = e du``) by 48-point Gauss-Legendre quadrature, which is exact
    to round-off for the smooth integrand here and differentiable in every argument.
    """
    log_n = xp.log(N)
    log_e1 = xp.log(e_init)
    log_e0 = log_n - lam * xp.log((p0 + icl_pressure(e_init, N, lam, xp)) / PR)
    half = 0.5 * (log_e1 - log_e0)
    mid = 0.5 * (log_e1 + log_e0)
    total = 0.0
    for x, w in zip(_GL_X, _GL_W):
        u = mid + half * float(x)
        e = xp.exp(u)
        p = PR * (xp.exp((log_n - u) / lam) - xp.exp((log_n - log_e1) / lam))
        total = total + float(w) * p * e / (1.0 + e)
    return half * total


# --- the local material state and the triaxial rates -------------------------------

class MaterialState(NamedTuple):
    """Derived quantities at a stress-strain state (see :func:`material_state`)."""

    eta: object
    psi: object
    b_lambda: object
    G: object
    K: object
    nf: tuple
    ng: tuple
    L: object


def material_state(p, q, e, w_p, theta, xp=np):
    """eta, Psi, B_lambda, G, K, n_f, n_g and L = H_p eta at (p, q, e, W_p)."""
    eta = q / p
    b_lambda = breakage_index(w_p, theta.b, xp)
    e_cs0 = critical_void_ratio(b_lambda, theta.e_cs_ref, theta.a, xp)
    psi = state_parameter(e, p, e_cs0, theta.N, theta.lam, xp)
    G = shear_modulus(p, e, theta.G0, xp)
    K = bulk_modulus(G, theta.mu)
    nf = loading_direction(eta, xp)
    ng = flow_direction(dilatancy(psi, eta, theta.d0, theta.m, theta.M, xp), xp)
    L = plastic_modulus_times_eta(G, eta, psi, theta.M, theta.n, theta.H0, xp)
    return MaterialState(eta, psi, b_lambda, G, K, nf, ng, L)


def _rates(p, q, dv, ds, dp, dq, ms, e_s0, xp):
    """Assemble d(p, q, eps_v, eps_s, e, W_p)/d e1 from the strain and stress rates."""
    dvp = dv - dp / ms.K                    # plastic strain rates: total - elastic
    dsp = ds - dq / (3.0 * ms.G)
    dw = xp.maximum(p * dvp + q * dsp, 0.0)  # Macaulay bracket <p d eps_v^p + q d eps_s^p>
    return dp, dq, dv, ds, -(1.0 + e_s0) * dv, dw


def triaxial_rates(p, q, e, w_p, theta, e_s0, drained, xp=np):
    """Stiffness form: d(p, q, eps_v, eps_s, e, W_p)/d e1 of strain-controlled triaxial.

    Unknowns (d eps_v, d eps_s) per unit d e1 solve the 2x2 system

        d eps_v / 3 + d eps_s = 1                          (axial strain, e1 = eps_s + eps_v/3)
        c_v d eps_v + c_s d eps_s = 0                      (drainage constraint)

    with ``(c_v, c_s) = (D21 - 3 D11, D22 - 3 D12)`` for drained (dq - 3 dp = 0 with
    (dp, dq) = D_ep (d eps_v, d eps_s)) and ``(1, 0)`` for undrained (d eps_v = 0).
    Cramer: ``det = c_s/3 - c_v``, ``d eps_v = c_s/det``, ``d eps_s = -c_v/det``; then
    (dp, dq) = D_ep (d eps_v, d eps_s). ``drained`` may be an array of 0/1 (it is
    selected with ``where``), so drained and undrained tests can share one vmap.
    """
    return triaxial_rates_and_determinant(p, q, e, w_p, theta, e_s0, drained, xp)[0]


def triaxial_rates_and_determinant(p, q, e, w_p, theta, e_s0, drained, xp=np):
    """(:func:`triaxial_rates`, :func:`drainage_determinant`) from one material state."""
    ms = material_state(p, q, e, w_p, theta, xp)
    (d11, d12, d21, d22), c_v, c_s, det = _drainage_system(ms, drained, xp)
    dv = c_s / det
    ds = -c_v / det
    return _rates(p, q, dv, ds, d11 * dv + d12 * ds, d21 * dv + d22 * ds, ms, e_s0, xp), det


def _drainage_system(ms, drained, xp):
    d = elastoplastic_stiffness(ms.K, ms.G, ms.nf, ms.ng, ms.eta, ms.L)
    c_v = xp.where(drained, d[2] - 3.0 * d[0], 1.0)
    c_s = xp.where(drained, d[3] - 3.0 * d[1], 0.0)
    return d, c_v, c_s, c_s / 3.0 - c_v


def drainage_determinant(p, q, e, w_p, theta, drained, xp=np):
    """``det`` of the 2x2 system of :func:`triaxial_rates` (kPa; -1 undrained).

    Drained, it is ``G + 3K > 0`` in the elastic start, and the strain rates are
    ``c / det``: where ``det`` changes sign the constraint dq = 3 dp cannot be met
    with increasing e1 (a limit point, d eps / d e1 -> infinity). A fixed-step
    integrator that steps across a sign change has stepped over that singularity.
    """
    ms = material_state(p, q, e, w_p, theta, xp)
    return _drainage_system(ms, drained, xp)[3]


def triaxial_rates_compliance(p, q, e, w_p, theta, e_s0, drained, xp=np):
    """Thesis compliance form (appendix 8.A step 3), d(state)/d e1.

    Drained (dq = 3 dp): ``dp = 3/(A + 3B + 3C + 9D)``; undrained (d eps_v = 0):
    ``dq = A/(AD - BC)``, ``dp = -B/(AD - BC)``. H_p from :func:`plastic_modulus`.
    """
    ms = material_state(p, q, e, w_p, theta, xp)
    h_p = ms.L / xp.maximum(ms.eta, H_P_ETA_FLOOR)
    a_, b_, c_, d_ = compliance(ms.K, ms.G, ms.nf, ms.ng, h_p)
    dp_dr = 3.0 / (a_ + 3.0 * b_ + 3.0 * c_ + 9.0 * d_)
    det = a_ * d_ - b_ * c_
    dp = xp.where(drained, dp_dr, -b_ / det)
    dq = xp.where(drained, 3.0 * dp_dr, a_ / det)
    dv = a_ * dp + b_ * dq
    ds = c_ * dp + d_ * dq
    return _rates(p, q, dv, ds, dp, dq, ms, e_s0, xp)
