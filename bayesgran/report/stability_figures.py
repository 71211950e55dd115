"""The Kenney & Lau stability map of the Tong model, drawn: :func:`plot_stability_map`.

The map itself (verdicts on a lambda_p-kappa_p grid) is
:func:`bayesgran.psd.stability.stability_map`; this module only draws it (matplotlib,
Figure API, no pyplot).
"""

from __future__ import annotations

import math

import numpy as np

from ..psd.models import Tong
from ..psd.stability import (_DEFAULT_KAPPA, _DEFAULT_LAMBDA, STABLE, UNDETERMINED, UNSTABLE,
                             VERDICTS, StabilityMap, stability_map)

__all__ = ["plot_stability_map"]

_COLORS = {STABLE: "#a6d96a", UNSTABLE: "#f4a582", UNDETERMINED: "#d9d9d9"}


def _tong_hf_at(y, lam, kap):
    """H/F of the Tong model at one y = dmax/d (from log P, no cancellation)."""
    th = {"lambda_p": lam, "kappa_p": kap}
    model = Tong()
    with np.errstate(divide="ignore", invalid="ignore", over="ignore", under="ignore"):
        return np.expm1(model.logcdf(4.0 / y, th, 1.0) - model.logcdf(1.0 / y, th, 1.0))


def plot_stability_map(ax=None, posterior_lambda=None, posterior_kappa=None, *,
                       stability: StabilityMap | None = None, lambda_grid=None,
                       kappa_grid=None, f_limit="auto", show_thesis: bool = True):
    """Draw the Kenney & Lau regions of the Tong model in (lambda_p, kappa_p) space.

    Filled regions show stable, unstable and undetermined, with log axes and a legend.
    With ``show_thesis`` the thesis' fig. 3.11 boundary curves are added as dashed
    lines: f(y) = 0 at y = y_min (curve 1) and at y = y_max (curve 8), and their
    intersection, point B. Posterior draws, given as arrays of any matching shape,
    are drawn on top as a cloud. The plot uses the matplotlib Figure API only (no
    pyplot): with ``ax=None`` a new :class:`~matplotlib.figure.Figure` is made.
    Returns the axes.
    """
    from matplotlib.figure import Figure
    from matplotlib.patches import Patch

    if (posterior_lambda is None) != (posterior_kappa is None):
        raise ValueError("give both posterior_lambda and posterior_kappa, or neither")
    post = None
    if posterior_lambda is not None:
        pl = np.asarray(posterior_lambda, dtype=float).ravel()
        pk = np.asarray(posterior_kappa, dtype=float).ravel()
        if pl.shape != pk.shape:
            raise ValueError(f"posterior_lambda and posterior_kappa must have the same size "
                             f"({pl.size} vs {pk.size})")
        if not np.all(np.isfinite(pl) & (pl > 0) & np.isfinite(pk) & (pk > 0)):
            raise ValueError("posterior draws of lambda_p and kappa_p must be finite and > 0")
        post = (pl, pk)
    if stability is None:
        if lambda_grid is None:
            lo, hi = _DEFAULT_LAMBDA
            if post is not None:
                lo, hi = min(lo, post[0].min() / 1.5), max(hi, post[0].max() * 1.5)
            lambda_grid = np.geomspace(lo, hi, 121)
        if kappa_grid is None:
            lo, hi = _DEFAULT_KAPPA
            if post is not None:
                lo, hi = min(lo, post[1].min() / 1.2), max(hi, post[1].max() * 1.2)
            kappa_grid = np.geomspace(lo, hi, 121)
        stability = stability_map(lambda_grid, kappa_grid, f_limit=f_limit)
    if ax is None:
        ax = Figure(figsize=(6.4, 4.8), layout="constrained").add_subplot()

    lam, kap = stability.lambda_p, stability.kappa_p
    codes = (STABLE, UNSTABLE, UNDETERMINED)
    for c in codes:  # one indicator per region: no spurious band where codes 0 and 2 meet
        inside = (stability.verdict == c).astype(float)
        if inside.any():
            ax.contourf(lam, kap, inside, levels=[0.5, 1.5], colors=[_COLORS[c]])
    handles = [Patch(facecolor=_COLORS[c], edgecolor="0.4", label=VERDICTS[c]) for c in codes]
    if show_thesis:
        y_min, y_max = stability.y_range
        L, K = np.meshgrid(lam, kap)
        styles = ((y_min, "--", "0.15", f"thesis f(y)=0, y = {y_min:g}"),
                  (y_max, ":", "0.15", f"thesis f(y)=0, y = {y_max:g}"))
        for y, style, color, label in styles:
            g = _tong_hf_at(y, L, K) - 1.0
            if np.nanmin(g) < 0 < np.nanmax(g):
                ax.contour(lam, kap, g, levels=[0.0], colors=color, linestyles=style,
                           linewidths=1.2)
                handles.append(_line(style, color, label))
        point_b = _point_b(stability.y_range, lam, kap)
        if point_b is not None:
            ax.plot(*point_b, marker="o", color="k", markersize=5, linestyle="none")
            ax.annotate("B", point_b, xytext=(5, 5), textcoords="offset points")
    if post is not None:
        ax.scatter(post[0], post[1], s=6, color="#08306b", alpha=0.35, linewidths=0,
                   zorder=3)
        handles.append(_line("none", "#08306b", f"posterior draws (n = {post[0].size})",
                             marker="o"))
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlim(lam[0], lam[-1])
    ax.set_ylim(kap[0], kap[-1])
    _plain_log_ticks(ax.yaxis, kap[0], kap[-1])
    ax.set_xlabel("lambda_p")
    ax.set_ylabel("kappa_p")
    ax.set_title("Kenney & Lau internal stability, Tong PSD model", fontsize="medium")
    ax.legend(handles=handles, loc="lower right", fontsize="small", framealpha=0.9)
    return ax


