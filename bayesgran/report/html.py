"""The self-contained HTML report of a calibration (figures embedded as base64 PNG)."""

from __future__ import annotations

import json
import math
import os
from functools import partial
from html import escape
from pathlib import Path

import numpy as np

from ..inference.psd_checks import COVERAGE_MIN, K_MAX, psd_verdict
from ..inference.store import atomic_write_text
from ..psd.grading import INTERPOLATIONS
from ..provenance import PREFIX
from ._html import STAT_HEADER as _STAT_HEADER
from ._html import Figures as _Figures
from ._html import Sections, page
from ._html import cell as _cell
from ._html import flag_notes as _flag_notes
from ._html import meta_value as _meta
from ._html import num as _num
from ._html import stat_cells as _stat_cells
from ._html import table as _table
from .evolution import groups, has_evolution
from .figures import compare_figure, pair_figure, ppc_figure, psd_figure, trace_figure
from .provenance import provenance_section, status_banner
from .results import (ESS_MIN, RHAT_MAX, classical_fit, comparison_table, coverage,
                      divergences, grading_names, noise_params, psd_params, sample_labels,
                      sieve_grading, summary_rows)
from .sections import evolution_section, indices_section, stability_section

__all__ = ["build_report"]


_HOWTO = (
    "How to read this: each PSD panel compares the measured sieve curve (red dots) with "
    "the Bayesian calibration. The dark line is the posterior median model curve; the "
    "shaded bands are where 50 % (dark) and 90 % (light) of repeated sieve analyses "
    "would fall under the model and the calibrated scatter; the dashed line is the "
    "classical least-squares fit to the same points. In the tables, 5 %-95 % is the 90 % "
    f"credible interval; r_hat &le; {RHAT_MAX} and ess_bulk &ge; {ESS_MIN} mean the "
    "sampler has converged, flagged (red) cells mean the numbers are not yet reliable.")

_INTERP_LABEL = {"log": "linear in log d", "linear": "linear in d"}


def _verdict(idata) -> dict:
    """The run's verdict (``posterior.attrs``), recomputed for a result written before
    it was stored."""
    text = idata.posterior.attrs.get("verdict")
    return json.loads(text) if text else psd_verdict(idata)


def _status_cell(status) -> str:
    if status == "misses":
        return _cell("misses", "flag")
    return _cell({"brackets": "yes", "undefined": "&mdash;"}.get(status, "&mdash;"))


def _verdict_html(idata) -> str:
    """Does the calibration describe its curves: coverage, Pareto k, index agreement."""
    v = _verdict(idata)
    inside, n = v["coverage_total"]
    k_bad = sum(v["pareto_k_bad"].values())
    facts = (f"{inside} of {n} sieve points ({100 * inside / max(n, 1):.0f} %) inside their "
             f"90 % predictive band (about 90 % expected, a curve below "
             f"{100 * COVERAGE_MIN:.0f} % fails); {k_bad} LOO term(s) with Pareto k &gt; "
             f"{K_MAX} (LOO unreliable there, not a failure); grading indices: "
             f"{sum(r['status'] == 'misses' for r in v['agreement'])} of "
             f"{sum(r['status'] != 'undefined' for r in v['agreement'])} checked outside "
             "their 90 % interval.")
    if v["ok"]:
        return f'<p class="ok"><b>Agreement with the data:</b> {facts}</p>'
    items = "".join(f"<li><b>{escape(label)}</b>: {escape('; '.join(reasons))}</li>"
                    for label, reasons in v["failing"].items())
    return (f'<div class="note"><b>Agreement with the data: {len(v["failing"])} of '
            f'{len(v["coverage"])} curve(s) fail.</b> {facts}<ul>{items}</ul></div>')


def _divergence_note(idata) -> str:
    div = divergences(idata)
    if div is None:
        return '<p class="note">No sample_stats.diverging in the file: divergences unknown.</p>'
    n, total = div
    if n == 0:
        return f'<p class="ok">0 divergent transitions in {total} draws.</p>'
    return (f'<p class="note"><b>Flagged: {n} divergent transitions</b> in {total} draws '
            f"({100 * n / total:.2g} %): the sampler could not explore part of the "
            "posterior, whose summaries may be biased; re-run with a higher target_accept "
            "(e.g. 0.95 or 0.99) and check the pair plot for where they occur.</p>")


