"""Writing and reading results: NetCDF files written atomically, never clobbered.

While a run works towards a result ``<dir>/posterior.nc``, a marker
``<dir>/posterior.nc.running`` (JSON: pid, host, start time, scene file and hash)
says so (:func:`open_run`); it is removed once the result has been renamed into
place (:func:`close_run`), and rewritten with the state ``interrupted`` or
``failed`` when the run stops early. A marker left ``running`` by a process that no
longer exists belongs to a run that was killed. An interrupted run's draws go to
``<dir>/posterior.partial.nc`` (:func:`partial_path`), never to the result's name.
"""

from __future__ import annotations

import contextlib
import json
import os
import socket
import tempfile
from pathlib import Path

from ..errors import BayesgranError, ResultExistsError
from ..io.atomic import atomic_write

__all__ = ["OutputError", "ResultExistsError", "RunInProgressError", "atomic_write",
           "atomic_write_bytes", "atomic_write_text", "check_output_dir", "close_run",
           "marker_path", "open_run", "partial_path", "partial_report_dir", "read_marker",
           "read_netcdf", "write_netcdf"]


class RunInProgressError(ResultExistsError):
    """Another run, possibly still alive, is writing the same result; ``force`` not given."""


class OutputError(BayesgranError, OSError):
    """The output folder cannot be made or written."""


def check_output_dir(path) -> Path:
    """Refuse, in one line, an output folder a run could not write (before the run
    builds anything): a path that is, or lies under, something that is not a folder
    (a file, ``/dev/null``), or whose nearest existing folder refuses a new entry (a
    read-only or virtual file system such as ``/sys``). Leaves nothing behind: the
    write is tried with a temporary folder, removed at once."""
    path = Path(path)
    existing = next(p for p in (path, *path.parents) if p.exists() or p.is_symlink())
    if not existing.is_dir():
        what = "a file" if existing.is_file() else "not a folder"
        where = "is" if existing == path else f"lies under {existing}, which is"
        raise OutputError(f"output folder {path} {where} {what}; name a folder with --out "
                          "or [output] dir")
    try:
        os.rmdir(tempfile.mkdtemp(prefix=".bayesgran-probe-", dir=existing))
    except OSError as exc:
        raise OutputError(f"output folder {path}: cannot write in {existing} "
                          f"({exc.strerror or exc})") from None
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


def partial_path(result) -> Path:
    """Where an interrupted run keeps its draws: ``posterior.nc`` -> ``posterior.partial.nc``."""
    result = Path(result)
    return result.with_name(f"{result.stem}.partial{result.suffix}")


def partial_report_dir(result) -> Path:
    """Where the report of a partial result goes (``partial/`` beside the result), so
    that it never replaces the complete result's report."""
    return Path(result).parent / "partial"


def marker_path(result) -> Path:
    """The marker of a run writing ``result``: ``posterior.nc`` -> ``posterior.nc.running``."""
    result = Path(result)
    return result.with_name(f"{result.name}.running")


def read_marker(result) -> dict | None:
    """The marker of a run writing ``result`` (see the module docstring), or None."""
    path = marker_path(result)
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        return None
    except (OSError, ValueError) as exc:
        return {"state": f"unreadable ({exc})"}


def _alive(marker: dict) -> bool:
    """Whether a marker's process may still run (another host's cannot be checked)."""
    if marker.get("host") != socket.gethostname():
        return True
    try:
        os.kill(int(marker["pid"]), 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # alive, another user's
        return True
    return int(marker["pid"]) != os.getpid()  # this process: an earlier run in it ended


def _describe(marker: dict) -> str:
    return (f"pid {marker.get('pid', '?')} on {marker.get('host', '?')}, started "
            f"{marker.get('started_utc', '?')}, scene {marker.get('scene_file', '?')}")


def _previous_run(result: Path, marker: dict) -> str:
    """What a new run says about the run that left ``marker``."""
    state, who = marker.get("state"), _describe(marker)
    if state == "interrupted":
        return f"the previous run on {result} ({who}) was interrupted: {marker.get('note', '')}"
    if state == "running":
        return (f"a previous run on {result} ({who}) did not finish: it was killed or its "
                "machine stopped; any earlier result there is intact")
    return f"the previous run on {result} ({who}) ended {state}: {marker.get('note', '')}"


def open_run(result, prov: dict, force: bool = False) -> str | None:
    """Write the marker of a run that starts working towards ``result``.

    Parameters
    ----------
    result : path-like
        The result file the run will write, e.g. ``reports/demo/posterior.nc``.
    prov : dict
        The run's provenance (:func:`bayesgran.provenance.provenance`): its scene file
        and hash and start time go into the marker.
    force : bool
        Start even when the marker of a run that may still be alive is there.

    Returns
    -------
    str or None
        What is known of a previous run that left its marker (killed, interrupted or
        failed), for the user; None when there was none.

    Raises
    ------
    RunInProgressError
        The marker's process is alive (or on another host) and ``force`` is not given.
    """
    result = Path(result)
    result.parent.mkdir(parents=True, exist_ok=True)
    with _folder_lock(result.parent):   # check and write as one step between processes
        marker = read_marker(result)
        note = None
        if marker is not None:
            if marker.get("state") == "running" and _alive(marker) and not force:
                raise RunInProgressError(f"another run ({_describe(marker)}) is writing "
                                         f"{result} (marker {marker_path(result)}); wait for "
                                         "it, or pass --force if it is gone")
            note = _previous_run(result, marker)
        record = {"state": "running", "pid": os.getpid(), "host": socket.gethostname(),
                  "started_utc": prov.get("started_utc"), "scene_file": prov.get("scene_file"),
                  "scene_sha256": prov.get("scene_sha256"), "command": prov.get("command")}
        atomic_write_text(json.dumps(record, indent=1) + "\n", marker_path(result))
    return note


@contextlib.contextmanager
def _folder_lock(folder: Path):
    """An exclusive ``flock`` on the folder itself (no lock file left behind; the kernel
    releases it if the process dies), so that two runs starting at the same instant
    cannot both find no live marker: the second waits, then sees the first's."""
    import fcntl

    fd = os.open(folder, os.O_RDONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)


def close_run(result, state: str, note: str = "") -> None:
    """End the marker of the run writing ``result``.

    Parameters
    ----------
    result : path-like
        The run's result file.
    state : str
        ``"complete"`` (the result is in place: the marker is removed),
        ``"interrupted"`` or ``"failed"`` (the marker is rewritten with this state).
    note : str
        What happened, e.g. where the partial draws are; ``ended_utc`` records when.
    """
    from ..provenance import utc_iso

    path = marker_path(result)
    if state == "complete":
        path.unlink(missing_ok=True)
        return
    record = {**(read_marker(result) or {}), "state": state, "note": note,
              "ended_utc": utc_iso()}
    atomic_write_text(json.dumps(record, indent=1) + "\n", path)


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
