"""Candidate tests of a constitutive programme: drained and undrained triaxial tests at a
p0 and e_init, isotropic compression to a stress, oedometer (1D, K0) compression to a
vertical stress, for the ch. 8 model of :mod:`bayesgran.inference.triaxial`.

Coordinates: the log of the scene's free parameters (all positive), as in
:func:`~bayesgran.inference.triaxial.identification`.

Fisher information at a belief draw x: the candidate programme is simulated with its
Jacobian (:func:`~bayesgran.inference.triaxial.simulator.make_simulator`, forward mode),
and a test's information is ``sum J' J / sd^2`` over its points and channels (q, and
eps_v or u), ``J = dy/d ln x``, with the scene's noise model: sd = sigma_channel times
the test's largest |model value| (:func:`~bayesgran.inference.triaxial.model.channel_scales`;
its dependence on x is left out, as in ``identification``). An isotropic test's points
lie on the ICL in closed form, sd ``sigma_e``; so do an oedometer test's points after the
first (its anchor), on the ICL in the K0 mean stress
(:func:`~bayesgran.constitutive.model.oedometer_void_ratio`, K0 of
:func:`~bayesgran.inference.triaxial.model.oedometer_k0`). The anchor's void ratio is
held, for every draw, at its value on the ICL of e_init at the belief's mean: in a
calibration it is observed, the same for every parameter value, so both estimators keep
the calibration's likelihood. A draw at which the anchor lies on or above the LCL (a
calibration's ``oedometer_above_lcl``) counts as a failed simulation. The noise sds are
held at the belief's means (the posterior's, or the prior's), in both estimators: the
EIG is about the model's parameters given the noise level. With ``"ar1"`` residuals the
Jacobian is whitened by the AR(1) conditionals at the belief's mean correlation lengths.

Nested Monte Carlo reuses one forward simulation of every candidate at each belief
draw: an outcome is a draw's curves plus Gaussian noise, and p(outcome | theta_m) is
Gaussian about draw m's curves (:func:`~bayesgran.design.eig.nested_mc_eig_gaussian`).
A draw whose simulation of a candidate fails is left out of that candidate's averages.
Where a candidate teaches much, that reuse leaves a few inner draws near an outcome's
posterior; :meth:`TriaxialDesign.laplace_is` is the reference there
(:func:`~bayesgran.design.eig.laplace_is_eig`: the belief taken Gaussian, every inner
draw simulated, n_outer x n_inner simulations a candidate).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import SceneError

__all__ = ["COMPRESSION_KINDS", "TriaxialCandidate", "TriaxialDesign",
           "candidate_programme", "iso_pressures"]

ISO_P_MIN_KPA = 50.0
"""The first pressure of a candidate isotropic test, and the first vertical stress of a
candidate oedometer test (kPa); its points are log-spaced from there to its largest."""

COMPRESSION_KINDS = ("isotropic", "oedometer")
"""The candidate kinds without shear (no axial strain; outcome the void ratio)."""


@dataclass(frozen=True)
class TriaxialCandidate:
    """A candidate test: ``kind`` drained or undrained (shear to ``axial_strain`` at
    ``points`` equal steps after consolidation to ``p0_kPa``), isotropic (``points``
    pressures from :data:`ISO_P_MIN_KPA` to ``p0_kPa``) or oedometer (``points``
    vertical stresses from :data:`ISO_P_MIN_KPA` to ``p0_kPa``, the candidates file's
    ``sigma_v_kPa``); ``e_init`` the void ratio at p = 0. Stresses in kPa."""

    name: str
    kind: str
    p0_kPa: float
    e_init: float
    axial_strain: float = 0.25
    points: int = 25
    cost_days: float | None = None

    def describe(self) -> dict:
        stress = "sigma_v_kPa" if self.kind == "oedometer" else "p0_kPa"
        return {"name": self.name, "kind": self.kind, stress: self.p0_kPa,
                "e_init": self.e_init,
                "axial_strain": (None if self.kind in COMPRESSION_KINDS
                                 else self.axial_strain),
                "points": self.points}


def candidate_programme(cands):
    """The :class:`~bayesgran.inference.triaxial.programme.Programme` of the triaxial
    candidates (the curves' observed values are zeros: only the layout is used)."""
    from ..inference.triaxial.programme import Programme

    width = max(c.points for c in cands)
    e1 = np.array([np.pad(np.linspace(c.axial_strain / c.points, c.axial_strain, c.points),
                          (0, width - c.points), mode="edge") for c in cands])
    mask = np.array([np.arange(width) < c.points for c in cands])
    zeros = np.zeros((len(cands), width))
    return Programme(names=tuple(c.name for c in cands),
                     p0=np.array([c.p0_kPa for c in cands]),
                     e_init=np.array([c.e_init for c in cands]),
                     e_shear=np.full(len(cands), np.nan),
                     drained=np.array([c.kind == "drained" for c in cands]),
                     axial_strain=np.array([c.axial_strain for c in cands]), e1=e1,
                     mask=mask, q=zeros, second=zeros)


def iso_pressures(c: TriaxialCandidate) -> np.ndarray:
    """The pressures of an isotropic candidate, or the vertical stresses of an oedometer
    one (kPa)."""
    return np.geomspace(ISO_P_MIN_KPA, c.p0_kPa, c.points)


def _check_oedometer(c: TriaxialCandidate, src, where) -> None:
    """SceneError unless an oedometer candidate loads past its anchor (the first point)."""
    if c.p0_kPa <= ISO_P_MIN_KPA:
        raise SceneError(f"must exceed the first vertical stress, {ISO_P_MIN_KPA:g} kPa, "
                         f"got {c.p0_kPa:g}", src, f"{where}.sigma_v_kPa")
    if c.points < 2:
        raise SceneError("an oedometer candidate needs at least 2 points (the first is its "
                         f"anchor), got {c.points}", src, f"{where}.points")


class TriaxialDesign:
    """The design adapter of a triaxial scene (``TriaxialKind.design_adapter``)."""

    candidate_kinds = {"drained": {"p0_kPa", "e_init", "axial_strain", "points"},
                       "undrained": {"p0_kPa", "e_init", "axial_strain", "points"},
                       "isotropic": {"p0_kPa", "e_init", "points"},
                       "oedometer": {"sigma_v_kPa", "e_init", "points"}}
    b_lambda = False
    """Simulate B_lambda as a third channel (the joint adapter's sieve analyses)."""

    def __init__(self, scene, data):
        from ..kinds.triaxial import triaxial_spec

        self.scene, self.data = scene, data
        self.spec = triaxial_spec(scene)
        self.parameters = self.constitutive = tuple(self.spec.free_in_order)
        self._compiled, self._last = {}, (None, None)

    # --- the candidates file ------------------------------------------------------------
    def parse_candidate(self, raw, name, cost, src, where) -> TriaxialCandidate:
        from .plan import number

        kind = raw["kind"]
        shear = kind not in COMPRESSION_KINDS
        stress = "sigma_v_kPa" if kind == "oedometer" else "p0_kPa"
        cand = TriaxialCandidate(
            name=name, kind=kind,
            p0_kPa=number(raw.get(stress), src, f"{where}.{stress}"),
            e_init=number(raw.get("e_init"), src, f"{where}.e_init"),
            axial_strain=(number(raw.get("axial_strain"), src, f"{where}.axial_strain",
                                 default=0.25) if shear else 0.25),
            points=number(raw.get("points"), src, f"{where}.points", integer=True,
                          default=25 if shear else 15),
            cost_days=cost)
        if kind == "oedometer":
            _check_oedometer(cand, src, where)
        return cand

    def parse_prediction(self, table, src, key) -> dict:
        """``{ name = "q", kind = "drained", p0_kPa, e_init, axial_strain }``: the
        deviator stress (kPa) of that test at that axial strain."""
        from .plan import number

        if table.get("name") != "q" or table.get("kind") not in ("drained", "undrained") \
                or set(table) != {"name", "kind", "p0_kPa", "e_init", "axial_strain"}:
            raise SceneError('a triaxial design predicts { name = "q", kind = "drained" or '
                             '"undrained", p0_kPa, e_init, axial_strain }, got '
                             f"{table!r}", src, key)
        return {"name": "q", "kind": table["kind"],
                **{k: number(table[k], src, f"{key}.{k}")
                   for k in ("p0_kPa", "e_init", "axial_strain")}}

    def describe_prediction(self, p) -> str:
        return (f"q at {100 * p['axial_strain']:g} % axial strain, {p['kind']} test at "
                f"p0 = {p['p0_kPa']:g} kPa, e_init = {p['e_init']:g}")

    # --- the belief -----------------------------------------------------------------------
    def belief(self, n: int, rng, posterior=None):
        """Draws of the free parameters (the posterior's thinned to n, or the prior's) and
        the noise sds and correlation lengths at the belief's means (the prior's for a
        channel the posterior's result had no data of)."""
        from ..inference.priors import draw_prior
        from ..inference.triaxial.model import _priors
        from ..inference.triaxial_spec import CORRELATION, NOISE
        from .plan import Belief

        noise_names = (*NOISE.values(), *CORRELATION.values())
        priors = _priors(self.spec)
        noise = {k: np.float64(np.mean(draw_prior(priors[k], rng, 4000)))
                 for k in noise_names if k in priors}
        if posterior is not None:
            post = posterior.posterior
            missing = [p for p in self.constitutive if p not in post]
            if missing:
                raise SceneError(f"the result has no posterior of {missing}: is it a result "
                                 "of this scene?", self.scene.path, "triaxial.free")
            both = np.column_stack([np.log(post[p].values.ravel())
                                    for p in self.constitutive])
            pick = rng.choice(len(both), size=min(n, len(both)), replace=False)
            # a channel the result had no data of keeps its prior mean
            noise.update({k: np.float64(post[k].mean()) for k in noise_names if k in post})
            return Belief(both[pick], {"noise": noise, "rows": pick})
        draws = np.column_stack([np.log(draw_prior(priors[p], rng, n))
                                 for p in self.constitutive])
        return Belief(draws, {"noise": noise})

    def facts(self, belief) -> dict:
        return {"noise_at": belief.extra["noise"]}

    # --- simulations ----------------------------------------------------------------------
    def _shear(self, cands):
        return [c for c in cands if c.kind not in COMPRESSION_KINDS]

    def _jit(self, key, make):
        if key not in self._compiled:
            self._compiled[key] = make()
        return self._compiled[key]

    def _simulator(self, shear, jacobian: bool):
        """The programme of the shear candidates and its jitted ``x -> (y, status)`` or,
        with ``jacobian``, ``x -> (y, status, dy/dx)``: each test's own status (0: its
        simulation finished), not the programme's."""
        from .._jax import jax
        from ..inference.triaxial.simulator import make_forward

        prog = candidate_programme(shear)
        forward = make_forward(prog, self.spec, self.b_lambda)

        def with_jacobian(x):
            jac, (y, status) = jax.jacfwd(lambda v: (forward(v)[0], forward(v)),
                                          has_aux=True)(x)
            return y, status, jac

        key = (tuple(shear), jacobian)
        return prog, self._jit(key, lambda: jax.jit(with_jacobian if jacobian else forward))

    def _sd(self, y, prog, noise):
        """Noise sd of each (channel, test, point) at simulated curves y."""
        from ..inference.triaxial.model import channel_scales

        scales = channel_scales(y, prog.mask)                                  # (2, tests)
        second = np.where(prog.drained, noise.get("sigma_eps_v", np.nan),
                          noise.get("sigma_u", np.nan))
        sd = np.stack([noise["sigma_q"] * scales[0], second * scales[1]])
        return np.broadcast_to(sd[:, :, None], y.shape)

    def _iso_curve(self, c):
        """``ln x -> e`` at the candidate's pressures (JAX)."""
        from .._jax import jnp
        from ..constitutive import model as cm
        from ..inference.triaxial.simulator import _full_theta

        p = jnp.asarray(iso_pressures(c))

        def e_iso(lx):
            th = _full_theta(jnp.exp(lx), self.spec)
            return cm.icl_void_ratio(p, cm.icl_pressure(c.e_init, th.N, th.lam, jnp), th.N,
                                     th.lam, jnp)

        return e_iso

    def _oed_curve(self, c):
        """``(ln x, e_anchor) -> (e, margin)`` of an oedometer candidate (JAX): e at its
        vertical stresses after the anchor (the first), and the anchor's
        :func:`~bayesgran.constitutive.model.k0_lcl_margin` (> 0: below the LCL)."""
        from .._jax import jnp
        from ..constitutive import model as cm
        from ..inference.triaxial.model import oedometer_k0
        from ..inference.triaxial.simulator import _full_theta

        sv = jnp.asarray(iso_pressures(c))

        def e_oed(lx, e_anchor):
            th = _full_theta(jnp.exp(lx), self.spec)
            k0 = oedometer_k0({"M": th.M}, self.spec, jnp)
            e = cm.oedometer_void_ratio(sv[1:], sv[0], e_anchor, k0, th.N, th.lam, jnp)
            return e, cm.k0_lcl_margin(e_anchor, sv[0], k0, th.N, th.lam, jnp)

        return e_oed

    def _oed_anchor(self, c, belief) -> float:
        """The void ratio held at an oedometer candidate's first vertical stress: on the
        ICL of its e_init in the K0 mean stress, at the exp of the belief's mean log
        draw (module docstring)."""
        from ..constitutive import model as cm
        from ..inference.triaxial.model import oedometer_k0
        from ..inference.triaxial.simulator import _full_theta

        th = _full_theta(np.exp(belief.draws.mean(axis=0)), self.spec)
        N, lam, M = (float(v) for v in (th.N, th.lam, th.M))
        p = cm.k0_mean_stress(ISO_P_MIN_KPA, oedometer_k0({"M": M}, self.spec))
        return float(cm.icl_void_ratio(p, cm.icl_pressure(c.e_init, N, lam), N, lam))

    def _oed_draws(self, c, belief, jacobian: bool, anchor=None):
        """(e or de/d ln x, ok) of an oedometer candidate at every draw, (S, n) or
        (S, n, p) and (S,); ok: finite, anchor below the draw's LCL. ``anchor``: the
        void ratio held at the first vertical stress (default: at ``belief``'s mean)."""
        from .._jax import jax

        def make():
            curve = self._oed_curve(c)
            return jax.jit(jax.vmap(jax.jacfwd(curve, has_aux=True) if jacobian else curve,
                                    in_axes=(0, None)))

        fn = self._jit(("oed", c, jacobian), make)
        anchor = self._oed_anchor(c, belief) if anchor is None else anchor
        y, margin = (np.asarray(a) for a in fn(belief.draws, anchor))
        return y, (margin > 0) & np.all(np.isfinite(y.reshape(len(y), -1)), axis=1)

    def shear_fisher(self, shear, belief):
        """Fisher information (S, tests, p, p) of the shear candidates at each draw, each
        test's success (S, tests), and its simulated curves' last point (S, channels,
        tests) with their gradient in ln x (S, channels, tests, p)."""
        from ..inference.triaxial.identification import _whitened

        noise = belief.extra["noise"]
        prog, sim = self._simulator(shear, True)
        S, p = belief.draws.shape
        T, last = len(shear), prog.mask.sum(axis=1) - 1
        info, good = np.zeros((S, T, p, p)), np.zeros((S, T), bool)
        end, d_end = None, None
        for s, x in enumerate(np.exp(belief.draws)):
            y, status, jac = (np.asarray(a) for a in sim(x))
            white = _whitened(jac[:2] * x, prog, self.spec, noise)
            white = white / self._sd(y[:2], prog, noise)[..., None] * prog.mask[None, :,
                                                                                :, None]
            info[s] = np.einsum("ctpi,ctpj->tij", white, white)
            good[s] = (status == 0) & np.all(np.isfinite(info[s]), axis=(1, 2))
            if end is None:
                end, d_end = np.empty((S, len(y), T)), np.empty((S, len(y), T, p))
            end[s], d_end[s] = y[:, np.arange(T), last], jac[:, np.arange(T), last] * x
        return np.where(good[..., None, None], info, 0.0), good, end, d_end

    def fisher(self, cands, belief):
        """Fisher information (S, p, p) of each candidate at each draw, and the draws at
        which its simulation succeeded."""
        noise = belief.extra["noise"]
        S, p = belief.draws.shape
        out = {c.name: np.zeros((S, p, p)) for c in cands}
        ok = {c.name: np.ones(S, bool) for c in cands}
        shear = self._shear(cands)
        if shear:
            info, good, _, _ = self.shear_fisher(shear, belief)
            for t, c in enumerate(shear):
                out[c.name], ok[c.name] = info[:, t], good[:, t]
        for c in cands:
            if c.kind == "isotropic":
                jac = self._jacobian(c, belief)
                out[c.name] = np.einsum("sni,snj->sij", jac, jac) / noise["sigma_e"] ** 2
            elif c.kind == "oedometer":
                jac, ok[c.name] = self._oed_draws(c, belief, True)
                info = np.einsum("sni,snj->sij", jac, jac) / noise["sigma_e"] ** 2
                out[c.name] = np.where(ok[c.name][:, None, None], info, 0.0)
        return out, ok

    def _once(self, key, compute):
        """``compute()``, kept for the last ``key``: the design asks for a prediction's
        gradient and its values at the same belief, from one simulation."""
        if self._last[0] != key:
            self._last = (key, compute())
        return self._last[1]

    def _probe(self, p):
        """The prediction's test, to its axial strain in one step."""
        return TriaxialCandidate("prediction", p["kind"], p["p0_kPa"], p["e_init"],
                                 p["axial_strain"], 1)

    def _predicted(self, prediction, belief):
        """(q (S,) in kPa, dq/d ln x (S, p)) of the prediction's test at its axial strain;
        NaN at a draw whose simulation fails."""
        probe = self._probe(prediction)
        _, good, end, d_end = self._once(
            ("q", tuple(sorted(prediction.items())), belief.draws.tobytes()),
            lambda: self.shear_fisher([probe], belief))
        return (np.where(good[:, 0], end[:, 0, 0], np.nan),
                np.where(good[:, :1], d_end[:, 0, 0], np.nan))

    def prediction_gradient(self, prediction, belief):
        """d q / d ln x of the prediction's test at its axial strain, (S, p); a draw whose
        simulation fails gets NaN (and is dropped with the candidates' failures)."""
        return self._predicted(prediction, belief)[1]

    def prediction_values(self, prediction, belief):
        """q (kPa) of the prediction's test at its axial strain at each draw, (S,); NaN
        where the simulation fails."""
        return self._predicted(prediction, belief)[0]

    def nested(self, cands, belief, n_outer, n_inner, rng, target=None):
        """Nested Monte Carlo EIG of each candidate from one forward simulation per draw
        (about all parameters, and about ``target``, its values at the draws)."""
        from .eig import nested_mc_eig_gaussian

        means, sds, good = self._outcomes(cands, belief)
        return {c.name: nested_mc_eig_gaussian(
            means[c.name][good[c.name]], sds[c.name][good[c.name]], n_outer, n_inner, rng,
            target=None if target is None else np.asarray(target)[good[c.name]])
            for c in cands}

    def _outcomes(self, cands, belief, anchors=None):
        """Each candidate's simulated outcome and its noise sd at every draw, (S, n), and
        the draws at which its simulation succeeded (S,), by name; ``anchors``: an
        oedometer candidate's anchor void ratio by name (default: at ``belief``'s mean)."""
        from .._jax import jax

        noise = belief.extra["noise"]
        x_all = np.exp(belief.draws)
        means, sds, good = {}, {}, {}
        shear = self._shear(cands)
        if shear:
            prog, fwd = self._simulator(shear, False)
            ys, st = zip(*[(np.asarray(a), np.asarray(b)) for a, b in map(fwd, x_all)])
            ys, st = np.stack(ys), np.stack(st)                   # (S, 2, T, P), (S, T)
            sd_all = np.stack([self._sd(v[:2], prog, noise) for v in ys])  # once per draw
            for t, c in enumerate(shear):
                sel = prog.mask[t]
                y = ys[:, :2, t][:, :, sel]
                sd = sd_all[:, :, t][:, :, sel]
                means[c.name] = y.reshape(len(ys), -1)
                sds[c.name] = sd.reshape(len(ys), -1)
                good[c.name] = (st[:, t] == 0) & np.all(np.isfinite(means[c.name]), axis=1)
        for c in cands:
            if c.kind == "isotropic":
                e_fn = self._jit(("iso_e", c), lambda c=c: jax.jit(self._iso_curve(c)))
                means[c.name] = np.stack([np.asarray(e_fn(lx)) for lx in belief.draws])
                good[c.name] = np.all(np.isfinite(means[c.name]), axis=1)
            elif c.kind == "oedometer":
                means[c.name], good[c.name] = self._oed_draws(
                    c, belief, False, None if anchors is None else anchors[c.name])
            if c.kind in COMPRESSION_KINDS:
                sds[c.name] = np.full_like(means[c.name], noise["sigma_e"])
        return means, sds, good

    def _jacobian(self, c, belief, anchors=None):
        """d outcome / d ln x of one candidate at every draw, (S, n, p), in the order of
        :meth:`_outcomes`' outcome; NaN at a draw whose simulation fails."""
        from .._jax import jax

        if c.kind == "isotropic":
            jac_fn = self._jit(("iso", c), lambda: jax.jit(jax.jacfwd(self._iso_curve(c))))
            return np.stack([np.asarray(jac_fn(lx)) for lx in belief.draws])
        if c.kind == "oedometer":
            jac, ok = self._oed_draws(c, belief, True,
                                      None if anchors is None else anchors[c.name])
            return np.where(ok[:, None, None], jac, np.nan)
        prog, sim = self._simulator([c], True)
        out = []
        for x in np.exp(belief.draws):
            _, status, jac = (np.asarray(a) for a in sim(x))
            jac = (jac[:2, 0][:, prog.mask[0]] * x).reshape(-1, x.size)
            out.append(jac if status[0] == 0 else np.full_like(jac, np.nan))
        return np.stack(out)

    def laplace_is(self, cands, prediction, belief, n_outer, n_inner, rng):
        """Nested Monte Carlo EIG with Laplace importance sampling
        (:func:`~bayesgran.design.eig.laplace_is_eig`) of each candidate, about all
        parameters and about the prediction, the belief taken Gaussian (its draws' mean
        and covariance in ln x). Each inner draw is simulated (the candidate and the
        prediction's test): n_outer x n_inner simulations a candidate."""
        from .eig import laplace_is_eig
        from .plan import Belief

        probe = self._probe(prediction)
        anchors = {c.name: self._oed_anchor(c, belief) for c in cands
                   if c.kind == "oedometer"}

        def at(thetas):
            return Belief(np.asarray(thetas, float), belief.extra)

        def curves(c):
            """thetas -> (the candidate's outcome, its sd, q of the prediction's test);
            a shear candidate and the prediction's test in one programme."""
            def run(thetas):
                if c.kind in COMPRESSION_KINDS:
                    means, sds, good = self._outcomes([c], at(thetas), anchors)
                    q, _, q_good = self._outcomes([probe], at(thetas))
                    means, good = {**means, **q}, {**good, **q_good}
                else:
                    means, sds, good = self._outcomes([c, probe], at(thetas))
                fail = ~(good[c.name] & good[probe.name])
                y = np.where(fail[:, None], np.nan, means[c.name])
                return y, sds[c.name], np.where(fail, np.nan, means[probe.name][:, 0])
            return run

        mean, cov = belief.draws.mean(axis=0), np.cov(belief.draws.T)
        return {c.name: laplace_is_eig(mean, cov, curves(c),
                                       lambda thetas, c=c: self._jacobian(c, at(thetas),
                                                                          anchors),
                                       n_outer, n_inner, rng) for c in cands}
