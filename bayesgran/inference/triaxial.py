"""Bayesian calibration of the ch. 8 constitutive model on triaxial and isotropic tests.

Model. A programme of strain-controlled triaxial tests (drained and undrained, each
with its p0 and e_init) is integrated in one ``vmap`` call by the adaptive
Dormand-Prince 5(4) scheme (:mod:`bayesgran.constitutive.adaptive`, default rtol
1e-6, atol 1e-9: its error against the Radau reference is ~1e-6 in q, 1-2 orders
below the noise of any laboratory curve, at ~1/10 of the work of the fixed-step RK2
of the same accuracy), output at the recorded axial strains. Isotropic compression
tests enter through the ICL (T8.4) in closed form: ``e(p) = N / ((p + p_ICL)/pr)^lam``
with ``p_ICL = pr (N / e_init)^(1/lam)``.

Noise model (documented, and matched by ``data/make_triaxial.py``): every recorded
point is the model value plus independent Gaussian noise,

* q (kPa): sd ``sigma_q * s_q``, with ``s_q`` the test's largest observed |q|;
* eps_v (drained tests): sd ``sigma_eps_v * s_v``, ``s_v`` its largest observed |eps_v|;
* u (undrained tests): sd ``sigma_u * s_u``, ``s_u`` its largest observed |u|;
* e (isotropic tests): sd ``sigma_e`` (absolute).

So one relative noise level per channel serves tests from 400 kPa to 70 MPa. The
points of one curve are treated as independent given the model (a lab curve's
residuals are correlated; the intervals are then somewhat too narrow, which the
recovery study measures). ``log_likelihood`` holds one term per recorded point.

Gradients. The adaptive loop is differentiable in forward mode only, so one call
returns the outputs and their Jacobian with respect to the free parameters
(``jax.jacfwd``: one batched pass with one tangent per free parameter), wrapped as a
PyTensor Op whose gradient is ``J^T g`` (the Jacobian is an output of the same node,
so the simulation runs once per logp-and-gradient evaluation) and, for the JAX
samplers, as a ``jax.custom_vjp`` function of the same JAX code.

Failures. A simulation whose status is not 0 (step limit, non-finite state or p <= 0,
e.g. liquefaction) or whose Jacobian is not finite gives a log-likelihood of -inf
through the ``simulation_failed`` potential; its outputs are the frozen finite state
and its Jacobian is set to 0, so no NaN reaches the sampler. With the PyMC sampler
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

from .._math import pytensor_namespace
from ..constitutive import model as cm
from ..constitutive.adaptive import simulate_programme_adaptive
from ..errors import DataError, SceneError, SimulationError
from ..interrupt import stop_sampling
from .priors import CONSTITUTIVE_PRIORS, make_prior
from .triaxial_spec import NOISE, NUTS_SAMPLERS, TriaxialSpec

__all__ = ["NOISE", "NUTS_SAMPLERS", "CountingNUTS", "Programme", "ProgrammeOp", "TriaxialSpec",
           "add_triaxial_results", "build_triaxial_model", "calibrate_triaxial", "contraction",
           "failure_counts", "fisher_groups", "identification", "isotropic_fit",
           "laplace_covariance", "laplace_start", "make_forward", "make_simulator",
           "predict_paths", "posterior_mean", "programme", "read_truth", "sample_triaxial",
           "triaxial_block", "triaxial_coords"]

@dataclass(frozen=True, eq=False)
class Programme:
    """A test programme as padded arrays (tests x points); ``mask`` marks real points.

    p0 (kPa), e_init, drained, axial_strain (final e1 of each test), e1 (recorded axial
    strains, padded with the last one), q (kPa), second (eps_v of drained tests, u in
    kPa of undrained ones), scale_q / scale_second (largest observed magnitudes), and
    the isotropic tests: iso_e_init, iso_p (kPa), iso_e, iso_mask.
    """

    names: tuple[str, ...]
    p0: np.ndarray
    e_init: np.ndarray
    drained: np.ndarray
    axial_strain: np.ndarray
    e1: np.ndarray
    mask: np.ndarray
    q: np.ndarray
    second: np.ndarray
    scale_q: np.ndarray
    scale_second: np.ndarray
    iso_names: tuple[str, ...] = ()
    iso_e_init: np.ndarray = field(default_factory=lambda: np.zeros(0))
    iso_p: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    iso_e: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    iso_mask: np.ndarray = field(default_factory=lambda: np.zeros((0, 0), bool))

    def iso_points(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The isotropic points flattened: p (kPa), observed e, and each point's e_init."""
        m = self.iso_mask
        return (self.iso_p[m], self.iso_e[m],
                np.broadcast_to(self.iso_e_init[:, None], m.shape)[m])