def _plain_log_ticks(axis, low, high):
    """Plain-number ticks (0.2, 0.5, 1, 2 ...) on a log axis spanning about a decade or two."""
    from matplotlib.ticker import FixedLocator, FuncFormatter, NullFormatter

    decades = np.arange(math.floor(math.log10(low)), math.ceil(math.log10(high)) + 1)
    mantissas = (1, 2, 5) if high / low > 30 else (1, 1.5, 2, 3, 5, 7)
    ticks = [m * 10.0 ** e for e in decades for m in mantissas]
    ticks = [t for t in ticks if low * (1 - 1e-9) <= t <= high * (1 + 1e-9)]
    if len(ticks) >= 2:
        axis.set_major_locator(FixedLocator(ticks))
        axis.set_major_formatter(FuncFormatter(lambda v, _pos: f"{v:g}"))
        axis.set_minor_formatter(NullFormatter())


def _line(style, color, label, marker=None):
    from matplotlib.lines import Line2D

    return Line2D([], [], linestyle=style, color=color, marker=marker, label=label)


def _point_b(y_range, lam, kap):
    """Point B of fig. 3.11: where f(y_min) = 0 meets f(y_max) = 0, if inside the grid."""
    from scipy.optimize import brentq

    y_min, y_max = y_range

    def lam_on_curve_1(k):
        """lambda_p on f(y_min) = 0, i.e. H/F = 1 at d = dmax/y_min, by bisection in ln."""
        return math.exp(brentq(lambda u: float(_tong_hf_at(y_min, math.exp(u), k)) - 1.0,
                               -30.0, 30.0))

    def gap(log_k):
        k = math.exp(log_k)
        return float(_tong_hf_at(y_max, lam_on_curve_1(k), k)) - 1.0

    try:
        log_k = brentq(gap, math.log(kap[0]), math.log(kap[-1]))
    except ValueError:  # no sign change inside the kappa grid
        return None
    k = math.exp(log_k)
    lb = lam_on_curve_1(k)
    return (lb, k) if lam[0] <= lb <= lam[-1] else None
