"""AR(1) (Ornstein-Uhlenbeck in axial strain) residuals of the constitutive likelihood."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from bayesgran.inference import residuals as rs

# two tests of uneven strain steps (fractions), flattened in test order
E1 = [np.array([0.0005, 0.001, 0.0031, 0.004, 0.0125, 0.03, 0.031]),
      np.array([0.002, 0.0021, 0.01, 0.05, 0.2])]
FIRST = np.concatenate([np.arange(e.size) == 0 for e in E1])
D_E1 = np.concatenate([np.diff(e, prepend=e[0]) for e in E1])
SD = np.concatenate([np.full(E1[0].size, 3.0), np.full(E1[1].size, 0.02)])


def _exact(r, ell, sd_per_test):
    """Sum of the multivariate normal log densities, exponential covariance."""
    out, start = 0.0, 0
    for e, s in zip(E1, sd_per_test):
        cov = s * s * np.exp(-np.abs(e[:, None] - e[None, :]) / ell)
        out += stats.multivariate_normal.logpdf(r[start:start + e.size], cov=cov)
        start += e.size
    return out


@pytest.mark.parametrize("ell", [0.0008, 0.01, 0.3])
def test_conditional_terms_sum_to_the_joint_gaussian_density(ell):
    r = np.random.default_rng(1).normal(size=FIRST.size) * SD
    terms = rs.ar1_log_terms(r, D_E1, FIRST, ell, SD)
    assert terms.shape == r.shape
    assert terms.sum() == pytest.approx(_exact(r, ell, (3.0, 0.02)), abs=1e-9)


def test_short_correlation_gives_the_independent_density():
    r = np.random.default_rng(2).normal(size=FIRST.size) * SD
    iid = stats.norm.logpdf(r, scale=SD)
    np.testing.assert_allclose(rs.ar1_log_terms(r, D_E1, FIRST, 1e-7, SD), iid, rtol=1e-13)
    np.testing.assert_allclose(rs.ar1_log_terms(r, D_E1, FIRST, None, SD), iid, rtol=1e-13)


def test_gradient_matches_central_differences():
    jax = pytest.importorskip("jax")
    jax.config.update("jax_enable_x64", True)
    jnp = jax.numpy
    r = np.random.default_rng(3).normal(size=FIRST.size) * SD

    def logp(v):      # v = (ln ell, ln s_1, ln s_2, model shift of test 1)
        sd = jnp.where(FIRST.cumsum() == 1, jnp.exp(v[1]), jnp.exp(v[2]))
        res = jnp.asarray(r) - jnp.where(FIRST.cumsum() == 1, v[3], 0.0)
        return rs.ar1_log_terms(res, D_E1, FIRST, jnp.exp(v[0]), sd, jnp).sum()

    v = np.array([np.log(0.01), np.log(2.5), np.log(0.03), 0.4])
    grad = np.asarray(jax.grad(logp)(jnp.asarray(v)))
    for i in range(v.size):
        h = 1e-6
        up, down = v.copy(), v.copy()
        up[i] += h
        down[i] -= h
        fd = (float(logp(up)) - float(logp(down))) / (2 * h)
        assert grad[i] == pytest.approx(fd, rel=1e-6, abs=1e-8), i
    # and the value is the joint density
    assert float(logp(v)) == pytest.approx(
        _exact(r - np.where(FIRST.cumsum() == 1, 0.4, 0.0), 0.01, (2.5, 0.03)), abs=1e-9)


def test_ou_paths_have_the_exponential_covariance():
    e1 = np.array([0.0, 0.001, 0.004, 0.02, 0.1])
    paths = rs.ou_path(e1, 0.01, np.full(40000, 2.0), np.random.default_rng(4))
    assert paths.shape == (40000, 5)
    cov = np.cov(paths.T)
    expected = 4.0 * np.exp(-np.abs(e1[:, None] - e1[None, :]) / 0.01)
    np.testing.assert_allclose(cov, expected, atol=0.1)          # 40000 draws: se ~0.03
    iid = rs.ou_path(e1, None, np.full(3, 2.0), np.random.default_rng(4))
    assert iid.shape == (3, 5)
