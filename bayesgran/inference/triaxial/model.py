"""The PyMC model of a programme: priors, the triaxial block, isotropic and oedometer terms.

Part of :mod:`bayesgran.inference.triaxial` (see its docstring for the model)."""

from __future__ import annotations

import numpy as np
import pymc as pm
import pytensor.tensor as pt

from ..._math import pytensor_namespace
from ...constitutive import model as cm
from ..lcl import lcl_intercept, reference_pressure, sampled_start, uses_reference
from ..ou_scale import residual_sd
from ..priors import CONSTITUTIVE_PRIORS, make_prior
from ..residuals import ar1_conditional, previous_points
from ..triaxial_spec import CORRELATION, NOISE, TEST_EFFECT, TriaxialSpec
from .op import ProgrammeOp
from .programme import Programme


def _priors(spec: TriaxialSpec) -> dict[str, dict]:
    priors = {k: dict(v) for k, v in CONSTITUTIVE_PRIORS.items()}
    for name, prior in spec.priors.items():
        priors[name] = dict(prior)
    return priors


def lcl_reference(prog: Programme, spec: TriaxialSpec) -> float | None:
    """The reference pressure (kPa) N is sampled through (:mod:`bayesgran.inference.lcl`),
    or None where N is sampled as it is."""
    return reference_pressure(prog) if uses_reference(spec.free, _priors(spec)) else None


def triaxial_start(prog: Programme, spec: TriaxialSpec) -> dict[str, float]:
    """The start values of :func:`sample_triaxial`: :func:`isotropic_fit` in the sampled
    space."""
    return sampled_start(isotropic_fit(prog, spec), lcl_reference(prog, spec))


def triaxial_coords(prog: Programme, spec: TriaxialSpec) -> dict[str, list]:
    """The model coordinates of the triaxial block: ``parameter`` and ``test``."""
    return {"parameter": list(spec.free_in_order), "test": list(prog.names)}


SCALE_FLOOR = 1e-9
"""Smallest noise scale of a channel (kPa for q and u, - for eps_v): a failed or flat
model curve cannot make a noise sd 0."""


def channel_scales(y, mask, xp=np):
    """Noise scale of each test and channel: ``max(max |y| over its recorded points,
    SCALE_FLOOR)``; y (..., channels, tests, points), mask (tests, points).

    ``xp``: a module with ``abs``, ``max`` and ``maximum`` (numpy, jax.numpy,
    pytensor.tensor).
    """
    return xp.maximum(xp.max(xp.abs(y) * mask, axis=-1), SCALE_FLOOR)


def triaxial_block(prog: Programme, spec: TriaxialSpec, source=None, b_lambda: bool = False):
    """Add the triaxial likelihood of a programme to the current PyMC model.

    The priors of the free parameters, the ``simulation_failed`` potential, ``q_obs``,
    ``eps_v_obs`` / ``u_obs`` (with ``"ar1"`` residuals their AR(1) conditional terms
    and the correlation lengths ``ell_*``; with test effects ``tau_*``, ``z_*`` and
    ``beta_*``, dims test) and, with isotropic tests, ``e_obs``, with
    oedometer tests ``e_oed_obs`` (see the module docstring). Called inside a model with
    :func:`triaxial_coords`. Returns ``(theta, y)``: the free parameters by name and the
    simulated channels ``y`` (2 or, with ``b_lambda``, 3 channels x tests x points, see
    :func:`make_forward`), for other blocks sharing the parameters or the simulation.
    """
    spec.check(source)
    _check_known_initial_states(prog, spec, source)
    priors = _priors(spec)
    free = spec.free_in_order
    mask = prog.mask
    drained = np.broadcast_to(prog.drained[:, None], mask.shape)
    op = ProgrammeOp(prog, spec, key=id(prog), b_lambda=b_lambda)
    p_ref = lcl_reference(prog, spec)
    theta = {name: make_prior(name, priors[name], None, source) for name in free
             if name != "N" or p_ref is None}
    if p_ref is not None:
        theta["N"] = lcl_intercept(theta["lam"], priors["N"], p_ref)
    x = pt.stack([theta[n] for n in free])
    y, failed = op(x)
    pm.Potential("simulation_failed",
                 pt.switch(pt.gt(failed, 0.0), np.float64(-np.inf), np.float64(0.0)))
    scales = channel_scales(y[:2], mask.astype(np.float64), pt)
    for channel, sel, row in (("q", mask, 0), ("eps_v", mask & drained, 1),
                              ("u", mask & ~drained, 1)):
        if sel.any():
            ell = (make_prior(CORRELATION[channel], priors[CORRELATION[channel]], None, source)
                   if spec.residuals == "ar1" else None)
            sigma = residual_sd(NOISE[channel], priors[NOISE[channel]], ell, source)
            test_of_point = np.nonzero(sel)[0]
            sd = sigma * scales[row][test_of_point]
            observed = (prog.q if row == 0 else prog.second)[sel]
            curve = y[row][sel]
            if spec.test_effects:
                beta = _test_effect(channel, sel.any(axis=1), priors, source)
                curve = curve * pt.exp(beta[test_of_point])
            _curve_term(f"{channel}_obs", curve, observed, sd, ell, prog.steps(sel))
    if prog.iso_names or prog.oed_names:
        sigma_e = make_prior("sigma_e", priors["sigma_e"], None, source)
        params = {n: theta.get(n, spec.fixed.get(n)) for n in ("N", "lam", "M")}
        if prog.iso_names:
            _isotropic_term(prog, params, sigma_e)
        if prog.oed_names:
            _oedometer_term(prog, params, spec, sigma_e)
    return theta, y


