"""Figures of breakage indices, internal stability and evolution laws (Figure API only).

:func:`indices_figure` draws the main breakage indices against the load (or the
sample), :func:`stability_figure` the Kenney & Lau map with every sample's posterior
cloud, :func:`law_figure` lambda_p and kappa_p against the load with the law's bands,
and :func:`family_figure` the PSD family of each group with the law's predictions at
untested loads.
"""

from __future__ import annotations

import numpy as np
from matplotlib import colormaps
from matplotlib.cm import ScalarMappable
from matplotlib.collections import PathCollection
from matplotlib.colors import ListedColormap, LogNorm, Normalize
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch
from matplotlib.ticker import FuncFormatter

from .stability_figures import plot_stability_map
from .derived import INDEX_TITLES, curve_loads, intervals, spans_decades, thinned
from .evolution import (curve_groups, group_column, groups, has_evolution, law_targets,
                        prediction_loads, untested)
from .figures import (_MEDIAN, _OBS, _grid, _plain, _plain_2_5, _size_axis,
                      observed_points)
from .results import grid_curves, sample_labels

__all__ = ["indices_figure", "stability_figure", "law_draws", "law_figure", "family_figure",
           "group_colors", "sample_colors"]

_SAMPLE_COLORS = ("#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b",
                  "#e377c2", "#7f7f7f", "#bcbd22", "#17becf", "#393b79", "#637939",
                  "#8c6d31", "#843c39", "#7b4173", "#3182bd", "#e6550d", "#31a354",
                  "#756bb1", "#252525")
_REGION_ALPHA = 0.5
_GROUP_COLORS = ("#1f5fa8", "#c4302b", "#2a8a3e", "#7b4ba6", "#d17a00", "#7a5230",
                 "#c2418f", "#4f4f4f")
_LOAD_CMAP = ListedColormap(colormaps["plasma"](np.linspace(0.0, 0.82, 256)),
                            name="plasma_dark")
_PRED = "0.35"
_SHARED = "0.3"


def group_colors(levels) -> dict[str, str]:
    """One colour per group (navy when there is a single group)."""
    if len(levels) == 1:
        return {levels[0]: _MEDIAN}
    return {g: _GROUP_COLORS[i % len(_GROUP_COLORS)] for i, g in enumerate(levels)}


def sample_colors(n: int) -> list:
    """``n`` distinct, saturated colours (20 fixed ones, then a sampled rainbow)."""
    if n <= len(_SAMPLE_COLORS):
        return list(_SAMPLE_COLORS[:n])
    return [colormaps["turbo"](x) for x in np.linspace(0.05, 0.95, n)]


def _group_label(idata, g) -> str:
    column = group_column(idata)
    return f"{column} = {g}" if column else str(g)


def _load_axis(ax, values, label):
    """Log x axis (plain tick labels) when the loads span more than two decades."""
    v = np.asarray(values, float)
    if spans_decades(v):
        ax.set_xscale("log")
        ax.set_xlim(v.min() / 1.6, v.max() * 1.6)
        ax.xaxis.set_major_formatter(FuncFormatter(_plain))
    else:
        pad = 0.05 * (v.max() - v.min() or 1.0)
        ax.set_xlim(v.min() - pad, v.max() + pad)
    ax.set_xlabel(label)
    ax.grid(True, color="0.88", lw=0.6)


def _offsets(x, k, n, log):
    """Side-by-side positions of ``n`` series at the same x (k-th series)."""
    shift = k - (n - 1) / 2
    if log:
        return x * 1.07 ** shift
    span = np.ptp(x) if np.size(x) > 1 else 1.0
    return x + 0.012 * (span or 1.0) * shift


def _errorbar(ax, x, stats, color, **kw):
    med = np.array([s.median for s in stats])
    lo = np.array([s.low for s in stats])
    hi = np.array([s.high for s in stats])
    ok = np.isfinite(med)
    if ok.any():
        ax.errorbar(x[ok], med[ok], yerr=[med[ok] - lo[ok], hi[ok] - med[ok]], color=color,
                    ls="none", capsize=2.5, elinewidth=1.2, zorder=4, **kw)


