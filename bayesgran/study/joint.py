"""Recovery studies of joint triaxial + PSD scenes (scene kind ``joint_triaxial_psd``).

The design of a replicate is the scene's programme (as for a triaxial scene,
:mod:`bayesgran.study.triaxial`) and its sieve analyses: the initial grading and one
curve after each sieved test, on their own sieves and dmax. At a truth, the tests are
simulated with B_lambda as a third channel; a curve after test t has the Tong
``lambda_p = lambda_pi - B_lambda,end(t) (lambda_pi - lambda_pu)`` (T8.11), the initial
grading ``lambda_pi``, each curve its own ``kappa_p``, and the passing fractions are
drawn from the Dirichlet-multinomial with the sieve block's class floor and
resolution: the likelihood of :func:`bayesgran.inference.joint.build_joint_model`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..evolution.laws import lambda_after_breakage
from ..inference.joint_spec import PsdAfterTests
from ..inference.priors import default_priors, draw_prior
from ..inference.sieve import SieveArrays, sieve_arrays
from .triaxial import TriaxialAdapter

__all__ = ["JointAdapter"]


@dataclass
class JointAdapter(TriaxialAdapter):
    """Recovery of a joint scene (see the module docstring and
    :mod:`bayesgran.study.adapters` for the protocol)."""

    psd: PsdAfterTests | None = None
    curves: tuple = ()
    test_of: np.ndarray | None = None
    design: SieveArrays | None = None
    b_lambda = True

    @classmethod
    def from_scene(cls, scene, data) -> "JointAdapter":
        """The adapter of a validated joint scene and its (tests, isotropic, curves)."""
        from ..inference.joint import curve_tests
        from ..kinds.triaxial import _psd_block, triaxial_spec

        tests, isotropic, curves = data
        psd = _psd_block(scene)
        cal = psd.calibration_spec()
        source = str(scene.psd_path)
        return cls(triaxial_spec(scene), tuple(tests), tuple(isotropic),
                   scene.kind_spec["nuts_sampler"], str(scene.path), psd=psd,
                   curves=tuple(curves),
                   test_of=curve_tests(curves, [t.name for t in tests], source),
                   design=sieve_arrays(curves, cal.dmax_mm, cal.resolution, source))

    @property
    def _kappa_names(self) -> tuple[str, ...]:
        return tuple(f"kappa_p[{s}]" for s in self.design.samples)

    @property
    def parameters(self) -> tuple[str, ...]:
        return (*self.triaxial_parameters, "lambda_pi", *self._kappa_names, "concentration")

    def _sieve_priors(self) -> dict[str, dict]:
        cal = self.psd.calibration_spec()
        priors = {**default_priors("tong", float(self.design.dmax.max())),
                  **{k: dict(v) for k, v in cal.priors.items()}}
        return {"lambda_pi": priors["lambda_p"], "kappa_p": priors["kappa_p"],
                "concentration": priors["concentration"]}

    def draw_prior(self, rng, size):
        draws = super().draw_prior(rng, size)
        priors = self._sieve_priors()
        draws["lambda_pi"] = draw_prior(priors["lambda_pi"], rng, size)
        draws.update({n: draw_prior(priors["kappa_p"], rng, size) for n in self._kappa_names})
        draws["concentration"] = draw_prior(priors["concentration"], rng, size)
        return draws

    def simulate(self, truth, rng):
        """(triaxial tests, isotropic tests, sieve curves) at ``truth``."""
        y = self._simulate_curves(truth)
        tests, iso, _ = self._noisy_programme(y, truth, rng)
        last = np.array([len(t) for t in self.tests]) - 1
        b_end = y[2, np.arange(last.size), last]
        lambda_pi = truth["lambda_pi"]
        lambda_p = np.where(self.test_of < 0, lambda_pi, lambda_after_breakage(
            lambda_pi, self.psd.lambda_pu, b_end[np.maximum(self.test_of, 0)]))
        return tests, iso, self._sieve_curves(lambda_p, truth, rng)

    def _sieve_curves(self, lambda_p, truth, rng) -> list:
        """One curve per scene curve, on its sieves, with 100 % at its dmax
        (:func:`bayesgran.inference.recovery.simulate_curves`, one call per curve: the
        curves have their own sieves)."""
        from ..inference.recovery import simulate_curves

        cal, arr = self.psd.calibration_spec(), self.design
        return [simulate_curves("tong", [{"lambda_p": lambda_p[i], "kappa_p": truth[kappa]}],
                                arr.sieve_mm[arr.present[i]], float(arr.dmax[i]),
                                truth["concentration"], cal.resolution, rng, [curve.sample],
                                [curve.metadata], cal.floor)[0]
                for i, (curve, kappa) in enumerate(zip(self.curves, self._kappa_names))]

    def calibrate(self, data, sampler):
        """NUTS from the Laplace start, as ``bayesgran run`` does (without predictions)."""
        from ..inference.joint import build_joint_model
        from ..inference.triaxial import programme

        tests, iso, curves = data
        prog = programme(tests, iso)
        model, _ = build_joint_model(prog, self.spec, curves, self.psd, self.source)
        return self._sample(model, prog, sampler)

    def posterior_draws(self, idata):
        post = idata.posterior
        kappa = post["kappa_p"].transpose("chain", "draw", "sample").values
        return {**{n: post[n].values for n in self.parameters
                   if n not in self._kappa_names},
                **{n: kappa[..., i] for i, n in enumerate(self._kappa_names)}}

    def data_dataset(self, data):
        tests, iso, curves = data
        ds = super().data_dataset((tests, iso, ()))
        arr = sieve_arrays(curves, None, self.psd.resolution)
        ds["passing"] = (("sample", "sieve"), arr.passing,
                         {"long_name": "simulated passing fraction", "units": "1"})
        return ds.assign_coords(sample=list(arr.samples), sieve=("sieve", arr.sieve_mm, {
            "long_name": "sieve aperture size", "units": "mm"}))
