"""Test effects of the constitutive likelihood (issue 13): a scale factor per test and
channel, beta ~ N(0, tau^2), fitted for the tests of a run and integrated out for a
held-out test."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("jax")

from bayesgran.constitutive import CHANGHE_ROCKFILL, PARAM_NAMES
from bayesgran.errors import SceneError
from bayesgran.inference import triaxial as tx
from bayesgran.io.triaxial import read_triaxial_csv

DATA = Path(__file__).resolve().parents[1] / "data"


def _tests(n_points=8):
    tests = [t for t in read_triaxial_csv(DATA / "changhe_rockfill_triaxial.csv")
             if t.name in ("D1200", "U1200")]
    return [replace(t, axial_strain=t.axial_strain[:n_points], q_kPa=t.q_kPa[:n_points],
                    eps_v=None if t.eps_v is None else t.eps_v[:n_points],
                    u_kPa=None if t.u_kPa is None else t.u_kPa[:n_points]) for t in tests]


def _spec(residuals="ar1", test_effects=True):
    free = ("G0", "H0")
    fixed = {n: getattr(CHANGHE_ROCKFILL, n) for n in PARAM_NAMES if n not in free}
    return tx.TriaxialSpec(free=free, fixed=fixed, residuals=residuals,
                           test_effects=test_effects)


def _posterior(draws, betas=None, tests=()):
    import xarray as xr

    from bayesgran._arviz import az

    data = {k: (("chain", "draw"), np.asarray(v, dtype=float)[None]) for k, v in draws.items()}
    for name, values in (betas or {}).items():
        data[name] = (("chain", "draw", "test"), np.asarray(values, dtype=float)[None])
    coords = {"test": list(tests)} if betas else {}
    return az.InferenceData(posterior=xr.Dataset(data, coords=coords))


DRAWS = {"G0": [380.0, 420.0], "H0": [0.33, 0.37], "sigma_q": [0.03, 0.025],
         "sigma_eps_v": [0.04, 0.03], "sigma_u": [0.02, 0.03], "ell_q": [0.02, 0.05],
         "ell_eps_v": [0.01, 0.02], "ell_u": [0.02, 0.004], "tau_q": [0.15, 0.3],
         "tau_eps_v": [0.1, 0.05], "tau_u": [0.2, 0.25]}


def _channels(test):
    second = ("eps_v", test.eps_v) if test.drained else ("u", test.u_kPa)
    return ((0, "q", test.q_kPa), (1, *second))


def _density(obs, curve, e1, sd, ell):
    from scipy import stats

    cov = sd**2 * np.exp(-np.abs(e1[:, None] - e1[None, :]) / ell)
    return stats.multivariate_normal.logpdf(obs - curve, cov=cov)


def test_spec_names_the_between_test_sds_and_refuses_a_non_boolean():
    assert {"tau_q", "tau_eps_v", "tau_u"} <= set(_spec().noise_parameters)
    assert "tau_q" not in _spec(test_effects=False).noise_parameters
    with pytest.raises(SceneError, match="test_effects must be true or false"):
        replace(_spec(), test_effects="yes").check()


def test_adaptive_quadrature_finds_a_narrow_peak_far_from_zero():
    """A Gaussian of sd 1e-3 at beta = 0.7 (14 tau for tau = 0.05) (closed form sqrt(2 pi) sd) and a skewed
    integrand (Gamma-like in e^b: closed form Gamma(k) / rate^k)."""
    from scipy.special import gammaln

    tau = np.array([0.2, 0.05, 1.0])
    got = tx.predictive.log_integral_over_beta(lambda b: -0.5 * ((b - 0.7) / 1e-3) ** 2, tau)
    np.testing.assert_allclose(got, np.log(np.sqrt(2 * np.pi) * 1e-3), atol=1e-9)
    k, rate = 30.0, 25.0            # int exp(k b - rate e^b) db = Gamma(k) / rate^k
    got = tx.predictive.log_integral_over_beta(lambda b: k * b - rate * np.exp(b), np.array([0.3]))
    assert got[0] == pytest.approx(gammaln(k) - k * np.log(rate), abs=1e-6)


def test_centred_effects_sum_to_zero_with_marginal_sd_tau():
    z = np.random.default_rng(4).standard_normal((20000, 5))
    members = np.array([True, True, False, True, True])
    beta = np.array([tx.centred_effects(row, members, 0.3) for row in z])
    np.testing.assert_allclose(beta.sum(axis=1), 0.0, atol=1e-12)
    assert (beta[:, 2] == 0).all()
    np.testing.assert_allclose(beta[:, members].std(axis=0), 0.3, rtol=0.02)
    assert (tx.centred_effects(z[0], np.eye(5, dtype=bool)[1], 0.3) == 0).all()


@pytest.mark.slow
def test_likelihood_terms_are_the_residual_density_of_the_scaled_curve_with_exact_gradient():
    import jax

    tests = _tests()
    prog = tx.programme(tests)
    spec = _spec()
    model = tx.build_triaxial_model(prog, spec)
    point = model.initial_point()
    point["z_q"] = np.array([0.7, -1.2])
    point["z_eps_v"] = np.array([0.4, 0.0])
    point["z_u"] = np.array([0.0, 1.5])
    x = np.exp([point["G0_log__"], point["H0_log__"]])
    y = np.asarray(jax.jit(tx.make_forward(prog, spec))(x)[0])
    for channel in ("q", "eps_v", "u"):
        terms = model.compile_fn(model.logp(vars=[model[f"{channel}_obs"]], sum=False)[0],
                                 inputs=model.value_vars, on_unused_input="ignore")(point)
        tau = np.exp(point[f"tau_{channel}_log__"])
        (value,) = model.replace_rvs_by_values([model[tx.NOISE[channel]]])  # sigma / sqrt(ell)
        sigma = model.compile_fn(value, inputs=model.value_vars,
                                 on_unused_input="ignore")(point)
        ell = np.exp(point[f"{tx.CORRELATION[channel]}_log__"])
        expected = 0.0
        for t, test in enumerate(tests):
            for row, name, obs in _channels(test):
                if name != channel:
                    continue
                n = len(test)
                z = point[f"z_{channel}"]          # q: both tests (centred); eps_v, u: one
                beta = tau * np.sqrt(2.0) * (z[t] - z.mean()) if channel == "q" else 0.0
                sd = sigma * np.max(np.abs(y[row, t, :n]))
                expected += _density(obs, y[row, t, :n] * np.exp(beta), test.axial_strain,
                                     sd, ell)
        assert terms.sum() == pytest.approx(expected, abs=1e-8), channel

    logp, dlogp = model.compile_logp(), model.compile_dlogp()
    grad = dlogp(point)
    flat = np.concatenate([np.ravel(point[v.name]) for v in model.value_vars])
    sizes = [np.size(point[v.name]) for v in model.value_vars]

    def at(vec):
        out, i = {}, 0
        for v, k in zip(model.value_vars, sizes):
            out[v.name] = vec[i:i + k].reshape(np.shape(point[v.name]))
            i += k
        return out

    for i in range(flat.size):
        step = np.zeros(flat.size)
        step[i] = 1e-6
        fd = (logp(at(flat + step)) - logp(at(flat - step))) / 2e-6
        assert grad[i] == pytest.approx(fd, rel=1e-4, abs=1e-3), i
    assert {"tau_q", "z_q", "beta_q"} <= set(model.named_vars)


@pytest.mark.slow
@pytest.mark.long
def test_a_held_out_test_integrates_its_effect_and_a_fitted_test_keeps_its_own():
    """Gauss-Hermite against adaptive quadrature of the marginal density over beta."""
    import jax
    from scipy import integrate, stats

    tests = _tests()
    prog = tx.programme(tests)
    spec = _spec()
    forward = jax.jit(tx.make_forward(prog, spec))
    held = tx.test_log_density(_posterior(DRAWS), prog, spec, n_draws=2)
    betas = {"beta_q": [[0.1, -0.2], [0.05, 0.3]], "beta_eps_v": [[0.02, 0.0], [-0.1, 0.0]],
             "beta_u": [[0.0, 0.2], [0.0, -0.15]]}
    fitted = tx.test_log_density(_posterior(DRAWS, betas, prog.names), prog, spec, n_draws=2)
    for s in range(2):
        y = np.asarray(forward(np.array([DRAWS["G0"][s], DRAWS["H0"][s]]))[0])
        for t, test in enumerate(tests):
            n, e1 = len(test), test.axial_strain
            marginal, own = 0.0, 0.0
            for row, channel, obs in _channels(test):
                curve = y[row, t, :n]
                sd = DRAWS[tx.NOISE[channel]][s] * np.max(np.abs(curve))
                ell = DRAWS[tx.CORRELATION[channel]][s]
                tau = DRAWS[f"tau_{channel}"][s]

                def log_f(b):
                    return (_density(obs, curve * np.exp(b), e1, sd, ell)
                            + stats.norm.logpdf(b, 0.0, tau))

                grid = np.linspace(-8 * tau, 8 * tau, 40001)
                values = np.array([log_f(b) for b in grid])
                marginal += values.max() + np.log(integrate.trapezoid(
                    np.exp(values - values.max()), grid))
                own += _density(obs, curve * np.exp(betas[f"beta_{channel}"][s][t]), e1,
                                sd, ell)
            assert held[s, t] == pytest.approx(marginal, abs=1e-6)
            assert fitted[s, t] == pytest.approx(own, abs=1e-8)


@pytest.mark.slow
def test_replicates_of_a_new_test_spread_by_tau_and_a_fitted_test_by_its_beta():
    tests = _tests()
    prog = tx.programme(tests)
    spec = _spec(residuals="iid")
    n = 4000
    tiny = {k: np.full(n, v[0]) for k, v in DRAWS.items()}
    tiny.update(sigma_q=np.full(n, 1e-9), sigma_eps_v=np.full(n, 1e-9),
                sigma_u=np.full(n, 1e-9))
    new = tx.predict_at_points(_posterior(tiny), prog, spec, n_draws=n, seed=3)
    ratio = new["q_rep"].values[:, 0, -1] / new["q"].values[:, 0, -1]
    assert np.std(np.log(ratio)) == pytest.approx(DRAWS["tau_q"][0], rel=0.05)
    assert np.mean(np.log(ratio)) == pytest.approx(0.0, abs=0.02)
    betas = {"beta_q": np.tile([0.2, -0.1], (n, 1)), "beta_eps_v": np.zeros((n, 2)),
             "beta_u": np.zeros((n, 2))}
    own = tx.predict_at_points(_posterior(tiny, betas, prog.names), prog, spec, n_draws=n)
    ratio = own["q_rep"].values[:, :, -1] / own["q"].values[:, :, -1]
    np.testing.assert_allclose(ratio, np.exp([0.2, -0.1])[None].repeat(n, 0), rtol=1e-6)
