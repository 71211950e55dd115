"""What the report shows, read from a results InferenceData alone.

Observed sieve curves (with the 100 % point at dmax), classical least-squares fits
of the same data, posterior summaries with convergence flags, grading indices read
from the raw sieve data, and the coverage of the posterior predictive intervals.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import partial
from itertools import product

import numpy as np

from .._arviz import ESS_MIN, RHAT_MAX, az
from ..inference.psd_checks import observed_points as _observed_points
from ..psd.fit import ClassicalFit, fit_least_squares
from ..psd.grading import PERCENTILES, sieve_indices
from ..psd.models import PSDModel, get_model

__all__ = ["RHAT_MAX", "ESS_MIN", "NOISE", "GRADING", "SummaryRow", "Coverage",
           "psd_model", "sample_labels", "sample_label", "psd_params", "noise_params",
           "grading_names", "grid_curves", "observed_points", "classical_fit", "summary_rows",
           "sieve_grading", "divergences", "coverage", "comparison_table"]

NOISE = ("concentration", "sigma_passing")
"""Noise parameters of the likelihoods (Dirichlet-multinomial, normal)."""
GRADING = (*PERCENTILES, "Cu", "Cc")
"""Grading indices stored in the posterior."""


def psd_model(idata) -> PSDModel:
    """The PSD model named by ``constant_data.attrs["spec_model"]`` (with Fredlund's dm)."""
    attrs = idata.constant_data.attrs
    name, dm = attrs["spec_model"], attrs.get("spec_fredlund_dm_mm")
    return get_model(name, dm=float(dm)) if name == "fredlund" and dm is not None \
        else get_model(name)


def sample_labels(idata) -> list[str]:
    """Labels of the sieve curves (the ``sample`` coordinate)."""
    return [str(s) for s in idata.constant_data["sample"].values]


def sample_label(idata, sample) -> str:
    """The label of ``sample``, given as a label or as a position (int)."""
    labels = sample_labels(idata)
    if isinstance(sample, (int, np.integer)) and str(sample) not in labels:
        return labels[sample]
    if str(sample) not in labels:
        raise KeyError(f"no sample {sample!r} in the results; samples: {labels}")
    return str(sample)


def psd_params(idata) -> list[str]:
    """PSD model parameters present in the posterior, in the model's order."""
    return [p for p in psd_model(idata).params if p in idata.posterior]


def noise_params(idata) -> list[str]:
    """The likelihood's noise parameter(s) present in the posterior."""
    return [p for p in NOISE if p in idata.posterior]


def grading_names(idata) -> list[str]:
    """Grading indices present in the posterior."""
    return [g for g in GRADING if g in idata.posterior]


def grid_curves(idata, name: str):
    """``passing_model`` or ``passing_grid`` (dims ..., sample, size): in ``predictions``,
    or where results written before the predictive groups were thinned kept them
    (``posterior`` and ``posterior_predictive``)."""
    for group in ("predictions", "posterior", "posterior_predictive"):
        if group in idata.groups() and name in idata[group]:
            return idata[group][name]
    raise KeyError(f"{name} is in no group of the result")


def observed_points(idata, sample) -> tuple[np.ndarray, np.ndarray, float]:
    """Observed sieve curve of one sample with the point ``(dmax, 1)`` appended
    (:func:`bayesgran.inference.psd_checks.observed_points`)."""
    return _observed_points(idata, sample_label(idata, sample))


def classical_fit(idata, sample) -> ClassicalFit | str:
    """Least-squares fit of the calibrated PSD model to one observed curve.

    Returns the :class:`~bayesgran.psd.fit.ClassicalFit`, or the reason (str) when
    the data do not allow a fit (e.g. fewer than 3 usable sieves).
    """
    size, passing, dmax = observed_points(idata, sample)
    n = size.size - np.isfinite(dmax)  # the sieves, without the (dmax, 1) point
    try:
        return fit_least_squares(psd_model(idata), size[:n], passing[:n],
                                 dmax if np.isfinite(dmax) else None)
    except ValueError as err:
        return str(err)


@dataclass(frozen=True)
class SummaryRow:
    """One scalar quantity of the posterior summary (a variable at one sample, or at one
    group for a law parameter; ``sample`` holds that coordinate label)."""

    var: str
    sample: str | None
    units: str
    long_name: str
    stats: dict[str, float]  # mean, sd, q5, q95, r_hat, ess_bulk, ess_tail

    @property
    def label(self) -> str:
        """``var`` or ``var[sample]``."""
        return self.var if self.sample is None else f"{self.var}[{self.sample}]"

    @property
    def bad_rhat(self) -> bool:
        """R-hat above :data:`RHAT_MAX`."""
        return bool(self.stats["r_hat"] > RHAT_MAX)

    @property
    def bad_ess(self) -> bool:
        """Bulk ESS below :data:`ESS_MIN`."""
        return bool(self.stats["ess_bulk"] < ESS_MIN)


_STATS = ("mean", "sd", "q5", "q95", "r_hat", "ess_bulk", "ess_tail")


def _cells(da):
    """``(label, selection)`` for every coordinate combination of ``da`` beyond
    ``metric`` (one ``(None, {})`` for a scalar quantity)."""
    dims = [d for d in da.dims if d != "metric"]
    if not dims:
        return [(None, {})]
    values = [[str(v) for v in da[d].values] for d in dims]
    return [(",".join(combo), dict(zip(dims, combo))) for combo in product(*values)]


def summary_rows(idata, var_names) -> list[SummaryRow]:
    """``az.summary`` of ``var_names``: mean, sd, 5 %/95 % quantiles, R-hat and ESS.

    One row per variable and sample (or group, for the law parameters of an evolution
    calibration); one row for a variable shared by all.
    """
    summary = az.summary(idata, var_names=list(var_names), kind="all", fmt="xarray",
                         round_to="none", extend=True,
                         stat_funcs={"q5": partial(np.quantile, q=0.05),
                                     "q95": partial(np.quantile, q=0.95)})
    rows = []
    for var in var_names:
        attrs = idata.posterior[var].attrs
        da = summary[var]
        for label, sel in _cells(da):
            cell = da.sel(sel)
            rows.append(SummaryRow(var, label, attrs.get("units", ""),
                                   attrs.get("long_name", ""),
                                   {k: float(cell.sel(metric=k)) for k in _STATS}))
    return rows


def sieve_grading(idata, sample, interp: str = "log") -> dict[str, float]:
    """Grading indices of the raw sieve curve (incl. the dmax point), interpolated
    between sieves by ``interp`` (:data:`bayesgran.psd.grading.INTERPOLATIONS`).

    NaN where the index lies outside the measured range (e.g. d10 when the finest
    sieve passes more than 10 %).
    """
    size, passing, _ = observed_points(idata, sample)
    return sieve_indices(size, passing, interp)


def divergences(idata) -> tuple[int, int] | None:
    """``(divergent transitions, draws)``, or None without ``sample_stats.diverging``."""
    if "sample_stats" not in idata.groups() or "diverging" not in idata.sample_stats:
        return None
    div = idata.sample_stats["diverging"]
    return int(div.sum()), int(div.size)


@dataclass(frozen=True)
class Coverage:
    """Observed passing vs the 5-95 % posterior predictive interval at one curve's sieves."""

    sample: str
    size_mm: np.ndarray
    observed: np.ndarray  # fraction
    low: np.ndarray       # 5 % predictive quantile, fraction
    high: np.ndarray      # 95 % predictive quantile, fraction

    @property
    def inside(self) -> np.ndarray:
        """Observed points inside their 90 % predictive interval (bounds included)."""
        return (self.low <= self.observed) & (self.observed <= self.high)


def coverage(idata, sample) -> Coverage:
    """Posterior predictive check of one curve on ``posterior_predictive.passing``."""
    label = sample_label(idata, sample)
    size = idata.constant_data["size_mm"].sel(sample=label).values
    obs = idata.observed_data["passing_obs"].sel(sample=label).values
    rep = idata.posterior_predictive["passing"].sel(sample=label)
    rep = rep.transpose(..., "sieve").values.reshape(-1, size.size)
    keep = np.isfinite(size) & np.isfinite(obs)
    low, high = np.quantile(rep[:, keep], [0.05, 0.95], axis=0)
    return Coverage(label, size[keep], obs[keep], low, high)


def comparison_table(idata):
    """The ``model_comparison`` group as an ``az.compare``-style DataFrame, or None.

    Rows are the PSD models (index), sorted by rank; a ``scale`` column is added
    (from the group's ``scale`` attribute, default ``"log"``) when absent.
    """
    if "model_comparison" not in idata.groups():
        return None
    ds = idata["model_comparison"]
    table = ds.to_dataframe()
    if "scale" not in table:
        table["scale"] = ds.attrs.get("scale", "log")
    if "warning" in table:
        table["warning"] = table["warning"].astype(bool)
    return table.sort_values("rank") if "rank" in table else table
