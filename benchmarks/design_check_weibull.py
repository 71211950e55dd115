"""Does the top-ranked crushing programme teach what the design predicted? (issue 19, item 3)

    python benchmarks/design_check_weibull.py [--truths 10] [--draws 500]

For each of ``--truths`` synthetic silica sands (m ~ LogNormal(ln 4.2, 0.3), sigma0 ~
LogNormal(ln 18.5, 0.2) MPa at d0 = 1.5 mm):

1. 30 particles of 1.4-1.7 mm crushed up to 50 N (the programme of
   ``models/weibull_silica_sand.toml``) are simulated and calibrated (NUTS, 4 chains);
2. ``bayesgran.design`` ranks the 10 candidates of ``models/design_weibull.toml`` from
   that posterior, by Laplace EIG about ln sigma_n(10 mm), the characteristic strength of
   10 mm particles;
3. the top- and the bottom-ranked candidate are each run on the truth (simulated) and
   the 30 + n particles calibrated again.

The realised contraction of a candidate is ``ln(sd_before / sd_after)`` of ln
sigma_n(10 mm) over the posterior draws; for a Gaussian posterior its expectation is
the EIG. Writes ``reports/bench/design_check_weibull.json`` with, per truth, the
predicted EIG of both candidates and their realised contraction, and the means over
the truths with their standard errors, and its report
``reports/bench/design_check_weibull/report.html``.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

import numpy as np

from bayesgran.design.check import contraction_summary

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "reports" / "bench"
D0, TARGET_MM = 1.5, 10.0


def _log_strength(idata):
    post = idata.posterior
    m, sigma0 = post["m"].values.ravel(), post["sigma0"].values.ravel()
    return np.log(sigma0) - 3.0 / m * math.log(TARGET_MM / D0)


def _combine(a, b):
    from bayesgran.io.crushing import crushing_tests

    return crushing_tests(np.concatenate([a.size_mm, b.size_mm]),
                          np.concatenate([a.force_N, b.force_N]),
                          np.concatenate([a.broken, b.broken]))


def main(argv=None):
    from bayesgran.design.crushing import CrushingDesign
    from bayesgran.design.plan import Belief, rank_candidates, read_candidates
    from bayesgran.inference.sampler import SamplerSettings
    from bayesgran.inference.strength import StrengthSpec, calibrate_weibull, simulate_crushing
    from bayesgran.report.design import build_check_report
    from bayesgran.study.replicate import quiet_sampling

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--truths", type=int, default=10)
    parser.add_argument("--draws", type=int, default=500)
    args = parser.parse_args(argv)
    adapter = CrushingDesign(None, None)
    design = read_candidates(ROOT / "models" / "design_weibull.toml", adapter)
    by_name = {c.name: c for c in design.candidates}
    spec = StrengthSpec(d0_mm=D0)
    sampler = SamplerSettings(draws=args.draws, tune=args.draws, chains=4, cores=2,
                              random_seed=1, progressbar=False)
    rng = np.random.default_rng(2026)
    rows, start = [], time.perf_counter()
    for k in range(args.truths):
        m, sigma0 = rng.lognormal(math.log(4.2), 0.3), rng.lognormal(math.log(18.5), 0.2)
        base = simulate_crushing(30, rng.uniform(1.4, 1.7, 30), m, sigma0, D0,
                                 censor_force_N=50.0, random_seed=rng)
        with quiet_sampling():
            before = calibrate_weibull(base, spec, sampler)
        post = before.posterior
        draws = np.column_stack([np.log(post["m"].values.ravel()),
                                 np.log(post["sigma0"].values.ravel())])
        pick = np.random.default_rng(k).choice(len(draws), design.draws, replace=False)
        table = rank_candidates(design, adapter, Belief(draws[pick], {"d0_mm": D0}))
        ranked = sorted(table["candidates"], key=lambda r: r["rank"])
        row = {"truth": {"m": m, "sigma0": sigma0}, "sd_before": float(_log_strength(
            before).std())}
        for label, cand_row in (("top", ranked[0]), ("bottom", ranked[-1])):
            cand = by_name[cand_row["name"]]
            extra = simulate_crushing(cand.n, cand.size_mm, m, sigma0, D0,
                                      censor_force_N=cand.force_limit_N, random_seed=rng,
                                      allow_few_broken=True)
            with quiet_sampling():
                after = calibrate_weibull(_combine(base, extra), spec, sampler)
            sd_after = float(_log_strength(after).std())
            row[label] = {"candidate": cand.name, "predicted_eig": cand_row["eig"],
                          "predicted_eig_se": cand_row["eig_se"], "sd_after": sd_after,
                          "realised": math.log(row["sd_before"] / sd_after),
                          "divergences": int(after.sample_stats["diverging"].sum())}
        rows.append(row)
        print(k, json.dumps(row), flush=True)
    summary = contraction_summary(rows)
    result = {"seconds": round(time.perf_counter() - start, 1), "target":
              f"ln sigma_n({TARGET_MM:g} mm)", "summary": summary, "truths": rows}
    OUT.mkdir(parents=True, exist_ok=True)
    out = OUT / "design_check_weibull.json"
    out.write_text(json.dumps(result, indent=2) + "\n")
    build_check_report(out, OUT / "design_check_weibull")
    print(json.dumps(summary, indent=2))


if __name__ == "__main__":
    main()
