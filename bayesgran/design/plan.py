"""``bayesgran design SCENE --candidates FILE``: rank candidate tests by expected
information gain about named parameters or a prediction.

The candidates file (TOML)::

    [design]
    target = ["m"]                    # parameters; default "all" of them
    prediction = { name = "characteristic_strength", size_mm = 10.0 }   # instead
    batch = 3                         # greedy batches of up to this many candidates
    draws = 400                       # belief draws the Laplace estimator averages over
    nested_outer = 1000               # nested Monte Carlo: outcomes N ...
    nested_inner = 500                # ... and inner draws M (reference, all parameters)
    seed = 1

    [[candidate]]
    name = "20 particles of 1.5 mm, 50 N"
    kind = "crushing"                 # the scene kind's candidates (its design adapter)
    n = 20
    size_mm = 1.5
    force_limit_N = 50.0
    cost_days = 1.0                   # optional: information per day of testing

A scene kind plans designs through its adapter (``SceneKind.design_adapter``):
``weibull`` scenes take ``crushing`` candidates (:mod:`~bayesgran.design.crushing`),
``triaxial`` scenes ``drained``, ``undrained``, ``isotropic`` and ``oedometer`` ones
(an oedometer candidate: ``sigma_v_kPa``, ``e_init``, ``points``;
:mod:`~bayesgran.design.triaxial`), joint triaxial + PSD scenes the same shear and
isotropic ones, where a shear test may be followed by a sieve analysis of its sample
(``sieve = true``; :mod:`~bayesgran.design.joint`), PSD scenes with ``[evolution]`` laws
``compression`` ones, a new sample loaded to a load and sieved
(:mod:`~bayesgran.design.evolution`). The belief is the scene's prior, or with ``--from``
the posterior of a result of the scene, as draws in the log of the parameters. Each
candidate gets its Laplace EIG about the target (nats, with its se by a Bayesian
bootstrap over the draws, which also reweighs the belief covariance) and the nested
Monte Carlo reference about it (``eig_nested``: the expected log ratio of the target's
sd, by importance weights of the inner draws; about all parameters the nested EIG
itself), and both estimators' EIG about all parameters (Laplace and nested
Monte Carlo, :mod:`~bayesgran.design.eig`). Their Spearman rank correlations (about the
target, and about all parameters) are reported over the candidates where nested Monte
Carlo is a reference (median inner ESS at least :data:`~bayesgran.design.eig.INNER_ESS_MIN`:
a test far more informative than the belief, e.g. a first triaxial test against a wide
prior, has an EIG of tens of nats that no feasible inner sample reaches). Draws at which
a candidate's simulation fails are left out of its averages and counted
(``failed_draws``). The greedy batches add, one at a time, the candidate that raises the
batch's Laplace EIG most (independent tests: their Fisher informations add).
"""

from __future__ import annotations

import json
import math
import tomllib
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from ..errors import SceneError
from .eig import INNER_ESS_MIN, laplace_eig, laplace_eig_values, weighted_cov

__all__ = ["Belief", "DesignSpec", "number", "read_candidates", "rank_candidates", "plan",
           "write_design"]

_DESIGN_KEYS = {"target", "prediction", "batch", "draws", "nested_outer", "nested_inner",
                "seed"}


@dataclass(frozen=True)
class DesignSpec:
    """The ``[design]`` table of a candidates file and its parsed candidates."""

    target: tuple[str, ...] | str = "all"
    prediction: object = None
    batch: int = 3
    draws: int = 400
    nested_outer: int = 1000
    nested_inner: int = 500
    seed: int = 1
    candidates: tuple = field(default=())


@dataclass(frozen=True)
class Belief:
    """What a design is planned from: ``draws`` (S, p) in the log of the adapter's
    parameters, and what else the adapter needs (``extra``: d0, noise sds, ...)."""

    draws: np.ndarray
    extra: dict = field(default_factory=dict)


def number(value, path, key, integer=False, default=None):
    """A positive finite number (or whole number) of a candidates file; SceneError
    naming ``key``. ``default`` where the key is absent (``value`` None)."""
    if value is None and default is not None:
        return default
    ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(
        value) and value > 0 and (not integer or float(value).is_integer())
    if not ok:
        what = "a whole number > 0" if integer else "a finite number > 0"
        raise SceneError(f"must be {what}, got {value!r}", path, key)
    return int(value) if integer else float(value)


