"""Time and accuracy on all 71 thesis table-3.1 curves: classical fits vs Bayesian NUTS.

Classical and Bayesian calibration are measured side by side in one process.

What it measures
----------------
Data: one synthetic sieve curve per row of ``data/table_3_1.csv`` (71 rows), simulated
as ``data/make_synthetic.py`` does (``bayesgran.inference.recovery.simulate_curves``,
Tong model with the row's lambda_p, kappa_p as truth, Dirichlet-multinomial noise,
concentration 2000, resolution 1e-3) on the Coop et al. (2004) sieve set
[0.063 ... 2.0] mm with dmax = 2.36 mm, fixed seed (``--seed``).

Methods, all in the same run:

* classical - ``fit_tong_iterative`` (thesis Fig. 3.2) and ``fit_least_squares("tong")``
  on each curve; wall time of the loop over the 71 curves, repeated ``--classical-repeats``
  times (median and min reported) and per curve;
* Bayesian A (joint) - all 71 curves in ONE PyMC model with the default
  ``CalibrationSpec`` (lambda_p, kappa_p per curve, concentration shared) except
  ``dmax_mm=2.36`` (see below),
  ``SamplerSettings(draws=1000, tune=1000, chains=4, cores=2, progressbar=False)``;
  wall time of ``calibrate`` in total, i.e. model build, compilation, NUTS, and the
  derived quantities / posterior predictive that ``calibrate`` adds;
* Bayesian A2 (joint, nothing shared) - the same with ``shared=()`` (concentration per
  curve; the posterior factorises, as in ``recovery_study``); skip with ``--no-unshared``;
* Bayesian B (separate) - ``--separate`` curves (default 5, drawn with the seed)
  calibrated one by one, each its own model and compilation; the per-curve time is
  extrapolated to 71 curves (labelled ``extrapolated``).

dmax: the classical fits are given dmax = 2.36 mm, and so is the Bayesian fit
(``CalibrationSpec(dmax_mm=2.36)``). (With ``dmax_mm=None`` the package reads the
``dmax_mm`` metadata that ``simulate_curves`` writes, also 2.36; without that metadata it
would take each curve's smallest 100 %-passing sieve, 1.7 or 2.0 mm for 12 of the 71
curves.)

Before the Bayesian runs, one tiny untimed-for-comparison warm-up ``calibrate`` (1 curve,
20 draws) loads PyMC's lazy imports and PyTensor's C-module cache, so A and B both start
from a warm process; its time is reported as ``warmup``.

Accuracy per method: median (and mean) absolute relative error of lambda_p and kappa_p
against the truths (Bayesian point estimate: posterior median); for the Bayesian fits the
90 % central-interval coverage of the truths (``bayesgran.inference.recovery.coverage``),
max r_hat, min bulk ESS, divergences. Timing ratios come from this one run. Wall times on
a shared, noisy machine: CPU seconds (this process + sampler worker processes) are
recorded next to wall seconds; NUTS runs 2 chains in parallel on the 2 cores while the
classical fits use one core.

Outputs (written atomically): ``reports/bench/table31.json`` (everything, incl. per-curve
estimates), ``reports/bench/table31.md`` (summary table), ``reports/bench/table31_curves.csv``
(per curve: truth and estimates of every method). A ``--quick`` run writes
``table31_quick.*`` instead.

How to run (from the repository root)::

    /work/venv/bin/python benchmarks/bench_table31.py            # full, a few minutes
    /work/venv/bin/python benchmarks/bench_table31.py --quick    # smoke run, < 1 min
"""

from __future__ import annotations

import argparse
import csv
import os
import sys
import time
from dataclasses import replace

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from _benchutil import (OUT_DIR, REPO, TONG_DMAX_MM, TONG_SIEVES_MM, Clock,  # noqa: E402
                        diagnostics, quiet_pymc, run_info, write_json, write_text)

from bayesgran.inference.calibrate import calibrate  # noqa: E402
from bayesgran.inference.psd_spec import CalibrationSpec  # noqa: E402
from bayesgran.inference.sampler import SamplerSettings  # noqa: E402
from bayesgran.inference.recovery import coverage, simulate_curves  # noqa: E402
from bayesgran.psd.fit import fit_least_squares, fit_tong_iterative  # noqa: E402