def _fit_cells(var, row, fits) -> list[str]:
    """Least-squares value and R^2 of a PSD parameter (per sample, or all samples
    for a parameter shared by the calibration)."""
    samples = [row.sample] if row.sample is not None else list(fits)
    ok = [(s, fits[s]) for s in samples if not isinstance(fits[s], str)]
    if not ok:
        return [_cell("n/a", title="; ".join(fits[s] for s in samples)), _cell("n/a")]
    if row.sample is not None:
        return [_cell(_num(ok[0][1].params[var])), _cell(f"{ok[0][1].r2:.4f}")]
    return [_cell("<br>".join(f"{escape(s)}: {_num(f.params[var])}" for s, f in ok)),
            _cell("<br>".join(f"{escape(s)}: {f.r2:.4f}" for s, f in ok))]


def _summary_section(idata, sections: Sections) -> tuple[str, list]:
    """Parameter and grading-index tables; also returns all rows (for the header)."""
    labels = sample_labels(idata)
    fits = {s: classical_fit(idata, s) for s in labels}
    params = psd_params(idata)
    rows = summary_rows(idata, params + noise_params(idata))
    table_p = _table(_STAT_HEADER + ["least squares", "R² (least squares)"],
                     [_stat_cells(r) + (_fit_cells(r.var, r, fits) if r.var in params
                                        else [_cell("&mdash;"), _cell("&mdash;")])
                      for r in rows])
    failed = "".join(f'<p class="note">No least-squares fit for sample {escape(s)}: '
                     f"{escape(f)}</p>" for s, f in fits.items() if isinstance(f, str))
    grading = grading_names(idata)
    g_rows = summary_rows(idata, grading) if grading else []
    chosen = idata.constant_data.attrs.get("spec_d_interp", "log")
    order = [chosen] + [i for i in INTERPOLATIONS if i != chosen]
    sieve = {(s, i): sieve_grading(idata, s, i) for s in labels for i in INTERPOLATIONS}
    status = {(r["sample"], r["index"]): r["status"] for r in _verdict(idata)["agreement"]}
    table_g = _table(
        _STAT_HEADER + [f"sieve data, {_INTERP_LABEL[i]}" + (" (scene)" if i == chosen else "")
                        for i in order] + ["agrees"],
        [_stat_cells(r) + [_cell(_num(sieve[r.sample, i][r.var]), title=(
            "" if math.isfinite(sieve[r.sample, i][r.var])
            else "outside the measured range of the curve")) for i in order]
         + [_status_cell(status.get((r.sample, r.var)))] for r in g_rows])
    html = (
        sections.h2("summary", "Parameter summary")
        + "<p>Posterior mean, sd and 90 % credible interval (5 %-95 % quantiles) of the PSD "
        "parameters and the noise parameter (az.summary), next to the classical "
        "least-squares fit of the same model to each observed curve.</p>"
        + table_p + failed
        + "<h3>Grading indices</h3><p>Characteristic sizes (mm) and Cu = d60/d10, "
        "Cc = d30&sup2;/(d10&middot;d60) of the calibrated curve, next to the values read "
        "from the raw sieve data (including 100 % at dmax; &mdash; where outside the "
        "measured range) in both conventions labs use between sieves: passing linear in "
        "log size and linear in size (the scene's choice first, [data] d_interp). "
        "<i>agrees</i>: the 90 % interval reaches the data's value within the range of "
        "the two conventions; <i>misses</i> is a calibration that does not describe "
        "its data there.</p>"
        + table_g + _flag_notes(rows + g_rows) + _divergence_note(idata))
    return html, rows + g_rows


