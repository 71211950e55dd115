"""Recovery studies of Markov scenes: PSDs after 1D compression.

The design of a replicate is the scene's series: its size classes (the sieves up to
the grading's top size), its initial grading and its vertical stresses, one sieve
curve per stress. At a truth, the chain of
:func:`bayesgran.evolution.assembly.psd_after_compression` gives each stress' class
fractions and the curve is drawn from the Dirichlet-multinomial at the scene's
resolution (:func:`bayesgran.inference.markov.simulate_compression`), the likelihood
of :func:`bayesgran.inference.markov.build_markov_model` (its sieving-order
beta-binomial form is the same distribution).

Truths are drawn from the calibration's priors: the defaults of
:func:`bayesgran.inference.markov.default_markov_priors` at the scene's stresses with
the scene's ``[priors]``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping

import numpy as np
import xarray as xr

from ..errors import SimulationError
from ..evolution.assembly import psd_after_compression
from ..inference.markov import (MarkovSpec, calibrate_markov, class_data,
                                default_markov_priors, simulate_compression)
from ..inference.priors import draw_prior

__all__ = ["MarkovAdapter"]


@dataclass(frozen=True)
class MarkovAdapter:
    """Recovery of a Markov scene (see the module docstring and
    :mod:`bayesgran.study.adapters` for the protocol)."""

    spec: MarkovSpec
    class_sizes: np.ndarray
    stresses: np.ndarray
    initial: np.ndarray
    samples: tuple[str, ...]
    priors: Mapping[str, dict]
    source: str

    @classmethod
    def from_scene(cls, scene, curves) -> "MarkovAdapter":
        """The adapter of a validated Markov scene and its sieve curves."""
        spec = scene.kind_spec
        class_sizes, stresses, _, initial = class_data(curves, spec, str(scene.data_path))
        priors = {**default_markov_priors(stresses),
                  **{k: dict(v) for k, v in spec.priors.items()}}
        return cls(spec, class_sizes, stresses, initial, tuple(c.sample for c in curves),
                   priors, str(scene.data_path))

    @property
    def parameters(self) -> tuple[str, ...]:
        return ("m", "sigma0", "a", "b", *(("k_c",) if self.spec.infer_k_c else ()),
                "concentration")

    @property
    def units(self) -> dict[str, str]:
        return {n: "kPa" if n == "sigma0" else "1" for n in self.parameters}

    def draw_prior(self, rng, size):
        return {n: draw_prior(self.priors[n], rng, size) for n in self.parameters}

    def _chain(self, truth) -> dict:
        spec = self.spec
        return {"k_c": spec.k_c, **truth, "d0": spec.d0, "xi": spec.xi, "e0": spec.e0,
                "d_min": spec.d_min, "d_max": spec.d_max}

    def simulate(self, truth, rng):
        """One curve per scene stress, on the scene's classes, drawn at ``truth``."""
        params = self._chain(truth)
        order = np.sort(self.stresses)
        if not np.all(np.isfinite(psd_after_compression(self.initial, self.class_sizes,
                                                        order, params))):
            raise SimulationError(f"the chain gives non-finite class fractions at {truth}")
        return simulate_compression(self.class_sizes, self.stresses, params, self.initial,
                                    truth["concentration"], self.spec.resolution, rng,
                                    list(self.samples), self.spec.stress_column)

    def calibrate(self, data, sampler):
        return calibrate_markov(data, self.spec, sampler, self.source)

    def posterior_draws(self, idata):
        return {n: idata.posterior[n].values for n in self.parameters}

    def data_dataset(self, data) -> xr.Dataset:
        return xr.Dataset(
            {"passing": (("sample", "size_class"), np.stack([c.passing for c in data]),
                         {"long_name": "simulated passing fraction", "units": "1"}),
             "stress": ("sample", self.stresses, {"long_name": "vertical stress",
                                                  "units": "kPa"})},
            coords={"sample": list(self.samples),
                    "size_class": ("size_class", self.class_sizes,
                                   {"long_name": "class upper size", "units": "mm"})})
