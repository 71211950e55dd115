"""The study file ``study.nc``: every replicate in one table, and the aggregates.

Per replicate (dims ``replicate`` and ``parameter``): the truth, posterior mean,
variance and quantiles, the SBC rank, whether the central 50 % / 90 % intervals
cover the truth, the posterior contraction ``1 - var_post / var_prior``, R-hat and
bulk ESS; per replicate: divergences, simulation failures, the largest R-hat, the
smallest ESS, wall time, status. Failed replicates (``failed == 1``) carry NaN and are
left out of every aggregate. So are the replicates whose sampler did not converge
(``converged == 0``: largest R-hat above :data:`STUCK_R_HAT` or more than
:data:`STUCK_DIVERGENT_SHARE` of the draws divergent): a stuck chain is a failed
calibration whose quantiles say nothing about the posterior, and counting it would
test the sampler, not the interval. They keep their values in the table, are counted
in the attrs (``n_unconverged``) and named by the summary and the report. Leaving
replicates out on a diagnostic can itself bias coverage, which is why the threshold is
a gross one (the strict limits, ``RHAT_MAX`` and ``ESS_MIN``, are only flagged).

Each replicate's ``source`` is the sha256 of the bayesgran source it ran under
(:func:`bayesgran.provenance.source_sha256`). SBC ranks and coverage assume one
calibration procedure; a study resumed after the code changed mixes several, so the
attrs (``source_versions``) and the summary name the replicates of each version.

Per parameter: coverage of the 50 % and 90 % intervals with the binomial standard
error, the exact (Clopper-Pearson) 95 % interval and the exact binomial test
against the nominal level; the SBC rank histogram (``rank_bin``) with its
chi-square uniformity test; the mean contraction; the bias (mean of posterior mean
minus truth) with its standard error. The prior variance comes from prior draws
(``prior_draws`` in the attrs, seeded from the study seed). The mean and the median
contraction both are kept: under a heavy-tailed prior (a LogNormal with sigma 1.5)
a replicate whose truth lies far in the tail can have a posterior variance above the
prior's, and a few such replicates pull the mean below zero.

Ranks are uniform only when every parameter's truth is drawn from the prior; with
fixed parameters (``fixed`` attr) the ranks and coverage are a check at those values.
"""

from __future__ import annotations

import json

import numpy as np
import xarray as xr
from scipy import stats

from .. import __version__
from .._arviz import ESS_MIN, RHAT_MAX
from ..provenance import PREFIX
from .replicate import StudyConfig, prior_rng, read_replicate, replicate_path, study_scene
from .sbc import binomial_interval, default_bins, rank_counts, uniformity_test

__all__ = ["summarise", "format_summary", "convergence_flags", "mixed_sources", "source_versions",
           "PRIOR_DRAWS", "STUCK_R_HAT", "STUCK_DIVERGENT_SHARE", "UNRECORDED"]

PRIOR_DRAWS = 20000
"""Prior draws behind the prior mean and variance (the contraction's reference)."""

STUCK_R_HAT = 1.1
"""Largest R-hat of a replicate that counts as converged (Gelman & Rubin's threshold)."""
STUCK_DIVERGENT_SHARE = 0.1
"""Largest share of divergent draws of a replicate that counts as converged."""

_UNITS = "as parameter_units"
UNRECORDED = "unrecorded"
"""``source`` of a replicate file written before the source hash was recorded."""


def _attrs(long_name: str, units: str = _UNITS) -> dict:
    return {"long_name": long_name, "units": units}


