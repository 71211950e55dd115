"""Bayesian calibration of the ch. 8 constitutive model on triaxial, isotropic and
oedometer tests.

Model. A programme of strain-controlled triaxial tests (drained and undrained, each
with its p0 and e_init or e_shear) is integrated in one ``vmap`` call by the adaptive
Dormand-Prince 5(4) scheme (:mod:`bayesgran.constitutive.adaptive`, default rtol
1e-6, atol 1e-9: its error against the Radau reference is ~1e-6 in q, 1-2 orders
below the noise of any laboratory curve, at ~1/10 of the work of the fixed-step RK2
of the same accuracy), output at the recorded axial strains. Isotropic compression
tests enter through the ICL (T8.4) in closed form: ``e(p) = N / ((p + p_ICL)/pr)^lam``
with ``p_ICL = pr (N / e_init)^(1/lam)``.

Initial state. A test gives e_init (void ratio at p = 0, before isotropic compression)
or e_shear (at the start of shear, after consolidation to p0: what labs report). For
the latter e_init is the ICL through (p0, e_shear) at the sampled N and lam
(:func:`~bayesgran.constitutive.model.initial_void_ratio`), inside the JAX simulation;
where e_shear lies on or above the LCL at p0 no ICL passes through it: the simulation
of that draw fails (status 3, -inf, counted); with N and lam fixed it is a data error.

Oedometer tests (1D, K0). Under a constant stress ratio eta the model's yield surface
``f = q - eta p`` moves with the stress: the loading index ``n_f . dsigma`` is 0 and
the shear mechanism gives no plastic strain, so 1D compression (eta constant at
``3 (1 - K0)/(1 + 2 K0)``) has no plastic volume change except through the
compression line. The loading branch is therefore taken on the ICL in mean stress
``p = sigma_v (1 + 2 K0)/3`` (:func:`~bayesgran.constitutive.model.oedometer_void_ratio`),
assuming the compression line in p does not depend on eta (elastic compression, as on
the ICL, neglected). K0: Jaky's ``1 - sin phi_cs``, ``sin phi_cs = 3M/(6 + M)`` from
the model's M (so the term depends on M as well), or ``TriaxialSpec.k0`` fixed. The
line is anchored at the first loading point (e_init from e0 at p(sigma_v,first) by
the same inversion; an anchor on or above the LCL gives -inf through the
``oedometer_above_lcl`` potential): the anchor is exact by construction and left out
of the likelihood, the other loading points enter ``e_oed_obs`` with sd ``sigma_e``.
Unloading points are left out by rule: the model has no unloading law for the
compression lines (they are kept in ``constant_data`` for the report).

Noise model (matched by ``data/make_triaxial.py`` and :mod:`bayesgran.study.triaxial`):

* q (kPa): sd ``sigma_q * s_q``, with ``s_q`` the largest |model q| of the test over
  its recorded points (:func:`channel_scales`, floored at :data:`SCALE_FLOOR`);
* eps_v (drained tests): sd ``sigma_eps_v * s_v``, ``s_v`` its largest |model eps_v|;
* u (undrained tests): sd ``sigma_u * s_u``, ``s_u`` its largest |model u|;
* e (isotropic and oedometer tests): sd ``sigma_e`` (absolute).

So one relative noise level per channel serves tests from 50 kPa to 70 MPa. The scale
is a function of the parameters (a proper density; piecewise differentiable), not of
the observations (the largest |observed| value sits above the curve's peak by about
one noise sd, which biased the sds low). Residuals (``TriaxialSpec.residuals``):

* ``"iid"``: the points of a curve are independent given the model;
* ``"ar1"``: per test and channel the residual is a stationary Ornstein-Uhlenbeck
  process in the axial strain, ``corr = exp(-|de1| / ell)``, one correlation length
  per channel shared by the tests (``ell_q``, ``ell_eps_v``, ``ell_u``). It is a
  Gaussian process with the exponential kernel, a Kennedy-O'Hagan discrepancy whose
  likelihood is exact and O(n): Markov, so a test's density factorises into one
  conditional term per point (:mod:`bayesgran.inference.residuals`), uneven strain
  steps need nothing special, and dense records stop narrowing the intervals once
  the points are closer than ell. A low-rank GP would need a rank and a basis (and
  their sensitivity study) and gives an approximate density. The terms are written
  as ``pm.Normal`` observations of the conditional ``N(model + phi r_prev, sd^2
  (1 - phi^2))``, r_prev the observed residual at the previous point (data), so
  ``log_likelihood`` holds the exact factorisation under the usual names and a LOO
  grouped by test sums them. (PyMC's own posterior predictive of these nodes would
  condition on the observed neighbours: replicated curves come from
  :func:`predict_paths` / :func:`predict_at_points`, which draw OU paths.)
  Dense records fix ``sigma^2 / ell`` rather than sigma and ell (a ridge, r = 0.96-0.97
  on Dobrany sand), so each sd is sampled as ``sigma / sqrt(ell)`` under the same prior
  (:mod:`bayesgran.inference.ou_scale`); ``sigma_*`` are deterministics.

Test effects (``TriaxialSpec.test_effects``). Under either residual model the model
curve of test j and channel c can be scaled by a factor of its own,
``y_model exp(beta_jc)``, ``beta_jc ~ N(0, tau_c^2)`` marginally, ``tau_c`` (``tau_q``,
``tau_eps_v``, ``tau_u``) the between-test sd, non-centred through ``z_jc ~ N(0, 1)``
and centred over the tests of the channel so that they sum to zero
(:func:`centred_effects`: the parameters give the mean curve). This is the
between-experiment part of a Kennedy-O'Hagan discrepancy: the misfit of one parameter
set that differs from test to test (on measured sands a peak strength 20-45 % off at
another confining pressure and density) and that points along one curve cannot
average away. It vanishes where the curve does (q = eps_v = 0 at the start of shear),
keeps the sign of the curve, and leaves the noise scale on the unscaled model. A test
that was fitted keeps its ``beta`` draws in predictions; a new test (leave-one-test-out)
draws ``beta`` from ``N(0, tau^2)`` (a new member of the population, independent of the
fitted effects), and its density integrates beta out by adaptive Gauss-Hermite
quadrature (:func:`test_log_density`). With few tests tau is informed mostly by its
prior. Because the effects sum to zero, the parameters' intervals stay about as wide as
without them (measured on Dobrany); what widens is the predictive band of a new test.

``log_likelihood`` holds one term per recorded point: ``q_obs``, ``eps_v_obs``,
``u_obs``, ``e_obs`` (isotropic) and ``e_oed_obs`` (oedometer).

Gradients. The adaptive loop is differentiable in forward mode only, so one call
returns the outputs and their Jacobian with respect to the free parameters
(``jax.jacfwd``: one batched pass with one tangent per free parameter), wrapped as a
PyTensor Op whose gradient is ``J^T g`` (the Jacobian is an output of the same node,
so the simulation runs once per logp-and-gradient evaluation) and, for the JAX
samplers, as a ``jax.custom_vjp`` function of the same JAX code.

Failures. A simulation whose status is not 0 (step limit, non-finite state or p <= 0
that step reduction could not avoid; 3: an impossible initial state) or whose Jacobian
is not finite gives a log-likelihood of -inf through the ``simulation_failed``
potential; its outputs are the frozen finite state and its Jacobian is set to 0, so no
NaN reaches the sampler. Liquefaction is not a failure: a path whose p falls to
:data:`~bayesgran.constitutive.model.LIQUEFIED_P_RATIO` p0 holds that state (a
property of the model, located as an event; it does not move with rtol), so the -inf
region does not depend on the integrator's tolerance there. With the PyMC sampler
every draw counts the failed simulations of its trajectory in ``sample_stats``
(``simulation_failures``, next to ``simulations``); with the JAX samplers the total
count of the run is in ``sample_stats.attrs``.

Parameters. The 12 parameters of table 8.1 (:class:`~bayesgran.constitutive.Params`)
are either free (a prior, default :data:`~bayesgran.inference.priors.CONSTITUTIVE_PRIORS`)
or fixed at a value given by the scene. This module imports JAX.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from collections.abc import Mapping, Sequence

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp
import numpy as np
import pymc as pm
import pytensor.tensor as pt
from pytensor.graph.basic import Apply
from pytensor.graph.op import Op
from scipy.special import logsumexp

from .._math import pytensor_namespace
from ..constitutive import model as cm
from ..constitutive.adaptive import simulate_programme_adaptive
from ..errors import DataError, SceneError, SimulationError
from ..interrupt import stop_sampling
from .lcl import LCL_REFERENCE, lcl_intercept, reference_pressure, sampled_start, uses_reference
from .ou_scale import per_root_ell_name, residual_sd
from .priors import CONSTITUTIVE_PRIORS, make_prior
from .residuals import (ar1_conditional, ar1_log_terms, normal_log_density, ou_path,
                        previous_points)
from .triaxial_spec import (CORRELATION, NOISE, NOISE_PARAMETERS, NUTS_SAMPLERS, TEST_EFFECT,
                            TriaxialSpec)

__all__ = ["CORRELATION", "NOISE", "NUTS_SAMPLERS", "SCALE_FLOOR", "TEST_EFFECT",
           "CountingNUTS", "Programme", "ProgrammeOp", "TriaxialSpec",
           "add_triaxial_results", "build_triaxial_model", "calibrate_triaxial",
           "centred_effects", "channel_scales", "contraction", "failure_counts",
           "fisher_groups", "identification", "initial_void_ratios", "isotropic_fit",
           "laplace_covariance", "laplace_start", "lcl_reference", "make_forward",
           "make_simulator", "oedometer_k0", "posterior_mean", "predict_at_points",
           "predict_paths", "programme", "read_truth", "sample_triaxial", "sampled_as",
           "test_log_density", "triaxial_block", "triaxial_coords", "triaxial_start"]

@dataclass(frozen=True, eq=False)
class Programme:
    """A test programme as padded arrays (tests x points); ``mask`` marks real points.

    p0 (kPa); e_init (void ratio at p = 0, NaN where the test gave e_shear) and
    e_shear (at the start of shear, NaN where it gave e_init); drained, axial_strain
    (final e1 of each test), e1 (recorded axial strains, padded with the last one),
    q (kPa), second (eps_v of drained tests, u in kPa of undrained ones); the
    isotropic tests: iso_e_init, iso_p (kPa), iso_e, iso_mask; the oedometer tests:
    oed_sigma_v (kPa) and oed_e of the loading branch (the first point, the anchor,
    included), oed_mask, and the unloading branch oed_unload_sigma_v, oed_unload_e,
    oed_unload_mask (kept for the report, not in the likelihood).
    """

    names: tuple[str, ...]
    p0: np.ndarray
    e_init: np.ndarray
    e_shear: np.ndarray
    drained: np.ndarray
    axial_strain: np.ndarray
    e1: np.ndarray
    mask: np.ndarray
    q: np.ndarray
    second: np.ndarray
    iso_names: tuple[str, ...] = ()
    iso_e_init: np.ndarray = field(default_factory=lambda: np.zeros(0))
    iso_p: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    iso_e: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    iso_mask: np.ndarray = field(default_factory=lambda: np.zeros((0, 0), bool))
    oed_names: tuple[str, ...] = ()
    oed_sigma_v: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    oed_e: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    oed_mask: np.ndarray = field(default_factory=lambda: np.zeros((0, 0), bool))
    oed_unload_sigma_v: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    oed_unload_e: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    oed_unload_mask: np.ndarray = field(default_factory=lambda: np.zeros((0, 0), bool))

    @property
    def from_shear(self) -> np.ndarray:
        """True for the tests whose initial state is given by e_shear."""
        return np.isfinite(self.e_shear)

    @property
    def e_given(self) -> np.ndarray:
        """The void ratio each test gave: e_shear where given, else e_init (finite)."""
        return np.where(self.from_shear, self.e_shear, self.e_init)

    def iso_points(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The isotropic points flattened: p (kPa), observed e, and each point's e_init."""
        m = self.iso_mask
        return (self.iso_p[m], self.iso_e[m],
                np.broadcast_to(self.iso_e_init[:, None], m.shape)[m])

    def oed_points(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The oedometer loading points after each anchor, flattened: sigma_v (kPa),
        observed e, and each point's anchor sigma_v (kPa) and e."""
        m = self.oed_mask.copy()
        m[:, :1] = False
        anchor_sv = np.broadcast_to(self.oed_sigma_v[:, :1], m.shape)
        anchor_e = np.broadcast_to(self.oed_e[:, :1], m.shape)
        return self.oed_sigma_v[m], self.oed_e[m], anchor_sv[m], anchor_e[m]

    def steps(self, select: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Strain step to the previous point of its test and first-point flags of the
        points ``select`` (a tests x points mask), flattened in test order."""
        d_e1 = np.diff(self.e1, axis=1, prepend=self.e1[:, :1])
        first = np.zeros(self.e1.shape, bool)
        first[:, 0] = True
        return d_e1[select], first[select]


def _pad(rows: Sequence[np.ndarray], width: int, fill_last: bool) -> np.ndarray:
    out = np.zeros((len(rows), width))
    for i, r in enumerate(rows):
        out[i, :r.size] = r
        out[i, r.size:] = r[-1] if fill_last else 0.0
    return out


def _padded_block(rows: Sequence[np.ndarray]):
    """(values padded with the last one, zeros-padded values, mask) of ragged rows."""
    width = max((len(r) for r in rows), default=0)
    if not rows:
        return np.zeros((0, 0)), np.zeros((0, 0)), np.zeros((0, 0), bool)
    ones = [np.ones(len(r)) for r in rows]
    return (_pad(rows, width, True), _pad(rows, width, False),
            _pad(ones, width, False).astype(bool))


def _e_init(test, kind: str) -> float:
    e0 = test.metadata.get("e_init")
    if e0 is None:
        raise DataError(f"{kind} test '{test.name}' has no e_init (the void ratio before "
                        "isotropic compression, which places it on the ICL): add an "
                        "e_init column", test.path)
    return float(e0)


def _initial_state(test) -> tuple[float, float]:
    """(e_init, e_shear) of a triaxial test, NaN for the one it did not give."""
    e_init, e_shear = test.metadata.get("e_init"), test.metadata.get("e_shear")
    if (e_init is None) == (e_shear is None):
        has = "both" if e_init is not None else "neither"
        raise DataError(f"triaxial test '{test.name}' gives {has} of e_init (the void ratio "
                        "before isotropic compression, at p = 0) and e_shear (the void "
                        "ratio at the start of shear, after consolidation to p0): give "
                        "exactly one", test.path)
    return (np.nan, float(e_shear)) if e_init is None else (float(e_init), np.nan)


def _check_strain_steps(test) -> None:
    steps = np.diff(test.axial_strain)
    bad = np.nonzero(~(steps > 0))[0]
    if bad.size:
        e = float(test.axial_strain[bad[0] + 1])
        raise DataError(f"test '{test.name}': the axial strain does not increase at "
                        f"{e:.6g} ({100 * e:.6g} %, point {bad[0] + 2} of the test, "
                        f"{bad.size} such point(s)): the curves' residual model needs "
                        "strictly increasing strains; the reader's merge_repeated cleaning "
                        "option merges repeated readings", test.path, column="axial_strain")


def _oedometer_rows(test):
    """(sigma_v, e) of the loading and unloading branches of an oedometer test.

    The unloading void ratios continue the loading branch's strain-to-e map, which is
    affine in the axial strain (1D: d e = -(1 + e) d eps_v, eps_v = eps_a), fitted
    exactly through the first and last loading points of ``test.e``.
    """
    sv, eps, e = (np.asarray(a, dtype=float) for a in
                  (test.sigma_v_kPa, test.axial_strain, test.e))
    if sv.size < 2 or not np.all(np.diff(sv) > 0):
        raise DataError(f"oedometer test '{test.name}': the loading branch needs at least 2 "
                        "points of increasing sigma_v (the first one anchors the "
                        "compression line)", test.path, column="sigma_v_kPa")
    slope = (e[-1] - e[0]) / (eps[-1] - eps[0])
    sv_un = np.asarray(test.unloading_sigma_v_kPa, dtype=float)
    e_un = e[0] + slope * (np.asarray(test.unloading_axial_strain, dtype=float) - eps[0])
    return sv, e, sv_un, e_un


def programme(tests, isotropic=(), oedometer=()) -> Programme:
    """Pack :class:`~bayesgran.io_triaxial.TriaxialTest` s, isotropic and oedometer tests.

    A triaxial test gives ``metadata["e_init"]`` or ``metadata["e_shear"]`` (exactly
    one); its axial strains must increase strictly (the AR(1) residuals are degenerate
    on repeated strains). Oedometer tests (``OedometerTest``: ``sigma_v_kPa``,
    ``axial_strain``, ``e``, ``unloading_sigma_v_kPa``, ``unloading_axial_strain``)
    enter on their loading branch.
    """
    if not tests:
        raise DataError("no triaxial test to calibrate on")
    width = max(len(t) for t in tests)
    second = [t.eps_v if t.drained else t.u_kPa for t in tests]
    for t, s in zip(tests, second):
        _check_strain_steps(t)
        for label, v in (("q_kPa", t.q_kPa), ("eps_v" if t.drained else "u_kPa", s)):
            if not np.max(np.abs(v)) > 0:
                raise DataError(f"test '{t.name}': {label} is zero at every point (a "
                                "channel that was not recorded?)", t.path, column=label)
    states = np.array([_initial_state(t) for t in tests]).reshape(len(tests), 2)
    iso = list(isotropic)
    iso_p, _, iso_mask = _padded_block([t.p_kPa for t in iso])
    oed = [_oedometer_rows(t) for t in oedometer]
    oed_sv, _, oed_mask = _padded_block([r[0] for r in oed])
    un_width = max((r[2].size for r in oed), default=0)
    un_sv, un_e = np.zeros((len(oed), un_width)), np.zeros((len(oed), un_width))
    un_mask = np.zeros((len(oed), un_width), bool)
    for i, r in enumerate(oed):
        un_sv[i, :r[2].size], un_e[i, :r[2].size], un_mask[i, :r[2].size] = r[2], r[3], True
    return Programme(
        names=tuple(t.name for t in tests),
        p0=np.array([t.p0_kPa for t in tests]),
        e_init=states[:, 0], e_shear=states[:, 1],
        drained=np.array([t.drained for t in tests]),
        axial_strain=np.array([t.axial_strain[-1] for t in tests]),
        e1=_pad([t.axial_strain for t in tests], width, True),
        mask=_pad([np.ones(len(t)) for t in tests], width, False).astype(bool),
        q=_pad([t.q_kPa for t in tests], width, False),
        second=_pad(second, width, False),
        iso_names=tuple(t.name for t in iso),
        iso_e_init=np.array([_e_init(t, "isotropic") for t in iso]),
        iso_p=iso_p, iso_e=_padded_block([t.e for t in iso])[1], iso_mask=iso_mask,
        oed_names=tuple(t.name for t in oedometer),
        oed_sigma_v=oed_sv, oed_e=_padded_block([r[1] for r in oed])[1], oed_mask=oed_mask,
        oed_unload_sigma_v=un_sv, oed_unload_e=un_e, oed_unload_mask=un_mask,
    )


# --- the simulator with its Jacobian ------------------------------------------------

def _full_theta(x, spec: TriaxialSpec):
    # scatter into one vector: building Params from Python constants for the fixed
    # parameters makes jacfwd through the adaptive loop ~8x slower (measured)
    base = jnp.asarray([spec.fixed.get(n, 0.0) for n in cm.PARAM_NAMES], dtype=jnp.float64)
    idx = np.array([cm.PARAM_NAMES.index(n) for n in spec.free_in_order])
    return cm.Params(*base.at[idx].set(x))


def initial_void_ratios(prog: Programme, theta, xp=jnp):
    """(e_init, possible) of every test at the parameters ``theta`` (a Params).

    e_init as given, or :func:`~bayesgran.constitutive.model.initial_void_ratio` of
    e_shear at p0 for the tests that gave e_shear; ``possible`` is False where that
    state lies on or above the LCL (e_init is then replaced by e_shear, finite, and the
    simulation is flagged as failed).
    """
    e_given = xp.asarray(prog.e_given)
    if not prog.from_shear.any():
        return e_given, np.ones(len(prog.names), bool)
    from_shear = np.asarray(prog.from_shear)
    e_inv = cm.initial_void_ratio(e_given, xp.asarray(prog.p0), theta.N, theta.lam, xp)
    margin = cm.lcl_margin(e_given, xp.asarray(prog.p0), theta.N, theta.lam, xp)
    possible = xp.logical_or(~from_shear, margin > 0.0)
    return xp.where(xp.logical_and(from_shear, possible), e_inv, e_given), possible


def _simulate(prog: Programme, spec: TriaxialSpec, theta, e1):
    """The adaptive paths of the programme at ``theta`` (a Params), output at ``e1``
    (tests x points), with status 3 where the initial state is impossible."""
    e_init, possible = initial_void_ratios(prog, theta, jnp)
    r = simulate_programme_adaptive(theta, prog.p0, e_init, prog.axial_strain, prog.drained,
                                    e1_eval=e1, rtol=spec.rtol, atol=spec.atol,
                                    max_steps=spec.max_steps)
    return r._replace(status=jnp.where(possible, r.status, 3))


def make_forward(prog: Programme, spec: TriaxialSpec, b_lambda: bool = False):
    """The JAX function ``x -> (y, status)`` of the free parameters ``x`` (no gradient).

    ``y`` (2, tests, points): q (kPa) and the second channel (eps_v, or u in kPa) at
    the recorded axial strains, by the adaptive scheme of ``spec``; with ``b_lambda``,
    (3, tests, points) with the breakage index B_lambda (T8.15, -) as third channel
    (for likelihoods of the PSD after a test, :mod:`bayesgran.inference.joint`).
    ``status`` (tests,): 0 for a finished simulation (see
    :mod:`bayesgran.constitutive.adaptive`), 3 where e_shear is on or above the LCL
    at p0 for these N and lambda.
    """
    drained, e1 = jnp.asarray(prog.drained), jnp.asarray(prog.e1)

    def forward(x):
        theta = _full_theta(x, spec)
        r = _simulate(prog, spec, theta, e1)
        channels = [r.q, jnp.where(drained[:, None], r.eps_v, r.u)]
        if b_lambda:
            channels.append(cm.breakage_index(r.w_p, theta.b, jnp))
        return jnp.stack(channels), r.status

    return forward


def make_simulator(prog: Programme, spec: TriaxialSpec, b_lambda: bool = False):
    """The JAX function ``x -> (y, failed, J)`` of the free parameters ``x``.

    ``y`` as in :func:`make_forward` (``b_lambda``: the third channel B_lambda);
    ``failed``: number of tests whose simulation failed (float); ``J`` = dy/dx
    (channels, tests, points, n_free), 0 where the simulation failed. A
    ``jax.custom_vjp`` whose backward pass is ``J^T g`` (forward-mode inside).
    """
    forward = make_forward(prog, spec, b_lambda)

    def outputs(x):
        y, status = forward(x)
        return y, (y, status)

    def with_jacobian(x):
        jac, (y, status) = jax.jacfwd(outputs, has_aux=True)(x)
        bad = (status != 0) | ~jnp.all(jnp.isfinite(jac), axis=(0, 2, 3))
        ok = ~jnp.any(bad) & jnp.all(jnp.isfinite(y))
        jac = jnp.where(ok, jac, 0.0)
        y = jnp.where(jnp.isfinite(y), y, 0.0)
        failed = jnp.where(ok, 0.0, jnp.maximum(jnp.sum(bad), 1).astype(jnp.float64))
        return y, failed, jac

    @jax.custom_vjp
    def simulate(x):
        return with_jacobian(x)

    def fwd(x):
        out = with_jacobian(x)
        return out, out[2]

    def bwd(jac, cts):
        ct_y = cts[0]
        return (jnp.tensordot(ct_y, jac, axes=ct_y.ndim),)

    simulate.defvjp(fwd, bwd)
    return simulate


# --- the PyTensor Op ------------------------------------------------------------------

_COUNTS = {"simulations": 0, "failures": 0}
"""Simulations run and failed in this process (per-draw deltas go to sample_stats)."""


def failure_counts() -> dict[str, int]:
    """A copy of this process's simulation counters."""
    return dict(_COUNTS)


class ProgrammeOp(Op):
    """PyTensor Op: free parameters -> (y, failed, J) of :func:`make_simulator`.

    ``b_lambda``: y has the third channel B_lambda. Pickled (to the chain processes)
    as its programme and spec, rebuilt on arrival.
    """

    __props__ = ("key", "b_lambda")

    def __init__(self, prog: Programme, spec: TriaxialSpec, key: int, b_lambda: bool = False):
        self.prog, self.spec, self.key, self.b_lambda = prog, spec, key, b_lambda
        self.simulate = make_simulator(prog, spec, b_lambda)
        self.jitted = jax.jit(self.simulate)
        self.out_shape = (3 if b_lambda else 2,) + prog.mask.shape
        self.n_free = len(spec.free_in_order)

    def make_node(self, x):
        x = pt.as_tensor_variable(x).astype("float64")
        outs = [pt.tensor(dtype="float64", shape=self.out_shape), pt.dscalar(),
                pt.tensor(dtype="float64", shape=self.out_shape + (self.n_free,))]
        return Apply(self, [x], outs)

    def perform(self, node, inputs, output_storage):
        y, failed, jac = self.jitted(inputs[0])
        failed = float(failed)
        _COUNTS["simulations"] += 1
        _COUNTS["failures"] += int(failed > 0)
        output_storage[0][0] = np.asarray(y)
        output_storage[1][0] = np.asarray(failed)
        output_storage[2][0] = np.asarray(jac)

    def grad(self, inputs, output_grads):
        from pytensor.gradient import DisconnectedType

        g = output_grads[0]
        if isinstance(g.type, DisconnectedType):  # only `failed` is used downstream
            return [pt.zeros_like(inputs[0])]
        _, _, jac = self(inputs[0])
        return [pt.tensordot(g, jac, axes=len(self.out_shape))]

    def connection_pattern(self, node):
        return [[True, False, False]]  # y depends on x; failed and J carry no gradient

    def __reduce__(self):  # pickled to the chain processes: rebuild from the function
        return (ProgrammeOp, (self.prog, self.spec, self.key, self.b_lambda))


try:  # numpyro (through pm.sample) translates the graph to JAX
    from pytensor.link.jax.dispatch import jax_funcify

    @jax_funcify.register(ProgrammeOp)
    def _programme_op_jax(op, **_):
        def run(x):
            y, failed, jac = op.simulate(x)
            jax.debug.callback(_count_jax, failed)
            return y, failed, jac

        return run
except ImportError:  # pragma: no cover - PyTensor without its JAX backend
    pass


def _count_jax(failed):
    _COUNTS["simulations"] += 1
    _COUNTS["failures"] += int(np.asarray(failed) > 0)


# --- the PyMC model -------------------------------------------------------------------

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
    y, failed, _ = op(x)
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
    fit ends on a bound. That is the case of tests that stay well below p_ICL: there
    ``e ~ e_init (1 - lam p / p_ICL)``, so the data fix only lam / p_ICL, and the
    least-squares solution runs along that ridge (measured on a rockfill recovery
    replicate with p_ICL = 28 MPa and tests to 4 MPa: N = 3e76, lam = 12.3 without
    bounds, which left every one of the 64 optimiser starts far from the posterior).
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
    z = least_squares(resid, np.array(z0), bounds=(lower, upper)).x
    if np.any(np.isclose(z, lower, rtol=0, atol=1e-6) | np.isclose(z, upper, rtol=0, atol=1e-6)):
        return {}
    return {n: float(np.exp(z[i])) for i, n in enumerate(("N", "lam")) if n in free}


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



# --- sampling -------------------------------------------------------------------------

class CountingNUTS(pm.NUTS):
    """PyMC NUTS that adds, per draw, the simulations run and failed in its trajectory
    (``sample_stats.simulations``, ``sample_stats.simulation_failures``)."""

    stats_dtypes_shapes = {**pm.NUTS.stats_dtypes_shapes,
                           "simulations": (np.int64, []),
                           "simulation_failures": (np.int64, [])}

    def astep(self, q0):
        before = failure_counts()
        q, stats = super().astep(q0)
        after = failure_counts()
        stats[0]["simulations"] = after["simulations"] - before["simulations"]
        stats[0]["simulation_failures"] = after["failures"] - before["failures"]
        return q, stats




def laplace_start(model, chains: int, seed: int, n_starts: int = 64, n_refine: int = 4,
                  start_values: Mapping[str, float] | None = None):
    """Start at the posterior mode with its Laplace covariance (unconstrained space).

    The posterior of a programme has many local modes (most with a large noise sd
    absorbing a poor fit: on the rockfill programme 3 of 12 L-BFGS runs from jittered
    starts reached the mode at the truth, the others stopped 300-2000 logp units
    below it; on Cambria sand 16 scouts all missed it, by 390 logp units, and 64
    found it once). So: 25 L-BFGS-B iterations from each of ``n_starts`` points (the
    model's initial point, with ``start_values`` such as :func:`isotropic_fit`, and
    jittered ones, uniform +-1 in the unconstrained space, the first half keeping the
    start values;
    skipping those whose simulation fails), the best ``n_refine`` continued to
    convergence and the best optimum kept (``map_logps`` in the returned info, so a
    report can show how far apart the optima were); then the Hessian by central
    differences of the exact gradient (the simulator has no second derivative). Returns the
    initial point of each chain (the mode plus one draw of N(0, cov) each), the mode
    and the covariance (the mass matrix NUTS starts from), and the evaluations used.
    """
    from pymc.blocking import DictToArrayBijection, RaveledVars
    from scipy.optimize import minimize

    names = [v.name for v in model.value_vars]
    ip = model.initial_point(random_seed=seed)
    # start values (e.g. isotropic_fit) replace the default initial point; not
    # model.set_initval, which PyMC's log-likelihood computation refuses afterwards
    kept = []
    for name, value in (start_values or {}).items():
        rv = model[name]
        tr = model.rvs_to_transforms[rv]
        vname = model.rvs_to_values[rv].name
        ip[vname] = np.asarray(tr.forward(np.asarray(value), *rv.owner.inputs).eval()
                               if tr is not None else value, dtype=float)
        kept.append(vname)
    x0 = DictToArrayBijection.map({n: ip[n] for n in names})
    logp, dlogp = model.compile_logp(), model.compile_dlogp()

    def point(x):
        return DictToArrayBijection.rmap(RaveledVars(x, x0.point_map_info))

    def objective(x):
        value = float(logp(point(x)))
        if not np.isfinite(value):
            return 1e300, np.zeros_like(x)
        return -value, -np.asarray(dlogp(point(x)), dtype=float)

    rng = np.random.default_rng(seed)
    starts, tries = [], 0
    # jitter: the first half of the scouts keep the start values
    keep = np.zeros(x0.data.size, bool)
    for vname in kept:
        keep[_slice(x0, vname)] = True
    while len(starts) < n_starts and tries < 200:  # the initial point, then jittered ones
        jitter = rng.uniform(-1.0, 1.0, x0.data.size) if tries else 0.0
        if tries and len(starts) < n_starts // 2:
            jitter = np.where(keep, 0.0, jitter)
        x = x0.data + jitter
        tries += 1
        if objective(x)[0] < 1e300:
            starts.append(x)
    if not starts:
        raise SimulationError(f"every simulation failed at {tries} starting points (the "
                              "model initial point and jittered ones): check the priors "
                              "against the tests (e.g. N, lam and e_init)")
    scouts = [minimize(objective, x, jac=True, method="L-BFGS-B", options={"maxiter": 25})
              for x in starts]
    best = sorted(scouts, key=lambda r: r.fun)[:n_refine]
    runs = [minimize(objective, r.x, jac=True, method="L-BFGS-B", options={"maxiter": 2000})
            for r in best]
    res = min(runs, key=lambda r: r.fun)
    mode = res.x
    h = 1e-5 * np.maximum(1.0, np.abs(mode))
    hess = np.empty((mode.size, mode.size))
    for i in range(mode.size):
        e = np.zeros_like(mode)
        e[i] = h[i]
        hess[i] = (objective(mode + e)[1] - objective(mode - e)[1]) / (2 * h[i])
    cov, chol = laplace_covariance(hess)
    chains_start = []
    for _ in range(chains):  # a draw of the Laplace approximation with a finite logp
        for _ in range(50):
            x = mode + chol @ rng.standard_normal(mode.size)
            if objective(x)[0] < 1e300:
                break
        else:
            x = mode
        chains_start.append(point(x))
    return chains_start, mode, cov, {
        "map_evaluations": int(sum(r.nfev for r in scouts + runs)), "map_starts": len(starts),
        "map_converged": int(_converged(runs, res)),
        "map_logp_spread": float(max(r.fun for r in runs) - res.fun),
        "map_logps": [float(-r.fun) for r in runs],
        "hessian_evaluations": 2 * mode.size}


def _converged(runs, best) -> bool:
    """The best optimum converged, or another run converged to the same value (1e-8
    relative): the noise scale (a max over points) is piecewise smooth, and L-BFGS-B can
    end on a failed line search at a kink of the optimum another run converged to."""
    tol = 1e-8 * max(1.0, abs(best.fun))
    return bool(best.success) or any(r.success and r.fun - best.fun <= tol for r in runs)


def laplace_covariance(hess, max_curvature: float = 1e10):
    """Covariance of the Laplace approximation and a square root of it.

    ``hess`` is the (finite-difference, so not exactly symmetric) Hessian of -logp in
    the unconstrained space. Its eigenvalues are clipped to ``[1, max_curvature]``: a
    flat or non-convex direction (a MAP that is not a clean optimum) gets unit variance,
    which the mass-matrix adaptation then corrects; a curvature above ``max_curvature``
    (sd < 1e-5) gets that one, so the covariance stays positive definite in float64
    (a rockfill recovery replicate gave one for which Cholesky failed). Non-finite
    entries count as 0 (no curvature known). Returns ``(cov, chol)`` with
    ``chol @ chol.T == cov``.
    """
    hess = np.where(np.isfinite(hess), hess, 0.0)
    w, v = np.linalg.eigh(0.5 * (hess + hess.T))
    w = np.clip(w, 1.0, max_curvature)
    cov = (v / w) @ v.T
    return 0.5 * (cov + cov.T), v / np.sqrt(w)


def _slice(raveled, name: str) -> slice:
    start = 0
    for info in raveled.point_map_info:
        size = int(np.prod(info[1], dtype=int))
        if info[0] == name:
            return slice(start, start + size)
        start += size
    raise KeyError(name)


def sample_triaxial(model, sampler, nuts_sampler: str = "pymc",
                    start_values: Mapping[str, float] | None = None):
    """Sample ``model`` with :class:`~bayesgran.inference.sampler.SamplerSettings`.

    Both samplers start from :func:`laplace_start` with a dense mass matrix: the
    parameters of this model are strongly correlated (e.g. N and lam, H0 and G0), and
    a diagonal mass matrix needs trajectories of 256 leapfrog steps or more (measured
    on the rockfill programme), against ~2^3-2^4 with the dense one. PyMC: the dense
    matrix keeps adapting during tuning; numpyro: the Laplace covariance kept fixed
    (see ``_numpyro_kwargs``).
    Returns InferenceData with the pointwise log-likelihood and the simulation
    counts: per kept draw in ``sample_stats`` (``"pymc"`` only) and, for every
    sampler, ``simulations_total`` / ``simulation_failures_total`` in
    ``sample_stats.attrs`` (the Laplace start, tuning and draws of every chain).
    """
    import warnings

    from pymc.step_methods.hmc.quadpotential import QuadPotentialFullAdapt

    if nuts_sampler not in NUTS_SAMPLERS:
        hint = (" (blackjax: PyMC 5.28 cannot pass it the Laplace mass matrix, see "
                "bayesgran.inference.triaxial_spec.NUTS_SAMPLERS)"
                if nuts_sampler == "blackjax" else "")
        raise SceneError(f"nuts_sampler must be one of {NUTS_SAMPLERS}, got "
                         f"{nuts_sampler!r}{hint}", key="triaxial.nuts_sampler")
    common = {"draws": sampler.draws, "tune": sampler.tune, "chains": sampler.chains,
              "random_seed": sampler.random_seed, "progressbar": sampler.progressbar,
              "idata_kwargs": {"log_likelihood": True}}
    before = failure_counts()
    with model:
        starts, mode, cov, start_info = laplace_start(model, sampler.chains,
                                                      sampler.random_seed,
                                                      start_values=start_values)
        if nuts_sampler == "pymc":
            with warnings.catch_warnings():   # "QuadPotentialFullAdapt is experimental"
                warnings.simplefilter("ignore", UserWarning)
                potential = QuadPotentialFullAdapt(mode.size, mode, cov, 10)
            step = CountingNUTS(target_accept=sampler.target_accept, potential=potential)
            idata = pm.sample(step=step, cores=sampler.cores, mp_ctx="forkserver",
                              initvals=starts, discard_tuned_samples=False,
                              callback=stop_sampling, **common)
            chains_total = {k: int(idata.warmup_sample_stats[k].sum()
                                   + idata.sample_stats[k].sum())
                            for k in ("simulations", "simulation_failures")}
            idata = _drop_warmup(idata)
        else:
            idata = pm.sample(nuts_sampler=nuts_sampler,
                              nuts_sampler_kwargs=_numpyro_kwargs(cov),
                              target_accept=sampler.target_accept, initvals=starts,
                              **common)
    after = failure_counts()
    # the start runs in this process; PyMC's chains in processes of their own when
    # there is more than one core for them (counted per draw), else in this one, like
    # the JAX samplers'
    counted = {"simulations": after["simulations"] - before["simulations"],
               "simulation_failures": after["failures"] - before["failures"]}
    if nuts_sampler == "pymc" and min(sampler.cores, sampler.chains) > 1:
        counted = {k: counted[k] + chains_total[k] for k in counted}
    idata.sample_stats.attrs.update(
        nuts_sampler=nuts_sampler, **start_info,
        simulations_total=counted["simulations"],
        simulation_failures_total=counted["simulation_failures"])
    return idata


def _numpyro_kwargs(cov):
    """numpyro settings: the Laplace ``cov`` as a fixed dense mass matrix (only the step
    size is tuned), and the chains start exactly at their Laplace draws.

    Measured on the rockfill programme (13 unconstrained parameters):

    - starting from the identity, the first tuning draws ran at the maximum tree depth
      (1023 leapfrog steps of ~15-25 ms each);
    - PyMC's JAX path adds U(-1, 1) to every unconstrained coordinate of ``initvals``
      unless ``jitter=False``: hundreds of posterior sds here (step size 2.6e-6 after
      the first tuning draw, then tree depth 10 on every draw);
    - numpyro's windowed dense adaptation replaces ``cov`` by the sample covariance of
      each window: with 100 tuning draws the step size went from 0.4-0.6 (7-15 leapfrog
      steps, Laplace matrix) to 0.046 (63 steps) after the last window, and 4 chains of
      400 + 400 had not finished after 37 CPU minutes; PyMC's 4 chains sampled in
      878 s on 2 cores (its adaptation keeps the Laplace matrix as a prior of
      weight 10).

    The chains run one after the other (one compilation, no extra devices).
    """
    return {"chain_method": "sequential", "jitter": False,
            "nuts_kwargs": {"dense_mass": True, "inverse_mass_matrix": jnp.asarray(cov),
                            "adapt_mass_matrix": False}}


def _drop_warmup(idata):
    from .._arviz import az

    return az.InferenceData(**{g: idata[g] for g in idata.groups()
                               if not g.startswith("warmup")})


# --- posterior predictive paths --------------------------------------------------------

def _thinned(posterior, n_draws: int, dim: str = "sample"):
    """About ``n_draws`` evenly spaced draws, chain x draw stacked on ``dim``. Variables
    already on a dim ``dim`` (the sieve curves of a joint model) are left out."""
    posterior = posterior[[v for v in posterior.data_vars if dim not in posterior[v].dims]]
    stacked = posterior.stack({dim: ("chain", "draw")})
    step = max(1, stacked.sizes[dim] // n_draws)
    return stacked.isel({dim: slice(None, None, step)})


def _free_draws(post, spec: TriaxialSpec) -> np.ndarray:
    return np.stack([post[n].values for n in spec.free_in_order], axis=1)    # (S, n_free)


def _run_draws(prog: Programme, spec: TriaxialSpec, x: np.ndarray, e1: np.ndarray) -> dict:
    """The programme at every draw ``x`` (S, n_free), output at ``e1`` (tests x n):
    q, p, eps_v, u, e, b_lambda, second (S, tests, n) and status (S, tests)."""
    def run(xi):
        th = _full_theta(xi, spec)
        r = _simulate(prog, spec, th, jnp.asarray(e1))
        return r.q, r.p, r.eps_v, r.u, r.e, cm.breakage_index(r.w_p, th.b, jnp), r.status

    out = dict(zip(("q", "p", "eps_v", "u", "e", "b_lambda", "status"),
                   (np.asarray(a) for a in jax.jit(jax.vmap(run))(x))))
    out["second"] = np.where(prog.drained[None, :, None], out["eps_v"], out["u"])
    return out


def _channel_sds(post, prog: Programme, scales: np.ndarray) -> np.ndarray:
    """Noise sd of each draw, channel and test (S, 2, tests) from the model ``scales``."""
    second = np.where(prog.drained[None, :], _noise(post, "sigma_eps_v")[:, :, 0],
                      _noise(post, "sigma_u")[:, :, 0])
    return np.stack([post["sigma_q"].values[:, None] * scales[:, 0], second * scales[:, 1]], 1)


def _channel_ells(post, prog: Programme, spec: TriaxialSpec):
    """Correlation length of each draw, channel and test (S, 2, tests); None for iid."""
    if spec.residuals != "ar1":
        return None
    n = (post.sizes["sample"], len(prog.names))
    ell = {k: (np.broadcast_to(post[v].values[:, None], n) if v in post else np.ones(n))
           for k, v in CORRELATION.items()}
    return np.stack([ell["q"], np.where(prog.drained[None, :], ell["eps_v"], ell["u"])], 1)


def _channels_of_tests(prog: Programme) -> list[list[str]]:
    """The channel names of each test: ``[["q", ...], ["eps_v" or "u", ...]]``."""
    return [["q"] * len(prog.names), ["eps_v" if d else "u" for d in prog.drained]]


def _test_betas(post, prog: Programme, spec: TriaxialSpec) -> tuple[np.ndarray, np.ndarray]:
    """``(beta, tau)`` of each draw, channel and test (S, 2, tests): a fitted test's
    posterior beta draws and NaN for a test the posterior has not seen; tau the draws
    of its channel's between-test sd (0 without test effects)."""
    shape = (post.sizes["sample"], 2, len(prog.names))
    beta, tau = np.zeros(shape), np.zeros(shape)
    if not spec.test_effects:
        return beta, tau
    for c, channels in enumerate(_channels_of_tests(prog)):
        for t, (test, channel) in enumerate(zip(prog.names, channels)):
            name = f"beta_{channel}"
            fitted = name in post and test in post[name].coords["test"].values
            beta[:, c, t] = post[name].sel(test=test).values if fitted else np.nan
            tau[:, c, t] = _noise(post, TEST_EFFECT[channel])[:, 0, 0]
    return beta, tau


def _test_factors(post, prog: Programme, spec: TriaxialSpec, rng) -> np.ndarray:
    """``exp(beta)`` of each draw, channel and test (S, 2, tests): 1 without test
    effects; a fitted test's posterior beta draws; for a test the posterior has not
    seen, beta = tau z with a new z ~ N(0, 1) per draw."""
    beta, tau = _test_betas(post, prog, spec)
    new = tau * rng.standard_normal(beta.shape)
    return np.exp(np.where(np.isnan(beta), new, beta))


def _replicates(model: np.ndarray, e1: np.ndarray, sd: np.ndarray, ell, factor: np.ndarray,
                rng) -> np.ndarray:
    """model (S, 2, tests, n) times the test factors (S, 2, tests) + residual paths of
    the residual model at ``e1`` (tests, n)."""
    return model * factor[..., None] + ou_path(e1[None, None], ell, sd, rng)


def predict_paths(idata, prog: Programme, spec: TriaxialSpec, n_draws: int = 200,
                  n_points: int = 101, seed: int = 0):
    """Posterior predictive paths of every test on a dense axial-strain grid.

    For ``n_draws`` evenly thinned posterior draws, each test is simulated (adaptive
    scheme of ``spec``) at ``n_points`` axial strains from 0 to its last recorded one
    (and at its recorded strains, for the noise scale: the largest |model| there).
    Returns an ``xarray.Dataset`` with dims (sample, test, step): the model curves
    ``q``, ``p``, ``eps_v``, ``u`` (kPa or -), ``e`` and ``b_lambda``, the replicated
    observations ``q_rep`` and ``second_rep`` (model + a path of the residual model:
    independent, or with ``"ar1"`` an OU path of the draw's sd and ell on the grid,
    marginally N(0, sd^2)), ``e1`` (test, step), ``status`` and the noise scales
    ``scale_q`` / ``scale_second`` (sample, test); with isotropic tests ``e_iso`` /
    ``e_iso_rep`` on ``p_iso`` (iso_test, iso_step); with oedometer tests ``e_oed`` /
    ``e_oed_rep`` on ``sigma_v_oed`` (oed_test, oed_step, kPa), the loading branch
    from its anchor to its last point.
    """
    import xarray as xr

    post = _thinned(idata.posterior, n_draws)
    x = _free_draws(post, spec)
    dense = np.linspace(0.0, 1.0, n_points)[None, :] * prog.axial_strain[:, None]
    grid = np.concatenate([dense, prog.e1], axis=1)
    order = np.argsort(grid, axis=1, kind="stable")
    rank = np.argsort(order, axis=1)            # position of each grid point after sorting
    runs = _run_draws(prog, spec, x, np.take_along_axis(grid, order, axis=1))
    at = {k: np.take_along_axis(v, rank[None], axis=2) for k, v in runs.items()
          if k != "status"}
    scales = channel_scales(np.stack([at["q"], at["second"]], 1)[..., n_points:], prog.mask)
    model = np.stack([at["q"], at["second"]], 1)[..., :n_points]
    rng = np.random.default_rng(seed)
    rep = _replicates(model, dense, _channel_sds(post, prog, scales),
                      _channel_ells(post, prog, spec), _test_factors(post, prog, spec, rng),
                      rng)
    dims = ("sample", "test", "step")
    data = {k: (dims, at[k][..., :n_points]) for k in ("q", "p", "eps_v", "u", "e", "b_lambda")}
    data.update(q_rep=(dims, rep[:, 0]), second_rep=(dims, rep[:, 1]),
                status=(("sample", "test"), runs["status"]), e1=(("test", "step"), dense),
                scale_q=(("sample", "test"), scales[:, 0]),
                scale_second=(("sample", "test"), scales[:, 1]))
    coords = {"test": list(prog.names)}
    rng = np.random.default_rng(seed + 1)
    for block in (_isotropic_predictions(post, prog, spec, n_points, rng),
                  _oedometer_predictions(post, prog, spec, n_points, rng)):
        if block:
            data.update(block[0])
            coords.update(block[1])
    ds = xr.Dataset(data, coords=coords)
    for k, units in dict(q="kPa", p="kPa", u="kPa", q_rep="kPa", eps_v="-", e="-",
                         scale_q="kPa").items():
        ds[k].attrs["units"] = units
    if "sigma_v_oed" in ds:
        ds["sigma_v_oed"].attrs["units"] = "kPa"
    ds.attrs["n_draws"] = int(x.shape[0])
    ds.attrs["residuals"] = spec.residuals
    return ds


def _isotropic_predictions(post, prog: Programme, spec: TriaxialSpec, n_points: int, rng):
    if not prog.iso_names:
        return None
    p_iso = np.geomspace(prog.iso_p[prog.iso_mask].min() / 2,
                         prog.iso_p[prog.iso_mask].max() * 2, n_points)
    lam = _param(post, spec, "lam")[:, None, None]
    N = _param(post, spec, "N")[:, None, None]
    p_icl = cm.icl_pressure(prog.iso_e_init[None, :, None], N, lam)
    e_iso = cm.icl_void_ratio(p_iso[None, None, :], p_icl, N, lam)
    sd_e = post["sigma_e"].values[:, None, None]
    dims = ("sample", "iso_test", "iso_step")
    return ({"e_iso": (dims, e_iso), "e_iso_rep": (dims, e_iso + rng.normal(size=e_iso.shape)
                                                   * sd_e),
             "p_iso": (("iso_step",), p_iso)}, {"iso_test": list(prog.iso_names)})


def _oedometer_predictions(post, prog: Programme, spec: TriaxialSpec, n_points: int, rng):
    if not prog.oed_names:
        return None
    anchor_sv, anchor_e = prog.oed_sigma_v[:, :1], prog.oed_e[:, :1]
    last = np.max(np.where(prog.oed_mask, prog.oed_sigma_v, 0.0), axis=1, keepdims=True)
    sv = anchor_sv * np.exp(np.linspace(0.0, 1.0, n_points)[None, :] * np.log(last / anchor_sv))
    par = {n: _param(post, spec, n)[:, None, None] for n in ("N", "lam", "M")}
    k0 = oedometer_k0(par, spec)
    e_oed = cm.oedometer_void_ratio(sv[None], anchor_sv[None], anchor_e[None], k0, par["N"],
                                    par["lam"])
    e_oed = np.broadcast_to(e_oed, (post.sizes["sample"],) + sv.shape)
    sd_e = post["sigma_e"].values[:, None, None]
    dims = ("sample", "oed_test", "oed_step")
    return ({"e_oed": (dims, e_oed), "e_oed_rep": (dims, e_oed + rng.normal(size=e_oed.shape)
                                                   * sd_e),
             "sigma_v_oed": (("oed_test", "oed_step"), sv)}, {"oed_test": list(prog.oed_names)})


def predict_at_points(idata, prog: Programme, spec: TriaxialSpec, n_draws: int = 200,
                      seed: int = 0):
    """Model curves and replicated observations at the recorded strains of ``prog``.

    ``prog`` may hold tests not used in the fit (leave-one-test-out validation). For
    ``n_draws`` evenly thinned posterior draws: an ``xarray.Dataset`` on (sample, test,
    point) with ``q``, ``second`` (model: q in kPa; eps_v, or u in kPa) and ``q_rep``,
    ``second_rep`` (model + a path of the spec's residual model, NaN at padded points),
    ``scale_q`` / ``scale_second`` and ``status`` (sample, test), and the observations
    ``q_obs``, ``second_obs``, ``e1`` and ``mask`` (test, point).
    """
    import xarray as xr

    post = _thinned(idata.posterior, n_draws)
    runs = _run_draws(prog, spec, _free_draws(post, spec), prog.e1)
    model = np.stack([runs["q"], runs["second"]], 1)
    scales = channel_scales(model, prog.mask)
    rng = np.random.default_rng(seed)
    rep = _replicates(model, prog.e1, _channel_sds(post, prog, scales),
                      _channel_ells(post, prog, spec), _test_factors(post, prog, spec, rng),
                      rng)
    rep = np.where(prog.mask, rep, np.nan)
    dims, obs = ("sample", "test", "point"), ("test", "point")
    return xr.Dataset(
        {"q": (dims, model[:, 0], {"units": "kPa"}), "second": (dims, model[:, 1]),
         "q_rep": (dims, rep[:, 0], {"units": "kPa"}), "second_rep": (dims, rep[:, 1]),
         "scale_q": (("sample", "test"), scales[:, 0], {"units": "kPa"}),
         "scale_second": (("sample", "test"), scales[:, 1]),
         "status": (("sample", "test"), runs["status"]),
         "q_obs": (obs, prog.q, {"units": "kPa"}), "second_obs": (obs, prog.second),
         "e1": (obs, prog.e1), "mask": (obs, prog.mask.astype(np.int8))},
        coords={"test": list(prog.names)}, attrs={"residuals": spec.residuals})


GAUSS_HERMITE_NODES = 32
"""Nodes of the adaptive Gauss-Hermite quadrature over a new test's effect beta in
:func:`test_log_density`."""


def log_integral_over_beta(log_f, tau: np.ndarray, nodes: int = GAUSS_HERMITE_NODES):
    """``log of the integral of exp(log_f(b)) db`` for each draw, by adaptive
    Gauss-Hermite quadrature (centred at the mode, scaled by the curvature there, as
    lme4's nAGQ): accurate where the integrand is narrower than the prior of beta (a
    held-out test with many points), where fixed nodes of N(0, tau^2) would miss it.

    log_f: vectorised ``b (S, K) -> (S, K)`` (the log density of the data given beta
    plus the log prior of beta); tau (S,): the prior sd of beta. The mode is searched
    on a grid of +-6 tau and of beta in [-2, 2] (curve factors 0.14-7.4), then refined
    by 5 Newton steps of at most 0.05 each (finite differences, step 1e-4 tau).
    """
    tau = np.maximum(np.asarray(tau, dtype=float), 1e-6)[:, None]
    grid = np.concatenate([tau * np.linspace(-6.0, 6.0, 121)[None, :],
                           np.broadcast_to(np.linspace(-2.0, 2.0, 81), (tau.size, 81))], 1)
    b = np.take_along_axis(grid, np.argmax(log_f(grid), axis=1)[:, None], axis=1)
    h = 1e-4 * np.minimum(tau, 1.0)
    for _ in range(5):
        lo, mid, hi = log_f(np.concatenate([b - h, b, b + h], axis=1)).T
        d1, d2 = (hi - lo) / (2 * h[:, 0]), (hi - 2 * mid + lo) / h[:, 0] ** 2
        step = np.where(d2 < 0, -d1 / np.where(d2 < 0, d2, -1.0), 0.0)
        b = b + np.clip(step, -0.05, 0.05)[:, None]
    lo, mid, hi = log_f(np.concatenate([b - h, b, b + h], axis=1)).T
    d2 = (hi - 2 * mid + lo) / h[:, 0] ** 2
    width = np.where(d2 < 0, 1.0 / np.sqrt(np.abs(d2)), tau[:, 0])[:, None]
    z, w = np.polynomial.hermite_e.hermegauss(nodes)
    values = log_f(b + width * z[None, :])
    return np.log(width[:, 0]) + logsumexp(values + np.log(w) + 0.5 * z**2, axis=1)


def test_log_density(idata, prog: Programme, spec: TriaxialSpec, n_draws: int = 200):
    """Joint log density of each test's recorded points (both channels) per draw.

    Under each of ``n_draws`` evenly thinned posterior draws and the spec's residual
    model (the terms of the likelihood: noise scale from the draw's model curve). With
    test effects a fitted test takes its posterior beta; for a test the posterior has
    not seen, beta ~ N(0, tau^2) is integrated out per channel
    (:func:`log_integral_over_beta`). Returns (draws, tests); -inf where the
    simulation fails. The exact leave-one-test-out elpd of a held-out test is
    ``logsumexp(out[:, t]) - log(n_draws)`` with the posterior of a fit without it.
    """
    post = _thinned(idata.posterior, n_draws)
    runs = _run_draws(prog, spec, _free_draws(post, spec), prog.e1)
    model = np.stack([runs["q"], runs["second"]], 1)
    observed = np.stack([prog.q, prog.second])
    sd = _channel_sds(post, prog, channel_scales(model, prog.mask))
    ell = _channel_ells(post, prog, spec)
    beta, tau = _test_betas(post, prog, spec)
    out = np.zeros((model.shape[0], len(prog.names)))
    for t in range(len(prog.names)):
        n = int(prog.mask[t].sum())
        d_e1 = np.diff(prog.e1[t, :n], prepend=prog.e1[t, 0])
        first = np.arange(n) == 0
        for c in range(2):
            def log_f(b, c=c):      # b (S, K): log density of the curve given beta
                r = observed[c, t, :n] - model[:, c, t, None, :n] * np.exp(b)[..., None]
                return ar1_log_terms(r, d_e1, first,
                                     None if ell is None else ell[:, c, t, None, None],
                                     sd[:, c, t, None, None]).sum(axis=-1)

            if np.isnan(beta[0, c, t]):
                tau_ct = tau[:, c, t, None]
                out[:, t] += log_integral_over_beta(
                    lambda b: log_f(b) + normal_log_density(b, tau_ct), tau[:, c, t])
            else:
                out[:, t] += log_f(beta[:, c, t, None])[:, 0]
    return np.where(runs["status"] == 0, out, -np.inf)


test_log_density.__test__ = False      # not a pytest test, whatever imports it


def _noise(post, name):
    if name in post:
        return post[name].values[:, None, None]
    return np.zeros((post.sizes["sample"], 1, 1))


def _param(post, spec: TriaxialSpec, name: str) -> np.ndarray:
    if name in post:
        return post[name].values
    return np.full(post.sizes["sample"], float(spec.fixed[name]))


# --- the calibration as a whole ---------------------------------------------------------

def read_truth(path, material: str) -> dict[str, float]:
    """``material,parameter,value`` rows of a truth file (``data/triaxial_truth.csv``)."""
    from .._csv import read_lines

    truth = {}
    lines = [ln for ln in read_lines(path) if ln.strip() and not ln.startswith("#")]
    for i, line in enumerate(lines[1:], start=2):
        cells = [c.strip() for c in line.split(",")]
        if len(cells) != 3:
            raise DataError(f"a truth row is material,parameter,value (row {i})", path)
        if cells[0] == material:
            truth[cells[1]] = float(cells[2])
    if not truth:
        raise DataError(f"no rows for material '{material}'", path)
    return truth


def _constant_data(prog: Programme, scales: np.ndarray):
    """The programme; ``scales`` (2, tests): the posterior-mean noise scales (largest
    |model| over the recorded points) of q and the second channel."""
    import xarray as xr

    ds = xr.Dataset(
        {"p0": ("test", prog.p0), "e_init": ("test", prog.e_init),
         "e_shear": ("test", prog.e_shear),
         "drained": ("test", prog.drained.astype(np.int8)),
         "axial_strain": ("test", prog.axial_strain),
         "e1_obs": (("test", "point"), prog.e1),
         "mask": (("test", "point"), prog.mask.astype(np.int8)),
         "q_kPa": (("test", "point"), prog.q), "second": (("test", "point"), prog.second),
         "scale_q": ("test", scales[0]), "scale_second": ("test", scales[1])},
        coords={"test": list(prog.names)})
    if prog.iso_names:
        ds = ds.assign(iso_e_init=("iso_test", prog.iso_e_init),
                       iso_p_kPa=(("iso_test", "iso_point"), prog.iso_p),
                       iso_e=(("iso_test", "iso_point"), prog.iso_e),
                       iso_mask=(("iso_test", "iso_point"), prog.iso_mask.astype(np.int8)))
        ds = ds.assign_coords(iso_test=list(prog.iso_names))
    if prog.oed_names:
        oed, unload = ("oed_test", "oed_point"), ("oed_test", "oed_unload_point")
        ds = ds.assign(oed_sigma_v_kPa=(oed, prog.oed_sigma_v, {"units": "kPa"}),
                       oed_e=(oed, prog.oed_e), oed_mask=(oed, prog.oed_mask.astype(np.int8)),
                       oed_unload_sigma_v_kPa=(unload, prog.oed_unload_sigma_v,
                                               {"units": "kPa"}),
                       oed_unload_e=(unload, prog.oed_unload_e),
                       oed_unload_mask=(unload, prog.oed_unload_mask.astype(np.int8)))
        ds = ds.assign_coords(oed_test=list(prog.oed_names))
        ds["oed_unload_e"].attrs["long_name"] = ("void ratio of the unloading branch (not in "
                                                 "the likelihood: no unloading law)")
    ds["second"].attrs["long_name"] = "eps_v (drained, -) or u (undrained, kPa)"
    ds["scale_q"].attrs.update(units="kPa", long_name="posterior mean of the noise scale "
                               "(largest |model q| over the recorded points)")
    ds["scale_second"].attrs["long_name"] = ("posterior mean of the noise scale (largest "
                                             "|model eps_v or u| over the recorded points)")
    return ds


def calibrate_triaxial(tests, isotropic, spec: TriaxialSpec, sampler,
                       nuts_sampler: str = "pymc", predictive_draws: int = 200,
                       truth: Mapping[str, float] | None = None, source=None, oedometer=()):
    """Calibrate the programme; InferenceData with prior, predictions and the programme.

    Groups added to the sampler's: ``prior`` (the parameters' prior draws, for the
    posterior/prior contraction), ``predictions`` (:func:`predict_paths`, dims chain=1,
    draw, test, step) and ``constant_data`` (the programme). Posterior attrs: the
    fixed values, the integrator settings, ``residuals``, ``k0``, ``test_effects`` (0/1),
    the truth when given
    and :func:`identification` (JSON).
    """
    import json

    prog = programme(tests, isotropic, oedometer)
    model = build_triaxial_model(prog, spec, source)
    idata = sample_triaxial(model, sampler, nuts_sampler, triaxial_start(prog, spec))
    add_triaxial_results(idata, model, prog, spec, sampler.random_seed, predictive_draws,
                         truth)
    idata.posterior.attrs["identification"] = json.dumps(identification(idata, prog, spec))
    return idata


def add_triaxial_results(idata, model, prog: Programme, spec: TriaxialSpec, random_seed: int,
                         predictive_draws: int = 200,
                         truth: Mapping[str, float] | None = None) -> None:
    """Add to a sampled ``idata`` the ``prior``, ``predictions`` and ``constant_data``
    groups and the posterior attrs of :func:`calibrate_triaxial` (but ``identification``),
    in place; ``model`` is the sampled model (the triaxial block of a joint one too)."""
    import json
    import warnings

    names = [*spec.free_in_order, *(v for v in (LCL_REFERENCE, *NOISE_PARAMETERS)
                                    if v in model.named_vars)]
    with model, warnings.catch_warnings():
        # "The effect of Potentials ... is ignored": wanted here, the contraction is
        # against the priors as written (the potentials only flag failed simulations)
        warnings.filterwarnings("ignore", "The effect of Potentials", UserWarning)
        prior = pm.sample_prior_predictive(draws=2000, var_names=names,
                                           random_seed=random_seed)
    idata.extend(prior)
    pred = predict_paths(idata, prog, spec, n_draws=predictive_draws)
    scales = np.stack([pred["scale_q"].mean("sample").values,
                       pred["scale_second"].mean("sample").values])
    pred = pred.rename_dims(sample="draw")
    pred = pred.assign({k: pred[k].expand_dims(chain=1) for k in pred.data_vars
                        if "draw" in pred[k].dims})
    idata.add_groups(predictions=pred, constant_data=_constant_data(prog, scales))
    idata.posterior.attrs.update(
        scene_kind="triaxial", fixed=json.dumps(dict(spec.fixed)),
        free=json.dumps(list(spec.free_in_order)), rtol=spec.rtol, atol=spec.atol,
        max_steps=spec.max_steps, scheme="adaptive Dormand-Prince 5(4)",
        residuals=spec.residuals, k0=spec.k0_label, test_effects=int(spec.test_effects),
        truth=json.dumps(dict(truth)) if truth else "")
    p_ref = lcl_reference(prog, spec)
    if p_ref is not None:
        idata.posterior.attrs.update(p_lcl_ref_kPa=p_ref)
    sampled = sampled_as(model, p_ref)
    if sampled:
        idata.posterior.attrs.update(sampled_as=json.dumps(sampled))


def sampled_as(model, p_ref: float | None) -> dict[str, str]:
    """The parameters of a triaxial ``model`` sampled through another quantity: N as
    ``e_lcl_ref`` where ``p_ref`` (kPa) is not None (:mod:`~bayesgran.inference.lcl`), a
    residual sd as ``<sd>_per_root_ell`` (:mod:`~bayesgran.inference.ou_scale`)."""
    out = {n: per_root_ell_name(n) for n in NOISE.values()
           if per_root_ell_name(n) in model.named_vars}
    return out | ({"N": LCL_REFERENCE} if p_ref is not None else {})


# --- which tests identify which parameter ---------------------------------------------

def identification(idata, prog: Programme, spec: TriaxialSpec) -> dict:
    """Linearised posterior/prior contraction of each free parameter, per test group.

    At the posterior mean, the Fisher information of a group of tests is
    ``F = sum J^T J / sd^2`` over its points (``J`` from the simulator's Jacobian, sd
    from the noise model at the posterior mean noise), in log parameters (all 12 are
    positive). With the prior's variance of each log parameter (from the ``prior``
    group) as a diagonal Gaussian prior, the contraction is
    ``1 - var_(prior + F) / var_prior`` per parameter: 1 when that group alone pins
    the parameter down, 0 when it says nothing about it. Groups: every test, all
    drained, all undrained, the isotropic tests and everything ("all"), whose row can
    be checked against the sampled posterior (``posterior_log_contraction``).
    Returns a JSON-able dict: ``parameters``, ``groups``, ``contraction`` (groups x
    parameters) and ``posterior_log_contraction``.
    """
    x = posterior_mean(idata, spec)
    _, _, jac = (np.asarray(a) for a in jax.jit(make_simulator(prog, spec))(x))
    return contraction(idata, spec, fisher_groups(idata, prog, spec, x, jac))


def posterior_mean(idata, spec: TriaxialSpec) -> np.ndarray:
    """The posterior mean of the free parameters, in :attr:`TriaxialSpec.free_in_order`."""
    return np.array([float(idata.posterior[n].mean()) for n in spec.free_in_order])


def fisher_groups(idata, prog: Programme, spec: TriaxialSpec, x: np.ndarray,
                  jac: np.ndarray) -> dict[str, np.ndarray]:
    """Fisher information in log parameters of each test group of :func:`identification`.

    ``x``: the free parameters, ``jac``: the simulator's Jacobian there (its first two
    channels are used). The noise sds are the posterior-mean sigmas times the model's
    scales at ``x`` (held fixed: their dependence on the parameters is left out); with
    ``"ar1"`` residuals the Jacobian is whitened by the AR(1) conditionals at the
    posterior-mean correlation lengths (``J_i - phi_i J_(i-1)`` over
    ``sd sqrt(1 - phi_i^2)``, the exact ``J^T Sigma^-1 J`` of the OU covariance).
    Groups: every test, all drained, all undrained, "isotropic" and "oedometer" (with
    such tests), "all" last. Returns group name -> (n_free, n_free).
    """
    post = idata.posterior
    y, _ = (np.asarray(a) for a in jax.jit(make_forward(prog, spec))(x))
    scales = channel_scales(y, prog.mask)
    sd_second = np.where(prog.drained, _mean(post, "sigma_eps_v"), _mean(post, "sigma_u"))
    sd = np.stack([_mean(post, "sigma_q") * scales[0], sd_second * scales[1]])   # (2, tests)
    white = _whitened(jac[:2] * x, prog, spec, post) / sd[:, :, None, None]
    white = white * prog.mask[None, :, :, None]
    fisher = np.einsum("ctpi,ctpj->tij", white, white)
    groups = {name: fisher[i] for i, name in enumerate(prog.names)}
    groups["all drained"] = fisher[prog.drained].sum(axis=0)
    groups["all undrained"] = fisher[~prog.drained].sum(axis=0)
    compression = _compression_fisher(prog, spec, post, x)
    groups.update(compression)
    groups["all"] = fisher.sum(axis=0) + sum(compression.values(), np.zeros_like(fisher[0]))
    return groups


def _whitened(jac_log: np.ndarray, prog: Programme, spec: TriaxialSpec, post) -> np.ndarray:
    """``jac_log`` (2, tests, points, n_free) through the AR(1) conditionals (unit sd)."""
    if spec.residuals != "ar1":
        return jac_log
    ell = np.stack([np.full(len(prog.names), _mean(post, CORRELATION["q"], 1.0)),
                    np.where(prog.drained, _mean(post, CORRELATION["eps_v"], 1.0),
                             _mean(post, CORRELATION["u"], 1.0))])
    d_e1 = np.diff(prog.e1, axis=1, prepend=prog.e1[:, :1])
    first = ~prog.mask.copy()                         # padded points: no conditional
    first[:, 0] = True
    prev = np.concatenate([jac_log[:, :, :1], jac_log[:, :, :-1]], axis=2)
    shift, factor = ar1_conditional(prev, d_e1[None, :, :, None], first[None, :, :, None],
                                    ell[:, :, None, None])
    return (jac_log - shift) / factor


def _mean(post, name, missing=np.inf):
    return float(post[name].mean()) if name in post else missing


def _compression_fisher(prog: Programme, spec: TriaxialSpec, post, x) -> dict:
    """Fisher information of the isotropic and the oedometer tests (log parameters)."""
    out = {}
    log_x = jnp.log(jnp.asarray(x))
    if prog.iso_names:
        p, _, e_init = (jnp.asarray(a) for a in prog.iso_points())

        def e_iso(lx):
            th = _full_theta(jnp.exp(lx), spec)
            return cm.icl_void_ratio(p, cm.icl_pressure(e_init, th.N, th.lam, jnp), th.N,
                                     th.lam, jnp)

        out["isotropic"] = e_iso
    if prog.oed_names:
        sv, _, sv_anchor, e_anchor = (jnp.asarray(a) for a in prog.oed_points())

        def e_oed(lx):
            th = _full_theta(jnp.exp(lx), spec)
            k0 = oedometer_k0({"M": th.M}, spec, jnp)
            return cm.oedometer_void_ratio(sv, sv_anchor, e_anchor, k0, th.N, th.lam, jnp)

        out["oedometer"] = e_oed
    fisher = {}
    for name, e_model in out.items():
        jac = np.asarray(jax.jacfwd(e_model)(log_x))
        fisher[name] = jac.T @ jac / _mean(post, "sigma_e") ** 2
    return fisher


def contraction(idata, spec: TriaxialSpec, groups: Mapping[str, np.ndarray]) -> dict:
    """The JSON-able contraction table of :func:`identification` for Fisher ``groups``."""
    post = idata.posterior
    free = list(spec.free_in_order)
    prior_var = np.array([np.var(np.log(idata.prior[n].values)) for n in free])
    table = {}
    for name, f in groups.items():
        cov = np.linalg.inv(np.diag(1.0 / prior_var) + f)
        table[name] = (1.0 - np.diag(cov) / prior_var).tolist()
    post_var = np.array([np.var(np.log(post[n].values)) for n in free])
    return {"parameters": free, "groups": list(groups), "at": "posterior mean",
            "contraction": [table[g] for g in groups],
            "posterior_log_contraction": (1.0 - post_var / prior_var).tolist()}
