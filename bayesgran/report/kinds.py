"""Reports of the non-PSD scene kinds, built from the results file alone.

Each kind (:mod:`bayesgran.kinds`) gives :func:`build_kind_report` its parameters and
figures: Weibull strength the Weibull plot (mean ranks, classical line, posterior
band); breakage matrix the posterior matrix as a heat map with intervals and the
mixture predictions; Markov chain the measured and replicated PSDs at every stress;
triaxial the sections of :mod:`bayesgran.report.triaxial`. Each report also has the
parameter summary and trace plots.
"""

from __future__ import annotations

import base64
import html
import io
from pathlib import Path

import numpy as np
from matplotlib import colormaps
from matplotlib.figure import Figure

from .._arviz import ESS_MIN, RHAT_MAX, az
from ..inference.store import atomic_write_bytes, atomic_write_text
from ._html import page
from .figures import _arviz_plotting
from .provenance import provenance_section, status_banner

__all__ = ["build_kind_report", "weibull_figures", "matrix_figures", "markov_figures"]


def _png(fig, out_dir: Path, name: str) -> str:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    png = buf.getvalue()
    atomic_write_bytes(png, out_dir / "figures" / f"{name}.png")
    return f'<img alt="{name}" src="data:image/png;base64,{base64.b64encode(png).decode()}">'


def weibull_figures(idata, out_dir) -> list[tuple[str, str]]:
    """The Weibull plot: [(heading, img tag)]."""
    from ..io.crushing import crushing_tests
    from .strength_figures import plot_weibull

    cd = idata.constant_data
    tests = crushing_tests(cd["size_mm"].values, cd["force_N"].values,
                           cd["broken"].values.astype(bool),
                           cd["coordination"].values if "coordination" in cd else None)
    fig = Figure(figsize=(7, 5))
    plot_weibull(fig.add_subplot(), tests, idata)
    return [("Weibull plot", _png(fig, out_dir, "weibull"))]


def matrix_figures(idata, out_dir) -> list[tuple[str, str]]:
    """The posterior breakage matrix and each mixture's prediction."""
    from .matrix_figures import plot_breakage_matrix, plot_mixture_predictions

    out = []
    fig = Figure(figsize=(8, 6))
    plot_breakage_matrix(fig.add_subplot(), idata)
    out.append(("Breakage matrix (posterior mean, 90 % intervals)",
                _png(fig, out_dir, "matrix")))
    if "p_mean" in idata.posterior:
        for mixture in idata.posterior["mixture"].values:
            fig = Figure(figsize=(8, 4.5))
            plot_mixture_predictions(fig.add_subplot(), idata, str(mixture))
            out.append((f"Mixture {mixture}", _png(fig, out_dir, f"mixture_{mixture}")))
    return out


def markov_figures(idata, out_dir) -> list[tuple[str, str]]:
    """Measured and replicated PSDs at every stress."""
    cd, pp = idata.constant_data, idata.posterior_predictive
    sizes = cd["size_class_all"].values
    fig = Figure(figsize=(8, 5.5))
    ax = fig.add_subplot()
    colors = iter(colormaps["viridis"](np.linspace(0, 0.9, cd.sizes["sample"])))
    for i, sample in enumerate(cd["sample"].values):
        color = next(colors)
        rep = pp["passing"].values[:, :, i].reshape(-1, sizes.size)
        lo, mid, hi = np.quantile(rep, [0.05, 0.5, 0.95], axis=0)
        label = f"{cd['stress'].values[i] / 1000:g} MPa"
        ax.fill_between(sizes, 100 * lo, 100 * hi, color=color, alpha=0.2, lw=0)
        ax.plot(sizes, 100 * mid, color=color, lw=1.2)
        ax.plot(sizes, 100 * cd["passing_obs"].values[i], "o", color=color, ms=4, label=label)
    ax.set_xscale("log")
    ax.set_xlabel("particle size d (mm)")
    ax.set_ylabel("percent passing (%)")
    ax.set_ylim(0, 100)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(title="vertical stress (dots: data; line, band: posterior predictive median, "
              "90 %)", fontsize=8, title_fontsize=8, loc="upper left")
    return [("PSD after 1D compression", _png(fig, out_dir, "psd_evolution"))]


