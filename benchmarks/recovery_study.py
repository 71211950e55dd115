"""Tong-model recovery study on synthetic data: coverage of the 90 % and 50 % intervals.

How often do the central 90 % and 50 % posterior intervals cover the true lambda_p,
kappa_p and concentration?

What it measures
----------------
``--n`` replicates (default 200). Truths are drawn independently (``numpy`` Generator
seeded with ``--seed``) from the box

    lambda_p       log-uniform on [0.1, 8]
    kappa_p        log-uniform on [0.4, 2.5]
    concentration  log-uniform on [300, 5000]

Each replicate is one sieve curve simulated from its truth with the Dirichlet-multinomial
sieve likelihood (resolution 1e-3) on the sieves [0.063, 0.075, 0.15, 0.212, 0.3, 0.425,
0.6, 0.85, 1.18, 1.7, 2.0] mm, dmax = 2.36 mm. The replicates are calibrated in batches of
``--batch`` (default 50) with ``bayesgran.inference.recovery.recovery_study``, i.e. one PyMC
model per batch with every parameter, concentration included, per curve (``shared=()``)
so the replicates are independent; default priors; NUTS 1000 tune + 1000 draws, 4 chains,
2 cores. Batch ``b`` uses simulation seed ``seed * 1000 + b`` and NUTS seed
``sampler_seed + b``.

Calibration dmax: ``recovery_study`` calibrates with ``dmax_mm`` = its ``dmax`` argument
(2.36 mm); the script passes ``CalibrationSpec(model="tong", dmax_mm=2.36)`` as well, so
the study does not depend on dmax being read from the data (the smallest 100 %-passing
sieve is 1.7 or 2.0 mm for curves fine enough to pass 100 % below dmax).

``recovery_study`` returns the 90 % coverage and the InferenceData of the joint fit; from
the latter come the posterior medians, the 50 % coverage
(``recovery.coverage(idata, truths, 0.5)``) and the diagnostics.

Reported per parameter: coverage of the 90 % and 50 % intervals with the binomial standard
error sqrt(c (1 - c) / N) and an exact two-sided binomial test against the nominal level;
per batch: wall time, max r_hat, min bulk ESS, divergences.

Outputs (atomically): ``reports/bench/recovery.json`` (summary + per-replicate rows),
``reports/bench/recovery.csv`` (per replicate), ``reports/bench/recovery.png`` (truth vs
posterior median with 90 % interval bars, covered / not covered coloured, per parameter).
``--quick`` writes ``recovery_quick.*``.

How to run (from the repository root)::

    /work/venv/bin/python benchmarks/recovery_study.py            # full: 200 replicates
    /work/venv/bin/python benchmarks/recovery_study.py --quick    # smoke run, < 1 min
"""

from __future__ import annotations

import argparse
import csv
import io
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from _benchutil import (OUT_DIR, TONG_DMAX_MM, TONG_SIEVES_MM, Clock, diagnostics,  # noqa: E402
                        quiet_pymc, run_info, save_figure, write_json, write_text)

import bayesgran.inference.recovery as recovery  # noqa: E402
from bayesgran.inference.psd_spec import CalibrationSpec  # noqa: E402
from bayesgran.inference.sampler import SamplerSettings  # noqa: E402

PARAMS = ("lambda_p", "kappa_p", "concentration")
BOX = {"lambda_p": (0.1, 8.0), "kappa_p": (0.4, 2.5), "concentration": (300.0, 5000.0)}
LABELS = {"lambda_p": r"$\lambda_p$", "kappa_p": r"$\kappa_p$",
          "concentration": "concentration $c$"}


def draw_truths(n, seed):
    """``n`` truths, each parameter log-uniform on its BOX interval (independent)."""
    rng = np.random.default_rng(seed)
    cols = {p: np.exp(rng.uniform(np.log(lo), np.log(hi), n)) for p, (lo, hi) in BOX.items()}
    return [{p: float(cols[p][i]) for p in PARAMS} for i in range(n)]


