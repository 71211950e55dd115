"""A joint SBC check of a triaxial recovery study: where does the truth's posterior
density fall among the posterior draws'?

The rank of any function f(theta, y) of the truth among the same function of the
posterior draws is uniform when the posterior is right (Talts et al. 2018). With f the
log posterior density, the check is joint over all parameters: a low rank in most
replicates means the truths lie in the tails (posteriors too narrow or off), a high
rank that they sit at the mode too often (too wide). For each replicate a study's
aggregates use (``used`` in its study.nc: calibrated and converged) this script
simulates its data again from its seeds (a replicate is a pure function of the study
seed and its index; checked against the data in the file), builds the calibration's
model, and ranks log p(truth | y) among log p(draw | y) of the replicate's thinned SBC
draws (the model's log density in its sampled variables, N through e_lcl_ref and the
residual sds through sigma / sqrt(ell)).

Issue 13 used it on the Dobrany AR(1) studies (seed 17 and 18), whose e_cs_ref ranks
were 16 of 18 below the median. Output: reports/bench/triaxial_density_rank.json.
About 30 s per replicate. Usage: python benchmarks/triaxial_density_rank.py
reports/recover_recover_dobrany_ar1 reports/recover_dobrany_ar1_seed18
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
import xarray as xr
from scipy import stats

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _benchutil import OUT_DIR, run_info, write_json
from triaxial_score import _point, _sampled_values

from bayesgran.inference import triaxial as tx
from bayesgran.kinds import load_data
from bayesgran.scene import load_scene
from bayesgran.study.replicate import read_replicate, replicate_seeds
from bayesgran.study.triaxial import TriaxialAdapter


def _used(study: Path) -> list[Path]:
    """The replicate files a study's aggregates use (``used`` in its study.nc)."""
    with xr.open_dataset(study / "study.nc") as table:
        return [study / "replicates" / f"rep_{int(i):05d}.nc"
                for i in table["replicate"].values[table["used"].values.astype(bool)]]


def density_rank(adapter, path: Path) -> dict:
    """Rank of log p(truth | y) among the replicate's thinned draws, with both."""
    rep = read_replicate(path)
    names = list(rep["parameter"].values)
    truth = {p: float(rep["truth"].sel(parameter=p)) for p in names}
    data_seed = replicate_seeds(int(rep.attrs["base_seed"]), int(rep.attrs["replicate"]))[1]
    data = adapter.simulate(truth, np.random.default_rng(data_seed))
    with xr.open_dataset(path, group="data") as stored:
        if not np.array_equal(adapter.data_dataset(data)["q"].values, stored["q"].values,
                              equal_nan=True):
            raise SystemExit(f"{path}: its data are not reproduced from its seeds")
    prog = tx.programme(*data)
    model = tx.build_triaxial_model(prog, adapter.spec)
    p_ref = tx.lcl_reference(prog, adapter.spec)
    logp = model.compile_logp()

    def at(theta):
        return float(logp(_point(model, _sampled_values(model, adapter, theta, p_ref))))

    draws = rep["sbc_draws"]
    at_draws = np.array([at({p: float(draws.sel(parameter=p)[j]) for p in names})
                         for j in range(draws.sizes["sbc_draw"])])
    at_truth = at(truth)
    return {"file": str(path), "rank": int((at_draws < at_truth).sum()),
            "draws": int(at_draws.size), "logp_truth": at_truth,
            "logp_draws_median": float(np.median(at_draws))}


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("studies", nargs="+", help="recovery study folders of one scene")
    args = ap.parse_args(argv)
    manifest = json.loads((Path(args.studies[0]) / "manifest.json").read_text())
    scene = load_scene(manifest["scene_file"])
    adapter = TriaxialAdapter.from_scene(scene, load_data(scene))
    start, rows = time.perf_counter(), []
    for study in args.studies:
        for path in _used(Path(study)):
            rows.append(density_rank(adapter, path))
            print(f"{path}: rank {rows[-1]['rank']} of {rows[-1]['draws']}", flush=True)
    ranks = np.array([r["rank"] for r in rows])
    n_draws = rows[0]["draws"]
    # uniform on 0..L: the mean rank L/2, sd of the mean sqrt(((L+1)^2 - 1)/12 / n)
    se = np.sqrt(((n_draws + 1) ** 2 - 1) / 12 / ranks.size)
    ks = stats.kstest((ranks + 0.5) / (n_draws + 1), "uniform")
    summary = {"replicates": int(ranks.size), "mean_rank": float(ranks.mean()),
               "expected_mean_rank": n_draws / 2, "se_of_mean": float(se),
               "below_tenth": int((ranks < (n_draws + 1) / 10).sum()),
               "above_ninetieth": int((ranks >= 0.9 * (n_draws + 1)).sum()),
               "ks_pvalue": float(ks.pvalue)}
    print(f"{ranks.size} replicates in {time.perf_counter() - start:.0f} s: {summary}")
    write_json(OUT_DIR / "triaxial_density_rank.json",
               {"run": run_info(argv), "scene": manifest["scene_file"],
                "studies": args.studies, "summary": summary, "replicates": rows})


if __name__ == "__main__":
    main()
