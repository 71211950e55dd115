"""Command line: argument parsing and one library call per command (:mod:`bayesgran.api`).

    bayesgran run models/demo.toml [--force]     calibrate, write posterior.nc and report.html
    bayesgran validate models/demo.toml          check the scene and its data, no sampling
    bayesgran compare models/demo.toml --models tong,fredlund
    bayesgran report reports/demo/posterior.nc   rebuild a report from a results file
    bayesgran recover models/recover_psd.toml --replicates 200   recovery study / SBC on Dask
    bayesgran batch models/batch_crushed_stone.toml   every sample fitted on its own, on Dask
    bayesgran design models/weibull_silica_sand.toml --candidates models/design_weibull.toml
                                                      which crushing programme next

Bad input ends the command with one line on stderr and exit code 2; an existing
result without ``--force`` (or a run into a folder where another run is alive) gives 3;
Ctrl-C or SIGTERM 130 or 143 (what an interrupted run keeps: :mod:`bayesgran.api`).
Nothing is written before the input has been validated.
"""

from __future__ import annotations

import argparse
import sys

from . import __version__, api
from .errors import BayesgranError
from .inference.store import ResultExistsError

__all__ = ["main"]
QUIET, NO_REPORT = "no progress bar", "skip report.html"


def _cmd_validate(args):
    print(api.validate(args.scene))


def _cmd_run(args):
    target = api.run(args.scene, args.out, force=args.force, report=not args.no_report,
                 progressbar=not args.quiet, argv=args.command_line)
    print(f"wrote {target}")
    if not args.no_report:
        print(f"wrote {target.parent / 'report.html'}")


def _cmd_compare(args):
    models = [m.strip() for m in args.models.split(",") if m.strip()]
    print(api.compare(args.scene, models, force=args.force, progressbar=not args.quiet)
          .to_string())


def _cmd_report(args):
    print(f"wrote {api.write_report(args.posterior, args.out)}")


def _name_value(item: str) -> tuple[str, float]:
    """One ``--fix name=value`` option."""
    name, _, value = item.partition("=")
    try:
        return name.strip(), float(value)
    except ValueError:  # no '=', or not a number after it
        raise argparse.ArgumentTypeError(f"{item}: write name=value, e.g. kappa_p=1.2") from None


def _cmd_recover(args):
    from .report.study import read_study
    from .study.summary import format_summary
    path = api.recover(
        args.scene, args.replicates, out=args.out, seed=args.seed,
        sampler={"draws": args.draws, "tune": args.tune, "chains": args.chains,
                 "target_accept": args.target_accept},
        sbc_draws=args.sbc_draws, fix=dict(args.fix or ()), workers=args.workers,
        scheduler=args.scheduler, resume=args.resume, force=args.force, bins=args.sbc_bins,
        report=not args.no_report, argv=args.command_line)
    print(f"wrote {path}")
    print(format_summary(read_study(path)))
    if not args.no_report:
        print(f"wrote {path.parent / 'report.html'}")


def _cmd_batch(args):
    path = api.batch(args.scene, out=args.out, workers=args.workers, scheduler=args.scheduler,
                     resume=args.resume, force=args.force, report=not args.no_report,
                     argv=args.command_line, chunk=args.chunk)
    print(f"wrote {path} and {path.with_suffix('.csv')}")
    if not args.no_report:
        print(f"wrote {path.parent / 'report.html'}")


def _cmd_design(args):
    path = api.design(args.scene, args.candidates, posterior=args.posterior, out=args.out,
                      force=args.force, report=not args.no_report, batch=args.batch)
    print(f"wrote {path} and {path.with_suffix('.csv')}")
    if not args.no_report:
        print(f"wrote {path.parent / 'report.html'}")


class _Parser(argparse.ArgumentParser):
    """An argument error is one line, as every other refusal; ``-h`` shows the usage."""

    def error(self, message):
        self.exit(2, f"bayesgran: error: {self.prog}: {message} (see {self.prog} -h)\n")


