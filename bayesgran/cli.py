"""Command line: a thin shell over the library.

    bayesgran run models/demo.toml [--force]     calibrate, write posterior.nc and report.html
    bayesgran validate models/demo.toml          check the scene and its data, no sampling
    bayesgran compare models/demo.toml --models tong,fredlund
    bayesgran report reports/demo/posterior.nc   rebuild a report from a results file
    bayesgran recover models/recover_psd.toml --replicates 200   recovery study / SBC on Dask

Errors in the input end the command with one line on stderr and exit code 2;
an existing result without ``--force`` gives exit code 3. Nothing is written
before the input has been validated.

While ``run`` works, ``<out>/posterior.nc.running`` says so (pid, host, start, scene
hash). Ctrl-C (SIGINT) or SIGTERM stops it: the draws so far go to
``<out>/posterior.partial.nc`` (``complete = 0``, ``interrupted = "<time> by SIGINT"``),
an earlier ``posterior.nc`` is untouched, the marker says ``interrupted`` and the exit
code is 130 (143 for SIGTERM). A run that was killed leaves its marker ``running``; the
next run in that folder says so on stderr and goes ahead (its process is gone, nothing
of it is in ``posterior.nc``), but refuses (exit code 3) while that process is still
alive, unless ``--force``. Every result records its provenance
(:mod:`bayesgran.provenance`); ``report`` shows it, and a banner on a partial result.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from . import __version__
from .errors import BayesgranError, SceneError
from .inference.store import ResultExistsError

__all__ = ["main"]


def _load(scene_path):
    from .kinds import load_data
    from .scene import load_scene

    scene = load_scene(scene_path)
    return scene, load_data(scene)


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


def _cmd_validate(args):
    from .inference.memory import available_bytes, run_bytes, size_text

    scene, curves = _load(args.scene)
    models = _check_model(scene, curves)
    _warn_uninformed(scene, curves)
    need, have = run_bytes(models, scene.sampler.chains, scene.sampler.draws), available_bytes()
    memory = (f"; peak memory about {size_text(need)}"
              + (f" of {size_text(have)} available" if have else ""))
    from .kinds import get_kind
    print(f"{scene.path}: valid; {get_kind(scene.kind).describe(scene, curves)}{memory}")


def _cmd_run(args):
    from .inference.memory import check_memory
    from .inference.store import check_output_dir, close_run, open_run, write_netcdf
    from .interrupt import interrupted, interruptible
    from .kinds import cleaning_records
    from .provenance import provenance, stamp

    scene, curves = _load(args.scene)
    out_dir = check_output_dir(Path(args.out) if args.out else scene.output_dir)
    target = out_dir / "posterior.nc"
    if target.exists() and not args.force:
        raise ResultExistsError(f"{target} exists; pass --force to replace it")
    check_memory(_check_model(scene, curves), scene.sampler, scene.path, args.force)
    shown = _warn_uninformed(scene, curves)
    sampler = scene.sampler if not args.quiet else _quiet(scene.sampler)
    prov = provenance(scene, argv=args.command_line)
    cleaned = cleaning_records(curves)
    if cleaned:  # what the readers' cleaning did to the data, in the provenance too
        prov["data_cleaning"] = "; ".join(
            f"{r['path']} line {r['line']}: {r['action']} ({r['rule']})" for r in cleaned)
    previous = open_run(target, prov, force=args.force)
    if previous:
        print(f"bayesgran: warning: {previous}", file=sys.stderr)
    written = False
    try:
        with interruptible():
            idata = _sample(scene, curves, sampler)
            stop = interrupted()
            if stop:
                return _keep_partial(idata, target, prov, sampler, stop)
            write_netcdf(stamp(idata, prov), target, force=args.force)
            written = True
            close_run(target, "complete")
            _drop_superseded_partial(target)
    except BaseException as exc:
        if not written:
            close_run(target, "interrupted" if isinstance(exc, KeyboardInterrupt)
                      else "failed", f"{type(exc).__name__}: {exc}")
        raise
    print(f"wrote {target}")
    _warn_findings(idata, shown)
    _warn_verdict(idata)
    if not args.no_report:
        print(f"wrote {_report(idata, out_dir, scene.description or scene.name)}")


def _sample(scene, curves, sampler):
    """The scene's posterior with its run facts in ``posterior.attrs``; None when the run
    was interrupted before any draw could be kept."""
    from .interrupt import interrupted

    start = time.perf_counter()
    try:
        idata = _calibrate(scene, curves, sampler)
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


def _calibrate(scene, curves, sampler):
    """Sample the scene's posterior (every scene kind, comparison and evolution law)."""
    from .kinds import calibrate
    return calibrate(scene, curves, sampler)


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


