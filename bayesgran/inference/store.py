"""Writing and reading results: NetCDF files written atomically, never clobbered."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

from ..errors import BayesgranError

__all__ = ["ResultExistsError", "atomic_write", "atomic_write_bytes", "atomic_write_text",
           "read_netcdf", "write_netcdf"]


class ResultExistsError(BayesgranError, FileExistsError):
    """A result file exists and ``force`` was not given."""


def atomic_write(path, write, force: bool = False) -> Path:
    """Call ``write(tmp)`` on a temporary file next to ``path``, then rename it there.

    Refuses to replace an existing ``path`` unless ``force``; an interrupted write
    leaves the earlier file intact and no temporary file behind.
    """
    path = Path(path)
    if path.exists() and not force:
        raise ResultExistsError(f"{path} exists; pass --force (force=True) to replace it")
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".part", dir=path.parent)
    os.close(fd)
    try:
        write(tmp)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp's 0600 would hide results from co-workers
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return path


def write_netcdf(idata, path, force: bool = False) -> Path:
    """Write an InferenceData to NetCDF through a temporary file and an atomic rename.

    An interrupted write leaves any earlier file at ``path`` intact.
    """
    return atomic_write(path, lambda tmp: idata.to_netcdf(tmp, engine="netcdf4"), force)


def atomic_write_text(text: str, path, force: bool = True) -> Path:
    """Write a text file atomically (reports are regenerated, so ``force`` defaults on)."""
    return atomic_write(path, lambda tmp: Path(tmp).write_text(text, encoding="utf-8"), force)


def atomic_write_bytes(data: bytes, path, force: bool = True) -> Path:
    """Write a binary file (a report figure) atomically; ``force`` defaults on."""
    return atomic_write(path, lambda tmp: Path(tmp).write_bytes(data), force)


def read_netcdf(path):
    """Open a result file as ``arviz.InferenceData`` (loaded into memory)."""
    from .._arviz import az

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such result file")
    idata = az.from_netcdf(path)
    for group in idata.groups():
        idata[group].load()
    return idata
