"""Candidate tests of a PSD series with evolution laws: a new sample loaded to a load
(e.g. 1D compression to a vertical stress) and sieved, for the laws of
:mod:`bayesgran.inference.evolution` (``[evolution]`` PSD scenes).

Coordinates: the log of the free law parameters (``lambda_p_a``, ``kappa_p_r``, ...),
all of positive support (a law parameter with a Normal prior, e.g. ``power_br``'s c, is
refused). The sieve noise (``concentration``) is held at the belief's mean, as the noise
sds of the triaxial design are.

A candidate's outcome is the sieve analysis of the new curve: the units of mass
(``n = 1/resolution``) retained in each class of the scene's sieve set (or the
candidate's ``sieves_mm``) below dmax, Dirichlet-multinomial with ``alpha = c p(theta)``
and ``p`` the Tong model's class fractions at the laws' lambda_p and kappa_p at the
candidate's load, with the scene's class floor, as in the calibration's likelihood
(:mod:`bayesgran.inference.sieve`). Its Fisher information in log parameters z is exact
for the Dirichlet-multinomial:

    I(z) = c^2 J' diag(d) J,   d_k = psi1(alpha_k) - E[psi1(x_k + alpha_k)],

``J = dp/dz`` (central differences), x_k the units in class k, whose marginal is
beta-binomial(n, alpha_k, c - alpha_k), so the expectation is a finite sum. (The terms
in ``sum alpha = c`` drop out because the columns of J sum to 0.) For large
``c p_k`` this is the familiar ``n (1 + c)/(n + c) J' diag(1/p) J``; for the small
classes of a fine tail it is larger. The reference is nested Monte Carlo
(:func:`~bayesgran.design.eig.nested_mc_eig`) with the exact Dirichlet-multinomial
likelihood.

Predictions: ``{ name = "lambda_p", load = L }`` (or kappa_p), the law's value at load L
in the law's units (e.g. lambda_p after 1D compression to 50 MPa).

A draw whose lambda_p or kappa_p law leaves its support (<= 0, e.g. ``linear_br`` at a
large Br*) at a candidate's load is a failed draw of that candidate (``failed_draws``):
the calibration with that curve gives it zero density (``law_support``), so neither
estimator counts it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import special, stats

from ..errors import SceneError

__all__ = ["CompressionCandidate", "EvolutionDesign", "dm_fisher", "dm_log_pmf"]

_POSITIVE = {"LogNormal", "Gamma", "Beta", "HalfNormal"}
_STEP = 1e-6   # central-difference step in log parameters


@dataclass(frozen=True)
class CompressionCandidate:
    """A new sample loaded to ``load`` (the law's units) and sieved on ``sieves_mm``."""

    name: str
    load: float
    sieves_mm: tuple[float, ...]
    cost_days: float | None = None

    @property
    def kind(self) -> str:
        return "compression"

    def describe(self) -> dict:
        return {"name": self.name, "kind": self.kind, "load": self.load,
                "sieves": len(self.sieves_mm)}


def dm_log_pmf(counts, alpha) -> np.ndarray:
    """Dirichlet-multinomial log pmf of ``counts`` (..., K) under ``alpha`` (..., K)."""
    counts, alpha = np.asarray(counts, float), np.asarray(alpha, float)
    n, a = counts.sum(axis=-1), alpha.sum(axis=-1)
    return (special.gammaln(n + 1) - special.gammaln(counts + 1).sum(axis=-1)
            + special.gammaln(a) - special.gammaln(n + a)
            + (special.gammaln(counts + alpha) - special.gammaln(alpha)).sum(axis=-1))


def dm_fisher(jac, p, concentration: float, n_units: int) -> np.ndarray:
    """Exact Dirichlet-multinomial Fisher information (module docstring).

    Parameters
    ----------
    jac : array (S, K, q)
        dp/dz of the class fractions at S parameter values.
    p : array (S, K)
        The class fractions (summing to 1).
    concentration : float
        c, the Dirichlet-multinomial concentration (alpha = c p).
    n_units : int
        n, the units of mass dealt out (1/resolution).
    """
    alpha = concentration * np.asarray(p, float)
    x = np.arange(n_units + 1.0)
    # beta-binomial marginal of each class, summed over its n + 1 values
    pmf = stats.betabinom.pmf(x, n_units, alpha[..., None], concentration - alpha[..., None])
    d = special.polygamma(1, alpha) - np.sum(pmf * special.polygamma(1, x + alpha[..., None]),
                                             axis=-1)
    return concentration ** 2 * np.einsum("ski,sk,skj->sij", jac, d, jac)


class EvolutionDesign:
    """The design adapter of a PSD scene with ``[evolution]`` (``PsdKind.design_adapter``):
    compression candidates, a law's value at a load as prediction."""

    candidate_kinds = {"compression": {"load", "sieves_mm"}}

    def __init__(self, scene, curves):
        from ..inference.evolution import law_priors, series_loads
        from ..inference.sieve import sieve_arrays

        evo, spec, src = scene.evolution, scene.spec, str(scene.path)
        self.scene, self.evo, self.spec = scene, evo, spec
        if spec.likelihood != "dirichlet_multinomial" or spec.model != "tong":
            raise SceneError("bayesgran design plans Tong-model series with the "
                             "Dirichlet-multinomial sieve likelihood", src, "likelihood.kind")
        if evo.group is not None:
            raise SceneError("bayesgran design plans one series (no [evolution] group): a "
                             "candidate would need its group's law parameters", src,
                             "evolution.group")
        missing = [t for t in ("lambda_p", "kappa_p") if evo.laws.get(t) is None]
        if missing:
            raise SceneError(f"bayesgran design needs a law for {missing}: a new curve's "
                             "parameter without a law is unknown", src, "evolution")
        loads = series_loads(curves, evo, str(scene.data_path))
        self.laws, self.priors = {}, {}
        for target in ("lambda_p", "kappa_p"):
            law_spec = evo.laws[target]
            if law_spec.lambda_initial_from_rd:
                raise SceneError("bayesgran design does not plan lambda_initial from RD "
                                 "(a candidate's initial grading is not given)", src,
                                 f"evolution.{target}.lambda_initial_from_rd")
            law, fixed, priors = law_priors(law_spec, loads, src, target)
            self.laws[target] = (law, fixed, tuple(priors))
            for name, prior in priors.items():
                if prior["dist"] not in _POSITIVE:
                    raise SceneError(f"a design's belief is Gaussian in log parameters: "
                                     f"{target}_{name} needs a prior of positive support "
                                     f"({sorted(_POSITIVE)}), got {prior['dist']}", src,
                                     f"evolution.{target}.priors.{name}")
                self.priors[f"{target}_{name}"] = prior
        self.parameters = tuple(self.priors)
        arr = sieve_arrays(curves, spec.dmax_mm, spec.resolution, str(scene.data_path))
        if not np.allclose(arr.dmax, arr.dmax[0]):
            raise SceneError(f"the series' curves have different dmax "
                             f"{sorted(set(arr.dmax.tolist()))} mm: give [model] dmax_mm",
                             src, "model.dmax_mm")
        self.dmax_mm, self.sieves_mm = float(arr.dmax[0]), tuple(arr.sieve_mm.tolist())
        self.n_units = int(round(1.0 / spec.resolution))

    # --- the candidates file ------------------------------------------------------------
    def parse_candidate(self, raw, name, cost, src, where) -> CompressionCandidate:
        from .plan import number

        sieves = raw.get("sieves_mm", list(self.sieves_mm))
        if not (isinstance(sieves, list) and sieves):
            raise SceneError(f"must be a list of sieve sizes (mm), got {sieves!r}", src,
                             f"{where}.sieves_mm")
        sieves = [number(s, src, f"{where}.sieves_mm") for s in sieves]
        if np.any(np.diff(sieves) <= 0) or sieves[-1] >= self.dmax_mm:
            raise SceneError(f"must increase and stay below dmax = {self.dmax_mm:g} mm, got "
                             f"{sieves}", src, f"{where}.sieves_mm")
        return CompressionCandidate(name, number(raw.get("load"), src, f"{where}.load"),
                                    tuple(sieves), cost)

    def parse_prediction(self, table, src, key) -> dict:
        """``{ name = "lambda_p" or "kappa_p", load = L }``: the law's value at load L."""
        from .plan import number

        if table.get("name") not in ("lambda_p", "kappa_p") or set(table) != {"name", "load"}:
            raise SceneError('a series design predicts { name = "lambda_p" or "kappa_p", '
                             f"load = ... }} (the law's units), got {table!r}", src, key)
        return {"name": table["name"], "load": number(table["load"], src, f"{key}.load")}

    def describe_prediction(self, p) -> str:
        units = f" {self.evo.units}" if self.evo.units else f" of {self.evo.covariate}"
        return f"{p['name']} from its law at {p['load']:g}{units}"

    # --- the belief -----------------------------------------------------------------------
    def belief(self, n: int, rng, posterior=None):
        """Log draws of the law parameters (the posterior's thinned to n, or the prior's)
        and the concentration at the belief's mean."""
        from ..inference.priors import default_priors, draw_prior
        from .plan import Belief

        if posterior is not None:
            post = posterior.posterior
            missing = [p for p in (*self.parameters, "concentration") if p not in post]
            if missing:
                raise SceneError(f"the result has no posterior of {missing}: is it a result "
                                 "of this scene?", self.scene.path, "evolution")
            values = np.column_stack([post[p].values.ravel() for p in self.parameters])
            pick = rng.choice(len(values), size=min(n, len(values)), replace=False)
            return Belief(np.log(values[pick]),
                          {"concentration": float(post["concentration"].mean())})
        conc = {**default_priors("tong", self.dmax_mm), **self.spec.priors}["concentration"]
        draws = np.column_stack([np.log(draw_prior(self.priors[p], rng, n))
                                 for p in self.parameters])
        return Belief(draws, {"concentration": float(np.mean(draw_prior(conc, rng, 4000)))})

    def facts(self, belief) -> dict:
        return {"concentration_at": belief.extra["concentration"], "dmax_mm": self.dmax_mm,
                "resolution": self.spec.resolution}

    # --- the model ------------------------------------------------------------------------
    def law_value(self, target: str, load: float, z) -> np.ndarray:
        """``target``'s law at ``load`` for log parameters z (S, q)."""
        law, fixed, free = self.laws[target]
        values = np.exp(np.atleast_2d(z))
        params = {**fixed, **{name: values[:, self.parameters.index(f"{target}_{name}")]
                              for name in free}}
        if "ultimate_ratio" in free:
            params["lambda_ultimate"] = params["lambda_initial"] * params["ultimate_ratio"]
        return law(np.float64(load), params)

    def in_support(self, cand: CompressionCandidate, z) -> np.ndarray:
        """(S,) True where both laws are finite and positive at the candidate's load."""
        values = [self.law_value(t, cand.load, z) for t in ("lambda_p", "kappa_p")]
        return np.logical_and.reduce([np.isfinite(v) & (v > 0) for v in values])

    def class_probs(self, cand: CompressionCandidate, z) -> np.ndarray:
        """Class fractions (S, K + 1) of the candidate's sieve analysis (pan first); a draw
        outside the laws' support (:meth:`in_support`) gets a placeholder 1e-12 in place
        of its law value, so its fractions stay finite."""
        from ..inference.sieve import class_probabilities
        from ..psd.models import get_model

        theta = {t: np.maximum(self.law_value(t, cand.load, z), 1e-12)[:, None]
                 for t in ("lambda_p", "kappa_p")}
        return class_probabilities(get_model("tong"), theta, np.array(cand.sieves_mm),
                                   self.dmax_mm, self.spec.floor)

    def _jacobian(self, fn, z) -> np.ndarray:
        """Central differences of ``fn(z) -> (S, ...)`` in each log parameter, (S, ..., q)."""
        steps = _STEP * np.eye(z.shape[1])
        return np.stack([(fn(z + h) - fn(z - h)) / (2 * _STEP) for h in steps], axis=-1)

    def fisher(self, cands, belief):
        z = belief.draws
        conc = belief.extra["concentration"]
        out, ok = {}, {}
        for c in cands:
            p = self.class_probs(c, z)
            jac = self._jacobian(lambda v, c=c: self.class_probs(c, v), z)
            info = dm_fisher(jac, p, conc, self.n_units)
            ok[c.name] = self.in_support(c, z) & np.all(np.isfinite(info), axis=(1, 2))
            out[c.name] = np.where(ok[c.name][:, None, None], info, 0.0)
        return out, ok

    def prediction_gradient(self, prediction, belief):
        """d (law value) / d z at each draw, (S, q)."""
        return self._jacobian(lambda v: self.law_value(prediction["name"], prediction["load"],
                                                       v), belief.draws)

    def prediction_values(self, prediction, belief):
        """The predicted law value at each draw, (S,)."""
        return self.law_value(prediction["name"], prediction["load"], belief.draws)

    def nested(self, cands, belief, n_outer, n_inner, rng, target=None):
        from .eig import nested_mc_eig

        conc = belief.extra["concentration"]

        def simulate(c, z, r):
            alpha = conc * self.class_probs(c, z[None])[0]
            return r.multinomial(self.n_units, r.dirichlet(alpha))

        out = {}
        for c in cands:
            good = self.in_support(c, belief.draws)
            out[c.name] = nested_mc_eig(
                belief.draws[good], lambda z, r, c=c: simulate(c, z, r),
                lambda y, zs, c=c: dm_log_pmf(y, conc * self.class_probs(c, zs)),
                n_outer, n_inner, rng, target=None if target is None else np.asarray(target)[good])
        return out
