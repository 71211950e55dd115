"""The Laplace approximation of a posterior, and its importance-sampling correction.

:func:`laplace_start` finds the posterior mode (many optimiser starts, the best kept)
and the Laplace covariance there, in PyMC's unconstrained space; NUTS starts from it
(:func:`~bayesgran.inference.triaxial.sample_triaxial`). :func:`laplace_psis` goes one
step further and uses it as the posterior: draws of a multivariate t around the Laplace
normal, reweighted by the ratio of the posterior density to the proposal's, the
weights Pareto-smoothed (PSIS, Vehtari et al. 2024, ``arviz.psislw``), and resampled.
The Pareto k of the weights says whether that is trustworthy: k <= :data:`PARETO_K_MAX`
(0.7) and the importance-sampling estimate is reliable; above, the proposal misses the
posterior's tails and the caller falls back to NUTS (or stops).
"""

from __future__ import annotations

import time
from collections.abc import Mapping

import numpy as np
from scipy import special

from ..errors import SimulationError

__all__ = ["PARETO_K_MAX", "PROPOSAL_DF", "laplace_covariance", "laplace_psis", "laplace_start"]

PARETO_K_MAX = 0.7
"""Largest Pareto k of the importance weights at which :func:`laplace_psis` keeps its
draws (Vehtari et al.: above 0.7 the estimate's error falls too slowly to be useful)."""

PROPOSAL_DF = 7
"""Degrees of freedom of :func:`laplace_psis`' multivariate-t proposal. Heavier tails than
the Laplace normal bound the weights where the posterior's tails are the heavier ones
(replicate 0 of the rockfill Laplace study, 1000 proposals: Pareto k 0.47 from the
normal, 0.05 from t with 7 degrees of freedom, 0.30 with 4)."""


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
    report can show how far apart the optima were); then Newton steps to the mode
    (:func:`_newton`) with the Hessian by central differences of the exact gradient
    (the simulator has no second derivative). Returns the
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
    # one graph for both (one simulation and its Jacobian per call), and the value
    # alone where no gradient is needed (the simulation only)
    logp = model.compile_logp()
    logp_dlogp = model.compile_fn([model.logp(), model.dlogp()], inputs=model.value_vars,
                                  on_unused_input="ignore")

    def point(x):
        return DictToArrayBijection.rmap(RaveledVars(x, x0.point_map_info))

    def finite(x) -> bool:
        return bool(np.isfinite(float(logp(point(x)))))

    def objective(x):
        with np.errstate(all="ignore"):   # the gradient graph where logp is -inf
            value, grad = logp_dlogp(point(x))
        if not (np.isfinite(value) and np.all(np.isfinite(grad))):
            return 1e300, np.zeros_like(x)
        return -float(value), -np.asarray(grad, dtype=float)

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
        if finite(x):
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
    mode, hess, newton = _newton(objective, res.x)
    cov, chol = laplace_covariance(hess)
    chains_start = []
    for _ in range(chains):  # a draw of the Laplace approximation with a finite logp
        for _ in range(50):
            x = mode + chol @ rng.standard_normal(mode.size)
            if finite(x):
                break
        else:
            x = mode
        chains_start.append(point(x))
    return chains_start, mode, cov, {
        "map_evaluations": int(sum(r.nfev for r in scouts + runs)), "map_starts": len(starts),
        "map_converged": int(_converged(runs, res)),
        "map_logp_spread": float(max(r.fun for r in runs) - res.fun),
        "map_logps": [float(-r.fun) for r in runs], **newton}


def _hessian(objective, x) -> np.ndarray:
    """The Hessian of ``objective`` at ``x`` by central differences of its exact gradient
    (the simulator has no second derivative)."""
    h = 1e-5 * np.maximum(1.0, np.abs(x))
    hess = np.empty((x.size, x.size))
    for i in range(x.size):
        e = np.zeros_like(x)
        e[i] = h[i]
        hess[i] = (objective(x + e)[1] - objective(x - e)[1]) / (2 * h[i])
    return hess