PARAMS = ("lambda_p", "kappa_p")
CONCENTRATION, RESOLUTION = 2000.0, 1e-3


def table_3_1():
    """Rows of data/table_3_1.csv (comment lines skipped), as data/make_synthetic.py reads them."""
    with open(REPO / "data" / "table_3_1.csv", encoding="utf-8") as fh:
        return list(csv.DictReader(line for line in fh if not line.startswith("#")))


def rel_errors(est: dict, truth: dict) -> dict:
    """Per-parameter absolute relative errors |est - truth| / truth (arrays over curves)."""
    return {p: np.abs(np.asarray(est[p]) - np.asarray(truth[p])) / np.asarray(truth[p])
            for p in PARAMS}


def error_summary(est: dict, truth: dict, idx=None) -> dict:
    idx = slice(None) if idx is None else np.asarray(idx)
    err = rel_errors(est, truth)
    return {p: {"median_abs_rel_error": float(np.median(err[p][idx])),
                "mean_abs_rel_error": float(np.mean(err[p][idx])),
                "max_abs_rel_error": float(np.max(err[p][idx]))} for p in PARAMS}


# ------------------------------------------------------------------ classical


def run_classical(curves, repeats):
    out = {}
    methods = {
        "tong_iterative": lambda c: fit_tong_iterative(c.size_mm, c.passing, TONG_DMAX_MM),
        "least_squares": lambda c: fit_least_squares("tong", c.size_mm, c.passing, TONG_DMAX_MM),
    }
    for name, fit in methods.items():
        totals, per_curve = [], np.zeros((repeats, len(curves)))
        fits = None
        for r in range(repeats):
            t_all = time.perf_counter()
            this = []
            for i, c in enumerate(curves):
                t0 = time.perf_counter()
                this.append(fit(c))
                per_curve[r, i] = time.perf_counter() - t0
            totals.append(time.perf_counter() - t_all)
            fits = this
        out[name] = {
            "fits": fits,
            "timing": {"repeats": repeats, "total_wall_s_median": float(np.median(totals)),
                       "total_wall_s_min": float(np.min(totals)),
                       "total_wall_s_all": [float(t) for t in totals],
                       "per_curve_wall_s_median": float(np.median(per_curve)),
                       "per_curve_wall_s_max": float(per_curve.max())},
            "converged": int(sum(f.converged for f in fits)),
            "r2_min": float(min(f.r2 for f in fits)),
        }
    return out


# ------------------------------------------------------------------- Bayesian


def posterior_medians(idata, names):
    return {p: np.broadcast_to(idata.posterior[p].median(("chain", "draw")).values,
                               (idata.posterior.sizes["sample"],)).copy() for p in names}


