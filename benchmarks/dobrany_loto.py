"""Leave-one-test-out validation of the residual models on measured data (issue 13).

Scene ``models/dobrany_triaxial.toml`` (Dobrany sand: three drained triaxial tests at
50/100/200 kPa and one oedometer test). For each residual model (:data:`MODELS`:
``iid``, ``ar1``, and ``ar1_test``, AR(1) residuals under a scale factor per test and
channel, ``TriaxialSpec.test_effects``) and each triaxial test k:

1. calibrate on the other two tests and the oedometer test;
2. predict test k at its recorded axial strains (its e at the start of shear and p0 are
   the lab's; the parameters are the posterior draws);
3. coverage: the share of its measured points (q and eps_v) inside the 90 % posterior
   predictive band (model + residual), and what a calibrated band would give
   (:func:`bayesgran.inference.band_check.band_coverage`: the same share for each
   predictive replicate of the test, against the band of the other replicates; its mean
   and 5-95 % range, the share of them between 0.80 and 0.95, and ``p_low``, the share
   of replicates covered as poorly or worse:
   correlated residuals and a test effect make one test's share spread widely about 0.9);
4. exact LOTO elpd of test k: ``log mean_s p(y_k | theta_s)``, with ``p`` the joint density
   of all its points under the residual model (for ar1 the Ornstein-Uhlenbeck density,
   which is not a product of the pointwise terms of iid noise; with test effects the
   held-out test's own effect integrated out over its population, N(0, tau^2)).

Then both residual models are calibrated on everything, and the 90 % interval widths of
e_cs_ref, M and n are set side by side. The sampler settings are the scene's unless
``--draws/--tune/--chains`` are given (the held-out fits are a comparison of residual
models, run with the same settings for both).

Output: reports/bench/dobrany_loto_<model>.json (per residual model) and
dobrany_loto.md (the tables of both), and the posterior of every fit in
reports/bench/dobrany_loto/ (``<model>_without_<test>.nc``, ``<model>_all.nc``).
Usage: python benchmarks/dobrany_loto.py [--models iid,ar1,ar1_test] [--draws 300
--tune 300 --chains 2] [--skip-full | --full-only] [--table-only | --rescore]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

import numpy as np
from scipy.special import logsumexp

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _benchutil import OUT_DIR, REPO, run_info, write_json, write_text

from bayesgran.inference import triaxial as tx
from bayesgran.inference.band_check import band_coverage
from bayesgran.inference.store import write_netcdf
from bayesgran.kinds import load_data
from bayesgran.kinds.triaxial import triaxial_spec
from bayesgran.scene import load_scene

SCENE = REPO / "models" / "dobrany_triaxial.toml"
WIDTH_PARAMS = ("e_cs_ref", "M", "n")
MODELS = {"iid": ("iid", False), "ar1": ("ar1", False), "ar1_test": ("ar1", True)}
"""Residual model name -> (TriaxialSpec.residuals, TriaxialSpec.test_effects)."""


def fit(tests, iso, oed, spec, sampler):
    """Posterior (with pointwise log-likelihood) of the programme; wall seconds."""
    start = time.perf_counter()
    prog = tx.programme(tests, iso, oed)
    model = tx.build_triaxial_model(prog, spec)
    idata = tx.sample_triaxial(model, sampler, "pymc", tx.triaxial_start(prog, spec))
    idata.posterior.attrs.update(   # what bayesgran run records for the sampled space
        residuals=spec.residuals, test_effects=int(spec.test_effects),
        sampled_as=json.dumps(tx.sampled_as(model, tx.lcl_reference(prog, spec))))
    return idata, time.perf_counter() - start


def heldout_scores(idata, test, spec, n_draws: int) -> dict:
    """Coverage of the 90 % predictive band and exact elpd of one held-out test."""
    prog = tx.programme([test])
    pred = tx.predict_at_points(idata, prog, spec, n_draws=n_draws, seed=1)
    mask = prog.mask[0]
    out = {"points": int(mask.sum())}
    channels = (("q", prog.q[0]), ("second", prog.second[0]))
    reps, observed = [], []
    for channel, values in channels:
        reps.append(np.asarray(pred[f"{channel}_rep"]).reshape(-1, *prog.mask.shape)[:, 0, mask])
        observed.append(values[mask])
        model_curve = np.asarray(pred[channel]).reshape(-1, *prog.mask.shape)[:, 0, mask]
        mlo, mhi = np.quantile(model_curve, [0.05, 0.95], axis=0)
        out[f"model_band90_{channel}"] = float(((values[mask] >= mlo)
                                                 & (values[mask] <= mhi)).mean())
    both = band_coverage(np.concatenate(reps, axis=1), np.concatenate(observed))
    for (channel, _), inside in zip(channels, np.split(both["inside"], [mask.sum()])):
        out[f"coverage90_{channel}"] = float(inside.mean())
    out["coverage90"] = both["observed"]
    ref = both["reference"]
    out["coverage90_reference"] = {"mean": both["reference_mean"],
                                   "q05_q50_q95": both["reference_quantiles"],
                                   "p_low": both["p_low"],
                                   "share_in_80_95": float(np.mean((ref >= 0.8)
                                                                   & (ref <= 0.95)))}
    logdens = np.asarray(tx.test_log_density(idata, prog, spec, n_draws=n_draws))[:, 0]
    finite = np.isfinite(logdens)
    out["elpd"] = float(logsumexp(logdens[finite]) - np.log(finite.sum()))
    out["draws_failed"] = int((~finite).sum())
    return out


def widths(idata) -> dict:
    post = idata.posterior
    return {n: dict(zip(("q05", "q50", "q95"),
                        np.quantile(post[n].values, [0.05, 0.5, 0.95]).tolist()))
            for n in WIDTH_PARAMS}


def markdown(result: dict) -> str:
    lines = ["# Leave-one-test-out validation on Dobrany sand (measured)", "",
             f"Sampler: {result['sampler']}; predictive draws per held-out test: "
             f"{result['n_draws']}.", "",
             "| residuals | held-out test | points | 90 % band holds (q, eps_v, both) | "
             "a calibrated band holds: mean, 5-95 %, P(0.80-0.95) | p_low | "
             "model-curve band holds (q, eps_v) | elpd | fit s |",
             "|---|---|---|---|---|---|---|---|---|"]
    for model, folds in result["loto"].items():
        for name, r in folds.items():
            lines.append(
                f"| {model} | {name} | {r['points']} | {r['coverage90_q']:.2f}, "
                f"{r['coverage90_second']:.2f}, **{r['coverage90']:.2f}** | "
                f"{_reference(r)} | "
                f"{r['model_band90_q']:.2f}, {r['model_band90_second']:.2f} | "
                f"{r['elpd']:.1f} | {r['fit_seconds']:.0f} |")
    lines += ["", "| residuals | total LOTO elpd | mean 90 % coverage |", "|---|---|---|"]
    for model, folds in result["loto"].items():
        elpd = sum(r["elpd"] for r in folds.values())
        cov = np.mean([r["coverage90"] for r in folds.values()])
        lines.append(f"| {model} | {elpd:.1f} | {cov:.2f} |")
    if result.get("full"):
        lines += ["", "Full calibration (all tests), 90 % intervals:", "",
                  "| parameter | " + " | ".join(result["full"]) + " |",
                  "|---|" + "---|" * len(result["full"])]
        for n in WIDTH_PARAMS:
            cells = []
            for model, r in result["full"].items():
                w = r["widths"][n]
                cells.append(f"{w['q50']:.4g} [{w['q05']:.4g}, {w['q95']:.4g}] "
                             f"(width {w['q95'] - w['q05']:.3g})")
            lines.append(f"| {n} | " + " | ".join(cells) + " |")
        lines.append("| sampler, divergences, s | " + " | ".join(
            f"{r.get('sampler', result['sampler'])}, {r.get('divergences', '-')}, "
            f"{r['fit_seconds']:.0f}" for r in result["full"].values()) + " |")
    return "\n".join(lines) + "\n"


def _reference(r: dict) -> str:
    """The calibrated reference of a fold's coverage: mean, 5-95 % range | p_low."""
    ref = r.get("coverage90_reference")
    if ref is None:
        return "- | -"
    lo, _, hi = ref["q05_q50_q95"]
    return (f"{ref['mean']:.2f}, {lo:.2f}-{hi:.2f}, {ref['share_in_80_95']:.2f} | "
            f"{ref['p_low']:.2f}")


