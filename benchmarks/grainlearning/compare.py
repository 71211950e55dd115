"""Side-by-side table: GrainLearning's iterative Bayesian filter against bayesgran's NUTS.

    /work/venv/bin/python benchmarks/grainlearning/compare.py [--bayesgran GLOB ...]

GrainLearning side: every ``reports/bench/grainlearning/VARIANT/*.json`` of ``run_gl.py``
(one column per variant). bayesgran side: every InferenceData file matched by the
``--bayesgran`` globs (relative to the repository root; default ``DEFAULT_BAYESGRAN``:
the replicate scenes of ``make_replicates.py`` run with ``bayesgran run``, the shipped
scene's ``reports/rockfill_triaxial/posterior.nc`` and the NetCDF files of the recovery
study ``reports/recover_rockfill_triaxial/replicates/``). A bayesgran file is used when
its ``constant_data`` (the programme) holds the observations of a replicate that a
GrainLearning run saw (same :func:`rockfill.fingerprint`), so both columns are over the
same data sets; one data set counts once per method.

Per method, over its replicates: model evaluations (GrainLearning: forward runs of the
programme; bayesgran: simulations with their Jacobian, ``simulations_total`` of the
sampler's attrs: the MAP start, tuning and draws of every chain), wall time
(GrainLearning: its run after JAX compilation, compilation separately; bayesgran: the
whole ``bayesgran run``, ``run_seconds``, and its sampling alone), and per parameter the
truth, the median over replicates of the posterior mean and of the 90 % interval
(equal-tailed: 5 % and 95 % quantiles, weighted for GrainLearning), and the coverage count
of the 90 % interval with the two-sided exact binomial p-value against 0.9, and the
RMSE of the posterior mean against the median interval width. The shipped data set
(replicate 0) is also listed with each method's mean and interval.

Writes ``reports/bench/grainlearning_comparison.md`` and ``.json``.
"""

from __future__ import annotations

import argparse
import glob
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import rockfill  # noqa: E402

BENCH = rockfill.REPO / "reports" / "bench"
GL_DIR = BENCH / "grainlearning"
DEFAULT_BAYESGRAN = ("reports/bench/grainlearning/bayesgran/*/posterior.nc",
                     "reports/rockfill_triaxial/posterior.nc",
                     "reports/recover_rockfill_triaxial/replicates/**/*.nc")
LEVEL = 0.90


def gl_records() -> dict[str, list[dict]]:
    """Variant -> GrainLearning records (run_gl.py JSONs)."""
    out = {}
    for folder in sorted(p for p in GL_DIR.iterdir() if p.is_dir() and p.name != "data"):
        records = [json.loads(f.read_text()) for f in sorted(folder.glob("*.json"))]
        if records and records[0].get("method") == "grainlearning":
            out[f"GrainLearning {folder.name}"] = records
    return out


def bayesgran_record(path: Path, names: list[str]) -> dict | None:
    """The comparison record of one bayesgran InferenceData file (None: no truth or no
    programme in it)."""
    import arviz as az

    idata = az.from_netcdf(path)
    post, attrs = idata.posterior, idata.posterior.attrs
    if "constant_data" not in idata.groups() or not attrs.get("truth"):
        return None
    cd = idata.constant_data
    truth = json.loads(attrs["truth"])
    tail = (1.0 - LEVEL) / 2.0
    params = {}
    for name in names:
        x = post[name].values.ravel()
        lo, hi = np.quantile(x, [tail, 1.0 - tail])
        params[name] = {"truth": truth[name], "mean": float(x.mean()), "q05": float(lo),
                        "q95": float(hi), "covered": bool(lo <= truth[name] <= hi)}
    ss = idata.sample_stats.attrs
    if "simulations_total" in ss:
        evaluations, counted = int(ss["simulations_total"]), "start + tuning + draws"
    else:  # results written before simulations_total: tuning is not in the file
        evaluations = int(ss.get("simulations_in_this_process", 0)
                          + idata.sample_stats["simulations"].sum())
        counted = "start + draws (tuning not recorded in this file)"
    return {"method": "bayesgran", "file": str(path.relative_to(rockfill.REPO)),
            "fingerprint": rockfill.fingerprint(cd["q_kPa"].values, cd["second"].values,
                                                cd["mask"].values, cd["iso_e"].values,
                                                cd["iso_mask"].values),
            "evaluations": evaluations, "evaluations_counted": counted,
            "wall_seconds": float(attrs.get("run_seconds", np.nan)),
            "sampling_seconds": float(attrs.get("sampling_time", np.nan)),
            "divergences": int(attrs.get("divergences", -1)), "parameters": params}


