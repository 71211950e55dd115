"""Provenance of a run: what a result file records so that it can be reproduced.

:func:`provenance` collects, as flat NetCDF-safe attributes (str or int): the scene
file (path, full TOML text, sha256), the path and sha256 of every data file the scene
reads, the random seeds, the versions of bayesgran, Python and the libraries the
result depends on (the optional JAX and Dask ones only when installed), the sha256 of
bayesgran's own source (:func:`source_sha256`: the version number stays the same from
commit to commit, the source does not), the platform, the command line and its working
directory, the host's core count and the UTC start time of the run. Versions are read
from the installed package metadata, so nothing is imported: a PSD-only run does not
load JAX or Dask to record that they are there.

:func:`stamp` writes it on an ``arviz.InferenceData`` (all of it on ``posterior``, a
short form on every other group, so a group read alone still says where it came
from) or on an ``xarray.Dataset``, together with the end time and whether the run
completed. :func:`read_provenance` gets it back.
"""

from __future__ import annotations

import functools
import hashlib
import importlib.metadata
import os
import platform
import shlex
import sys
from dataclasses import asdict, fields, is_dataclass
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

from . import __version__

__all__ = ["PREFIX", "provenance", "read_provenance", "sha256_file", "source_sha256", "stamp",
           "utc_iso"]

PREFIX = "prov_"
"""Prefix of the provenance attributes in a result file (``prov_scene_sha256``, ...)."""

_LIBRARIES = ("numpy", "scipy", "pymc", "pytensor", "arviz", "xarray", "netCDF4",
              "matplotlib")
_OPTIONAL = ("jax", "jaxlib", "numpyro", "blackjax", "dask", "distributed")
_SHORT = ("scene_file", "scene_sha256", "version_bayesgran", "source_sha256_bayesgran",
          "started_utc", "ended_utc")
_SHORT_PREFIXES = ("data_file_", "data_sha256_", "seed_")


def sha256_file(path) -> str:
    """Hex sha256 of a file's bytes."""
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


@functools.cache
def source_sha256(root=None) -> str:
    """Hex sha256 of a package's Python source: every ``*.py`` file under ``root``
    (default: the installed bayesgran package), its relative path and bytes, in path
    order: the files on disk when a process first asks (cached). Two results with the
    same hash were computed by the same code."""
    root = Path(__file__).parent if root is None else Path(root)
    digest = hashlib.sha256()
    for path in sorted(root.rglob("*.py")):
        digest.update(path.relative_to(root).as_posix().encode() + b"\0")
        digest.update(path.read_bytes() + b"\0")
    return digest.hexdigest()


def utc_iso(moment: datetime | None = None) -> str:
    """``moment`` (default: now) as ISO 8601 UTC to the second, e.g. ``2025-05-01T12:00:00Z``."""
    moment = datetime.now(timezone.utc) if moment is None else moment.astimezone(timezone.utc)
    return moment.isoformat(timespec="seconds").replace("+00:00", "Z")


def _scene_files(scene) -> dict[str, Path]:
    """Every data file a scene reads, by role: the scene's ``<role>_path`` fields
    (``data``, ``isotropic``, ``oedometer``, ``mixtures``), those of its kind spec
    (``truth``), and ``data_2``, ``data_3``, ... for a triaxial scene's further files."""
    spec = scene.kind_spec
    spec = asdict(spec) if is_dataclass(spec) else (spec if isinstance(spec, dict) else {})
    own = {f.name: getattr(scene, f.name) for f in fields(scene) if f.name != "path"}
    files = {name.removesuffix("_path"): Path(value) for name, value in {**own, **spec}.items()
             if name.endswith("_path") and value is not None}
    extra = getattr(scene, "data_paths", ())[1:]  # a triaxial scene's further test files
    files.update({f"data_{i}": Path(value) for i, value in enumerate(extra, start=2)})
    return files


def _versions() -> dict[str, str]:
    versions = {"version_bayesgran": __version__,
                "source_sha256_bayesgran": source_sha256(),
                "version_python": platform.python_version()}
    versions.update({f"version_{name}": importlib.metadata.version(name)
                     for name in _LIBRARIES})
    for name in _OPTIONAL:
        try:
            versions[f"version_{name}"] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            continue  # not installed: the run cannot have used it
    return versions