def _header(idata, rows, heading: str) -> str:
    """The run section under ``heading``: metadata table, diagnostics status, how to read."""
    cd = idata.constant_data.attrs
    labels = sample_labels(idata)
    post = idata.posterior
    info = [("PSD model", cd.get("spec_model", "?")),
            ("likelihood", cd.get("spec_likelihood", "?")),
            ("data samples", f"{len(labels)}: {', '.join(labels)}"),
            ("posterior draws", f"{post.sizes['chain']} chains x {post.sizes['draw']} draws")]
    info += [(k, v) for k, v in cd.items() if k.startswith("spec_")
             and k not in ("spec_model", "spec_likelihood")]
    info += [(k, v) for k, v in post.attrs.items()  # provenance: a section of its own
             if not k.startswith(("p_unstable[", PREFIX))]
    base = os.path.dirname(str(post.attrs.get(f"{PREFIX}scene_file", ""))) or None
    meta = _table(["item", "value"], [[_cell(escape(k), "name"),
                                       _cell(_meta(v, k, base), "name")] for k, v in info],
                  "meta")
    n_flag = sum(r.bad_rhat or r.bad_ess for r in rows)
    div = divergences(idata)
    n_div = 0 if div is None else div[0]
    status = (f'<p class="note"><b>Sampling:</b> {n_flag} flagged quantities, {n_div} '
              "divergent transitions; see the <a href='#summary'>parameter summary</a>.</p>"
              if n_flag or n_div else
              '<p class="ok"><b>Sampling:</b> r_hat, ess_bulk and divergences all OK.</p>')
    return f'{heading}{meta}{status}{_verdict_html(idata)}<p class="howto">{_HOWTO}</p>'


def _ppc_text(idata) -> str:
    covs = [coverage(idata, s) for s in sample_labels(idata)]
    inside = np.concatenate([c.inside for c in covs])
    per = ", ".join(f"{escape(c.sample)}: {c.inside.sum()}/{c.inside.size}" for c in covs)
    return (f"<p><b>{inside.sum()} of {inside.size} observed sieve points "
            f"({100 * inside.mean():.0f} %) lie inside their 90 % posterior predictive "
            f"interval</b> ({per}); about 90 % is expected. Far fewer means the model or "
            "the noise level does not describe the data; all points inside very wide "
            "intervals means the noise parameter absorbs a misfit.</p>")


def _comparison_section(idata, figs: _Figures, sections: Sections) -> str:
    table = comparison_table(idata)
    if table is None:
        return ""
    header = ["psd_model"] + list(table.columns)
    rows = []
    for name, rec in table.iterrows():
        cells = [_cell(escape(str(name)), "name")]
        for col, v in rec.items():
            if col == "warning":
                cells.append(_cell("yes" if v else "no", "flag" if v else ""))
            elif isinstance(v, (float, np.floating)):
                cells.append(_cell(_num(float(v))))
            else:
                cells.append(_cell(escape(str(v))))
        rows.append(cells)
    html = (sections.h2("comparison", "Model comparison") + "<p>PSIS-LOO comparison of PSD "
            "models on the same data (rank 0 predicts held-out sieves best). A difference "
            "elpd_diff smaller than about twice its standard error dse is not decisive; "
            "weight is the stacking weight; pareto_k_max is the largest Pareto k of the "
            "fit (above 0.7 its LOO estimate is unreliable); coverage is the share of the "
            "sieve points inside their 90 % predictive band (about 0.9 expected) and "
            "indices_agree the share of the checked grading indices whose 90 % interval "
            "reaches the sieve data's.</p>" + _table(header, rows))
    if "log_evidence" in table:
        html += ("<p>log_evidence is each model's log marginal likelihood from sequential "
                 "Monte Carlo (mean over chains, log_evidence_sd the sd between them) and "
                 "log_bayes_factor its difference to the model with the largest evidence: "
                 "-2.3 means 10 times less probable data. It averages the fit over the prior, "
                 "so it also judges the priors; a difference within a few log_evidence_sd "
                 "is not decisive.</p>")
    attrs = idata["model_comparison"].attrs
    if attrs:
        html += "<p>" + "; ".join(f"{escape(k)}: {_meta(v)}" for k, v in attrs.items()) + "</p>"
    if "warning" in table and table["warning"].any():
        html += ('<p class="note"><b>Flagged:</b> warning = yes means some Pareto k values '
                 "are high, so the LOO estimate of that model is unreliable.</p>")
    if len(table) > 1 and {"rank", "se", "dse"} <= set(table) and (
            "elpd_loo" in table or "elpd_waic" in table):
        html += figs.embed("model_comparison", compare_figure(table),
                           "ELPD of each model (open circles, with standard error) and the "
                           "difference to the best model (triangles, with dse).")
    return html


