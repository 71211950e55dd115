"""Recovery studies of the issue-4 calibrations: Weibull strength from crushing tests,
the Bayesian breakage matrix, and the Markov-chain calibration from compressed PSDs.

- Weibull: ``--weibull`` data sets of 30 particles (silica sand, thesis 5.3.1:
  m = 4.2, sigma0 = 18.5 MPa at d0 = 1.5 mm, sizes 1.4-1.7 mm, machine limit 50 N),
  each calibrated on its own.
- Breakage matrix: ``--matrix`` sets of 3 replicate matrices drawn from Tm_mean of
  thesis ch. 4 with concentration 1500 (the thesis has three replicates).
- Markov chain: ``--markov`` replicate series of data/make_markov.py's design (silica
  sand, 7 stresses 1.7-92 MPa) and of the carbonate sand of thesis 5.3.2 (0.6-1.18 mm,
  2-32 MPa), each calibrated like models/markov_silica_sand.toml (k_c = 0.0015,
  a = 0.5, b = 1.2 chosen). The glass beads (thesis 5.3.3, 34.5-689 MPa) with
  ``--only-markov glass_beads``, e0 = 0.65 chosen (the thesis gives none).

Reported: coverage of the 90 % intervals of every parameter (binomial SE),
divergences, max r_hat, wall time. Writes reports/bench/recovery_issue4.json.

    python benchmarks/recovery_strength_breakage.py [--quick]
"""

from __future__ import annotations

import argparse
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from _benchutil import (OUT_DIR, REPO, Clock, coverage_summary, diagnostics,  # noqa: E402
                        quiet_pymc, run_info, write_json)

from bayesgran.evolution.assembly import VALIDATION_SETTINGS  # noqa: E402
from bayesgran.io.matrix import read_breakage_matrices  # noqa: E402
from bayesgran.inference.sampler import SamplerSettings  # noqa: E402
from bayesgran.inference.markov import (MarkovSpec, _initial_fractions, calibrate_markov,  # noqa: E402
                                        simulate_compression)
from bayesgran.inference.matrix import calibrate_breakage_matrix, simulate_replicates  # noqa: E402
from bayesgran.inference.strength import StrengthSpec, calibrate_weibull, simulate_crushing  # noqa: E402

SAMPLER = SamplerSettings(draws=1000, tune=1000, chains=4, cores=2, progressbar=False)


def _covered(post, name, truth):
    q = post[name].quantile([0.05, 0.95], dim=("chain", "draw")).values
    return ((q[0] <= truth) & (truth <= q[1])).ravel().tolist()


def weibull(n_sets, seed):
    out = []
    for k in range(n_sets):
        rng = np.random.default_rng(seed + k)
        tests = simulate_crushing(30, rng.uniform(1.4, 1.7, 30), 4.2, 18.5, 1.5,
                                  censor_force_N=50.0, random_seed=rng)
        with Clock() as ck:
            idata = calibrate_weibull(tests, StrengthSpec(d0_mm=1.5), SAMPLER)
        post = idata.posterior
        out.append(({"m": _covered(post, "m", 4.2), "sigma0": _covered(post, "sigma0", 18.5)},
                    {"wall_s": ck.wall, **diagnostics(idata, ["m", "sigma0"])}))
    return out


def matrix(n_sets, seed):
    tm = read_breakage_matrices(REPO / "data" / "breakage_matrix_ch4.csv")["Tm_mean"]
    theta = tm.renormalised()
    out = []
    for k in range(n_sets):
        reps = simulate_replicates(theta.values, 1500.0, 3, theta.classes, seed + k)
        with Clock() as ck:
            idata = calibrate_breakage_matrix(reps, None, SAMPLER)
        post = idata.posterior
        rows = [f"theta_row{r}" for r in range(2, theta.n + 1) if f"theta_row{r}" in post]
        cov = []
        for r, name in zip(range(1, theta.n), rows):
            cov += _covered(post, name, theta.values[r, : r + 1])
        out.append(({"theta entries": cov,
                     "concentration": _covered(post, "concentration", 1500.0)},
                    {"wall_s": ck.wall, **diagnostics(idata, rows + ["concentration"])}))
    return out


