"""Small HTML building blocks shared by the report sections (cells, tables, figures)."""

from __future__ import annotations

import base64
import math
from html import escape
from pathlib import Path

import numpy as np

from ..inference.store import atomic_write_bytes
from .figures import png_bytes
from .results import ESS_MIN, RHAT_MAX

__all__ = ["num", "cell", "table", "meta_value", "interval", "STAT_HEADER", "stat_cells",
           "flag_notes", "Figures", "Sections"]


def num(x, kind: str = "g") -> str:
    """A table number: ESS as integer, R-hat with 3 decimals, others 4 significant."""
    if x is None or not math.isfinite(x):
        return "&mdash;"
    return {"ess": f"{x:.0f}", "rhat": f"{x:.3f}"}.get(kind, f"{x:.4g}")


def cell(text: str, cls: str = "", title: str = "") -> str:
    """A ``<td>`` with optional class and tooltip."""
    attrs = (f' class="{cls}"' if cls else "") + (f' title="{escape(title)}"' if title else "")
    return f"<td{attrs}>{text}</td>"


def table(header, rows, cls: str = "") -> str:
    """An HTML table; the first column is a (left-aligned) name column."""
    head = "".join(f'<th class="name">{h}</th>' if i == 0 else f"<th>{h}</th>"
                   for i, h in enumerate(header))
    body = "".join(f"<tr>{''.join(r)}</tr>" for r in rows)
    cls = f' class="{cls}"' if cls else ""
    return f"<table{cls}><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


def meta_value(value) -> str:
    """A metadata value as HTML (numbers with 4 significant digits)."""
    if isinstance(value, (float, np.floating)):
        return num(float(value))
    return escape(str(value))


def interval(median: float, low: float, high: float) -> str:
    """``median [low, high]`` with 3 significant digits (&mdash; when unknown)."""
    if not math.isfinite(median):
        return "&mdash;"
    return f"{median:.3g} [{low:.3g}, {high:.3g}]"


STAT_HEADER = ["quantity", "units", "mean", "sd", "5 %", "95 %", "r_hat", "ess_bulk",
               "ess_tail"]
"""Columns of a posterior summary table (:func:`stat_cells`)."""

FLAG_NOTES = {
    "r_hat": f"r_hat &gt; {RHAT_MAX}: the chains disagree, the posterior of this quantity "
             "has not converged; run longer (more tune and draws) or check for "
             "multimodality or a poorly identified parameter.",
    "ess": f"ess_bulk &lt; {ESS_MIN}: too few effective draws for reliable intervals; "
           "run more draws.",
}


def stat_cells(row) -> list[str]:
    """The :data:`STAT_HEADER` cells of a :class:`~bayesgran.report.results.SummaryRow`,
    R-hat and ESS flagged."""
    s = row.stats
    return [cell(escape(row.label), "name", row.long_name), cell(escape(row.units)),
            *(cell(num(s[k])) for k in ("mean", "sd", "q5", "q95")),
            cell(num(s["r_hat"], "rhat"), "flag" if row.bad_rhat else ""),
            cell(num(s["ess_bulk"], "ess"), "flag" if row.bad_ess else ""),
            cell(num(s["ess_tail"], "ess"))]


def flag_notes(rows) -> str:
    """Notes naming the rows with flagged R-hat or ESS."""
    notes = [(FLAG_NOTES["r_hat"], [r.label for r in rows if r.bad_rhat]),
             (FLAG_NOTES["ess"], [r.label for r in rows if r.bad_ess])]
    return "".join(f'<p class="note"><b>Flagged</b> ({escape(", ".join(labels))}): {text}</p>'
                   for text, labels in notes if labels)


class Figures:
    """Saves figures under ``figures/`` and returns their embedded HTML."""

    def __init__(self, directory: Path):
        self.directory = directory
        directory.mkdir(parents=True, exist_ok=True)

    def embed(self, name: str, fig, caption: str) -> str:
        png = png_bytes(fig)
        atomic_write_bytes(png, self.directory / f"{name}.png")
        data = base64.b64encode(png).decode("ascii")
        return (f'<figure><img src="data:image/png;base64,{data}" alt="{escape(name)}">'
                f"<figcaption>{caption}</figcaption></figure>")


class Sections:
    """Numbers the ``<h2>`` headings in the order they are made and lists them."""

    def __init__(self):
        self.entries: list[tuple[str, str]] = []

    def h2(self, anchor: str, title: str) -> str:
        self.entries.append((anchor, title))
        return f"<h2 id='{anchor}'>{len(self.entries)}. {escape(title)}</h2>"

    def contents(self) -> str:
        """A one-line table of contents."""
        links = " &middot; ".join(f"<a href='#{a}'>{i}. {escape(t)}</a>"
                                  for i, (a, t) in enumerate(self.entries, 1))
        return f'<p class="toc">Contents: {links}</p>'
