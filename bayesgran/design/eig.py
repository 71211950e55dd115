"""Expected information gain (EIG) of a candidate test: a fast and a reference estimator.

The EIG of a test with outcome y about parameters theta (current belief p(theta): the
prior, or the posterior of a calibration, as draws) is the expected KL divergence from
the belief to the posterior after the test, ``EIG = E_(theta, y)[log p(y | theta) -
log p(y)]`` (Lindley 1956), in nats. About a scalar prediction g(theta) it is the
mutual information of y and g.

Fast: Laplace (:func:`laplace_eig`). The belief is taken Gaussian with the draws'
covariance Sigma (in the sampler's unconstrained coordinates, e.g. log parameters),
and the test linearised at each draw: its Fisher information F(theta_s). The
posterior covariance after the test is ``(Sigma^-1 + F)^-1``, and

    EIG_s = 1/2 log det(I + Sigma F(theta_s))             (all parameters),
    EIG_s = 1/2 log(a' Sigma a / a' (Sigma^-1 + F)^-1 a)   (a scalar g, a = grad g),
    EIG_s = 1/2 log(det Sigma_SS / det [(Sigma^-1 + F)^-1]_SS)   (a subset S),

averaged over the draws (Monte Carlo se: their sd / sqrt(n)). It is exact for a linear
model with Gaussian noise and a Gaussian belief (tested against the closed form), and
otherwise as good as the linearisation over the belief's spread.

Reference: nested Monte Carlo (:func:`nested_mc_eig`; Ryan 2003), for all the
parameters: outer draws theta_n with a simulated outcome y_n, and ``log p(y_n)`` by
the mean of p(y_n | theta_m) over M inner draws (log-mean-exp). Its bias is O(1/M),
upward (log of an unbiased mean is biased down), its se is reported from the outer
sum; with the outer draw among the inner ones (``include_outer``) the estimate is
bounded above by log(M + 1).

Reference about a target (a parameter subset or a prediction g, given as its values at
the draws): the same outer and inner draws also weigh the inner draws by their
likelihood of each outcome (self-normalised importance sampling), which gives the
target's posterior covariance after that outcome without linearising the test; the
estimate is the mean over the outcomes of ``1/2 log(det C_before / det C_after)``
(:attr:`EIGEstimate.target`), the expected log ratio of the target's sd before and after
(what the designs' simulation checks realise). For a Gaussian posterior, as the Laplace
estimator assumes, it is the EIG about the target; it is consistent as M grows (the
weighted covariance is corrected for its O(1/ESS) bias; what is left is upward and
small at an inner ESS of tens), tested against the linear-Gaussian closed form.

Reference where the test teaches much (:func:`laplace_is_eig`): drawn from the belief,
almost no inner draw lies where the posterior after an informative outcome is (inner
ESS of a few), and both nested estimates above are biased upward. With Laplace
importance sampling (Beck, Dia, Espath, Long and Tempone 2018, Comput. Methods Appl.
Mech. Eng. 334) the belief is taken Gaussian, N(mean, Sigma), as the Laplace estimator
takes it, and the inner draws for outcome y_n of outer draw theta_n come from a proposal
near the posterior after it (:func:`laplace_is_eig`: a Gauss-Newton step from theta_n,
its covariance 1.5 (Sigma^-1 + F(theta_n))^-1), with a share of
draws from the belief itself (defensive importance sampling, Hesterberg 1995: no weight
exceeds 1 / that share times a plain nested one's), weighted by likelihood x belief /
proposal. The test is not linearised (its simulations are exact), so the estimate
differs from the Laplace one by the linearisation of the test and of the target over
the posterior's spread; it is a reference for the Laplace estimator, not for a belief
far from Gaussian.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np
from scipy.special import logsumexp

__all__ = ["EIGEstimate", "INNER_ESS_MIN", "laplace_eig", "laplace_eig_values",
           "laplace_is_eig", "nested_mc_eig", "nested_mc_eig_gaussian", "linear_gaussian_eig",
           "weighted_cov"]


@dataclass(frozen=True)
class EIGEstimate:
    """An EIG estimate (nats) with its Monte Carlo standard error and how it was made.

    ``target``: for nested Monte Carlo given a target, the same draws' estimate about
    it (module docstring). ``inner_ess``: for nested Monte Carlo, the median over the
    outer terms of the effective number of inner draws that carry the estimate of log p(y) (Kish's
    ``(sum w)^2 / sum w^2``); near 1 the inner sample never comes close to the outcome
    and the estimate is biased upward by an unknown amount (it is then not a reference).
    """

    eig: float
    se: float
    method: str
    n: int
    inner_ess: float | None = None
    target: EIGEstimate | None = None

    def as_dict(self) -> dict:
        return {"eig": self.eig, "se": self.se, "method": self.method, "n": self.n,
                "inner_ess": self.inner_ess,
                "target": None if self.target is None else self.target.as_dict()}


INNER_ESS_MIN = 10.0
"""Below this median inner ESS a nested Monte Carlo EIG is not used as a reference."""


def laplace_eig(fisher: np.ndarray, cov: np.ndarray, target=None) -> EIGEstimate:
    """Laplace EIG from the Fisher information of a test at belief draws: the mean of
    :func:`laplace_eig_values` over the draws, with their Monte Carlo se.

    Parameters
    ----------
    fisher : array (n_draws, p, p)
        The test's Fisher information at each draw, in the coordinates of ``cov``.
    cov : array (p, p)
        The belief's covariance (of the draws).
    target : None, sequence of int, or array (p,) or (n_draws, p)
        None: all parameters; indices: that subset; a vector: the gradient of a scalar
        prediction (one per draw, or one for all).
    """
    values = laplace_eig_values(fisher, cov, target)
    n = values.size
    se = float(np.std(values, ddof=1) / np.sqrt(n)) if n > 1 else 0.0
    return EIGEstimate(float(np.mean(values)), se, "laplace", n)


def laplace_eig_values(fisher: np.ndarray, cov: np.ndarray, target=None) -> np.ndarray:
    """The Laplace EIG at each draw, (..., n_draws), for one belief covariance (p, p) or a
    stack of them (..., p, p) (a bootstrap's); ``fisher`` and ``target`` as in
    :func:`laplace_eig`.

    Computed in the belief's whitened coordinates (``cov = L L'``, ``M = L' F L``,
    symmetric, eigenvalues clipped at 0), so a test far more informative than the
    belief (M's eigenvalues 1e10) stays finite: ``EIG = 1/2 sum log(1 + eig M)`` and the
    posterior covariance ``L (I + M)^-1 L'``.
    """
    fisher = np.asarray(fisher, float)
    cov = np.asarray(cov, float)
    if fisher.ndim == 2:
        fisher = fisher[None]
    p = cov.shape[-1]
    chol = np.linalg.cholesky(cov)[..., None, :, :]                 # (..., 1, p, p)
    m = np.swapaxes(chol, -1, -2) @ fisher @ chol                      # (..., S, p, p)
    lam, vec = np.linalg.eigh(0.5 * (m + np.swapaxes(m, -1, -2)))
    lam = np.clip(lam, 0.0, None)
    if target is None:
        return 0.5 * np.log1p(lam).sum(axis=-1)
    # posterior covariance L V diag(1/(1 + lam)) V' L'
    half = (chol @ vec) / np.sqrt(1.0 + lam)[..., None, :]
    if np.ndim(target) >= 1 and np.asarray(target).dtype.kind in "iu":
        idx = np.asarray(target)
        rows = half[..., idx, :]
        post = rows @ np.swapaxes(rows, -1, -2)
        before = np.linalg.slogdet(cov[..., idx[:, None], idx])[1][..., None]
        return 0.5 * (before - np.linalg.slogdet(post)[1])
    a = np.broadcast_to(np.asarray(target, float), (fisher.shape[0], p))
    before = np.einsum("si,...ij,sj->...s", a, cov, a)
    after = np.sum((a[:, None, :] @ half)[..., 0, :] ** 2, axis=-1)
    return 0.5 * (np.log(before) - np.log(after))


def weighted_cov(values: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """Covariance (..., d, d) of ``values`` (k, d) under weights (..., k), normalised, with
    the reliability-weights correction 1/(1 - sum w^2) (ddof = 1 for equal weights;
    ``numpy.cov``'s ``aweights``), which removes the leading O(1/ESS) bias."""
    w = weights / weights.sum(axis=-1, keepdims=True)
    centred = values - (w @ values)[..., None, :]
    cov = np.swapaxes(centred * w[..., None], -1, -2) @ centred
    return cov / np.maximum(1.0 - np.sum(w * w, axis=-1), 1e-12)[..., None, None]


def _inner_ess(ll: np.ndarray) -> float:
    w = np.exp(ll - ll.max())
    return float(w.sum() ** 2 / np.sum(w * w))


def _weighted_logdet(ll: np.ndarray, values: np.ndarray, floor: np.ndarray) -> float:
    """log det of the covariance of ``values`` (k, d) weighted by exp(ll) (k,)
    (:func:`weighted_cov`); each variance floored at ``floor`` (d,), so one dominant draw
    gives a large finite value."""
    cov = weighted_cov(values, np.exp(ll - ll.max()))
    cov[np.diag_indices_from(cov)] = np.maximum(np.diag(cov), floor)
    return float(np.linalg.slogdet(cov)[1])


class _TargetContraction:
    """Accumulates the nested estimate about a target (module docstring): values (K, d)
    of the target at the belief draws."""

    def __init__(self, values):
        values = np.asarray(values, float)
        self.values = values.reshape(len(values), -1)
        cov = np.atleast_2d(np.cov(self.values.T))
        self.before = float(np.linalg.slogdet(cov)[1])
        self.floor = 1e-12 * np.diag(cov)
        self.terms = []

    def add(self, ll: np.ndarray, rows: np.ndarray) -> None:
        after = _weighted_logdet(ll, self.values[rows], self.floor)
        self.terms.append(0.5 * (self.before - after))

    def estimate(self, method: str, ess: float) -> EIGEstimate:
        t = np.asarray(self.terms)
        return EIGEstimate(float(t.mean()), float(t.std(ddof=1) / np.sqrt(t.size)),
                           method + ", target", t.size, ess)


def nested_mc_eig(draws: np.ndarray, simulate: Callable, log_likelihood: Callable,
                  n_outer: int, n_inner: int, rng, include_outer: bool = False,
                  target=None) -> EIGEstimate:
    """Nested Monte Carlo EIG about all parameters (module docstring).

    Parameters
    ----------
    draws : array (n_draws, p)
        Belief draws; outer and inner draws are taken from them at random.
    simulate : callable
        ``simulate(theta (p,), rng) -> y``: one outcome of the test.
    log_likelihood : callable
        ``log_likelihood(y, thetas (k, p)) -> (k,)``: log p(y | theta) of each theta.
    n_outer, n_inner : int
        Outer outcomes N and inner draws M per outcome.
    include_outer : bool
        Count the outer draw among the inner ones (the lower-variance, bounded form).
    target : array (n_draws,) or (n_draws, d), optional
        The target's values at the draws: the estimate about it is returned as the
        result's ``target`` (module docstring). Draws where it is not finite (its
        simulation failed) are left out of both estimates.
    """
    draws, target = _where_target_defined(target, np.asarray(draws, float))
    values, ess = np.empty(n_outer), np.empty(n_outer)
    about = None if target is None else _TargetContraction(target)
    for n in range(n_outer):
        i = rng.integers(len(draws))
        y = simulate(draws[i], rng)
        rows = rng.integers(len(draws), size=n_inner)
        if include_outer:
            rows = np.concatenate([[i], rows])
        ll = log_likelihood(y, draws[np.concatenate([[i], rows])])
        values[n] = ll[0] - (logsumexp(ll[1:]) - np.log(ll.size - 1))
        ess[n] = _inner_ess(ll[1:])
        if about is not None:
            about.add(ll[1:], rows)
    return _nested_result(values, ess, n_inner, about)


def _where_target_defined(target, *arrays):
    """``(*arrays, target)`` at the rows (draws) where ``target`` is finite; all of them
    without a target."""
    if target is None:
        return (*arrays, None)
    target = np.asarray(target, float)
    keep = _finite_rows(target)
    return (*(a[keep] for a in arrays), target[keep])


def _nested_result(values, ess, n_inner, about) -> EIGEstimate:
    method, median_ess = f"nested Monte Carlo (M = {n_inner})", float(np.median(ess))
    return EIGEstimate(float(values.mean()), float(values.std(ddof=1) / np.sqrt(values.size)),
                       method, values.size, median_ess,
                       None if about is None else about.estimate(method, median_ess))


def nested_mc_eig_gaussian(mean: np.ndarray, sd: np.ndarray, n_outer: int, n_inner: int,
                           rng, target=None) -> EIGEstimate:
    """Nested Monte Carlo EIG of a test whose outcome is Gaussian about a simulation.

    ``mean``, ``sd``: (K, n) the simulated outcome and its noise sd at K belief draws
    (one simulation per draw, reused by every outer and inner term): an outer draw k
    gives ``y = mean_k + sd_k z``, and ``log p(y)`` is the log-mean-exp of
    ``log N(y; mean_m, sd_m)`` over ``n_inner`` draws m taken at random (with
    replacement) from the K. ``target``: as in :func:`nested_mc_eig`, (K,) or (K, d).
    """
    from scipy import stats

    mean, sd, target = _where_target_defined(target, np.asarray(mean, float),
                                             np.asarray(sd, float))
    k = len(mean)
    values, ess = np.empty(n_outer), np.empty(n_outer)
    about = None if target is None else _TargetContraction(target)
    for n in range(n_outer):
        i = rng.integers(k)
        y = mean[i] + sd[i] * rng.standard_normal(mean.shape[1])
        inner = rng.integers(k, size=n_inner)
        own = stats.norm.logpdf(y, mean[i], sd[i]).sum()
        ll = stats.norm.logpdf(y, mean[inner], sd[inner]).sum(axis=1)
        values[n] = own - (logsumexp(ll) - np.log(n_inner))
        ess[n] = _inner_ess(ll)
        if about is not None:
            about.add(ll, inner)
    return _nested_result(values, ess, n_inner, about)


DEFENSIVE = 0.1
"""The share of a Laplace importance sampler's inner draws taken from the belief."""

PROPOSAL_INFLATION = 1.5
"""A Laplace importance sampler's proposal covariance over the linearised posterior's."""


def laplace_is_eig(mean: np.ndarray, cov: np.ndarray, curves: Callable, jacobian: Callable,
                   n_outer: int, n_inner: int, rng, n_before: int = 1000) -> EIGEstimate:
    """Nested Monte Carlo EIG with Laplace importance sampling (module docstring) of a test
    whose outcome is Gaussian about a simulation, for the belief N(mean, cov).

    The proposal for outcome y = f(theta_n) + sd z is centred at one Gauss-Newton step
    from theta_n towards the posterior's mode, ``m = theta_n + C (J_w' z - Sigma^-1
    (theta_n - mean))`` with ``C = (Sigma^-1 + J_w' J_w)^-1`` and ``J_w = J / sd``, and
    has covariance :data:`PROPOSAL_INFLATION` C (exact for a linear model, where the
    inner ESS is then about half of M in ten dimensions).

    Parameters
    ----------
    mean : array (p,)
    cov : array (p, p)
        The belief, in the coordinates of the simulations (e.g. log parameters).
    curves : callable
        ``curves(thetas (k, p)) -> (y (k, n), sd (k, n), g (k, d) or None)``: the test's
        simulated outcome and noise sd at each theta, and the target's values there
        (None: no target); a row whose simulation fails is not finite.
    jacobian : callable
        ``jacobian(thetas (k, p)) -> (k, n, p)``: d y / d theta.
    n_outer, n_inner : int
        Outcomes N (outer draws from the belief) and inner draws M per outcome.
    n_before : int
        Belief draws for the target's covariance before the test (with a target).

    Returns
    -------
    EIGEstimate
        About all parameters, with ``target`` about g (the mean over outcomes of
        ``1/2 log(det C_before / det C_after)``; its se includes the error of C_before,
        by a Bayesian bootstrap of the n_before draws). ``n``: the outcomes whose
        simulation succeeded. An inner draw whose simulation fails has weight 0.
    """
    from scipy import stats

    mean, cov = np.asarray(mean, float), np.asarray(cov, float)
    belief = stats.multivariate_normal(mean, cov)
    precision = np.linalg.inv(cov)
    outer = belief.rvs(n_outer, random_state=rng).reshape(n_outer, -1)
    y0, sd0, g0 = curves(outer)
    jac = jacobian(outer)
    keep = _finite_rows(y0, sd0, jac, *(() if g0 is None else (g0,)))
    n_near = n_inner - int(round(DEFENSIVE * n_inner))
    values, ess, terms = [], [], []
    about = None if g0 is None else _target_before(curves, belief, n_before, rng)
    for i in np.flatnonzero(keep):
        z = rng.standard_normal(y0.shape[1])
        white = jac[i] / sd0[i][:, None]
        post = np.linalg.inv(precision + white.T @ white)
        centre = outer[i] + post @ (white.T @ z - precision @ (outer[i] - mean))
        near = stats.multivariate_normal(centre, PROPOSAL_INFLATION * post)
        thetas = np.vstack([near.rvs(n_near, random_state=rng).reshape(n_near, -1),
                            belief.rvs(n_inner - n_near,
                                       random_state=rng).reshape(-1, mean.size)])
        log_belief = belief.logpdf(thetas)
        log_q = np.logaddexp(np.log(n_near / n_inner) + near.logpdf(thetas),
                             np.log(1 - n_near / n_inner) + log_belief)
        y = y0[i] + sd0[i] * z
        ym, sdm, gm = curves(thetas)
        ok = _finite_rows(ym, sdm, *(() if gm is None else (gm,)))
        log_w = (stats.norm.logpdf(y, ym[ok], sdm[ok]).sum(axis=1) + log_belief[ok]
                 - log_q[ok])
        values.append(stats.norm.logpdf(y, y0[i], sd0[i]).sum()
                      - (logsumexp(log_w) - np.log(n_inner)))
        ess.append(_inner_ess(log_w))
        if about is not None:
            g = np.asarray(gm, float).reshape(len(thetas), -1)[ok]
            terms.append(0.5 * (about[0] - _weighted_logdet(log_w, g, about[2])))
    values = np.asarray(values)
    method = f"nested Monte Carlo, Laplace importance sampling (M = {n_inner})"
    target = None
    if about is not None:
        terms = np.asarray(terms)
        se = np.hypot(terms.std(ddof=1) / np.sqrt(terms.size), about[1])
        target = EIGEstimate(float(terms.mean()), float(se), method + ", target",
                             terms.size, float(np.median(ess)))
    return EIGEstimate(float(values.mean()), float(values.std(ddof=1) / np.sqrt(values.size)),
                       method, values.size, float(np.median(ess)), target)


def _finite_rows(*arrays) -> np.ndarray:
    return np.all([np.all(np.isfinite(np.asarray(a, float).reshape(len(a), -1)), axis=1)
                   for a in arrays], axis=0)


def _target_before(curves, belief, n_before, rng, bootstrap=200):
    """(log det of the target's covariance at n_before belief draws, its Bayesian
    bootstrap sd halved (the se it adds to every term), the variance floor)."""
    draws = belief.rvs(n_before, random_state=rng).reshape(n_before, -1)
    g = curves(draws)[2]
    g = np.asarray(g, float).reshape(n_before, -1)
    g = g[_finite_rows(g)]
    cov = np.atleast_2d(np.cov(g.T))
    weights = rng.dirichlet(np.ones(len(g)), size=bootstrap)
    spread = 0.5 * np.linalg.slogdet(weighted_cov(g, weights))[1].std(ddof=1)
    return float(np.linalg.slogdet(cov)[1]), float(spread), 1e-12 * np.diag(cov)


def linear_gaussian_eig(design: np.ndarray, noise_sd, cov: np.ndarray, target=None) -> float:
    """Closed-form EIG of y = A theta + e, e ~ N(0, diag(noise_sd^2)), theta ~ N(., cov).

    ``target`` as in :func:`laplace_eig` (None, indices, or a gradient vector). The
    reference of the tests: the mutual information of jointly Gaussian variables,
    ``1/2 log det(cov_y) / det(cov_y|theta)`` with ``cov_y = A cov A' + D``.
    """
    a = np.atleast_2d(np.asarray(design, float))
    noise = np.diag(np.broadcast_to(np.asarray(noise_sd, float) ** 2, (a.shape[0],)))
    cov_y = a @ cov @ a.T + noise
    if target is None:
        return 0.5 * (np.linalg.slogdet(cov_y)[1] - np.linalg.slogdet(noise)[1])
    # I(g; y) with g = B theta: 1/2 log det(cov_g) / det(cov_g - cov_gy cov_y^-1 cov_yg)
    b = (np.eye(cov.shape[0])[np.asarray(target)] if np.asarray(target).dtype.kind in "iu"
         else np.atleast_2d(np.asarray(target, float)))
    cov_g = b @ cov @ b.T
    cov_gy = b @ cov @ a.T
    cond = cov_g - cov_gy @ np.linalg.solve(cov_y, cov_gy.T)
    return 0.5 * (np.linalg.slogdet(cov_g)[1] - np.linalg.slogdet(cond)[1])
