"""The report of a design (``bayesgran design``): which candidate test teaches most.

Built from ``design.json`` alone. Sections: the ranking (expected information gain about
the target, its bootstrap se, cost and information per day), the greedy batches, and
the two estimators against each other (EIG about all parameters, Laplace against nested
Monte Carlo, with their rank correlation).

:func:`build_check_report` reports a design's simulation check
(``benchmarks/design_check_*.py``, :mod:`bayesgran.design.check`): per synthetic truth,
the predicted EIG of the top- and the bottom-ranked candidate against the contraction
of the target's posterior sd it realised.
"""

from __future__ import annotations

import json
import math
from html import escape
from pathlib import Path

import numpy as np

from ..design.check import contraction_summary
from ..inference.store import atomic_write_text
from ._html import Figures, Sections, cell, num, page, seconds, table

__all__ = ["build_design_report", "build_check_report"]

ISSUE_TRUTHS = 10
"""Truths the issue asks the simulation check for."""

CHECK_COLOURS = {"top": "#2c7fb8", "bottom": "#e08a00"}
"""Colours of the top- and the bottom-ranked candidate in the check's figure."""


def _ranking_figure(rows, target):
    from matplotlib.figure import Figure

    rows = sorted(rows, key=lambda r: r["rank"], reverse=True)
    names = [r["name"] for r in rows]
    y = np.arange(len(rows))
    per_day = [r["eig_per_day"] for r in rows]
    fig = Figure(figsize=(10.0, 0.35 * len(rows) + 1.6), layout="constrained")
    ax, bx = fig.subplots(1, 2, sharey=True)
    ax.barh(y, [r["eig"] for r in rows], xerr=[2 * r["eig_se"] for r in rows],
            color="#2c7fb8", capsize=2)
    ax.set_yticks(y, names, fontsize=8)
    fig.suptitle(f"about {target}", fontsize=9)
    ax.set_xlabel("expected information gain (nats; bars: 2 se)")
    if all(v is not None for v in per_day):
        bx.barh(y, per_day, color="#7fcdbb")
        bx.set_xlabel("information per day of testing (nats per day)")
    else:
        bx.set_visible(False)
    return fig


def _estimator_panel(ax, rows, laplace, nested, what):
    """Laplace against nested Monte Carlo EIG (keys ``laplace``, ``nested`` and their
    ``_se``), the candidates where nested MC is no reference in grey."""
    lap = np.array([r[laplace] for r in rows])
    nmc = np.array([r[nested] for r in rows])
    good = np.array([r.get("nested_reliable", True) for r in rows])
    for sel, colour, label in ((good, "#2c7fb8", "nested MC a reference"),
                               (~good, "#bdbdbd", "inner ESS below 10: biased up")):
        if sel.any():
            ax.errorbar(nmc[sel], lap[sel],
                        xerr=[2 * r[nested + "_se"] for r, g in zip(rows, sel) if g],
                        yerr=[2 * r[laplace + "_se"] for r, g in zip(rows, sel) if g],
                        fmt="o", ms=4, color=colour, ecolor=colour, label=label)
    lim = [0.95 * min(lap[good].min(), nmc[good].min()) if good.any() else 0.0,
           1.05 * max(lap[good].max(), nmc[good].max()) if good.any() else 1.0]
    ax.plot(lim, lim, "k--", lw=0.8, label="equal")
    ax.set_xlabel(f"nested Monte Carlo EIG, {what} (nats)")
    ax.set_ylabel(f"Laplace EIG, {what} (nats)")
    ax.legend(fontsize=8)


def _estimators_figure(rows):
    """About the target (where the design has its nested reference) and about all
    parameters."""
    from matplotlib.figure import Figure

    about_target = "eig_nested" in rows[0]
    fig = Figure(figsize=(9.6 if about_target else 4.8, 4.4), layout="constrained")
    axes = fig.subplots(1, 2 if about_target else 1, squeeze=False)[0]
    if about_target:
        _estimator_panel(axes[0], rows, "eig", "eig_nested", "the target")
    _estimator_panel(axes[-1], rows, "eig_all_laplace", "eig_all_nested", "all parameters")
    return fig


