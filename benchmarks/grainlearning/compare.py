"""Side-by-side tables: GrainLearning's iterative Bayesian filter against bayesgran.

    /work/venv/bin/python benchmarks/grainlearning/compare.py [--study DIR]
        [--bayesgran GLOB ...]

Two comparisons, each only over data sets both methods calibrated (paired by
:func:`rockfill.fingerprint` of the observations; one data set counts once per method):

1. **Recovery study** (prior-drawn truths): bayesgran's side is the study's replicate
   files ``DIR/replicates/rep_NNNNN.nc`` (``--study``, default :data:`STUDY`; the
   programme from their ``data`` group, truth and posterior summary from the root:
   :func:`study_record`), GrainLearning's the ``run_gl.py`` JSONs of the exported
   replicates, ``reports/bench/grainlearning/study/VARIANT/rep_NNNNN.json``
   (``from_study.py``, ``run_study.sh``): the replicates with a ``main`` result, and
   the other variants there that cover all of them.
2. **Fixed truth** (table 8.1, the noise replicates of ``make_replicates.py``):
   GrainLearning's ``reports/bench/grainlearning/VARIANT/*.json`` (one column per
   variant), bayesgran's every InferenceData file matched by the ``--bayesgran`` globs
   (relative to the repository root; default ``DEFAULT_BAYESGRAN``: the replicate scenes
   of ``make_replicates.py`` run with ``bayesgran run`` and the shipped scene's
   ``reports/rockfill_triaxial/posterior.nc``) whose ``constant_data`` holds a
   replicate's observations.

Per method, over its replicates: model evaluations (GrainLearning: forward runs of the
programme; bayesgran: simulations with their Jacobian, ``simulations_total`` of the
sampler's attrs: the MAP start, tuning and draws of every chain), wall time
(GrainLearning: its run after JAX compilation, compilation separately; bayesgran: the
whole ``bayesgran run``, ``run_seconds``, and its sampling alone), and per parameter the
truth, the median over replicates of the posterior mean and of the 90 % interval
(equal-tailed: 5 % and 95 % quantiles, weighted for GrainLearning), and the coverage count
of the 90 % interval with the two-sided exact binomial p-value against 0.9, and the
RMSE of the posterior mean against the median interval width. The shipped data set
(replicate 0) is also listed with each method's mean and interval. In the recovery study
the truth differs per replicate: there every paired replicate is listed (truth, mean and
90 % interval of both methods), the medians of means are left out, and bayesgran's wall
time is the replicate's ``wall_seconds`` (simulation + calibration on one core of a
Dask worker); its model evaluations are ``simulations_total`` when the replicate file
records it (missing otherwise, said in the table).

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
STUDY_GL = GL_DIR / "study"
STUDY = rockfill.REPO / "reports" / "recover_recover_rockfill_triaxial"
DEFAULT_BAYESGRAN = ("reports/bench/grainlearning/bayesgran/*/posterior.nc",
                     "reports/rockfill_triaxial/posterior.nc")
LEVEL = 0.90


def gl_records(root: Path = GL_DIR, failed: bool = False) -> dict[str, list[dict]]:
    """Variant -> GrainLearning records (run_gl.py JSONs in ``root/VARIANT/``) of the runs
    that gave a posterior, or (``failed``) of those GrainLearning stopped with an error."""
    out = {}
    if not root.is_dir():
        return out
    for folder in sorted(p for p in root.iterdir() if p.is_dir() and p.name != "data"):
        records = [json.loads(f.read_text()) for f in sorted(folder.glob("*.json"))]
        if not records or records[0].get("method") != "grainlearning":
            continue
        records = [r for r in records if (r.get("status", "ok") == "failed") == failed]
        if records:
            out[f"GrainLearning {folder.name}"] = records
    return out


def failure_lines(failures: dict[str, list[dict]]) -> list[str]:
    """The runs GrainLearning stopped with an exception (no posterior)."""
    if not failures:
        return []
    rows = [f"{m} {r['replicate']} (after {r['evaluations']} evaluations, "
            f"{r['iterations']} iterations: {r['error']})"
            for m, recs in failures.items() for r in recs]
    return [f"GrainLearning stopped with an error, no posterior (these replicates are left "
            f"out of every column): {'; '.join(rows)}.", ""]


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
        evaluations = int(ss["simulations_total"])
        counted = "with Jacobian: start + tuning + draws"
    else:  # results written before simulations_total: tuning is not in the file
        evaluations = int(ss.get("simulations_in_this_process", 0)
                          + idata.sample_stats["simulations"].sum())
        counted = "start + draws (tuning not recorded in this file)"
    sampler = str(ss.get("method", "nuts"))
    sampling = float(attrs.get("sampling_time", np.nan))
    if sampler.startswith("laplace"):   # Laplace + PSIS: the start, then value-only weights
        counted = "the Laplace start with its Jacobian, the importance weights without"
        sampling = float(ss.get("start_seconds", np.nan) + ss.get("importance_seconds", np.nan))
    return {"method": "bayesgran", "file": str(path.relative_to(rockfill.REPO)),
            "fingerprint": rockfill.fingerprint(cd["q_kPa"].values, cd["second"].values,
                                                cd["mask"].values, cd["iso_e"].values,
                                                cd["iso_mask"].values),
            "evaluations": evaluations, "evaluations_counted": counted,
            "wall_seconds": float(attrs.get("run_seconds", np.nan)),
            "sampling_seconds": sampling,
            "divergences": int(attrs.get("divergences", -1)),
            "sampler": sampler, "parameters": params}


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


def study_record(path: Path, names: list[str]) -> dict | None:
    """The comparison record of one recovery-study replicate file (None: status not
    "ok"): per parameter the truth, posterior mean, 5 % and 95 % quantiles, coverage."""
    import xarray as xr

    from bayesgran.study.replicate import read_replicate

    root = read_replicate(path)
    if root.attrs.get("status") != "ok":
        return None
    with xr.open_dataset(path, group="data", engine="netcdf4") as ds:
        data = ds.load()
    params = {}
    for name in names:
        at = root.sel(parameter=name)
        lo, hi = (float(at["post_quantile"].sel(quantile=v)) for v in (0.05, 0.95))
        truth = float(at["truth"])
        params[name] = {"truth": truth, "mean": float(at["post_mean"]), "q05": lo,
                        "q95": hi, "covered": bool(lo <= truth <= hi)}
    evaluations = _recorded_simulations(root)
    free = root.sel(parameter=names)
    return {"method": "bayesgran", "file": str(path), "replicate": path.stem,
            "fingerprint": data_fingerprint(data), "evaluations": evaluations,
            "evaluations_counted": ("simulations_total of the replicate file"
                                    if evaluations is not None else
                                    "missing: the replicate file has no simulations_total"),
            "wall_seconds": float(root["wall_seconds"]),
            "divergences": int(root["divergences"]),
            "sampler": str(root.attrs.get("method", "nuts")),
            "r_hat_max": float(free["r_hat"].max()),
            "ess_bulk_min": float(free["ess_bulk"].min()), "parameters": params}


def bayesgran_label(records) -> str:
    """The bayesgran column's name: the sampling methods that ran (e.g. "bayesgran nuts",
    "bayesgran laplace + psis"; both where a replicate fell back to NUTS)."""
    return "bayesgran " + " / ".join(sorted({r["sampler"] for r in records}))


def _recorded_simulations(root) -> int | None:
    """``simulations_total`` of a replicate file (a variable or an attribute), if any."""
    if "simulations_total" in root:
        return int(root["simulations_total"])
    value = root.attrs.get("simulations_total")
    return None if value is None else int(value)


def data_fingerprint(data) -> str:
    """:func:`rockfill.fingerprint` of a replicate file's ``data`` group (q in kPa; eps_v,
    or u in kPa; the isotropic void ratios; NaN pads the shorter tests)."""
    q = data["q"].values
    iso_e = data["iso0_e"].values[None, :]
    return rockfill.fingerprint(np.nan_to_num(q), np.nan_to_num(data["second"].values),
                                np.isfinite(q), iso_e, np.ones_like(iso_e, bool))


def study_pairs(study: Path, names):
    """Method -> records over the replicates that both bayesgran's study and GrainLearning
    ``main`` (``STUDY_GL/main``) calibrated, with every other variant of ``STUDY_GL`` that
    ran on all of them (a replicate one of these stopped with an error is left out of
    every column); the unpaired replicates; the variants left out (incomplete); the
    failed GrainLearning runs of the columns shown (:func:`gl_records`)."""
    gl, gl_failed = gl_records(STUDY_GL), gl_records(STUDY_GL, failed=True)
    bg = [r for f in sorted(study.glob("replicates/rep_*.nc"))
          if (r := study_record(f, names)) is not None]
    main_gl = gl.get("GrainLearning main", [])
    common = {r["fingerprint"] for r in bg} & {r["fingerprint"] for r in main_gl}
    failed = {m: [r for r in recs if r["fingerprint"] in {b["fingerprint"] for b in bg}]
              for m, recs in gl_failed.items()}
    ran = {m: {r["fingerprint"] for r in gl.get(m, []) + failed.get(m, [])}
           for m in {**gl, **failed}}
    shown = [m for m in ran if common <= ran[m]]
    failures = {m: failed[m] for m in shown if failed.get(m)}
    common -= {r["fingerprint"] for recs in failures.values() for r in recs}
    gone = {r["replicate"] for recs in failures.values() for r in recs}
    unpaired = sorted({r["replicate"] for r in bg + main_gl
                       if r["fingerprint"] not in common} - gone)
    if not common:
        return {}, unpaired, [], failures
    label = f"{bayesgran_label(bg)} (recovery study)"
    methods = {label: bg, **gl}
    paired = {m: sorted((r for r in recs if r["fingerprint"] in common),
                        key=lambda r: r["replicate"]) for m, recs in methods.items()}
    left_out = [f"{m} ({len(recs)} of {len(common)})" for m, recs in paired.items()
                if len(recs) != len(common)]
    paired = {m: recs for m, recs in paired.items() if len(recs) == len(common)}
    first = paired[label]
    for m, recs in paired.items():
        for r, b in zip(recs, first):
            if r["replicate"] != b["replicate"]:
                raise SystemExit(f"{m}: replicates named differently for the same data sets")
            if any(not np.isclose(r["parameters"][n]["truth"], b["parameters"][n]["truth"],
                                  rtol=1e-12) for n in names):
                raise SystemExit(f"{m} {r['replicate']}: another truth than the study's")
    return paired, unpaired, left_out, failures


def outside_box(replicates) -> dict[str, list[str]]:
    """Replicate -> free parameters whose truth lies outside GrainLearning's box (from
    ``from_study.py``'s ``source.json``)."""
    out = {}
    for rep in replicates:
        source = GL_DIR / "study_data" / rep / "source.json"
        names = sorted(json.loads(source.read_text())["outside_gl_box"]) if source.exists() else []
        if names:
            out[rep] = names
    return out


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
    ev = [r["evaluations"] for r in records if r["evaluations"] is not None]
    known = bool(ev)
    wall = [r["wall_seconds"] for r in records]
    out = {"n": n, "replicates": [r["replicate"] for r in records],
           "evaluations_median": float(np.median(ev)) if known else None,
           "evaluations_range": [min(ev), max(ev)] if known else None,
           "evaluations_n": len(ev),
           "wall_median": float(np.median(wall)), "wall_range": [min(wall), max(wall)],
           "parameters": params}
    if records[0]["method"] == "grainlearning":
        out["compile_seconds"] = records[0]["compile_seconds"]
        out["iterations_median"] = float(np.median([r["iterations"] for r in records]))
        out["stopped_by_sigma_tol"] = sum(r["stopped_by"] == "sigma_tol" for r in records)
        return out
    out["evaluations_counted"] = sorted({r["evaluations_counted"] for r in records})
    if "sampling_seconds" in records[0]:
        out["sampling_median"] = float(np.median([r["sampling_seconds"] for r in records]))
    else:
        out["divergences_total"] = sum(r["divergences"] for r in records)
        out["r_hat_max"] = max(r["r_hat_max"] for r in records)
        out["ess_bulk_min"] = min(r["ess_bulk_min"] for r in records)
    return out


