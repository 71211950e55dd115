"""Recovery studies of triaxial scenes: the ch. 8 constitutive model (needs JAX).

The design of a replicate is the scene's programme: every triaxial test keeps its
confining pressure, initial void ratio, drainage and recorded axial strains, every
isotropic test its pressures and e_init. At a truth, the curves are simulated with
the scene's adaptive scheme and the noise model of
:func:`bayesgran.inference.triaxial.build_triaxial_model` is added: per test and
channel, Gaussian noise of sd ``sigma_q`` (``sigma_eps_v``, ``sigma_u``) times the
largest |simulated| value of that test's channel, and ``sigma_e`` (absolute) on the
isotropic void ratios.

One approximation, as in ``data/make_triaxial.py``: the likelihood scales its noise
by the largest |observed| value, which is not known before the noise is drawn, so the
simulation scales by the largest |simulated| one. The two differ by a factor of about
1 + sigma, not 1 +- sigma: the largest of several noisy points near a curve's peak lies
above the peak. The calibrated relative sds are therefore slightly low: in the
20-replicate rockfill study the posterior means of ``sigma_q`` and ``sigma_u`` were
2.1 +- 1.1 % and 3.1 +- 1.0 % below the truths (``sigma_eps_v``, largest at one end
of most curves, +1.0 +- 1.7 %), and ``sigma_u``'s SBC p-value was 0.015.

A truth whose simulation fails (step limit, p <= 0, drained limit point, ...) raises
:class:`~bayesgran.errors.SimulationError`; the study records the replicate as
failed. The calibration's ``simulation_failed`` potential gives such parameters zero
posterior mass, so the calibrated model's prior is the scene's prior restricted to
parameters that simulate: SBC ranks stay exact only if failed truths are rare, and
the study reports how many there were.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import xarray as xr

from ..constitutive import model as cm
from ..errors import SimulationError
from ..inference.priors import CONSTITUTIVE_PRIORS, draw_prior
from ..inference.triaxial_spec import NOISE, TriaxialSpec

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
    _forward: object = None

    @classmethod
    def from_scene(cls, scene, data) -> "TriaxialAdapter":
        """The adapter of a validated triaxial scene and its (tests, isotropic) data."""
        from ..kinds import _triaxial_spec

        tests, isotropic = data
        return cls(_triaxial_spec(scene), tuple(tests), tuple(isotropic),
                   scene.kind_spec["nuts_sampler"], str(scene.path))

    @property
    def noise_names(self) -> tuple[str, ...]:
        """The noise sds of this programme's channels."""
        names = [NOISE["q"]]
        names += [NOISE["eps_v"]] if any(t.drained for t in self.tests) else []
        names += [NOISE["u"]] if not all(t.drained for t in self.tests) else []
        return (*names, *([NOISE["e"]] if self.isotropic else []))

    @property
    def parameters(self) -> tuple[str, ...]:
        return (*self.spec.free_in_order, *self.noise_names)

    @property
    def units(self) -> dict[str, str]:
        return {n: _UNITS.get(n, "1") for n in self.parameters}

    def _prior(self, name: str) -> dict:
        return dict(self.spec.priors.get(name, CONSTITUTIVE_PRIORS[name]))

    def draw_prior(self, rng, size):
        return {n: draw_prior(self._prior(n), rng, size) for n in self.parameters}

    def _simulate_curves(self, x):
        """(y, status) of the programme at the free-parameter vector ``x``."""
        if self._forward is None:
            import jax

            from ..inference.triaxial import make_forward, programme

            self._forward = jax.jit(make_forward(programme(self.tests), self.spec))
        y, status = self._forward(np.asarray(x, dtype=float))
        return np.asarray(y), np.asarray(status)

    def simulate(self, truth, rng):
        """Noisy copies of the scene's tests at ``truth`` (same design, new curves)."""
        y, status = self._simulate_curves([truth[n] for n in self.spec.free_in_order])
        bad = [t.name for t, s in zip(self.tests, status) if s != 0]
        if bad or not np.all(np.isfinite(y)):
            raise SimulationError(f"the truth does not simulate: tests {bad} failed "
                                  f"(status {status.tolist()})")
        tests = [self._noisy_test(t, y[:, i, :len(t)], truth, rng)
                 for i, t in enumerate(self.tests)]
        iso = [self._noisy_isotropic(t, truth, rng) for t in self.isotropic]
        return tests, iso

    def _noisy_test(self, test, curves, truth, rng):
        q, second = curves
        channel = "eps_v" if test.drained else "u"
        q = q + truth[NOISE["q"]] * np.max(np.abs(q)) * rng.standard_normal(q.size)
        second = second + (truth[NOISE[channel]] * np.max(np.abs(second))
                           * rng.standard_normal(second.size))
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

    def calibrate(self, data, sampler):
        """NUTS from the Laplace start, as ``bayesgran run`` does (without predictions)."""
        from ..inference.triaxial import (build_triaxial_model, isotropic_fit, programme,
                                          sample_triaxial)

        prog = programme(*data)
        model = build_triaxial_model(prog, self.spec, self.source)
        idata = sample_triaxial(model, sampler, self.nuts_sampler, isotropic_fit(prog, self.spec))
        attrs = idata.sample_stats.attrs
        idata.posterior.attrs.update(
            simulation_failures_total=int(attrs["simulation_failures_total"]),
            simulations_total=int(attrs["simulations_total"]))
        return idata

    def posterior_draws(self, idata):
        return {n: idata.posterior[n].values for n in self.parameters}

    def data_dataset(self, data):
        tests, iso = data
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
        return ds
