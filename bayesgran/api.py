"""The library API: what the ``bayesgran`` commands do, as functions.

    import bayesgran
    bayesgran.validate("models/demo.toml")          # the "valid; ..." line
    posterior = bayesgran.run("models/demo.toml", out="reports/demo_nb")
    idata = bayesgran.load_result(posterior)        # arviz.InferenceData
    bayesgran.write_report(posterior)               # report.html beside it
    bayesgran.recover("models/recover_psd.toml", replicates=20)

``scene`` is a scene file's path or a :class:`~bayesgran.scene.Scene` (e.g. one read
with :func:`bayesgran.scene.load_scene` and changed with ``dataclasses.replace``).
Warnings (identifiability, PSD verdicts, an earlier interrupted run) go to stderr.
Every function raises :class:`~bayesgran.errors.BayesgranError` subclasses for bad
input, :class:`~bayesgran.inference.store.ResultExistsError` for a result that exists
without ``force``, and :class:`RunInterrupted` when Ctrl-C or SIGTERM stopped it.

While :func:`run` works, ``<out>/posterior.nc.running`` says so (pid, host, start, scene
hash). Ctrl-C (SIGINT) or SIGTERM stops it: the draws so far go to
``<out>/posterior.partial.nc`` (``complete = 0``, ``interrupted = "<time> by SIGINT"``),
an earlier ``posterior.nc`` is untouched and the marker says ``interrupted``. A run that
was killed leaves its marker ``running``; the next run in that folder says so on stderr
and goes ahead (its process is gone, nothing of it is in ``posterior.nc``), but refuses
while that process is still alive, unless ``force``. Every result records its
provenance (:mod:`bayesgran.provenance`); the report shows it, and a banner on a
partial result.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path
from typing import Mapping, Sequence

from . import __version__
from .errors import BayesgranError, SceneError
from .inference.store import ResultExistsError

__all__ = ["RunInterrupted", "load", "validate", "run", "compare", "write_report",
           "recover", "load_result"]


class RunInterrupted(BayesgranError):
    """Ctrl-C or SIGTERM stopped a run; ``exit_code`` is 128 + the signal number."""

    def __init__(self, message: str, exit_code: int):
        super().__init__(message)
        self.exit_code = exit_code


def load(scene):
    """``(scene, data)``: the validated scene (a path is read) and its data."""
    from .kinds import load_data
    from .scene import Scene, load_scene

    scene = scene if isinstance(scene, Scene) else load_scene(scene)
    return scene, load_data(scene)


def validate(scene) -> str:
    """Check the scene and its data and build its model(s), without sampling; the
    ``"<scene file>: valid; ..."`` line with the peak-memory estimate. Free parameters
    that no data block informs are named on stderr."""
    from .inference.memory import available_bytes, run_bytes, size_text
    from .kinds import get_kind

    scene, data = load(scene)
    models = _check_model(scene, data)
    _warn_uninformed(scene, data)
    need, have = run_bytes(models, scene.sampler.chains, scene.sampler.draws), available_bytes()
    memory = (f"; peak memory about {size_text(need)}"
              + (f" of {size_text(have)} available" if have else ""))
    return f"{scene.path}: valid; {get_kind(scene.kind).describe(scene, data)}{memory}"


def run(scene, out=None, *, force: bool = False, report: bool = True,
        progressbar: bool = True, argv: Sequence[str] | None = None) -> Path:
    """Calibrate a scene: ``<out>/posterior.nc`` (and ``report.html`` unless
    ``report=False``); returns the path of ``posterior.nc``.

    Parameters
    ----------
    scene : path or Scene
    out : path, optional
        Output folder (default: the scene's ``[output] dir``).
    force : bool
        Replace an existing ``posterior.nc``; run even above the memory estimate.
    report : bool
        Write ``report.html`` beside the result.
    progressbar : bool
        The sampler's progress bar.
    argv : sequence of str, optional
        The command line recorded in the provenance (default: this process's).
    """
    from dataclasses import replace

    from .inference.memory import check_memory
    from .inference.store import check_output_dir, close_run, open_run, write_netcdf
    from .interrupt import interrupted, interruptible
    from .kinds import cleaning_records
    from .provenance import provenance, stamp
    from .scene import Scene

    changed_in_python = isinstance(scene, Scene)
    scene, curves = load(scene)
    out_dir = check_output_dir(Path(out) if out else scene.output_dir)
    target = out_dir / "posterior.nc"
    if target.exists() and not force:
        raise ResultExistsError(f"{target} exists; pass --force to replace it")
    check_memory(_check_model(scene, curves), scene.sampler, scene.path, force)
    shown = _warn_uninformed(scene, curves)
    sampler = scene.sampler if progressbar else replace(scene.sampler, progressbar=False)
    prov = provenance(scene, argv=argv)
    edits = _edits(scene) if changed_in_python else []
    if edits:  # the scene file in the provenance is not all the run used
        prov["scene_edits"] = f"{', '.join(edits)} changed in Python after reading the file"
    cleaned = cleaning_records(curves)
    if cleaned:  # what the readers' cleaning did to the data, in the provenance too
        prov["data_cleaning"] = "; ".join(
            f"{r['path']} line {r['line']}: {r['action']} ({r['rule']})" for r in cleaned)
    previous = open_run(target, prov, force=force)
    if previous:
        print(f"bayesgran: warning: {previous}", file=sys.stderr)
    written = False
    try:
        with interruptible():
            idata = _sample(scene, curves, sampler)
            stop = interrupted()
            if stop:
                _keep_partial(idata, target, prov, sampler, stop)
            write_netcdf(stamp(idata, prov), target, force=force)
            written = True
            close_run(target, "complete")
            _drop_superseded_partial(target)
    except RunInterrupted:
        raise
    except BaseException as exc:
        if not written:
            close_run(target, "interrupted" if isinstance(exc, KeyboardInterrupt)
                      else "failed", f"{type(exc).__name__}: {exc}")
        raise
    _warn_findings(idata, shown)
    _warn_verdict(idata)
    if report:
        _report(idata, out_dir, scene.description or scene.name)
    return target


def compare(scene, models: Sequence[str], *, force: bool = False, progressbar: bool = True):
    """Calibrate each PSD model of ``models`` on the scene's curves and rank them by
    PSIS-LOO: the comparison table (``pandas.DataFrame``, as ``az.compare``)."""
    from dataclasses import replace

    from .inference.memory import check_memory
    from .interrupt import interrupted, interruptible
    from .kinds import get_kind

    scene, curves = load(scene)
    kind = get_kind(scene.kind, scene.path)
    specs = kind.compared_specs(scene, list(models))
    check_memory(_check_model(scene, curves, specs), scene.sampler, scene.path, force)
    sampler = scene.sampler if progressbar else replace(scene.sampler, progressbar=False)
    with interruptible():
        try:
            table = kind.compare(scene, curves, specs, sampler)
        except ValueError:  # pm.sample when interrupted before any chain got past tuning
            if interrupted() is None:
                raise
            table = None
        stop = interrupted()
        if stop:
            raise RunInterrupted(f"interrupted {stop}; no comparison", stop.exit_code)
    return table


def load_result(path):
    """A results file (``posterior.nc``, a partial result) as ``arviz.InferenceData``."""
    from .inference.store import read_netcdf

    path = Path(path)
    try:
        idata = read_netcdf(path)
    except FileNotFoundError:
        raise
    except (OSError, ValueError) as exc:  # not NetCDF/HDF5: one line, not a traceback
        raise BayesgranError(f"{path}: cannot read as a results file ({exc})") from None
    _require_posterior(idata)
    return idata


def write_report(result, out=None) -> Path:
    """Write the report of a results file (or of a recovery study's ``study.nc``, or of
    a batch's ``batch.nc``) into ``out`` (default: beside the file; a partial result's
    into ``partial/``); returns the path of ``report.html``."""
    from .inference.store import check_output_dir, partial_report_dir
    from .report.study import build_study_report, is_study_file

    path = Path(result)
    if is_study_file(path):  # result_kind = "recovery_study"
        return build_study_report(path, Path(out) if out else path.parent)
    if is_study_file(path, "batch"):
        from .report.batch import build_batch_report
        return build_batch_report(path, Path(out) if out else path.parent)
    idata = load_result(path)
    complete = int(idata.posterior.attrs.get("complete", 1))
    # a partial result's report must not replace the complete result's report beside it
    out_dir = check_output_dir(Path(out) if out
                               else path.parent if complete else partial_report_dir(path))
    return _report(idata, out_dir, idata.posterior.attrs.get("scene"))


def recover(scene, replicates: int, *, out=None, seed: int | None = None,
            sampler: Mapping[str, float] | None = None, sbc_draws: int = 99,
            fix: Mapping[str, float] | None = None, workers: int = 2,
            scheduler: str | None = None, resume: bool = False, force: bool = False,
            bins: int | None = None, report: bool = True,
            argv: Sequence[str] | None = None) -> Path:
    """A recovery study (simulation-based calibration) of the scene on Dask: returns the
    path of ``study.nc`` (and writes ``report.html`` beside it unless ``report=False``).
    See :mod:`bayesgran.study` for ``seed``, ``sampler`` (overrides of draws, tune,
    chains, target_accept), ``sbc_draws``, ``fix``, ``workers``, ``scheduler``,
    ``resume``, ``force`` and ``bins``."""
    from .report.study import build_study_report
    from .study.runner import configure, run_study

    scene, data = load(scene)
    _check_model(scene, data)
    config = configure(scene, data, replicates, seed, sampler, sbc_draws, fix, out,
                       tuple(argv) if argv else ())
    path = run_study(config, workers, scheduler, resume, force, bins)
    if report:
        build_study_report(path, path.parent)
    return path


def batch(scene, *, out=None, workers: int = 2, scheduler: str | None = None,
          resume: bool = False, force: bool = False, report: bool = True,
          argv: Sequence[str] | None = None, chunk: int | None = None) -> Path:
    """Calibrate every sample of a PSD scene's data on its own, on Dask: returns the path
    of ``batch.nc`` (``batch.csv`` and, unless ``report=False``, ``report.html`` beside
    it). ``chunk``: samples sampled side by side in one model (default
    :data:`~bayesgran.batch.runner.DEFAULT_CHUNK`, at most the samples over the
    ``workers`` of a LocalCluster, so that none is idle; 1: each alone). See
    :mod:`bayesgran.batch` for the folder, ``resume``, ``force`` and the table's
    columns."""
    from .batch.runner import DEFAULT_CHUNK, configure, run_batch

    scene, curves = load(scene)
    if chunk is None:  # a small batch: every worker gets a chunk
        chunk = min(DEFAULT_CHUNK, -(-len(curves) // (1 if scheduler else max(workers, 1))))
    config = configure(scene, curves, out, tuple(argv) if argv else (), max(chunk, 1))
    path = run_batch(config, getattr(curves, "skipped", ()), workers, scheduler, resume,
                     force)
    if report:
        from .report.batch import build_batch_report
        build_batch_report(path, path.parent)
    return path


def design(scene, candidates, *, posterior=None, out=None, force: bool = False,
           report: bool = True, batch: int | None = None) -> Path:
    """Rank the candidate tests of a candidates file for a scene by expected information
    gain (:mod:`bayesgran.design.plan`): returns the path of ``design.json``
    (``design.csv`` and, unless ``report=False``, ``report.html`` beside it; default
    folder ``reports/design_<scene name>``). ``posterior``: a result file of the scene
    whose posterior is the belief (default: the scene's prior). ``batch``: the largest
    greedy batch (default: the file's ``[design] batch``)."""
    from .design.plan import plan, write_design

    scene, _ = load(scene)
    out = Path(out) if out is not None else Path("reports") / f"design_{scene.name}"
    if (out / "design.json").exists() and not force:
        raise ResultExistsError(f"{out / 'design.json'} exists; pass --force to replace it")
    path = write_design(plan(scene, candidates, posterior, batch), out, force=True)
    if report:
        from .report.design import build_design_report
        build_design_report(path)
    return path


def _edits(scene) -> list[str]:
    """The fields of ``scene`` that differ from its scene file's (a Scene changed with
    ``dataclasses.replace``)."""
    from dataclasses import fields

    from .scene import load_scene

    original = load_scene(scene.path)
    return [f.name for f in fields(scene)
            if getattr(scene, f.name) != getattr(original, f.name)]


def _check_model(scene, curves, specs=None) -> list:
    """Build the PyMC model(s) once, so every data/scene error shows before sampling;
    the models (those of the scene, or of the PSD ``specs`` of ``bayesgran compare``)."""
    from .kinds import get_kind

    kind = get_kind(scene.kind, scene.path)
    try:
        return (kind.check_model(scene, curves) if specs is None
                else kind.check_model(scene, curves, specs))
    except SceneError as exc:  # a scene key (priors.*, likelihood.kind): name the scene file
        raise SceneError(exc.rule, scene.path, exc.key) from None


def _warn_uninformed(scene, data) -> set[str]:
    """Free parameters that no data block of the scene informs, on stderr; the lines."""
    from .inference.identifiability import format_warnings
    from .kinds import uninformed

    lines = format_warnings({"warnings": [f"{f.reason}; remedy: {f.remedy}"
                                          for f in uninformed(scene, data)]})
    for line in lines:
        print(line, file=sys.stderr)
    return set(lines)


def _warn_findings(idata, shown: set[str]) -> None:
    """The identifiability findings of a run (``posterior.attrs``) not ``shown`` at its
    start, on stderr."""
    import json

    from .inference.identifiability import format_warnings

    text = idata.posterior.attrs.get("identifiability")
    for line in format_warnings(json.loads(text)) if text else ():
        if line not in shown:
            print(line, file=sys.stderr)


def _warn_verdict(idata) -> None:
    """The curves a PSD calibration does not describe (``posterior.attrs["verdict"]``),
    on stderr."""
    from .inference.psd_checks import verdict_lines

    text = idata.posterior.attrs.get("verdict")
    for line in verdict_lines(text) if text else ():
        print(line, file=sys.stderr)


def _sample(scene, curves, sampler):
    """The scene's posterior with its run facts in ``posterior.attrs``; None when the run
    was interrupted before any draw could be kept."""
    from .interrupt import interrupted
    from .kinds import calibrate

    start = time.perf_counter()
    try:
        idata = calibrate(scene, curves, sampler)
    except (KeyboardInterrupt, ValueError):
        # pm.sample raises ValueError when no chain got past tuning; an interrupt while
        # the draws are processed leaves nothing to keep
        if interrupted() is None:
            raise
        return None
    stats = idata.sample_stats
    idata.posterior.attrs.update({
        "scene": scene.name, "scene_file": str(scene.path), "data_file": str(scene.data_path),
        "run_seconds": round(time.perf_counter() - start, 1), "bayesgran_version": __version__,
        "draws_planned": sampler.draws, "chains_planned": sampler.chains,
        # SMC has no divergences (no sample_stats.diverging)
        **({"divergences": int(stats["diverging"].sum())} if "diverging" in stats else {})})
    return idata


def _drop_superseded_partial(target) -> None:
    """Remove the partial result (and its ``partial/`` report) of an earlier interrupted
    run into the same folder, now that a complete result is there, and say so."""
    import shutil

    from .inference.store import partial_path, partial_report_dir

    partial, report = partial_path(target), partial_report_dir(target)
    gone = [p for p in (partial, report) if p.exists()]
    if partial.exists():
        partial.unlink()
    if report.is_dir():
        shutil.rmtree(report)
    if gone:
        print(f"bayesgran: removed {' and '.join(map(str, gone))}, the partial result of an "
              f"earlier interrupted run, superseded by {target}", file=sys.stderr)


def _keep_partial(idata, target, prov, sampler, stop) -> None:
    """Write the draws of an interrupted run to the partial file; raises RunInterrupted."""
    from .inference.store import close_run, partial_path, write_netcdf
    from .provenance import stamp

    if idata is None:
        note = f"interrupted {stop} before any draw could be kept; nothing written"
        if partial_path(target).exists():
            note += (f" ({partial_path(target)} is the partial result of an earlier "
                     "interrupted run)")
    else:
        partial = partial_path(target)
        write_netcdf(stamp(idata, prov, interrupted=str(stop)), partial, force=True)
        post = idata.posterior
        note = (f"interrupted {stop}; partial result {partial} ({post.sizes['draw']} draws of "
                f"{sampler.draws}, {post.sizes['chain']} of {sampler.chains} chains), "
                f"report it with: bayesgran report {partial}")
    close_run(target, "interrupted", note)
    raise RunInterrupted(f"{note}; any earlier {target} is untouched", stop.exit_code)


def _require_posterior(idata) -> None:
    if "posterior" not in idata.groups():
        raise BayesgranError("not a bayesgran result: the file has no posterior group "
                             f"(groups: {', '.join(idata.groups()) or 'none'})")


def _report(idata, out_dir, title):
    """The report of the result's scene kind. A file that is not a complete bayesgran
    result (no posterior, a group or variable its kind has missing) is one
    BayesgranError, and a figures folder this call made is not left behind."""
    from .kinds import report

    _require_posterior(idata)
    kind = idata.posterior.attrs.get("scene_kind", "psd")
    figures = Path(out_dir) / "figures"
    existed = figures.exists()
    try:
        return report(idata, out_dir, title)
    except (AttributeError, KeyError) as exc:
        if not existed and figures.is_dir() and not any(figures.iterdir()):
            figures.rmdir()
        name = exc.name if isinstance(exc, AttributeError) else (exc.args or [None])[0]
        missing = repr(name) if name else str(exc)
        raise BayesgranError(f"cannot report a {kind} result from this file: it lacks "
                             f"{missing}, which a {kind} result has (groups: "
                             f"{', '.join(idata.groups())})") from None