def _pad(rows: Sequence[np.ndarray], width: int, fill_last: bool) -> np.ndarray:
    out = np.zeros((len(rows), width))
    for i, r in enumerate(rows):
        out[i, :r.size] = r
        out[i, r.size:] = r[-1] if fill_last else 0.0
    return out


def _e_init(test, kind: str) -> float:
    e0 = test.metadata.get("e_init")
    if e0 is None:
        raise DataError(f"{kind} test '{test.name}' has no e_init (the void ratio before "
                        "isotropic compression, which places it on the ICL): add an "
                        "e_init column", test.path)
    return float(e0)


def programme(tests, isotropic=()) -> Programme:
    """Pack :class:`~bayesgran.io_triaxial.TriaxialTest` s (and isotropic tests)."""
    if not tests:
        raise DataError("no triaxial test to calibrate on")
    width = max(len(t) for t in tests)
    second = [t.eps_v if t.drained else t.u_kPa for t in tests]
    for t, s in zip(tests, second):
        for label, v in (("q_kPa", t.q_kPa), ("eps_v" if t.drained else "u_kPa", s)):
            if not np.max(np.abs(v)) > 0:
                raise DataError(f"test '{t.name}': {label} is zero at every point, so its "
                                "noise scale (largest |value|) is zero", t.path)
    iso = list(isotropic)
    iso_width = max((len(t.e) for t in iso), default=0)
    return Programme(
        names=tuple(t.name for t in tests),
        p0=np.array([t.p0_kPa for t in tests]),
        e_init=np.array([_e_init(t, "triaxial") for t in tests]),
        drained=np.array([t.drained for t in tests]),
        axial_strain=np.array([t.axial_strain[-1] for t in tests]),
        e1=_pad([t.axial_strain for t in tests], width, True),
        mask=_pad([np.ones(len(t)) for t in tests], width, False).astype(bool),
        q=_pad([t.q_kPa for t in tests], width, False),
        second=_pad(second, width, False),
        scale_q=np.array([np.max(np.abs(t.q_kPa)) for t in tests]),
        scale_second=np.array([np.max(np.abs(s)) for s in second]),
        iso_names=tuple(t.name for t in iso),
        iso_e_init=np.array([_e_init(t, "isotropic") for t in iso]),
        iso_p=_pad([t.p_kPa for t in iso], iso_width, True) if iso else np.zeros((0, 0)),
        iso_e=_pad([t.e for t in iso], iso_width, False) if iso else np.zeros((0, 0)),
        iso_mask=(_pad([np.ones(len(t.e)) for t in iso], iso_width, False).astype(bool)
                  if iso else np.zeros((0, 0), bool)),
    )


# --- the simulator with its Jacobian ------------------------------------------------

def _full_theta(x, spec: TriaxialSpec):
    # scatter into one vector: building Params from Python constants for the fixed
    # parameters makes jacfwd through the adaptive loop ~8x slower (measured)
    base = jnp.asarray([spec.fixed.get(n, 0.0) for n in cm.PARAM_NAMES], dtype=jnp.float64)
    idx = np.array([cm.PARAM_NAMES.index(n) for n in spec.free_in_order])
    return cm.Params(*base.at[idx].set(x))