def read_candidates(path, adapter) -> DesignSpec:
    """The :class:`DesignSpec` of a candidates file for a scene kind's ``adapter``;
    SceneError naming the key broken."""
    path = Path(path)
    src = str(path)
    try:
        raw = tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise SceneError(f"cannot read the candidates file: {exc}", src) from None
    design = dict(raw.get("design", {}))
    unknown = set(design) - _DESIGN_KEYS
    if unknown:
        raise SceneError(f"unknown keys {sorted(unknown)}", src, "design")
    target = design.get("target", "all")
    if not (target == "all" or (isinstance(target, list) and target
                                and all(t in adapter.parameters for t in target))):
        raise SceneError(f'must be "all" or a list of the parameters '
                         f"{list(adapter.parameters)}, got {target!r}", src, "design.target")
    prediction = design.get("prediction")
    if prediction is not None:
        if not isinstance(prediction, dict):
            raise SceneError("must be a table, e.g. { name = ..., ... }", src,
                             "design.prediction")
        prediction = adapter.parse_prediction(prediction, src, "design.prediction")
    ints = {k: number(design[k], src, f"design.{k}", integer=True)
            for k in ("batch", "draws", "nested_outer", "nested_inner") if k in design}
    if ints.get("draws", DesignSpec.draws) <= len(adapter.parameters) + 1:
        raise SceneError(f"must exceed the number of parameters + 1 "
                         f"({len(adapter.parameters) + 1}): the belief's covariance is "
                         "estimated from the draws", src, "design.draws")
    cands = []
    for i, c in enumerate(raw.get("candidate", [])):
        where = f"candidate[{i}]"
        if c.get("kind") not in adapter.candidate_kinds:
            raise SceneError(f"kind must be one of {sorted(adapter.candidate_kinds)} for "
                             f"this scene, got {c.get('kind')!r}", src, f"{where}.kind")
        extra = set(c) - {"name", "kind", "cost_days"} - adapter.candidate_kinds[c["kind"]]
        if extra:
            raise SceneError(f"unknown keys {sorted(extra)} for a candidate of kind "
                             f"{c['kind']!r}", src, where)
        cost = c.get("cost_days")
        cands.append(adapter.parse_candidate(
            c, str(c.get("name", f"candidate {i + 1}")),
            None if cost is None else number(cost, src, f"{where}.cost_days"), src, where))
    if not cands:
        raise SceneError("no [[candidate]] tables", src, "candidate")
    names = [c.name for c in cands]
    if len(set(names)) != len(names):
        raise SceneError("candidate names repeat", src, "candidate")
    return DesignSpec(target="all" if target == "all" else tuple(target),
                      prediction=prediction, seed=int(design.get("seed", 1)),
                      candidates=tuple(cands), **ints)


def _target(spec: DesignSpec, adapter, belief):
    """``laplace_eig``'s target: None (all), indices, or per-draw gradients."""
    if spec.prediction is not None:
        return adapter.prediction_gradient(spec.prediction, belief)
    if spec.target == "all":
        return None
    return np.array([adapter.parameters.index(t) for t in spec.target])


def _target_values(spec: DesignSpec, adapter, belief):
    """The target's values at the belief draws for nested Monte Carlo: the prediction
    (S,), the subset's log parameters (S, d), or None (all parameters)."""
    if spec.prediction is not None:
        return adapter.prediction_values(spec.prediction, belief)
    if spec.target == "all":
        return None
    return belief.draws[:, [adapter.parameters.index(t) for t in spec.target]]


def _spearman(a, b) -> float:
    from scipy import stats

    return float(stats.spearmanr(a, b).statistic) if len(a) > 2 else float("nan")


BOOTSTRAP = 200
"""Bayesian-bootstrap reweightings of the belief draws behind a Laplace EIG's se."""


def _laplace(fisher, ok, draws, target, rng=None):
    """Laplace EIG over the draws where the simulations succeeded (``ok``, and a finite
    prediction gradient), with the belief covariance of all the draws.

    With ``rng``, its se is the sd over :data:`BOOTSTRAP` Bayesian-bootstrap reweightings
    of the draws (Dirichlet(1, ..., 1) weights, Rubin 1981), each weighing both the
    belief covariance and the average: the covariance is estimated from the same draws,
    and its error, shared by every draw, is left out of the per-draw se of
    :func:`~bayesgran.design.eig.laplace_eig` (from the rockfill posterior at 60 draws
    it is ten times that se or more). Continuous weights keep every draw, so the
    covariance stays full rank with few draws, where resampling would not."""
    if target is not None and np.ndim(target) == 2:
        ok = ok & np.all(np.isfinite(target), axis=1)
        target = target[ok]
    est = laplace_eig(fisher[ok], np.cov(draws.T), target)
    if rng is None:
        return est
    weights = rng.dirichlet(np.ones(len(draws)), size=BOOTSTRAP)
    values = np.concatenate([laplace_eig_values(fisher[ok], weighted_cov(draws, w), target)
                             for w in np.array_split(weights, 8)])   # (BOOTSTRAP, S ok)
    boot = np.average(values, axis=1, weights=weights[:, ok])
    return replace(est, se=float(np.std(boot, ddof=1)), method="laplace (bootstrap se)")