def binom_summary(covered: np.ndarray, nominal: float) -> dict:
    from scipy.stats import binomtest

    n, k = covered.size, int(covered.sum())
    c = k / n
    return {"coverage": c, "se": float(np.sqrt(c * (1 - c) / n)), "n_covered": k, "n": n,
            "nominal": nominal, "se_at_nominal": float(np.sqrt(nominal * (1 - nominal) / n)),
            "binom_test_p": float(binomtest(k, n, nominal).pvalue)}


def run_batch(b, truths, spec, sampler, seed):
    with Clock() as ck:
        res90, idata = recovery.recovery_study("tong", truths, TONG_SIEVES_MM, TONG_DMAX_MM,
                                               spec=spec, sampler=sampler, prob=0.9,
                                               random_seed=seed)
    res50 = recovery.coverage(idata, truths, 0.5)
    post = idata.posterior
    rows = []
    med = {p: post[p].median(("chain", "draw")).values for p in PARAMS}
    for i, t in enumerate(truths):
        row = {"replicate": b * len(truths) + i, "batch": b, "sample": str(post["sample"].values[i])}
        for p in PARAMS:
            r90, r50 = res90.sel(parameter=p), res50.sel(parameter=p)
            row.update({f"{p}_true": t[p], f"{p}_median": float(med[p][i]),
                        f"{p}_q05": float(r90["lower"][i]), f"{p}_q95": float(r90["upper"][i]),
                        f"{p}_q25": float(r50["lower"][i]), f"{p}_q75": float(r50["upper"][i]),
                        f"{p}_covered90": bool(r90["covered"][i]),
                        f"{p}_covered50": bool(r50["covered"][i])})
        rows.append(row)
    diag = diagnostics(idata, PARAMS)
    diag.update({"batch": b, "n_replicates": len(truths), "simulation_seed": seed,
                 "sampler_seed": sampler.random_seed, "wall_s": ck.wall, "cpu_s": ck.cpu,
                 "divergences_recovery_study": int(res90.attrs["divergences"]),
                 "dmax_used_mm": sorted(set(float(v) for v in
                                            idata.constant_data["dmax"].values))})
    return rows, diag


def _fmt_g(v, _pos=None):
    return f"{v:g}"


def figure(rows, summary, title):
    """Top row: posterior median vs truth, bars = 90 % interval (log-log). Bottom row: the
    same divided by the truth, so interval widths and misses are visible at every scale."""
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D
    from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter

    fig = Figure(figsize=(16, 9.6), layout="constrained")
    axes = fig.subplots(2, 3, height_ratios=[1.35, 1])
    ok_c, bad_c = "#2166ac", "#d6604d"
    for j, p in enumerate(PARAMS):
        t = np.array([r[f"{p}_true"] for r in rows])
        m = np.array([r[f"{p}_median"] for r in rows])
        lo, hi = np.array([r[f"{p}_q05"] for r in rows]), np.array([r[f"{p}_q95"] for r in rows])
        cov = np.array([r[f"{p}_covered90"] for r in rows])
        xlim = [BOX[p][0] / 1.12, BOX[p][1] * 1.12]
        for row, scale in ((0, np.ones_like(t)), (1, t)):
            ax = axes[row, j]
            y, yl, yh = m / scale, lo / scale, hi / scale
            for sel, col, z, a in ((cov, ok_c, 2, 0.4), (~cov, bad_c, 3, 0.9)):
                ax.errorbar(t[sel], y[sel], yerr=[y[sel] - yl[sel], yh[sel] - y[sel]], fmt="o",
                            ms=3.0, color=col, ecolor=col, elinewidth=0.8, alpha=a, zorder=z)
            if row == 0:
                ylim = [min(xlim[0], yl.min() / 1.12), max(xlim[1], yh.max() * 1.12)]
                ax.plot(ylim, ylim, color="0.3", lw=1, ls="--", zorder=1)
                ax.set(ylim=ylim, ylabel=f"posterior median of {LABELS[p]}")
                s90, s50 = summary[p]["coverage_90"], summary[p]["coverage_50"]
                ax.set_title(f"{LABELS[p]}\n90 % interval: coverage {s90['coverage']:.3f} "
                             f"\u00b1 {s90['se']:.3f} ({s90['n_covered']}/{s90['n']})\n"
                             f"50 % interval: coverage {s50['coverage']:.3f} "
                             f"\u00b1 {s50['se']:.3f} ({s50['n_covered']}/{s50['n']})",
                             fontsize=11)
            else:
                ax.axhline(1.0, color="0.3", lw=1, ls="--", zorder=1)
                ax.set(ylabel=f"posterior / true {LABELS[p]}")
            # ratios within one decade read better on a linear axis
            linear_y = row == 1 and yh.max() / yl.min() < 10
            ax.set(xscale="log", yscale="linear" if linear_y else "log", xlim=xlim,
                   xlabel=f"true {LABELS[p]}")
            for axis in (ax.xaxis,) if linear_y else (ax.xaxis, ax.yaxis):
                axis.set_major_locator(LogLocator(subs=(1.0, 2.0, 5.0)))
                axis.set_major_formatter(FuncFormatter(_fmt_g))
                axis.set_minor_formatter(NullFormatter())
            ax.grid(True, which="major", color="0.9", lw=0.6)
    handles = [Line2D([], [], color=ok_c, marker="o", ls="-", label="truth inside the 90 % interval"),
               Line2D([], [], color=bad_c, marker="o", ls="-",
                      label="truth outside the 90 % interval"),
               Line2D([], [], color="0.3", ls="--", label="posterior median = truth")]
    fig.legend(handles=handles, loc="outside lower center", ncol=3, frameon=False, fontsize=11)
    fig.suptitle(title, fontsize=12.5)
    return fig