def make_forward(prog: Programme, spec: TriaxialSpec, b_lambda: bool = False):
    """The JAX function ``x -> (y, status)`` of the free parameters ``x`` (no gradient).

    ``y`` (2, tests, points): q (kPa) and the second channel (eps_v, or u in kPa) at
    the recorded axial strains, by the adaptive scheme of ``spec``; with ``b_lambda``,
    (3, tests, points) with the breakage index B_lambda (T8.15, -) as third channel
    (for likelihoods of the PSD after a test, :mod:`bayesgran.inference.joint`).
    ``status`` (tests,): 0 for a finished simulation (see
    :mod:`bayesgran.constitutive.adaptive`).
    """
    p0, e_init = jnp.asarray(prog.p0), jnp.asarray(prog.e_init)
    strain, drained = jnp.asarray(prog.axial_strain), jnp.asarray(prog.drained)
    e1 = jnp.asarray(prog.e1)

    def forward(x):
        theta = _full_theta(x, spec)
        r = simulate_programme_adaptive(theta, p0, e_init, strain, drained,
                                        e1_eval=e1, rtol=spec.rtol, atol=spec.atol,
                                        max_steps=spec.max_steps)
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


def triaxial_coords(prog: Programme, spec: TriaxialSpec) -> dict[str, list]:
    """The model coordinates of the triaxial block: ``parameter`` and ``test``."""
    return {"parameter": list(spec.free_in_order), "test": list(prog.names)}


def triaxial_block(prog: Programme, spec: TriaxialSpec, source=None, b_lambda: bool = False):
    """Add the triaxial likelihood of a programme to the current PyMC model.

    The priors of the free parameters, the ``simulation_failed`` potential, ``q_obs``,
    ``eps_v_obs`` / ``u_obs`` and, with isotropic tests, ``e_obs`` (see the module
    docstring). Called inside a model with :func:`triaxial_coords`. Returns
    ``(theta, y)``: the free parameters by name and the simulated channels ``y``
    (2 or, with ``b_lambda``, 3 channels x tests x points, see :func:`make_forward`),
    for other blocks sharing the parameters or the simulation.
    """
    spec.check(source)
    priors = _priors(spec)
    free = spec.free_in_order
    mask = prog.mask
    drained = np.broadcast_to(prog.drained[:, None], mask.shape)
    op = ProgrammeOp(prog, spec, key=id(prog), b_lambda=b_lambda)
    theta = {name: make_prior(name, priors[name], None, source) for name in free}
    x = pt.stack([theta[n] for n in free])
    y, failed, _ = op(x)
    pm.Potential("simulation_failed",
                 pt.switch(pt.gt(failed, 0.0), np.float64(-np.inf), np.float64(0.0)))
    sel_v, sel_u = mask & drained, mask & ~drained
    rows = np.nonzero(mask)[0]
    sigma_q = make_prior("sigma_q", priors["sigma_q"], None, source)
    pm.Normal("q_obs", mu=y[0][mask], sigma=sigma_q * prog.scale_q[rows],
              observed=prog.q[mask])
    for sel, channel in ((sel_v, "eps_v"), (sel_u, "u")):
        if sel.any():
            sd = make_prior(NOISE[channel], priors[NOISE[channel]], None, source)
            pm.Normal(f"{channel}_obs", mu=y[1][sel],
                      sigma=sd * prog.scale_second[np.nonzero(sel)[0]],
                      observed=prog.second[sel])
    if prog.iso_names:
        _isotropic_term(prog, theta, spec, priors, source)
    return theta, y


def build_triaxial_model(prog: Programme, spec: TriaxialSpec, source=None):
    """The PyMC model of a programme (see the module docstring for its parts)."""
    with pm.Model(coords=triaxial_coords(prog, spec)) as model:
        triaxial_block(prog, spec, source)
    return model


