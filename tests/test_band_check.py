"""Coverage of a predictive band and its reference distribution (inference/band_check)."""

import numpy as np
import pytest

from bayesgran.inference.band_check import band_coverage


def test_independent_points_cover_at_the_nominal_rate_with_a_binomial_spread():
    rng = np.random.default_rng(0)
    n = 400
    out = band_coverage(rng.standard_normal((500, n)), rng.standard_normal(n))
    # leave-one-out band of 499 draws: each replicate point is inside with probability
    # ~0.9, independently over the points, so the share is ~ Binomial(n, 0.9) / n
    assert out["reference_mean"] == pytest.approx(0.9, abs=0.005)
    assert np.std(out["reference"]) == pytest.approx(np.sqrt(0.9 * 0.1 / n), rel=0.15)
    assert out["observed"] == pytest.approx(0.9, abs=3 * np.sqrt(0.09 / n))


def test_a_curve_that_moves_as_one_is_wholly_inside_or_wholly_outside():
    rng = np.random.default_rng(1)
    level = rng.standard_normal((1000, 1))
    out = band_coverage(level * np.ones((1, 50)), np.full(50, 0.1))
    assert set(np.unique(out["reference"])) <= {0.0, 1.0}
    assert out["reference_mean"] == pytest.approx(0.9, abs=0.02)
    assert out["observed"] == 1.0 and out["p_low"] == 1.0
    assert out["reference_quantiles"] == [0.0, 1.0, 1.0]


def test_p_low_of_calibrated_curves_is_a_p_value_and_a_shifted_curve_gets_a_small_one():
    rng = np.random.default_rng(2)
    e1 = np.linspace(0.0, 0.2, 60)
    cov = np.exp(-np.abs(e1[:, None] - e1[None, :]) / 0.05) + 0.3  # OU plus a test effect
    chol = np.linalg.cholesky(cov + 1e-12 * np.eye(e1.size))

    def curves(k):
        return rng.standard_normal((k, e1.size)) @ chol.T

    p = np.array([band_coverage(curves(300), curves(1)[0])["p_low"] for _ in range(200)])
    for a in (0.1, 0.25, 0.5):  # P(p <= a) <= a, within 3 binomial sd of 200 draws
        assert np.mean(p <= a) <= a + 3 * np.sqrt(a * (1 - a) / p.size), a
    assert np.mean(p <= 0.5) > 0.3  # and not trivially large
    assert band_coverage(curves(300), curves(1)[0] + 3.0)["p_low"] < 0.05


def test_mismatched_shapes_are_refused():
    with pytest.raises(ValueError, match="replicates must be"):
        band_coverage(np.zeros((10, 4)), np.zeros(5))


@pytest.mark.parametrize("level", [0.05, 0.5, 0.95])
def test_leave_one_out_quantiles_are_numpys_quantiles_of_the_other_draws(level):
    from bayesgran.inference.band_check import _quantile_without_each

    values = np.random.default_rng(3).standard_normal((41, 7))
    values[5, 2] = values[9, 2]  # a tie
    expected = np.stack([np.quantile(np.delete(values, s, axis=0), level, axis=0)
                         for s in range(values.shape[0])])
    np.testing.assert_allclose(_quantile_without_each(values, level), expected, rtol=1e-12,
                               atol=1e-14)
