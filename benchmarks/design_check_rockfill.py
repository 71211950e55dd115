"""Does the top-ranked triaxial candidate teach what the design predicted? (issue 19, item 3)

    python benchmarks/design_check_rockfill.py [--truths 4] [--design-draws 60] [--seed 2027]
        [--method nuts [--chains 2]] [--prior truths]
    python benchmarks/design_check_rockfill.py --merge A.json B.json   # truths of two runs
    python benchmarks/design_check_rockfill.py --reference A.json [--reference-draws 200]
        [--before-nuts] [--only K ...]

For each of ``--truths`` synthetic rockfills (the free parameters of
``models/rockfill_triaxial.toml`` at table 8.1's Changhe values times exp(0.1 z), the
noise of ``data/make_triaxial.py``):

1. a first programme, a drained and an undrained test at p0 = 400 kPa (e_init 0.35,
   to 25 % axial strain), is simulated and calibrated (the scene's Laplace + PSIS, NUTS
   where Pareto k > 0.7);
2. ``bayesgran.design`` ranks the 13 candidates of ``models/design_rockfill.toml`` from
   that posterior by Laplace EIG about its prediction, q at 20 % axial strain in a
   drained test at 5 MPa;
3. the top- and the bottom-ranked candidate are each run on the truth (simulated) and
   the programme calibrated again with it.

The realised contraction is ``ln(sd_before / sd_after)`` of the predicted q over 200
posterior draws (each simulated); for a Gaussian posterior its expectation is the EIG.
``realised_mad`` is the same ratio of 1.4826 x the median absolute deviation, which a
few far draws do not move.
Writes ``reports/bench/design_check_rockfill.json`` (``..._<seed>.json`` for another
``--seed``: another series of truths) and its report
``reports/bench/design_check_rockfill/report.html`` after every truth. A truth whose
calibration falls back to NUTS (Pareto k > 0.7) takes tens of minutes, so two series can
run side by side (one per core) and ``--merge`` pools their truths into one JSON and its
report (the default name, with ``_nuts`` or ``_truthprior`` as the runs'). One process
runs 4-5 truths safely: each calibration compiles functions of its own, and at the 6th
truth two series died on this machine's memory-mapping limit (``vm.max_map_count``
65530, "LLVM ERROR: Unable to allocate section memory"); run more seeds instead.
``--method nuts`` calibrates every programme by NUTS (``..._nuts.json``):
the first posteriors by Laplace + PSIS can be narrower than NUTS's in the target.
``--prior truths`` calibrates with the distribution the truths are drawn from as the
prior of the free parameters (LogNormal about the Changhe values, sigma 0.1;
``..._truthprior.json``): the EIG is an average over the belief, and it is what a
truth's realised contraction averages to only where the truths are draws from that
belief. With the scene's priors (sigma 0.7-2.5 in ln x) the truths sit near the centre
of a first posterior that spreads far along what two tests at 400 kPa leave open.

``--reference A.json`` replays a run's truths (the same random stream: the same data, the
same first calibration) and plans again from each first posterior, with the run's
``--design-draws`` (which must reproduce the stored Laplace EIG) and with
``--reference-draws`` belief draws, to set the nested Monte Carlo reference about the
target beside the predicted and the realised contraction of the top and bottom candidates.
With ``--before-nuts`` each first programme is also calibrated by NUTS (whatever its
Pareto k), for the sd of the target before by both methods (with NUTS' largest R-hat and
its divergences); ``--only K ...`` replays just those truths. Writes
``reports/bench/design_check_rockfill_reference_<seed>[_nuts][_K].json``.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from bayesgran.design.check import contraction_summary

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "reports" / "bench"
NOISE = {"sigma_q": 0.02, "sigma_eps_v": 0.03, "sigma_u": 0.03, "sigma_e": 0.002}
IS_BELIEF, IS_OUTER, IS_INNER = 1000, 100, 50   # the Laplace importance-sampling reference
TRUTH_SPREAD = 0.1                                # sd of a truth's ln parameter (_truth)


def _truth_priors(parameters):
    """The distribution the truths are drawn from (_truth), as priors of ``parameters``."""
    from bayesgran.constitutive import CHANGHE_ROCKFILL

    return {p: {"dist": "LogNormal", "mu": math.log(getattr(CHANGHE_ROCKFILL, p)),
                "sigma": TRUTH_SPREAD} for p in parameters}


def _test(cand):
    """A TriaxialTest or IsotropicTest with the candidate's layout (placeholder curves of
    ones, which the programme's checks accept; the simulation replaces them)."""
    from bayesgran.design.triaxial import iso_pressures
    from bayesgran.io.triaxial import IsotropicTest, TriaxialTest

    if cand.kind == "isotropic":
        p = iso_pressures(cand)
        return IsotropicTest(e=np.full(p.size, cand.e_init), p_kPa=p, name=cand.name,
                             metadata={"e_init": cand.e_init})
    e1 = np.linspace(cand.axial_strain / cand.points, cand.axial_strain, cand.points)
    ones = np.ones(e1.size)
    return TriaxialTest(name=cand.name, drained=cand.kind == "drained", p0_kPa=cand.p0_kPa,
                        axial_strain=e1, q_kPa=ones,
                        eps_v=ones if cand.kind == "drained" else None,
                        u_kPa=None if cand.kind == "drained" else ones,
                        metadata={"e_init": cand.e_init})