def _header(methods, first=("parameter", "truth")) -> list[str]:
    return ["| " + " | ".join([*first, *methods]) + " |",
            "|" + "---|" * (len(first) + len(methods))]


def _cost_note(s: dict) -> str:
    if "compile_seconds" in s:
        return (f"after JAX compilation ({s['compile_seconds']:.0f} s, once); "
                f"{s['iterations_median']:.0f} iterations, sigma_tol reached in "
                f"{s['stopped_by_sigma_tol']}/{s['n']}; forward runs only")
    if "sampling_median" in s:
        return (f"whole `bayesgran run`; sampling alone {s['sampling_median']:.0f} s; "
                f"evaluations: {'; '.join(s['evaluations_counted'])}")
    return (f"simulation + calibration of the replicate, one core; "
            f"{s['divergences_total']} divergences in all, max R-hat {s['r_hat_max']:.3f}, "
            f"min bulk ESS {s['ess_bulk_min']:.0f}; evaluations: "
            f"{'; '.join(s['evaluations_counted'])}")


def cost_lines(table: dict) -> list[str]:
    """Cost per calibration: replicates, model evaluations, wall time (s)."""
    lines = ["### Cost per calibration (median over replicates, [range])", "",
             *_header(["replicates", "model evaluations", "wall time (s)", "notes"],
                      ("method",))]
    for m, s in table.items():
        ev = ("missing" if s["evaluations_median"] is None else
              f"{s['evaluations_median']:.0f} [{s['evaluations_range'][0]}, "
              f"{s['evaluations_range'][1]}]")
        if s["evaluations_median"] is not None and s["evaluations_n"] < s["n"]:
            ev += f" (of the {s['evaluations_n']} replicates that record it)"
        lines.append(f"| {m} | {s['n']} | {ev} | {s['wall_median']:.1f} "
                     f"[{s['wall_range'][0]:.1f}, {s['wall_range'][1]:.1f}] | "
                     f"{_cost_note(s)} |")
    return lines