def _table(config: StudyConfig) -> xr.Dataset:
    """The replicate files stacked on dim ``replicate``, status and error as variables,
    and ``used``: calibrated and converged (the replicates of the aggregates)."""
    reps = [read_replicate(replicate_path(config.out_dir, i))
            for i in range(config.n_replicates)]
    table = xr.concat(reps, dim="replicate", coords="minimal", compat="override",
                      combine_attrs="override")
    failed = np.array([r.attrs["status"] != "ok" for r in reps])
    draws = config.sampler["draws"] * config.sampler["chains"]
    stuck = ((table["r_hat"].max("parameter") > STUCK_R_HAT)
             | (table["divergences"] > STUCK_DIVERGENT_SHARE * draws)).values & ~failed
    return table.assign(
        replicate=("replicate", np.arange(config.n_replicates)),
        failed=("replicate", failed.astype(np.int8),
                {"long_name": "calibration failed (1) or ran (0)", "units": "1"}),
        converged=("replicate", (~stuck).astype(np.int8),
                   {"long_name": f"0: the sampler ran and did not converge (R-hat > "
                                 f"{STUCK_R_HAT} or more than {STUCK_DIVERGENT_SHARE:.0%} of "
                                 "the draws divergent)",
                    "units": "1"}),
        used=("replicate", (~failed & ~stuck).astype(np.int8),
              {"long_name": "in the aggregates: calibrated and converged", "units": "1"}),
        error=("replicate", [r.attrs["error"] for r in reps], {"long_name": "failure message"}),
        source=("replicate", [r.attrs.get(f"{PREFIX}source_sha256_bayesgran", UNRECORDED)
                              for r in reps],
                {"long_name": "sha256 of the bayesgran source the replicate ran under"}))


def source_versions(study: xr.Dataset) -> dict[str, list[int]]:
    """The replicates of each bayesgran source version (first 12 hex digits of its
    hash, or :data:`UNRECORDED`), in the order they first appear."""
    out: dict[str, list[int]] = {}
    for i, source in zip(study["replicate"].values, study["source"].values):
        out.setdefault(str(source)[:12], []).append(int(i))
    return out


def _per_replicate(table: xr.Dataset, prior_var: xr.DataArray) -> xr.Dataset:
    truth = table["truth"]
    q = table["post_quantile"]
    ok = table["used"] == 1
    rank = (table["sbc_draws"] < truth).sum("sbc_draw").where(ok)
    cover = {level: ((q.sel(quantile=lo) <= truth) & (truth <= q.sel(quantile=hi)))
             .astype(float).where(ok)
             for level, lo, hi in ((50, 0.25, 0.75), (90, 0.05, 0.95))}
    return xr.Dataset({
        "rank": rank.assign_attrs(_attrs("SBC rank: thinned posterior draws below the truth",
                                         "count")),
        "covered_50": cover[50].assign_attrs(_attrs("central 50 % interval covers the truth",
                                                    "1")),
        "covered_90": cover[90].assign_attrs(_attrs("central 90 % interval covers the truth",
                                                    "1")),
        "contraction": (1.0 - table["post_var"] / prior_var).where(ok).assign_attrs(
            _attrs("posterior contraction 1 - var_post / var_prior", "1")),
        "r_hat_max": table["r_hat"].max("parameter").assign_attrs(
            _attrs("largest R-hat of the replicate", "1")),
        "ess_bulk_min": table["ess_bulk"].min("parameter").assign_attrs(
            _attrs("smallest bulk ESS of the replicate", "1"))})


def _coverage(covered: xr.DataArray, level: int) -> dict[str, xr.DataArray]:
    n = covered.notnull().sum("replicate")
    k = covered.sum("replicate")
    rate = k / n
    bounds = [binomial_interval(int(ki), int(ni)) for ki, ni in zip(k.values, n.values)]
    p_value = [stats.binomtest(int(ki), int(ni), level / 100).pvalue if ni else np.nan
               for ki, ni in zip(k.values, n.values)]
    dim = "parameter"
    label = f"central {level} % interval"
    return {f"coverage_{level}": rate.assign_attrs(_attrs(f"coverage of the {label}", "1")),
            f"coverage_{level}_se": np.sqrt(rate * (1 - rate) / n).assign_attrs(
                _attrs(f"binomial standard error of the {label} coverage", "1")),
            f"coverage_{level}_lower": xr.DataArray([b[0] for b in bounds], dims=dim,
                                                    attrs=_attrs("exact 95 % lower bound of "
                                                                 f"the {label} coverage", "1")),
            f"coverage_{level}_upper": xr.DataArray([b[1] for b in bounds], dims=dim,
                                                    attrs=_attrs("exact 95 % upper bound of "
                                                                 f"the {label} coverage", "1")),
            f"coverage_{level}_pvalue": xr.DataArray(
                p_value, dims=dim, attrs=_attrs(f"exact binomial test of {level} % coverage",
                                                "1"))}