def bayes_summary(idata, truths, names, clock, with_concentration):
    cov = coverage(idata, [{p: t[p] for p in names} for t in truths], prob=0.9)
    covered = {str(p): cov.sel(parameter=p)["covered"].values for p in cov["parameter"].values}
    lo_hi = {str(p): (cov.sel(parameter=p)["lower"].values, cov.sel(parameter=p)["upper"].values)
             for p in cov["parameter"].values}
    var_names = list(PARAMS) + ["concentration"]
    res = {
        "timing": {"total_wall_s": clock.wall, "total_cpu_s": clock.cpu},
        "diagnostics": diagnostics(idata, var_names),
        "coverage_90": {p: float(np.mean(covered[p])) for p in PARAMS},
        "coverage_90_n_covered": {p: int(np.sum(covered[p])) for p in PARAMS},
        "coverage_90_n": len(truths),
    }
    res["timing"]["overhead_wall_s"] = clock.wall - res["diagnostics"]["sampling_time_s"]
    conc = idata.posterior["concentration"]
    q = conc.quantile([0.05, 0.5, 0.95], dim=("chain", "draw")).values
    if with_concentration == "shared":
        res["concentration_shared"] = {
            "truth": CONCENTRATION, "median": float(q[1]), "q05": float(q[0]), "q95": float(q[2]),
            "covered_90": bool(q[0] <= CONCENTRATION <= q[2])}
    else:
        ok = (q[0] <= CONCENTRATION) & (CONCENTRATION <= q[2])
        res["coverage_90"]["concentration"] = float(np.mean(ok))
        res["coverage_90_n_covered"]["concentration"] = int(np.sum(ok))
        res["concentration_per_curve_median_of_medians"] = float(np.median(q[1]))
    return res, lo_hi


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true",
                    help="smoke run (< 1 min): 100 tune + 100 draws, 2 chains, 2 separate "
                         "curves, 1 classical repeat; writes table31_quick.*")
    ap.add_argument("--seed", type=int, default=31, help="seed of the simulated curves (31)")
    ap.add_argument("--sampler-seed", type=int, default=2020, help="NUTS random_seed (2020)")
    ap.add_argument("--draws", type=int, default=1000)
    ap.add_argument("--tune", type=int, default=1000)
    ap.add_argument("--chains", type=int, default=4)
    ap.add_argument("--cores", type=int, default=2)
    ap.add_argument("--separate", type=int, default=5,
                    help="curves calibrated one by one for Bayesian B (5)")
    ap.add_argument("--classical-repeats", type=int, default=5)
    ap.add_argument("--no-unshared", action="store_true",
                    help="skip Bayesian A2 (joint model with shared=())")
    ap.add_argument("--out", default=None, help="output stem (default reports/bench/table31)")
    args = ap.parse_args(argv)
    if args.quick:
        args.draws, args.tune, args.chains = 100, 100, 2
        args.separate, args.classical_repeats = 2, 1
        args.no_unshared = True
    stem = args.out or str(OUT_DIR / ("table31_quick" if args.quick else "table31"))
    base = CalibrationSpec(dmax_mm=TONG_DMAX_MM)
    quiet_pymc()
    info = run_info()

    rows = table_3_1()
    truths = [{"lambda_p": float(r["lambda_p"]), "kappa_p": float(r["kappa_p"])} for r in rows]
    n = len(truths)
    truth_arr = {p: np.array([t[p] for t in truths]) for p in PARAMS}
    names = [f"t31_{i:02d}" for i in range(n)]
    curves = simulate_curves("tong", truths, TONG_SIEVES_MM, TONG_DMAX_MM, CONCENTRATION,
                             RESOLUTION, args.seed, names,
                             [{"label": r["label"].strip(), "source": r["source"]} for r in rows])
    sampler = SamplerSettings(draws=args.draws, tune=args.tune, chains=args.chains,
                              cores=args.cores, progressbar=False,
                              random_seed=args.sampler_seed)
    print(f"{n} curves from table 3.1, sieves {TONG_SIEVES_MM} mm, dmax {TONG_DMAX_MM} mm, "
          f"concentration {CONCENTRATION:g}, seed {args.seed}")
    print(f"sampler: {sampler}")
    print(f"spec: {base}")
    result = {"run": info, "setup": {
        "n_curves": n, "sieves_mm": TONG_SIEVES_MM, "dmax_mm": TONG_DMAX_MM,
        "concentration": CONCENTRATION, "resolution": RESOLUTION, "data_seed": args.seed,
        "sampler": {k: getattr(sampler, k) for k in
                    ("draws", "tune", "chains", "cores", "target_accept", "random_seed")},
        "calibration_dmax_mm": base.dmax_mm, "quick": args.quick}, "methods": {}}
    per_curve = {"sample": names, "label": [r["label"].strip() for r in rows],
                 "lambda_p_true": truth_arr["lambda_p"], "kappa_p_true": truth_arr["kappa_p"]}

    # -------------------------------------------------------------- classical
    cl = run_classical(curves, args.classical_repeats)
    for name, r in cl.items():
        est = {p: np.array([f.params[p] for f in r["fits"]]) for p in PARAMS}
        for p in PARAMS:
            per_curve[f"{p}_{name}"] = est[p]
        result["methods"][f"classical_{name}"] = {
            "timing": r["timing"], "converged": r["converged"], "r2_min": r["r2_min"],
            "errors": error_summary(est, truth_arr)}
        print(f"classical {name:15s}: {r['timing']['total_wall_s_median']:.4f} s for {n} curves "
              f"(median of {args.classical_repeats}), "
              f"{1e3 * r['timing']['per_curve_wall_s_median']:.2f} ms/curve; "
              f"converged {r['converged']}/{n}")

    # ---------------------------------------------------------------- warm-up
    with Clock() as ck:
        calibrate(curves[:1], base, replace(sampler, draws=20, tune=20, chains=1,
                                                          cores=1))
    result["warmup"] = {"wall_s": ck.wall, "cpu_s": ck.cpu,
                        "what": "1 curve, 20 tune + 20 draws, 1 chain; not part of any timing"}
    print(f"warm-up calibrate: {ck.wall:.1f} s")

    # ------------------------------------------------------- Bayesian A (joint)
    joint_variants = [("bayes_joint", base, "shared")]
    if not args.no_unshared:
        joint_variants.append(("bayes_joint_unshared", replace(base, shared=()), "per-curve"))
    for key, spec, conc in joint_variants:
        print(f"{key}: calibrating {n} curves in one model (concentration {conc}) ...",
              flush=True)
        with Clock() as ck:
            idata = calibrate(curves, spec, sampler)
        summ, lo_hi = bayes_summary(idata, truths, PARAMS, ck, conc)
        est = posterior_medians(idata, PARAMS)
        summ["errors"] = error_summary(est, truth_arr)
        summ["spec_shared"] = list(spec.shared)
        summ["n_curves"] = n
        for p in PARAMS:
            per_curve[f"{p}_{key}_median"] = est[p]
            per_curve[f"{p}_{key}_q05"], per_curve[f"{p}_{key}_q95"] = lo_hi[p]
        result["methods"][key] = summ
        d = summ["diagnostics"]
        print(f"  {ck.wall:.1f} s wall ({d['sampling_time_s']:.1f} s NUTS, "
              f"{summ['timing']['overhead_wall_s']:.1f} s build/compile/post), "
              f"{ck.cpu:.1f} s CPU; max r_hat {d['max_r_hat']:.4f}, "
              f"min ess_bulk {d['min_ess_bulk']:.0f}, divergences {d['divergences']}; "
              f"90% coverage {summ['coverage_90']}")
        del idata

    # ---------------------------------------------------- Bayesian B (separate)
    rng = np.random.default_rng(args.seed)
    pick = np.sort(rng.choice(n, size=min(args.separate, n), replace=False))
    times, cpus, sep = [], [], []
    est_b = {p: np.full(n, np.nan) for p in PARAMS}
    for i in pick:
        with Clock() as ck:
            idata = calibrate([curves[i]], base, sampler)
        summ, lo_hi = bayes_summary(idata, [truths[i]], PARAMS, ck, "shared")
        med = posterior_medians(idata, PARAMS)
        for p in PARAMS:
            est_b[p][i] = med[p][0]
        times.append(ck.wall)
        cpus.append(ck.cpu)
        d = summ["diagnostics"]
        sep.append({"index": int(i), "sample": names[i], "label": rows[i]["label"].strip(),
                    "truth": truths[i], "median": {p: float(med[p][0]) for p in PARAMS},
                    "covered_90": {p: bool(summ["coverage_90_n_covered"][p]) for p in PARAMS},
                    "wall_s": ck.wall, "cpu_s": ck.cpu, **d})
        print(f"bayes separate {names[i]} ({rows[i]['label'].strip()}): {ck.wall:.1f} s wall "
              f"({d['sampling_time_s']:.1f} s NUTS), r_hat {d['max_r_hat']:.4f}, "
              f"ess_bulk {d['min_ess_bulk']:.0f}, div {d['divergences']}", flush=True)
        del idata
    for p in PARAMS:
        per_curve[f"{p}_bayes_separate_median"] = est_b[p]
    per_wall, per_cpu = float(np.mean(times)), float(np.mean(cpus))
    result["methods"]["bayes_separate"] = {
        "n_curves_run": int(len(pick)), "indices": [int(i) for i in pick],
        "timing": {"per_curve_wall_s_mean": per_wall, "per_curve_wall_s_min": float(np.min(times)),
                   "per_curve_wall_s_max": float(np.max(times)), "per_curve_cpu_s_mean": per_cpu,
                   "total_wall_s_extrapolated": per_wall * n, "total_cpu_s_extrapolated": per_cpu * n,
                   "extrapolated": True},
        "errors": error_summary(est_b, truth_arr, pick),
        "coverage_90": {p: float(np.mean([s["covered_90"][p] for s in sep])) for p in PARAMS},
        "diagnostics": {"max_r_hat": max(s["max_r_hat"] for s in sep),
                        "min_ess_bulk": min(s["min_ess_bulk"] for s in sep),
                        "divergences": int(sum(s["divergences"] for s in sep))},
        "curves": sep,
        "same_subset_errors": {},
    }
    subset_cols = {"classical_tong_iterative": "tong_iterative",
                   "classical_least_squares": "least_squares",
                   **{v[0]: f"{v[0]}_median" for v in joint_variants}}
    for k, col in subset_cols.items():
        result["methods"]["bayes_separate"]["same_subset_errors"][k] = error_summary(
            {p: per_curve[f"{p}_{col}"] for p in PARAMS}, truth_arr, pick)
    print(f"bayes separate: {per_wall:.1f} s/curve -> {per_wall * n:.0f} s for {n} curves "
          f"(extrapolated)")

    # ----------------------------------------------------------------- ratios
    m = result["methods"]
    t_iter = m["classical_tong_iterative"]["timing"]["total_wall_s_median"]
    t_lsq = m["classical_least_squares"]["timing"]["total_wall_s_median"]
    t_joint = m["bayes_joint"]["timing"]["total_wall_s"]
    t_sep = m["bayes_separate"]["timing"]["total_wall_s_extrapolated"]
    ratios = {"joint_over_tong_iterative": t_joint / t_iter,
              "joint_over_least_squares": t_joint / t_lsq,
              "separate_extrapolated_over_joint": t_sep / t_joint,
              "separate_extrapolated_over_least_squares": t_sep / t_lsq,
              "separate_per_curve_over_joint_per_curve": per_wall / (t_joint / n),
              "least_squares_over_tong_iterative": t_lsq / t_iter}
    if "bayes_joint_unshared" in m:
        t_un = m["bayes_joint_unshared"]["timing"]["total_wall_s"]
        ratios.update({"joint_unshared_over_joint": t_un / t_joint,
                       "joint_unshared_over_least_squares": t_un / t_lsq,
                       "separate_extrapolated_over_joint_unshared": t_sep / t_un})
    result["ratios_wall"] = ratios
    result["run"]["loadavg_at_end"] = list(os.getloadavg())

    # ----------------------------------------------------------------- output
    write_json(stem + ".json", result)
    write_curves_csv(stem + "_curves.csv", per_curve)
    md = markdown(result)
    write_text(stem + ".md", md)
    print()
    print(md)
    print(f"wrote {stem}.json, {stem}.md, {stem}_curves.csv")
    return result


