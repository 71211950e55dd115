"""Bayesian calibration of the Weibull particle strength on single-particle crushing tests.

Likelihood. The strength of a particle of size ``d`` is Weibull with shape ``m`` and
scale ``sigma0 h(C) (d/d0)^(-3/m)`` (T2.12 with the size effect T2.46; h(C) of T5.10
only when the data carry a ``coordination`` column). Each particle contributes one
term, in log space (:func:`bayesgran.strength.weibull.log_likelihood`):

- a broken particle, the log density of its failure stress ``F / d^2``;
- an unbroken particle (the machine's force limit, or a test stopped early), its
  log survival at the largest stress applied: right-censoring, not a failure at
  that stress and not a discarded test.

The observed variable ``stress`` (MPa) is a ``pm.CustomDist`` whose logp is that
function on the PyTensor namespace, with the ``broken`` mask and the sizes passed as
parameters, so ``log_likelihood`` holds one term per particle (dim ``particle``) and
PSIS-LOO works per particle.

Reference size. ``d0`` is fixed, not inferred (``sigma0`` and ``d0`` are not
separately identifiable: only ``sigma0 d0^(3/m)`` enters). Default: the median
particle size of the data, where ``sigma0`` is best determined and least correlated
with ``m``. Give ``d0_mm`` to report ``sigma0`` at another size, e.g. a published one.

Default priors (weakly informative on the log scale; override with
``StrengthSpec.priors``, same spec form as :mod:`bayesgran.inference.priors`):

======  ===============================================  ==============================
name    default prior                                    central 95 %
======  ===============================================  ==============================
m       LogNormal(mu=ln 3, sigma=0.75)                   0.69 - 13 (sands 2-10, glass ~8)
sigma0  LogNormal(mu=ln(s_med / h_ref), sigma=1.5) [MPa] s_med/19 - 19 s_med (/ h_ref)
k_c     Normal(mu=0.25, sigma=0.25)                      -0.24 - 0.74 (printed value 1/4)
xi      Uniform(lower=0.5, upper=1.0)                    shape factor, 1 = sphere
======  ===============================================  ==============================

``s_med`` is the median Jaeger stress of all particles (broken or not); ``h_ref`` is
h(C) at the median coordination number with ``StrengthSpec.k_c`` and ``StrengthSpec.xi``
(1 without a coordination column). ``k_c`` and ``xi`` are inferred only when
listed in ``StrengthSpec.infer`` and the data have a coordination column; otherwise
they are fixed at ``StrengthSpec.k_c`` (1/4) and ``StrengthSpec.xi`` (1).
Note: ``xi`` multiplies ``sigma0`` everywhere, so crushing data alone cannot separate
them; its posterior is its prior, and ``sigma0 xi`` is what the data determine.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Mapping, Sequence

import numpy as np
import xarray as xr

from .._math import pytensor_namespace
from ..errors import DataError, SceneError
from ..io.crushing import CrushingTests, crushing_tests
from ..strength import weibull
from .sampler import SamplerSettings
from .priors import make_prior

__all__ = ["StrengthSpec", "build_strength_model", "calibrate_weibull", "default_priors",
           "reference_size", "simulate_crushing"]

_OPTIONAL = ("k_c", "xi")
_UNITS = {"m": "1", "sigma0": "MPa", "k_c": "1", "xi": "1"}
_LABELS = {"m": "Weibull modulus", "sigma0": "characteristic stress at d0",
           "k_c": "coordination exponent coefficient of h(C)", "xi": "particle shape factor"}


@dataclass(frozen=True)
class StrengthSpec:
    """What to calibrate on crushing tests.

    Parameters
    ----------
    d0_mm : float, optional
        Reference size, mm (fixed). Default: median particle size of the data.
    priors : mapping
        Prior specs overriding :func:`default_priors`, ``{"m": {"dist": ..., ...}}``.
    infer : sequence of str
        Coordination parameters to infer, a subset of ``("k_c", "xi")``; needs a
        ``coordination`` column.
    k_c, xi : float
        Values of the coordination parameters that are not inferred.
    sizes_mm : sequence of float, optional
        Sizes (mm) of the posterior characteristic strength; default: smallest, d0
        and largest size of the data.
    n_stress : int
        Points of the posterior survival curve's stress grid (log-spaced from half
        the smallest to twice the largest stress of the data).
    """

    d0_mm: float | None = None
    priors: Mapping[str, dict] = field(default_factory=dict)
    infer: Sequence[str] = ()
    k_c: float = 0.25
    xi: float = 1.0
    sizes_mm: Sequence[float] | None = None
    n_stress: int = 60


def _median_h(tests: CrushingTests, k_c: float, xi: float) -> float:
    if tests.coordination is None:
        return 1.0
    return float(np.exp(weibull.log_h(float(np.median(tests.coordination)), xi, k_c)))


def default_priors(tests: CrushingTests, k_c: float = 0.25, xi: float = 1.0) -> dict[str, dict]:
    """Default prior specs (table in the module docstring) for these data."""
    centre = math.log(float(np.median(tests.stress_MPa)) / _median_h(tests, k_c, xi))
    return {"m": {"dist": "LogNormal", "mu": math.log(3.0), "sigma": 0.75},
            "sigma0": {"dist": "LogNormal", "mu": centre, "sigma": 1.5},
            "k_c": {"dist": "Normal", "mu": 0.25, "sigma": 0.25},
            "xi": {"dist": "Uniform", "lower": 0.5, "upper": 1.0}}


def _check_spec(tests: CrushingTests, spec: StrengthSpec, source) -> None:
    unknown = sorted(set(spec.infer) - set(_OPTIONAL))
    if unknown:
        raise SceneError(f"can only infer {list(_OPTIONAL)} besides m and sigma0, got "
                         f"{unknown}", source, "strength.infer")
    if spec.infer and tests.coordination is None:
        raise SceneError(f"inferring {list(spec.infer)} needs a 'coordination' column in the "
                         "crushing data (h(C) is not used without one)", source,
                         "strength.infer")
    allowed = {"m", "sigma0", *spec.infer}
    for name in spec.priors:
        if name not in allowed:
            raise SceneError(f"no inferred parameter '{name}'; parameters: {sorted(allowed)}",
                             source, f"priors.{name}")
    if spec.d0_mm is not None and not (math.isfinite(spec.d0_mm) and spec.d0_mm > 0):
        raise SceneError(f"d0_mm must be a positive size in mm, got {spec.d0_mm!r}", source,
                         "strength.d0_mm")


def reference_size(tests: CrushingTests, spec: StrengthSpec) -> float:
    """``d0`` in mm: ``spec.d0_mm`` or the median particle size."""
    return float(spec.d0_mm) if spec.d0_mm is not None else float(np.median(tests.size_mm))


def build_strength_model(tests: CrushingTests, spec: StrengthSpec = StrengthSpec(),
                         source: str | None = None):
    """The PyMC model of crushing tests (coords ``particle``), see the module docstring."""
    import pymc as pm

    _check_spec(tests, spec, source or tests.path)
    xp = pytensor_namespace()
    d0 = reference_size(tests, spec)
    priors = default_priors(tests, spec.k_c, spec.xi)
    priors.update({name: dict(prior) for name, prior in spec.priors.items()})
    has_c = tests.coordination is not None

    def logp(value, broken, size, contacts, m, sigma0, k_c, xi):
        return weibull.log_likelihood(value, broken > 0.5, size, m, sigma0, d0,
                                      contacts if has_c else None, xi, k_c, xp)

    coords = {"particle": np.arange(len(tests))}
    with pm.Model(coords=coords) as model:
        theta = {name: make_prior(name, priors[name], source=source)
                 for name in ("m", "sigma0", *[p for p in _OPTIONAL if p in spec.infer])}
        k_c = theta.get("k_c", spec.k_c)
        xi = theta.get("xi", spec.xi)
        contacts = tests.coordination if has_c else np.full(len(tests), 2.0)
        pm.CustomDist("stress", tests.broken.astype(np.float64), tests.size_mm, contacts,
                      theta["m"], theta["sigma0"], k_c, xi, logp=logp,
                      observed=tests.stress_MPa, dims="particle")
    return model


def _attrs(long_name, units):
    return {"long_name": long_name, "units": units}


def _derived(idata, tests: CrushingTests, spec: StrengthSpec, d0: float):
    """Characteristic strength at a few sizes and the survival curve at the median size."""
    post = idata.posterior
    m, sigma0 = post["m"].values[..., None], post["sigma0"].values[..., None]
    k_c = post["k_c"].values[..., None] if "k_c" in post else spec.k_c
    xi = post["xi"].values[..., None] if "xi" in post else spec.xi
    c_ref = None if tests.coordination is None else float(np.median(tests.coordination))
    sizes = np.unique(np.asarray(spec.sizes_mm if spec.sizes_mm is not None else
                                 [tests.size_mm.min(), d0, tests.size_mm.max()], float))
    d_ref = float(np.median(tests.size_mm))
    stress = np.geomspace(0.5 * tests.stress_MPa.min(), 2.0 * tests.stress_MPa.max(),
                          spec.n_stress)
    where = "" if c_ref is None else f", coordination number {c_ref:g}"
    post["characteristic_strength"] = xr.DataArray(
        weibull.characteristic_strength(sizes, sigma0, d0, m, c_ref, xi, k_c),
        dims=("chain", "draw", "size"), coords={"size": sizes},
        attrs=_attrs(f"stress that 1/e of the particles of this size survive{where}", "MPa"))
    post["survival"] = xr.DataArray(
        weibull.survival(d_ref, stress, m, sigma0, d0, c_ref, xi, k_c),
        dims=("chain", "draw", "stress"), coords={"stress": stress},
        attrs=_attrs(f"survival probability of a {d_ref:g} mm particle (median size){where}",
                     "1"))
    post["size"].attrs.update(_attrs("particle size", "mm"))
    post["stress"].attrs.update(_attrs("Jaeger tensile stress F/d^2", "MPa"))
    for name in ("m", "sigma0", "k_c", "xi"):
        if name in post:
            post[name].attrs.update(_attrs(_LABELS[name], _UNITS[name]))
    post.attrs.update({"d0_mm": d0, "d_ref_mm": d_ref,
                       "coordination_ref": "none" if c_ref is None else c_ref})


def _constant_data(idata, tests: CrushingTests, spec: StrengthSpec, d0: float):
    particle = np.arange(len(tests))
    data = {"size_mm": ("particle", tests.size_mm, _attrs("particle size (platen gap)", "mm")),
            "force_N": ("particle", tests.force_N,
                        _attrs("peak force (broken) or largest force applied", "N")),
            "broken": ("particle", tests.broken.astype(np.int8),
                       _attrs("particle broke (1) or survived, right-censored (0)", "1"))}
    if tests.coordination is not None:
        data["coordination"] = ("particle", tests.coordination,
                                _attrs("coordination number C", "1"))
    if tests.sample:
        data["label"] = ("particle", np.array(tests.sample, dtype=str),
                         _attrs("particle label", "1"))
    cd = xr.Dataset(data, coords={"particle": particle})
    cd.attrs.update({"d0_mm": d0, "source": tests.path or "arrays",
                     **{f"spec_{k}": str(v) for k, v in asdict(spec).items()}})
    idata.add_groups(constant_data=cd)
    idata.observed_data["stress"].attrs.update(
        _attrs("Jaeger stress at failure (broken) or at the largest force (censored)", "MPa"))
    idata.log_likelihood["stress"].attrs.update(_attrs("pointwise log-likelihood", "1"))


def calibrate_weibull(tests: CrushingTests, spec: StrengthSpec = StrengthSpec(),
                      sampler: SamplerSettings = SamplerSettings(), source: str | None = None):
    """Calibrate the Weibull modulus ``m`` and characteristic stress ``sigma0`` with NUTS.

    Parameters
    ----------
    tests : CrushingTests
        From :func:`bayesgran.io.crushing.read_crushing_csv` or :func:`simulate_crushing`.
    spec : StrengthSpec
    sampler : SamplerSettings
    source : str, optional
        Scene file named in error messages.

    Returns
    -------
    arviz.InferenceData
        ``posterior`` (``m``, ``sigma0`` [MPa], ``k_c``/``xi`` if inferred,
        ``characteristic_strength`` (dims ``size``, MPa) and ``survival`` (dims
        ``stress``, at the median size); attrs ``d0_mm``, ``d_ref_mm``),
        ``log_likelihood`` and ``observed_data`` (``stress``, dim ``particle``),
        ``constant_data`` (``size_mm``, ``force_N``, ``broken``, ...) and
        ``sample_stats``.
    """

    model = build_strength_model(tests, spec, source)
    d0 = reference_size(tests, spec)
    idata = sampler.sample(model)
    _derived(idata, tests, spec, d0)
    _constant_data(idata, tests, spec, d0)
    return idata


def simulate_crushing(n: int, sizes, m: float, sigma0: float, d0: float,
                      censor_stress=None, random_seed=None, *, censor_force_N=None,
                      coordination=None, xi: float = 1.0, k_c: float = 0.25,
                      metadata: dict | None = None,
                      allow_few_broken: bool = False) -> CrushingTests:
    """Synthetic crushing tests from known Weibull parameters.

    Each particle's strength is drawn from the Weibull law of
    :mod:`bayesgran.strength.weibull` (``X = scale * E^(1/m)``, ``E ~ Exp(1)``, scale
    ``sigma0 h (d/d0)^(-3/m)``). A particle whose strength exceeds the machine limit
    survives the test: it is recorded unbroken at the limit.

    Parameters
    ----------
    n : int
        Number of particles.
    sizes : float or array_like
        Particle sizes, mm: one value for all, or ``n`` values.
    m, sigma0, d0 : float
        Weibull modulus, characteristic stress (MPa) at the reference size ``d0`` (mm).
    censor_stress : float or array_like, optional
        Machine limit as a stress, MPa (scalar or per particle).
    random_seed : int or numpy.random.Generator, optional
    censor_force_N : float, optional
        Machine limit as a force, N (the stress limit is then ``F / d^2``); at most
        one of `censor_stress` and `censor_force_N`.
    coordination : float or array_like, optional
        Coordination numbers (> 1); None: two-platen tests without h(C).
    xi, k_c : float
        Coordination parameters (used only with `coordination`).
    metadata : dict, optional
        Stored in the result; the true parameters are added (``m_true``, ...).
    allow_few_broken : bool
        Return the tests even when fewer than 3 particles break (recovery studies:
        the likelihood is defined for them, a reader refuses them).

    Returns
    -------
    CrushingTests
        ``path=None``; ``force_N = stress d^2``.

    Raises
    ------
    DataError
        If fewer than 3 particles break (the limit is too low) and not
        `allow_few_broken`.
    """
    if censor_stress is not None and censor_force_N is not None:
        raise ValueError("give censor_stress or censor_force_N, not both")
    rng = np.random.default_rng(random_seed)
    size = np.broadcast_to(np.asarray(sizes, float), (n,)).copy()
    contacts = None if coordination is None else np.broadcast_to(
        np.asarray(coordination, float), (n,)).copy()
    scale = weibull.characteristic_strength(size, sigma0, d0, m, contacts, xi, k_c)
    strength = scale * rng.standard_exponential(n) ** (1.0 / m)
    if censor_force_N is not None:
        limit = censor_force_N / size**2
    elif censor_stress is not None:
        limit = np.broadcast_to(np.asarray(censor_stress, float), (n,))
    else:
        limit = np.full(n, np.inf)
    broken = strength <= limit
    stress = np.where(broken, strength, limit)
    truth = {"m_true": float(m), "sigma0_true_MPa": float(sigma0), "d0_true_mm": float(d0)}
    if contacts is not None:
        truth.update({"xi_true": float(xi), "k_c_true": float(k_c)})
    metadata = {**(metadata or {}), **truth}
    if allow_few_broken:
        return CrushingTests(size, stress * size**2, broken, contacts, metadata=metadata)
    try:
        return crushing_tests(size, stress * size**2, broken, contacts, metadata=metadata)
    except DataError as exc:
        raise DataError(f"simulated data unusable: {exc.rule}; raise the machine limit or n",
                        column=exc.column) from None
