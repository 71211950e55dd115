"""Statistics of a recovery study on plain arrays (NumPy and SciPy only).

Simulation-based calibration (SBC; Talts et al. 2018, arXiv:1804.06788): when the
truth is drawn from the prior, data are simulated from the likelihood and the
posterior is exact, the rank of the truth among ``L`` independent posterior draws
is uniform on ``0 .. L``. A histogram of ranks over replicates that is U-shaped
(an overconfident posterior), hump-shaped (underconfident) or tilted (biased)
shows the calibration is off; :func:`uniformity_test` puts a p-value on it.

Coverage: the fraction of replicates whose central ``q`` posterior interval holds
the truth; under a calibrated posterior it is Binomial(N, q) / N
(:func:`binomial_interval`).
"""

from __future__ import annotations

import numpy as np
from scipy import stats

__all__ = ["thin", "sbc_rank", "rank_counts", "uniformity_test", "default_bins",
           "binomial_interval", "expected_band"]


def thin(draws: np.ndarray, n_keep: int) -> np.ndarray:
    """``n_keep`` posterior draws spread evenly over every chain.

    Parameters
    ----------
    draws : array (chain, draw)
        Posterior draws of one scalar parameter.
    n_keep : int
        Number of draws kept (``L``); at most ``chain * draw``. Chain ``c`` keeps
        ``n_keep // chain`` draws (the first ``n_keep % chain`` chains one more),
        equally spaced over its length, so consecutive kept draws are
        ``draw / (n_keep / chain)`` iterations apart.

    Returns
    -------
    array (n_keep,)
    """
    draws = np.asarray(draws, float)
    n_chain, n_draw = draws.shape
    if not 0 < n_keep <= n_chain * n_draw:
        raise ValueError(f"cannot keep {n_keep} of {n_chain} x {n_draw} posterior draws; "
                         "lower the SBC draws or sample more")
    per_chain = np.full(n_chain, n_keep // n_chain) + (np.arange(n_chain) < n_keep % n_chain)
    if per_chain.max() > n_draw:
        raise ValueError(f"cannot keep {per_chain.max()} of the {n_draw} draws of a chain")
    return np.concatenate([draws[c, np.linspace(0, n_draw - 1, k).round().astype(int)]
                           for c, k in enumerate(per_chain)])


def sbc_rank(truth: float, draws: np.ndarray) -> int:
    """Rank of the truth among posterior draws: how many draws lie below it (0 .. L)."""
    return int(np.sum(np.asarray(draws) < truth))


def default_bins(n_ranks: int, n_replicates: int) -> int:
    """The most histogram bins, dividing the ``n_ranks`` rank values evenly, with at
    least 5 replicates expected per bin (the chi-square rule of thumb); at least 2."""
    fits = [b for b in range(2, n_ranks + 1) if n_ranks % b == 0 and n_replicates / b >= 5]
    return max(fits, default=2)


def rank_counts(ranks: np.ndarray, n_ranks: int, bins: int) -> np.ndarray:
    """Histogram of ranks (values ``0 .. n_ranks - 1``) in ``bins`` equal bins.

    ``bins`` must divide ``n_ranks`` (= L + 1) so that every bin holds the same number
    of rank values and has the same probability under uniformity.
    """
    if n_ranks % bins:
        raise ValueError(f"{bins} bins do not divide the {n_ranks} rank values 0 .. "
                         f"{n_ranks - 1}; choose a divisor of {n_ranks}")
    ranks = np.asarray(ranks, int)
    if ranks.size and not (0 <= ranks.min() and ranks.max() < n_ranks):
        raise ValueError(f"ranks must lie in 0 .. {n_ranks - 1}")
    return np.bincount(ranks // (n_ranks // bins), minlength=bins)


def uniformity_test(counts: np.ndarray) -> tuple[float, float]:
    """Pearson chi-square test of equal bin probabilities.

    Returns ``(chi2, p_value)`` with ``bins - 1`` degrees of freedom; a small p-value
    (say < 0.01) says the ranks are not uniform, i.e. the posterior is miscalibrated.
    Both are NaN without any count (no replicate calibrated).
    """
    counts = np.asarray(counts, float)
    if not counts.sum():
        return float("nan"), float("nan")
    expected = counts.sum() / counts.size
    chi2 = float(np.sum((counts - expected) ** 2) / expected)
    return chi2, float(stats.chi2.sf(chi2, counts.size - 1))


def binomial_interval(successes: int, trials: int, level: float = 0.95) -> tuple[float, float]:
    """Clopper-Pearson (exact) interval of a binomial proportion, e.g. a coverage rate."""
    if trials == 0:
        return float("nan"), float("nan")
    ci = stats.binomtest(int(successes), int(trials)).proportion_ci(level, method="exact")
    return float(ci.low), float(ci.high)


def expected_band(n_replicates: int, bins: int, level: float = 0.99) -> tuple[float, float]:
    """Central ``level`` range of one bin's count when the ranks are uniform
    (Binomial(N, 1/bins)); the band drawn on SBC histograms."""
    dist = stats.binom(n_replicates, 1.0 / bins)
    return float(dist.ppf((1 - level) / 2)), float(dist.ppf((1 + level) / 2))
