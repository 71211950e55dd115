"""Do a triaxial recovery study's simulator and the calibration's likelihood agree?

At a truth, the score (gradient of the log-likelihood in every parameter) has mean zero
over data simulated at that truth, whatever the model's nonlinearity, prior or sampler,
exactly when the data are distributed as the likelihood says. For ``copies`` noisy copies of
the scene's design (``TriaxialAdapter.simulate``) this script builds the calibration's
model (``build_triaxial_model``), evaluates its curve, isotropic and oedometer terms (no
prior, no Jacobian) at the truth and takes central finite differences (relative step
1e-4) in each physical and noise parameter. Hotelling's T^2 tests the mean score vector
against zero (the copies' own covariance; F with p and n - p dof): a small p-value means
simulator and likelihood differ (issue 13 used it on the Dobrany AR(1) study's e_cs_ref
bias: T^2 p = 0.75 over 9 parameters and 30 copies at replicate 1's truth, so not a
mismatch).

Scenes with test effects are refused: their score at the truth would need each copy's
drawn effects. Output: reports/bench/triaxial_score.json. About 18 s per copy for the
Dobrany design (a model built and compiled per copy).
Usage: python benchmarks/triaxial_score.py [scene] [--copies 30] [--seed 0]
[--replicate reports/<study>/replicates/rep_00001.nc | --truth-seed 1]
"""

from __future__ import annotations

import argparse
import sys
import time
import weakref
from pathlib import Path

import numpy as np
import xarray as xr
from scipy import stats

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _benchutil import OUT_DIR, REPO, run_info, write_json

from bayesgran.errors import SimulationError
from bayesgran.inference import triaxial as tx
from bayesgran.inference.lcl import sampled_start
from bayesgran.inference.triaxial_spec import CORRELATION, NOISE
from bayesgran.kinds import load_data
from bayesgran.scene import load_scene
from bayesgran.study.triaxial import TriaxialAdapter

SCENE = REPO / "models" / "recover_dobrany_ar1.toml"
STEP = 1e-4
"""Relative step of the central differences."""


def _truth(adapter, args) -> dict[str, float]:
    """The truth of a study replicate file, or the first prior draw that simulates."""
    if args.replicate:
        with xr.open_dataset(args.replicate) as rep:
            return {p: float(rep.truth.sel(parameter=p)) for p in adapter.parameters}
    rng = np.random.default_rng(args.truth_seed)
    while True:
        truth = {k: float(v[0]) for k, v in adapter.draw_prior(rng, 1).items()}
        try:
            adapter.simulate(truth, np.random.default_rng(0))
            return truth
        except SimulationError:
            continue


def _sampled_values(model, adapter, theta, p_ref) -> dict[str, float]:
    """``theta`` (parameters by name) in the model's sampled variables: N through
    e_lcl_ref, a residual sd through sigma / sqrt(ell) where the model samples it so
    (:func:`~bayesgran.inference.triaxial.sampled_as`)."""
    out = sampled_start({k: theta[k] for k in adapter.spec.free_in_order}, p_ref)
    rescaled = tx.sampled_as(model, p_ref)
    ell_of = {NOISE[c]: CORRELATION[c] for c in CORRELATION}
    for name in adapter.noise_names:
        if name in rescaled:
            out[rescaled[name]] = theta[name] / np.sqrt(theta[ell_of[name]])
        else:
            out[name] = theta[name]
    return out


_FORWARD: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()
"""model -> {variable: its compiled forward transform} (compiled once per model)."""


def _point(model, values) -> dict[str, np.ndarray]:
    """``values`` (sampled variables by name, natural scale) as a point of the model's
    value variables (transformed)."""
    import pytensor
    import pytensor.tensor as pt

    point = model.initial_point()
    for name, value in values.items():
        rv = model[name]
        transform = model.rvs_to_transforms[rv]
        x = np.asarray(value, dtype=float)
        if transform is not None:
            forward = _FORWARD.setdefault(model, {})
            if name not in forward:
                arg = pt.tensor(dtype="float64", shape=(None,) * rv.ndim)
                forward[name] = pytensor.function([arg], transform.forward(
                    arg, *rv.owner.inputs))
            x = forward[name](x)
        point[model.rvs_to_values[rv].name] = np.asarray(x, dtype=float)
    return point


def score(adapter, data, truth) -> np.ndarray:
    """Central-difference gradient of the data terms at ``truth`` (adapter.parameters order)."""
    prog = tx.programme(*data)
    model = tx.build_triaxial_model(prog, adapter.spec)
    p_ref = tx.lcl_reference(prog, adapter.spec)
    logl = model.compile_logp(vars=model.observed_RVs, jacobian=False)

    def at(theta):
        return float(logl(_point(model, _sampled_values(model, adapter, theta, p_ref))))

    out = []
    for name in adapter.parameters:
        h = STEP * abs(truth[name])
        out.append((at({**truth, name: truth[name] + h})
                    - at({**truth, name: truth[name] - h})) / (2 * h))
    return np.array(out)


def hotelling(scores: np.ndarray) -> tuple[float, float]:
    """Hotelling's T^2 of mean zero for the rows of ``scores`` (n x p), and its p-value."""
    n, p = scores.shape
    mean = scores.mean(axis=0)
    t2 = float(n * mean @ np.linalg.solve(np.cov(scores, rowvar=False), mean))
    return t2, float(stats.f.sf((n - p) / (p * (n - 1)) * t2, p, n - p))


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scene", nargs="?", default=str(SCENE))
    ap.add_argument("--copies", type=int, default=30)
    ap.add_argument("--seed", type=int, default=0, help="seed of the noisy copies")
    group = ap.add_mutually_exclusive_group()
    group.add_argument("--replicate", help="take the truth from a study replicate file")
    group.add_argument("--truth-seed", type=int, default=1,
                       help="draw the truth from the scene's priors with this seed")
    args = ap.parse_args(argv)
    scene = load_scene(args.scene)
    adapter = TriaxialAdapter.from_scene(scene, load_data(scene))
    if adapter.spec.test_effects:
        sys.exit("triaxial_score: scenes with test effects are not supported (the score "
                 "at the truth needs each copy's drawn effects)")
    if args.copies <= len(adapter.parameters):
        sys.exit(f"triaxial_score: --copies must exceed the {len(adapter.parameters)} "
                 "parameters for Hotelling's test")
    truth = _truth(adapter, args)
    rng = np.random.default_rng(args.seed)
    start = time.perf_counter()
    scores = np.array([score(adapter, adapter.simulate(truth, rng), truth)
                       for _ in range(args.copies)])
    t2, p_value = hotelling(scores)
    se = scores.std(axis=0, ddof=1) / np.sqrt(args.copies)
    z = dict(zip(adapter.parameters, np.round(scores.mean(axis=0) / se, 2).tolist()))
    print(f"{args.copies} copies in {time.perf_counter() - start:.0f} s; mean score / se: {z}")
    print(f"Hotelling T^2 = {t2:.2f} over {len(adapter.parameters)} parameters, p = {p_value:.3g}")
    write_json(OUT_DIR / "triaxial_score.json", {
        "run": run_info(argv), "scene": str(args.scene), "truth": truth,
        "copies": args.copies, "seed": args.seed, "mean_score_over_se": z,
        "hotelling_t2": t2, "p_value": p_value, "scores": scores.tolist()})


if __name__ == "__main__":
    main()
