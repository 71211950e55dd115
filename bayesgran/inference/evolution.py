"""Joint calibration of a PSD series in which lambda_p and kappa_p follow evolution laws.

Instead of fitting each curve on its own, the curves of one material at increasing
load (stress, strain, input work, plastic work or Br*) enter ONE PyMC model: each
curve's ``lambda_p`` and ``kappa_p`` are the law's value at the curve's load, and
the law parameters are what is calibrated (laws: :mod:`bayesgran.evolution.laws`).
The sieve likelihood is the same Dirichlet-multinomial as for single curves.

The load of each curve is read from a metadata column of the data file (e.g.
``stress_kPa``), times ``scale`` to put it in the law's units (e.g. 0.001 for MPa).
With ``group`` naming a metadata column (e.g. the initial grading), the parameters
of a law with ``per_group = True`` get one value per group (dim ``group``) while the
others are shared, which is how the thesis' finding "the kappa_p law does not depend
on the initial grading, the lambda_p law does" is expressed.

A law value that leaves the parameter's support (lambda_p <= 0, kappa_p <= 0) makes
the log-density -inf through a named potential (``law_support``), never NaN.

Predictions at loads that were not observed (``predict_at``) are added to the
InferenceData: law values ``lambda_p_law``, ``kappa_p_law`` (dims ``load``), the model
curve ``passing_law`` (``load, size``) in the posterior group and replicated sieve
analyses ``passing_law_grid`` in the posterior predictive (at its thinned draws, float32,
as the calibration's own, :func:`~.calibrate.thinned_draws`); the law values on a fine
load grid (dim ``law_load``) as ``lambda_p_law_curve``, ``kappa_p_law_curve``.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import xarray as xr

from .._math import pytensor_namespace
from ..errors import DataError, SceneError
from ..evolution.laws import get_law, lambda_initial_uniform
from .calibrate import build_model, calibrate
from .psd_spec import CalibrationSpec
from .sampler import SamplerSettings
from .priors import make_prior
from .psd_spec import EvolutionSpec, LawSpec, default_law_priors
from .sieve import class_probabilities, grid_floor, sieve_arrays, simulate_passing

__all__ = ["LawSpec", "EvolutionSpec", "series_loads", "build_series_model",
           "calibrate_series", "law_priors", "law_values"]

_TARGETS = ("lambda_p", "kappa_p")
_LAW_UNITS = {"a": "1", "b": "1", "c": "1", "r": "1/{}", "lambda_initial": "1",
              "ultimate_ratio": "1", "lambda_ultimate": "1", "alpha_lambda": "1",
              "w_vr": "{}"}  # units of the law parameters ({} = the load's units)


_FIXED_DEFAULTS = {"power_work": {"w_ref": 1.0}, "b_lambda_work": {"pr": 1.0}}


def series_loads(curves, evo: EvolutionSpec, source=None) -> np.ndarray:
    """Each curve's load in the law's units; refuses missing, negative or repeated loads."""
    loads = []
    for curve in curves:
        value = curve.metadata.get(evo.covariate)
        if not isinstance(value, float) or not math.isfinite(value):
            raise DataError(f"sample '{curve.sample}' has no numeric '{evo.covariate}' "
                            f"(got {value!r}); the evolution law needs each curve's load",
                            source, column=evo.covariate)
        if value < 0:
            raise DataError(f"sample '{curve.sample}': load {evo.covariate} = {value:g} is "
                            "negative", source, column=evo.covariate)
        loads.append(value * evo.scale)
    loads = np.array(loads)
    groups = _groups(curves, evo)
    for g in set(groups):
        in_group = loads[[i for i, x in enumerate(groups) if x == g]]
        if np.unique(in_group).size != in_group.size:
            raise DataError(f"repeated {evo.covariate} in one series (group {g})"
                            f": {sorted(in_group.tolist())}; give each load once (or a group "
                            "column to tell the series apart)", source, column=evo.covariate)
    return loads


def _groups(curves, evo):
    if evo.group is None:
        return ["all"] * len(curves)
    missing = [c.sample for c in curves if evo.group not in c.metadata]
    if missing:
        raise DataError(f"samples {missing} have no '{evo.group}' (the group column)",
                        column=evo.group)
    return [str(c.metadata[evo.group]) for c in curves]


def _fixed(law, law_spec: LawSpec, rd=None):
    """Fixed law parameters: defaults, the spec's values, lambda_initial from RD (array)."""
    fixed = {**_FIXED_DEFAULTS.get(law.name, {}), **law_spec.fixed}
    if law_spec.lambda_initial_from_rd:
        fixed["lambda_initial"] = lambda_initial_uniform(rd)
    return fixed


