"""Figures of breakage matrices and of the gradings they predict (matplotlib Axes API).

Both functions draw on an Axes the caller owns (``Figure().add_subplot()``; no pyplot
state) and take either a plain matrix or the InferenceData of
:func:`bayesgran.inference.matrix.calibrate_breakage_matrix`. Intervals are central
(equal-tailed) posterior intervals, 90 % by default.
"""

from __future__ import annotations

import numpy as np

from ..evolution.matrix import BreakageMatrix

__all__ = ["plot_breakage_matrix", "plot_mixture_predictions"]

_PP = "#9ecae1"      # replicate-level predictive band
_MEAN = "#2171b5"    # mean-composition band
_MEDIAN = "#08306b"
_PLUGIN = "#f28e00"
_MEASURED = "#d7301f"
_PUBLISHED = ("#6a3d9a", "#33a02c", "#b15928", "#e7298a")
_BIAS_NOTE = ("Known bias (thesis §4.4): a matrix\n"
              "measured on uniform samples always\n"
              "under-predicts the coarsest class of\n"
              "a mixture (coordination-number\n"
              "cushioning is missing): expect the\n"
              "measured value above these bands.")

_TITLES = {"theta": "mean breakage matrix θ", "T_replicate": "matrix of one new test"}


def _draws(idata, var):
    for group in ("posterior", "posterior_predictive"):
        if group in idata.groups() and var in idata[group]:
            return idata[group][var]
    raise KeyError(f"no variable '{var}' in the posterior or posterior predictive")


def _interval(da, prob):
    stacked = da.values.reshape((-1,) + da.shape[2:])
    lo, hi = np.quantile(stacked, [(1 - prob) / 2, (1 + prob) / 2], axis=0)
    return stacked.mean(axis=0), np.median(stacked, axis=0), lo, hi


def plot_breakage_matrix(ax, source, *, var: str = "theta", prob: float = 0.9,
                         classes=None, cmap: str = "YlGnBu", title: str | None = None,
                         colorbar: bool = True):
    """Heat map of a breakage matrix, the value (and interval) printed in each cell.

    Parameters
    ----------
    ax : matplotlib.axes.Axes
    source : BreakageMatrix, array ``(n, n)`` or InferenceData
        With an InferenceData, ``var`` (``"theta"``, the mean matrix, or
        ``"T_replicate"``, a new test's matrix) is summarised by its posterior mean,
        printed as ``"0.24\\n[0.22, 0.26]"`` with the central ``prob`` interval.
    classes : sequence of str, optional
        Labels; default the matrix's classes or the InferenceData coords.
    cmap, title, colorbar : appearance.

    Returns
    -------
    matplotlib.image.AxesImage
    """
    interval = None
    if isinstance(source, BreakageMatrix):
        mean, labels, name = source.values, source.classes, source.name
    elif hasattr(source, "groups"):
        da = _draws(source, var)
        mean, _median, lo, hi = _interval(da, prob)
        interval = (lo, hi)
        labels, name = tuple(da[da.dims[-1]].values.tolist()), var
    else:
        mean = np.asarray(source, float)
        labels, name = tuple(str(i + 1) for i in range(mean.shape[0])), "T"
    labels = tuple(classes) if classes is not None else labels
    n = mean.shape[0]
    below = np.tril(np.ones((n, n), bool))
    image = ax.imshow(np.ma.masked_where(~below, mean), cmap=cmap, vmin=0.0, vmax=1.0)
    ax.set_facecolor("0.93")
    size = 10 if n <= 5 else 8 if n <= 8 else 6
    for i in range(n):
        for j in range(i + 1):
            value = mean[i, j]
            if interval is None:
                text = f"{value:.3f}"
            elif interval[1][i, j] - interval[0][i, j] < 1e-12:
                text = f"{value:.2f}\n(fixed)"
            else:
                text = f"{value:.2f}\n[{interval[0][i, j]:.2f}, {interval[1][i, j]:.2f}]"
            ax.text(j, i, text, ha="center", va="center", fontsize=size,
                    color="white" if value > 0.55 else "black")
    ax.set_xticks(range(n), labels, rotation=30, ha="right")
    ax.set_yticks(range(n), labels)
    ax.set_xlabel("destination size class j (fine -> coarse)")
    ax.set_ylabel("parent size class i")
    ax.tick_params(length=0)
    for edge in range(n + 1):
        ax.axhline(edge - 0.5, color="white", lw=1.5)
        ax.axvline(edge - 0.5, color="white", lw=1.5)
    if title is None:
        what = _TITLES.get(name, name)
        title = (f"{what}: posterior mean [{100 * prob:g} % interval]" if interval is not None
                 else f"breakage matrix {name}")
    ax.set_title(title, fontsize=10)
    if colorbar:
        ax.figure.colorbar(image, ax=ax, shrink=0.85, label="mass fraction $t_{ij}$")
    return image