def bayesgran_records(patterns, fingerprints: dict[str, str], names) -> list[dict]:
    """bayesgran records of the data sets GrainLearning saw, one per data set."""
    seen, out = set(), []
    for pattern in patterns:
        for f in sorted(glob.glob(str(rockfill.REPO / pattern), recursive=True)):
            record = bayesgran_record(Path(f), names)
            if record is None or record["fingerprint"] not in fingerprints:
                continue
            if record["fingerprint"] in seen:
                continue
            seen.add(record["fingerprint"])
            record["replicate"] = fingerprints[record["fingerprint"]]
            out.append(record)
    return sorted(out, key=lambda r: r["replicate"])


def summary(records: list[dict], names) -> dict:
    """Per method: counts, costs and per-parameter statistics over its replicates."""
    from scipy.stats import binomtest

    n = len(records)
    params = {}
    for name in names:
        p = [r["parameters"][name] for r in records]
        k = sum(x["covered"] for x in p)
        params[name] = {
            "truth": p[0]["truth"],
            "median_mean": float(np.median([x["mean"] for x in p])),
            "median_q05": float(np.median([x["q05"] for x in p])),
            "median_q95": float(np.median([x["q95"] for x in p])),
            "rmse": float(np.sqrt(np.mean([(x["mean"] - x["truth"]) ** 2 for x in p]))),
            "median_width": float(np.median([x["q95"] - x["q05"] for x in p])),
            "covered": k, "n": n, "binom_p": float(binomtest(k, n, LEVEL).pvalue)}
    ev = [r["evaluations"] for r in records]
    wall = [r["wall_seconds"] for r in records]
    out = {"n": n, "replicates": [r["replicate"] for r in records],
           "evaluations_median": float(np.median(ev)), "evaluations_range": [min(ev), max(ev)],
           "wall_median": float(np.median(wall)), "wall_range": [min(wall), max(wall)],
           "parameters": params}
    if records[0]["method"] == "grainlearning":
        out["compile_seconds"] = records[0]["compile_seconds"]
        out["iterations_median"] = float(np.median([r["iterations"] for r in records]))
        out["stopped_by_sigma_tol"] = sum(r["stopped_by"] == "sigma_tol" for r in records)
    else:
        out["sampling_median"] = float(np.median([r["sampling_seconds"] for r in records]))
        out["evaluations_counted"] = sorted({r["evaluations_counted"] for r in records})
    return out