def curve_rd(curves, source=None) -> np.ndarray:
    """RD = dmax/dmin of each curve's initial grading, from its ``rd`` metadata column."""
    rd = np.array([c.metadata.get("rd", np.nan) for c in curves], dtype=object)
    bad = [c.sample for c, v in zip(curves, rd) if not isinstance(v, float) or not v > 1.0]
    if bad:
        raise DataError(f"samples {bad} need a numeric rd > 1 (dmax/dmin of the initial "
                        "grading) for lambda_initial from T6.5", source, column="rd")
    return rd.astype(float)


def law_priors(law_spec: LawSpec, loads, source, prefix, rd=None):
    """``(law, fixed, priors)`` of one PSD parameter's law: its fixed parameters
    (:func:`_fixed`) and the prior specs of the free ones (the defaults of
    :func:`default_law_priors` at the series' ``loads``, overridden by the scene's),
    in the law's order."""
    law = get_law(law_spec.law, prefix)
    if law_spec.lambda_initial_from_rd and "lambda_initial" not in law.params:
        raise SceneError(f"law '{law.name}' has no lambda_initial to take from RD", source,
                         f"evolution.{prefix}.lambda_initial_from_rd")
    defaults = default_law_priors(law.name, loads)
    fixed = _fixed(law, law_spec, rd)
    priors = {p: v for p, v in defaults.items() if p not in fixed}
    for name, prior in law_spec.priors.items():
        if name not in priors:
            raise SceneError(f"law '{law.name}' has no free parameter '{name}'; free: "
                             f"{list(priors)}", source, f"evolution.{prefix}.priors.{name}")
        priors[name] = dict(prior)
    return law, fixed, priors


def _law_params(law_spec: LawSpec, loads, source, prefix, rd, group_index):
    """One law's parameters per curve: PyMC variables for the free ones, floats or
    per-curve arrays for the fixed ones (``lambda_initial`` from RD is per curve)."""
    import pymc as pm

    law, fixed, priors = law_priors(law_spec, loads, source, prefix, rd)
    dims = "group" if law_spec.per_group else None
    rvs = {name: make_prior(f"{prefix}_{name}", prior, dims, source)
           for name, prior in priors.items()}
    params = {**fixed, **{k: v[group_index] if law_spec.per_group else v
                          for k, v in rvs.items()}}
    if "ultimate_ratio" in rvs:
        params["lambda_ultimate"] = params["lambda_initial"] * params["ultimate_ratio"]
        from_rd = law_spec.lambda_initial_from_rd
        first = np.unique(group_index, return_index=True)[1]
        li_group = fixed["lambda_initial"][first] if from_rd else rvs["lambda_initial"]
        pm.Deterministic(f"{prefix}_lambda_ultimate", li_group * rvs["ultimate_ratio"],
                         dims="group" if law_spec.per_group or from_rd else None)
    return law, params


def _covariate_check(law, loads, source, target, evo):
    if law.covariate in law.positive_covariate and np.any(loads <= 0):
        raise DataError(f"law '{law.name}' of {target} needs {evo.covariate} > 0 for every "
                        f"curve (it diverges at 0); leave the unloaded curve out",
                        source, column=evo.covariate)