def _reference_cell(row) -> str:
    """The nested reference about the target, ± its se, greyed where it is no reference."""
    if "eig_nested" not in row:
        return cell("")
    text = f"{num(row['eig_nested'])} &plusmn; {num(row['eig_nested_se'])}"
    if row.get("nested_reliable", True):
        return cell(text)
    return cell(text, "flag", "inner ESS below 10: not a reference (biased up)")


def _correlations(design) -> str:
    """The caption's Spearman rank correlations of the two estimators."""
    n = design.get("nested_reliable_candidates")
    text = (f"Spearman rank correlation over the {n} candidates where nested MC is a "
            f"reference: about all parameters {design['rank_correlation_laplace_nested']:.3f}")
    if "rank_correlation_target" in design:
        text += f", about the target {design['rank_correlation_target']:.3f}"
    return text + "."


def build_design_report(design_json, out_dir=None, title: str | None = None) -> Path:
    """Write ``report.html`` (and its figures) beside ``design.json``; returns its path."""
    path = Path(design_json)
    design = json.loads(path.read_text(encoding="utf-8"))
    out_dir = Path(out_dir) if out_dir is not None else path.parent
    figs, sections = Figures(out_dir / "figures"), Sections()
    rows = design["candidates"]
    target = design["target"] if isinstance(design["target"], str) else ", ".join(
        design["target"])
    title = title or f"Design: {Path(design['scene']).stem}"
    ranked = sorted(rows, key=lambda r: r["rank"])
    ranking = table(["candidate", "rank", "EIG about target (nats)", "bootstrap se",
                     "nested MC reference (nats)", "cost (days)", "nats per day"],
                    [[cell(escape(r["name"]), "name"), cell(str(r["rank"])), cell(num(r["eig"])),
                      cell(num(r["eig_se"])), _reference_cell(r),
                      cell("" if r["cost_days"] is None else num(r["cost_days"])),
                      cell("" if r["eig_per_day"] is None else num(r["eig_per_day"]))]
                     for r in ranked])
    batches = table(["batch", "EIG (nats)", "cost (days)"],
                    [[cell(escape(" + ".join(b["candidates"])), "name"), cell(num(b["eig"])),
                      cell("" if b["cost_days"] is None else num(b["cost_days"]))]
                     for b in design["greedy_batches"]])
    nested = design["nested"]
    parts = [
        f"<p>Belief: {escape(design['belief'])} ({design['belief_draws']} draws). Target: "
        f"{escape(target)}. An EIG of g nats about a scalar shrinks its posterior sd by the "
        f"factor exp(-g) (Gaussian approximation).</p>",
        sections.h2("ranking", "Ranking") + figs.embed(
            "ranking", _ranking_figure(rows, target),
            "Laplace expected information gain of each candidate about the target, best "
            "on top, and per day of testing where the candidates give a cost.") + ranking,
        sections.h2("batches", "Greedy batches") + batches,
        sections.h2("estimators", "The two estimators") + figs.embed(
            "estimators", _estimators_figure(rows),
            f"Laplace (Fisher information at the belief's draws) against nested Monte Carlo "
            f"(N = {nested['outer']} outcomes, M = {nested['inner']} inner draws; biased "
            f"upward, O(1/M) about all parameters, O(1/ESS) about the target, where it is the "
            f"expected log ratio of the target's sd by importance weights). "
            + _correlations(design))]
    body = f"<h1>{escape(title)}</h1>" + sections.contents() + "\n".join(parts)
    return atomic_write_text(page(title, body), out_dir / "report.html")


def _two_se(entry) -> float:
    """Twice the predicted EIG's se of a candidate entry (0 when not given)."""
    se = entry.get("predicted_eig_se")
    return 2.0 * se if se is not None and math.isfinite(se) else 0.0


