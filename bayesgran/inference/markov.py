"""Calibration of particle strength and fragmentation from PSDs measured after 1D
compression, through the Markov chain of size classes (theory.md 4.2-4.3).

The size classes are the sieve classes of the data (upper sizes = the sieve sizes,
the finest class holds everything that passes the finest sieve). Starting from the
initial grading, the chain :func:`bayesgran.evolution.assembly.psd_after_compression`
is run through the sorted stresses of the series, and the class fractions after
each stress are the expected composition of the curve measured at that stress. The
likelihood is the Dirichlet-multinomial of :mod:`bayesgran.inference.sieve` on the
retained mass units per class, in its sieving-order beta-binomial form (pointwise
``log_likelihood`` with dims ``sample, size_class``).

Calibrated by default: the Weibull modulus ``m``, the characteristic strength
``sigma0`` (kPa, at the fixed reference size ``d0``), the fragment law ``a``, ``b``
and the concentration. ``k_c`` (coordination cushioning) is held at a scene value
unless ``infer_k_c``; ``xi``, ``e0``, ``d0`` are sample properties held fixed
(``xi`` multiplies ``sigma0`` in every formula, so the data cannot separate them).

Assumption: every curve is read off ONE chain loaded through all the series'
stresses in order (T5.20), although in the laboratory each stress is often a
separate specimen. Under the increment rule of
:mod:`bayesgran.evolution.assembly` the original particles' survival depends only
on the final stress either way; only re-breakage of fragments differs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Mapping

import numpy as np

from ..errors import DataError, SceneError
from ..evolution.assembly import psd_after_compression
from .sampler import SamplerSettings
from .priors import make_prior

__all__ = ["MarkovSpec", "class_data", "build_markov_model", "calibrate_markov",
           "simulate_compression"]

_FREE = ("m", "sigma0", "a", "b")
_FLOOR = 1e-12


@dataclass(frozen=True)
class MarkovSpec:
    """Sample properties, fixed values and priors of the chain calibration.

    ``d_min``, ``d_max`` (mm): the initial grading span (the DEM coordination law's
    range); the initial grading is uniform in mass over the classes inside it unless
    ``initial_fractions`` is given. ``d0`` (mm), ``e0``, ``xi``, ``k_c`` fixed;
    stresses read from the metadata column ``stress_column`` (kPa).
    """

    d_min: float
    d_max: float
    d0: float
    e0: float
    xi: float = 1.0
    k_c: float = 0.0015
    infer_k_c: bool = False
    stress_column: str = "stress_kPa"
    initial_fractions: tuple[float, ...] | None = None
    priors: Mapping[str, dict] = field(default_factory=dict)
    resolution: float = 1e-3


def default_markov_priors(stresses) -> dict[str, dict]:
    """Weakly informative priors; sigma0 (kPa) centred on the median stress of the series."""
    ln = lambda mu, s: {"dist": "LogNormal", "mu": float(mu), "sigma": float(s)}
    return {"m": ln(math.log(4.0), 0.5), "sigma0": ln(math.log(np.median(stresses)), 1.5),
            "a": ln(math.log(0.5), 1.0), "b": ln(0.0, 0.75),
            "k_c": {"dist": "Normal", "mu": 0.0, "sigma": 0.01},
            "concentration": ln(math.log(1000.0), 1.5)}


def class_data(curves, spec: MarkovSpec, source=None):
    """Class sizes, stresses, observed units per class and the initial fractions.

    All curves must share one sieve set (the classes) whose top is the grading's dmax.
    """
    sizes = curves[0].size_mm
    for c in curves:
        if c.size_mm.shape != sizes.shape or not np.allclose(c.size_mm, sizes):
            raise DataError(f"sample '{c.sample}' has another sieve set; the chain's size "
                            "classes need one sieve set for every curve", source)
    keep = sizes <= spec.d_max * (1 + 1e-9)
    class_sizes = sizes[keep]
    if not np.isclose(class_sizes[-1], spec.d_max):
        raise DataError(f"the sieve set must include the grading's top size d_max = "
                        f"{spec.d_max} mm (it has {class_sizes.tolist()})", source)
    stresses = []
    for c in curves:
        s = c.metadata.get(spec.stress_column)
        if not isinstance(s, float) or not s > 0:
            raise DataError(f"sample '{c.sample}' needs a stress {spec.stress_column} > 0 "
                            f"(kPa), got {s!r}", source, column=spec.stress_column)
        stresses.append(s)
    stresses = np.array(stresses)
    if np.unique(stresses).size != stresses.size:
        raise DataError(f"repeated {spec.stress_column} {sorted(stresses.tolist())}", source,
                        column=spec.stress_column)
    n_units = int(round(1.0 / spec.resolution))
    cum = np.array([np.round(c.passing[keep] / spec.resolution) for c in curves], int)
    cum[:, -1] = n_units
    units = np.diff(cum, axis=1, prepend=0)          # (S, K) fine -> coarse, class 1 = pan side
    return class_sizes, stresses, units, _initial_fractions(class_sizes, spec)


def _initial_fractions(class_sizes, spec):
    if spec.initial_fractions is not None:
        f = np.asarray(spec.initial_fractions, float)
        if f.shape != class_sizes.shape or abs(f.sum() - 1) > 1e-9 or np.any(f < 0):
            raise SceneError(f"initial_fractions must be {class_sizes.size} non-negative "
                             "fractions summing to 1 (fine -> coarse)", key="markov.initial")
        return f
    lower = np.concatenate([[0.0], class_sizes[:-1]])
    overlap = np.clip(np.minimum(class_sizes, spec.d_max) - np.maximum(lower, spec.d_min), 0, None)
    if overlap.sum() <= 0:
        raise SceneError("no class lies inside the initial grading d_min-d_max", key="markov")
    return overlap / overlap.sum()


def _sequential(units):
    """Sieving-order beta-binomial layout: units retained in class k given the units in
    classes <= k; the finest class is the remainder (no term)."""
    above = np.cumsum(units, axis=1)
    return units[:, 1:], above[:, 1:]


def build_markov_model(curves, spec: MarkovSpec, source=None):
    """The PyMC model (coords ``sample``, ``size_class``) and its data."""
    from .._arviz import az  # noqa: F401  (imported before pymc: silences its notice)
    import pymc as pm

    from .._math import pytensor_namespace

    xp = pytensor_namespace()
    class_sizes, stresses, units, initial = class_data(curves, spec, source)
    order = np.argsort(stresses)
    priors = {**default_markov_priors(stresses), **{k: dict(v) for k, v in spec.priors.items()}}
    bad = set(spec.priors) - set(priors)
    if bad:
        raise SceneError(f"no parameter {sorted(bad)}; parameters: {sorted(priors)}", source,
                         "priors")
    coords = {"sample": [c.sample for c in curves], "size_class": class_sizes[1:],
              "size_class_all": class_sizes}
    with pm.Model(coords=coords) as model:
        params = {name: make_prior(name, priors[name], None, source) for name in _FREE}
        params["k_c"] = (make_prior("k_c", priors["k_c"], None, source) if spec.infer_k_c
                         else spec.k_c)
        params.update({"d0": spec.d0, "xi": spec.xi, "e0": spec.e0, "d_min": spec.d_min,
                       "d_max": spec.d_max})
        conc = make_prior("concentration", priors["concentration"], None, source)
        fractions = psd_after_compression(initial, class_sizes, stresses[order], params, xp)
        rows = [None] * len(curves)
        for t, i in enumerate(order):
            rows[i] = fractions[t]
        p = xp.maximum(pm.math.stack(rows), _FLOOR)           # (S, K)
        pm.Deterministic("class_fraction", p, dims=("sample", "size_class_all"))
        below = xp.maximum(pm.math.cumsum(p, axis=1)[:, :-1], _FLOOR)
        retained, units_above = _sequential(units)
        pm.BetaBinomial("retained", alpha=conc * p[:, 1:], beta=conc * below, n=units_above,
                        observed=retained, dims=("sample", "size_class"))
    return model, (class_sizes, stresses, units, initial)


def calibrate_markov(curves, spec: MarkovSpec, sampler: SamplerSettings = SamplerSettings(),
                     source: str | None = None):
    """Calibrate m, sigma0, a, b (and k_c) on PSDs after 1D compression; InferenceData.

    Adds ``constant_data`` (class sizes, stresses, initial fractions) and the
    posterior-predictive passing curves at every measured stress (``passing``, dims
    sample, size_class_all) drawn from the Dirichlet-multinomial.
    """
    import xarray as xr

    from .sieve import simulate_passing

    model, (class_sizes, stresses, units, initial) = build_markov_model(curves, spec, source)
    idata = sampler.sample(model)
    post = idata.posterior
    frac = post["class_fraction"].values
    rep = simulate_passing(frac, post["concentration"].values[..., None], spec.resolution,
                           sampler.random_seed + 1)
    idata.add_groups(posterior_predictive=xr.Dataset({"passing": xr.DataArray(
        np.concatenate([rep, np.ones(rep.shape[:-1] + (1,))], axis=-1),
        dims=("chain", "draw", "sample", "size_class_all"),
        attrs={"long_name": "replicated passing fraction at the class upper sizes",
               "units": "1"})}, coords={"sample": post["sample"],
                                        "size_class_all": class_sizes}))
    idata.add_groups(constant_data=xr.Dataset({
        "stress": ("sample", stresses, {"long_name": "vertical stress", "units": "kPa"}),
        "initial_fraction": ("size_class_all", initial,
                             {"long_name": "initial retained fraction", "units": "1"}),
        "passing_obs": (("sample", "size_class_all"), np.cumsum(units, axis=1) / units.sum(1)[:, None],
                        {"long_name": "observed passing fraction", "units": "1"})},
        coords={"sample": post["sample"], "size_class_all": class_sizes}))
    for name, units_ in (("m", "1"), ("sigma0", "kPa"), ("a", "1"), ("b", "1"),
                         ("concentration", "1"), ("k_c", "1")):
        if name in post:
            post[name].attrs["units"] = units_
    post["size_class_all"].attrs.update({"long_name": "class upper size", "units": "mm"})
    post.attrs.update({f"spec_{k}": str(v) for k, v in vars(spec).items()})
    return idata


def simulate_compression(class_sizes, stresses, params, initial, concentration=2000.0,
                         resolution=1e-3, random_seed=None, names=None,
                         stress_column: str = "stress_kPa"):
    """Synthetic sieve curves after 1D compression at each stress (kPa) from the chain,
    with Dirichlet-multinomial noise; returns SieveCurves with the stress in the
    metadata column ``stress_column``."""
    from ..io import sieve_curve
    from .sieve import simulate_passing

    order = np.argsort(stresses)
    frac = psd_after_compression(initial, class_sizes, np.asarray(stresses, float)[order], params)
    rng = np.random.default_rng(random_seed)
    curves = [None] * len(stresses)
    for t, i in enumerate(order):
        passing = simulate_passing(np.clip(frac[t], _FLOOR, None), concentration,
                                   resolution, rng)
        name = names[i] if names else f"sigma_v={stresses[i]:g}kPa"
        curves[i] = sieve_curve(class_sizes, np.append(passing, 1.0), sample=name,
                                metadata={stress_column: float(stresses[i])})
    return curves