def law_builder(curves, evo: EvolutionSpec, source=None):
    """The ``psd_params`` builder for :func:`~bayesgran.inference.calibrate.build_model`."""
    loads = series_loads(curves, evo, source)
    groups = _groups(curves, evo)
    levels = sorted(set(groups))
    group_index = np.array([levels.index(g) for g in groups])
    if any(ls.per_group for ls in evo.laws.values() if ls) and evo.group is None:
        raise SceneError("per_group laws need a group column", source, "evolution.group")
    needs_rd = any(ls.lambda_initial_from_rd for ls in evo.laws.values() if ls)
    rd = curve_rd(curves, source) if needs_rd else None
    if rd is not None:
        for level in levels:
            if np.unique(rd[group_index == levels.index(level)]).size > 1:
                raise DataError(f"curves of group '{level}' have different rd; one initial "
                                "grading per group", source, column="rd")

    def build(psd, spec, priors, source_):
        import pymc as pm

        xp = pytensor_namespace()
        theta = {}
        for target in psd.params:
            law_spec = evo.laws.get(target)
            if law_spec is None:
                shared = target in spec.shared
                theta[target] = make_prior(target, priors[target],
                                           None if shared else "sample", source_)
                continue
            law, params = _law_params(law_spec, loads, source_, target, rd, group_index)
            _covariate_check(law, loads, source_, target, evo)
            value = law(loads, params, xp)
            pm.Potential(f"{target}_law_support",
                         xp.where(value > 0, 0.0, -np.inf).sum())
            theta[target] = pm.Deterministic(target, xp.maximum(value, 1e-12), dims="sample")
        return theta

    return build, {"group": levels}, loads


def _independent_only(spec, evo):
    """The spec for the PSD parameters without a law (their priors stay per curve)."""
    return replace(spec, shared=tuple(s for s in spec.shared if s not in evo.laws))


def law_values(posterior, evo: EvolutionSpec, loads, group: str | None = None, rd=None):
    """Posterior draws of each law's value at ``loads`` (law units), dims (chain, draw, load).

    ``group`` picks the group's parameters of per-group laws; ``rd`` is the group's RD
    when ``lambda_initial`` comes from T6.5.
    """
    out = {}
    for target, law_spec in evo.laws.items():
        if law_spec is None:
            continue
        law = get_law(law_spec.law, target)
        fixed = _fixed(law, law_spec, rd)
        params = {}
        for name in law.params:
            if name in fixed:
                params[name] = float(fixed[name])
                continue
            var = posterior[f"{target}_{name}"]
            if "group" in var.dims:
                var = var.sel(group=group)
            params[name] = var.values[..., None]
        out[target] = law(np.asarray(loads, float), params)
    return out


def _add_predictions(idata, curves, spec, evo, arr, random_seed):
    """Law values, model curves and replicated analyses at ``evo.predict_at`` per group."""
    post = idata.posterior
    loads_obs = series_loads(curves, evo)
    loads = np.asarray(evo.predict_at if evo.predict_at is not None
                       else np.linspace(loads_obs.min(), loads_obs.max(), 25), float)
    psd = spec.psd_model()
    grid = np.asarray(idata.predictions["size"].values)
    kept = np.isin(post["draw"].values, idata.posterior_predictive["draw"].values)
    groups = _groups(curves, evo)
    levels = sorted(set(groups))
    needs_rd = any(ls.lambda_initial_from_rd for ls in evo.laws.values() if ls)
    rd_all = curve_rd(curves) if needs_rd else np.full(len(curves), np.nan)
    top = 1.1 * max(loads_obs.max(), loads.max())
    positive = np.concatenate([loads_obs, loads])
    positive = positive[positive > 0]
    if any(ls.law != "exponential" for ls in evo.laws.values() if ls) and positive.size:
        # laws in work or Br* are not defined (or diverge) at zero: log-spaced grid
        fine = np.geomspace(0.5 * positive.min(), top, 61)
    else:
        fine = np.linspace(0.0, top, 61)
    law_draws, law_curves, curve_draws, reps = {}, {}, [], []
    noise = post["concentration"].values
    noise = noise if noise.ndim == 2 else noise.mean(axis=-1)
    rng = np.random.default_rng(random_seed)
    for level in levels:
        members = [i for i, g in enumerate(groups) if g == level]
        values = law_values(post, evo, loads, level, rd_all[members[0]])
        for target, v in values.items():
            law_draws.setdefault(target, []).append(v)
        for target, v in law_values(post, evo, fine, level, rd_all[members[0]]).items():
            law_curves.setdefault(target, []).append(v)
        if set(values) != set(psd.params):
            continue  # a parameter without a law: no curve prediction at new loads
        theta = {t: v[..., None] for t, v in values.items()}
        dmax = float(arr.dmax[members].max())
        curve_draws.append(psd.cdf(grid, theta, dmax))
        floor = grid_floor(spec.floor, arr.n_classes[members].mean(), grid.size)
        kept_theta = {t: v[:, kept] for t, v in theta.items()}   # the predictive draws
        reps.append(simulate_passing(class_probabilities(psd, kept_theta, grid, dmax, floor),
                                     noise[:, kept, None], arr.resolution, rng))
    dims = ("chain", "draw", "group", "load")
    coords = {"group": levels, "load": loads}
    for target, v in law_draws.items():
        post[f"{target}_law"] = xr.DataArray(
            np.stack(v, axis=2), dims=dims, coords=coords,
            attrs={"long_name": f"{target} from its evolution law", "units": "1"})
    for target, v in law_curves.items():
        post[f"{target}_law_curve"] = xr.DataArray(
            np.stack(v, axis=2), dims=("chain", "draw", "group", "law_load"),
            coords={"group": levels, "law_load": fine},
            attrs={"long_name": f"{target} from its evolution law (fine load grid)",
                   "units": "1"})
    post["law_load"].attrs.update({"long_name": evo.covariate, "units": evo.units})
    if curve_draws:
        post["passing_law"] = xr.DataArray(
            np.stack(curve_draws, axis=2), dims=dims + ("size",),
            coords={**coords, "size": grid},
            attrs={"long_name": "model passing fraction at the law's load", "units": "1"})
        idata.posterior_predictive["passing_law_grid"] = xr.DataArray(
            np.stack(reps, axis=2).astype(np.float32), dims=dims + ("size",),
            coords={**coords, "size": grid, "draw": post["draw"].values[kept]},
            attrs={"long_name": "replicated passing fraction at the law's load", "units": "1"})
    post["load"].attrs.update({"long_name": evo.covariate, "units": evo.units})