def write_rows_csv(path, rows):
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(rows[0]), lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in r.items()})
    write_text(path, buf.getvalue())


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true",
                    help="smoke run (< 1 min): 20 replicates in batches of 10, 100 tune + "
                         "100 draws, 2 chains; writes recovery_quick.*")
    ap.add_argument("--n", type=int, default=200, help="replicates (200)")
    ap.add_argument("--batch", type=int, default=50, help="replicates per PyMC model (50)")
    ap.add_argument("--seed", type=int, default=20240, help="seed of the truths and data")
    ap.add_argument("--sampler-seed", type=int, default=2020, help="NUTS seed of batch 0")
    ap.add_argument("--draws", type=int, default=1000)
    ap.add_argument("--tune", type=int, default=1000)
    ap.add_argument("--chains", type=int, default=4)
    ap.add_argument("--cores", type=int, default=2)
    ap.add_argument("--out", default=None, help="output stem (default reports/bench/recovery)")
    args = ap.parse_args(argv)
    if args.quick:
        args.n, args.batch, args.draws, args.tune, args.chains = 20, 10, 100, 100, 2
    stem = args.out or str(OUT_DIR / ("recovery_quick" if args.quick else "recovery"))
    quiet_pymc()
    info = run_info()

    truths = draw_truths(args.n, args.seed)
    spec = CalibrationSpec(model="tong", dmax_mm=TONG_DMAX_MM)
    print(f"{args.n} replicates in batches of {args.batch}; truth box {BOX}; seed {args.seed}")
    print(f"spec: {spec} (recovery_study sets shared=())")
    rows, batches = [], []
    n_batches = -(-args.n // args.batch)
    for b in range(n_batches):
        part = truths[b * args.batch:(b + 1) * args.batch]
        sampler = SamplerSettings(draws=args.draws, tune=args.tune, chains=args.chains,
                                  cores=args.cores, progressbar=False,
                                  random_seed=args.sampler_seed + b)
        print(f"batch {b + 1}/{n_batches}: {len(part)} replicates ...", flush=True)
        r, d = run_batch(b, part, spec, sampler, args.seed * 1000 + b)
        rows += r
        batches.append(d)
        cov = {p: np.mean([x[f"{p}_covered90"] for x in r]) for p in PARAMS}
        print(f"  {d['wall_s']:.0f} s wall (NUTS {d['sampling_time_s']:.0f} s), max r_hat "
              f"{d['max_r_hat']:.4f}, min ess_bulk {d['min_ess_bulk']:.0f}, divergences "
              f"{d['divergences']}; batch 90% coverage "
              + ", ".join(f"{p} {c:.2f}" for p, c in cov.items()), flush=True)

    summary = {}
    for p in PARAMS:
        c90 = np.array([r[f"{p}_covered90"] for r in rows])
        c50 = np.array([r[f"{p}_covered50"] for r in rows])
        t = np.array([r[f"{p}_true"] for r in rows])
        m = np.array([r[f"{p}_median"] for r in rows])
        summary[p] = {"coverage_90": binom_summary(c90, 0.9),
                      "coverage_50": binom_summary(c50, 0.5),
                      "median_abs_rel_error_of_median": float(np.median(np.abs(m - t) / t)),
                      "median_log_ratio_median_over_truth": float(np.median(np.log(m / t))),
                      "truth_below_interval_90": int(np.sum(t < np.array([r[f"{p}_q05"] for r in rows]))),
                      "truth_above_interval_90": int(np.sum(t > np.array([r[f"{p}_q95"] for r in rows])))}
    total = {"wall_s": float(sum(d["wall_s"] for d in batches)),
             "cpu_s": float(sum(d["cpu_s"] for d in batches)),
             "max_r_hat": max(d["max_r_hat"] for d in batches),
             "min_ess_bulk": min(d["min_ess_bulk"] for d in batches),
             "divergences": int(sum(d["divergences"] for d in batches))}
    info["loadavg_at_end"] = list(os.getloadavg())
    result = {"run": info, "setup": {
        "n_replicates": args.n, "batch": args.batch, "truth_box_log_uniform": BOX,
        "seed": args.seed, "simulation_seeds": [args.seed * 1000 + b for b in range(n_batches)],
        "sampler": {"draws": args.draws, "tune": args.tune, "chains": args.chains,
                    "cores": args.cores, "target_accept": SamplerSettings().target_accept,
                    "random_seed_batch0": args.sampler_seed},
        "sieves_mm": TONG_SIEVES_MM, "dmax_mm": TONG_DMAX_MM, "resolution": spec.resolution,
        "calibration_dmax_mm": spec.dmax_mm, "priors": "bayesgran defaults", "quick": args.quick},
        "summary": summary, "totals": total, "batches": batches, "replicates": rows}

    title = (f"Tong model recovery study: {args.n} synthetic sieve curves, truths log-uniform "
             f"over the plotted x ranges, calibrated in batches of {args.batch} "
             f"(NUTS {args.tune} tune + {args.draws} draws x {args.chains} chains)\n"
             f"points = posterior median, bars = central 90 % interval;   "
             f"{total['divergences']} divergences, max $\\hat{{R}}$ {total['max_r_hat']:.3f}, "
             f"min bulk ESS {total['min_ess_bulk']:.0f}")
    write_json(stem + ".json", result)
    write_rows_csv(stem + ".csv", rows)
    save_figure(figure(rows, summary, title), stem + ".png")

    print()
    print(f"{'parameter':15s} {'90% coverage':>18s} {'50% coverage':>18s}  med|rel err|")
    for p in PARAMS:
        a, b_ = summary[p]["coverage_90"], summary[p]["coverage_50"]
        print(f"{p:15s} {a['coverage']:8.3f} ± {a['se']:.3f}    {b_['coverage']:8.3f} ± "
              f"{b_['se']:.3f}   {summary[p]['median_abs_rel_error_of_median']:.4f}"
              f"   (binomial test p: 90% {a['binom_test_p']:.3f}, 50% {b_['binom_test_p']:.3f})")
    print(f"total {total['wall_s']:.0f} s wall, {total['cpu_s']:.0f} s CPU; max r_hat "
          f"{total['max_r_hat']:.4f}, min ess_bulk {total['min_ess_bulk']:.0f}, "
          f"divergences {total['divergences']}")
    print(f"wrote {stem}.json, {stem}.csv, {stem}.png")
    return result


if __name__ == "__main__":
    main()