def write_curves_csv(path, cols):
    import io
    keys = list(cols)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(keys)
    for i in range(len(cols["sample"])):
        w.writerow([(f"{cols[k][i]:.6g}" if isinstance(cols[k][i], (float, np.floating))
                     else cols[k][i]) for k in keys])
    write_text(path, buf.getvalue())


def markdown(res) -> str:
    m, s = res["methods"], res["setup"]
    n = s["n_curves"]
    sm = s["sampler"]
    lines = [
        f"# Table 3.1: {n} synthetic Tong curves, classical vs Bayesian calibration",
        "",
        f"Sieves {s['sieves_mm']} mm, dmax {s['dmax_mm']} mm, concentration "
        f"{s['concentration']:g}, resolution {s['resolution']:g}, data seed {s['data_seed']}. "
        f"NUTS: {sm['draws']} draws + {sm['tune']} tune, {sm['chains']} chains on "
        f"{sm['cores']} cores, target_accept {sm['target_accept']}, seed {sm['random_seed']}; "
        f"CalibrationSpec.dmax_mm = {s['calibration_dmax_mm']} (classical fits: dmax 2.36). "
        f"{res['run']['cpu_count']} CPUs, load average at start "
        f"{res['run']['loadavg_at_start'][0]:.2f}.",
        "",
        "| method | curves | wall time (s) | per curve (s) | CPU (s) | med. rel. err. lambda_p "
        "| med. rel. err. kappa_p | 90 % cov. lambda_p | 90 % cov. kappa_p | max r_hat "
        "| min ESS bulk | divergences |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    def err(k, p):
        return f"{m[k]['errors'][p]['median_abs_rel_error']:.4f}"
    for k, label in (("classical_tong_iterative", "fit_tong_iterative"),
                     ("classical_least_squares", 'fit_least_squares("tong")')):
        t = m[k]["timing"]
        lines.append(f"| {label} | {n} | {t['total_wall_s_median']:.4f} | "
                     f"{t['total_wall_s_median'] / n:.5f} | - | {err(k, 'lambda_p')} | "
                     f"{err(k, 'kappa_p')} | - | - | - | - | - |")
    for k, label in (("bayes_joint", "Bayes A: joint, concentration shared (default spec)"),
                     ("bayes_joint_unshared", "Bayes A2: joint, shared=()")):
        if k not in m:
            continue
        t, d, c = m[k]["timing"], m[k]["diagnostics"], m[k]["coverage_90"]
        lines.append(f"| {label} | {n} | {t['total_wall_s']:.1f} (NUTS {d['sampling_time_s']:.1f}) "
                     f"| {t['total_wall_s'] / n:.3f} | {t['total_cpu_s']:.1f} | {err(k, 'lambda_p')} | "
                     f"{err(k, 'kappa_p')} | {c['lambda_p']:.3f} | {c['kappa_p']:.3f} | "
                     f"{d['max_r_hat']:.4f} | {d['min_ess_bulk']:.0f} | {d['divergences']} |")
    b = m["bayes_separate"]
    t, d, c = b["timing"], b["diagnostics"], b["coverage_90"]
    lines.append(f"| Bayes B: separate fits, {b['n_curves_run']} run | {n} (extrapolated) | "
                 f"**{t['total_wall_s_extrapolated']:.0f} (extrapolated)** | "
                 f"{t['per_curve_wall_s_mean']:.2f} (measured mean) | "
                 f"{t['total_cpu_s_extrapolated']:.0f} (extrap.) | {err('bayes_separate', 'lambda_p')}* | "
                 f"{err('bayes_separate', 'kappa_p')}* | {c['lambda_p']:.2f}* | {c['kappa_p']:.2f}* | "
                 f"{d['max_r_hat']:.4f} | {d['min_ess_bulk']:.0f} | {d['divergences']} |")
    lines += ["", f"\\* on the {b['n_curves_run']} curves run (indices {list(b['indices'])}); "
              "errors of the other methods on the same curves:", ""]
    for k, e in b["same_subset_errors"].items():
        lines.append(f"- {k}: lambda_p {e['lambda_p']['median_abs_rel_error']:.4f}, "
                     f"kappa_p {e['kappa_p']['median_abs_rel_error']:.4f}")
    cs = m["bayes_joint"].get("concentration_shared")
    if cs:
        lines += ["", f"Shared concentration (truth {cs['truth']:g}): posterior median "
                  f"{cs['median']:.0f}, 90 % interval [{cs['q05']:.0f}, {cs['q95']:.0f}], "
                  f"covered: {cs['covered_90']}."]
    if "bayes_joint_unshared" in m:
        cu = m["bayes_joint_unshared"]["coverage_90"].get("concentration")
        lines.append(f"Per-curve concentration (A2): 90 % coverage {cu:.3f}.")
    lines += ["", "Wall-time ratios (same run):", ""]
    lines += [f"- {k}: {v:.1f}" for k, v in res["ratios_wall"].items()]
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    main()
