"""Recovery studies of Weibull scenes: single-particle crushing tests.

The design of a replicate is the scene's crushing programme: every particle keeps its
size (and coordination number, when the file has them), and the machine stops at the
largest force applied to an unbroken particle of the file (every unbroken particle is
taken as stopped at the limit; no limit when all broke). At a truth, each particle's
strength is drawn from the scene's Weibull law
(:func:`bayesgran.inference.strength.simulate_crushing`); a particle stronger than the
limit is recorded unbroken at it (right-censored), as the likelihood reads it.

A simulated programme in which fewer than three particles break is kept: a reader
refuses such a file (:func:`bayesgran.io.crushing.crushing_tests`), but the likelihood
is defined for it, and dropping those truths would truncate the prior that SBC checks
against.

The default priors of :func:`bayesgran.inference.strength.default_priors` depend on the
data (``sigma0`` is centred on the median stress); the adapter fixes them, and the
reference size ``d0``, at the scene's data, so every replicate is calibrated under the
prior its truth was drawn from.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import xarray as xr

from ..inference.priors import draw_prior
from ..inference.strength import (StrengthSpec, calibrate_weibull, default_priors,
                                  reference_size, simulate_crushing)
from ..io.crushing import CrushingTests

__all__ = ["WeibullAdapter"]

_UNITS = {"m": "1", "sigma0": "MPa", "k_c": "1", "xi": "1"}


@dataclass(frozen=True)
class WeibullAdapter:
    """Recovery of a Weibull scene (see the module docstring and
    :mod:`bayesgran.study.adapters` for the protocol)."""

    spec: StrengthSpec
    design: CrushingTests
    force_limit_N: float
    source: str

    @classmethod
    def from_scene(cls, scene, tests: CrushingTests) -> "WeibullAdapter":
        """The adapter of a validated Weibull scene and its crushing tests."""
        spec = scene.kind_spec
        priors = default_priors(tests, spec.k_c, spec.xi)
        priors.update({k: dict(v) for k, v in spec.priors.items()})
        frozen = replace(spec, d0_mm=reference_size(tests, spec),
                         priors={n: priors[n] for n in ("m", "sigma0", *spec.infer)})
        unbroken = tests.force_N[~tests.broken]
        limit = float(unbroken.max()) if unbroken.size else np.inf
        return cls(frozen, tests, limit, str(scene.path))

    @property
    def parameters(self) -> tuple[str, ...]:
        return ("m", "sigma0", *(n for n in ("k_c", "xi") if n in self.spec.infer))

    @property
    def units(self) -> dict[str, str]:
        return {n: _UNITS[n] for n in self.parameters}

    def draw_prior(self, rng, size):
        return {n: draw_prior(self.spec.priors[n], rng, size) for n in self.parameters}

    def simulate(self, truth, rng) -> CrushingTests:
        """The scene's particles crushed again at ``truth``, censored at the limit."""
        tests = self.design
        value = {"k_c": self.spec.k_c, "xi": self.spec.xi, **truth}
        limit = None if np.isinf(self.force_limit_N) else self.force_limit_N
        return simulate_crushing(len(tests), tests.size_mm, value["m"], value["sigma0"],
                                self.spec.d0_mm, random_seed=rng, censor_force_N=limit,
                                coordination=tests.coordination, xi=value["xi"],
                                 k_c=value["k_c"], allow_few_broken=True)

    def calibrate(self, data, sampler):
        return calibrate_weibull(data, self.spec, sampler, self.source)

    def posterior_draws(self, idata):
        return {n: idata.posterior[n].values for n in self.parameters}

    def data_dataset(self, data: CrushingTests) -> xr.Dataset:
        attrs = {"size_mm": ("particle size (platen gap)", "mm"),
                 "stress": ("Jaeger stress at failure or at the machine limit", "MPa"),
                 "broken": ("particle broke (1) or survived, right-censored (0)", "1")}
        values = {"size_mm": data.size_mm, "stress": data.stress_MPa,
                  "broken": data.broken.astype(np.int8)}
        if data.coordination is not None:
            attrs["coordination"] = ("coordination number C", "1")
            values["coordination"] = data.coordination
        return xr.Dataset({k: ("particle", v, {"long_name": attrs[k][0], "units": attrs[k][1]})
                           for k, v in values.items()})