def plot_mixture_predictions(ax, idata, mixture: str, *, measured=None, prob: float = 0.9,
                             show_input: bool = False, note: bool = True):
    """Predicted output grading of one mixture, per size class, in percent.

    Draws, per class: the replicate-level predictive interval (``p_replicate``, a new
    test: wide light bar), the mean-composition interval (``p_mean``: narrow dark bar)
    and its median, the deterministic prediction with the mean replicate matrix
    (``p_plugin``, the thesis' method), any published predictions (``p_published``),
    measured values (``measured``, fractions 0-1, or ``p_measured`` of the
    InferenceData) and, in outline, the initial grading f. With ``note`` the
    coarsest class carries the thesis' under-prediction note.

    Returns the Axes.
    """
    pm_mean = _draws(idata, "p_mean").sel(mixture=mixture)
    labels = tuple(pm_mean["size_class"].values.tolist())
    n = len(labels)
    x = np.arange(n)
    cd = idata["constant_data"] if "constant_data" in idata.groups() else None
    handles = []
    if show_input and cd is not None and "f" in cd:
        handles.append(ax.bar(x, 100 * cd["f"].sel(mixture=mixture).values, width=0.9,
                              fill=False, edgecolor="0.7", ls="--", lw=1.0,
                              label="initial grading f"))
    if "p_replicate" in idata.posterior_predictive:
        _, _, lo, hi = _interval(_draws(idata, "p_replicate").sel(mixture=mixture), prob)
        handles.append(ax.bar(x, 100 * (hi - lo), bottom=100 * lo, width=0.56, color=_PP,
                              label=f"one new test, {100 * prob:g} % predictive"))
    _, median, lo, hi = _interval(pm_mean, prob)
    handles.append(ax.bar(x, 100 * (hi - lo), bottom=100 * lo, width=0.26, color=_MEAN,
                          label=f"mean composition f·θ, {100 * prob:g} %"))
    handles.append(ax.hlines(100 * median, x - 0.13, x + 0.13, color=_MEDIAN, lw=2.2,
                             label="posterior median of f·θ"))
    if cd is not None and "p_plugin" in cd:
        handles += ax.plot(x + 0.36, 100 * cd["p_plugin"].sel(mixture=mixture).values, "x",
                           color=_PLUGIN, ms=8, mew=2,
                           label="deterministic f·T̄, T̄ = mean replicate (T4.10)")
    if cd is not None and "p_published" in cd:
        pub = cd["p_published"].sel(mixture=mixture)
        shown = [m for m in pub["published_matrix"].values.tolist()
                 if np.isfinite(pub.sel(published_matrix=m).values).all()]
        for k, m in enumerate(shown):
            handles += ax.plot(x - 0.36 + 0.07 * (k - (len(shown) - 1) / 2),
                               100 * pub.sel(published_matrix=m).values, "D", ms=5,
                               color=_PUBLISHED[k % len(_PUBLISHED)],
                               label=f"thesis, printed (f·{m})")
    if measured is None and cd is not None and "p_measured" in cd:
        values = cd["p_measured"].sel(mixture=mixture).values
        measured = values if np.isfinite(values).all() else None
    if measured is not None:
        handles += ax.plot(x, 100 * np.asarray(measured, float), "o", color=_MEASURED, ms=8,
                           mfc="none", mew=2, label="measured")
    ax.set_xticks(x, labels)
    ax.set_xlabel("size class (fine -> coarse)")
    ax.set_ylabel("mass fraction after loading [%]")
    ax.set_xlim(-0.6, n - 0.4)
    ax.set_ylim(0, max(ax.get_ylim()[1], 1.0) * 1.08)
    ax.grid(True, axis="y", color="0.88", lw=0.6)
    ax.set_axisbelow(True)
    ax.set_title(f"{mixture}: predicted grading after loading", fontsize=10)
    ax.legend(handles=handles, fontsize=8, loc="upper left", bbox_to_anchor=(1.02, 1.0),
              frameon=False, borderaxespad=0.0)
    if note:
        ax.axvspan(n - 1.5, n - 0.5, color="#fff7e6", zorder=0)
        ax.annotate(_BIAS_NOTE, xy=(n - 1 + 0.28, 100 * hi[-1]), xytext=(1.03, 0.02),
                    textcoords="axes fraction", ha="left", va="bottom", fontsize=8,
                    bbox={"boxstyle": "round", "fc": "#fff7e6", "ec": _PLUGIN, "lw": 0.8},
                    arrowprops={"arrowstyle": "->", "color": _PLUGIN, "lw": 1.2})
    return ax