def _keep_partial(idata, target, prov, sampler, stop) -> int:
    """Write the draws of an interrupted run to the partial file; returns the exit code."""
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
    print(f"bayesgran: {note}; any earlier {target} is untouched", file=sys.stderr)
    return stop.exit_code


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


def _quiet(sampler):
    from dataclasses import replace
    return replace(sampler, progressbar=False)


def _cmd_compare(args):
    from .inference.memory import check_memory
    from .interrupt import interrupted, interruptible
    from .kinds import get_kind

    scene, curves = _load(args.scene)
    kind = get_kind(scene.kind, scene.path)
    specs = kind.compared_specs(scene, [m.strip() for m in args.models.split(",")
                                        if m.strip()])
    check_memory(_check_model(scene, curves, specs), scene.sampler, scene.path, args.force)
    sampler = scene.sampler if not args.quiet else _quiet(scene.sampler)
    with interruptible():
        try:
            table = kind.compare(scene, curves, specs, sampler)
        except ValueError:  # pm.sample when interrupted before any chain got past tuning
            if interrupted() is None:
                raise
            table = None
        stop = interrupted()
        if stop:
            print(f"bayesgran: interrupted {stop}; no comparison", file=sys.stderr)
            return stop.exit_code
    print(table.to_string())


def _cmd_report(args):
    from .inference.store import check_output_dir, partial_report_dir, read_netcdf
    from .report.study import build_study_report, is_study_file

    path = Path(args.posterior)
    if is_study_file(path):  # result_kind = "recovery_study"
        print(f"wrote {build_study_report(path, Path(args.out) if args.out else path.parent)}")
        return
    try:
        idata = read_netcdf(path)
    except FileNotFoundError:
        raise
    except (OSError, ValueError) as exc:  # not NetCDF/HDF5: one line, not a traceback
        raise BayesgranError(f"{path}: cannot read as a results file ({exc})") from None
    _require_posterior(idata)
    complete = int(idata.posterior.attrs.get("complete", 1))
    # a partial result's report must not replace the complete result's report beside it
    out_dir = check_output_dir(Path(args.out) if args.out
                               else path.parent if complete else partial_report_dir(path))
    print(f"wrote {_report(idata, out_dir, idata.posterior.attrs.get('scene'))}")


def _fixed(values) -> dict[str, float]:
    """``--fix name=value`` options as a dict."""
    fixed = {}
    for item in values or []:
        name, _, value = item.partition("=")
        try:
            fixed[name.strip()] = float(value)
        except ValueError:  # no '=', or not a number after it
            raise BayesgranError(f"--fix {item}: write name=value, e.g. --fix kappa_p=1.2"
                                 ) from None
    return fixed


def _cmd_recover(args):
    from .report.study import build_study_report, read_study
    from .study.runner import configure, run_study
    from .study.summary import format_summary

    scene, data = _load(args.scene)
    _check_model(scene, data)
    config = configure(scene, data, args.replicates, args.seed,
                       {"draws": args.draws, "tune": args.tune, "chains": args.chains,
                        "target_accept": args.target_accept},
                       args.sbc_draws, _fixed(args.fix), args.out, args.command_line)
    path = run_study(config, args.workers, args.scheduler, args.resume, args.force,
                     args.sbc_bins)
    print(f"wrote {path}")
    study = read_study(path)
    print(format_summary(study))
    if not args.no_report:
        print(f"wrote {build_study_report(study, path.parent)}")


