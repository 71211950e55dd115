"""Candidate single-particle crushing programmes: n particles of one size on a machine
with a force limit, for the Weibull strength (m, sigma0 at d0) of
:mod:`bayesgran.inference.strength`.

Coordinates: u = ln m, v = ln sigma0 (the sampler's, both priors being log-normal).

Fisher information of one particle (:func:`particle_fisher`). With ``t = (sigma /
lambda)^m`` the cumulative hazard, ``lambda = sigma0 (d/d0)^(-3/m)``, t is Exp(1)
distributed, and a particle that would break above the limit c (``T = (c/lambda)^m``)
is recorded unbroken at c (right-censored). The scores of
:func:`bayesgran.strength.weibull.log_likelihood` (central differences in u and v,
so the likelihood is written once) are integrated over t on [0, T] against e^-t, by
Gauss-Legendre in ln t (the integrand is smooth there), plus the censored mass
``e^-T`` times the censored score's outer product. Without censoring, at d = d0 it is
``[[pi^2/6 + (1 - gamma)^2, -m (1 - gamma)], [-m (1 - gamma), m^2]]`` (Euler's gamma),
the textbook Weibull information in (ln m, ln scale): the test's reference.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..strength import weibull

__all__ = ["CrushingCandidate", "CrushingDesign", "particle_fisher", "candidate_fisher",
           "simulate_outcome", "outcome_log_likelihood", "strength_gradient"]

_NODES, _WEIGHTS = np.polynomial.legendre.leggauss(160)
_LOG_T_MIN = -40.0   # e^-40 of the mass lies below: nothing
_LOG_T_MAX = math.log(60.0)  # e^-60 lies above


@dataclass(frozen=True)
class CrushingCandidate:
    """``n`` particles of size ``size_mm`` (mm) crushed between platens up to
    ``force_limit_N`` (N; inf: no limit); ``cost_days`` optional."""

    name: str
    n: int
    size_mm: float
    force_limit_N: float = math.inf
    cost_days: float | None = None

    @property
    def kind(self) -> str:
        return "crushing"

    def describe(self) -> dict:
        """The candidate's columns of the design table."""
        return {"name": self.name, "kind": self.kind, "n": self.n, "size_mm": self.size_mm,
                "force_limit_N": self.force_limit_N}


def _scores(stress, broken, d, u, v, d0, h=1e-6):
    """Central-difference scores (d/du, d/dv) of the per-particle log-likelihood."""
    def ll(du, dv):
        return weibull.log_likelihood(stress, broken, d, np.exp(u + du), np.exp(v + dv), d0)

    return np.stack([(ll(h, 0.0) - ll(-h, 0.0)) / (2 * h),
                     (ll(0.0, h) - ll(0.0, -h)) / (2 * h)], axis=-1)


def particle_fisher(size_mm: float, force_limit_N: float, m, sigma0, d0: float) -> np.ndarray:
    """Expected Fisher information of one crushing test in (ln m, ln sigma0), (S, 2, 2)
    at the S parameter draws ``m``, ``sigma0`` (MPa); module docstring."""
    m = np.atleast_1d(np.asarray(m, float))[:, None]
    sigma0 = np.atleast_1d(np.asarray(sigma0, float))[:, None]
    u, v = np.log(m), np.log(sigma0)
    log_lam = v - 3.0 / m * math.log(size_mm / d0)
    limit = force_limit_N / size_mm ** 2
    log_T = m * (math.log(limit) - log_lam) if np.isfinite(limit) else np.full_like(m, np.inf)
    hi = np.minimum(log_T, _LOG_T_MAX)
    half = 0.5 * (hi - _LOG_T_MIN)
    log_t = _LOG_T_MIN + half * (_NODES[None] + 1.0)              # (S, K)
    t = np.exp(log_t)
    stress = np.exp(log_lam + log_t / m)
    s = _scores(stress, True, size_mm, u, v, d0)                  # (S, K, 2)
    w = (half * _WEIGHTS[None]) * t * np.exp(-t)                  # dt = t dln t
    info = np.einsum("sk,ski,skj->sij", w, s, s)
    if np.isfinite(limit):
        sc = _scores(np.full_like(m, limit), False, size_mm, u, v, d0)[:, 0]  # (S, 2)
        info += np.exp(-np.exp(log_T))[:, :, None] * sc[:, :, None] * sc[:, None, :]
    return info


def candidate_fisher(candidate: CrushingCandidate, m, sigma0, d0: float) -> np.ndarray:
    """Fisher information of a candidate's ``n`` independent particles, (S, 2, 2)."""
    return candidate.n * particle_fisher(candidate.size_mm, candidate.force_limit_N, m,
                                         sigma0, d0)


def simulate_outcome(candidate: CrushingCandidate, theta, d0: float, rng):
    """One outcome of the candidate at ``theta = (ln m, ln sigma0)``: (stress MPa, broken)."""
    m, sigma0 = np.exp(theta)
    scale = weibull.characteristic_strength(candidate.size_mm, sigma0, d0, m)
    strength = scale * rng.standard_exponential(candidate.n) ** (1.0 / m)
    limit = candidate.force_limit_N / candidate.size_mm ** 2
    broken = strength <= limit
    return np.where(broken, strength, limit), broken


