"""The simulation check of a design: does the top-ranked candidate teach what it promised?

A design ranks candidate tests by their expected information gain (EIG) about a target.
The check (``benchmarks/design_check_*.py``) draws synthetic truths; for each it
calibrates a first programme, ranks the candidates from that posterior, then runs the
top- and the bottom-ranked candidate on the truth (simulated) and calibrates again. The
rows it writes, one per truth, hold the sd of the target before (``sd_before``) and, for
``top`` and ``bottom``, the candidate's predicted EIG (``predicted_eig``, its Monte Carlo
se ``predicted_eig_se``) and its realised contraction (``realised``), and where the
check sets it, the Laplace importance-sampling reference about the target
(``reference_is_eig``, :func:`~bayesgran.design.eig.laplace_is_eig`).
"""

from __future__ import annotations

import numpy as np

__all__ = ["contraction_summary"]


def _mean_se(values) -> tuple[float, float]:
    """Mean and its standard error (sd with ddof 1 over sqrt n; nan for one value)."""
    x = np.asarray(values, dtype=float)
    se = x.std(ddof=1) / np.sqrt(x.size) if x.size > 1 else np.nan
    return float(x.mean()), float(se)


def contraction_summary(rows) -> dict:
    """Predicted against realised contraction of a design's simulation check.

    The realised contraction of a candidate at one truth is ``ln(sd_before /
    sd_after)``, the sds of the target over the posterior draws before and after the
    candidate's data are added; for a Gaussian posterior its expectation is the EIG
    about the target. The predicted value is the design's Laplace EIG (nats).

    Parameters
    ----------
    rows : sequence of dict
        One per truth, each with ``top`` and ``bottom`` dicts holding ``predicted_eig``
        and ``realised`` (nats).

    Returns
    -------
    dict
        ``top`` and ``bottom``: the means over the truths of the predicted EIG
        (``predicted_mean``) and the realised contraction (``realised_mean``, its se
        ``realised_se``), and of realised minus predicted (``difference_mean``,
        ``difference_se``); ``top_minus_bottom_realised``: the mean and se of the top
        candidate's realised lead over the bottom one, the number of truths where it is
        positive (``truths_where_top_contracts_more``) and of ``truths``. The se are nan
        for a single truth. Where every row's candidate has ``reference_is_eig``, also
        its mean (``reference_is_mean``) and the means and se of realised minus it
        (``realised_minus_reference_is_mean``, ``_se``) and of the predicted EIG minus
        it (``predicted_minus_reference_is_mean``, ``_se``).

    Raises
    ------
    ValueError
        If ``rows`` is empty.
    """
    if not len(rows):
        raise ValueError("contraction_summary needs at least one truth")
    summary = {}
    for label in ("top", "bottom"):
        pred = np.array([r[label]["predicted_eig"] for r in rows], dtype=float)
        real = np.array([r[label]["realised"] for r in rows], dtype=float)
        real_mean, real_se = _mean_se(real)
        diff_mean, diff_se = _mean_se(real - pred)
        summary[label] = {"predicted_mean": float(pred.mean()), "realised_mean": real_mean,
                          "realised_se": real_se, "difference_mean": diff_mean,
                          "difference_se": diff_se}
        if all("reference_is_eig" in r[label] for r in rows):
            ref = np.array([r[label]["reference_is_eig"] for r in rows], dtype=float)
            summary[label]["reference_is_mean"] = float(ref.mean())
            for name, values in (("realised", real), ("predicted", pred)):
                mean, se = _mean_se(values - ref)
                summary[label][f"{name}_minus_reference_is_mean"] = mean
                summary[label][f"{name}_minus_reference_is_se"] = se
    gap = np.array([r["top"]["realised"] - r["bottom"]["realised"] for r in rows], dtype=float)
    gap_mean, gap_se = _mean_se(gap)
    summary["top_minus_bottom_realised"] = {
        "mean": gap_mean, "se": gap_se,
        "truths_where_top_contracts_more": int((gap > 0).sum()), "truths": len(gap)}
    return summary