def _result_path(model: str) -> Path:
    return OUT_DIR / f"dobrany_loto_{model}.json"


def combined(models) -> dict:
    """The per-model result files of this benchmark merged (one table for all)."""
    import json

    merged = {"loto": {}, "full": {}}
    for model in models:
        path = _result_path(model)
        if not path.is_file():
            continue
        part = json.loads(path.read_text())
        merged["loto"].update(part["loto"])
        merged["full"].update(part["full"])
        merged.update({k: part[k] for k in ("sampler", "n_draws")})
    return merged


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--models", default=",".join(MODELS),
                    help="residual models to run (each writes dobrany_loto_<model>.json; "
                         "run two in two processes to use both cores between samplings)")
    ap.add_argument("--draws", type=int)
    ap.add_argument("--tune", type=int)
    ap.add_argument("--chains", type=int)
    ap.add_argument("--n-draws", type=int, default=200, help="predictive draws per test")
    ap.add_argument("--skip-full", action="store_true")
    ap.add_argument("--full-only", action="store_true",
                    help="run only the full fit; keep the model's held-out results")
    ap.add_argument("--table-only", action="store_true",
                    help="write dobrany_loto.md from the result files, run nothing")
    ap.add_argument("--rescore", action="store_true",
                    help="score the held-out tests again from the saved held-out posteriors "
                         "(no sampling)")
    args = ap.parse_args(argv)
    if not args.table_only:
        for model in args.models.split(","):
            (rescore if args.rescore else run_model)(model, args)
    table = markdown(combined(tuple(MODELS)))
    write_text(OUT_DIR / "dobrany_loto.md", table)
    print(table)


