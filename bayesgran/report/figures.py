"""Report figures, drawn on :class:`matplotlib.figure.Figure` objects (no pyplot state).

The figures are rendered to PNG by :func:`png_bytes` and then dropped, so nothing
is left open in a pyplot figure registry.
"""

from __future__ import annotations

import io
import math
import warnings
from contextlib import contextmanager

import numpy as np
from matplotlib import MatplotlibDeprecationWarning
from matplotlib.figure import Figure
from matplotlib.ticker import FuncFormatter, LogLocator

from .._arviz import az
from .evolution import free_params, groups
from .results import (classical_fit, coverage, divergences, grid_curves, noise_params,
                      observed_points, sample_label, sample_labels)

__all__ = ["plot_psd_bands", "psd_figure", "trace_figure", "pair_figure", "ppc_figure",
           "compare_figure", "png_bytes"]

_BAND = "#2c7fb8"
_MEDIAN = "#08306b"
_OBS = "#d7301f"
_LSQ = "#f28e00"
_DPI = 110


def png_bytes(fig: Figure) -> bytes:
    """The figure as PNG."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=_DPI)
    return buf.getvalue()


@contextmanager
def _arviz_plotting():
    """Silence the one deprecation ArviZ 0.x triggers in matplotlib >= 3.11."""
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="Passing a dict or None as alias_mapping",
                                category=MatplotlibDeprecationWarning)
        yield


def _grid(n: int, width: float, height: float, max_cols: int = 3):
    """A constrained-layout figure with ``n`` panels (unused cells removed)."""
    cols = min(n, max_cols)
    rows = math.ceil(n / cols)
    fig = Figure(figsize=(width * cols, height * rows), layout="constrained")
    axes = fig.subplots(rows, cols, squeeze=False).ravel()
    for ax in axes[n:]:
        ax.remove()
    return fig, axes[:n]


def _plain(v, _pos=None) -> str:
    return f"{v:g}"


def _plain_2_5(v, _pos=None) -> str:
    """Label the minor ticks 2 and 5 of each decade."""
    return _plain(v) if round(v / 10 ** math.floor(math.log10(v) + 1e-9)) in (2, 5) else ""


def _size_axis(ax, low: float, high: float):
    """Log size axis (mm) from ``low`` to ``high``: plain tick labels (also at 2 and 5
    when under two decades), gridlines at the decades."""
    ax.set_xscale("log")
    ax.set_xlim(low, high)
    ax.xaxis.set_major_locator(LogLocator(base=10))
    ax.xaxis.set_major_formatter(FuncFormatter(_plain))
    if math.log10(high / low) < 2:
        ax.xaxis.set_minor_formatter(FuncFormatter(_plain_2_5))
    ax.grid(True, which="major", axis="x", color="0.55", lw=0.8)
    ax.grid(True, which="minor", axis="x", color="0.85", lw=0.5)
    ax.grid(True, which="major", axis="y", color="0.85", lw=0.5)
    ax.set_xlabel("particle size d (mm)")


def _draws_by_size(da, label, dim):
    """``da`` at one sample as a (draws, ``dim``) array."""
    return da.sel(sample=label).transpose(..., dim).values.reshape(-1, da.sizes[dim])


def plot_psd_bands(idata, sample, ax=None):
    """Observed sieve curve, posterior model curve, predictive bands and classical fit.

    Draws, on a semi-log axis of particle size (mm) against percent passing:
    the observed sieve points (plus 100 % at dmax), the posterior median of the
    noise-free model curve ``predictions.passing_model``, the 50 % and 90 % bands of
    the replicated curves ``predictions.passing_grid``, and the
    least-squares fit of the same model to the observed points alone (dashed).

    Parameters
    ----------
    idata : arviz.InferenceData
        Calibration results (``bayesgran.inference.calibrate``).
    sample : str or int
        Sample label (coordinate ``sample``) or position.
    ax : matplotlib.axes.Axes, optional
        Axes to draw on; default: a new figure.

    Returns
    -------
    matplotlib.axes.Axes
    """
    label = sample_label(idata, sample)
    if ax is None:
        ax = Figure(figsize=(6.4, 4.4), layout="constrained").add_subplot()
    model = grid_curves(idata, "passing_model")
    grid = grid_curves(idata, "passing_grid")
    bands = 100 * np.quantile(_draws_by_size(grid, label, "size"), [0.05, 0.25, 0.75, 0.95],
                              axis=0)
    size = grid["size"].values
    ax.fill_between(size, bands[0], bands[3], color=_BAND, alpha=0.2, lw=0,
                    label="90 % predictive band")
    ax.fill_between(size, bands[1], bands[2], color=_BAND, alpha=0.45, lw=0,
                    label="50 % predictive band")
    ax.plot(model["size"].values, 100 * np.median(_draws_by_size(model, label, "size"), axis=0),
            color=_MEDIAN, lw=1.8, label="posterior median (model)")
    fit = classical_fit(idata, label)
    if not isinstance(fit, str):
        ax.plot(size, 100 * fit.predict(size), "--", color=_LSQ, lw=1.6,
                label=f"least-squares fit (R² = {fit.r2:.4f})")
    d, p, _ = observed_points(idata, label)
    ax.plot(d, 100 * p, "o", color=_OBS, mec="white", mew=0.8, ms=6, zorder=5,
            clip_on=False, label="observed (incl. 100 % at dmax)")
    _size_axis(ax, min(size[0], d[0]) / 1.15, max(size[-1], d[-1]) * 1.15)
    ax.set_ylim(0, 100)
    ax.set_ylabel("percent passing (%)")
    ax.set_title(f"sample {label}")
    ax.legend(loc="upper left", fontsize=8, framealpha=0.9)
    return ax


def psd_figure(idata, labels=None) -> Figure:
    """:func:`plot_psd_bands` for every sample (or those of ``labels``), one panel each."""
    labels = sample_labels(idata) if labels is None else list(labels)
    fig, axes = _grid(len(labels), 5.6, 4.2)
    for ax, label in zip(axes, labels):
        plot_psd_bands(idata, label, ax=ax)
    return fig


def trace_figure(idata) -> Figure:
    """``az.plot_trace`` of the calibrated parameters (the PSD parameters, or the law
    parameters of an evolution calibration) and the noise parameter."""
    names = free_params(idata) + noise_params(idata)
    fig = Figure(figsize=(11, 2.3 * len(names)), layout="constrained")
    with _arviz_plotting():
        az.plot_trace(idata, var_names=names, axes=fig.subplots(len(names), 2, squeeze=False))
    return fig


def _first(idata, names) -> dict:
    """Coordinates selecting the first sample and the first group of ``names``."""
    post = idata.posterior
    dims = {d for n in names for d in post[n].dims}
    coords = {}
    if "sample" in dims:
        coords["sample"] = [sample_labels(idata)[0]]
    if "group" in dims:
        coords["group"] = [groups(idata)[0]]
    return coords


def pair_figure(idata) -> Figure:
    """``az.plot_pair`` of the calibrated parameters (:func:`trace_figure`) of the first
    sample (and group), with divergent transitions highlighted."""
    names = free_params(idata) + noise_params(idata)
    coords = _first(idata, names)
    side = max(len(names) - 1, 1)
    cell = 2.8 if side <= 3 else max(1.9, 11.0 / side)
    fig = Figure(figsize=(cell * side + 1.2, cell * side + 0.8), layout="constrained")
    axes = fig.subplots(side, side, squeeze=False)
    with _arviz_plotting():
        az.plot_pair(idata, var_names=names, coords=coords, kind="scatter",
                     divergences=divergences(idata) is not None,
                     ax=axes[0, 0] if side == 1 else axes, scatter_kwargs={"alpha": 0.3},
                     divergences_kwargs={"color": _OBS})
    where = ", ".join(f"{d} {v[0]}" for d, v in coords.items())
    fig.suptitle(f"pair plot{', ' + where if where else ''} (divergent transitions in red)")
    return fig


def ppc_figure(idata, labels=None) -> Figure:
    """Observed passing at each sieve against its 5-95 % posterior predictive interval,
    for every sample (or those of ``labels``)."""
    labels = sample_labels(idata) if labels is None else list(labels)
    fig, axes = _grid(len(labels), 5.0, 3.6)
    for ax, label in zip(axes, labels):
        cov = coverage(idata, label)
        inside = cov.inside
        ax.vlines(cov.size_mm, 100 * cov.low, 100 * cov.high, color=_BAND, lw=5, alpha=0.45,
                  label="5-95 % predictive interval")
        ax.plot(cov.size_mm[inside], 100 * cov.observed[inside], "o", color="k", ms=4,
                clip_on=False, label="observed, inside")
        if not inside.all():
            ax.plot(cov.size_mm[~inside], 100 * cov.observed[~inside], "X", color=_OBS,
                    ms=7, clip_on=False, label="observed, outside")
        _size_axis(ax, cov.size_mm[0] / 1.3, cov.size_mm[-1] * 1.3)
        ax.set_ylim(0, 100)
        ax.set_ylabel("percent passing (%)")
        ax.set_title(f"sample {label}: {inside.sum()} of {inside.size} inside")
        ax.legend(loc="upper left", fontsize=8)
    return fig


def compare_figure(table) -> Figure:
    """``az.plot_compare`` of a comparison table (pandas DataFrame as ``az.compare``,
    sorted by rank)."""
    fig = Figure(figsize=(7, 1.2 + 0.7 * len(table)), layout="constrained")
    with _arviz_plotting():
        az.plot_compare(table, plot_ic_diff=True, order_by_rank=False, legend=True,
                        ax=fig.add_subplot())
    return fig