def _newton(objective, x, max_steps: int = 20, decrement_tol: float = 1e-8):
    """Damped Newton steps from the L-BFGS-B optimum ``x`` to the mode.

    L-BFGS-B can stop far from the mode here, on its relative-reduction test: its line
    searches meet the round-off of the adaptive integrator, whose step sequence moves
    with the parameters. Measured on replicate 1 of the rockfill Laplace recovery
    study: the best of 4 refined runs ended 94 logp units below the mode, with a
    gradient of 272; 8 Newton steps (4.6 s) reached it. Each step takes the direction
    ``-C g`` (``C`` :func:`laplace_covariance` of the Hessian: non-convex directions
    get unit curvature) with backtracking to the Armijo condition, until the Newton
    decrement ``g' C g`` is below ``decrement_tol``. Returns ``(mode, hessian,
    info)``, info with ``newton_steps``, ``newton_decrement`` (the last one),
    ``map_gain`` (logp gained over ``x``) and ``hessian_evaluations`` (gradients).
    """
    f0, g = objective(x)
    f = f0
    hess = _hessian(objective, x)
    steps, n_hess = 0, 1
    for _ in range(max_steps):
        cov, _ = laplace_covariance(hess)
        step = -cov @ g
        decrement = float(-g @ step)
        if not decrement > decrement_tol:
            break
        t = 1.0
        while t >= 1e-4:
            f_new, g_new = objective(x + t * step)
            if f_new <= f - 1e-4 * t * decrement:
                break
            t *= 0.5
        else:
            break       # no descent along the Newton direction: as close as it gets
        x, f, g = x + t * step, f_new, g_new
        hess = _hessian(objective, x)
        steps, n_hess = steps + 1, n_hess + 1
    return x, hess, {"newton_steps": steps, "newton_decrement": decrement,
                     "map_gain": float(f0 - f), "hessian_evaluations": 2 * x.size * n_hess}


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


def _t_log_density(delta, chol, df: float) -> np.ndarray:
    """Log density of the multivariate t (``df`` degrees of freedom, scale ``chol
    chol'``, any square root) at ``centre + delta @ chol.T``: ``lgamma((df + d)/2) -
    lgamma(df/2) - d/2 log(df pi) - log |det chol| - (df + d)/2 log(1 + |delta|^2/df)``.
    From the factor, so a scale with curvatures up to :func:`laplace_covariance`'s 1e10
    works (SciPy's ``multivariate_t`` calls that singular)."""
    d = delta.shape[1]
    return (special.gammaln(0.5 * (df + d)) - special.gammaln(0.5 * df)
            - 0.5 * d * np.log(df * np.pi) - np.linalg.slogdet(chol)[1]
            - 0.5 * (df + d) * np.log1p(np.sum(delta ** 2, axis=1) / df))