def build_report(idata, out_dir, title: str | None = None) -> Path:
    """Write the HTML report of a calibration, from its InferenceData alone.

    Parameters
    ----------
    idata : arviz.InferenceData
        Calibration results (``bayesgran.inference.calibrate``, or read back with
        ``bayesgran.inference.store.read_netcdf``). Optional parts add sections:
        an evolution law (``<target>_law`` variables), breakage indices
        (``index_<name>``), Kenney & Lau verdicts (``stability_verdict``) and a
        ``model_comparison`` group.
    out_dir : path-like
        Output directory (created); receives ``report.html`` and ``figures/*.png``.
    title : str, optional
        Report title; default from the scene name (``posterior.attrs["scene"]``) or
        the PSD model.

    Returns
    -------
    pathlib.Path
        Path of ``report.html``.
    """
    out_dir = Path(out_dir)
    figs = _Figures(out_dir / "figures")
    scene = idata.posterior.attrs.get("scene")
    title = title or (f"Calibration report: {scene}" if scene else
                      f"Bayesian PSD calibration: {idata.constant_data.attrs['spec_model']} "
                      "model")
    sections = Sections()
    run = sections.h2("run", "Run")  # its table needs the summary rows: filled in below
    psd = (sections.h2("psd", "PSD fits")
           + figs.embed_pages("psd", partial(psd_figure, idata), sample_labels(idata),
                              "Percent passing against particle size (log scale). Red "
                              "dots: observed sieve data and 100 % at dmax; dark line: "
                              "posterior median model curve; shaded: 50 % and 90 % "
                              "posterior predictive bands; dashed: classical least-squares "
                              "fit."))
    summary, rows = _summary_section(idata, sections)
    evolution, law_rows = evolution_section(idata, sections, figs)
    indices = indices_section(idata, sections, figs)
    stability = stability_section(idata, sections, figs)
    colours = (f"one colour per group (in the order {escape(', '.join(groups(idata)))})"
               if has_evolution(idata) else
               f"one colour per sample (in the order {escape(', '.join(sample_labels(idata)))})")
    diagnostics = (
        sections.h2("diagnostics", "Sampler diagnostics") + "<h3>Traces</h3>"
        + figs.embed("trace", trace_figure(idata),
                     f"Posterior densities (left) and traces (right): {colours}, one line "
                     "style per chain. The chains should overlap and look like stationary "
                     "noise; divergent transitions are marked below the traces.")
        + "<h3>Pair plot</h3>"
        + figs.embed("pair", pair_figure(idata),
                     "Joint posterior draws of the first "
                     + ("group" if has_evolution(idata) else "sample")
                     + "; divergent transitions (if any, red) show where the sampler had "
                     "difficulties.")
        + "<h3>Posterior predictive check</h3>" + _ppc_text(idata)
        + figs.embed_pages("ppc", partial(ppc_figure, idata), sample_labels(idata),
                           "Observed passing at each sieve against the 5-95 % interval of "
                           "replicated sieve analyses (posterior_predictive.passing)."))
    comparison = _comparison_section(idata, figs, sections)
    provenance = provenance_section(idata, sections.h2("provenance", "Provenance"))
    body = [f"<h1>{escape(title)}</h1>", status_banner(idata), sections.contents(),
            _header(idata, rows + law_rows, run), psd, summary, evolution, indices,
            stability, diagnostics, comparison, provenance]
    return atomic_write_text(page(title, "\n".join(body)), out_dir / "report.html")
