"""Recovery studies of the evolution-law calibrations (issue 3).

1. Exponential law T3.11 (Bard 1993 fit, thesis fig. 3.9a, s in MPa):
   lambda_p = 0.1712 + 1.7561 exp(-0.1088 s), kappa_p = 0.6928 + 0.2925 exp(-0.1913 s).
   ``--series`` replicate 7-stress series (5-100 MPa, sieves 0.063-1.7 mm, dmax 2 mm)
   are simulated with Dirichlet-multinomial noise (concentration 2000, resolution
   0.001); each replicate is a group with its own law parameters (per_group), so one
   PyMC model per batch calibrates ``--batch`` replicates at once.
2. Energy laws T6.8/T6.9 (table 6.5/6.6, carbonate sand, 1D compression, three
   gradings, W = 30-3000 kPa), the series of data/make_synthetic.py: ``--energy``
   replicates, each calibrated like models/energy_carbonate_sand.toml.

Reported: coverage of the 90 % interval of every law parameter (binomial SE), the
coverage of lambda_p at an unobserved 30 MPa, divergences, max r_hat, wall time.
Writes reports/bench/recovery_evolution.json.

    python benchmarks/recovery_evolution.py [--quick]
"""

from __future__ import annotations

import argparse
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from _benchutil import (OUT_DIR, Clock, coverage_summary, diagnostics, quiet_pymc,  # noqa: E402
                        run_info, write_json)

from bayesgran.evolution.laws import LAWS, lambda_initial_uniform  # noqa: E402
from bayesgran.inference.sampler import SamplerSettings  # noqa: E402
from bayesgran.inference.evolution import EvolutionSpec, LawSpec, calibrate_series  # noqa: E402
from bayesgran.inference.recovery import replicate_series, simulate_curves  # noqa: E402

BARD = {"lambda_p": {"a": 0.1712, "b": 1.7561, "r": 0.1088},
        "kappa_p": {"a": 0.6928, "b": 0.2925, "r": 0.1913}}
BARD_MPA = np.array([5.0, 7.5, 10.0, 20.0, 40.0, 57.0, 100.0])
BARD_SIEVES = [0.063, 0.075, 0.15, 0.212, 0.3, 0.425, 0.6, 0.85, 1.18, 1.7]
ENERGY = {"0.3-0.425": (0.16, 258.0), "0.425-0.6": (0.18, 198.0), "0.6-1.18": (0.24, 423.0)}
KAPPA_W = {"a": 1.13, "b": 0.29, "w_ref": 293.0}
WORK = [30.0, 100.0, 300.0, 1000.0, 3000.0]
SIEVES = [0.063, 0.075, 0.106, 0.15, 0.212, 0.3, 0.425, 0.6, 0.85]


def covered(post, name, truth, dims=("chain", "draw")):
    q = post[name].quantile([0.05, 0.95], dim=dims).values
    return (q[0] <= truth) & (truth <= q[1])


def exponential_batch(n_rep, seed, sampler):
    law = LAWS["exponential"]
    lam, kap = law(BARD_MPA, BARD["lambda_p"]), law(BARD_MPA, BARD["kappa_p"])
    curves = replicate_series([{"lambda_p": l, "kappa_p": k} for l, k in zip(lam, kap)],
                              1000 * BARD_MPA, "stress_kPa", BARD_SIEVES, 2.0, n_rep,
                              random_seed=seed)
    evo = EvolutionSpec("stress_kPa", {t: LawSpec("exponential", per_group=True) for t in BARD},
                        scale=1e-3, units="MPa", group="replicate", predict_at=(30.0,))
    with Clock() as ck:
        idata = calibrate_series(curves, evo, sampler=sampler)
    post = idata.posterior
    cov = {f"{t}_{p}": covered(post, f"{t}_{p}", v).tolist()
           for t, ps in BARD.items() for p, v in ps.items()}
    cov["lambda_p at 30 MPa (unobserved)"] = covered(
        post["lambda_p_law"].sel(load=30.0).to_dataset(name="x"), "x",
        law(np.array(30.0), BARD["lambda_p"])).tolist()
    names = [f"{t}_{p}" for t, ps in BARD.items() for p in ps]
    return cov, {"wall_s": ck.wall, **diagnostics(idata, names)}


