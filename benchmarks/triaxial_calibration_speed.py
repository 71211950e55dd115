"""Calibration speed of the shipped rockfill scene, by method, measured in one run (issue 17).

    python benchmarks/triaxial_calibration_speed.py [--methods pymc laplace ...]
        [--draws 600 --tune 600] [--caches cold warm]

The scene ``models/rockfill_triaxial.toml`` (8 triaxial tests + 1 isotropic test, 9
free parameters, table 8.1 truth) is calibrated by each method in a fresh process of
its own, one after the other, with 4 chains, the scene's seed and target_accept:

- ``pymc``: PyMC NUTS from the Laplace start (2 chain processes; ``method = "nuts"``);
- ``numpyro_sequential``: numpyro NUTS, chains one after the other;
- ``numpyro_vectorized``: numpyro NUTS, the 4 chains in one vmapped JAX call;
- ``laplace``: the Laplace approximation corrected by PSIS
  (:func:`bayesgran.inference.laplace.laplace_psis`; NUTS where Pareto k > 0.7).

Each method runs twice, first with an empty JAX compilation cache ("cold"), then with
the cache that run filled ("warm"): the difference is the compilation the cache saves.
Per run: wall time of building the model and sampling (compilation included), the
Laplace start's share,
simulations (each a forward programme, with its Jacobian where a gradient was taken),
largest R-hat, smallest bulk and tail ESS and those per second of wall time,
divergences (NUTS), Pareto k and importance-sampling ESS (Laplace: ``1 / sum w^2``, the
honest count; the ESS of its resampled draws, which repeat proposals, is higher), and how
many of the 9 parameters' 90 % intervals (5-95 % quantiles) hold the truth.

Output: ``reports/bench/triaxial_calibration_speed.json`` and ``.md``.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _benchutil import OUT_DIR, REPO, run_info, write_json, write_text  # noqa: E402

SCENE = REPO / "models" / "rockfill_triaxial.toml"
METHODS = {
    "pymc": {"method": "nuts", "nuts_sampler": "pymc"},
    "numpyro_sequential": {"method": "nuts", "nuts_sampler": "numpyro",
                           "chain_method": "sequential"},
    "numpyro_vectorized": {"method": "nuts", "nuts_sampler": "numpyro",
                           "chain_method": "vectorized"},
    "laplace": {"method": "laplace", "nuts_sampler": "pymc"},
}


def one(name: str, draws: int, tune: int) -> dict:
    """Calibrate the scene by method ``name`` in this process; the measurements."""
    import numpy as np

    from bayesgran._arviz import az
    from bayesgran.inference.sampler import SamplerSettings
    from bayesgran.inference.triaxial import (build_triaxial_model, programme,
                                              sample_triaxial, triaxial_start)
    from bayesgran.io.truth import read_truth
    from bayesgran.kinds import load_data
    from bayesgran.kinds.triaxial import triaxial_spec
    from bayesgran.scene import load_scene

    config = METHODS[name]
    start = time.perf_counter()
    scene = load_scene(SCENE)
    spec = triaxial_spec(scene)
    prog = programme(*load_data(scene))
    truth = read_truth(scene.kind_spec["truth_path"], scene.kind_spec["truth_material"])
    s = scene.sampler
    sampler = SamplerSettings(draws=draws, tune=tune, chains=4, cores=2,
                              target_accept=s.target_accept, random_seed=s.random_seed,
                              progressbar=False, method=config["method"])
    model = build_triaxial_model(prog, spec)
    idata = sample_triaxial(model, sampler, config["nuts_sampler"],
                            triaxial_start(prog, spec),
                            chain_method=config.get("chain_method", "sequential"))
    wall = time.perf_counter() - start
    free = list(spec.free_in_order)
    summary = az.summary(idata, var_names=free)
    attrs = idata.sample_stats.attrs
    post = idata.posterior
    covered = [n for n in free if float(post[n].quantile(0.05)) <= truth[n]
               <= float(post[n].quantile(0.95))]
    stats = idata.sample_stats
    return {
        "method": name, "ran": str(attrs.get("method")), "draws": draws, "tune": tune,
        "chains": 4, "wall_seconds": round(wall, 1),
        "start_seconds": float(attrs.get("start_seconds", np.nan)),
        "simulations": int(attrs.get("simulations_total", -1)),
        "leapfrog_steps_of_kept_draws": (int(stats["n_steps"].sum()) if "n_steps" in stats
                                         else None),
        "r_hat_max": float(summary["r_hat"].max()),
        "ess_bulk_min": float(summary["ess_bulk"].min()),
        "ess_tail_min": float(summary["ess_tail"].min()),
        "ess_bulk_per_second": float(summary["ess_bulk"].min()) / wall,
        "ess_tail_per_second": float(summary["ess_tail"].min()) / wall,
        "divergences": int(stats["diverging"].sum()) if "diverging" in stats else None,
        "pareto_k": attrs.get("pareto_k"), "importance_ess": attrs.get("importance_ess"),
        "covered_90": len(covered), "parameters": len(free),
        "missed": [n for n in free if n not in covered],
    }


def _run(name, draws, tune, cache: Path) -> dict:
    env = dict(os.environ, BAYESGRAN_JAX_CACHE=str(cache))
    out = subprocess.run([sys.executable, __file__, "--one", name, "--draws", str(draws),
                          "--tune", str(tune)], env=env, capture_output=True, text=True,
                         check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def _table(rows) -> str:
    cols = ["method", "cache", "ran", "wall s", "start s", "simulations", "R-hat max",
            "ESS bulk / tail min", "ESS bulk per s", "divergences", "Pareto k",
            "importance ESS", "90 % covered"]
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for r in rows:
        k = "" if r["pareto_k"] is None else f"{r['pareto_k']:.2f}"
        is_ess = "" if r["importance_ess"] is None else f"{r['importance_ess']:.0f}"
        cells = [r["method"], r["cache"], r["ran"], f"{r['wall_seconds']:.0f}",
                 f"{r['start_seconds']:.0f}", str(r["simulations"]),
                 f"{r['r_hat_max']:.3f}", f"{r['ess_bulk_min']:.0f} / {r['ess_tail_min']:.0f}",
                 f"{r['ess_bulk_per_second']:.2f}", str(r["divergences"]), k, is_ess,
                 f"{r['covered_90']}/{r['parameters']}"]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--methods", nargs="+", default=list(METHODS), choices=list(METHODS))
    ap.add_argument("--draws", type=int, default=600)
    ap.add_argument("--tune", type=int, default=600)
    ap.add_argument("--caches", nargs="+", default=["cold", "warm"], choices=["cold", "warm"],
                    help="which runs of each method: with an empty cache, with a filled one")
    ap.add_argument("--one", choices=list(METHODS), help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.one:
        print(json.dumps(one(args.one, args.draws, args.tune)))
        return
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for name in args.methods:
            cache = Path(tmp) / name
            for label in ("cold", "warm"):      # an empty cache, then the one it filled
                if label not in args.caches:
                    if label == "cold":         # fill the cache for the warm run
                        _run(name, 20, 20, cache)
                    continue
                row = _run(name, args.draws, args.tune, cache)
                rows.append({**row, "cache": label})
                print(json.dumps(rows[-1]), flush=True)
    result = {"run": run_info(argv), "scene": str(SCENE.relative_to(REPO)), "rows": rows}
    write_json(OUT_DIR / "triaxial_calibration_speed.json", result)
    write_text(OUT_DIR / "triaxial_calibration_speed.md",
               "# Rockfill scene: calibration speed by method\n\n" + _table(rows) + "\n")


if __name__ == "__main__":
    main()