def outcome_log_likelihood(candidate: CrushingCandidate, outcome, thetas, d0: float):
    """log p(outcome | theta) at each row of ``thetas`` (K, 2) in (ln m, ln sigma0)."""
    stress, broken = outcome
    m, sigma0 = np.exp(thetas[:, :1]), np.exp(thetas[:, 1:])
    return weibull.log_likelihood(stress[None], broken[None], candidate.size_mm, m, sigma0,
                                  d0).sum(axis=1)


def strength_gradient(size_mm: float, m, d0: float) -> np.ndarray:
    """Gradient in (ln m, ln sigma0) of ln sigma_n(size) = ln sigma0 - 3/m ln(size/d0),
    the characteristic strength of particles of ``size_mm`` (T2.46), (S, 2)."""
    m = np.atleast_1d(np.asarray(m, float))
    return np.stack([3.0 / m * math.log(size_mm / d0), np.ones_like(m)], axis=-1)


class CrushingDesign:
    """The design adapter of a Weibull scene (``WeibullKind.design_adapter``): crushing
    candidates, the characteristic strength at a size as prediction, beliefs in
    (ln m, ln sigma0)."""

    parameters = ("m", "sigma0")
    candidate_kinds = {"crushing": {"n", "size_mm", "force_limit_N"}}

    def __init__(self, scene, tests):
        self.scene, self.tests = scene, tests

    def parse_candidate(self, raw, name, cost, src, where) -> CrushingCandidate:
        from .plan import number

        return CrushingCandidate(
            name=name, n=number(raw.get("n"), src, f"{where}.n", integer=True),
            size_mm=number(raw.get("size_mm"), src, f"{where}.size_mm"),
            force_limit_N=number(raw.get("force_limit_N"), src, f"{where}.force_limit_N",
                                 default=math.inf),
            cost_days=cost)

    def parse_prediction(self, table, src, key) -> dict:
        """``{ name = "characteristic_strength", size_mm = D }``: ln sigma_n(D)."""
        from ..errors import SceneError
        from .plan import number

        if table.get("name") != "characteristic_strength" or set(table) != {"name",
                                                                             "size_mm"}:
            raise SceneError('a Weibull design predicts { name = "characteristic_strength", '
                             f"size_mm = ... }}, got {table!r}", src, key)
        return {"name": "characteristic_strength",
                "size_mm": number(table["size_mm"], src, f"{key}.size_mm")}

    def describe_prediction(self, prediction) -> str:
        return f"ln characteristic strength at {prediction['size_mm']:g} mm"

    def belief(self, n: int, rng, posterior=None):
        """The posterior's draws (thinned to n at random) or the scene's prior's."""
        from ..errors import SceneError
        from ..inference.priors import draw_prior
        from ..inference.strength import default_priors, reference_size
        from .plan import Belief

        spec = self.scene.kind_spec
        d0 = reference_size(self.tests, spec)
        if posterior is not None:
            post = posterior.posterior
            if "d0_mm" in post.attrs and not math.isclose(float(post.attrs["d0_mm"]), d0):
                raise SceneError(f"the result's d0 ({post.attrs['d0_mm']} mm) is not the "
                                 f"scene's ({d0} mm)", self.scene.path, "strength.d0_mm")
            both = np.column_stack([np.log(post[p].values.ravel()) for p in self.parameters])
            pick = rng.choice(len(both), size=min(n, len(both)), replace=False)
            return Belief(both[pick], {"d0_mm": d0})
        priors = {**default_priors(self.tests, spec.k_c, spec.xi), **dict(spec.priors)}
        for p in self.parameters:
            if priors[p]["dist"] != "LogNormal":
                raise SceneError("a design's belief is Gaussian in log parameters: give m "
                                 "and sigma0 LogNormal priors, or a posterior with --from",
                                 self.scene.path, f"priors.{p}")
        return Belief(np.column_stack([np.log(draw_prior(priors[p], rng, n))
                                       for p in self.parameters]), {"d0_mm": d0})

    def fisher(self, candidates, belief):
        m, sigma0 = np.exp(belief.draws[:, 0]), np.exp(belief.draws[:, 1])
        d0 = belief.extra["d0_mm"]
        every = np.ones(len(belief.draws), bool)
        return ({c.name: candidate_fisher(c, m, sigma0, d0) for c in candidates},
                {c.name: every for c in candidates})

    def prediction_gradient(self, prediction, belief):
        return strength_gradient(prediction["size_mm"], np.exp(belief.draws[:, 0]),
                                 belief.extra["d0_mm"])

    def prediction_values(self, prediction, belief):
        """ln sigma_n(size) (ln MPa) at each draw, (S,)."""
        m, sigma0 = np.exp(belief.draws[:, 0]), np.exp(belief.draws[:, 1])
        return np.log(weibull.characteristic_strength(prediction["size_mm"], sigma0,
                                                      belief.extra["d0_mm"], m))

    def nested(self, candidates, belief, n_outer, n_inner, rng, target=None):
        from .eig import nested_mc_eig

        d0 = belief.extra["d0_mm"]
        return {c.name: nested_mc_eig(
            belief.draws, lambda th, r, c=c: simulate_outcome(c, th, d0, r),
            lambda y, ths, c=c: outcome_log_likelihood(c, y, ths, d0), n_outer, n_inner, rng,
            target=target) for c in candidates}

    def facts(self, belief) -> dict:
        return {"d0_mm": belief.extra["d0_mm"]}