def _test_effect(channel, members, priors, source):
    """``beta_<channel>`` (dims test): the test effects of the ``members`` (bool per
    test: the tests with the channel), summing to zero, 0 for the others
    (:func:`centred_effects`)."""
    tau = make_prior(TEST_EFFECT[channel], priors[TEST_EFFECT[channel]], None, source)
    z = pm.Normal(f"z_{channel}", 0.0, 1.0, dims="test")
    return pm.Deterministic(f"beta_{channel}", centred_effects(z, members, tau, pt),
                            dims="test")


def centred_effects(z, members, tau, xp=np):
    """Test effects ``tau sqrt(k/(k-1)) (z - mean z)`` over the k ``members`` (0 for
    the others and when k = 1); z ~ N(0, 1) iid makes each ``N(0, tau^2)`` marginally.

    They sum to zero: the model at the parameters is the programme's mean curve, and
    the parameters that scale a whole curve (M for q) stay identified by the level of
    the tests instead of trading off against the mean effect (without it, a fit of two
    Dobrany tests put M on its lower bound and both effects at +0.8). ``xp``: numpy or
    pytensor.tensor (``sum``, ``where``).
    """
    k = int(np.sum(members))
    if k < 2:
        return 0.0 * z
    mean = xp.sum(xp.where(members, z, 0.0)) / k
    return xp.where(members, tau * np.sqrt(k / (k - 1.0)) * (z - mean), 0.0 * z)


def _curve_term(name, model, observed, sd, ell, steps):
    """``name`` ~ the curve points' residual model, one pointwise term per point.

    iid: ``N(model, sd)``. ar1: the conditional of each point given the previous one of
    its test, ``N(model + phi r_prev, sd sqrt(1 - phi^2))`` with r_prev the observed
    residual there (data), so the log-likelihood group holds the exact factorisation of
    each test's joint density (its terms sum to it; a grouped LOO sums them).
    """
    if ell is None:
        pm.Normal(name, mu=model, sigma=sd, observed=observed)
        return
    d_e1, first = steps
    prev = previous_points(first)
    shift, factor = ar1_conditional(observed[prev] - model[prev], d_e1, first, ell,
                                    pytensor_namespace())
    pm.Normal(name, mu=model + shift, sigma=sd * factor, observed=observed)


def _check_known_initial_states(prog: Programme, spec: TriaxialSpec, source) -> None:
    """With N and lam fixed, an e_shear above the LCL is a data error (named), not a
    run whose every simulation fails."""
    if prog.from_shear.any() and "N" in spec.fixed and "lam" in spec.fixed:
        sel = prog.from_shear
        cm.initial_void_ratios([n for n, s in zip(prog.names, sel) if s], prog.e_shear[sel],
                               prog.p0[sel], float(spec.fixed["N"]), float(spec.fixed["lam"]),
                               source)


def build_triaxial_model(prog: Programme, spec: TriaxialSpec, source=None):
    """The PyMC model of a programme (see the module docstring for its parts)."""
    with pm.Model(coords=triaxial_coords(prog, spec)) as model:
        triaxial_block(prog, spec, source)
    return model