def indices_figure(idata, names) -> Figure:
    """The indices ``names`` per curve: posterior median with 90 % interval (filled),
    raw-sieve value (open circle) and, with an evolution law, the law's value at the
    prediction loads (open diamonds); x is the load when the results have one."""
    post = idata.posterior
    labels = sample_labels(idata)
    load = curve_loads(idata)
    if has_evolution(idata):
        members, levels = np.array(curve_groups(idata)), groups(idata)
    else:
        members, levels = np.array(["all"] * len(labels)), ["all"]
    colors = group_colors(levels)
    pred = prediction_loads(idata) if "load" in post.coords else np.array([])
    x_all = load.values if load is not None else np.arange(len(labels), dtype=float)
    log = load is not None and spans_decades(np.concatenate([x_all, pred]))
    fig, axes = _grid(len(names), 4.6, 3.5)
    law_drawn = False
    for ax, name in zip(axes, names):
        stats = intervals(post[f"index_{name}"].sel(sample=labels))
        sieve = idata.constant_data.get(f"index_{name}_sieve")
        raw = (sieve.sel(sample=labels).values.astype(float) if sieve is not None
               else np.full(len(labels), np.nan))
        law = post.get(f"index_{name}_law")
        for k, g in enumerate(levels):
            m = members == g
            x = _offsets(x_all[m], k, len(levels), log)
            _errorbar(ax, x, stats[m], colors[g], marker="o", ms=5)
            ax.plot(x, raw[m], ls="none", marker="o", mfc="none", ms=10, mew=1.3, zorder=5,
                    mec=_OBS if len(levels) == 1 else colors[g])
            if law is not None and load is not None:
                xp = _offsets(pred, k, len(levels), log)
                _errorbar(ax, xp, intervals(law.sel(group=g)), colors[g], marker="D",
                          ms=6, mfc="white", mew=1.3, alpha=0.8)
                law_drawn = True
        ax.set_title(INDEX_TITLES.get(name, name), fontsize="medium")
        ax.set_ylabel(f"{name} (-)" if post[f"index_{name}"].attrs.get("units", "1") == "1"
                      else f"{name} ({post[f'index_{name}'].attrs['units']})")
        if load is not None:
            _load_axis(ax, np.concatenate([x_all, pred]), load.label)
        else:
            ax.set_xticks(x_all, labels, rotation=40, ha="right", fontsize=8)
            ax.set_xlim(-0.6, len(labels) - 0.4)
            ax.grid(True, axis="y", color="0.88", lw=0.6)
    handles = [Line2D([], [], color="0.2", marker="o", ls="none", ms=5,
                      label="posterior median, 90 % interval"),
               Line2D([], [], color=_OBS if len(levels) == 1 else "0.2", marker="o",
                      mfc="none", ls="none", ms=10, label="from the raw sieve data")]
    if law_drawn:
        handles.append(Line2D([], [], color="0.2", marker="D", mfc="white", ls="none", ms=6,
                              label="evolution law at the prediction loads"))
    if len(levels) > 1:
        handles += [Patch(color=colors[g], label=_group_label(idata, g)) for g in levels]
    fig.legend(handles=handles, loc="outside lower center", ncol=min(len(handles), 4),
               fontsize="small", frameon=False)
    return fig


def _recolor_cloud(ax, colors):
    """Colour the posterior cloud drawn by ``plot_stability_map`` point by point and
    pale the filled regions under it."""
    for c in ax.collections:
        if isinstance(c, PathCollection):
            c.set_facecolor(colors)
            c.set_alpha(0.5)
        elif getattr(c, "filled", False):
            c.set_alpha(_REGION_ALPHA)


