"""How many of a curve's points a predictive band holds, and how many it should.

A held-out test is one draw of a whole curve. Its residuals are correlated along the
strain axis and a between-test effect moves all its points together, so even under a
calibrated predictive the share of its points inside the central 90 % band is not
near 0.9: most replicated curves lie wholly inside (share ~1) and a few, drawn in the
tails of the test effect or of a long residual excursion, lie largely outside. The
mean share is about 0.9; the share of one test is spread widely about it.

:func:`band_coverage` therefore returns, besides the observed share, its reference
distribution: the share of each predictive replicate's points inside the band of the
other replicates (leave-one-out, so a replicate is not judged by a band it helped to
make). The observed share is then read against that distribution (a posterior
predictive check of the coverage statistic): ``p_low``, the share of replicates
covered as poorly or worse, is the probability that a calibrated band holds this few
of a test's points. A small ``p_low`` says the band is too narrow for the test; under a
calibrated model ``P(p_low <= a) <= a`` (a one-sided p-value: the many replicates
covered wholly tie at 1, so it is not uniform).
"""

from __future__ import annotations

import numpy as np

__all__ = ["band_coverage"]


def _inside(values, lo, hi):
    return (values >= lo) & (values <= hi)


def _quantile_without_each(values, level: float) -> np.ndarray:
    """(draws, points): the ``level`` quantile of each point's values without draw s, for
    every s; NumPy's default (linear) quantile of the other draws, from one sort."""
    n = values.shape[0]
    order = np.argsort(values, axis=0)
    ordered = np.take_along_axis(values, order, axis=0)
    rank = np.empty_like(order)
    np.put_along_axis(rank, order, np.broadcast_to(np.arange(n)[:, None], order.shape), axis=0)
    h = level * (n - 2)                      # position among the n - 1 others
    k = int(np.floor(h))

    def other(j):                            # the j-th smallest of the others (j <= n - 2)
        return np.where(j < rank, ordered[j], ordered[j + 1])

    low = other(k)
    return low + (h - k) * (other(min(k + 1, n - 2)) - low)


def band_coverage(replicates, observed, prob: float = 0.9) -> dict:
    """Observed and reference coverage of the central ``prob`` predictive band of a curve.

    Parameters
    ----------
    replicates : array (draws, points)
        Posterior predictive replicates of the curve's points (any units, as
        ``observed``); several channels of one test may be concatenated along points.
    observed : array (points,)
        The measured values.
    prob : float
        Central probability of the band.

    Returns
    -------
    dict
        ``observed``: share of the measured points inside the band of all replicates
        (``inside``: whether each is);
        ``reference``: (draws,) share of each replicate's points inside the band of the
        others; ``p_low``: share of the reference at or below the observed share;
        ``reference_mean`` and ``reference_quantiles`` (5, 50, 95 %).
    """
    rep = np.asarray(replicates, dtype=float)
    obs = np.asarray(observed, dtype=float)
    if rep.ndim != 2 or rep.shape[1] != obs.size or rep.shape[0] < 3:
        raise ValueError(f"replicates must be (draws >= 3, {obs.size}) for {obs.size} "
                         f"observed points, got {rep.shape}")
    q = [(1 - prob) / 2, (1 + prob) / 2]
    lo, hi = np.quantile(rep, q, axis=0)
    inside = _inside(obs, lo, hi)
    share = float(inside.mean())
    lo_s, hi_s = (_quantile_without_each(rep, level) for level in q)
    reference = _inside(rep, lo_s, hi_s).mean(axis=1)
    return {"observed": share, "inside": inside, "reference": reference,
            "p_low": float(np.mean(reference <= share)),
            "reference_mean": float(reference.mean()),
            "reference_quantiles": np.quantile(reference, [0.05, 0.5, 0.95]).tolist()}