def _simulate(study, cand, truth, rng):
    """(triaxial tests, isotropic tests) of one candidate at the truth, with noise."""
    test = _test(cand)
    if cand.kind == "isotropic":
        return [], [study._noisy_isotropic(test, truth, rng)]
    one = replace(study, tests=(test,), isotropic=(), _forward=None)
    tests, _, _ = one.simulate(truth, rng)
    return tests, []


def _mad_sd(q) -> float:
    """1.4826 x the median absolute deviation of q: its sd where q is Gaussian, and not
    moved by a few far draws (kPa)."""
    return float(1.4826 * np.median(np.abs(q - np.median(q))))


def _predicted_q(adapter, prediction, idata, n=200, seed=0):
    """q of the prediction's test at n posterior draws (kPa)."""
    from bayesgran._jax import jax
    from bayesgran.design.triaxial import candidate_programme
    from bayesgran.inference.triaxial.simulator import make_forward

    fwd = adapter._jit(("forward probe",), lambda: jax.jit(make_forward(
        candidate_programme([adapter._probe(prediction)]), adapter.spec)))
    post = idata.posterior
    x = np.column_stack([post[p].values.ravel() for p in adapter.parameters])
    x = x[np.random.default_rng(seed).choice(len(x), n, replace=False)]
    out = []
    for row in x:
        y, status = (np.asarray(a) for a in fwd(row))
        if status[0] == 0:
            out.append(y[0, 0, -1])
    return np.array(out)