def _sbc(rank: xr.DataArray, n_ranks: int, bins: int) -> dict[str, xr.DataArray]:
    counts, chi2, p = [], [], []
    for name in rank["parameter"].values:
        r = rank.sel(parameter=name).values
        c = rank_counts(r[np.isfinite(r)].astype(int), n_ranks, bins)
        stat, p_value = uniformity_test(c)
        counts.append(c)
        chi2.append(stat)
        p.append(p_value)
    width = n_ranks // bins
    return {"rank_counts": xr.DataArray(
                np.array(counts), dims=("parameter", "rank_bin"),
                coords={"rank_bin": np.arange(bins) * width},
                attrs=_attrs(f"replicates with rank in [rank_bin, rank_bin + {width})",
                             "count")),
            "sbc_chi2": xr.DataArray(chi2, dims="parameter",
                                     attrs=_attrs("chi-square statistic of rank uniformity",
                                                  "1")),
            "sbc_pvalue": xr.DataArray(p, dims="parameter",
                                       attrs=_attrs(f"p-value of rank uniformity (chi-square, "
                                                    f"{bins - 1} dof)", "1"))}


def summarise(config: StudyConfig, bins: int | None = None) -> xr.Dataset:
    """Read every replicate file of the study and build the ``study.nc`` Dataset.

    Parameters
    ----------
    bins : int, optional
        SBC histogram bins; a divisor of ``sbc_draws + 1``. Default: the most bins
        with at least 5 replicates expected in each (:func:`~bayesgran.study.sbc.default_bins`).
    """
    scene, adapter = study_scene(config)
    table = _table(config)
    prior = adapter.draw_prior(prior_rng(config.base_seed), PRIOR_DRAWS)
    prior_mean = xr.DataArray([prior[p].mean() for p in adapter.parameters], dims="parameter",
                              attrs=_attrs("prior mean (from prior draws)"))
    prior_var = xr.DataArray([prior[p].var() for p in adapter.parameters], dims="parameter",
                             attrs=_attrs("prior variance (from prior draws)",
                                          "square of parameter_units"))
    per = _per_replicate(table, prior_var)
    n_ok = int((table["failed"] == 0).sum())
    used = table["used"] == 1
    n_used = int(used.sum())
    n_ranks = config.sbc_draws + 1
    bins = bins or default_bins(n_ranks, n_used)
    error = (table["post_mean"] - table["truth"]).where(used)
    study = xr.merge([table, per, xr.Dataset({
        "prior_mean": prior_mean, "prior_var": prior_var,
        **_coverage(per["covered_50"], 50), **_coverage(per["covered_90"], 90),
        **_sbc(per["rank"], n_ranks, bins),
        "contraction_mean": per["contraction"].mean("replicate").assign_attrs(
            _attrs("mean posterior contraction over replicates", "1")),
        "contraction_median": per["contraction"].median("replicate").assign_attrs(
            _attrs("median posterior contraction over replicates", "1")),
        "bias": error.mean("replicate").assign_attrs(
            _attrs("mean of posterior mean minus truth")),
        "bias_se": (error.std("replicate", ddof=1) / np.sqrt(n_used)).assign_attrs(
            _attrs("standard error of the bias"))})], combine_attrs="override")
    unconverged = np.flatnonzero(table["converged"].values == 0)
    study.attrs = {}
    study.attrs.update({
        "result_kind": "recovery_study", "scene": scene.name, "scene_kind": scene.kind,
        "scene_file": config.scene_path, "description": scene.description,
        "input_sha256": json.dumps(dict(config.input_sha256)),
        "n_replicates": config.n_replicates, "n_ok": n_ok,
        "n_failed": config.n_replicates - n_ok, "n_used": n_used,
        "n_unconverged": int(unconverged.size),
        "unconverged_replicates": json.dumps([int(i) for i in unconverged]),
        "source_versions": json.dumps(source_versions(table)),
        "base_seed": config.base_seed,
        "sampler": json.dumps({**config.sampler, "cores": 1}),
        "sbc_draws": config.sbc_draws, "sbc_bins": bins, "prior_draws": PRIOR_DRAWS,
        "fixed": json.dumps(dict(config.fixed)),
        "divergences_total": int(table["divergences"].sum()),
        "replicates_with_divergences": int((table["divergences"] > 0).sum()),
        "simulation_failures_total": int(table["simulation_failures"].sum()),
        "wall_seconds_total": float(table["wall_seconds"].sum()),
        "wall_seconds_median": float(table["wall_seconds"].median()),
        "bayesgran_version": __version__})
    return study