def energy_replicate(rep, seed, sampler):
    curves = []
    for grading, (alpha_w, w_vr) in ENERGY.items():
        dmin, dmax = map(float, grading.split("-"))
        li = float(lambda_initial_uniform(dmax / dmin))
        for w in WORK:
            lam = LAWS["hyperbolic_work"](np.array(w), {"lambda_initial": li,
                                                        "lambda_ultimate": li - 1 / alpha_w,
                                                        "w_vr": w_vr})
            kap = LAWS["power_work"](np.array(w), KAPPA_W)
            curves += simulate_curves(
                "tong", [{"lambda_p": float(lam), "kappa_p": float(kap)}],
                [s for s in SIEVES if s < dmax], dmax, 2000.0, 1e-3, seed + len(curves),
                [f"{grading}_W{w:g}"], [{"initial_psd_mm": grading, "rd": dmax / dmin,
                                         "input_work_kPa": w}])
    evo = EvolutionSpec("input_work_kPa", {
        "lambda_p": LawSpec("hyperbolic_work", per_group=True, lambda_initial_from_rd=True),
        "kappa_p": LawSpec("power_work", fixed={"w_ref": 293.0})},
        units="kPa", group="initial_psd_mm")
    with Clock() as ck:
        idata = calibrate_series(curves, evo, sampler=sampler)
    post = idata.posterior
    cov = {"kappa_p_a": [bool(covered(post, "kappa_p_a", KAPPA_W["a"]))],
           "kappa_p_b": [bool(covered(post, "kappa_p_b", KAPPA_W["b"]))]}
    for g, (alpha_w, w_vr) in ENERGY.items():
        dmin, dmax = map(float, g.split("-"))
        lu = float(lambda_initial_uniform(dmax / dmin)) - 1 / alpha_w
        sub = post.sel(group=g)
        cov.setdefault("lambda_p_w_vr", []).append(bool(covered(sub, "lambda_p_w_vr", w_vr)))
        cov.setdefault("lambda_p_lambda_ultimate", []).append(
            bool(covered(sub, "lambda_p_lambda_ultimate", lu)))
    names = ["kappa_p_a", "kappa_p_b", "lambda_p_w_vr", "lambda_p_ultimate_ratio"]
    return cov, {"wall_s": ck.wall, **diagnostics(idata, names)}


def summarise(per_batch):
    merged = {}
    for cov, _ in per_batch:
        for k, v in cov.items():
            merged.setdefault(k, []).extend(np.atleast_1d(v).tolist())
    return coverage_summary(merged)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--series", type=int, default=40)
    parser.add_argument("--batch", type=int, default=10)
    parser.add_argument("--energy", type=int, default=10)
    parser.add_argument("--quick", action="store_true", help="2 series, 1 energy replicate")
    args = parser.parse_args()
    quiet_pymc()
    if args.quick:
        args.series, args.batch, args.energy = 2, 2, 1
    sampler = SamplerSettings(draws=1000, tune=1000, chains=4, cores=2, target_accept=0.95,
                              progressbar=False)
    exp_batches = [exponential_batch(args.batch, 1000 * b, sampler)
                   for b in range(args.series // args.batch)]
    energy = [energy_replicate(r, 5000 + 100 * r, sampler) for r in range(args.energy)]
    result = {"run": run_info(), "exponential_T3_11": {
        "coverage": summarise(exp_batches), "batches": [d for _, d in exp_batches]},
        "energy_T6_8_T6_9": {"coverage": summarise(energy), "fits": [d for _, d in energy]}}
    name = "recovery_evolution_quick.json" if args.quick else "recovery_evolution.json"
    write_json(OUT_DIR / name, result)
    for study in ("exponential_T3_11", "energy_T6_8_T6_9"):
        print(study)
        for k, v in result[study]["coverage"].items():
            print(f"  {k:34s} 90 % coverage {v['coverage_90']:.3f} +- {v['se']:.3f} (n={v['n']})")
        runs = result[study].get("batches") or result[study].get("fits")
        print(f"  divergences {sum(r['divergences'] for r in runs)}, max r_hat "
              f"{max(r['max_r_hat'] for r in runs):.4f}, wall {sum(r['wall_s'] for r in runs):.0f} s")
    print(f"wrote {OUT_DIR / name}")


if __name__ == "__main__":
    main()
