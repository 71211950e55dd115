"""GrainLearning's iterative Bayesian filter on the synthetic rockfill programme.

    /work/venv-gl/bin/python benchmarks/grainlearning/run_gl.py [FOLDER ...]
        [--triaxial CSV --isotropic CSV --truth CSV --name NAME] [--variant NAME] [--out DIR]
        [--box-scene TOML]

Each FOLDER holds a replicate (``changhe_rockfill_triaxial.csv``,
``changhe_rockfill_isotropic.csv``, ``triaxial_truth.csv``: ``data/`` itself, or a folder
of ``make_replicates.py``); default: every ``reports/bench/grainlearning/data/rep*``.
``--triaxial/--isotropic/--truth`` name the files of one replicate directly (e.g. one of
the lead's recovery study).

What is calibrated: the 9 free parameters of ``models/rockfill_triaxial.toml`` (G0, lam, M,
N, e_cs_ref, m, d0, n, H0; mu, a, b fixed at the scene's values) on the same observations
as bayesgran (the 8 triaxial curves q and eps_v / u and the isotropic e-p points), the
data layout and the likelihood as described in ``rockfill.py``. GrainLearning's box: the
central 99 % interval of each parameter's bayesgran prior (the scene's N prior, the rest
``CONSTITUTIVE_PRIORS``), sampled in ln(theta) (all 9 are positive; the priors are
log-normal or nearly so, and the box spans up to 2 decades: in theta itself the filter
settled on a wrong mode, variant ``tutorial_linear``). ``--box-scene`` takes the priors
(and the fixed parameters and tolerances) from another scene, e.g. the recovery study's
``models/recover_rockfill_triaxial.toml``.

Settings (``SETTINGS``; GrainLearning's documentation and tutorials): ``num_samples`` =
int(10 d ln d) = 197 per iteration for d = 9 (the docs recommend 5-10 d ln d); stop when
its normalised variance ``sigma`` < ``sigma_tol`` = 0.01 (its convergence criterion, the
tutorials' value), at most 40 iterations (the tutorials' 8-10 stop it before the
criterion here: variant ``tutorial_log``); SMC with ``ess_target`` 0.3 (sigma re-tuned
every iteration to reach it) and ``scale_cov_with_max``; resampling from a variational
Gaussian mixture of at most 10 components (the NorSand triaxial tutorial), ``tied``
covariance, no slice sampling; the first iteration a Halton sequence over the box; the
mixture's ``random_state`` ``--seed`` (2020). ``--variant`` picks one of ``VARIANTS``.

Reported per replicate (``reports/bench/grainlearning/VARIANT/NAME.json``, or
``--out``/``NAME.json``; NAME the folder's name): model
evaluations (one = one forward run of the whole programme; failed ones counted too),
wall time of ``BayesianCalibration.run`` after JAX compilation (the compilation, with
one batch run, reported separately) and the part of it spent in the model, the
iterations and sigma per iteration, and from the final weighted ensemble (the last
evaluated sample set with GrainLearning's weights): weighted mean, 5 % and 95 % weighted
quantiles, ESS (1 / sum w^2), whether the 90 % interval covers the truth, and the most
probable set. A run that GrainLearning itself stops with an exception is written with
``status`` "failed", its error and the evaluations it made (``compare.py`` lists it and
leaves the replicate out of the paired tables). Run it on one core (README.md).
"""

from __future__ import annotations

import argparse
import contextlib
import importlib.metadata
import io
import json
import math
import sys
import time
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import rockfill  # noqa: E402

OUT_DIR = rockfill.REPO / "reports" / "bench" / "grainlearning"
N_FREE = 9
SETTINGS = {
    "space": "log",
    "num_samples": int(10 * N_FREE * math.log(N_FREE)),
    "num_iter": 40,
    "sigma_tol": 0.01,
    "ess_target": 0.3,
    "scale_cov_with_max": True,
    "max_num_components": 10,
    "covariance_type": "tied",
    "n_init": 1,
    "slice_sampling": False,
    "initial_sampling": "halton",
    "bounds": "central 99 % of the bayesgran priors",
}
"""The main settings (module docstring)."""
VARIANTS = {
    "main": {},
    "tutorial_linear": {"space": "linear", "num_iter": 10},
    "tutorial_log": {"num_iter": 10},
    "samples500": {"num_samples": 500},
}
"""Settings that differ from ``SETTINGS``, per variant (README.md: sensitivity)."""
LEVEL = 0.90
VERSIONS = {name: importlib.metadata.version(name)
            for name in ("grainlearning", "numpy", "scipy", "scikit-learn", "jax", "bayesgran")}