def main(argv=None):
    from bayesgran.design.plan import rank_candidates, read_candidates
    from bayesgran.design.triaxial import TriaxialCandidate, TriaxialDesign
    from bayesgran.inference.sampler import SamplerSettings
    from bayesgran.kinds import load_data
    from bayesgran.scene import load_scene
    from bayesgran.study.replicate import quiet_sampling
    from bayesgran.study.triaxial import TriaxialAdapter

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--truths", type=int, default=4,
                        help="truths of this series (one process runs 4-5 safely)")
    parser.add_argument("--design-draws", type=int, default=60)
    parser.add_argument("--seed", type=int, default=2027, help="the series of truths")
    parser.add_argument("--method", choices=("laplace", "nuts"), default="laplace",
                        help="every calibration's method (default: the scene's Laplace + "
                             "PSIS, NUTS where Pareto k > 0.7)")
    parser.add_argument("--prior", choices=("scene", "truths"), default="scene",
                        help="the calibrations' prior of the free parameters: the scene's, "
                             "or the truths' own distribution (LogNormal, sigma 0.1)")
    parser.add_argument("--chains", type=int, default=4,
                        help="NUTS chains of 600 tuning + 600 draws (2 at a time on 2 cores)")
    parser.add_argument("--merge", nargs="+", type=Path, metavar="JSON",
                        help="pool the truths of these runs' files and stop")
    parser.add_argument("--reference", type=Path, metavar="JSON",
                        help="replay this run's truths with the nested reference and stop")
    parser.add_argument("--reference-draws", type=int, default=200)
    parser.add_argument("--before-nuts", action="store_true",
                        help="with --reference: also calibrate each first programme by NUTS")
    parser.add_argument("--only", type=int, nargs="+", metavar="K",
                        help="with --reference: replay only these truths (0-based)")
    args = parser.parse_args(argv)
    if args.merge:
        return _merge(args.merge)
    name = ("design_check_rockfill" + ("" if args.seed == 2027 else f"_{args.seed}")
            + ("" if args.method == "laplace" else f"_{args.method}")
            + ("" if args.prior == "scene" else "_truthprior"))
    scene = load_scene(ROOT / "models" / "rockfill_triaxial.toml")
    adapter = TriaxialDesign(scene, load_data(scene))
    if args.prior == "truths":
        adapter.spec = replace(adapter.spec, priors={**adapter.spec.priors,
                                                     **_truth_priors(adapter.parameters)})
    design = read_candidates(ROOT / "models" / "design_rockfill.toml", adapter)
    design = replace(design, draws=args.design_draws)
    by_name = {c.name: c for c in design.candidates}
    base = [TriaxialCandidate("D400", "drained", 400.0, 0.35),
            TriaxialCandidate("U400", "undrained", 400.0, 0.35)]
    study = TriaxialAdapter(adapter.spec, tuple(_test(c) for c in base), (), "pymc",
                            str(scene.path))
    sampler = SamplerSettings(method=args.method, draws=600, tune=600, chains=args.chains,
                               cores=2,
                              random_seed=8, progressbar=False)
    if args.reference:
        return _reference(args, adapter, design, by_name, study, sampler)
    rng = np.random.default_rng(args.seed)
    rows, start = [], time.perf_counter()
    for k in range(args.truths):
        truth = _truth(adapter, rng)
        tests, _, _ = study.simulate(truth, rng)
        with quiet_sampling():
            before = study.calibrate((tests, [], []), sampler)
        belief = adapter.belief(design.draws, np.random.default_rng(k), before)
        table = rank_candidates(design, adapter, belief)
        ranked = sorted(table["candidates"], key=lambda r: r["rank"])
        q_before = _predicted_q(adapter, design.prediction, before)
        row = {"truth": truth, "sd_before": float(q_before.std()),
               "mad_sd_before": _mad_sd(q_before),
               "ranking": [r["name"] for r in ranked], **_diagnostics(before, "_before")}
        ends = (("top", ranked[0]), ("bottom", ranked[-1]))
        # the top candidate's (the bottom's nested reference has an inner ESS near M)
        reference = _is_reference(adapter, design, before, [by_name[ranked[0]["name"]]], k)
        for label, cand_row in ends:
            extra_tests, extra_iso = _simulate(study, by_name[cand_row["name"]], truth, rng)
            with quiet_sampling():
                after = study.calibrate((tests + extra_tests, extra_iso, []), sampler)
            q_after = _predicted_q(adapter, design.prediction, after)
            row[label] = {"candidate": cand_row["name"], "predicted_eig": cand_row["eig"],
                          "predicted_eig_se": cand_row["eig_se"],
                          "reference_eig": cand_row["eig_nested"],
                          "reference_eig_se": cand_row["eig_nested_se"],
                          **reference.get(cand_row["name"], {}),
                          "sd_after": float(q_after.std()),
                          "realised": math.log(row["sd_before"] / q_after.std()),
                          "realised_mad": math.log(row["mad_sd_before"] / _mad_sd(q_after)),
                          **_diagnostics(after)}
        rows.append(row)
        print(k, json.dumps({key: row[key] for key in ("sd_before", "top", "bottom")}),
              f"{time.perf_counter() - start:.0f} s", flush=True)
        _write(rows, start, adapter, design, name, args)  # a cut-off run keeps its rows
    print(json.dumps(contraction_summary(rows) if len(rows) > 1 else rows, indent=2))