def rank_candidates(spec: DesignSpec, adapter, belief) -> dict:
    """The design's table (JSON-able): per candidate its EIGs, cost and rank; the greedy
    batches; the estimators' rank correlation. ``belief``: the adapter's belief (its
    ``draws``, (S, p) in log parameters)."""
    rng, boot = np.random.default_rng(spec.seed), np.random.default_rng([spec.seed, 1])
    cov = np.cov(belief.draws.T)
    target = _target(spec, adapter, belief)
    fishers, ok = adapter.fisher(spec.candidates, belief)
    nested = adapter.nested(spec.candidates, belief, spec.nested_outer, spec.nested_inner,
                            rng, target=_target_values(spec, adapter, belief))
    rows = []
    for c in spec.candidates:
        fast = _laplace(fishers[c.name], ok[c.name], belief.draws, target, boot)
        every = _laplace(fishers[c.name], ok[c.name], belief.draws, None, boot)
        ref = nested[c.name]
        about = ref.target or ref
        rows.append({**c.describe(), "cost_days": c.cost_days,
                     "eig": fast.eig, "eig_se": fast.se,
                     "eig_nested": about.eig, "eig_nested_se": about.se,
                     "eig_all_laplace": every.eig, "eig_all_laplace_se": every.se,
                     "eig_all_nested": ref.eig, "eig_all_nested_se": ref.se,
                     "nested_inner_ess": ref.inner_ess,
                     "nested_reliable": bool(ref.inner_ess >= INNER_ESS_MIN),
                     "failed_draws": int((~ok[c.name]).sum()),
                     "eig_per_day": (fast.eig / c.cost_days if c.cost_days else None)})
    for rank, i in enumerate(np.argsort([-r["eig"] for r in rows]), 1):
        rows[i]["rank"] = rank
    chosen, batches = [], []
    for _ in range(min(spec.batch, len(rows))):
        gains = {}
        for c in spec.candidates:
            if c.name not in chosen:
                members = [*chosen, c.name]
                both = np.logical_and.reduce([ok[n] for n in members])
                gains[c.name] = _laplace(sum(fishers[n] for n in members), both,
                                         belief.draws, target).eig
        best = max(gains, key=gains.get)
        chosen.append(best)
        cost = [r["cost_days"] for r in rows if r["name"] in chosen]
        batches.append({"candidates": list(chosen), "eig": gains[best],
                        "cost_days": None if None in cost else float(sum(cost))})
    return {"target": (adapter.describe_prediction(spec.prediction) if spec.prediction
                       else spec.target),
            "parameters": list(adapter.parameters), "belief_draws": len(belief.draws),
            "belief_sd_ln": np.sqrt(np.diag(cov)).tolist(), "candidates": rows,
            "greedy_batches": batches,
            "rank_correlation_laplace_nested": _spearman(
                [r["eig_all_laplace"] for r in rows if r["nested_reliable"]],
                [r["eig_all_nested"] for r in rows if r["nested_reliable"]]),
            "rank_correlation_target": _spearman(
                [r["eig"] for r in rows if r["nested_reliable"]],
                [r["eig_nested"] for r in rows if r["nested_reliable"]]),
            "nested_reliable_candidates": sum(r["nested_reliable"] for r in rows),
            "nested": {"outer": spec.nested_outer, "inner": spec.nested_inner},
            **adapter.facts(belief)}


def plan(scene, candidates_path, posterior_path=None, batch: int | None = None) -> dict:
    """Rank a candidates file's tests for a scene (module docstring); the design table.
    ``batch``: the largest greedy batch, instead of the file's ``[design] batch``."""
    from ..errors import BayesgranError
    from ..kinds import get_kind, load_data

    if batch is not None and not (isinstance(batch, int) and batch >= 1):
        raise BayesgranError(f"--batch must be a whole number >= 1, got {batch!r}")
    adapter = get_kind(scene.kind, scene.path).design_adapter(scene, load_data(scene))
    spec = read_candidates(candidates_path, adapter)
    spec = spec if batch is None else replace(spec, batch=batch)
    posterior = None
    if posterior_path is not None:
        from ..inference.store import read_netcdf
        posterior = read_netcdf(posterior_path)
    belief = adapter.belief(spec.draws, np.random.default_rng(spec.seed), posterior)
    table = rank_candidates(spec, adapter, belief)
    table.update(scene=str(scene.path), candidates_file=str(candidates_path),
                 belief="posterior of " + str(posterior_path) if posterior_path else "prior")
    return table


def write_design(table: dict, out_dir, force: bool = False) -> Path:
    """``design.json`` and ``design.csv`` in ``out_dir`` (atomically; an existing
    ``design.json`` only with ``force``); returns the JSON's path."""
    import csv
    import io

    from ..inference.store import atomic_write_text

    out = Path(out_dir)
    path = atomic_write_text(json.dumps(table, indent=2) + "\n", out / "design.json", force)
    buf = io.StringIO()
    rows = sorted(table["candidates"], key=lambda r: r["rank"])
    writer = csv.DictWriter(buf, fieldnames=list(dict.fromkeys(k for r in rows for k in r)))
    writer.writeheader()
    writer.writerows(rows)
    atomic_write_text(buf.getvalue(), out / "design.csv", force=True)
    return path