def provenance(scene=None, *, seeds=None, data_files=None, argv=None,
               started: datetime | None = None) -> dict[str, str | int]:
    """The provenance of a run as flat NetCDF-safe attributes.

    Call it when the run starts: the data hashes are those of the files as they are
    read then.

    Parameters
    ----------
    scene : bayesgran.scene.Scene, optional
        The scene run: records its file (path, TOML text, sha256), every data file it
        reads (``data``, ``isotropic``, ``mixtures``, ``truth``) and its sampler seed
        (``seed_sampler``; the posterior predictive and other random draws of a run
        use seeds derived from it, e.g. ``random_seed + 1``).
    seeds : mapping of str to int, optional
        Further random seeds, recorded as ``seed_<name>`` (e.g. a recovery study's).
    data_files : mapping of str to path-like, optional
        Further data files by role, recorded as ``data_file_<role>`` and
        ``data_sha256_<role>``.
    argv : sequence of str, optional
        The command line (default ``sys.argv``).
    started : datetime.datetime, optional
        Start of the run (default: now).

    Returns
    -------
    dict of str to str or int
        Keys without the file prefix :data:`PREFIX`: ``scene_file``, ``scene_toml``,
        ``scene_sha256``, ``data_file_<role>``, ``data_sha256_<role>``,
        ``seed_<name>``, ``version_<package>`` (``version_python`` too),
        ``source_sha256_bayesgran``, ``platform``,
        ``command`` and the ``working_dir`` it ran in, ``cpu_count`` (cores of the host)
        and ``started_utc``.
    """
    prov: dict[str, str | int] = {}
    files = dict(data_files or {})
    all_seeds = dict(seeds or {})
    if scene is not None:
        scene_path = Path(scene.path).resolve()
        text = scene_path.read_bytes()  # read once: the hash is of the text recorded
        prov.update(scene_file=str(scene_path), scene_sha256=hashlib.sha256(text).hexdigest(),
                    scene_toml=text.decode("utf-8"))
        files = {**_scene_files(scene), **files}
        all_seeds = {"sampler": scene.sampler.random_seed, **all_seeds}
    for role, path in files.items():
        path = Path(path).resolve()
        prov[f"data_file_{role}"] = str(path)
        prov[f"data_sha256_{role}"] = sha256_file(path)
    prov.update({f"seed_{name}": int(seed) for name, seed in all_seeds.items()})
    prov.update(_versions())
    prov.update(platform=platform.platform(),
                command=shlex.join(sys.argv if argv is None else argv), working_dir=os.getcwd(),
                cpu_count=os.cpu_count() or 0, started_utc=utc_iso(started))
    return prov


def _prefixed(record: dict) -> dict:
    return {f"{PREFIX}{k}": v for k, v in record.items()}


def _short(record: dict) -> dict:
    return {k: v for k, v in record.items() if k in _SHORT or k.startswith(_SHORT_PREFIXES)}


def _write(attrs: dict, record: dict, interrupted: str | None) -> None:
    attrs.pop("interrupted", None)
    attrs.update(_prefixed(record), complete=int(interrupted is None))
    if interrupted is not None:
        attrs["interrupted"] = interrupted


def stamp(result, prov: dict, *, ended: datetime | None = None,
          interrupted: str | None = None):
    """Write a run's provenance and completion status on its result, in place.

    Parameters
    ----------
    result : arviz.InferenceData or xarray.Dataset
        An InferenceData gets all of ``prov`` on ``posterior`` (or, without a
        posterior, on its first group) and the short form (scene file and hash, data
        files and hashes, seeds, bayesgran version, start and end) on every other
        group; a Dataset gets all of it.
    prov : dict
        From :func:`provenance`.
    ended : datetime.datetime, optional
        End of the run (default: now), recorded as ``ended_utc``.
    interrupted : str, optional
        When the run was interrupted, e.g. ``"2025-05-01T12:00:00Z by SIGINT"``: every
        group gets ``complete = 0`` and ``interrupted`` holding this text; else
        ``complete = 1``.

    Returns
    -------
    arviz.InferenceData or xarray.Dataset
        ``result``.
    """
    import xarray as xr     # here, not at the top: reading a scene needs no xarray

    record = {**prov, "ended_utc": utc_iso(ended)}
    if isinstance(result, xr.Dataset):
        _write(result.attrs, record, interrupted)
        return result
    groups = result.groups()
    main = "posterior" if "posterior" in groups else groups[0]
    for group in groups:
        _write(result[group].attrs, record if group == main else _short(record), interrupted)
    return result


def _plain(value):
    return value.item() if isinstance(value, np.generic) else value


def read_provenance(result) -> dict[str, str | int]:
    """The provenance recorded by :func:`stamp`, keys without :data:`PREFIX`.

    Parameters
    ----------
    result : arviz.InferenceData or xarray.Dataset
        Read from the ``posterior`` group of an InferenceData (or, without one, its
        first group), from the attributes of a Dataset.

    Returns
    -------
    dict
        Empty when the result records no provenance (written before bayesgran did).
    """
    import xarray as xr

    if not isinstance(result, xr.Dataset):
        groups = result.groups()
        result = result["posterior" if "posterior" in groups else groups[0]]
    return {k.removeprefix(PREFIX): _plain(v) for k, v in result.attrs.items()
            if k.startswith(PREFIX)}