def stability_figure(idata, n_draws: int = 300) -> Figure:
    """The Kenney & Lau map of the Tong model (full range and a zoom on the draws)
    with ``n_draws`` posterior draws of every sample in its own colour."""
    post = idata.posterior
    labels = sample_labels(idata)
    lam = thinned(post["lambda_p"].sel(sample=labels), n_draws)
    kap = thinned(post["kappa_p"].sel(sample=labels), n_draws)
    palette = sample_colors(len(labels))
    point_colors = np.array([palette[i] for i in np.tile(np.arange(len(labels)),
                                                         lam.shape[0])])
    fig = Figure(figsize=(13.5, 5.6), layout="constrained")
    full, zoom = fig.subplots(1, 2)
    plot_stability_map(full, posterior_lambda=lam, posterior_kappa=kap)
    plot_stability_map(zoom, posterior_lambda=lam, posterior_kappa=kap,
                       lambda_grid=np.geomspace(lam.min() / 1.6, lam.max() * 1.6, 81),
                       kappa_grid=np.geomspace(kap.min() / 1.25, kap.max() * 1.25, 81))
    zoom.set_title("zoom on the posterior draws", fontsize="medium")
    low, high = zoom.get_xlim()
    zoom.xaxis.set_major_formatter(FuncFormatter(_plain))
    zoom.xaxis.set_minor_formatter(FuncFormatter(_plain if high / low < 20 else _plain_2_5))
    low, high = zoom.get_ylim()
    if high / low < 3:  # few major ticks on a short kappa_p range: label the minor ones
        zoom.yaxis.set_minor_formatter(FuncFormatter(_plain))
    legend = full.get_legend()
    handles = [h for h, t in zip(legend.legend_handles, legend.get_texts())
               if not t.get_text().startswith("posterior draws")]
    for h in handles:
        if isinstance(h, Patch):
            h.set_alpha(_REGION_ALPHA)
    for ax in (full, zoom):
        _recolor_cloud(ax, point_colors)
        ax.get_legend().remove()
    handles += [Line2D([], [], color=c, marker="o", ls="none", ms=6, label=s)
                for s, c in zip(labels, palette)]
    fig.legend(handles=handles, loc="outside right upper", fontsize="small",
               title=f"{lam.shape[0]} draws per sample", title_fontsize="small")
    return fig


def _quantiles(da, q):
    """Quantiles over (chain, draw): array (len(q), other dims)."""
    values = da.transpose("chain", "draw", ...).values
    return np.quantile(values.reshape(-1, *values.shape[2:]), q, axis=0)


def _flat(da):
    """Draws of ``da`` as (chain x draw, rest)."""
    values = da.transpose("chain", "draw", ...).values
    return values.reshape(values.shape[0] * values.shape[1], -1)


def law_draws(idata, target, group, members):
    """Draws of the law of ``target`` for ``group`` as ``(loads, draws x loads)``.

    The law is known exactly at the stored fine grid (``<target>_law_curve``), at the
    prediction loads (``<target>_law``) and at the load of every curve of the group (its
    ``<target>``, which is the law's value there); the three are merged by load, so
    the drawn law also covers loads below or above the fine grid.
    """
    post = idata.posterior
    xs, vs = [], []
    curve = post.get(f"{target}_law_curve")
    if curve is not None:
        xs.append(curve["law_load"].values.astype(float))
        vs.append(_flat(curve.sel(group=group)))
    if f"{target}_law" in post:
        xs.append(prediction_loads(idata))
        vs.append(_flat(post[f"{target}_law"].sel(group=group)))
    load = curve_loads(idata)
    if members:
        position = [sample_labels(idata).index(s) for s in members]
        xs.append(load.values[position])
        vs.append(_flat(post[target].sel(sample=members)))
    x = np.concatenate(xs)
    x, first = np.unique(x, return_index=True)
    return x, np.concatenate(vs, axis=1)[:, first]


