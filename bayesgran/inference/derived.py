"""Breakage indices and internal stability computed on posterior draws.

Every index of :mod:`bayesgran.psd.indices` is evaluated on the model curve of each
posterior draw (vectorised: one array operation per index, no loop over draws) and
stored back in the posterior group as ``index_<name>`` (dims chain, draw, sample),
next to the value from the raw sieve data in ``constant_data`` as
``index_<name>_sieve`` (dims sample). With an evolution law, the indices at the
predicted loads are stored as ``index_<name>_law`` (chain, draw, group, load).

The initial PSD P0 that most indices are measured from is one of:

- ``initial_sample``: a curve of the data set (e.g. the unsheared sample);
- ``initial_range_mm = (dmin, dmax)``: a uniform grading between two sizes, passing
  linear in d from 0 at dmin to 1 at dmax (the reading behind T6.5, so that its
  lambda_initial is this grading's lambda);
- ``initial_range_column``: the same, per curve, from a metadata column holding
  ``"dmin-dmax"`` in mm (e.g. ``initial_psd_mm = "0.3-0.425"``).

Internal stability (Kenney & Lau) is evaluated per draw on the Tong curve:
``stability_verdict`` (0 stable, 1 unstable, 2 undetermined) and ``min_hf`` in the
posterior, and the probability of instability per sample with its Monte Carlo error
(ESS of the unstable indicator) in ``posterior.attrs``.
"""

from __future__ import annotations

import numpy as np
import xarray as xr

from .._arviz import az
from ..errors import DataError, SceneError
from ..psd import indices as ix
from ..psd.stability import VERDICTS, kenney_lau
from .psd_spec import IndexSpec

__all__ = ["IndexSpec", "add_indices", "add_stability", "check_index_spec"]


def _range(text_or_pair, where):
    try:
        lo, hi = (map(float, text_or_pair.split("-")) if isinstance(text_or_pair, str)
                  else map(float, text_or_pair))
    except (ValueError, TypeError):
        raise DataError(f"{where}: an initial grading is 'dmin-dmax' in mm, got "
                        f"{text_or_pair!r}") from None
    if not 0 < lo < hi:
        raise DataError(f"{where}: initial grading needs 0 < dmin < dmax, got {lo}-{hi} mm")
    return lo, hi


def _uniform(d, lo, hi):
    """Uniform grading between lo and hi (mm): passing linear in d, as T6.5 assumes."""
    return np.clip((d - lo) / (hi - lo), 0.0, 1.0)


def _initial(curves, spec: IndexSpec, d, dmax):
    """P0 on the grid per curve, shape (n_curves, n_grid)."""
    if spec.initial_sample is not None:
        match = [c for c in curves if c.sample == spec.initial_sample]
        if not match:
            raise SceneError(f"initial_sample '{spec.initial_sample}' is not among the curves "
                             f"{[c.sample for c in curves]}", key="indices.initial_sample")
        c = match[0]
        p0 = ix.passing_from_sieves(c.size_mm, c.passing, d, dmax)
        return np.broadcast_to(p0, (len(curves), d.size))
    if spec.initial_range_mm is not None:
        lo, hi = _range(spec.initial_range_mm, "indices.initial_range_mm")
        return np.broadcast_to(_uniform(d, lo, hi), (len(curves), d.size))
    rows = []
    for c in curves:
        lo, hi = _range(c.metadata.get(spec.initial_range_column),
                        f"sample '{c.sample}', column '{spec.initial_range_column}'")
        rows.append(_uniform(d, lo, hi))
    return np.array(rows)


def check_index_spec(curves, spec: IndexSpec) -> None:
    """Fail before sampling if the initial PSD cannot be built for these curves."""
    d = np.geomspace(1e-3, 1e3, 8)
    _initial(curves, spec, d, None)


def _grid(curves, dmax, spec):
    sieves = np.concatenate([c.size_mm for c in curves])
    extra = [s for s in np.append(sieves, [ix.HARDIN_D_FINE, ix.BBI_D_LOW]) if s < dmax]
    return ix.log_grid(float(sieves.min()), dmax, spec.n_grid, extra=extra)


def _store(ds, name, value, dims, coords=None, suffix=""):
    ds[f"index_{name}{suffix}"] = xr.DataArray(
        value, dims=dims, coords=coords,
        attrs={"long_name": ix.DESCRIPTIONS[name], "units": ix.UNITS[name]})


