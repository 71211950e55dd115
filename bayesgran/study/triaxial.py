"""Recovery studies of triaxial scenes: the ch. 8 constitutive model (needs JAX).

The design of a replicate is the scene's programme: every triaxial test keeps its
confining pressure, initial state (e_init or e_shear), drainage and recorded axial
strains, every isotropic test its pressures and e_init, every oedometer test its
loading stresses and anchor (first point). At a truth, the curves are simulated with
the scene's adaptive scheme and the residual model of
:func:`bayesgran.inference.triaxial.build_triaxial_model` is added: per test and
channel, a Gaussian residual path of sd ``sigma_q`` (``sigma_eps_v``, ``sigma_u``)
times the largest |simulated| value of that test's channel at its recorded points
(independent, or with ``"ar1"`` residuals an Ornstein-Uhlenbeck path in axial strain
with the truth's ``ell_*``; with test effects the curve is first scaled by
``exp(beta)``, the effects of the likelihood's
:func:`~bayesgran.inference.triaxial.centred_effects` from new z ~ N(0, 1) per test and
channel), and ``sigma_e`` (absolute) on the isotropic void ratios
and on the oedometer's loading points after the anchor (the anchor is exact).

The likelihood scales its noise by the same largest |model| value, so simulation and
likelihood agree exactly. (Until issue 13 the likelihood scaled by the largest
|observed| value, which lies above the curve's peak by about one noise sd: the
calibrated relative sds came out 1-3 % low in the rockfill study.)

A truth whose simulation fails (step limit, p <= 0, drained limit point, an e_shear
above the LCL, an oedometer anchor on or above the LCL, ...) raises
:class:`~bayesgran.errors.SimulationError`; the study records the replicate as failed.
The calibration's ``simulation_failed`` and ``oedometer_above_lcl`` potentials give
such parameters zero posterior mass, so the calibrated model's prior is the scene's
prior restricted to parameters that simulate: SBC ranks stay exact only if failed
truths are rare, and the study reports how many there were.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import xarray as xr

from ..constitutive import model as cm
from ..errors import SimulationError
from ..inference.priors import CONSTITUTIVE_PRIORS, draw_prior
from ..inference.residuals import ou_path
from ..inference.triaxial_spec import CORRELATION, NOISE, TEST_EFFECT, TriaxialSpec

__all__ = ["TriaxialAdapter"]

_UNITS = {"b": "kPa"}
"""Units of the parameters that have one; the others (and the noise sds) are "1"."""


@dataclass
class TriaxialAdapter:
    """Recovery of a triaxial scene (see the module docstring and
    :mod:`bayesgran.study.adapters` for the protocol)."""

    spec: TriaxialSpec
    tests: tuple
    isotropic: tuple
    nuts_sampler: str
    source: str
    oedometer: tuple = ()
    _forward: object = None

    @classmethod
    def from_scene(cls, scene, data) -> "TriaxialAdapter":
        """The adapter of a validated triaxial scene and its (tests, isotropic[,
        oedometer]) data."""
        from ..kinds.triaxial import triaxial_spec

        tests, isotropic, *oedometer = data
        return cls(triaxial_spec(scene), tuple(tests), tuple(isotropic),
                   scene.kind_spec["nuts_sampler"], str(scene.path),
                   tuple(oedometer[0]) if oedometer else ())

    @property
    def channels(self) -> tuple[str, ...]:
        """The curve channels of this programme: q, and eps_v and / or u."""
        names = ["q"]
        names += ["eps_v"] if any(t.drained for t in self.tests) else []
        names += ["u"] if not all(t.drained for t in self.tests) else []
        return tuple(names)

    @property
    def noise_names(self) -> tuple[str, ...]:
        """The noise sds of this programme's channels and, with ``"ar1"`` residuals,
        their correlation lengths (with test effects, their between-test sds)."""
        names = [NOISE[c] for c in self.channels]
        names += [NOISE["e"]] if self.isotropic or self.oedometer else []
        if self.spec.residuals == "ar1":
            names += [CORRELATION[c] for c in self.channels]
        if self.spec.test_effects:
            names += [TEST_EFFECT[c] for c in self.channels]
        return tuple(names)

    @property
    def triaxial_parameters(self) -> tuple[str, ...]:
        """The free constitutive parameters and the noise names."""
        return (*self.spec.free_in_order, *self.noise_names)

    @property
    def parameters(self) -> tuple[str, ...]:
        return self.triaxial_parameters

    @property
    def units(self) -> dict[str, str]:
        return {n: _UNITS.get(n, "1") for n in self.parameters}

    def _prior(self, name: str) -> dict:
        return dict(self.spec.priors.get(name, CONSTITUTIVE_PRIORS[name]))

    def draw_prior(self, rng, size):
        return {n: draw_prior(self._prior(n), rng, size) for n in self.triaxial_parameters}

    b_lambda = False
    """Whether the simulation also returns B_lambda (the joint kind's third channel)."""

    def _simulate_curves(self, truth) -> np.ndarray:
        """The programme's channels ``y`` at ``truth`` (see ``make_forward``); a
        SimulationError where a test fails."""
        if self._forward is None:
            from .._jax import jax
            from ..inference.triaxial import make_forward, programme

            self._forward = jax.jit(make_forward(programme(self.tests), self.spec,
                                                 self.b_lambda))
        y, status = (np.asarray(a) for a in self._forward(
            np.array([truth[n] for n in self.spec.free_in_order], dtype=float)))
        bad = [t.name for t, s in zip(self.tests, status) if s != 0]
        if bad or not np.all(np.isfinite(y)):
            raise SimulationError(f"the truth does not simulate: tests {bad} failed "
                                  f"(status {status.tolist()})")
        return y

    def simulate(self, truth, rng):
        """Noisy copies of the scene's tests at ``truth`` (same design, new curves):
        (triaxial tests, isotropic tests, oedometer tests)."""
        return self._noisy_programme(self._simulate_curves(truth), truth, rng)

    def _noisy_programme(self, y, truth, rng):
        """(triaxial, isotropic, oedometer tests) with noise, from the channels ``y``."""
        factors = self._test_factors(truth, rng)
        tests = [self._noisy_test(t, y[:2, i, :len(t)], factors[:, i], truth, rng)
                 for i, t in enumerate(self.tests)]
        iso = [self._noisy_isotropic(t, truth, rng) for t in self.isotropic]
        oed = [self._noisy_oedometer(t, truth, rng) for t in self.oedometer]
        return tests, iso, oed

    def _test_factors(self, truth, rng) -> np.ndarray:
        """``exp(beta)`` of q and the second channel of every test (2, tests): 1
        without test effects."""
        from ..inference.triaxial import centred_effects

        drained = np.array([t.drained for t in self.tests])
        out = np.ones((2, drained.size))
        if not self.spec.test_effects:
            return out
        for row, channel, members in ((0, "q", np.ones_like(drained)), (1, "eps_v", drained),
                                      (1, "u", ~drained)):
            beta = centred_effects(rng.standard_normal(drained.size), members,
                                   truth[TEST_EFFECT[channel]]) if members.any() else 0.0
            out[row] = np.where(members, np.exp(beta), out[row])
        return out

    def _residual(self, channel, curve, e1, truth, rng):
        """A residual path of the scene's residual model for one test and channel."""
        from ..inference.triaxial import channel_scales

        sd = truth[NOISE[channel]] * channel_scales(curve, np.ones(curve.size))
        ell = truth[CORRELATION[channel]] if self.spec.residuals == "ar1" else None
        return ou_path(e1, ell, sd, rng)

    def _noisy_test(self, test, curves, factors, truth, rng):
        """The test's curves scaled by its test factors (q, second) plus residuals."""
        q, second = curves * factors[:, None]
        channel = "eps_v" if test.drained else "u"
        q = q + self._residual("q", curves[0], test.axial_strain, truth, rng)
        second = second + self._residual(channel, curves[1], test.axial_strain, truth, rng)
        other = {"eps_v": second} if test.drained else {"u_kPa": second}
        return replace(test, q_kPa=q, path=None, **other)

    def _noisy_isotropic(self, test, truth, rng):
        theta = {**self.spec.fixed, **truth}
        e_init = test.metadata["e_init"]
        p_icl = cm.icl_pressure(e_init, theta["N"], theta["lam"])
        e = cm.icl_void_ratio(test.p_kPa, p_icl, theta["N"], theta["lam"])
        e = e + truth[NOISE["e"]] * rng.standard_normal(e.size)
        if not np.all((e > 0) & (e < 3)):
            raise SimulationError("the truth's isotropic void ratios leave (0, 3)")
        return replace(test, e=e, path=None)

    def _noisy_oedometer(self, test, truth, rng):
        """The loading branch at the truth (anchor kept), noise on the later points;
        written back as axial strains through the test's affine strain-to-e map."""
        from ..inference.triaxial import oedometer_k0

        theta = {**self.spec.fixed, **truth}
        sv, strain, e_obs = (np.asarray(a, dtype=float) for a in
                             (test.sigma_v_kPa, test.axial_strain, test.e))
        k0 = oedometer_k0(theta, self.spec)
        if cm.k0_lcl_margin(e_obs[0], sv[0], k0, theta["N"], theta["lam"]) <= 0:
            # the likelihood's oedometer_above_lcl: zero posterior mass
            raise SimulationError(f"the truth puts the anchor of oedometer test "
                                  f"'{test.name}' (e = {e_obs[0]:.4g} at sigma_v = "
                                  f"{sv[0]:.4g} kPa) on or above the LCL")
        e = cm.oedometer_void_ratio(sv, sv[0], e_obs[0], k0, theta["N"], theta["lam"])
        e[1:] += truth[NOISE["e"]] * rng.standard_normal(e.size - 1)
        if not np.all((e > 0) & (e < 3)):
            raise SimulationError("the truth's oedometer void ratios leave (0, 3)")
        slope = (e_obs[-1] - e_obs[0]) / (strain[-1] - strain[0])
        return replace(test, axial_strain=strain[0] + (e - e_obs[0]) / slope, path=None)

    def calibrate(self, data, sampler):
        """NUTS from the Laplace start, as ``bayesgran run`` does (without predictions)."""
        from ..inference.triaxial import build_triaxial_model, programme

        prog = programme(*data)
        return self._sample(build_triaxial_model(prog, self.spec, self.source), prog, sampler)

    def _sample(self, model, prog, sampler):
        """``model`` sampled from the programme's Laplace start, with the run's simulation
        counts in ``posterior.attrs`` (read by the study)."""
        from ..inference.triaxial import sample_triaxial, triaxial_start

        idata = sample_triaxial(model, sampler, self.nuts_sampler,
                                triaxial_start(prog, self.spec))
        attrs = idata.sample_stats.attrs
        idata.posterior.attrs.update(
            simulation_failures_total=int(attrs["simulation_failures_total"]),
            simulations_total=int(attrs["simulations_total"]))
        return idata

    def posterior_draws(self, idata):
        return {n: idata.posterior[n].values for n in self.parameters}

    def data_dataset(self, data):
        tests, iso, oed = data
        width = max(len(t) for t in tests)

        def padded(values):
            out = np.full(width, np.nan)
            out[:len(values)] = values
            return out

        second = [t.eps_v if t.drained else t.u_kPa for t in tests]
        ds = xr.Dataset(
            {"axial_strain": (("test", "point"), np.stack([padded(t.axial_strain)
                                                          for t in tests]),
                              {"long_name": "axial strain", "units": "1"}),
             "q": (("test", "point"), np.stack([padded(t.q_kPa) for t in tests]),
                   {"long_name": "simulated deviator stress", "units": "kPa"}),
             "second": (("test", "point"), np.stack([padded(s) for s in second]),
                        {"long_name": "simulated volumetric strain (drained tests) or "
                                      "pore pressure (undrained tests)",
                         "units": "1 (drained) / kPa (undrained)"}),
             "drained": ("test", np.array([t.drained for t in tests])),
             "p0": ("test", np.array([t.p0_kPa for t in tests]),
                    {"long_name": "confining pressure", "units": "kPa"})},
            coords={"test": [t.name for t in tests]})
        for i, t in enumerate(iso):
            ds[f"iso{i}_e"] = (f"iso{i}_point", np.asarray(t.e),
                               {"long_name": f"simulated void ratio, {t.name}", "units": "1"})
            ds[f"iso{i}_p"] = (f"iso{i}_point", np.asarray(t.p_kPa),
                               {"long_name": "mean effective stress", "units": "kPa"})
        for i, t in enumerate(oed):
            ds[f"oed{i}_e"] = (f"oed{i}_point", np.asarray(t.e),
                               {"long_name": f"simulated void ratio, {t.name}", "units": "1"})
            ds[f"oed{i}_sigma_v"] = (f"oed{i}_point", np.asarray(t.sigma_v_kPa),
                                     {"long_name": "vertical effective stress", "units": "kPa"})
        return ds