def laplace_psis(model, sampler, start_values: Mapping[str, float] | None = None,
                 laplace=None):
    """The Laplace approximation of ``model``'s posterior corrected by PSIS.

    ``sampler.chains * sampler.draws`` draws of a multivariate t with
    :data:`PROPOSAL_DF` degrees of freedom, centre ``mode`` and scale ``cov``, the
    Laplace normal with heavier tails, in the unconstrained space (``laplace``: a
    :func:`laplace_start` result, else it is run with ``start_values``), log weights
    ``logp(x) - log q(x)`` (``-inf`` where the density is not finite, e.g.
    a failed simulation), Pareto-smoothed; then as many draws resampled with those
    weights (with replacement, as Stan's Pathfinder does), in ``sampler.chains``
    "chains" of independent draws. Returns ``(idata, info)``: ``idata`` with the
    posterior (free variables and deterministics) and the pointwise log-likelihood, or
    None where ``pareto_k > PARETO_K_MAX``, and ``sample_stats.proposal`` (which of
    the proposals each draw is); ``info`` holds ``pareto_k``, the
    importance-sampling ESS (``1 / sum(w^2)``, normalised weights), the number of
    proposals, those with a non-finite density, the seconds the weights took and the
    Laplace start's counts.
    """
    import pymc as pm
    from pymc.blocking import DictToArrayBijection, RaveledVars

    from .._arviz import az

    if laplace is None:
        laplace = laplace_start(model, sampler.chains, sampler.random_seed,
                                start_values=start_values)
    _, mode, cov, info = laplace
    info = dict(info)
    start = time.perf_counter()
    n = sampler.chains * sampler.draws
    rng = np.random.default_rng([sampler.random_seed, 17])
    chol = np.linalg.cholesky(cov)
    delta = (rng.standard_normal((n, mode.size))
             / np.sqrt(rng.chisquare(PROPOSAL_DF, n) / PROPOSAL_DF)[:, None])
    x = mode + delta @ chol.T
    log_q = _t_log_density(delta, chol, PROPOSAL_DF)
    logp = model.compile_logp()
    ip = model.initial_point()        # the layout of laplace_start's vectors
    info_map = DictToArrayBijection.map({v.name: ip[v.name]
                                         for v in model.value_vars}).point_map_info

    def point(v):
        return DictToArrayBijection.rmap(RaveledVars(v, info_map))

    log_p = np.array([float(logp(point(v))) for v in x])
    finite = np.isfinite(log_p)
    log_w = np.where(finite, log_p - log_q, -np.inf)
    if not finite.any():
        raise SimulationError(f"the density is not finite at any of {n} draws of the "
                              "Laplace approximation")
    smoothed, pareto_k = az.psislw(np.where(finite, log_w, np.min(log_w[finite]) - 1e3))
    weights = np.where(finite, np.exp(smoothed - np.max(smoothed)), 0.0)
    weights /= weights.sum()
    info.update(pareto_k=float(pareto_k), importance_ess=float(1.0 / np.sum(weights ** 2)),
                proposals=n, proposals_not_finite=int(np.sum(~finite)),
                importance_seconds=round(time.perf_counter() - start, 2))
    if not pareto_k <= PARETO_K_MAX:
        return None, info
    chosen = rng.choice(n, size=n, p=weights)
    # resampling repeats proposals (about half of them on the rockfill scene): the
    # variables and the pointwise log-likelihood (a simulation each) are computed once
    # per distinct proposal and repeated
    unique, repeat = np.unique(chosen, return_inverse=True)
    names = [v.name for v in model.free_RVs + model.deterministics]
    # the variables as functions of the (unconstrained) values, not of the random
    # variables, which would draw from the prior
    values = model.compile_fn(model.replace_rvs_by_values([model[nm] for nm in names]),
                              inputs=model.value_vars, on_unused_input="ignore",
                              point_fn=True)
    draws = [values(point(v)) for v in x[unique]]
    dims = {nm: list(dm) for nm, dm in model.named_vars_to_dims.items()}
    coords = {k: list(v) for k, v in model.coords.items()}
    distinct = az.from_dict(posterior={nm: np.stack([d[i] for d in draws])[None]
                                       for i, nm in enumerate(names)},
                            dims=dims, coords=coords)
    pm.compute_log_likelihood(distinct, model=model, progressbar=False)

    def resampled(group):
        return {k: v.values[0][repeat].reshape((sampler.chains, sampler.draws) + v.shape[2:])
                for k, v in group.data_vars.items()}

    idata = az.from_dict(posterior=resampled(distinct.posterior),
                         log_likelihood=resampled(distinct.log_likelihood), dims=dims,
                         coords=coords,
                         sample_stats={"proposal": chosen.reshape(sampler.chains,
                                                                  sampler.draws)})
    return idata, info