def coverage_lines(table: dict, names, fixed_truth: bool) -> list[str]:
    """Coverage counts of the 90 % interval per parameter and method."""
    methods = list(table)
    lines = ["", "### Coverage of the 90 % interval (covered / replicates; exact binomial "
             "p against 0.9)", "", *_header(methods)]
    for name in names:
        cells = [f"{table[m]['parameters'][name]['covered']}/{table[m]['n']} "
                 f"(p = {table[m]['parameters'][name]['binom_p']:.2g})" for m in methods]
        truth = (f"{table[methods[0]]['parameters'][name]['truth']:g}" if fixed_truth
                 else "prior draws")
        lines.append(f"| {name} | {truth} | " + " | ".join(cells) + " |")
    return lines


def rmse_lines(table: dict, names) -> list[str]:
    """RMSE of the posterior mean over replicates / median 90 % width."""
    methods = list(table)
    lines = ["", "### Error of the posterior mean: RMSE over replicates / median width of "
             "the 90 % interval", "",
             "(about 0.3 for calibrated Gaussian intervals: the error of the mean has the "
             "posterior sd, 1/3.3 of the 90 % width)", "", *_header(methods, ("parameter",))]
    for name in names:
        cells = [f"{table[m]['parameters'][name]['rmse']:.3g} / "
                 f"{table[m]['parameters'][name]['median_width']:.3g}" for m in methods]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return lines