MARKOV_SIEVES = {"silica_sand": [0.075, 0.15, 0.3, 0.425, 0.6, 0.85, 1.18, 1.4, 1.7],
                 "carbonate_sand": [0.063, 0.075, 0.15, 0.212, 0.3, 0.425, 0.6, 1.18],
                 "glass_beads": [0.075, 0.106, 0.15, 0.212, 0.3, 0.425, 0.6, 0.84]}
E0_CHOSEN = {"glass_beads": 0.65}  # the thesis gives no e0 for Hagerty's glass beads


def markov(n_sets, seed, material="silica_sand"):
    """Replicate compression series of a thesis 5.3 material (k_c, a, b chosen here)."""
    v = {**VALIDATION_SETTINGS[material], **({"e0": E0_CHOSEN[material]}
                                             if material in E0_CHOSEN else {})}
    truth = {**{k: v[k] for k in ("m", "sigma0", "d0", "xi", "e0", "d_min", "d_max")},
             "k_c": 0.0015, "a": 0.5, "b": 1.2}
    sizes = np.array(MARKOV_SIEVES[material])
    spec = MarkovSpec(d_min=v["d_min"], d_max=v["d_max"], d0=v["d0"], e0=v["e0"], xi=v["xi"],
                      k_c=0.0015)
    out = []
    for k in range(n_sets):
        curves = simulate_compression(sizes, np.array(v["sigma_v"]), truth,
                                      _initial_fractions(sizes, spec), 2000.0, 1e-3, seed + k)
        with Clock() as ck:
            idata = calibrate_markov(curves, spec, SAMPLER)
        post = idata.posterior
        out.append(({p: _covered(post, p, truth[p]) for p in ("m", "sigma0", "a", "b")},
                    {"wall_s": ck.wall, **diagnostics(idata, ["m", "sigma0", "a", "b"])}))
    return out


def summarise(runs):
    merged = {}
    for cov, _ in runs:
        for k, v in cov.items():
            merged.setdefault(k, []).extend(v)
    return {"coverage": coverage_summary(merged), "runs": [d for _, d in runs]}


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--weibull", type=int, default=40)
    parser.add_argument("--matrix", type=int, default=10)
    parser.add_argument("--markov", type=int, default=4, help="series per material")
    parser.add_argument("--quick", action="store_true", help="2, 1 and 1 data sets")
    parser.add_argument("--only-markov", help="run only the Markov study of this material")
    args = parser.parse_args()
    if args.only_markov:
        quiet_pymc()
        result = {"run": run_info(), f"markov_{args.only_markov}": summarise(
            markov(args.markov, 500, args.only_markov))}
        write_json(OUT_DIR / f"recovery_markov_{args.only_markov}.json", result)
        for k, v in result[f"markov_{args.only_markov}"]["coverage"].items():
            print(f"  {k:16s} 90 % coverage {v['coverage_90']:.3f} +- {v['se']:.3f} (n={v['n']})")
        return
    quiet_pymc()
    if args.quick:
        args.weibull, args.matrix, args.markov = 2, 1, 1
    result = {"run": run_info(), "weibull": summarise(weibull(args.weibull, 100)),
              "breakage_matrix": summarise(matrix(args.matrix, 200)),
              "markov": summarise(markov(args.markov, 300)),
              "markov_carbonate_sand": summarise(markov(args.markov, 400, "carbonate_sand"))}
    name = "recovery_issue4_quick.json" if args.quick else "recovery_issue4.json"
    write_json(OUT_DIR / name, result)
    for study in ("weibull", "breakage_matrix", "markov", "markov_carbonate_sand"):
        print(study)
        for k, v in result[study]["coverage"].items():
            print(f"  {k:16s} 90 % coverage {v['coverage_90']:.3f} +- {v['se']:.3f} (n={v['n']})")
        runs = result[study]["runs"]
        print(f"  divergences {sum(r['divergences'] for r in runs)}, max r_hat "
              f"{max(r['max_r_hat'] for r in runs):.4f}, wall {sum(r['wall_s'] for r in runs):.0f} s")
    print(f"wrote {OUT_DIR / name}")


if __name__ == "__main__":
    main()