def add_indices(idata, curves, spec: IndexSpec) -> list[str]:
    """Add every computable breakage index to ``idata`` (see the module docstring).

    Curves are processed in groups of equal dmax (one grid each). Returns the index
    names added.
    """
    post = idata.posterior
    samples = list(post["sample"].values)
    by_name = {c.sample: c for c in curves}
    dmaxes = idata.constant_data["dmax"].values
    names = set()
    for dmax in np.unique(dmaxes):
        members = [i for i, v in enumerate(dmaxes) if v == dmax]
        group_curves = [by_name[samples[i]] for i in members]
        d = _grid(group_curves, float(dmax), spec)
        p0 = _initial(group_curves, spec, d, float(dmax))
        theta = {k: post[k].values[..., members] for k in ("lambda_p", "kappa_p")}
        p_model = ix.passing_from_model("tong", theta, float(dmax), d)
        sizes = np.union1d(np.concatenate([c.size_mm for c in group_curves]), [float(dmax)])
        draws = ix.all_indices(d, p_model, p0, float(dmax), spec.du, sizes=sizes)
        p_obs = np.array([ix.passing_from_sieves(c.size_mm, c.passing, d, float(dmax))
                          for c in group_curves])
        observed = ix.all_indices(d, p_obs, p0, float(dmax), spec.du, sizes=sizes)
        for name, value in draws.items():
            full = post.get(f"index_{name}")
            arr = (np.full(post["lambda_p"].shape, np.nan) if full is None else full.values)
            arr[..., members] = value
            _store(post, name, arr, ("chain", "draw", "sample"))
            obs = idata.constant_data.get(f"index_{name}_sieve")
            obs_arr = np.full(len(samples), np.nan) if obs is None else obs.values
            obs_arr[members] = observed.get(name, np.nan)
            _store(idata.constant_data, name, obs_arr, ("sample",), suffix="_sieve")
            names.add(name)
    if "lambda_p_law" in post and "kappa_p_law" in post and "passing_law" in post:
        names |= _law_indices(idata, curves, spec)
    post.attrs["index_initial"] = str({k: v for k, v in vars(spec).items() if v is not None})
    return sorted(names)


def _law_indices(idata, curves, spec):
    """Indices of the law's PSD at the predicted loads, per group."""
    post = idata.posterior
    groups = list(post["group"].values)
    samples = list(post["sample"].values)
    dmaxes = idata.constant_data["dmax"].values
    out = {}
    for g_index, group in enumerate(groups):
        members = _group_members(idata, curves, group)
        group_curves = [c for c in curves if c.sample in members]
        dmax = float(max(dmaxes[samples.index(s)] for s in members))
        d = _grid(group_curves, dmax, spec)
        p0 = _initial(group_curves[:1], spec, d, dmax)[0]
        theta = {k: post[f"{k}_law"].values[:, :, g_index, :]
                 for k in ("lambda_p", "kappa_p")}
        values = ix.all_indices(d, ix.passing_from_model("tong", theta, dmax, d), p0, dmax,
                                spec.du)
        for name, v in values.items():
            out.setdefault(name, {})[g_index] = v
    shape = post["lambda_p_law"].values[:, :, 0, :].shape
    for name, per_group in out.items():  # NaN where a group's PSD does not allow the index
        v = [per_group.get(g, np.full(shape, np.nan)) for g in range(len(groups))]
        _store(post, name, np.stack(v, axis=2), ("chain", "draw", "group", "load"),
               suffix="_law")
    return set(out)


def _group_members(idata, curves, group):
    column = idata.posterior.attrs.get("evolution_group")
    if column is None:
        return [c.sample for c in curves]
    return [c.sample for c in curves if str(c.metadata.get(column)) == group]


def add_stability(idata) -> dict[str, float]:
    """Kenney & Lau verdict of every draw's Tong curve; returns P(unstable) per sample."""
    post = idata.posterior
    theta = {k: post[k].values for k in ("lambda_p", "kappa_p")}
    dmax = idata.constant_data["dmax"].values
    result = kenney_lau("tong", theta, dmax)
    dims = ("chain", "draw", "sample")
    post["stability_verdict"] = xr.DataArray(
        result.verdict.astype(np.int8), dims=dims,
        attrs={"long_name": "Kenney & Lau verdict: " + ", ".join(
            f"{i} {n}" for i, n in enumerate(VERDICTS)), "units": "1"})
    post["min_hf"] = xr.DataArray(result.min_hf, dims=dims,
                                  attrs={"long_name": "Kenney & Lau min H/F", "units": "1"})
    unstable = xr.DataArray(result.unstable.astype(float), dims=dims,
                            coords={"sample": post["sample"]})
    ess = az.ess(xr.Dataset({"u": unstable}))["u"].values
    p = unstable.mean(("chain", "draw")).values
    out = {}
    for s, p_s, e in zip(post["sample"].values, p, np.atleast_1d(ess)):
        se = float(np.sqrt(p_s * (1 - p_s) / e)) if np.isfinite(e) and e > 0 else 0.0
        out[str(s)] = float(p_s)
        post.attrs[f"p_unstable[{s}]"] = f"{p_s:.3f} +- {se:.3f} (MCSE, ESS {e:.0f})"
    return out
