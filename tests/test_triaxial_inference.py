"""The constitutive model as a PyMC likelihood (issue 5): packing, Jacobian, failures."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("jax")

from bayesgran.constitutive import CHANGHE_ROCKFILL, PARAM_NAMES
from bayesgran.constitutive import model as cm
from bayesgran.errors import DataError, SceneError
from bayesgran.inference import triaxial as tx
from bayesgran.io.oedometer import OedometerTest
from bayesgran.io.triaxial import IsotropicTest, TriaxialTest, read_isotropic_csv, read_triaxial_csv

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
    assert np.isnan(prog.e_shear).all() and prog.e_init.tolist() == [0.6, 0.7]
    assert prog.axial_strain.tolist() == [0.03, 0.05]
    assert prog.drained.tolist() == [True, False]


def test_programme_refuses_missing_e_init_and_flat_curves():
    e1 = np.array([0.01, 0.02, 0.03])
    no_e = TriaxialTest("A", True, 100.0, e1, np.ones(3), eps_v=np.ones(3))
    with pytest.raises(DataError, match="gives neither of e_init .* and e_shear"):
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
def test_reverse_mode_vjp_is_the_forward_mode_jacobian_transposed():
    """make_vjp (the discrete adjoint, what the model's gradient uses) against J^T g of
    make_simulator (forward mode) on the 2-test programme with 5 free parameters, and 0
    (finite) where the step limit fails the simulation."""
    import jax

    prog = _small_programme()
    spec = _spec(free=("G0", "lam", "M", "N", "H0"))
    x = np.array([getattr(CHANGHE_ROCKFILL, n) for n in spec.free_in_order])
    g = np.random.default_rng(1).normal(size=(2,) + prog.mask.shape)
    y, failed, jac = (np.asarray(a) for a in jax.jit(tx.make_simulator(prog, spec))(x))
    assert failed == 0
    got = np.asarray(jax.jit(tx.simulator.make_vjp(prog, spec))(x, g))
    want = np.tensordot(g, jac, axes=3)
    np.testing.assert_allclose(got, want, rtol=1e-6, atol=1e-9 * np.abs(want).max())
    short = replace(spec, max_steps=5)
    assert np.asarray(jax.jit(tx.make_value(prog, short))(x)[1]) > 0
    np.testing.assert_array_equal(
        np.asarray(jax.jit(tx.simulator.make_vjp(prog, short))(x, g)), np.zeros(x.size))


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


def _lam_n(point, prog, spec):
    """lam and N at a model point: N sampled through e_lcl_ref (inference/lcl.py)."""
    lam = np.exp(point["lam_log__"])
    return lam, np.exp(point["e_lcl_ref_log__"]) * tx.lcl_reference(prog, spec) ** lam


def test_isotropic_term_is_the_icl():
    prog = _small_programme()
    spec = _spec(free=("lam", "N"))
    model = tx.build_triaxial_model(prog, spec)
    point = model.initial_point()
    lam, N = _lam_n(point, prog, spec)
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
    from bayesgran.inference.sampler import SamplerSettings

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
@pytest.mark.long
def test_numpyro_samples_from_the_laplace_start(monkeypatch):
    """numpyro runs the same model, starts at the Laplace draws and covariance, counts."""
    import pymc.sampling.jax as pmjax

    seen = {}

    def spy(name, function):
        def wrapped(*args, **kwargs):
            seen[name] = function(*args, **kwargs)
            return seen[name]
        return wrapped

    monkeypatch.setattr(tx.sampling, "laplace_start", spy("laplace", tx.laplace_start))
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
    from bayesgran.io.truth import read_truth

    truth = read_truth(DATA / "triaxial_truth.csv", "cambria_sand")
    assert truth["N"] == 96800.0 and truth["sd_rel_q"] == 0.02
    assert set(PARAM_NAMES) <= set(truth)
    with pytest.raises(DataError, match="no rows for material 'ballast'.*'cambria_sand'"):
        read_truth(DATA / "triaxial_truth.csv", "ballast")
    bad = tmp_path / "t.csv"
    bad.write_text("# provenance\nmaterial,parameter,value\nx,G0\n")
    with pytest.raises(DataError, match=r"line 3.*\(2 cells\)"):
        read_truth(bad, "x")
    bad.write_text('material,parameter,value\nx,G0,"1,5"\n')    # a quoted comma is one cell
    with pytest.raises(DataError, match=r"line 2.*'1,5' is not a finite number"):
        read_truth(bad, "x")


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


def test_isotropic_fit_gives_no_start_where_it_leaves_lam_open():
    """Isotropic compression to 2 MPa of a rockfill with p_ICL = 11 MPa (the design
    check's truth 2040/1), noise sd 0.002: the fit lands inside its bounds at lam = 1.7
    (the truth 0.178), its sd in ln lam 70, so no start values; to 20 MPa at the same
    noise lam is fixed to 0.11 in ln lam, and the fit is a start."""
    truth = dict(CHANGHE_ROCKFILL._asdict(), N=1.8448, lam=0.1781)
    short = _icl_programme(truth["N"], truth["lam"], 0.35, np.geomspace(50, 2000, 25),
                           noise=0.002)
    assert tx.isotropic_fit(short, _icl_spec(truth)) == {}
    far = _icl_programme(truth["N"], truth["lam"], 0.35, np.geomspace(50, 20000, 25),
                         noise=0.002)
    fit = tx.isotropic_fit(far, _icl_spec(truth))
    assert set(fit) == {"N", "lam"} and fit["lam"] == pytest.approx(truth["lam"], rel=0.3)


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
    start = tx.triaxial_start(prog, spec)      # N sampled through e_lcl_ref
    p_ref = tx.lcl_reference(prog, spec)
    assert set(start) == {"e_lcl_ref", "lam"} and start["lam"] == fit["lam"]
    assert start["e_lcl_ref"] == pytest.approx(fit["N"] * p_ref ** -fit["lam"], rel=1e-12)
    from pymc.model.fgraph import fgraph_from_model
    fgraph_from_model(model)                     # what compute_log_likelihood needs


def test_n_sampled_through_the_lcl_void_ratio_keeps_the_prior(monkeypatch):
    """N = e_lcl_ref (p_ref/pr)^lam with e_lcl_ref | lam ~ LogNormal(mu - lam L, sigma):
    the prior density in the sampled space equals that of N ~ LogNormal(mu, sigma)
    sampled directly (Jacobian 1 from (ln N, ln lam) to (ln e_lcl_ref, ln lam)), and
    prior draws of ln N are Normal(mu, sigma) whatever lam is."""
    import pymc as pm

    prog = _icl_programme(CHANGHE_ROCKFILL.N, CHANGHE_ROCKFILL.lam, 0.35,
                          np.geomspace(50, 20000, 15),
                          tests=_small_programme_tests(("D1200",)))
    spec = replace(_spec(free=("lam", "N", "G0")),
                   priors={"N": {"dist": "LogNormal", "mu": 0.69, "sigma": 0.5}})
    p_ref = tx.lcl_reference(prog, spec)
    p_all = np.concatenate([[1200.0], np.geomspace(50, 20000, 15)])
    assert p_ref == pytest.approx(np.exp(np.mean(np.log(p_all))), rel=0.05)   # 2 digits
    new = tx.build_triaxial_model(prog, spec)
    assert "e_lcl_ref" in new.named_vars and new["N"] in new.deterministics
    monkeypatch.setattr(tx.model, "lcl_reference", lambda prog, spec: None)
    old = tx.build_triaxial_model(prog, spec)
    assert "e_lcl_ref" not in old.named_vars and new["N"] not in old.free_RVs
    prior_new = new.compile_logp(vars=new.free_RVs)
    prior_old = old.compile_logp(vars=old.free_RVs)
    n_of = new.compile_fn(new.replace_rvs_by_values([new["N"]])[0], inputs=new.value_vars,
                          on_unused_input="ignore")
    shift = np.log(p_ref)
    for g0, lam, n in ((400.0, 0.2, 2.05), (150.0, 0.05, 0.8), (900.0, 1.3, 40.0)):
        noise = {k: v for k, v in old.initial_point().items() if k.startswith("sigma_")}
        point_old = {"G0_log__": np.log(g0), "lam_log__": np.log(lam), "N_log__": np.log(n),
                     **noise}
        point_new = {"G0_log__": np.log(g0), "lam_log__": np.log(lam),
                     "e_lcl_ref_log__": np.log(n) - lam * shift, **noise}
        assert prior_new(point_new) == pytest.approx(prior_old(point_old), abs=1e-10)
        assert n_of(point_new) == pytest.approx(n, rel=1e-12)
    lam_draws, n_draws = pm.draw([new["lam"], new["N"]], draws=20000, random_seed=3)
    ln_n = np.log(n_draws)
    assert np.mean(ln_n) == pytest.approx(0.69, abs=0.02)
    assert np.std(ln_n) == pytest.approx(0.5, abs=0.02)
    assert abs(np.corrcoef(ln_n, np.log(lam_draws))[0, 1]) < 0.03


# --- issue 13: e_shear, oedometer, noise scale, AR(1) residuals, held-out densities ----

def _oedometer(theta, k0, sigma_v, e0, noise=0.0, unloading=()):
    e = cm.oedometer_void_ratio(sigma_v, sigma_v[0], e0, k0, theta.N, theta.lam)
    e = e + noise * np.random.default_rng(11).standard_normal(e.size) * (np.arange(e.size) > 0)
    strain = (e0 - e) / (1.0 + e0)              # the reader's e = e0 - (1 + e0) strain
    un_sv = np.asarray(unloading, dtype=float)
    un_strain = strain[-1] - 0.001 * np.arange(1, un_sv.size + 1)
    return OedometerTest("OED1", sigma_v, strain, e0, un_sv, un_strain)


def _drained(name="D1", e1=None, **metadata):
    e1 = np.linspace(0.01, 0.1, 10) if e1 is None else e1
    return TriaxialTest(name, True, 400.0, e1, 100.0 * np.sqrt(e1), eps_v=0.01 * e1,
                        metadata=metadata)


def _ch_spec(free, **kw):
    fixed = {n: getattr(CHANGHE_ROCKFILL, n) for n in PARAM_NAMES if n not in free}
    return tx.TriaxialSpec(free=free, fixed=fixed, rtol=1e-8, atol=1e-10, **kw)


def test_programme_takes_e_shear_and_refuses_both_or_repeated_strains():
    prog = tx.programme([_drained("A", e_init=0.35), _drained("B", e_shear=0.3)])
    assert prog.from_shear.tolist() == [False, True]
    np.testing.assert_array_equal(prog.e_given, [0.35, 0.3])
    assert np.isnan(prog.e_init[1]) and np.isnan(prog.e_shear[0])
    with pytest.raises(DataError, match="gives both of e_init"):
        tx.programme([_drained(e_init=0.35, e_shear=0.3)])
    e1 = np.array([0.01, 0.02, 0.02, 0.03])
    with pytest.raises(DataError, match=r"does not increase at 0\.02 \(2 %, point 3.*"
                                        "merge_repeated"):
        tx.programme([_drained(e1=e1, e_init=0.35)])


@pytest.mark.slow
def test_e_shear_test_simulates_as_its_inverted_e_init_and_fails_above_the_lcl():
    import jax

    spec = _ch_spec(("N", "lam", "G0"))
    x = np.array([CHANGHE_ROCKFILL.G0, CHANGHE_ROCKFILL.lam, CHANGHE_ROCKFILL.N])
    e_init = cm.initial_void_ratio(0.3, 400.0, CHANGHE_ROCKFILL.N, CHANGHE_ROCKFILL.lam)
    y_shear, st = jax.jit(tx.make_forward(tx.programme([_drained(e_shear=0.3)]), spec))(x)
    y_init, _ = jax.jit(tx.make_forward(tx.programme([_drained(e_init=e_init)]), spec))(x)
    assert int(st[0]) == 0
    np.testing.assert_allclose(np.asarray(y_shear), np.asarray(y_init), rtol=1e-10, atol=1e-12)
    # 0.6 is below the LCL at 400 kPa (0.6185) for the table's N, above it for N = 1.9
    prog = tx.programme([_drained(e_shear=0.6)])
    sim = jax.jit(tx.make_simulator(prog, spec))
    assert int(jax.jit(tx.make_forward(prog, spec))(x)[1][0]) == 0
    low_n = np.array([x[0], x[1], 1.9])
    y, failed, jac = sim(low_n)
    assert float(failed) == 1 and int(jax.jit(tx.make_forward(prog, spec))(low_n)[1][0]) == 3
    assert np.all(np.isfinite(np.asarray(y))) and np.all(np.asarray(jac) == 0)
    # with N and lam fixed it is a data error naming the test
    with pytest.raises(DataError, match="test 'D1': e_shear = 0.7 at p0 = 400 kPa"):
        tx.build_triaxial_model(tx.programme([_drained(e_shear=0.7)]), _ch_spec(("G0",)))


def test_spec_refuses_unknown_residuals_and_k0():
    with pytest.raises(SceneError, match=r"triaxial.residuals.*\['iid', 'ar1'\]"):
        _ch_spec(("G0",), residuals="gp").check()
    with pytest.raises(SceneError, match="triaxial.k0"):
        _ch_spec(("G0",), k0=1.5).check()
    with pytest.raises(SceneError, match="not free"):
        _ch_spec(("G0",), priors={"ell_q": {"dist": "LogNormal", "mu": 0, "sigma": 1}}).check()
    _ch_spec(("G0",), residuals="ar1", k0=0.45,
             priors={"ell_q": {"dist": "LogNormal", "mu": 0, "sigma": 1}}).check()
    assert _ch_spec(("G0",)).k0_label == "jaky"


def _pointwise(model, name):
    fn = model.compile_fn(model.logp(vars=[model[name]], sum=False)[0],
                          inputs=model.value_vars, on_unused_input="ignore")
    return fn


def test_oedometer_term_is_the_k0_line_without_its_anchor():
    from scipy import stats

    sv = np.array([25.0, 50.0, 100.0, 200.0, 400.0, 800.0])
    k0 = 0.42
    oed = _oedometer(CHANGHE_ROCKFILL, k0, sv, 0.40, noise=0.002, unloading=(400.0, 100.0))
    prog = tx.programme([_drained(e_init=0.35)], oedometer=[oed])
    assert prog.oed_mask.sum() == 6 and prog.oed_unload_mask.sum() == 2
    # the unloading void ratios continue the strain-to-e map of the loading branch
    np.testing.assert_allclose(prog.oed_unload_e[0], oed.e0 - (1 + oed.e0) * (
        oed.unloading_axial_strain - oed.axial_strain[0]), rtol=1e-12)
    for spec_k0, expected_k0 in ((k0, k0), (None, cm.jaky_k0(CHANGHE_ROCKFILL.M))):
        spec = _ch_spec(("lam", "N"), k0=spec_k0)
        model = tx.build_triaxial_model(prog, spec)
        point = model.initial_point()
        lam, N = _lam_n(point, prog, spec)
        sigma_e = np.exp(point["sigma_e_log__"])
        e_model = cm.oedometer_void_ratio(sv[1:], sv[0], 0.40, expected_k0, N, lam)
        terms = _pointwise(model, "e_oed_obs")(point)
        np.testing.assert_allclose(terms, stats.norm.logpdf(oed.e[1:], e_model, sigma_e),
                                   rtol=1e-10)


@pytest.mark.slow
def test_oedometer_alone_starts_and_informs_n_and_lambda():
    import xarray as xr

    from bayesgran._arviz import az

    sv = np.geomspace(20.0, 6400.0, 12)
    k0 = cm.jaky_k0(CHANGHE_ROCKFILL.M)
    oed = _oedometer(CHANGHE_ROCKFILL, k0, sv, 0.40)
    prog = tx.programme([_drained(e_init=0.35)], oedometer=[oed])
    spec = _ch_spec(("lam", "N"))
    fit = tx.isotropic_fit(prog, spec)
    assert fit["N"] == pytest.approx(CHANGHE_ROCKFILL.N, rel=1e-5)
    assert fit["lam"] == pytest.approx(CHANGHE_ROCKFILL.lam, rel=1e-5)
    rng = np.random.default_rng(0)

    def ds(spread):
        data = {n: (("chain", "draw"), getattr(CHANGHE_ROCKFILL, n)
                    * np.exp(spread * rng.standard_normal((1, 200)))) for n in ("lam", "N")}
        data.update({s: (("chain", "draw"), np.full((1, 200), v)) for s, v in
                     (("sigma_q", 0.02), ("sigma_eps_v", 0.02), ("sigma_e", 0.002))})
        return xr.Dataset(data)

    r = tx.identification(az.InferenceData(posterior=ds(0.01), prior=ds(1.0)), prog, spec)
    assert "oedometer" in r["groups"] and "isotropic" not in r["groups"]
    oed_row = dict(zip(r["parameters"], r["contraction"][r["groups"].index("oedometer")]))
    assert oed_row["lam"] > 0.5 and oed_row["N"] > 0.5


@pytest.mark.slow
def test_noise_scale_is_the_largest_model_value_and_ar1_terms_are_the_joint_density():
    import jax
    from scipy import stats

    test = _small_programme_tests(("D1200",))[0]
    prog = tx.programme([test])
    for residuals in ("iid", "ar1"):
        spec = _spec(free=("G0", "H0"), residuals=residuals)
        model = tx.build_triaxial_model(prog, spec)
        point = model.initial_point()
        x = np.exp([point["G0_log__"], point["H0_log__"]])
        y = np.asarray(jax.jit(tx.make_forward(prog, spec))(x)[0])
        n = len(test)
        for channel, row, obs in (("q", 0, test.q_kPa), ("eps_v", 1, test.eps_v)):
            (value,) = model.replace_rvs_by_values([model[tx.NOISE[channel]]])
            sigma = model.compile_fn(value, inputs=model.value_vars,
                                     on_unused_input="ignore")(point)
            sd = sigma * np.max(np.abs(y[row, 0, :n]))
            terms = _pointwise(model, f"{channel}_obs")(point)
            r = obs - y[row, 0, :n]
            if residuals == "iid":
                np.testing.assert_allclose(terms, stats.norm.logpdf(r, 0, sd), rtol=1e-10)
                continue
            ell = np.exp(point[f"{tx.CORRELATION[channel]}_log__"])
            e1 = test.axial_strain
            cov = sd**2 * np.exp(-np.abs(e1[:, None] - e1[None, :]) / ell)
            assert terms.shape == (n,)
            assert terms.sum() == pytest.approx(stats.multivariate_normal.logpdf(r, cov=cov),
                                                abs=1e-9)


@pytest.mark.slow
def test_ar1_model_gradient_matches_finite_differences():
    prog = _small_programme(names=("D1200", "U1200"), iso=False)
    model = tx.build_triaxial_model(prog, _spec(free=("G0", "H0"), residuals="ar1"))
    logp, dlogp = model.compile_logp(), model.compile_dlogp()
    point = model.initial_point()
    grad = dlogp(point)
    for i, v in enumerate(model.value_vars):
        up, down = dict(point), dict(point)
        up[v.name] = point[v.name] + 1e-6
        down[v.name] = point[v.name] - 1e-6
        fd = (logp(up) - logp(down)) / 2e-6
        assert grad[i] == pytest.approx(fd, rel=1e-4, abs=1e-3), v.name
    assert {"ell_q", "ell_eps_v", "ell_u"} <= set(model.named_vars)


def _fake_posterior(spec, draws):
    import xarray as xr

    from bayesgran._arviz import az

    return az.InferenceData(posterior=xr.Dataset(
        {k: (("chain", "draw"), np.asarray(v, dtype=float)[None]) for k, v in draws.items()}))


@pytest.mark.slow
@pytest.mark.parametrize("residuals", ["iid", "ar1"])
def test_held_out_log_density_and_points_match_a_direct_computation(residuals):
    import jax
    from scipy import stats

    tests = _small_programme_tests(("D1200", "U1200"))
    tests = [replace(t, axial_strain=t.axial_strain[:8], q_kPa=t.q_kPa[:8],
                     eps_v=None if t.eps_v is None else t.eps_v[:8],
                     u_kPa=None if t.u_kPa is None else t.u_kPa[:8]) for t in tests]
    tests[1] = replace(tests[1], axial_strain=tests[1].axial_strain[:6], q_kPa=tests[1].q_kPa[:6],
                       u_kPa=tests[1].u_kPa[:6])
    prog = tx.programme(tests)
    spec = _spec(free=("G0", "H0"), residuals=residuals)
    draws = {"G0": [380.0, 400.0, 420.0], "H0": [0.33, 0.35, 0.37],
             "sigma_q": [0.02, 0.03, 0.025], "sigma_eps_v": [0.02, 0.04, 0.03],
             "sigma_u": [0.05, 0.02, 0.03], "ell_q": [0.01, 0.02, 0.05],
             "ell_eps_v": [0.03, 0.01, 0.02], "ell_u": [0.02, 0.02, 0.004]}
    idata = _fake_posterior(spec, draws)
    dens = tx.test_log_density(idata, prog, spec, n_draws=3)
    assert dens.shape == (3, 2)
    forward = jax.jit(tx.make_forward(prog, spec))
    for s in range(3):
        y = np.asarray(forward(np.array([draws["G0"][s], draws["H0"][s]]))[0])
        for t, test in enumerate(tests):
            n, e1 = len(test), test.axial_strain
            expected = 0.0
            for row, obs, (sig, ell) in ((0, test.q_kPa, ("sigma_q", "ell_q")),
                                         (1, test.eps_v if test.drained else test.u_kPa,
                                          ("sigma_eps_v", "ell_eps_v") if test.drained
                                          else ("sigma_u", "ell_u"))):
                sd = draws[sig][s] * np.max(np.abs(y[row, t, :n]))
                corr = (np.exp(-np.abs(e1[:, None] - e1[None, :]) / draws[ell][s])
                        if residuals == "ar1" else np.eye(n))
                expected += stats.multivariate_normal.logpdf(obs - y[row, t, :n],
                                                             cov=sd**2 * corr)
            assert dens[s, t] == pytest.approx(expected, abs=1e-8)
    pts = tx.predict_at_points(idata, prog, spec, n_draws=3, seed=2)
    assert pts["q"].dims == ("sample", "test", "point")
    assert np.isnan(pts["q_rep"].values[:, 1, 6:]).all()
    for s in range(3):
        y = np.asarray(forward(np.array([draws["G0"][s], draws["H0"][s]]))[0])
        np.testing.assert_allclose(pts["q"].values[s, 0], y[0, 0], rtol=1e-12)
        assert pts["scale_q"].values[s, 1] == pytest.approx(np.max(np.abs(y[0, 1, :6])))