def isotropic_fit(prog: Programme, spec: TriaxialSpec) -> dict[str, float]:
    """Least-squares N and lam of the ICL through the isotropic tests (the free ones).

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
    if not prog.iso_names or not free:
        return {}
    p, e, e_init = prog.iso_points()

    def resid(z):
        N, lam = np.exp(z)
        if "N" not in free:
            N = spec.fixed["N"]
        if "lam" not in free:
            lam = spec.fixed["lam"]
        with np.errstate(over="ignore", invalid="ignore"):
            r = cm.icl_void_ratio(p, cm.icl_pressure(e_init, N, lam), N, lam) - e
        return np.where(np.isfinite(r), r, 10.0)

    lower, upper = np.array([-3.0, np.log(0.02)]), np.array([20.0, np.log(5.0)])
    grid = [(a, b) for a in np.arange(lower[0], upper[0] + 0.01, 0.25)
            for b in np.linspace(lower[1], upper[1], 40)]
    z0 = min(grid, key=lambda z: float(np.sum(resid(np.array(z)) ** 2)))
    z = least_squares(resid, np.array(z0), bounds=(lower, upper)).x
    if np.any(np.isclose(z, lower, rtol=0, atol=1e-6) | np.isclose(z, upper, rtol=0, atol=1e-6)):
        return {}
    return {n: float(np.exp(z[i])) for i, n in enumerate(("N", "lam")) if n in free}


def _isotropic_term(prog: Programme, theta, spec: TriaxialSpec, priors, source):
    xp = pytensor_namespace()
    N = theta["N"] if "N" in theta else spec.fixed["N"]
    lam = theta["lam"] if "lam" in theta else spec.fixed["lam"]
    p, e, e_init = prog.iso_points()
    e_model = cm.icl_void_ratio(p, cm.icl_pressure(e_init, N, lam, xp), N, lam, xp)
    sigma_e = make_prior("sigma_e", priors["sigma_e"], None, source)
    pm.Normal("e_obs", mu=e_model, sigma=sigma_e, observed=e)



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
        "map_converged": int(bool(res.success)),
        "map_logp_spread": float(max(r.fun for r in runs) - res.fun),
        "map_logps": [float(-r.fun) for r in runs],
        "hessian_evaluations": 2 * mode.size}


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
    """Sample ``model`` with :class:`~bayesgran.inference.calibrate.SamplerSettings`.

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