def isotropic_fit(prog: Programme, spec: TriaxialSpec) -> dict[str, float]:
    """Least-squares N and lam of the ICL through the isotropic and oedometer tests
    (the free ones; the oedometer's loading branch at the K0 of the spec, with Jaky's
    K0 from M fixed, or from the mean of M's prior when M is free).

    Used only as the starting point of the optimisation before sampling (as the
    thesis calibrates the compression lines on isotropic tests first): without it the
    optimiser can settle on a mode whose ICL misses the isotropic data (measured on
    Cambria sand: every start ended at lam = 2.1 against 1.12, with a fitted void-ratio
    noise of 0.12 against 0.002). A grid over ln N in [-3, 20] and ln lam in
    [ln 0.02, ln 5], then ``scipy.optimize.least_squares`` in (ln N, ln lam) within
    those bounds.

    Returns ``{}`` (no start values: the optimiser starts from the priors) when the
    fit ends on a bound, or when it leaves lam uncertain by more than
    :data:`ICL_FIT_SD_MAX` in ln lam (its linearised sd, from the residuals' rms). That
    is the case of tests that stay well below p_ICL: there ``e ~ e_init (1 - lam p /
    p_ICL)``, so the data fix only lam / p_ICL, and the least-squares solution runs
    along that ridge (measured on a rockfill recovery replicate with p_ICL = 28 MPa and
    tests to 4 MPa: N = 3e76, lam = 12.3 without bounds, which left every one of the 64
    optimiser starts far from the posterior; in the design check, isotropic compression
    to 2 MPa with p_ICL = 11 MPa: N = 3e8, lam = 1.7 inside the bounds, sd 70 in ln lam,
    and every optimiser start ended 647 logp units below the mode at the truth).
    """
    from scipy.optimize import least_squares

    free = [n for n in ("N", "lam") if n in spec.free]
    if not (prog.iso_names or prog.oed_names) or not free:
        return {}
    p, e, e_init = prog.iso_points()
    sv, e_oed, sv_anchor, e_anchor = prog.oed_points()
    M = spec.fixed.get("M", _priors(spec)["M"].get("mu", 1.4))
    k0 = oedometer_k0({"M": M}, spec)

    def resid(z):
        N, lam = np.exp(z)
        if "N" not in free:
            N = spec.fixed["N"]
        if "lam" not in free:
            lam = spec.fixed["lam"]
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            r = np.concatenate([
                cm.icl_void_ratio(p, cm.icl_pressure(e_init, N, lam), N, lam) - e,
                cm.oedometer_void_ratio(sv, sv_anchor, e_anchor, k0, N, lam) - e_oed])
            above = cm.k0_lcl_margin(e_anchor, sv_anchor, k0, N, lam) <= 0
        r[p.size:][above] = 10.0                    # -inf in the posterior
        return np.where(np.isfinite(r), r, 10.0)

    lower, upper = np.array([-3.0, np.log(0.02)]), np.array([20.0, np.log(5.0)])
    grid = [(a, b) for a in np.arange(lower[0], upper[0] + 0.01, 0.25)
            for b in np.linspace(lower[1], upper[1], 40)]
    z0 = min(grid, key=lambda z: float(np.sum(resid(np.array(z)) ** 2)))
    fit = least_squares(resid, np.array(z0), bounds=(lower, upper))
    z = fit.x
    if np.any(np.isclose(z, lower, rtol=0, atol=1e-6) | np.isclose(z, upper, rtol=0, atol=1e-6)):
        return {}
    if "lam" in free and _ln_sd(fit)[1] > ICL_FIT_SD_MAX:   # z = (ln N, ln lam)
        return {}
    return {n: float(np.exp(z[i])) for i, n in enumerate(("N", "lam")) if n in free}


ICL_FIT_SD_MAX = 0.25
"""The largest linearised sd of ln lam at which :func:`isotropic_fit` gives start values
(measured: 0.04 on the Cambria sand data to 70 MPa, 0.11 on a rockfill test to 20 MPa;
0.47 to 4 MPa and 70 to 2 MPa at the same noise, where the fits missed lam by factors
of 2.3 and 10)."""


def _ln_sd(fit) -> np.ndarray:
    """Linearised sds of a least-squares fit's parameters: the residuals' variance (n - 2
    degrees of freedom) times the diagonal of (J'J)^+."""
    dof = max(fit.fun.size - fit.x.size, 1)
    var = float(fit.fun @ fit.fun) / dof
    return np.sqrt(var * np.diag(np.linalg.pinv(fit.jac.T @ fit.jac)))


def _isotropic_term(prog: Programme, params, sigma_e):
    xp = pytensor_namespace()
    N, lam = params["N"], params["lam"]
    p, e, e_init = prog.iso_points()
    e_model = cm.icl_void_ratio(p, cm.icl_pressure(e_init, N, lam, xp), N, lam, xp)
    pm.Normal("e_obs", mu=e_model, sigma=sigma_e, observed=e)


def oedometer_k0(params, spec: TriaxialSpec, xp=np):
    """K0 of the oedometer tests: ``spec.k0``, or Jaky's from the model's M."""
    return spec.k0 if spec.k0 is not None else cm.jaky_k0(params["M"], xp)


def _oedometer_term(prog: Programme, params, spec: TriaxialSpec, sigma_e):
    """``e_oed_obs``: the loading points after each anchor on the K0 compression line,
    and ``oedometer_above_lcl`` (-inf where an anchor lies on or above the LCL)."""
    xp = pytensor_namespace()
    N, lam = params["N"], params["lam"]
    k0 = oedometer_k0(params, spec, xp)
    sv, e, sv_anchor, e_anchor = prog.oed_points()
    e_model = cm.oedometer_void_ratio(sv, sv_anchor, e_anchor, k0, N, lam, xp)
    margin = cm.k0_lcl_margin(prog.oed_e[:, 0], prog.oed_sigma_v[:, 0], k0, N, lam, xp)
    pm.Potential("oedometer_above_lcl", pt.switch(pt.any(pt.le(margin, 0.0)),
                                                  np.float64(-np.inf), np.float64(0.0)))
    pm.Normal("e_oed_obs", mu=e_model, sigma=sigma_e, observed=e)