def weighted_quantiles(x: np.ndarray, w: np.ndarray, qs) -> np.ndarray:
    """Quantiles of the weighted sample ``x`` (weights ``w``): the weighted empirical CDF
    at the sorted points is cumsum(w) - w / 2, interpolated linearly."""
    order = np.argsort(x)
    x, w = x[order], w[order] / np.sum(w)
    cdf = np.cumsum(w) - 0.5 * w
    return np.interp(qs, cdf, x)


def ensemble_summary(theta: np.ndarray, w: np.ndarray, names, truth) -> dict:
    """Weighted mean, 90 % interval and coverage per parameter of a weighted ensemble."""
    tail = (1.0 - LEVEL) / 2.0
    out = {}
    for j, name in enumerate(names):
        lo, hi = weighted_quantiles(theta[:, j], w, [tail, 1.0 - tail])
        out[name] = {"truth": truth[name], "mean": float(w @ theta[:, j]),
                     "q05": float(lo), "q95": float(hi),
                     "covered": bool(lo <= truth[name] <= hi)}
    return out


def make_calibration(rep, forward, settings: dict, seed: int, counts: dict):
    """GrainLearning's ``BayesianCalibration`` of one replicate."""
    from grainlearning import BayesianCalibration

    lo, hi = rockfill.prior_bounds(rep.spec)
    to_theta = np.exp if settings["space"] == "log" else (lambda z: z)
    if settings["space"] == "log":
        lo, hi = np.log(lo), np.log(hi)

    def callback(calib):
        start = time.perf_counter()
        rows, failed = forward(to_theta(calib.system.param_data))
        sim = rep.scaled(rows, failed)
        counts["sim_seconds"] += time.perf_counter() - start
        counts["evaluations"] += len(sim)
        counts["failures"] += int(np.sum(failed))
        calib.system.set_sim_data(sim)

    s = settings
    calib = BayesianCalibration.from_dict({
        "num_iter": s["num_iter"], "callback": callback, "save_fig": -1,
        "system": {
            "param_names": list(rep.spec.free_in_order), "param_min": list(lo),
            "param_max": list(hi), "num_samples": s["num_samples"], "obs_data": rep.obs,
            "obs_names": rep.obs_names, "ctrl_name": "axial strain (e rows: point index)",
            "ctrl_data": rep.prog.e1[0], "sim_name": rep.name, "sigma_tol": s["sigma_tol"]},
        "inference": {
            "Bayes_filter": {"ess_target": s["ess_target"],
                             "scale_cov_with_max": s["scale_cov_with_max"]},
            "sampling": {"max_num_components": s["max_num_components"],
                         "covariance_type": s["covariance_type"], "n_init": s["n_init"],
                         "random_state": seed, "slice_sampling": s["slice_sampling"]},
            "initial_sampling": s["initial_sampling"]},
    })
    return calib, to_theta


def calibrate(rep, forward, settings: dict, seed: int) -> dict:
    """Run GrainLearning on one replicate; the JSON-able record of the run."""
    counts = {"evaluations": 0, "failures": 0, "sim_seconds": 0.0}
    calib, to_theta = make_calibration(rep, forward, settings, seed, counts)
    log = io.StringIO()
    start = time.perf_counter()
    error = None
    with contextlib.redirect_stdout(log), warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            calib.run()
        except Exception as exc:  # noqa: BLE001 - GrainLearning's own failure, recorded
            error = f"{type(exc).__name__}: {exc}"
    wall = time.perf_counter() - start
    record = {
        "method": "grainlearning", "status": "ok" if error is None else "failed",
        "replicate": rep.name, "fingerprint": rep.fingerprint(),
        "data": [str(p) for p in rep.paths], "seed": seed, "settings": settings,
        "evaluations": counts["evaluations"], "failed_evaluations": counts["failures"],
        "iterations": len(calib.inference.sigma_list),
        "wall_seconds": wall, "model_seconds": counts["sim_seconds"],
        "warnings": sorted({f"{w.category.__name__}: {str(w.message)[:80]}" for w in caught}),
        "n_warnings": len(caught), "log_tail": log.getvalue().strip().splitlines()[-6:]}
    if error is not None:
        return {**record, "error": error}
    w = np.asarray(calib.inference.posterior, dtype=float)
    theta = to_theta(np.asarray(calib.system.param_data, dtype=float))
    names = list(rep.spec.free_in_order)
    sigmas = [float(np.ravel(v)[0]) for v in calib.inference.sigma_list]
    return {
        **record,
        "stopped_by": "sigma_tol" if sigmas[-1] < settings["sigma_tol"] else "num_iter",
        "sigma_per_iteration": sigmas, "relative_sd_final": math.sqrt(sigmas[-1]),
        "ess_final": float(1.0 / np.sum(w ** 2)), "ensemble_size": int(w.size),
        "parameters": ensemble_summary(theta, w, names, rep.truth),
        "most_probable": dict(zip(names, theta[int(np.argmax(w))].tolist())),
    }


