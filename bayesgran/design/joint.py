"""Candidate tests of a joint triaxial + PSD programme (scene kind ``joint_triaxial_psd``,
:mod:`bayesgran.inference.joint`): the triaxial candidates of
:mod:`~bayesgran.design.triaxial`, where a drained or undrained test may be followed by a
sieve analysis of its sample (``sieve = true``).

Coordinates: the log of the scene's free constitutive parameters and of lambda_pi (the
lambda_p of the initial grading). A sieve analysis after a test measures
``lambda_pc = lambda_pi - B_lambda,end (lambda_pi - lambda_pu)``, B_lambda,end simulated
with its Jacobian (the third channel of the simulation), and the new curve's own kappa_p,
which the model gives a prior of its own (``priors.kappa_p``, LogNormal; a nuisance).
The outcome is the units retained on the sieves of the scene's PSD file, Dirichlet-
multinomial at the belief's mean concentration, with the scene's class floor.

Laplace: the exact Dirichlet-multinomial information in (ln lambda_pc, ln kappa_p)
(:func:`~bayesgran.design.evolution.dm_fisher`) at the draw's lambda_pc and a kappa_p
drawn from its prior for that draw; kappa_p is marginalised by the Schur complement
with its prior precision, ``I_ll - I_lk^2 / (I_kk + 1/sigma_k^2)``, and the information
about ln lambda_pc is carried to the parameters by ``g = d ln lambda_pc / dz``. The test's
own information (q, eps_v or u) adds to it (independent noise).

Nested Monte Carlo: an outcome is the test's curves plus Gaussian noise and the sieve
units drawn at the outer draw's lambda_pc and prior kappa_p; ``p(outcome | theta)``
integrates kappa_p over its prior by Gauss-Hermite quadrature, so both estimators are
about the parameters, not the nuisance. One simulation per belief draw is reused.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from scipy.special import logsumexp

from ..errors import SceneError
from .triaxial import TriaxialCandidate, TriaxialDesign

__all__ = ["JointDesign", "SievedCandidate"]

_NODES = 16
"""Gauss-Hermite nodes of the kappa_p integral of the nested likelihood."""


@dataclass(frozen=True)
class SievedCandidate(TriaxialCandidate):
    """A triaxial candidate whose sample is sieved after the test (``sieve``)."""

    sieve: bool = False

    def describe(self) -> dict:
        return {**super().describe(), "sieve": self.sieve}


def _lognormal(prior, what, src, key):
    if prior.get("dist") != "LogNormal":
        raise SceneError(f"a design marginalises {what} over a LogNormal prior, got "
                         f"{prior.get('dist')!r}", src, key)
    return float(prior["mu"]), float(prior["sigma"])


class JointDesign(TriaxialDesign):
    """The design adapter of a joint scene (``JointKind.design_adapter``)."""

    candidate_kinds = {k: v | {"sieve"} if k in ("drained", "undrained") else v
                       for k, v in TriaxialDesign.candidate_kinds.items()
                       if k != "oedometer"}      # a joint scene has no oedometer block
    b_lambda = True

    def __init__(self, scene, data):
        from ..inference.priors import default_priors
        from ..inference.sieve import sieve_arrays
        from ..kinds.triaxial import _psd_block

        super().__init__(scene, data)
        self.psd = _psd_block(scene)
        cal = self.psd.calibration_spec()
        arr = sieve_arrays(data[2], cal.dmax_mm, cal.resolution, str(scene.psd_path))
        self.dmax_mm, self.sieves_mm = float(arr.dmax.max()), arr.sieve_mm
        self.floor, self.n_units = cal.floor, int(round(1.0 / cal.resolution))
        priors = {**default_priors("tong", 1.0), **{
            ("lambda_p" if k == "lambda_pi" else k): v for k, v in self.psd.priors.items()}}
        src = str(scene.path)
        self.kappa_prior = _lognormal(priors["kappa_p"], "a new curve's kappa_p", src,
                                      "priors.kappa_p")
        self.lambda_pi_prior = priors["lambda_p"]
        self.concentration_prior = priors["concentration"]
        self.parameters = (*self.constitutive, "lambda_pi")

    # --- the candidates file ------------------------------------------------------------
    def parse_candidate(self, raw, name, cost, src, where):
        cand = super().parse_candidate(raw, name, cost, src, where)
        sieve = raw.get("sieve", False)
        if not isinstance(sieve, bool):
            raise SceneError(f"must be true or false, got {sieve!r}", src, f"{where}.sieve")
        return SievedCandidate(**{f: getattr(cand, f) for f in cand.__dataclass_fields__},
                               sieve=sieve)

    # --- the belief -----------------------------------------------------------------------
    def _triaxial(self, belief):
        """The belief of the constitutive parameters alone (lambda_pi dropped)."""
        return replace(belief, draws=belief.draws[:, :-1])

    def belief(self, n: int, rng, posterior=None):
        """The triaxial belief with ln lambda_pi added, and the mean concentration."""
        from ..inference.priors import draw_prior

        tri = super().belief(n, rng, posterior)
        if posterior is not None:
            post = posterior.posterior
            if "lambda_pi" not in post:
                raise SceneError("the result has no posterior of lambda_pi: is it a result "
                                 "of this joint scene?", self.scene.path, "scene.kind")
            # the posterior's draws super().belief picked, with their lambda_pi
            lambda_pi = np.log(post["lambda_pi"].values.ravel()[tri.extra["rows"]])
            draws = np.column_stack([tri.draws, lambda_pi])
            conc = float(post["concentration"].mean())
        else:
            draws = np.column_stack([tri.draws, np.log(draw_prior(self.lambda_pi_prior, rng,
                                                                  len(tri.draws)))])
            conc = float(np.mean(draw_prior(self.concentration_prior, rng, 4000)))
        return replace(tri, draws=draws, extra={**tri.extra, "concentration": conc})

    def facts(self, belief) -> dict:
        return {**super().facts(belief), "concentration_at": belief.extra["concentration"],
                "sieves_mm": self.sieves_mm.tolist(), "kappa_p_prior": self.kappa_prior}

    # --- the sieve analysis -----------------------------------------------------------------
    def lambda_pc(self, b_end, lambda_pi):
        """lambda_p after a test (T8.11) from its B_lambda,end."""
        return lambda_pi - b_end * (lambda_pi - self.psd.lambda_pu)

    def _class_probs(self, lam, kappa):
        from ..inference.sieve import class_probabilities
        from ..psd.models import get_model

        theta = {"lambda_p": np.asarray(lam, float)[..., None],
                 "kappa_p": np.asarray(kappa, float)[..., None]}
        with np.errstate(over="ignore"):  # exp(log t) of a far tail: P = 0 or 1, exact
            return class_probabilities(get_model("tong"), theta, self.sieves_mm,
                                       self.dmax_mm, self.floor)

    def _kappa_draws(self, n):
        """One kappa_p per belief draw from its prior (fixed stream: the ranking is
        reproducible)."""
        mu, sigma = self.kappa_prior
        return np.exp(mu + sigma * np.random.default_rng(0).standard_normal(n))

    def _sieve_fisher(self, lam, d_lam, conc):
        """Information about z of a sieve analysis at lambda_pc ``lam`` (S,) with
        d lambda_pc / dz ``d_lam`` (S, q), kappa_p marginalised (module docstring)."""
        from .evolution import dm_fisher

        kappa = self._kappa_draws(lam.size)
        h = 1e-6
        jac = np.stack([(self._class_probs(lam * np.exp(h), kappa)
                         - self._class_probs(lam * np.exp(-h), kappa)) / (2 * h),
                        (self._class_probs(lam, kappa * np.exp(h))
                         - self._class_probs(lam, kappa * np.exp(-h))) / (2 * h)], axis=-1)
        info = dm_fisher(jac, self._class_probs(lam, kappa), conc, self.n_units)
        marginal = info[:, 0, 0] - info[:, 0, 1] ** 2 / (info[:, 1, 1]
                                                         + self.kappa_prior[1] ** -2)
        g = d_lam / lam[:, None]
        return marginal[:, None, None] * g[:, :, None] * g[:, None, :]

    def _breakage(self, shear, belief):
        """lambda_pc (S, tests) after each shear candidate and its gradient (S, tests, q)
        in z, from the simulations of :meth:`shear_fisher`, with their Fisher
        information and success."""
        tri = self._triaxial(belief)
        info, good, end, d_end = self.shear_fisher(shear, tri)
        lambda_pi = np.exp(belief.draws[:, -1])[:, None]
        b, d_b = end[:, 2], d_end[:, 2]                        # (S, T), (S, T, p)
        lam = self.lambda_pc(b, lambda_pi)
        d_lam = np.concatenate([-(lambda_pi - self.psd.lambda_pu)[..., None] * d_b,
                                (lambda_pi * (1.0 - b))[..., None]], axis=-1)
        return info, good & (lam > 0), lam, d_lam

    def fisher(self, cands, belief):
        """Each candidate's information (S, q, q) in z: the triaxial information (zero for
        lambda_pi) plus, for a sieved test, its sieve analysis'."""
        tri_cands = [c for c in cands if not getattr(c, "sieve", False)]
        out, ok = super().fisher(tri_cands, self._triaxial(belief)) if tri_cands else ({}, {})
        out = {k: np.pad(v, ((0, 0), (0, 1), (0, 1))) for k, v in out.items()}
        sieved = [c for c in cands if getattr(c, "sieve", False)]
        if sieved:
            info, good, lam, d_lam = self._breakage(sieved, belief)
            for t, c in enumerate(sieved):
                sieve = self._sieve_fisher(np.where(good[:, t], lam[:, t], 1.0), d_lam[:, t],
                                           belief.extra["concentration"])
                total = np.pad(info[:, t], ((0, 0), (0, 1), (0, 1))) + sieve
                out[c.name] = np.where(good[:, t, None, None], total, 0.0)
                ok[c.name] = good[:, t]
        return out, ok

    # --- predictions ------------------------------------------------------------------------
    def parse_prediction(self, table, src, key) -> dict:
        """The triaxial predictions, or ``{ name = "lambda_p", kind, p0_kPa, e_init,
        axial_strain }``: lambda_p of the sample after that test."""
        if table.get("name") not in ("q", "lambda_p"):
            raise SceneError('a joint design predicts { name = "q" or "lambda_p", kind = '
                             '"drained" or "undrained", p0_kPa, e_init, axial_strain }, got '
                             f"{table!r}", src, key)
        return {**super().parse_prediction({**table, "name": "q"}, src, key),
                "name": table["name"]}

    def describe_prediction(self, p) -> str:
        if p["name"] != "lambda_p":
            return super().describe_prediction(p)
        return (f"lambda_p after a {p['kind']} test at p0 = {p['p0_kPa']:g} kPa, e_init = "
                f"{p['e_init']:g}, to {100 * p['axial_strain']:g} % axial strain")

    def prediction_gradient(self, prediction, belief):
        if prediction["name"] != "lambda_p":
            grads = super().prediction_gradient(prediction, self._triaxial(belief))
            return np.pad(grads, ((0, 0), (0, 1)))
        _, good, _, d_lam = self._after_probe(prediction, belief)
        return np.where(good[:, :1], d_lam[:, 0], np.nan)

    def prediction_values(self, prediction, belief):
        if prediction["name"] != "lambda_p":
            return super().prediction_values(prediction, self._triaxial(belief))
        _, good, lam, _ = self._after_probe(prediction, belief)
        return np.where(good[:, 0], lam[:, 0], np.nan)

    def _after_probe(self, prediction, belief):
        """:meth:`_breakage` of the prediction's test, simulated once per belief."""
        return self._once(("lambda_p", tuple(sorted(prediction.items())),
                           belief.draws.tobytes()),
                          lambda: self._breakage([self._probe(prediction)], belief))

    # --- nested Monte Carlo -----------------------------------------------------------------
    def _sieve_log_likelihood(self, counts, lam, conc):
        """log p(counts | lambda_pc) (K,) with kappa_p integrated over its prior."""
        from .evolution import dm_log_pmf

        mu, sigma = self.kappa_prior
        nodes, weights = np.polynomial.hermite_e.hermegauss(_NODES)
        kappa = np.exp(mu + sigma * nodes)                                  # (Q,)
        probs = self._class_probs(lam[:, None], kappa[None, :])             # (K, Q, C)
        ll = dm_log_pmf(counts, conc * probs)
        return logsumexp(ll + np.log(weights / weights.sum()), axis=1)

    def nested(self, cands, belief, n_outer, n_inner, rng, target=None):
        """Nested Monte Carlo of each candidate; a sieved test's outcome adds the sieve
        units (module docstring)."""
        from .eig import nested_mc_eig

        tri_cands = [c for c in cands if not getattr(c, "sieve", False)]
        out = (super().nested(tri_cands, self._triaxial(belief), n_outer, n_inner, rng,
                              target) if tri_cands else {})
        sieved = [c for c in cands if getattr(c, "sieve", False)]
        if not sieved:
            return out
        tri = self._triaxial(belief)
        prog, fwd = self._simulator(sieved, False)
        noise, conc = tri.extra["noise"], belief.extra["concentration"]
        lambda_pi = np.exp(belief.draws[:, -1])
        last = prog.mask.sum(axis=1) - 1
        runs = [tuple(np.asarray(a) for a in fwd(x)) for x in np.exp(tri.draws)]
        for t, c in enumerate(sieved):
            sel = prog.mask[t]
            mean = np.stack([y[:2, t][:, sel].ravel() for y, _ in runs])
            sd = np.stack([self._sd(y[:2], prog, noise)[:, t][:, sel].ravel() for y, _ in runs])
            lam = self.lambda_pc(np.array([y[2, t, last[t]] for y, _ in runs]), lambda_pi)
            good = (np.array([st[t] == 0 for _, st in runs]) & np.all(np.isfinite(mean), 1)
                    & (lam > 0))
            mean, sd, lam = mean[good], sd[good], lam[good]
            kappa = self._kappa_draws(len(lam))

            def simulate(row, r, mean=mean, sd=sd, lam=lam, kappa=kappa):
                i = int(row[0])
                alpha = conc * self._class_probs(lam[i], kappa[i])
                return (mean[i] + sd[i] * r.standard_normal(mean.shape[1]),
                        r.multinomial(self.n_units, r.dirichlet(alpha)))

            def log_likelihood(y, rows, mean=mean, sd=sd, lam=lam):
                i = rows[:, 0].astype(int)
                z = (y[0] - mean[i]) / sd[i]
                gauss = -0.5 * np.sum(z * z, axis=1) - np.sum(np.log(sd[i]), axis=1)
                return gauss + self._sieve_log_likelihood(y[1], lam[i], conc)

            out[c.name] = nested_mc_eig(
                np.arange(len(lam), dtype=float)[:, None], simulate, log_likelihood, n_outer,
                n_inner, rng, target=None if target is None else np.asarray(target)[good])
        return out
