"""PyMC NUTS against a JAX NUTS (numpyro) on the rockfill triaxial scene (issue 5).

Both samplers get the same model (models/rockfill_triaxial.toml: 8 tests, 9 free
parameters + 4 noise sds), the same Laplace start, the same draws/tune/chains and
seed. Reported per sampler: wall time of the whole calibration (compilation
included), simulations (logp+gradient evaluations) and failures, wall time per
simulation, max r_hat, min bulk and tail ESS, ESS per second, divergences, and the
90 % interval coverage of the table 8.1 truth. Run on a shared 2-core machine: the
numbers of one run are comparable with each other, not with another day's.

Output: reports/bench/triaxial_samplers.json.
Usage: python benchmarks/triaxial_samplers.py [--samplers pymc,numpyro] [--draws 600]
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _benchutil import OUT_DIR, REPO, run_info, write_json

from bayesgran._arviz import az
from bayesgran.constitutive import CHANGHE_ROCKFILL
from bayesgran.inference import triaxial as tx
from bayesgran.kinds import load_data
from bayesgran.kinds.triaxial import triaxial_spec
from bayesgran.scene import load_scene


def run(sampler_name: str, draws: int, tune: int, chains: int) -> dict:
    scene = load_scene(REPO / "models" / "rockfill_triaxial.toml")
    spec = triaxial_spec(scene)
    settings = dataclasses.replace(scene.sampler, draws=draws, tune=tune, chains=chains,
                                   progressbar=False)
    model = tx.build_triaxial_model(tx.programme(*load_data(scene)), spec)
    start = time.perf_counter()
    idata = tx.sample_triaxial(model, settings, sampler_name)
    wall = time.perf_counter() - start
    names = list(spec.free_in_order)
    summary = az.summary(idata, var_names=names, hdi_prob=0.9)
    post = idata.posterior
    covered = {}
    for n in names:
        lo, hi = np.quantile(post[n].values, [0.05, 0.95])
        covered[n] = bool(lo <= getattr(CHANGHE_ROCKFILL, n) <= hi)
    attrs = idata.sample_stats.attrs
    sims = int(attrs["simulations_total"])
    return {"sampler": sampler_name, "wall_s": wall, "draws": draws, "tune": tune,
            "chains": chains, "simulations": sims,
            "simulation_failures": int(attrs["simulation_failures_total"]),
            "wall_per_simulation_ms": 1e3 * wall / sims,
            "r_hat_max": float(summary["r_hat"].max()),
            "ess_bulk_min": float(summary["ess_bulk"].min()),
            "ess_tail_min": float(summary["ess_tail"].min()),
            "ess_bulk_min_per_s": float(summary["ess_bulk"].min()) / wall,
            "divergences": int(idata.sample_stats["diverging"].sum()),
            "sampling_s": float(attrs.get("sampling_time", float("nan"))),
            "leapfrog_steps_mean": float(idata.sample_stats["n_steps"].mean()),
            "map_logps": [float(v) for v in attrs["map_logps"]],
            "covered_90": covered, "n_covered": int(sum(covered.values())),
            "posterior_mean": {n: float(post[n].mean()) for n in names}}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--samplers", default="pymc,numpyro")
    ap.add_argument("--draws", type=int, default=600)
    ap.add_argument("--tune", type=int, default=600)
    ap.add_argument("--chains", type=int, default=4)
    args = ap.parse_args(argv)
    results = {"meta": run_info(argv), "runs": []}
    for name in args.samplers.split(","):
        res = run(name, args.draws, args.tune, args.chains)
        results["runs"].append(res)
        print(f"{name}: wall {res['wall_s']:.0f} s, {res['simulations']} simulations "
              f"({res['simulation_failures']} failed), {res['wall_per_simulation_ms']:.1f} ms "
              f"each, r_hat max {res['r_hat_max']:.3f}, ess_bulk min {res['ess_bulk_min']:.0f}, "
              f"divergences {res['divergences']}, truth covered {res['n_covered']}/"
              f"{len(res['covered_90'])}")
        write_json(OUT_DIR / "triaxial_samplers.json", results)
    print(f"wrote {OUT_DIR / 'triaxial_samplers.json'}")


if __name__ == "__main__":
    main()