def _parser():
    parser = _Parser(prog="bayesgran", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=f"bayesgran {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    def command(name, func, text, out=None, positional="scene", **flags):
        cmd = sub.add_parser(name, help=text)
        cmd.add_argument(positional)
        for flag, what in flags.items():  # --force, --quiet, --no-report: their help
            cmd.add_argument(f"--{flag.replace('_', '-')}", action="store_true", help=what)
        if out:
            cmd.add_argument("--out", help=out)
        cmd.set_defaults(func=func)
        return cmd

    command("run", _cmd_run, "calibrate a scene and write posterior.nc + report.html",
            "output folder (default: the scene's [output] dir)", force="replace an existing "
            "posterior.nc; run even above the memory estimate", quiet=QUIET, no_report=NO_REPORT)
    command("validate", _cmd_validate, "check a scene and its data without sampling")
    command("compare", _cmd_compare, "rank PSD models on a scene's data by PSIS-LOO",
            force="run even above the memory estimate", quiet=QUIET).add_argument(
        "--models", required=True, help="comma-separated, e.g. tong,fredlund")
    command("report", _cmd_report, "rebuild report.html from a posterior.nc",
            "output folder (default: next to the file)", positional="posterior")
    rec = command("recover", _cmd_recover, "recovery study / simulation-based calibration: "
                  "simulate from the scene's prior and likelihood, calibrate, summarise",
                  "study folder (default: reports/recover_<scene name>)", no_report=NO_REPORT)
    rec.add_argument("--replicates", type=int, required=True, help="number of replicates N")
    _again(rec, "study", "replicate")
    rec.add_argument("--seed", type=int, help="base seed (default: the scene's random_seed)")
    rec.add_argument("--fix", action="append", metavar="NAME=VALUE", type=_name_value,
                     help="hold a parameter at a value instead of drawing it (repeatable)")
    for opt, kind in (("--draws", int), ("--tune", int), ("--chains", int),
                      ("--target-accept", float)):
        rec.add_argument(opt, type=kind, help="override the scene's [sampler] value")
    rec.add_argument("--sbc-draws", type=int, default=99,
                     help="thinned posterior draws L the truth is ranked among (default 99)")
    rec.add_argument("--sbc-bins", type=int, help="rank histogram bins, dividing L + 1 "
                     "(default: the most with >= 5 replicates expected per bin)")
    _cluster(rec)
    bat = command("batch", _cmd_batch, "calibrate every sample of a scene's data on its own, "
                  "on Dask: a results table (NetCDF + CSV) and a batch report",
                  "batch folder (default: reports/batch_<scene name>)", no_report=NO_REPORT)
    _again(bat, "batch", "sample")
    bat.add_argument("--chunk", type=int, help="samples sampled side by side in one model, "
                     "a Dask task (default 50, or fewer so every worker gets a chunk; 1: each "
                     "alone). A chunk that diverges or fails is refitted sample by sample")
    _cluster(bat)
    des = command("design", _cmd_design, "rank candidate tests by expected information gain "
                  "(design.json/.csv + report.html)",
                  "output folder (default: reports/design_<scene name>)",
                  force="replace an existing design.json", no_report=NO_REPORT)
    des.add_argument("--candidates", required=True, metavar="FILE",
                     help="TOML file of [design] settings and [[candidate]] tests")
    des.add_argument("--from", dest="posterior", metavar="RESULT",
                     help="posterior.nc of the scene: its posterior is the belief "
                     "(default: the scene's prior)")
    des.add_argument("--batch", type=int, metavar="N",
                     help="largest greedy batch of candidates (default: the candidates "
                     "file's [design] batch)")
    return parser


def _again(cmd, what: str, unit: str) -> None:
    """``--resume`` / ``--force`` of a study or batch folder."""
    again = cmd.add_mutually_exclusive_group()
    again.add_argument("--resume", action="store_true",
                       help=f"continue the {what} in --out: skip every finished {unit}")
    again.add_argument("--force", action="store_true", help=f"start an existing {what} over")


def _cluster(cmd) -> None:
    """``--workers`` / ``--scheduler`` of work on Dask."""
    cmd.add_argument("--workers", type=int, default=2,
                     help="LocalCluster worker processes, one thread each (default 2)")
    cmd.add_argument("--scheduler", metavar="ADDRESS",
                     help="use a running Dask scheduler, e.g. tcp://host:8786")


def main(argv=None) -> int:
    """Entry point of the ``bayesgran`` console script; returns the exit code."""
    argv = sys.argv[1:] if argv is None else list(argv)
    args = _parser().parse_args(argv)
    args.command_line = ["bayesgran", *argv]
    try:
        return args.func(args) or 0
    except api.RunInterrupted as exc:
        print(f"bayesgran: {exc}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        print("bayesgran: interrupted", file=sys.stderr)
        return 130
    except (BayesgranError, FileNotFoundError) as exc:
        print(f"bayesgran: error: {exc}", file=sys.stderr)
        return 3 if isinstance(exc, ResultExistsError) else 2

if __name__ == "__main__":
    sys.exit(main())