def _is_reference(adapter, design, posterior, cands, k):
    """The Laplace importance-sampling reference about the target of each candidate
    (``TriaxialDesign.laplace_is``; the belief: the Gaussian of IS_BELIEF posterior draws),
    as row entries by name."""
    belief = adapter.belief(IS_BELIEF, np.random.default_rng(k), posterior)
    out = adapter.laplace_is(cands, design.prediction, belief, IS_OUTER, IS_INNER,
                             np.random.default_rng([k, 2]))
    return {name: {"reference_is_eig": r.target.eig, "reference_is_eig_se": r.target.se,
                   "reference_is_inner_ess": r.inner_ess, "reference_is_outcomes": r.n}
            for name, r in out.items()}


def _diagnostics(idata, suffix=""):
    """The calibration's method and, for NUTS, its largest R-hat and its divergences."""
    import arviz as az

    method = idata.sample_stats.attrs.get("method")
    out = {f"method{suffix}": method}
    if method.startswith("nuts"):
        out[f"rhat_max{suffix}"] = float(az.rhat(idata).to_array().max())
        out[f"divergences{suffix}"] = int(idata.sample_stats["diverging"].sum())
    return out


def _truth(adapter, rng):
    """One synthetic rockfill: Changhe values times exp(0.1 z), and the noise sds."""
    from bayesgran.constitutive import CHANGHE_ROCKFILL

    z = rng.standard_normal(len(adapter.parameters))
    return {**{p: getattr(CHANGHE_ROCKFILL, p) * math.exp(TRUTH_SPREAD * zi)
               for p, zi in zip(adapter.parameters, z)}, **NOISE}


def _reference(args, adapter, design, by_name, study, sampler):
    """Replay a run's truths: plan again from each first posterior, with the nested
    reference about the target (module docstring)."""
    run = json.loads(args.reference.read_text())
    if (run.get("method", "laplace"), run.get("prior", "scene")) != (args.method, args.prior):
        raise SystemExit(f"{args.reference} was run with --method {run.get('method', 'laplace')}"
                         f" --prior {run.get('prior', 'scene')}: replay it with those")
    seed = run.get("seed", 2027)
    suffix = "_nuts" * args.before_nuts + "".join(f"_{k}" for k in args.only or ())
    rng, rows, start = np.random.default_rng(seed), [], time.perf_counter()
    for k, stored in enumerate(run["truths"]):
        truth = _truth(adapter, rng)
        assert all(math.isclose(truth[p], stored["truth"][p], rel_tol=1e-12) for p in truth)
        tests, _, _ = study.simulate(truth, rng)
        if args.only is None or k in args.only:
            rows.append(_replay(k, stored, tests, args, adapter, design, by_name, study,
                                sampler))
            print(k, json.dumps(rows[-1]), f"{time.perf_counter() - start:.0f} s", flush=True)
            OUT.mkdir(parents=True, exist_ok=True)
            (OUT / f"design_check_rockfill_reference_{seed}{suffix}.json").write_text(
                json.dumps({"seed": seed, "design_draws": design.draws,
                            "reference_draws": args.reference_draws, "truths": rows},
                           indent=2) + "\n")
        for label in ("top", "bottom"):   # the run's random stream: its candidates' data
            _simulate(study, by_name[stored[label]["candidate"]], truth, rng)