def _legend_below(ax):
    """The panel's legend under its x label, where it covers no point."""
    ax.legend(fontsize=8, ncols=2, loc="upper center", bbox_to_anchor=(0.5, -0.14))


def _contraction_panel(ax, rows):
    """Realised against predicted contraction, one point per truth and candidate."""
    values = [0.0]
    for label, colour in CHECK_COLOURS.items():
        pred = [r[label]["predicted_eig"] for r in rows]
        real = [r[label]["realised"] for r in rows]
        values += pred + real
        ax.errorbar(pred, real, xerr=[_two_se(r[label]) for r in rows], fmt="o", ms=4,
                    color=colour, ecolor=colour, label=f"{label}-ranked candidate")
    pad = 0.05 * (max(values) - min(values))
    lim = [min(values) - pad, max(values) + pad]
    ax.plot(lim, lim, "k--", lw=0.8, label="realised = predicted")
    ax.set_xlabel("predicted: Laplace EIG (nats; bars: 2 se)")
    ax.set_ylabel("realised: ln(sd before / sd after) (nats)")
    _legend_below(ax)


def _lead_panel(ax, rows, lead):
    """Per truth, the top candidate's realised (and predicted) lead over the bottom one,
    and the mean realised lead with a 2-se bar."""
    x = np.arange(1, len(rows) + 1)
    ax.axhline(0.0, color="k", lw=0.8)
    ax.plot(x, [r["top"]["predicted_eig"] - r["bottom"]["predicted_eig"] for r in rows],
            "D", ms=5, mfc="none", color="#7f7f7f", label="predicted, per truth")
    ax.plot(x, [r["top"]["realised"] - r["bottom"]["realised"] for r in rows], "o", ms=4,
            color="#31a354", label="realised, per truth")
    se = lead["se"]
    ax.errorbar([x[-1] + 1.5], [lead["mean"]], yerr=[2 * se] if math.isfinite(se) else None,
                fmt="s", ms=6, color="k", capsize=3, label="mean realised (bar: 2 se)")
    ax.set_xticks([*x, x[-1] + 1.5], [*map(str, x), "mean"], fontsize=8)
    ax.set_xlabel("truth")
    ax.set_ylabel("top minus bottom contraction (nats)")
    _legend_below(ax)


def _check_figure(rows, lead, target):
    from matplotlib.figure import Figure

    fig = Figure(figsize=(10.0, 4.4), layout="constrained")
    ax, bx = fig.subplots(1, 2)
    _contraction_panel(ax, rows)
    _lead_panel(bx, rows, lead)
    if target:
        fig.suptitle(f"about {target}", fontsize=9)
    return fig


def _truth_cells(k, row):
    """The cells of one truth: index, sd before, and per candidate name, predicted EIG
    and realised contraction (the top's flagged where the bottom contracted more)."""
    top, bottom = row["top"], row["bottom"]
    behind = top["realised"] <= bottom["realised"]
    return [cell(str(k), "name"), cell(num(row["sd_before"])),
            cell(escape(top["candidate"]), "name"), cell(num(top["predicted_eig"])),
            cell(num(top["realised"]), "flag" if behind else "",
                 "the bottom-ranked candidate contracted more" if behind else ""),
            cell(escape(bottom["candidate"]), "name"), cell(num(bottom["predicted_eig"])),
            cell(num(bottom["realised"]))]


def _plus_minus(mean, se) -> str:
    """``mean ± se`` as the check's tables show it."""
    return f"{num(mean)} &plusmn; {num(se)}"