TRACE_ROWS = 6
"""Quantities per trace figure; a result with more gets several figures."""


def _traces(idata, params, out_dir: Path) -> str:
    """Trace plots of every calibrated quantity, :data:`TRACE_ROWS` per figure
    (``trace.png``, ``trace_2.png``, ...), with a caption naming them."""
    chunks = [params[i:i + TRACE_ROWS] for i in range(0, len(params), TRACE_ROWS)]
    parts = []
    for k, names in enumerate(chunks):
        fig = Figure(figsize=(11, 2.3 * len(names)), layout="constrained")
        with _arviz_plotting():
            az.plot_trace(idata, var_names=names, compact=True,
                          axes=fig.subplots(len(names), 2, squeeze=False))
        parts.append(_png(fig, out_dir, "trace" if k == 0 else f"trace_{k + 1}"))
    return "".join(parts) + (
        f"<p>Traces of all {len(params)} calibrated quantities"
        + (f", in {len(chunks)} figures of up to {TRACE_ROWS}" if len(chunks) > 1 else "")
        + ": " + html.escape(", ".join(params)) + ". Left: the posterior density of each "
        "chain; right: the draws in order.</p>")


def _sampler_health(stats) -> str:
    """Divergences of a NUTS result, or the Pareto k of a Laplace + PSIS one (HTML)."""
    if "diverging" in stats:
        divergences = int(stats["diverging"].sum())
        return (f"Divergences: <b>{divergences}</b>"
                + (" (raise target_accept)" if divergences else "") + ".")
    k, ess = stats.attrs.get("pareto_k"), stats.attrs.get("importance_ess")
    if k is not None:
        return (f"Laplace + PSIS: Pareto k <b>{float(k):.2f}</b> (trusted up to 0.7), "
                f"importance-sampling ESS <b>{float(ess):.0f}</b>; the draws are "
                "independent (r_hat compares arbitrary splits of them).")
    return "Divergences: unknown (no sample_stats.diverging)."


def build_kind_report(idata, out_dir, title: str | None, params: list[str],
                      figures: list[tuple[str, str]]) -> Path:
    """Write ``out_dir/report.html`` (+ figures/) of a non-PSD result: the summary and
    traces of ``params``, then ``figures`` ((heading, html) pairs, made by the kind);
    returns the path of the report."""
    out_dir = Path(out_dir)
    kind = idata.posterior.attrs["scene_kind"]
    figures = list(figures)
    summary = az.summary(idata, var_names=params, hdi_prob=0.9)
    flagged = summary[(summary["r_hat"] > RHAT_MAX) | (summary["ess_bulk"] < ESS_MIN)]
    figures.append(("Traces", _traces(idata, params, out_dir)))
    parts = [f"<h1>{html.escape(title or kind)}</h1>", status_banner(idata),
             f"<p>Scene kind: <b>{kind}</b>. {_sampler_health(idata.sample_stats)} "
             + (f"<b>{len(flagged)} quantities have r_hat &gt; {RHAT_MAX} or ess_bulk &lt; "
                f"{ESS_MIN}.</b>"
                if len(flagged) else "r_hat and ess_bulk all OK.") + "</p>",
             "<h2>Parameters (90 % HDI)</h2>", summary.to_html(float_format="%.4g")]
    for heading, img in figures:
        parts += [f"<h2>{html.escape(heading)}</h2>", img]
    parts.append(provenance_section(idata, "<h2>Provenance</h2>"))
    return atomic_write_text(page(title or kind, "\n".join(parts)), out_dir / "report.html")
