"""The constitutive model as a PyMC likelihood (issue 5): packing, Jacobian, failures."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("jax")

from bayesgran.constitutive import CHANGHE_ROCKFILL, PARAM_NAMES
from bayesgran.constitutive import model as cm
from bayesgran.errors import DataError, SceneError
from bayesgran.inference import triaxial as tx
from bayesgran.io_triaxial import IsotropicTest, TriaxialTest, read_isotropic_csv, read_triaxial_csv

DATA = Path(__file__).resolve().parents[1] / "data"


def _small_programme_tests(names):
    return [t for t in read_triaxial_csv(DATA / "changhe_rockfill_triaxial.csv")
            if t.name in names]


def _small_programme(names=("D1200", "U1200"), iso=True):
    tests = _small_programme_tests(names)
    isotropic = read_isotropic_csv(DATA / "changhe_rockfill_isotropic.csv") if iso else []
    return tx.programme(tests, isotropic)


def _spec(free=("G0", "M", "H0"), **kw):
    fixed = {n: getattr(CHANGHE_ROCKFILL, n) for n in PARAM_NAMES if n not in free}
    return tx.TriaxialSpec(free=free, fixed=fixed, **kw)


def test_programme_pads_and_masks():
    e1 = np.array([0.01, 0.02, 0.03])
    a = TriaxialTest("A", True, 100.0, e1, np.array([1.0, 2.0, 3.0]),
                     eps_v=np.array([0.001, 0.002, -0.001]), metadata={"e_init": 0.6})
    b = TriaxialTest("B", False, 200.0, np.array([0.01, 0.02, 0.03, 0.05]),
                     np.array([1.0, 2.0, 3.0, 4.0]), u_kPa=np.array([5.0, 6.0, 7.0, -8.0]),
                     metadata={"e_init": 0.7})
    prog = tx.programme([a, b])
    assert prog.mask.tolist() == [[True, True, True, False], [True, True, True, True]]
    assert prog.e1[0].tolist() == [0.01, 0.02, 0.03, 0.03]     # padded with the last strain
    assert prog.scale_second.tolist() == [0.002, 8.0]           # largest |observed|
    assert prog.axial_strain.tolist() == [0.03, 0.05]
    assert prog.drained.tolist() == [True, False]


def test_programme_refuses_missing_e_init_and_flat_curves():
    e1 = np.array([0.01, 0.02, 0.03])
    no_e = TriaxialTest("A", True, 100.0, e1, np.ones(3), eps_v=np.ones(3))
    with pytest.raises(DataError, match="has no e_init"):
        tx.programme([no_e])
    flat = TriaxialTest("F", True, 100.0, e1, np.ones(3), eps_v=np.zeros(3),
                        metadata={"e_init": 0.6})
    with pytest.raises(DataError, match="eps_v is zero at every point"):
        tx.programme([flat])
    iso = IsotropicTest(np.array([0.6, 0.5, 0.4]), np.array([10.0, 100.0, 1000.0]))
    ok = TriaxialTest("A", True, 100.0, e1, np.ones(3), eps_v=np.ones(3),
                      metadata={"e_init": 0.6})
    with pytest.raises(DataError, match="isotropic test .* has no e_init"):
        tx.programme([ok], [iso])


@pytest.mark.parametrize("kw, match", [
    ({"free": ("G0", "zeta")}, "unknown parameters"),
    ({"free": ("G0",), "fixed": {"G0": 1.0}}, "both free and fixed"),
    ({"free": ("G0",), "fixed": {}}, "neither free nor fixed"),
    ({"free": ("G0",), "priors": {"M": {"dist": "Normal", "mu": 1, "sigma": 1}}},
     "not free"),
])
def test_spec_refusals(kw, match):
    free = kw.pop("free")
    fixed = kw.pop("fixed", {n: 1.0 for n in PARAM_NAMES if n not in free and n != "zeta"})
    with pytest.raises(SceneError, match=match):
        tx.TriaxialSpec(free=free, fixed=fixed, **kw).check()


@pytest.mark.slow
def test_jacobian_matches_finite_differences():
    import jax

    prog = _small_programme()
    spec = _spec(free=("G0", "lam", "M", "N", "H0"), rtol=1e-10, atol=1e-12)
    sim = jax.jit(tx.make_simulator(prog, spec))
    x = np.array([getattr(CHANGHE_ROCKFILL, n) for n in spec.free_in_order])
    y, failed, jac = (np.asarray(a) for a in sim(x))
    assert failed == 0 and np.all(np.isfinite(jac))
    for i in range(x.size):
        h = 1e-6 * x[i]
        up, down = x.copy(), x.copy()
        up[i] += h
        down[i] -= h
        fd = (np.asarray(sim(up)[0]) - np.asarray(sim(down)[0])) / (2 * h)
        scale = np.abs(fd).max()
        # measured worst 3e-6 relative to the largest sensitivity
        assert np.max(np.abs(jac[..., i] - fd)) < 1e-4 * scale, spec.free_in_order[i]
    # the custom VJP (JAX samplers) is J^T g
    g = np.random.default_rng(0).normal(size=y.shape)
    vjp = jax.vjp(lambda v: tx.make_simulator(prog, spec)(v)[0], x)[1](g)[0]
    np.testing.assert_allclose(vjp, np.tensordot(g, jac, axes=3), rtol=1e-12)


@pytest.mark.slow
def test_model_gradient_matches_finite_differences_of_logp():
    prog = _small_programme()
    model = tx.build_triaxial_model(prog, _spec(free=("G0", "M", "H0", "n")))
    logp, dlogp = model.compile_logp(), model.compile_dlogp()
    point = model.initial_point()
    names = [v.name for v in model.value_vars]
    grad = dlogp(point)
    for i, name in enumerate(names):
        up, down = dict(point), dict(point)
        up[name] = point[name] + 1e-6
        down[name] = point[name] - 1e-6
        fd = (logp(up) - logp(down)) / 2e-6
        assert grad[i] == pytest.approx(fd, rel=1e-4, abs=1e-3), name
    # pointwise likelihood: one term per recorded point and channel
    assert model["q_obs"].shape.eval()[0] == prog.mask.sum()
    assert model["e_obs"].shape.eval()[0] == prog.iso_mask.sum()


@pytest.mark.slow
def test_failed_simulation_is_minus_inf_with_finite_gradient_and_counted():
    prog = _small_programme(iso=False)
    model = tx.build_triaxial_model(prog, _spec(max_steps=5))   # the step limit: status 1
    before = tx.failure_counts()
    point = model.initial_point()
    assert model.compile_logp()(point) == -np.inf
    grad = model.compile_dlogp()(point)
    assert np.all(np.isfinite(grad))
    after = tx.failure_counts()
    assert after["failures"] - before["failures"] == 2
    assert after["simulations"] - before["simulations"] == 2


def test_isotropic_term_is_the_icl():
    prog = _small_programme()
    model = tx.build_triaxial_model(prog, _spec(free=("lam", "N")))
    point = model.initial_point()
    lam, N = np.exp(point["lam_log__"]), np.exp(point["N_log__"])
    sigma_e = np.exp(point["sigma_e_log__"])
    from scipy import stats
    p, e = prog.iso_p[prog.iso_mask], prog.iso_e[prog.iso_mask]
    e_icl = cm.icl_void_ratio(p, cm.icl_pressure(0.35, N, lam), N, lam)
    expected = stats.norm.logpdf(e, e_icl, sigma_e).sum()
    term = model.compile_fn(model.logp(vars=[model["e_obs"]]), inputs=model.value_vars,
                            on_unused_input="ignore")
    assert term(point) == pytest.approx(expected, rel=1e-10)


def test_laplace_covariance_stays_positive_definite():
    """Clipped curvatures: a flat, a negative, a huge and a NaN direction."""
    from scipy.linalg import cholesky

    rng = np.random.default_rng(0)
    q, _ = np.linalg.qr(rng.standard_normal((5, 5)))
    curvature = np.array([1e-3, -5.0, 1e17, 1e3, 4.0])
    hess = (q * curvature) @ q.T
    hess[0, 1] += 1e-9                                  # finite differences: not symmetric
    with pytest.raises(np.linalg.LinAlgError):          # what the unclipped one gave
        cholesky((q / np.maximum(curvature, 1.0)) @ q.T, lower=True)
    cov, chol = tx.laplace_covariance(hess)
    cholesky(cov, lower=True)
    np.testing.assert_allclose(chol @ chol.T, cov, rtol=0, atol=1e-12)
    # (the 1e17 direction's round-off, ~10 per entry, blurs the small curvatures)
    eig = np.sort(np.linalg.eigvalsh(cov))
    assert eig[0] == pytest.approx(1e-10, rel=1e-6) and eig[-1] <= 1.0 + 1e-12
    assert np.all(eig > 0)
    hess[2, 3] = hess[3, 2] = np.nan
    assert np.all(np.isfinite(tx.laplace_covariance(hess)[0]))


def _short_run(nuts_sampler, draws, chains, seed):
    """A short NUTS run on one drained test with G0 and H0 free."""
    from bayesgran.inference.calibrate import SamplerSettings

    prog = _small_programme(names=("D1200",), iso=False)
    model = tx.build_triaxial_model(prog, _spec(free=("G0", "H0")))
    sampler = SamplerSettings(draws=draws, tune=draws, chains=chains, cores=1,
                              progressbar=False, random_seed=seed)
    return tx.sample_triaxial(model, sampler, nuts_sampler)


@pytest.mark.slow
def test_short_nuts_run_counts_simulations_per_draw():
    idata = _short_run("pymc", draws=30, chains=1, seed=3)
    ss = idata.sample_stats
    assert int(ss.simulations.sum()) >= 30            # at least one per draw
    # every draw's count is its trajectory length (+ the one at the start): n_steps
    assert np.all(ss.simulations.values >= ss.n_steps.values)
    assert int(ss.simulation_failures.sum()) == 0
    # the total adds the Laplace start and the tuning draws
    assert ss.attrs["simulations_total"] > int(ss.simulations.sum()) + ss.attrs["map_evaluations"]
    assert ss.attrs["map_converged"] == 1
    post = idata.posterior
    assert abs(float(post.G0.mean()) - 400.0) < 4 * float(post.G0.std()) + 10


@pytest.mark.slow
def test_numpyro_samples_from_the_laplace_start(monkeypatch):
    """numpyro runs the same model, starts at the Laplace draws and covariance, counts."""
    import pymc.sampling.jax as pmjax

    seen = {}

    def spy(name, function):
        def wrapped(*args, **kwargs):
            seen[name] = function(*args, **kwargs)
            return seen[name]
        return wrapped

    monkeypatch.setattr(tx, "laplace_start", spy("laplace", tx.laplace_start))
    monkeypatch.setattr(pmjax, "_get_batched_jittered_initial_points",
                        spy("numpyro", pmjax._get_batched_jittered_initial_points))
    idata = _short_run("numpyro", draws=40, chains=2, seed=5)
    # the chains start where laplace_start put them: PyMC's default jitter would add
    # U(-1, 1) to each unconstrained coordinate (hundreds of posterior sds here)
    starts = seen["laplace"][0]
    for k, name in enumerate(starts[0]):
        np.testing.assert_allclose(seen["numpyro"][k], [s[name] for s in starts], rtol=1e-12)
    ss = idata.sample_stats
    assert ss.attrs["nuts_sampler"] == "numpyro"
    # counted by the debug callback: the start, then every leapfrog step of 2 x 80 draws
    assert ss.attrs["simulations_total"] >= ss.attrs["map_evaluations"] + 160
    assert ss.attrs["simulation_failures_total"] == 0
    # with the identity as the starting mass matrix the first draws ran at tree depth 10
    assert float(ss.n_steps.mean()) < 32
    assert set(idata.log_likelihood.data_vars) >= {"q_obs", "eps_v_obs"}
    post = idata.posterior
    assert post.sizes["chain"] == 2 and post.sizes["draw"] == 40
    for name in ("G0", "H0"):
        truth = getattr(CHANGHE_ROCKFILL, name)
        assert abs(float(post[name].mean()) - truth) < 4 * float(post[name].std()) + 0.02 * truth


def test_read_truth(tmp_path):
    truth = tx.read_truth(DATA / "triaxial_truth.csv", "cambria_sand")
    assert truth["N"] == 96800.0 and truth["sd_rel_q"] == 0.02
    assert set(PARAM_NAMES) <= set(truth)
    with pytest.raises(DataError, match="no rows for material 'ballast'"):
        tx.read_truth(DATA / "triaxial_truth.csv", "ballast")
    bad = tmp_path / "t.csv"
    bad.write_text("material,parameter,value\nx,G0\n")
    with pytest.raises(DataError, match="row 2"):
        tx.read_truth(bad, "x")


@pytest.mark.slow
def test_identification_per_test_group():
    import xarray as xr

    from bayesgran._arviz import az

    prog = _small_programme()
    spec = _spec(free=("G0", "lam", "M", "N", "H0"))
    rng = np.random.default_rng(0)
    truth = {n: getattr(CHANGHE_ROCKFILL, n) for n in spec.free_in_order}

    def ds(spread):
        data = {n: (("chain", "draw"), v * np.exp(spread * rng.standard_normal((1, 400))))
                for n, v in truth.items()}
        data.update({s: (("chain", "draw"), np.full((1, 400), 0.02))
                     for s in ("sigma_q", "sigma_eps_v", "sigma_u")})
        data["sigma_e"] = (("chain", "draw"), np.full((1, 400), 0.002))
        return xr.Dataset(data)

    idata = az.InferenceData(posterior=ds(0.01), prior=ds(1.0))
    r = tx.identification(idata, prog, spec)
    assert r["groups"] == ["D1200", "U1200", "all drained", "all undrained", "isotropic",
                           "all"]
    c = dict(zip(r["groups"], np.array(r["contraction"])))
    assert np.all((c["all"] >= 0) & (c["all"] <= 1))
    iso = dict(zip(r["parameters"], c["isotropic"]))
    assert iso["G0"] == pytest.approx(0, abs=1e-12) and iso["M"] == pytest.approx(0, abs=1e-12)
    assert iso["lam"] > 0.5                  # 15 points of e(p) at sd 0.002 pin lambda
    # more data never identifies less
    assert np.all(c["all"] >= c["D1200"] - 1e-12) and np.all(c["all"] >= c["isotropic"] - 1e-12)
    assert r["posterior_log_contraction"] == pytest.approx([1 - 1e-4] * 5, abs=1e-3)


def _icl_programme(N, lam, e_init, p, noise=0.0, tests=None):
    """Isotropic void ratios on the ICL through ``e_init`` at ``p`` (kPa), plus
    N(0, noise) (seed 9); with ``tests`` (default: one dummy drained test)."""
    e = cm.icl_void_ratio(p, cm.icl_pressure(e_init, N, lam), N, lam)
    e = e + noise * np.random.default_rng(9).standard_normal(p.size)
    tests = tests or [TriaxialTest("A", True, 100.0, np.array([0.01, 0.02, 0.03]),
                                   np.ones(3), eps_v=np.ones(3), metadata={"e_init": e_init})]
    return tx.programme(tests, [IsotropicTest(e, p, metadata={"e_init": e_init})])


def _icl_spec(truth):
    return tx.TriaxialSpec(free=("N", "lam"), fixed={
        n: truth[n] for n in PARAM_NAMES if n not in ("N", "lam")})


def test_isotropic_fit_recovers_the_icl_of_exact_data():
    from bayesgran.constitutive import CAMBRIA_SAND

    for truth, e_init, p in ((CHANGHE_ROCKFILL, 0.35, np.geomspace(50, 4000, 15)),
                             (CAMBRIA_SAND, 0.52, np.geomspace(500, 70000, 15))):
        prog = _icl_programme(truth.N, truth.lam, e_init, p)
        fit = tx.isotropic_fit(prog, _icl_spec(truth._asdict()))
        assert fit["N"] == pytest.approx(truth.N, rel=1e-4)
        assert fit["lam"] == pytest.approx(truth.lam, rel=1e-5)


def test_isotropic_fit_gives_no_start_where_the_icl_is_a_ridge():
    """Tests far below p_ICL fix only lam / p_ICL: no start values, not a runaway fit
    (recovery replicate 9 of the rockfill study: N = 3.04, lam = 0.211, p_ICL = 28 MPa)."""
    truth = dict(CHANGHE_ROCKFILL._asdict(), N=3.0430994613399847, lam=0.21139293461394143)
    prog = _icl_programme(truth["N"], truth["lam"], 0.35, np.geomspace(50, 4000, 15),
                          noise=0.0028)
    assert tx.isotropic_fit(prog, _icl_spec(truth)) == {}


def test_start_values_do_not_touch_the_model():
    """The ICL start goes to the optimiser, not to model.set_initval: PyMC's
    log-likelihood computation after sampling refuses models with set initial values.
    (An isotropic test that reaches p_ICL: the shipped one stops below it, on the ICL
    ridge, where isotropic_fit gives no start values.)"""
    prog = _icl_programme(CHANGHE_ROCKFILL.N, CHANGHE_ROCKFILL.lam, 0.35,
                          np.geomspace(50, 20000, 15),
                          tests=_small_programme_tests(("D1200",)))
    spec = _spec(free=("lam", "N", "G0"))
    model = tx.build_triaxial_model(prog, spec)
    assert all(v is None for v in model.rvs_to_initial_values.values())
    fit = tx.isotropic_fit(prog, spec)
    assert set(fit) == {"N", "lam"}
    from pymc.model.fgraph import fgraph_from_model
    fgraph_from_model(model)                     # what compute_log_likelihood needs