def replicates(args) -> list:
    """The replicates named on the command line, loaded."""
    if args.triaxial:
        return [rockfill.load_replicate(args.name, args.triaxial, args.isotropic, args.truth,
                                        args.box_scene)]
    folders = args.folders or sorted((OUT_DIR / "data").glob("rep*"))
    return [rockfill.load_replicate(Path(f).name, *rockfill.replicate_paths(f), args.box_scene)
            for f in folders]


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("folders", nargs="*", help="replicate folders (default: all rep*)")
    parser.add_argument("--triaxial", help="triaxial CSV of one replicate")
    parser.add_argument("--isotropic", help="isotropic CSV (with --triaxial)")
    parser.add_argument("--truth", help="truth CSV (with --triaxial)")
    parser.add_argument("--name", default="replicate", help="its name (with --triaxial)")
    parser.add_argument("--variant", choices=VARIANTS, default="main",
                        help="settings (default main)")
    parser.add_argument("--seed", type=int, default=2020, help="the mixture's random_state")
    parser.add_argument("--out", help="folder of the JSONs (default "
                        "reports/bench/grainlearning/VARIANT)")
    parser.add_argument("--box-scene", default=str(rockfill.SCENE),
                        help="scene whose priors give the box (default "
                             "models/rockfill_triaxial.toml)")
    args = parser.parse_args(argv)
    settings = {**SETTINGS, **VARIANTS[args.variant],
                "bounds": f"central 99 % of the bayesgran priors of {Path(args.box_scene).name}"}
    out_dir = Path(args.out) if args.out else OUT_DIR / args.variant
    reps = replicates(args)
    start = time.perf_counter()
    forward = rockfill.make_forward(reps[0], settings["num_samples"])
    lo, hi = rockfill.prior_bounds(reps[0].spec)
    forward(np.repeat(((lo + hi) / 2)[None], settings["num_samples"], axis=0))
    compile_seconds = time.perf_counter() - start
    out_dir.mkdir(parents=True, exist_ok=True)
    for i, rep in enumerate(reps):
        if i and not _same_design(rep, reps[0]):
            raise SystemExit(f"{rep.name}: another test programme than {reps[0].name}; run "
                             "it separately (the model is compiled for one programme)")
        record = calibrate(rep, forward, settings, args.seed)
        record.update(variant=args.variant, compile_seconds=compile_seconds, versions=VERSIONS,
                      bayesgran_source=str(Path(rockfill.bayesgran_file()).parent))
        path = out_dir / f"{rep.name}.json"
        path.write_text(json.dumps(record, indent=2) + "\n")
        if record["status"] == "failed":
            print(f"{rep.name}: GrainLearning failed after {record['evaluations']} "
                  f"evaluations, {record['iterations']} iterations: {record['error']} -> "
                  f"{path}")
            continue
        cover = sum(p["covered"] for p in record["parameters"].values())
        print(f"{rep.name}: {record['evaluations']} evaluations, {record['iterations']} "
              f"iterations ({record['stopped_by']}), {record['wall_seconds']:.1f} s, "
              f"coverage {cover}/{N_FREE}, ESS {record['ess_final']:.0f} -> "
              f"{path}")


def _same_design(a, b) -> bool:
    pa, pb = a.prog, b.prog
    return all(np.array_equal(getattr(pa, k), getattr(pb, k))
               for k in ("p0", "e_init", "drained", "e1", "mask", "iso_p", "iso_mask",
                         "iso_e_init"))


if __name__ == "__main__":
    main()