def markdown(table: dict, names, rep0: dict) -> str:
    """The comparison as markdown."""
    methods = list(table)
    lines = ["# GrainLearning vs bayesgran on the synthetic rockfill programme", "",
             "Written by `benchmarks/grainlearning/compare.py` (method: its docstring and "
             "`benchmarks/grainlearning/README.md`).", "",
             "## Cost per calibration (median over replicates, [range])", "",
             "| method | replicates | model evaluations | wall time (s) | notes |",
             "|---|---|---|---|---|"]
    for m in methods:
        s = table[m]
        if "compile_seconds" in s:
            note = (f"after JAX compilation ({s['compile_seconds']:.0f} s, once); "
                    f"{s['iterations_median']:.0f} iterations, sigma_tol reached in "
                    f"{s['stopped_by_sigma_tol']}/{s['n']}; forward runs only")
        else:
            note = (f"whole `bayesgran run`; sampling alone {s['sampling_median']:.0f} s; "
                    f"evaluations with Jacobian ({'; '.join(s['evaluations_counted'])})")
        lines.append(f"| {m} | {s['n']} | {s['evaluations_median']:.0f} "
                     f"[{s['evaluations_range'][0]}, {s['evaluations_range'][1]}] | "
                     f"{s['wall_median']:.1f} [{s['wall_range'][0]:.1f}, "
                     f"{s['wall_range'][1]:.1f}] | {note} |")
    lines += ["", "## Coverage of the 90 % interval (covered / replicates; exact binomial "
              "p against 0.9)", "", "| parameter | truth | " + " | ".join(methods) + " |",
              "|---|---|" + "---|" * len(methods)]
    for name in names:
        cells = [f"{table[m]['parameters'][name]['covered']}/{table[m]['n']} "
                 f"(p = {table[m]['parameters'][name]['binom_p']:.2g})" for m in methods]
        truth = table[methods[0]]["parameters"][name]["truth"]
        lines.append(f"| {name} | {truth:g} | " + " | ".join(cells) + " |")
    lines += ["", "## Posterior mean [90 % interval], medians over replicates", "",
              "| parameter | truth | " + " | ".join(methods) + " |",
              "|---|---|" + "---|" * len(methods)]
    for name in names:
        cells = [_interval(table[m]["parameters"][name], "median_") for m in methods]
        truth = table[methods[0]]["parameters"][name]["truth"]
        lines.append(f"| {name} | {truth:g} | " + " | ".join(cells) + " |")
    lines += ["", "## Error of the posterior mean: RMSE over replicates / median width of the "
              "90 % interval", "",
              "(about 0.3 for calibrated Gaussian intervals: the error of the mean has the "
              "posterior sd, 1/3.3 of the 90 % width)", "",
              "| parameter | " + " | ".join(methods) + " |", "|---|" + "---|" * len(methods)]
    for name in names:
        cells = [f"{table[m]['parameters'][name]['rmse']:.3g} / "
                 f"{table[m]['parameters'][name]['median_width']:.3g}" for m in methods]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    shown = [m for m in methods if m in rep0]
    lines += ["", "## The shipped data set (replicate 0): mean [90 % interval]", "",
              "| parameter | truth | " + " | ".join(shown) + " |",
              "|---|---|" + "---|" * len(shown)]
    for name in names:
        cells = [_interval(rep0[m]["parameters"][name], "") for m in shown]
        truth = table[methods[0]]["parameters"][name]["truth"]
        lines.append(f"| {name} | {truth:g} | " + " | ".join(cells) + " |")
    lines += ["", "Evaluations: " + "; ".join(f"{m} {rep0[m]['evaluations']}" for m in shown)]
    return "\n".join(lines) + "\n"


def _interval(p: dict, prefix: str) -> str:
    return (f"{p[prefix + 'mean']:.4g} [{p[prefix + 'q05']:.4g}, {p[prefix + 'q95']:.4g}]"
            + ("" if prefix else (" *" if p["covered"] else "")))


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--bayesgran", action="append",
                        help="glob of bayesgran NetCDF results (repeatable; default: "
                             "DEFAULT_BAYESGRAN)")
    args = parser.parse_args(argv)
    methods = gl_records()
    if not methods:
        raise SystemExit(f"no run_gl.py results under {GL_DIR}: run run_gl.py first")
    first = next(iter(methods.values()))
    names = list(first[0]["parameters"])
    fingerprints = {r["fingerprint"]: r["replicate"] for recs in methods.values()
                    for r in recs}
    bg = bayesgran_records(args.bayesgran or DEFAULT_BAYESGRAN, fingerprints, names)
    if bg:
        methods = {"bayesgran NUTS": bg, **methods}
    table = {m: summary(recs, names) for m, recs in methods.items()}
    rep0 = {m: r for m, recs in methods.items() for r in recs if r["replicate"] == "rep00"}
    BENCH.mkdir(parents=True, exist_ok=True)
    (BENCH / "grainlearning_comparison.json").write_text(json.dumps(
        {"summary": table, "replicate0": rep0,
         "bayesgran_missing": sorted(set(fingerprints.values())
                                     - {r["replicate"] for r in bg})}, indent=2) + "\n")
    text = markdown(table, names, rep0)
    if not bg:
        text += ("\nNo bayesgran result on these data sets was found "
                 f"({', '.join(args.bayesgran or DEFAULT_BAYESGRAN)}): the bayesgran column "
                 "is missing.\n")
    (BENCH / "grainlearning_comparison.md").write_text(text)
    print(text)


if __name__ == "__main__":
    main()
