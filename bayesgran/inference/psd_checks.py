"""Does a PSD calibration agree with the data it was given? The checks of a run's verdict.

Sampling diagnostics (R-hat, ESS, divergences) say whether the posterior was computed
well, not whether it describes the sieve curves. Three checks do, per curve:

- **Grading indices bracket the data.** The 90 % posterior interval of each index
  (d10, d30, d50, d60, Cu, Cc) of the model curve must reach the index read from the
  sieve data, within its interpolation uncertainty: the range between the two
  conventions labs use to read a size between sieves (passing linear in log size or in
  size, :data:`bayesgran.psd.grading.INTERPOLATIONS`). An index outside the measured
  range of the curve (d10 when the finest sieve passes more than 10 %) is not checked.
- **Predictive coverage.** The share of the observed sieve points inside their 90 %
  posterior predictive interval; about 90 % is expected. A curve below
  :data:`COVERAGE_MIN` is flagged (with ~10 sieves, 7 of 10 inside happens by chance
  7 % of the time at a true 90 %).
- **Pareto k** of the pointwise PSIS-LOO terms (one per observed sieve): above
  :data:`K_MAX` the LOO estimate of that sieve is unreliable, i.e. the fit depends on
  that one sieve. Reported, not a failure: with 2-4 parameters on 5-15 sieves a curve
  often has one such sieve while its band holds all its points.

:func:`psd_verdict` gathers them; ``calibrate`` stores it as JSON in
``posterior.attrs["verdict"]``, the CLI prints its warnings on stderr and the report
opens with it.
"""

from __future__ import annotations

import json
import warnings

import numpy as np

from .._arviz import az
from ..psd.grading import INTERPOLATIONS, sieve_indices

__all__ = ["CHECKED_INDICES", "COVERAGE_MIN", "K_MAX", "index_agreement", "observed_points",
           "predictive_coverage", "psd_verdict", "verdict_lines"]

CHECKED_INDICES = ("d10", "d30", "d50", "d60", "Cu", "Cc")
COVERAGE_MIN = 0.75
"""Smallest share of a curve's sieve points inside their 90 % predictive band that passes."""
K_MAX = 0.7
"""Largest Pareto k of a reliable PSIS-LOO term (Vehtari et al. 2017)."""


def observed_points(idata, label) -> tuple[np.ndarray, np.ndarray, float]:
    """Observed sieve curve of one sample: ``(size_mm, passing, dmax)``.

    The sieves the curve has (padding removed) are followed by the point
    ``(dmax, 1)``: the curve passes 100 % at the largest particle size (not where dmax
    is inf, for an unbounded model on a curve that never reaches 100 %).
    """
    size = idata.constant_data["size_mm"].sel(sample=label).values
    passing = idata.observed_data["passing_obs"].sel(sample=label).values
    dmax = float(idata.constant_data["dmax"].sel(sample=label))
    keep = np.isfinite(size) & np.isfinite(passing)
    if not np.isfinite(dmax):
        return size[keep], passing[keep], dmax
    return np.append(size[keep], dmax), np.append(passing[keep], 1.0), dmax


def index_agreement(idata, prob: float = 0.9) -> list[dict]:
    """Each grading index of each curve against the sieve data (module docstring).

    Returns one record per sample and index: ``sample``, ``index``, ``log`` and
    ``linear`` (the data's value in each convention, NaN outside the measured range),
    ``lower`` / ``upper`` (the central ``prob`` posterior interval) and ``status``:
    ``"brackets"``, ``"misses"`` or ``"undefined"``.
    """
    post, rows = idata.posterior, []
    q = [(1 - prob) / 2, (1 + prob) / 2]
    for label in post["sample"].values.tolist():
        size, passing, _ = observed_points(idata, label)
        data = {interp: sieve_indices(size, passing, interp) for interp in INTERPOLATIONS}
        for index in CHECKED_INDICES:
            if index not in post:
                continue
            draws = post[index].sel(sample=label).values.ravel()
            draws = draws[np.isfinite(draws)]
            lower, upper = np.quantile(draws, q) if draws.size else (np.nan, np.nan)
            values = [data[i][index] for i in INTERPOLATIONS]
            if not (np.all(np.isfinite(values)) and draws.size):
                status = "undefined"
            else:
                status = ("brackets" if lower <= max(values) and upper >= min(values)
                          else "misses")
            rows.append({"sample": label, "index": index, **dict(zip(INTERPOLATIONS, values)),
                         "lower": float(lower), "upper": float(upper), "status": status})
    return rows