def convergence_flags(study: xr.Dataset) -> dict[str, float]:
    """The calibrated replicates' worst diagnostics and how many miss the limits.

    Returns the largest R-hat and smallest bulk ESS over the replicates that ran,
    and the numbers of them with R-hat > ``RHAT_MAX`` or bulk ESS < ``ESS_MIN``
    (``bayesgran._arviz``). A stuck chain is written as status "ok"; this is
    where it shows.
    """
    ok = study["failed"] == 0
    r_hat, ess = study["r_hat_max"].where(ok), study["ess_bulk_min"].where(ok)
    return {"r_hat_max": float(r_hat.max()), "above_r_hat": int((r_hat > RHAT_MAX).sum()),
            "ess_min": float(ess.min()), "below_ess": int((ess < ESS_MIN).sum())}


def mixed_sources(attrs) -> str:
    """A warning naming the replicates of each bayesgran source version of a study
    (its attrs), when there are several; else ""."""
    versions = json.loads(attrs.get("source_versions", "{}"))
    if len(versions) < 2:
        return ""
    groups = "; ".join(f"{k}: replicates {', '.join(map(str, v))}" for k, v in versions.items())
    return (f"the replicates ran under {len(versions)} versions of the bayesgran source "
            f"({groups}): SBC ranks and coverage assume one; rerun the study in a fresh "
            "folder (or with --force) to test the current code")


def format_summary(study: xr.Dataset) -> str:
    """The study's per-parameter results and run facts as plain text (for a terminal)."""
    a = study.attrs
    lines = [f"{a['scene']}: {a['n_ok']} of {a['n_replicates']} replicates calibrated, "
             f"{a['divergences_total']} divergences in {a['replicates_with_divergences']} "
             f"replicates, {a['simulation_failures_total']} simulation failures, median "
             f"{a['wall_seconds_median']:.1f} s per replicate",
             *([f"left out of the aggregates, their sampler did not converge (R-hat > "
                f"{STUCK_R_HAT} or over {STUCK_DIVERGENT_SHARE:.0%} of the draws divergent): "
                f"replicates {', '.join(map(str, json.loads(a['unconverged_replicates'])))}; "
                f"aggregates over {a['n_used']} replicates"] if a["n_unconverged"] else []),
             *filter(None, [mixed_sources(a)]),
             "convergence: {above_r_hat} calibrated replicates with R-hat > {r}, largest "
             "{r_hat_max:.3g}; {below_ess} with bulk ESS < {e}, smallest {ess_min:.0f}".format(
                 r=RHAT_MAX, e=ESS_MIN, **convergence_flags(study)),
             f"{'parameter':<16}{'cover 50 %':>15}{'cover 90 %':>15}{'SBC p':>9}"
             f"{'contraction (median)':>22}{'bias':>12}"]
    for name in study["parameter"].values:
        s = study.sel(parameter=name)
        cover = "".join(f"{float(s[f'coverage_{q}']):>8.3f} +-{float(s[f'coverage_{q}_se']):.3f}"
                        for q in (50, 90))
        lines.append(f"{name:<16}{cover}{float(s['sbc_pvalue']):>9.3g}"
                     f"{float(s['contraction_mean']):>13.4f} ({float(s['contraction_median']):.4f})"
                     f"{float(s['bias']):>12.4g}")
    return "\n".join(lines)