def _checked(curves, evo, spec, source):
    if spec.model != "tong":
        raise SceneError(f"evolution laws are written for the Tong model, got '{spec.model}'",
                         source, "model.psd")
    for target in evo.laws:
        if target not in _TARGETS:
            raise SceneError(f"evolution laws apply to {_TARGETS}, got '{target}'", source,
                             f"evolution.{target}")
    build, coords, loads = law_builder(curves, evo, source)
    return build, coords, loads, _independent_only(spec, evo)


def build_series_model(curves, evo: EvolutionSpec, spec: CalibrationSpec = CalibrationSpec(),
                       source: str | None = None):
    """The PyMC model of :func:`calibrate_series` without sampling (for validation)."""
    build, coords, _, spec = _checked(curves, evo, spec, source)
    return build_model(curves, spec, source, psd_params=build, coords=coords)


def calibrate_series(curves, evo: EvolutionSpec, spec: CalibrationSpec = CalibrationSpec(),
                     sampler: SamplerSettings = SamplerSettings(), source: str | None = None):
    """Calibrate a PSD series with evolution laws in one PyMC model (Tong model).

    Returns the InferenceData of :func:`~bayesgran.inference.calibrate.calibrate` with
    the law parameters (``<target>_<param>``), the per-curve ``lambda_p``/``kappa_p``
    they imply, ``load`` of each curve in ``constant_data`` and the predictions at
    ``evo.predict_at`` (see the module docstring).
    """
    build, coords, loads, spec = _checked(curves, evo, spec, source)
    idata = calibrate(curves, spec, sampler, source, psd_params=build, coords=coords)
    arr = sieve_arrays(curves, spec.dmax_mm, spec.resolution, source)
    if evo.group is not None:
        idata.posterior.attrs["evolution_group"] = evo.group
    idata.constant_data["group"] = xr.DataArray(
        np.array(_groups(curves, evo)), dims="sample",
        attrs={"long_name": evo.group or "one series", "units": ""})
    for name in idata.posterior.data_vars:
        target, _, param = name.partition("_p_")
        if target in ("lambda", "kappa") and param in _LAW_UNITS:
            idata.posterior[name].attrs["units"] = _LAW_UNITS[param].format(evo.units or "load")
    idata.constant_data["load"] = xr.DataArray(
        loads, dims="sample", attrs={"long_name": evo.covariate, "units": evo.units})
    _add_predictions(idata, curves, spec, evo, arr, sampler.random_seed + 2)
    return idata