def predictive_coverage(idata, prob: float = 0.9) -> dict[str, tuple[int, int]]:
    """Per sample: ``(observed sieve points inside their central prob predictive
    interval, observed points)`` on ``posterior_predictive.passing``."""
    rep = idata.posterior_predictive["passing"].transpose(..., "sample", "sieve").values
    rep = rep.reshape(-1, *rep.shape[-2:])
    obs = idata.observed_data["passing_obs"]
    out = {}
    for i, label in enumerate(obs["sample"].values.tolist()):
        seen = np.isfinite(obs.values[i])  # padded sieves hold NaN
        o = obs.values[i][seen]
        low, high = np.quantile(rep[:, i][:, seen], [(1 - prob) / 2, (1 + prob) / 2], axis=0)
        out[label] = (int(((low <= o) & (o <= high)).sum()), int(seen.sum()))
    return out


def _pareto_k(idata) -> dict[str, list[float]] | None:
    """Pareto k of each pointwise LOO term, by sample (None without the terms)."""
    if "log_likelihood" not in idata.groups():
        return None
    ll = idata.log_likelihood
    name = "retained" if "retained" in ll else "passing" if "passing" in ll else None
    if name is None:
        return None
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # high k is what is being measured here
        k = az.loo(idata, pointwise=True, var_name=name).pareto_k
    samples = (ll["point_sample"].values if "point_sample" in ll[name].coords
               else np.broadcast_to(ll["sample"].values[:, None], k.shape))
    out: dict[str, list[float]] = {}
    for s, value in zip(np.ravel(samples), np.ravel(k.values)):
        out.setdefault(str(s), []).append(float(value))
    return out


def psd_verdict(idata, prob: float = 0.9) -> dict:
    """The run's verdict on its curves (module docstring), as plain data.

    Returns ``coverage`` (inside, points) per sample and over all, ``pareto_k_max`` and
    ``pareto_k_bad`` (terms above :data:`K_MAX`) per sample, ``agreement`` (the records of
    :func:`index_agreement`), ``failing`` (per sample, the reasons it fails: coverage
    below :data:`COVERAGE_MIN` or an index that misses) and ``ok``. A high Pareto k does
    not fail a curve (the fit may describe it well while depending on one sieve); it
    makes that curve's LOO unreliable and is reported beside the failures.
    """
    coverage = predictive_coverage(idata, prob)
    ks = _pareto_k(idata) or {}
    agreement = index_agreement(idata, prob)
    failing: dict[str, list[str]] = {}
    for label, (inside, n) in coverage.items():
        reasons = []
        if n and inside / n < COVERAGE_MIN:
            reasons.append(f"{inside} of {n} sieve points inside the 90 % predictive band")
        misses = [r for r in agreement if r["sample"] == label and r["status"] == "misses"]
        for r in misses:
            reasons.append(f"{r['index']} of the data {_data_range(r)} outside the posterior "
                           f"90 % interval [{r['lower']:.4g}, {r['upper']:.4g}]")
        if reasons:
            failing[label] = reasons
    total = [sum(v[0] for v in coverage.values()), sum(v[1] for v in coverage.values())]
    return {"prob": prob, "coverage": {k: list(v) for k, v in coverage.items()},
            "coverage_total": total,
            "pareto_k_max": {k: max(v) for k, v in ks.items()},
            "pareto_k_bad": {k: sum(not x <= K_MAX for x in v) for k, v in ks.items()},
            "agreement": agreement, "failing": failing, "ok": not failing}


def _data_range(record) -> str:
    values = sorted({record[i] for i in INTERPOLATIONS})
    return " - ".join(f"{v:.4g}" for v in values)


def verdict_lines(verdict: dict | str) -> list[str]:
    """The verdict's warnings, one line per failing curve (for stderr); [] when ok."""
    verdict = json.loads(verdict) if isinstance(verdict, str) else verdict
    inside, n = verdict["coverage_total"]
    lines = []
    if verdict["failing"]:
        lines.append(f"bayesgran: warning: {len(verdict['failing'])} of "
                     f"{len(verdict['coverage'])} curve(s) fail the agreement checks "
                     f"({inside} of {n} sieve points inside their 90 % predictive band "
                     "overall):")
    for label, reasons in verdict["failing"].items():
        lines.append(f"  {label}: " + "; ".join(reasons))
    bad = {k: v for k, v in verdict["pareto_k_bad"].items() if v}
    if bad:
        worst = max(verdict["pareto_k_max"][k] for k in bad)
        lines.append(f"bayesgran: note: PSIS-LOO is unreliable (Pareto k > {K_MAX}, max "
                     f"{worst:.2f}) at {sum(bad.values())} sieve(s) of {len(bad)} curve(s): "
                     + ", ".join(bad))
    return lines