def _shared_law(post, target, levels) -> bool:
    """Whether the law of ``target`` is the same for every group (no per-group parameter)."""
    curve = post.get(f"{target}_law_curve", post.get(f"{target}_law"))
    if curve is None or len(levels) < 2:
        return False
    values = curve.transpose("group", ...).values
    return bool(np.allclose(values, values[:1], rtol=1e-12, atol=0.0, equal_nan=True))


def law_figure(idata) -> Figure:
    """lambda_p and kappa_p against the load: the law's median and 50 %/90 % bands per
    group (:func:`law_draws`), each curve's own posterior (median, 90 %) at its load,
    and the prediction loads (dotted verticals, law median as open diamonds)."""
    post = idata.posterior
    targets = law_targets(idata)
    levels = groups(idata)
    colors = group_colors(levels)
    members = np.array(curve_groups(idata))
    labels = np.array(sample_labels(idata))
    load = curve_loads(idata)
    pred = prediction_loads(idata) if "load" in post.coords else np.array([])
    x_all = np.concatenate([load.values, pred])
    log = spans_decades(x_all)
    fig = Figure(figsize=(6.4 * len(targets), 4.9), layout="constrained")
    axes = np.atleast_1d(fig.subplots(1, len(targets)))
    for ax, t in zip(axes, targets):
        shared = _shared_law(post, t, levels)
        for k, g in enumerate(levels[:1] if shared else levels):
            c = _SHARED if shared else colors[g]
            mine = (list(labels) if shared else list(labels[members == g])) \
                if t in post else []
            x, draws = law_draws(idata, t, g, mine)
            keep = x > 0 if log else np.ones(x.size, bool)
            q = np.quantile(draws[:, keep], [0.05, 0.25, 0.5, 0.75, 0.95], axis=0)
            ax.fill_between(x[keep], q[0], q[4], color=c, alpha=0.12, lw=0)
            ax.fill_between(x[keep], q[1], q[3], color=c, alpha=0.28, lw=0)
            ax.plot(x[keep], q[2], color=c, lw=1.8)
        for k, g in enumerate(levels):
            c = colors[g]
            mine = list(labels[members == g]) if t in post else []
            if mine:
                stats = intervals(post[t].sel(sample=mine))
                _errorbar(ax, _offsets(load.values[members == g], k, len(levels), log),
                          stats, c, marker="o", ms=5, mec="k", mew=0.6)
            if f"{t}_law" in post and pred.size:
                med = _quantiles(post[f"{t}_law"].sel(group=g), [0.5])[0]
                ax.plot(pred, med, ls="none", marker="D", mfc="white", mec=c, mew=1.4,
                        ms=6, zorder=5)
        for x in pred:
            ax.axvline(x, color=_PRED, ls=":", lw=1.0, zorder=1)
        _load_axis(ax, x_all, load.label)
        ax.set_ylabel(f"{t} (-)")
        ax.set_title(f"{t} against the load" + (" (one law for all groups, grey)" if shared
                                                 else ""), fontsize="medium")
    handles = [Line2D([], [], color="0.3", lw=1.8, label="law: posterior median"),
               Patch(color="0.3", alpha=0.4, label="law: 50 % band"),
               Patch(color="0.3", alpha=0.15, label="law: 90 % band"),
               Line2D([], [], color="0.3", marker="o", mec="k", ls="none", ms=5,
                      label="each curve's posterior (median, 90 %)")]
    if pred.size:
        handles += [Line2D([], [], color=_PRED, ls=":", label="prediction loads"),
                    Line2D([], [], color="0.3", marker="D", mfc="white", ls="none",
                           label="law median at a prediction load")]
    if len(levels) > 1:
        handles += [Patch(color=colors[g], label=_group_label(idata, g)) for g in levels]
    fig.legend(handles=handles, loc="outside lower center", ncol=min(len(handles), 4),
               fontsize="small", frameon=False)
    return fig


