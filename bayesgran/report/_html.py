"""Small HTML building blocks shared by the report sections (cells, tables, figures)."""

from __future__ import annotations

import ast
import base64
import json
import math
import os
from html import escape
from pathlib import Path

import numpy as np

from ..inference.store import atomic_write_bytes
from .figures import png_bytes
from .results import ESS_MIN, RHAT_MAX

__all__ = ["CSS", "page", "num", "cell", "table", "meta_value", "readable", "display_path",
           "seconds", "interval", "STAT_HEADER", "stat_cells", "flag_notes", "Figures",
           "Sections"]

CSS = """
body { font-family: system-ui, -apple-system, "Segoe UI", Roboto, sans-serif; color: #222;
       max-width: 1250px; margin: 0 auto; padding: 1em 2em 3em; line-height: 1.45; }
h1 { border-bottom: 3px solid #2c7fb8; padding-bottom: .2em; }
h2 { border-bottom: 1px solid #bbb; margin-top: 2em; padding-bottom: .15em; }
table { border-collapse: collapse; margin: .6em 0 1em; font-size: .9em; }
th, td { border: 1px solid #ccc; padding: .25em .6em; text-align: right; }
th { background: #eef3f8; } td.name, th.name { text-align: left; }
table.meta td, table.meta th { text-align: left; }
td.flag { background: #fbd5d0; color: #8b1a0e; font-weight: 600; }
.note { background: #fff4e5; border-left: 4px solid #e08a00; padding: .4em .8em; margin: .5em 0; }
.ok { background: #eaf6ea; border-left: 4px solid #3a9a3a; padding: .4em .8em; margin: .5em 0; }
.howto { background: #f4f6f8; padding: .6em 1em; border-radius: 4px; }
figure { margin: 1em 0; } figure img { max-width: 100%; border: 1px solid #ddd; }
figcaption { font-size: .9em; color: #555; }
td.iv { white-space: nowrap; }
td.unsure { background: #fff0c8; color: #7a4b00; font-weight: 600; }
td.name { max-width: 40em; }
.toc { font-size: .9em; color: #444; }
.blocks { display: flex; flex-wrap: wrap; gap: 0 1.5em; align-items: flex-start; }
.block { flex: 0 0 auto; width: min-content; }
.block p { font-size: .9em; margin: .2em 0; min-width: 24em; } .block table { font-size: .82em; }
details { margin: .6em 0 1em; } summary { cursor: pointer; font-weight: 600; }
pre { white-space: pre-wrap; }
img { max-width: 100%; }
table.params td, table.params th, table.facts td, table.facts th { border: 1px solid #ccc;
       padding: 3px 6px; }
table.params td.text { text-align: left; }
"""
"""The style sheet of every report page."""


def page(title: str, body: str) -> str:
    """A whole report page (self-contained HTML: styles inline, figures embedded)."""
    return (f'<!DOCTYPE html><html lang="en"><head><meta charset="utf-8">'
            f"<title>{escape(title)}</title><style>{CSS}</style></head><body>"
            f"{body}</body></html>")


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


def seconds(value) -> str:
    """A duration in seconds as text with its units, and in minutes above 120 s."""
    v = float(value)
    return f"{v:.4g} s" + (f" = {v / 60:.3g} min" if v > 120 else "")


def display_path(path, base=None) -> str:
    """A recorded absolute path as a reader can use it on another machine: relative to
    ``base`` (e.g. the scene file's folder) when it lies in that folder or in one beside
    it (``../data/x.csv``), else the file name only; relative paths as they are."""
    path = str(path)
    if not os.path.isabs(path):
        return path
    if base is not None and os.path.isabs(str(base)):
        rel = os.path.relpath(path, str(base))
        if rel.split(os.sep).count(os.pardir) <= 1:
            return rel
    return Path(path).name


def _parsed(text: str):
    """A stored attribute's text as the value it spells (JSON or a Python literal, as
    ``str(dict)`` writes it), or the text itself."""
    stripped = text.strip()
    if stripped in ("True", "False"):
        return stripped == "True"
    if stripped[:1] in "{[(":
        for parse in (json.loads, ast.literal_eval):
            try:
                return parse(stripped)
            except (ValueError, SyntaxError):
                continue
    return text


def readable(value, key: str = "", base=None) -> str:
    """A run attribute as plain text: no reprs.

    Booleans (and the ``complete`` flag) as yes/no, empty containers as "none", dicts
    as ``k = v`` pairs, lists and tuples joined by commas (also when stored as their
    text), times (keys ending in ``seconds`` or ``_time``) in s (and min), absolute
    paths (keys naming a file, path or folder) by :func:`display_path` from ``base``,
    numbers with 4 significant digits.
    """
    if isinstance(value, bytes):
        value = value.decode()
    if isinstance(value, str):
        value = _parsed(value)
    if isinstance(value, np.ndarray):
        value = value.tolist()
    if isinstance(value, np.generic):
        value = value.item()
    key = key.lower()
    if value is None:
        return "-"
    if isinstance(value, bool) or (key == "complete" and value in (0, 1)):
        return "yes" if value else "no"
    if isinstance(value, (int, float)) and (key.endswith("seconds") or key.endswith("_time")):
        return seconds(value)
    if isinstance(value, str) and key.endswith(("file", "path", "_dir", "folder")):
        return display_path(value, base)
    if isinstance(value, dict):
        return ", ".join(f"{k} = {readable(v, str(k), base)}"
                         for k, v in value.items()) or "none"
    if isinstance(value, (list, tuple, set)):
        return ", ".join(readable(v, "", base) for v in value) or "none"
    if isinstance(value, float):
        return num(value)
    return str(value)


def meta_value(value, key: str = "", base=None) -> str:
    """A metadata value as HTML: :func:`readable` text, escaped."""
    text = readable(value, key, base)
    return "&mdash;" if text == "-" else escape(text)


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


PANELS_PER_PAGE = 12
"""Panels of a per-sample figure page (3 columns x 4 rows): a result with hundreds of
curves gets pages, not a 30,000-pixel image."""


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

    def embed_pages(self, name: str, draw, labels, caption: str,
                    per_page: int = PANELS_PER_PAGE) -> str:
        """One figure per page of at most ``per_page`` panels: ``draw(labels_of_page)``
        makes each (``name.png`` for one page, ``name_1.png``, ... for several)."""
        labels = list(labels)
        pages = [labels[i:i + per_page] for i in range(0, len(labels), per_page)] or [[]]
        if len(pages) == 1:
            return self.embed(name, draw(pages[0]), caption)
        return "".join(
            self.embed(f"{name}_{i}", draw(page), f"{caption} Page {i} of {len(pages)}: "
                       f"{escape(str(page[0]))} to {escape(str(page[-1]))}.")
            for i, page in enumerate(pages, 1))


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