def _summary_part(summary) -> str:
    """The means over the truths: a table per candidate and the top's lead."""
    rows = [[cell(f"{label}-ranked", "name"), cell(num(s["predicted_mean"])),
             cell(_plus_minus(s["realised_mean"], s["realised_se"])),
             cell(_plus_minus(s["difference_mean"], s["difference_se"]))]
            for label, s in ((k, summary[k]) for k in ("top", "bottom"))]
    lead = summary["top_minus_bottom_realised"]
    return (table(["candidate", "predicted mean (nats)", "realised mean &plusmn; se (nats)",
                   "realised &minus; predicted &plusmn; se (nats)"], rows)
            + f"<p>Top minus bottom realised contraction: {_plus_minus(lead['mean'], lead['se'])}"
            f" nats. The top candidate contracts more in "
            f"{lead['truths_where_top_contracts_more']} of {lead['truths']} truths.</p>")


def _check_opening(result, n) -> str:
    """What the check did, its target and time, and a note when truths are missing."""
    target = f"Target: {escape(result['target'])}. " if result.get("target") else ""
    time = f" in {seconds(result['seconds'])}" if result.get("seconds") is not None else ""
    text = (f"<p>{target}{n} synthetic truths{time}. For each, a first programme is "
            f"calibrated, the design ranks the candidates from that posterior, and the top- "
            f"and the bottom-ranked candidate are each run on the truth (simulated) and the "
            f"programme calibrated again. Predicted contraction: the Laplace EIG about the "
            f"target; realised: ln(sd before / sd after) of the target over the posterior "
            f"draws, whose expectation is the EIG for a Gaussian posterior.</p>")
    if n < ISSUE_TRUTHS:
        text += (f'<p class="note">{n} of the {ISSUE_TRUTHS} truths the issue asks for: the '
                 f"run is incomplete or was cut short; the means and se are over these "
                 f"{n}{' (an se needs two)' if n < 2 else ''}.</p>")
    return text


def build_check_report(check_json, out_dir=None, title: str | None = None) -> Path:
    """Write ``report.html`` (and its figure) of a design's simulation check.

    Parameters
    ----------
    check_json : path-like
        The check's results (``benchmarks/design_check_*.py``): ``truths``, one row per
        truth with ``sd_before`` and ``top`` and ``bottom`` dicts (``candidate``,
        ``predicted_eig``, optional ``predicted_eig_se``, ``realised``); optional
        ``target`` and ``seconds``.
    out_dir : path-like, optional
        Folder of ``report.html`` and ``figures/``; the JSON's folder by default.
    title : str, optional
        The page title; ``Design check: <JSON file stem>`` by default.

    Returns
    -------
    Path
        The written ``report.html``.

    Notes
    -----
    The summary is computed from the rows by
    :func:`~bayesgran.design.check.contraction_summary`, not read from the JSON.
    """
    path = Path(check_json)
    result = json.loads(path.read_text(encoding="utf-8"))
    out_dir = Path(out_dir) if out_dir is not None else path.parent
    figs, sections = Figures(out_dir / "figures"), Sections()
    rows = result["truths"]
    summary = contraction_summary(rows)
    title = title or f"Design check: {path.stem}"
    truths = table(["truth", "sd before", "top candidate", "predicted (nats)",
                    "realised (nats)", "bottom candidate", "predicted (nats)",
                    "realised (nats)"],
                   [_truth_cells(k, r) for k, r in enumerate(rows, 1)])
    parts = [
        _check_opening(result, len(rows)),
        sections.h2("contraction", "Predicted against realised") + figs.embed(
            "check", _check_figure(rows, summary["top_minus_bottom_realised"],
                                   result.get("target")),
            "Left: realised contraction of the target's posterior sd against the "
            "predicted one (Laplace EIG), per truth, for the top- and the bottom-ranked "
            "candidate; on the dashed line the estimator is exact. Right: per truth, how "
            "much more the top candidate contracted than the bottom one (realised, and as "
            "predicted), and the mean over the truths; above zero the top candidate "
            "taught more."),
        sections.h2("summary", "Summary") + _summary_part(summary),
        sections.h2("truths", "Per truth") + truths]
    body = f"<h1>{escape(title)}</h1>" + sections.contents() + "\n".join(parts)
    return atomic_write_text(page(title, body), out_dir / "report.html")