def per_replicate_lines(paired: dict, names) -> list[str]:
    """Every paired replicate: truth, and each method's mean [90 % interval] (* covered),
    one table per parameter."""
    methods = list(paired)
    lines = ["", "### Every paired replicate: truth, mean [90 % interval] (* = covered)"]
    for name in names:
        lines += ["", f"**{name}**", "", *_header(methods, ("replicate", "truth"))]
        for i, rep in enumerate(paired[methods[0]]):
            cells = [_interval(paired[m][i]["parameters"][name], "") for m in methods]
            lines.append(f"| {rep['replicate']} | {rep['parameters'][name]['truth']:.4g} | "
                         + " | ".join(cells) + " |")
    return lines


def study_markdown(table: dict, paired: dict, names, unpaired, outside,
                   left_out, failures) -> list[str]:
    """Section 1: the recovery study's replicates (prior-drawn truths)."""
    lines = ["## 1. Recovery study: truths drawn from the study scene's prior, paired "
             "replicates", ""]
    lines += failure_lines(failures)
    if not table:
        return lines + ["No replicate has results of both methods yet.", ""]
    n = next(iter(table.values()))["n"]
    lines += [f"{n} replicates calibrated by both methods (the same simulated data, "
              f"checked by fingerprint): {', '.join(next(iter(table.values()))['replicates'])}"
              + (f"; not (yet) paired: {', '.join(unpaired)}" if unpaired else "")
              + (f"; columns left out, not on every paired replicate: {', '.join(left_out)}"
                 if left_out else "") + ". "
              "Truths outside GrainLearning's box (cannot be covered by it): "
              + (", ".join(f"{r} {v}" for r, v in outside.items()) if outside else "none")
              + ".", ""]
    return (lines + cost_lines(table) + coverage_lines(table, names, False)
            + rmse_lines(table, names) + per_replicate_lines(paired, names) + [""])