class _Parser(argparse.ArgumentParser):
    """An argument error is one line, as every other refusal (argparse prints the usage
    first); ``-h`` still shows the usage."""

    def error(self, message):
        self.exit(2, f"bayesgran: error: {self.prog}: {message} (see {self.prog} -h)\n")


def _parser():
    parser = _Parser(prog="bayesgran", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=f"bayesgran {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    run = sub.add_parser("run", help="calibrate a scene and write posterior.nc + report.html")
    run.add_argument("scene")
    run.add_argument("--force", action="store_true", help="replace an existing posterior.nc; "
                     "run even above the memory estimate")
    run.add_argument("--out", help="output folder (default: the scene's [output] dir)")
    run.add_argument("--no-report", action="store_true", help="skip report.html")
    run.add_argument("--quiet", action="store_true", help="no progress bar")
    run.set_defaults(func=_cmd_run)
    val = sub.add_parser("validate", help="check a scene and its data without sampling")
    val.add_argument("scene")
    val.set_defaults(func=_cmd_validate)
    cmp_ = sub.add_parser("compare", help="rank PSD models on a scene's data by PSIS-LOO")
    cmp_.add_argument("scene")
    cmp_.add_argument("--models", required=True, help="comma-separated, e.g. tong,fredlund")
    cmp_.add_argument("--quiet", action="store_true", help="no progress bar")
    cmp_.add_argument("--force", action="store_true",
                      help="run even above the memory estimate")
    cmp_.set_defaults(func=_cmd_compare)
    rep = sub.add_parser("report", help="rebuild report.html from a posterior.nc")
    rep.add_argument("posterior")
    rep.add_argument("--out", help="output folder (default: next to the file)")
    rep.set_defaults(func=_cmd_report)
    rec = sub.add_parser("recover", help="recovery study / simulation-based calibration: "
                         "simulate from the scene's prior and likelihood, calibrate, summarise")
    rec.add_argument("scene")
    rec.add_argument("--replicates", type=int, required=True, help="number of replicates N")
    rec.add_argument("--out", help="study folder (default: reports/recover_<scene name>)")
    again = rec.add_mutually_exclusive_group()
    again.add_argument("--resume", action="store_true",
                       help="continue the study in --out: skip every finished replicate")
    again.add_argument("--force", action="store_true", help="start an existing study over")
    rec.add_argument("--seed", type=int, help="base seed (default: the scene's random_seed)")
    rec.add_argument("--fix", action="append", metavar="NAME=VALUE",
                     help="hold a parameter at a value instead of drawing it (repeatable)")
    for opt, kind in (("--draws", int), ("--tune", int), ("--chains", int),
                      ("--target-accept", float)):
        rec.add_argument(opt, type=kind, help="override the scene's [sampler] value")
    rec.add_argument("--sbc-draws", type=int, default=99,
                     help="thinned posterior draws L the truth is ranked among (default 99)")
    rec.add_argument("--sbc-bins", type=int, help="rank histogram bins, dividing L + 1 "
                     "(default: the most with >= 5 replicates expected per bin)")
    rec.add_argument("--workers", type=int, default=2,
                     help="LocalCluster worker processes, one thread each (default 2)")
    rec.add_argument("--scheduler", metavar="ADDRESS",
                     help="use a running Dask scheduler, e.g. tcp://host:8786")
    rec.add_argument("--no-report", action="store_true", help="skip report.html")
    rec.set_defaults(func=_cmd_recover)
    return parser


def main(argv=None) -> int:
    """Entry point of the ``bayesgran`` console script; returns the exit code."""
    argv = sys.argv[1:] if argv is None else list(argv)
    args = _parser().parse_args(argv)
    args.command_line = ["bayesgran", *argv]
    try:
        code = args.func(args)
    except KeyboardInterrupt:
        print("bayesgran: interrupted", file=sys.stderr)
        return 130
    except ResultExistsError as exc:
        print(f"bayesgran: error: {exc}", file=sys.stderr)
        return 3
    except (BayesgranError, FileNotFoundError) as exc:
        print(f"bayesgran: error: {exc}", file=sys.stderr)
        return 2
    return code or 0


if __name__ == "__main__":
    sys.exit(main())
