"""Synthetic sieve data from the likelihood itself, and recovery studies.

A recovery study simulates sieve curves from known parameters with the
Dirichlet-multinomial noise of :mod:`bayesgran.inference.sieve`, calibrates them, and
counts how often the central posterior interval covers the truth. Replicates are
calibrated together in one PyMC model with independent parameters per curve (the
posterior factorises, so this equals separate fits at one compilation's cost).
"""

from __future__ import annotations

from dataclasses import replace
from typing import Sequence

import numpy as np
import xarray as xr

from ..io import sieve_curve
from ..psd.models import get_model
from .calibrate import calibrate
from .psd_spec import CalibrationSpec
from .sampler import SamplerSettings
from .sieve import class_probabilities, simulate_passing

__all__ = ["simulate_curves", "replicate_series", "coverage", "recovery_study"]


def simulate_curves(model: str, thetas: Sequence[dict], sizes, dmax: float,
                    concentration: float = 2000.0, resolution: float = 1e-3,
                    random_seed=None, names: Sequence[str] | None = None,
                    metadata: Sequence[dict] | None = None, class_floor: float = 0.0):
    """Simulate sieve curves from a PSD model with Dirichlet-multinomial noise.

    Parameters
    ----------
    model : str
        PSD model name.
    thetas : sequence of dict
        One parameter set per curve.
    sizes : array
        Sieve sizes (mm), ascending, all below ``dmax``; a sieve at ``dmax``
        (100 % passing) is appended.
    dmax : float
        Largest particle size, mm.
    concentration, resolution, class_floor : float
        Noise model (see :mod:`bayesgran.inference.sieve`); the class floor is 0 (the
        plain Dirichlet-multinomial) unless given.
    random_seed : int or numpy Generator
    names, metadata : optional per-curve sample names and metadata.

    Returns
    -------
    list of SieveCurve
        With ``dmax_mm`` in each curve's metadata (the true dmax, which the smallest
        100 %-passing sieve need not be).
    """
    psd = get_model(model)
    sizes = np.asarray(sizes, float)
    if np.any(sizes >= dmax):
        raise ValueError(f"sieve sizes must lie below dmax = {dmax} mm")
    rng = np.random.default_rng(random_seed)
    names = names or [f"synthetic_{i + 1}" for i in range(len(thetas))]
    metadata = metadata or [{} for _ in thetas]
    curves = []
    for theta, name, meta in zip(thetas, names, metadata):
        meta = {**meta, "dmax_mm": float(dmax)}
        th = {k: np.asarray(v, float) for k, v in theta.items()}
        passing = simulate_passing(class_probabilities(psd, th, sizes, dmax, class_floor),
                                   concentration, resolution, rng)
        curves.append(sieve_curve(np.append(sizes, dmax), np.append(passing, 1.0),
                                  sample=name, metadata=meta))
    return curves


def replicate_series(thetas: Sequence[dict], loads, load_column: str, sizes, dmax: float,
                     n_replicates: int, concentration: float = 2000.0,
                     resolution: float = 1e-3, random_seed: int = 0, model: str = "tong"):
    """``n_replicates`` copies of a load series (one curve per load and parameter set),
    each simulated with its own seed and tagged with a ``replicate`` metadata column so
    that an evolution calibration can give every replicate its own law (``per_group``).
    """
    curves = []
    for rep in range(n_replicates):
        curves += simulate_curves(
            model, thetas, sizes, dmax, concentration, resolution, random_seed + rep,
            names=[f"r{rep}_s{s:g}" for s in loads],
            metadata=[{load_column: float(s), "replicate": f"r{rep:02d}"} for s in loads])
    return curves


def coverage(idata, truths: Sequence[dict], prob: float = 0.9) -> xr.Dataset:
    """Whether the central ``prob`` posterior interval of each parameter covers its truth.

    Returns a Dataset with, per parameter, ``lower``, ``upper``, ``truth`` and
    ``covered`` on dim ``sample``.
    """
    post = idata.posterior
    q = [(1 - prob) / 2, (1 + prob) / 2]
    out = {}
    for name in truths[0]:
        bounds = post[name].quantile(q, dim=("chain", "draw")).values
        truth = np.array([t[name] for t in truths], float)
        bounds = bounds if bounds.ndim == 2 else bounds[:, None] * np.ones(len(truths))
        out[name] = xr.Dataset({
            "lower": ("sample", bounds[0]), "upper": ("sample", bounds[1]),
            "truth": ("sample", truth),
            "covered": ("sample", (bounds[0] <= truth) & (truth <= bounds[1]))})
    return xr.concat(list(out.values()), dim=xr.DataArray(list(out), dims="parameter"))


def recovery_study(model: str, truths: Sequence[dict], sizes, dmax: float,
                   spec: CalibrationSpec | None = None,
                   sampler: SamplerSettings = SamplerSettings(progressbar=False),
                   prob: float = 0.9, random_seed: int = 0):
    """Simulate one curve per truth, calibrate all of them, and check the coverage.

    Returns ``(coverage, idata)``: the :func:`coverage` Dataset (attrs: model, prob,
    seed, divergences) and the InferenceData of the joint fit, from which other
    interval levels or diagnostics can be read.

    The curves are simulated from the likelihood that is fitted (its class floor
    included). ``truths`` entries may hold ``concentration``; the noise is then simulated with it
    and its recovery is checked too. Every parameter, the noise included, is fitted
    per curve (nothing shared), so the replicates are independent.
    """
    # dmax is known here: reading it from a simulated curve would take the largest
    # sieve whenever the top class happened to receive no mass
    spec = replace(spec or CalibrationSpec(model=model), model=model, shared=(), dmax_mm=dmax)
    thetas = [{k: v for k, v in t.items() if k != "concentration"} for t in truths]
    rng = np.random.default_rng(random_seed)
    curves = [simulate_curves(model, [th], sizes, dmax, t.get("concentration", 2000.0),
                              spec.resolution, rng, names=[f"rep{i:03d}"],
                              class_floor=spec.floor)[0]
              for i, (th, t) in enumerate(zip(thetas, truths))]
    idata = calibrate(curves, spec, sampler)
    result = coverage(idata, truths, prob)
    result.attrs.update({"model": model, "prob": prob, "random_seed": random_seed,
                         "divergences": int(idata.sample_stats["diverging"].sum())})
    return result, idata