def _spec(scene, model: str):
    residuals, test_effects = MODELS[model]
    return dataclasses.replace(triaxial_spec(scene), residuals=residuals,
                               test_effects=test_effects)


def rescore(model: str, args) -> None:
    """The held-out scores of one residual model from its saved held-out posteriors."""
    import json

    from bayesgran._arviz import az

    scene = load_scene(SCENE)
    tests, _, _ = load_data(scene)
    result = json.loads(_result_path(model).read_text())
    for held in tests:
        idata = az.from_netcdf(OUT_DIR / "dobrany_loto" / f"{model}_without_{held.name}.nc")
        scores = heldout_scores(idata, held, _spec(scene, model), args.n_draws)
        scores["fit_seconds"] = result["loto"][model][held.name]["fit_seconds"]
        result["loto"][model][held.name] = scores
        print(model, held.name, scores, flush=True)
    result["n_draws"] = args.n_draws
    write_json(_result_path(model), result)


def run_model(model: str, args) -> None:
    """The held-out fits (and the full fit) of one residual model."""
    scene = load_scene(SCENE)
    tests, iso, oed = load_data(scene)
    changes = {k: getattr(args, k) for k in ("draws", "tune", "chains") if getattr(args, k)}
    sampler = dataclasses.replace(scene.sampler, progressbar=False, **changes)
    out_dir = OUT_DIR / "dobrany_loto"
    result = {"run": run_info(), "scene": str(SCENE.relative_to(REPO)),
              "sampler": f"{sampler.chains} chains x {sampler.draws} draws after "
                         f"{sampler.tune} tuning steps", "n_draws": args.n_draws,
              "loto": {model: {}}, "full": {}}
    spec = _spec(scene, model)
    if args.full_only and _result_path(model).is_file():
        import json

        result = json.loads(_result_path(model).read_text()) | {"full": {}}
    for k, held in enumerate(tests if not args.full_only else ()):
        rest = [t for i, t in enumerate(tests) if i != k]
        idata, seconds = fit(rest, iso, oed, spec, sampler)
        write_netcdf(idata, out_dir / f"{model}_without_{held.name}.nc", force=True)
        scores = heldout_scores(idata, held, spec, args.n_draws)
        scores["fit_seconds"] = seconds
        result["loto"][model][held.name] = scores
        print(model, held.name, scores, flush=True)
        write_json(_result_path(model), result)
    if not args.skip_full:
        idata, seconds = fit(tests, iso, oed, spec, sampler)
        write_netcdf(idata, out_dir / f"{model}_all.nc", force=True)
        result["full"][model] = {"widths": widths(idata), "fit_seconds": seconds,
                                 "sampler": f"{sampler.chains} x {sampler.draws} draws "
                                            f"after {sampler.tune}",
                                 "divergences": int(idata.sample_stats["diverging"].sum())}
        write_json(_result_path(model), result)


if __name__ == "__main__":
    main()
