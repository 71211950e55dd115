"""Comparison of PSD models on the same sieve data with PSIS-LOO.

Pointwise terms are the sieving-order beta-binomial terms of the
Dirichlet-multinomial likelihood (one per sample and sieve, see
:mod:`bayesgran.inference.sieve`), so the LOO here is leave-one-sieve-out: how well
each model predicts the mass retained on a sieve, given the coarser sieves, from
the rest of the data. The Pareto-k diagnostic of each fit is reported; a model
with many k > 0.7 terms has an unreliable estimate (ArviZ's ``warning`` column).
Models are comparable only with the same likelihood and data, which this module
enforces by building every fit from one :class:`CalibrationSpec`. Beside LOO the table
gives each fit's agreement with the data (:mod:`.psd_checks`): ``coverage``, the share of
sieve points inside their 90 % predictive band, and ``indices_agree``, the share of the
checked grading indices whose 90 % interval reaches the sieve data's.

Where the fits were sampled by sequential Monte Carlo (``[sampler] method = "smc"``)
the same table has the log evidence of each model (its log marginal likelihood, mean
and sd over the SMC chains) and the log Bayes factor against the model with the
largest evidence (0 for that one, negative for the others). The two answer different
questions: PSIS-LOO how well a model predicts held-out sieves, the evidence how
probable the data are under the model averaged over its prior (so it also judges
the priors).
"""

from __future__ import annotations

import json
import warnings
from dataclasses import replace
from typing import Sequence

import numpy as np
import xarray as xr

from .._arviz import az
from ..interrupt import interrupted
from .calibrate import calibrate
from .psd_spec import CalibrationSpec
from .sampler import SamplerSettings

__all__ = ["compare_models", "compared_spec", "comparison_dataset", "with_evidence"]

_LOO_COLUMNS = ("rank", "elpd_loo", "p_loo", "elpd_diff", "weight", "se", "dse", "warning")
_EXTRA_COLUMNS = ("pareto_k_max", "coverage", "indices_agree", "log_evidence",
                  "log_evidence_sd", "log_bayes_factor")
_EVIDENCE = ("log_evidence: log marginal likelihood by SMC, mean over chains "
             "(log_evidence_sd: sd between chains); log_bayes_factor: log_evidence minus "
             "the largest one (nan where a model was not sampled by SMC)")


def comparison_dataset(table) -> xr.Dataset:
    """The comparison table as a Dataset on dim ``psd_model`` (for NetCDF storage).

    Keeps the ``az.compare`` columns and, when present, ``pareto_k_max`` and the
    evidence columns of :func:`with_evidence` (all on the natural-log scale).
    """
    columns = _LOO_COLUMNS + tuple(c for c in _EXTRA_COLUMNS if c in table)
    data = {col: ("psd_model", np.asarray(table[col]).astype(float if col != "warning" else int))
            for col in columns}
    ds = xr.Dataset(data, coords={"psd_model": list(table.index)})
    ds.attrs.update({"ic": "loo", "scale": str(table["scale"].iloc[0]),
                     "pointwise": "leave-one-sieve-out (sieving-order factorisation)"})
    if "log_evidence" in table:
        ds.attrs["evidence"] = _EVIDENCE
    return ds


def with_evidence(table, fits):
    """``table`` with the log evidence of every fit that SMC sampled (else unchanged).

    Columns ``log_evidence`` (mean over chains of ``sample_stats.log_marginal_likelihood``),
    ``log_evidence_sd`` (sd between chains, nan with one chain) and ``log_bayes_factor``
    (``log_evidence`` minus its largest value); nan for a fit without SMC.
    """
    lml = {name: fits[name].sample_stats["log_marginal_likelihood"].values
           for name in table.index if "log_marginal_likelihood" in fits[name].sample_stats}
    if not lml:
        return table
    table = table.copy()
    table["log_evidence"] = [lml[n].mean() if n in lml else np.nan for n in table.index]
    table["log_evidence_sd"] = [lml[n].std(ddof=1) if n in lml and lml[n].size > 1
                                else np.nan for n in table.index]
    table["log_bayes_factor"] = table["log_evidence"] - table["log_evidence"].max()
    return table


def _loo(fit):
    """PSIS-LOO of one fit, pointwise (for the stacking weights and the Pareto k)."""
    return az.loo(fit, pointwise=True, var_name="retained")


def compared_spec(spec: CalibrationSpec, name: str) -> CalibrationSpec:
    """The spec of model ``name`` in a comparison: the spec's priors are its own model's,
    the other models keep only the noise prior."""
    if name == spec.model:
        return spec
    return replace(spec, model=name,
                   priors={k: v for k, v in spec.priors.items() if k == "concentration"})


def compare_models(curves, models: Sequence[str], spec: CalibrationSpec = CalibrationSpec(),
                   sampler: SamplerSettings = SamplerSettings(), source: str | None = None):
    """Calibrate each PSD model on the same curves and rank them by PSIS-LOO.

    Returns
    -------
    table : pandas.DataFrame or None
        ``az.compare`` output (rank 0 = best expected log predictive density), with the
        largest Pareto k of each fit (``pareto_k_max``) and, when ``sampler`` runs SMC,
        the log evidence (:func:`with_evidence`); None when the run was interrupted
        (:mod:`bayesgran.interrupt`).
    fits : dict of str to InferenceData
        The posterior of every model; when interrupted, those sampled so far (the last
        one partial if the interrupt came while it sampled, left out if it came while it
        compiled or tuned).
    """
    if spec.likelihood != "dirichlet_multinomial":
        raise ValueError("model comparison uses the dirichlet_multinomial likelihood")
    if len(set(models)) < 2:
        raise ValueError(f"compare needs at least two different models, got {list(models)}")
    fits = {}
    for name in models:
        try:
            fits[name] = calibrate(curves, compared_spec(spec, name), sampler, source)
        except (KeyboardInterrupt, ValueError):
            # interrupted while a later model compiled or tuned (pm.sample raises
            # ValueError when no chain got past tuning): the models sampled so far stand
            if interrupted() is None or not fits:
                raise
            return None, fits
        if interrupted():
            return None, fits
    with warnings.catch_warnings():
        # high Pareto k is reported in the table's warning column, not as a warning
        warnings.simplefilter("ignore", UserWarning)
        loos = {name: _loo(fit) for name, fit in fits.items()}
        table = az.compare(loos, ic="loo")
    table["pareto_k_max"] = [float(loos[name].pareto_k.max()) for name in table.index]
    verdicts = {name: json.loads(fits[name].posterior.attrs["verdict"]) for name in table.index}
    table["coverage"] = [_share(verdicts[n]["coverage_total"]) for n in table.index]
    table["indices_agree"] = [_share(_agreeing(verdicts[n])) for n in table.index]
    return with_evidence(table, fits), fits


def _share(counts) -> float:
    """``inside / total`` of a ``(inside, total)`` pair (nan for none)."""
    return counts[0] / counts[1] if counts[1] else float("nan")


def _agreeing(verdict) -> tuple[int, int]:
    """(grading indices whose 90 % interval reaches the data's, indices checked)."""
    checked = [r for r in verdict["agreement"] if r["status"] != "undefined"]
    return sum(r["status"] == "brackets" for r in checked), len(checked)