def fixed_markdown(table: dict, names, rep0: dict, failures) -> list[str]:
    """Section 2: the fixed truth (table 8.1) and the noise replicates."""
    methods = list(table)
    lines = ["## 2. Fixed truth (table 8.1): the noise replicates of `make_replicates.py`",
             "", *failure_lines(failures), *cost_lines(table), *coverage_lines(table, names, True),
             "", "### Posterior mean [90 % interval], medians over replicates", "",
             *_header(methods)]
    for name in names:
        cells = [_interval(table[m]["parameters"][name], "median_") for m in methods]
        truth = table[methods[0]]["parameters"][name]["truth"]
        lines.append(f"| {name} | {truth:g} | " + " | ".join(cells) + " |")
    lines += rmse_lines(table, names)
    shown = [m for m in methods if m in rep0]
    lines += ["", "### The shipped data set (replicate 0): mean [90 % interval]", "",
              *_header(shown)]
    for name in names:
        cells = [_interval(rep0[m]["parameters"][name], "") for m in shown]
        truth = table[methods[0]]["parameters"][name]["truth"]
        lines.append(f"| {name} | {truth:g} | " + " | ".join(cells) + " |")
    return lines + ["", "Evaluations: " + "; ".join(f"{m} {rep0[m]['evaluations']}"
                                                    for m in shown)]


def _interval(p: dict, prefix: str) -> str:
    return (f"{p[prefix + 'mean']:.4g} [{p[prefix + 'q05']:.4g}, {p[prefix + 'q95']:.4g}]"
            + ("" if prefix else (" *" if p["covered"] else "")))


def fixed_truth(patterns, names) -> tuple[dict, dict, list[str], bool]:
    """Section 2's summary table, replicate-0 records, replicates without a bayesgran
    result, and whether any bayesgran result was found."""
    methods = gl_records()
    fingerprints = {r["fingerprint"]: r["replicate"] for recs in methods.values()
                    for r in recs}
    bg = bayesgran_records(patterns, fingerprints, names)
    if bg:
        methods = {bayesgran_label(bg): bg, **methods}
    table = {m: summary(recs, names) for m, recs in methods.items()}
    rep0 = {m: r for m, recs in methods.items() for r in recs if r["replicate"] == "rep00"}
    missing = sorted(set(fingerprints.values()) - {r["replicate"] for r in bg})
    return table, rep0, missing, bool(bg)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--study", default=str(STUDY), help="recovery study folder")
    parser.add_argument("--bayesgran", action="append",
                        help="glob of bayesgran NetCDF results (repeatable; default: "
                             "DEFAULT_BAYESGRAN)")
    args = parser.parse_args(argv)
    fixed_gl = gl_records()
    if not fixed_gl:
        raise SystemExit(f"no run_gl.py results under {GL_DIR}: run run_gl.py first")
    names = list(next(iter(fixed_gl.values()))[0]["parameters"])
    patterns = args.bayesgran or DEFAULT_BAYESGRAN
    paired, unpaired, left_out, failures = study_pairs(Path(args.study), names)
    study_table = {m: summary(recs, names) for m, recs in paired.items()}
    outside = outside_box(next(iter(study_table.values()))["replicates"] if paired else [])
    table, rep0, missing, found = fixed_truth(patterns, names)
    BENCH.mkdir(parents=True, exist_ok=True)
    (BENCH / "grainlearning_comparison.json").write_text(json.dumps(
        {"recovery_study": {"study": args.study, "summary": study_table, "paired": paired,
                            "unpaired": unpaired, "left_out": left_out,
                            "gl_failures": failures,
                            "outside_gl_box": outside},
         "fixed_truth": {"summary": table, "replicate0": rep0,
                         "bayesgran_missing": missing}}, indent=2) + "\n")
    text = "\n".join(
        ["# GrainLearning vs bayesgran on the synthetic rockfill programme", "",
         "Written by `benchmarks/grainlearning/compare.py` (method: its docstring and "
         "`benchmarks/grainlearning/README.md`).", "",
         *study_markdown(study_table, paired, names, unpaired, outside, left_out,
                         failures),
         *fixed_markdown(table, names, rep0, gl_records(failed=True))]) + "\n"
    if not found:
        text += ("\nNo bayesgran result on these data sets was found "
                 f"({', '.join(patterns)}): the bayesgran column is missing.\n")
    (BENCH / "grainlearning_comparison.md").write_text(text)
    print(text)


if __name__ == "__main__":
    main()