def _replay(k, stored, tests, args, adapter, design, by_name, study, sampler):
    """One replayed truth's row: the first calibration again, and the design from it at
    the run's and at the reference's number of draws."""
    from bayesgran.design.plan import rank_candidates
    from bayesgran.study.replicate import quiet_sampling

    with quiet_sampling():
        before = study.calibrate((tests, [], []), sampler)
    row = {"truth": k, "sd_before": stored["sd_before"], **_diagnostics(before, "_before")}
    if args.before_nuts:
        with quiet_sampling():
            nuts = study.calibrate((tests, [], []), replace(sampler, method="nuts"))
        row["sd_before_nuts"] = float(_predicted_q(adapter, design.prediction, nuts).std())
        row.update(_diagnostics(nuts, "_nuts"))
    reference = _is_reference(adapter, design, before, [by_name[stored["top"]["candidate"]]], k)
    for draws in (design.draws, args.reference_draws):
        belief = adapter.belief(draws, np.random.default_rng(k), before)
        table = rank_candidates(replace(design, draws=draws), adapter, belief)
        by_row = {r["name"]: r for r in table["candidates"]}
        for label in ("top", "bottom"):
            r = by_row[stored[label]["candidate"]]
            row.setdefault(label, {"candidate": r["name"], "realised": stored[label]["realised"],
                                   "stored_eig": stored[label]["predicted_eig"]})
            row[label].update(reference.get(r["name"], {}))
            row[label][f"draws_{draws}"] = {
                key: r[key] for key in ("eig", "eig_se", "eig_nested", "eig_nested_se",
                                        "nested_inner_ess", "nested_reliable")}
    return row


def _write(rows, start, adapter, design, name, args):
    result = {"seconds": round(time.perf_counter() - start, 1), "seed": args.seed,
              "method": args.method, "chains": args.chains, "prior": args.prior,
              "target": adapter.describe_prediction(design.prediction),
              "summary": contraction_summary(rows) if len(rows) > 1 else None,
              "truths": rows}
    _save(result, name)


def _save(result, name, report=False):
    """``reports/bench/<name>.json``, and its report in ``reports/bench/<name>/`` for the
    default run's name or with ``report``."""
    from bayesgran.report.design import build_check_report

    OUT.mkdir(parents=True, exist_ok=True)
    out = OUT / f"{name}.json"
    out.write_text(json.dumps(result, indent=2) + "\n")
    if report or name == "design_check_rockfill":
        build_check_report(out, OUT / name)


def _merge(paths):
    """One file of the truths of several runs of one method and prior (their seconds
    summed: wall time of runs side by side is less), and its report: the default JSON,
    ``..._nuts`` and ``..._truthprior`` as the runs'."""
    runs = [json.loads(Path(p).read_text()) for p in paths]
    kinds = {(run.get("method", "laplace"), run.get("prior", "scene")) for run in runs}
    if len(kinds) > 1:
        raise SystemExit(f"the runs differ in (method, prior) {sorted(kinds)}: merge the "
                         "runs of one method and one prior")
    (method, prior), = kinds
    rows = [dict(r, seed=run.get("seed", 2027)) for run in runs for r in run["truths"]]
    result = {"seconds": round(sum(run["seconds"] for run in runs), 1),
              "seeds": [run.get("seed", 2027) for run in runs], "method": method,
              "prior": prior, "target": runs[0]["target"],
              "summary": contraction_summary(rows) if len(rows) > 1 else None,
              "truths": rows}
    name = ("design_check_rockfill" + ("" if method == "laplace" else f"_{method}")
            + ("" if prior == "scene" else "_truthprior"))
    _save(result, name, report=True)
    print(json.dumps(result["summary"], indent=2))


if __name__ == "__main__":
    main()
