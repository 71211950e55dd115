"""The parts every report page has: a banner on a partial result, and the provenance
(scene, data hashes, seeds, versions) recorded by :func:`bayesgran.provenance.stamp`."""

from __future__ import annotations

from html import escape
from pathlib import PurePath

from ..provenance import read_provenance
from ._html import cell, display_path, table

__all__ = ["provenance_section", "status_banner"]

_BANNER = ("background:#fbd5d0;color:#8b1a0e;border:2px solid #8b1a0e;padding:.6em 1em;"
           "font-size:1.1em")


def status_banner(idata) -> str:
    """A red banner when the result is partial (``complete = 0``), else ``""``."""
    attrs = idata.posterior.attrs
    if int(attrs.get("complete", 1)):
        return ""
    sizes = idata.posterior.sizes
    return (f'<p class="partial" style="{_BANNER}"><b>PARTIAL RESULT: interrupted at '
            f"{escape(str(attrs.get('interrupted', '?')))}, {sizes['draw']} draws of "
            f"{attrs.get('draws_planned', '?')}</b> ({sizes['chain']} of "
            f"{attrs.get('chains_planned', '?')} chains). The run did not finish: the "
            "intervals and diagnostics below describe the draws made so far, not the "
            "calibration the scene asks for; run it again to completion.</p>")


def _rows(prov: dict) -> list[tuple[str, str]]:
    """(item, value as HTML) rows of the provenance table. Paths of the machine that ran
    are shown relative to the scene file's folder (or as the file name), the recorded
    absolute path in the tooltip."""
    def text(key):
        return escape(str(prov.get(key, "?")))

    scene = prov.get("scene_file")
    base = None if scene is None else PurePath(str(scene)).parent

    def path(key):
        if key not in prov:
            return "?"
        shown = display_path(prov[key], base if key != "working_dir" else None)
        return f'<span title="{text(key)}">{escape(shown)}</span>'

    roles = [k.removeprefix("data_file_") for k in prov if k.startswith("data_file_")]
    return [("scene file", path("scene_file")), ("scene sha256", text("scene_sha256")),
            *((f"data: {role}", f"{path(f'data_file_{role}')}<br>sha256 "
               f"{text(f'data_sha256_{role}')}") for role in roles),
            *((f"random seed: {k.removeprefix('seed_')}", text(k)) for k in prov
              if k.startswith("seed_")),
            ("started, ended (UTC)", f"{text('started_utc')}, {text('ended_utc')}"),
            ("command (in folder)", f"{text('command')} ({path('working_dir')})"),
            ("platform, cores", f"{text('platform')}, {text('cpu_count')}"),
            ("versions", ", ".join(f"{escape(k.removeprefix('version_'))} {text(k)}"
                                   for k in prov if k.startswith("version_")))]


def provenance_section(idata, heading: str) -> str:
    """The provenance under ``heading``: scene, data files and hashes, seeds, times,
    command, platform and versions, and the scene file's text as it was run."""
    prov = read_provenance(idata)
    if not prov:
        return (heading + '<p class="note">This file records no provenance (written '
                "before bayesgran recorded it): the scene, data and versions that made it "
                "are unknown.</p>")
    body = [[cell(escape(k), "name"), cell(v, "name")] for k, v in _rows(prov)]
    toml = prov.get("scene_toml")
    text = ("" if toml is None else "<details><summary>Scene file as run</summary><pre>"
            f"{escape(toml)}</pre></details>")
    return (heading + "<p>What made this result, so that it can be reproduced: run the "
            "scene file below on data files with these sha256 hashes, with these package "
            "versions.</p>" + table(["item", "value"], body, "meta") + text)