def predict_paths(idata, prog: Programme, spec: TriaxialSpec, n_draws: int = 200,
                  n_points: int = 101, seed: int = 0):
    """Posterior predictive paths of every test on a dense axial-strain grid.

    For ``n_draws`` evenly thinned posterior draws, each test is simulated (adaptive
    scheme of ``spec``) at ``n_points`` axial strains from 0 to its last recorded one.
    Returns an ``xarray.Dataset`` with dims (sample, test, step): the model curves
    ``q``, ``p``, ``eps_v``, ``u`` (kPa or -), ``e`` and ``b_lambda``, the replicated
    observations ``q_rep`` and ``second_rep`` (model + noise of the noise model),
    ``e1`` (test, step), and ``status`` (sample, test); and, when the programme has
    isotropic tests, ``e_iso`` / ``e_iso_rep`` on ``p_iso`` (iso_test, iso_step).
    """
    import xarray as xr

    post = _thinned(idata.posterior, n_draws)
    free = spec.free_in_order
    x = np.stack([post[n].values for n in free], axis=1)          # (S, n_free)
    e1 = np.linspace(0.0, 1.0, n_points)[None, :] * prog.axial_strain[:, None]

    def run(xi):
        th = _full_theta(xi, spec)
        r = simulate_programme_adaptive(th, prog.p0, prog.e_init, prog.axial_strain,
                                        prog.drained, e1_eval=e1, rtol=spec.rtol,
                                        atol=spec.atol, max_steps=spec.max_steps)
        b = cm.breakage_index(r.w_p, th.b, jnp)
        return r.q, r.p, r.eps_v, r.u, r.e, b, r.status

    q, p, eps_v, u, e, b, status = (np.asarray(a) for a in jax.jit(jax.vmap(run))(x))
    rng = np.random.default_rng(seed)
    sd_q = post["sigma_q"].values[:, None, None] * prog.scale_q[None, :, None]
    second = np.where(prog.drained[None, :, None], eps_v, u)
    sd_2 = np.where(prog.drained[None, :, None],
                    _noise(post, "sigma_eps_v"), _noise(post, "sigma_u"))
    sd_2 = sd_2 * prog.scale_second[None, :, None]
    dims = ("sample", "test", "step")
    data = {k: (dims, v) for k, v in dict(q=q, p=p, eps_v=eps_v, u=u, e=e, b_lambda=b).items()}
    data["q_rep"] = (dims, q + rng.normal(size=q.shape) * sd_q)
    data["second_rep"] = (dims, second + rng.normal(size=q.shape) * sd_2)
    data["status"] = (("sample", "test"), status)
    data["e1"] = (("test", "step"), e1)
    coords = {"test": list(prog.names)}
    if prog.iso_names:
        p_iso = np.geomspace(prog.iso_p[prog.iso_mask].min() / 2,
                             prog.iso_p[prog.iso_mask].max() * 2, n_points)
        lam = _param(post, spec, "lam")[:, None, None]
        N = _param(post, spec, "N")[:, None, None]
        p_icl = cm.icl_pressure(prog.iso_e_init[None, :, None], N, lam)
        e_iso = cm.icl_void_ratio(p_iso[None, None, :], p_icl, N, lam)
        sd_e = post["sigma_e"].values[:, None, None]
        data["e_iso"] = (("sample", "iso_test", "iso_step"), e_iso)
        data["e_iso_rep"] = (("sample", "iso_test", "iso_step"),
                             e_iso + rng.normal(size=e_iso.shape) * sd_e)
        data["p_iso"] = (("iso_step",), p_iso)
        coords["iso_test"] = list(prog.iso_names)
    ds = xr.Dataset(data, coords=coords)
    for k, units in dict(q="kPa", p="kPa", u="kPa", q_rep="kPa", eps_v="-", e="-").items():
        ds[k].attrs["units"] = units
    ds.attrs["n_draws"] = int(x.shape[0])
    return ds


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


def _constant_data(prog: Programme):
    import xarray as xr

    ds = xr.Dataset(
        {"p0": ("test", prog.p0), "e_init": ("test", prog.e_init),
         "drained": ("test", prog.drained.astype(np.int8)),
         "axial_strain": ("test", prog.axial_strain),
         "e1_obs": (("test", "point"), prog.e1),
         "mask": (("test", "point"), prog.mask.astype(np.int8)),
         "q_kPa": (("test", "point"), prog.q), "second": (("test", "point"), prog.second),
         "scale_q": ("test", prog.scale_q), "scale_second": ("test", prog.scale_second)},
        coords={"test": list(prog.names)})
    if prog.iso_names:
        ds = ds.assign(iso_e_init=("iso_test", prog.iso_e_init),
                       iso_p_kPa=(("iso_test", "iso_point"), prog.iso_p),
                       iso_e=(("iso_test", "iso_point"), prog.iso_e),
                       iso_mask=(("iso_test", "iso_point"), prog.iso_mask.astype(np.int8)))
        ds = ds.assign_coords(iso_test=list(prog.iso_names))
    ds["second"].attrs["long_name"] = "eps_v (drained, -) or u (undrained, kPa)"
    return ds