def _load_norm(values):
    """Colour scale of the loads: logarithmic when they are > 0 and span a decade."""
    v = np.asarray(values, float)
    if spans_decades(v, 1.0):
        return LogNorm(v.min(), v.max())
    lo, hi = float(v.min()), float(v.max())
    return Normalize(lo, hi) if hi > lo else Normalize(lo - 1.0, hi + 1.0)


def family_figure(idata) -> Figure:
    """The PSD family of every group: observed sieve points and posterior median model
    curves coloured by load, and the law's prediction (median ``passing_law``, dashed,
    with the 90 % band of ``passing_law_grid``) at the loads no curve was tested at."""
    post = idata.posterior
    levels = groups(idata)
    members = np.array(curve_groups(idata))
    labels = np.array(sample_labels(idata))
    load = curve_loads(idata)
    units = f" {load.units}" if load.units else ""
    pred = prediction_loads(idata) if "passing_law" in post else np.array([])
    new = {g: untested(idata, g) if pred.size else [] for g in levels}
    norm = _load_norm(np.concatenate([load.values] + [pred[new[g]] for g in levels]))
    reps = idata.posterior_predictive.get("passing_law_grid") \
        if "posterior_predictive" in idata.groups() else None
    size = grid_curves(idata, "passing_model")["size"].values
    single = len(levels) == 1
    fig, axes = _grid(len(levels), 7.4 if single else 4.9, 5.0 if single else 4.1)
    legend = {}
    for ax, g in zip(axes, levels):
        d_min, d_max = size[0], size[-1]
        for s in labels[members == g]:
            color = _LOAD_CMAP(norm(load.values[list(labels).index(s)]))
            d, p, dmax = observed_points(idata, s)
            ax.plot(d, 100 * p, "o", color=color, ms=5, mec="white", mew=0.5, zorder=5,
                    clip_on=False)
            model = grid_curves(idata, "passing_model").sel(sample=s)
            ax.plot(model["size"].values, 100 * _quantiles(model, [0.5])[0], color=color,
                    lw=1.4)
            d_min, d_max = min(d_min, d[0]), max(d_max, dmax)
        handles = [Line2D([], [], color="0.4", marker="o", ls="none", ms=5,
                          label="observed sieve data"),
                   Line2D([], [], color="0.4", lw=1.4,
                          label="posterior median, tested loads")]
        for k in new[g]:
            color = _LOAD_CMAP(norm(pred[k]))
            if reps is not None:
                band = 100 * _quantiles(reps.sel(group=g).isel(load=k), [0.05, 0.95])
                ax.fill_between(reps["size"].values, band[0], band[1], color=color,
                                alpha=0.14, lw=0)
            median = 100 * _quantiles(post["passing_law"].sel(group=g).isel(load=k), [0.5])[0]
            ax.plot(size, median, ls=(0, (5, 2)), color=color, lw=2.2)
            handles.append(Line2D([], [], ls=(0, (5, 2)), color=color, lw=2.2,
                                  label=f"predicted at {pred[k]:g}{units} (not tested)"))
        if new[g] and reps is not None:
            handles.append(Patch(color="0.5", alpha=0.25, label="90 % predictive band"))
        _size_axis(ax, d_min / 1.15, d_max * 1.15)
        ax.set_ylim(0, 100)
        ax.set_ylabel("percent passing (%)")
        ax.set_title(_group_label(idata, g) if len(levels) > 1 or group_column(idata)
                     else "all curves", fontsize="medium")
        legend.update({h.get_label(): h for h in handles})
    fig.legend(handles=list(legend.values()), loc="outside lower center", fontsize="small",
               ncol=min(len(legend), 2 if single else 4), frameon=False)
    bar = fig.colorbar(ScalarMappable(norm=norm, cmap=_LOAD_CMAP), ax=list(axes),
                       label=load.label, shrink=0.9)
    ticks = np.unique(np.concatenate([load.values] + [pred[new[g]] for g in levels]))
    if ticks.size <= 12:
        bar.set_ticks(ticks, labels=[f"{t:g}" for t in ticks])
        bar.minorticks_off()
    return fig
