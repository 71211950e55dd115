"""The one atomic writer: a file is replaced whole or not at all.

Every file bayesgran writes (results, reports, figures, recovery replicates, data
files) goes through :func:`atomic_write`: the content is written to a temporary file
beside the target, flushed to disk, and renamed over it, so an interrupted run leaves
the earlier file intact and no temporary file behind.
"""

from __future__ import annotations

import contextlib
import io
import os
import stat
import tempfile
from pathlib import Path

from ..errors import ResultExistsError

__all__ = ["atomic_open", "atomic_write"]


def _mode(path: Path) -> int:
    """An existing file's permission bits; a new file's from the umask (0o666 & ~umask:
    mkstemp's 0o600 would hide results from co-workers)."""
    if path.exists():
        return stat.S_IMODE(path.stat().st_mode)
    umask = os.umask(0)
    os.umask(umask)
    return 0o666 & ~umask


def atomic_write(path, write, force: bool = False) -> Path:
    """Call ``write(tmp)`` on a temporary file next to ``path``, then rename it there.

    Refuses to replace an existing ``path`` unless ``force``
    (:class:`~bayesgran.errors.ResultExistsError`); keeps an existing file's
    permissions. Returns ``path``.
    """
    path = Path(path)
    if path.exists() and not force:
        raise ResultExistsError(f"{path} exists; pass --force (force=True) to replace it")
    path.parent.mkdir(parents=True, exist_ok=True)
    mode = _mode(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".part", dir=path.parent)
    os.close(fd)
    try:
        write(tmp)
        with open(tmp, "rb+") as fh:
            os.fsync(fh.fileno())
        os.chmod(tmp, mode)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return path


@contextlib.contextmanager
def atomic_open(path):
    """A text buffer whose content replaces ``path`` (UTF-8, newlines as written) when
    the block ends without an error (:func:`atomic_write`, ``force``)."""
    buffer = io.StringIO()
    yield buffer
    text = buffer.getvalue()
    atomic_write(path, lambda tmp: Path(tmp).write_text(text, encoding="utf-8", newline=""),
                 force=True)
