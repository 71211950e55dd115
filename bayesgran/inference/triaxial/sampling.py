"""Sampling: the Laplace start, the dense mass matrix and NUTS (PyMC or numpyro).

Part of :mod:`bayesgran.inference.triaxial` (see its docstring for the model)."""

from __future__ import annotations

from collections.abc import Mapping

from ..._jax import jnp
import numpy as np
import pymc as pm

from ...errors import SceneError, SimulationError
from ...interrupt import stop_sampling
from ..triaxial_spec import NUTS_SAMPLERS
from .op import failure_counts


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
    from ..._arviz import az

    return az.InferenceData(**{g: idata[g] for g in idata.groups()
                               if not g.startswith("warmup")})