def calibrate_triaxial(tests, isotropic, spec: TriaxialSpec, sampler,
                       nuts_sampler: str = "pymc", predictive_draws: int = 200,
                       truth: Mapping[str, float] | None = None, source=None):
    """Calibrate the programme; InferenceData with prior, predictions and the programme.

    Groups added to the sampler's: ``prior`` (the parameters' prior draws, for the
    posterior/prior contraction), ``predictions`` (:func:`predict_paths`, dims chain=1,
    draw, test, step) and ``constant_data`` (the programme). Posterior attrs: the
    fixed values, the integrator settings, the truth when given and
    :func:`identification` (JSON).
    """
    import json

    prog = programme(tests, isotropic)
    model = build_triaxial_model(prog, spec, source)
    idata = sample_triaxial(model, sampler, nuts_sampler, isotropic_fit(prog, spec))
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

    names = [*spec.free_in_order, *(v for v in ("sigma_q", "sigma_eps_v", "sigma_u", "sigma_e")
                                    if v in model.named_vars)]
    with model, warnings.catch_warnings():
        # "The effect of Potentials ... is ignored": wanted here, the contraction is
        # against the priors as written (simulation_failed is the only potential)
        warnings.filterwarnings("ignore", "The effect of Potentials", UserWarning)
        prior = pm.sample_prior_predictive(draws=2000, var_names=names,
                                           random_seed=random_seed)
    idata.extend(prior)
    pred = predict_paths(idata, prog, spec, n_draws=predictive_draws)
    pred = pred.rename_dims(sample="draw")
    pred = pred.assign({k: pred[k].expand_dims(chain=1) for k in pred.data_vars
                        if "draw" in pred[k].dims})
    idata.add_groups(predictions=pred, constant_data=_constant_data(prog))
    idata.posterior.attrs.update(
        scene_kind="triaxial", fixed=json.dumps(dict(spec.fixed)),
        free=json.dumps(list(spec.free_in_order)), rtol=spec.rtol, atol=spec.atol,
        max_steps=spec.max_steps, scheme="adaptive Dormand-Prince 5(4)",
        truth=json.dumps(dict(truth)) if truth else "")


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
    channels are used). Returns group name -> (n_free, n_free), "all" last.
    """
    post = idata.posterior
    jac_log = jac[:2] * x                                       # d y / d ln theta
    sd_second = np.where(prog.drained, _mean(post, "sigma_eps_v"), _mean(post, "sigma_u"))
    sd = np.stack([np.broadcast_to((_mean(post, "sigma_q") * prog.scale_q)[:, None],
                                   prog.mask.shape),
                   np.broadcast_to((sd_second * prog.scale_second)[:, None], prog.mask.shape)])
    w = prog.mask[None] / sd**2                                 # (2, tests, points)
    fisher = np.einsum("ctp,ctpi,ctpj->tij", w, jac_log, jac_log)
    groups = {name: fisher[i] for i, name in enumerate(prog.names)}
    groups["all drained"] = fisher[prog.drained].sum(axis=0)
    groups["all undrained"] = fisher[~prog.drained].sum(axis=0)
    iso = _isotropic_fisher(prog, spec, post, list(spec.free_in_order), x)
    if iso is not None:
        groups["isotropic"] = iso
    groups["all"] = fisher.sum(axis=0) + (0.0 if iso is None else iso)
    return groups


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


def _mean(post, name):
    return float(post[name].mean()) if name in post else np.inf


def _isotropic_fisher(prog, spec, post, free, x):
    if not prog.iso_names:
        return None
    p, _, e_init = (jnp.asarray(a) for a in prog.iso_points())

    def e_model(log_x):
        th = _full_theta(jnp.exp(log_x), spec)
        return cm.icl_void_ratio(p, cm.icl_pressure(e_init, th.N, th.lam, jnp), th.N,
                                 th.lam, jnp)

    jac = np.asarray(jax.jacfwd(e_model)(jnp.log(jnp.asarray(x))))
    return jac.T @ jac / _mean(post, "sigma_e") ** 2
