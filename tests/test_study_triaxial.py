"""The recovery-study adapter of triaxial scenes: prior draws, simulation, failures."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("jax")

from bayesgran.constitutive import model as cm
from bayesgran.errors import SimulationError
from bayesgran.kinds import load_data
from bayesgran.scene import load_scene
from bayesgran.study.triaxial import TriaxialAdapter

SCENE = Path(__file__).resolve().parents[1] / "models" / "recover_rockfill_triaxial.toml"
TABLE_8_1 = {"G0": 400.0, "lam": 0.2, "M": 1.59, "N": 2.05, "e_cs_ref": 0.59, "m": 0.3,
             "d0": 1.5, "n": 1.0, "H0": 0.35}


@pytest.fixture(scope="module")
def adapter():
    scene = load_scene(SCENE)
    return TriaxialAdapter.from_scene(scene, load_data(scene))


def _truth(**noise):
    base = {"sigma_q": 0.0, "sigma_eps_v": 0.0, "sigma_u": 0.0, "sigma_e": 0.0}
    return {**TABLE_8_1, **base, **noise}


def test_parameters_are_the_free_ones_and_the_noise_of_each_channel(adapter):
    assert adapter.parameters == (*TABLE_8_1, "sigma_q", "sigma_eps_v", "sigma_u", "sigma_e")
    assert adapter.units["G0"] == "1" and set(adapter.units) == set(adapter.parameters)


def test_prior_draws_follow_the_scene_priors(adapter):
    draws = adapter.draw_prior(np.random.default_rng(0), 4000)
    log_g0 = np.log(draws["G0"])      # scene: LogNormal(5.99, 0.2)
    assert abs(log_g0.mean() - 5.99) < 0.02 and abs(log_g0.std() - 0.2) < 0.01
    m = draws["M"]                    # TruncatedNormal(1.59, 0.05) in [0.9, 2.0]
    assert abs(m.mean() - 1.59) < 0.005 and abs(m.std() - 0.05) < 0.004


@pytest.mark.slow
def test_noise_free_simulation_is_the_model_and_noise_has_its_scale(adapter):
    rng = np.random.default_rng(1)
    clean_tests, clean_iso, _ = adapter.simulate(_truth(), rng)
    # the shipped curves are the same truth plus 2 % noise: within a few sds of it
    for clean, shipped in zip(clean_tests, adapter.tests):
        assert np.max(np.abs(clean.q_kPa - shipped.q_kPa)) < 0.1 * np.max(np.abs(clean.q_kPa))
        assert clean.axial_strain is shipped.axial_strain or np.array_equal(
            clean.axial_strain, shipped.axial_strain)
    iso = adapter.isotropic[0]
    p_icl = cm.icl_pressure(iso.metadata["e_init"], TABLE_8_1["N"], TABLE_8_1["lam"])
    np.testing.assert_allclose(clean_iso[0].e, cm.icl_void_ratio(
        iso.p_kPa, p_icl, TABLE_8_1["N"], TABLE_8_1["lam"]), rtol=1e-12)
    noisy_tests, noisy_iso, _ = adapter.simulate(
        _truth(sigma_q=0.05, sigma_eps_v=0.03, sigma_u=0.04, sigma_e=0.01), rng)
    rel = {"q": [], "eps_v": [], "u": []}
    for clean, noisy in zip(clean_tests, noisy_tests):
        rel["q"].append((noisy.q_kPa - clean.q_kPa) / np.max(np.abs(clean.q_kPa)))
        key, a, b = (("eps_v", clean.eps_v, noisy.eps_v) if clean.drained
                     else ("u", clean.u_kPa, noisy.u_kPa))
        rel[key].append((b - a) / np.max(np.abs(a)))
    # 200, 100 and 100 standard normal draws: sd within ~20 % of the generating one
    for key, sd in (("q", 0.05), ("eps_v", 0.03), ("u", 0.04)):
        assert abs(np.std(np.concatenate(rel[key])) / sd - 1) < 0.2, key
    assert abs(np.std(noisy_iso[0].e - clean_iso[0].e) / 0.01 - 1) < 0.5


@pytest.mark.slow
def test_a_truth_that_does_not_simulate_raises(adapter):
    with pytest.raises(SimulationError, match="isotropic void ratios"):
        adapter.simulate(_truth(sigma_e=1.0), np.random.default_rng(2))


@pytest.mark.slow
@pytest.mark.long
def test_one_triaxial_replicate_is_simulated_calibrated_and_written(tmp_path):
    """The whole replicate path on a one-test programme with two free parameters."""
    import xarray as xr

    from bayesgran.study.replicate import read_replicate, replicate_path, run_replicate
    from bayesgran.study.runner import configure

    data = Path(__file__).resolve().parents[1] / "data" / "changhe_rockfill_triaxial.csv"
    lines = data.read_text().splitlines()
    header = [i for i, line in enumerate(lines) if not line.startswith("#")][0]
    keep = lines[:header + 1] + [line for line in lines[header + 1:]
                                 if line.startswith("D1200,")]
    (tmp_path / "d1200.csv").write_text("\n".join(keep) + "\n")
    scene_file = tmp_path / "tiny.toml"
    scene_file.write_text(
        '[scene]\nname = "tiny"\nkind = "triaxial"\n[data]\npath = "d1200.csv"\n'
        '[triaxial]\nresiduals = "iid"\nfree = ["G0", "H0"]\nfixed = { mu = 0.10, lam = 0.2, M = 1.59, '
        'N = 2.05, e_cs_ref = 0.59, a = 1.0, b = 1055.0, m = 0.3, d0 = 1.5, n = 1.0 }\n'
        '[priors]\nG0 = { dist = "LogNormal", mu = 5.99, sigma = 0.2 }\n'
        'H0 = { dist = "LogNormal", mu = -1.05, sigma = 0.2 }\n'
        'sigma_q = { dist = "LogNormal", mu = -3.91, sigma = 0.4 }\n'
        'sigma_eps_v = { dist = "LogNormal", mu = -3.91, sigma = 0.4 }\n'
        '[sampler]\ndraws = 30\ntune = 30\nchains = 1\ncores = 1\nrandom_seed = 4\n')
    scene = load_scene(scene_file)
    config = configure(scene, load_data(scene), 1, sbc_draws=29, out_dir=tmp_path / "study")
    facts = run_replicate(config, 0)
    assert facts["status"] == "ok", facts["error"]
    rep = read_replicate(replicate_path(config.out_dir, 0))
    assert list(rep["parameter"].values) == ["G0", "H0", "sigma_q", "sigma_eps_v"]
    assert rep.attrs["simulations_total"] > 60    # the start, 30 tuning and 30 draws
    sim = xr.open_dataset(replicate_path(config.out_dir, 0), group="data", engine="netcdf4")
    assert sim["q"].attrs["units"] == "kPa" and sim.sizes["test"] == 1
    sim.close()


# --- AR(1) residuals and oedometer tests (issue 13) -------------------------------------

def _ar1_adapter(free=("G0", "H0"), stride=2, oedometer=()):
    from bayesgran.constitutive import CHANGHE_ROCKFILL, PARAM_NAMES
    from bayesgran.inference.triaxial_spec import TriaxialSpec
    from bayesgran.io.triaxial import read_triaxial_csv

    data = Path(__file__).resolve().parents[1] / "data" / "changhe_rockfill_triaxial.csv"
    test = [t for t in read_triaxial_csv(data) if t.name == "D1200"][0]
    test = replace(test, axial_strain=test.axial_strain[::stride], q_kPa=test.q_kPa[::stride],
                   eps_v=test.eps_v[::stride])
    priors = {"G0": {"dist": "LogNormal", "mu": 5.99, "sigma": 0.2},
              "H0": {"dist": "LogNormal", "mu": -1.05, "sigma": 0.2},
              "sigma_q": {"dist": "LogNormal", "mu": -3.91, "sigma": 0.3},
              "sigma_eps_v": {"dist": "LogNormal", "mu": -3.91, "sigma": 0.3},
              "ell_q": {"dist": "LogNormal", "mu": -3.5, "sigma": 0.3},
              "ell_eps_v": {"dist": "LogNormal", "mu": -3.5, "sigma": 0.3}}
    spec = TriaxialSpec(free=free, fixed={n: getattr(CHANGHE_ROCKFILL, n) for n in PARAM_NAMES
                                          if n not in free},
                        priors=priors, residuals="ar1")
    return TriaxialAdapter(spec, (test,), (), "pymc", "test", tuple(oedometer))


def test_ar1_adapter_lists_the_correlation_lengths_and_simulates_ou_residuals():
    adapter = _ar1_adapter(stride=1)
    assert adapter.parameters == ("G0", "H0", "sigma_q", "sigma_eps_v", "ell_q", "ell_eps_v")
    e1 = adapter.tests[0].axial_strain
    curve = np.sin(30 * e1) + 2.0                          # largest |value| 3.0 at most
    truth = {"sigma_q": 0.05, "ell_q": 0.03}
    paths = np.stack([adapter._residual("q", curve, e1, truth, np.random.default_rng(k))
                      for k in range(4000)])
    sd = 0.05 * np.max(np.abs(curve))
    # lag-1 and lag-3 correlations of the OU path at 0.01 steps, and its sd
    np.testing.assert_allclose(np.std(paths, axis=0), sd, rtol=0.06)
    for lag in (1, 3):
        r = np.corrcoef(paths[:, 5], paths[:, 5 + lag])[0, 1]
        assert r == pytest.approx(np.exp(-(e1[5 + lag] - e1[5]) / 0.03), abs=0.05)


def test_test_effects_scale_each_replicate_curve_by_factors_that_sum_to_zero_in_log():
    adapter = _ar1_adapter()
    twin = replace(adapter.tests[0], name="D1200b")
    adapter = replace(adapter, tests=(adapter.tests[0], twin),
                      spec=replace(adapter.spec, test_effects=True))
    assert {"tau_q", "tau_eps_v"} <= set(adapter.parameters)
    truth = {**TABLE_8_1, "sigma_q": 0.0, "sigma_eps_v": 0.0, "ell_q": 0.02,
             "ell_eps_v": 0.02, "tau_q": 0.2, "tau_eps_v": 0.1}
    exact, _, _ = replace(adapter, spec=replace(adapter.spec, test_effects=False)).simulate(
        truth, np.random.default_rng(0))
    logs = []
    for seed in range(400):
        reps, _, _ = adapter.simulate(truth, np.random.default_rng(seed))
        beta = []
        for rep, ref in zip(reps, exact):
            ratio = rep.q_kPa[1:] / ref.q_kPa[1:]
            np.testing.assert_allclose(ratio, ratio[0], rtol=1e-10)
            beta.append([np.log(ratio[0]), np.log(rep.eps_v[-1] / ref.eps_v[-1])])
        np.testing.assert_allclose(np.sum(beta, axis=0), 0.0, atol=1e-12)
        logs.append(beta[0])
    assert np.std(logs, axis=0) == pytest.approx([0.2, 0.1], rel=0.1)
    single = replace(adapter, tests=adapter.tests[:1])
    (rep,), _, _ = single.simulate(truth, np.random.default_rng(1))
    np.testing.assert_allclose(rep.q_kPa, exact[0].q_kPa, rtol=1e-12)


def test_oedometer_replicate_keeps_the_anchor_and_follows_the_k0_line():
    from bayesgran.constitutive import CHANGHE_ROCKFILL as CH
    from bayesgran.io.oedometer import OedometerTest

    sv = np.geomspace(25.0, 3200.0, 8)
    oed = OedometerTest("OED", sv, np.linspace(0.0, 0.05, 8), 0.42)
    adapter = _ar1_adapter(oedometer=(oed,))
    assert "sigma_e" in adapter.parameters
    truth = {**TABLE_8_1, "sigma_e": 0.0}
    rep = adapter._noisy_oedometer(oed, truth, np.random.default_rng(0))
    k0 = cm.jaky_k0(CH.M)
    np.testing.assert_allclose(rep.e, cm.oedometer_void_ratio(sv, 25.0, 0.42, k0, CH.N, CH.lam),
                               rtol=1e-12)
    assert rep.e[0] == pytest.approx(0.42, abs=1e-15)


def test_a_truth_with_the_oedometer_anchor_above_the_lcl_fails_as_the_likelihood_does():
    """The calibration gives such a truth zero mass (oedometer_above_lcl); the simulator
    used to write its data anyway (Dobrany AR(1) study, replicate 7: every draw
    divergent, R-hat 1.97)."""
    from bayesgran.constitutive import CHANGHE_ROCKFILL as CH
    from bayesgran.inference import triaxial as tx
    from bayesgran.io.oedometer import OedometerTest

    sv = np.geomspace(25.0, 3200.0, 8)
    k0 = cm.jaky_k0(CH.M)
    e_lcl = float(np.exp(np.log(CH.N) - CH.lam * np.log(cm.k0_mean_stress(25.0, k0) / cm.PR)))
    below, above = (OedometerTest("OED", sv, np.linspace(0.0, 0.05, 8), e)
                    for e in (0.98 * e_lcl, 1.02 * e_lcl))
    truth = {**TABLE_8_1, "sigma_e": 0.001}
    adapter = _ar1_adapter(oedometer=(below,))
    adapter._noisy_oedometer(below, truth, np.random.default_rng(0))
    with pytest.raises(SimulationError, match="anchor of oedometer test 'OED'.*above the LCL"):
        adapter._noisy_oedometer(above, truth, np.random.default_rng(0))
    for oed, finite in ((below, True), (above, False)):   # what the likelihood says
        model = tx.build_triaxial_model(tx.programme(list(adapter.tests), (), (oed,)),
                                        adapter.spec)
        assert np.isfinite(model.compile_logp()(model.initial_point())) == finite


@pytest.mark.slow
def test_ar1_recovery_runs_end_to_end_on_a_tiny_design():
    """Machinery, not coverage (that is the full study of models/recover_dobrany_ar1.toml):
    one replicate of a 13-point drained test with G0, H0, the two noise sds and the two
    correlation lengths free (OU residuals), simulated from a prior draw and calibrated
    (~3 CPU minutes, most of it the Laplace start)."""
    from bayesgran.inference.sampler import SamplerSettings

    adapter = _ar1_adapter()
    rng = np.random.default_rng(7)
    truth = {n: float(v[0]) for n, v in adapter.draw_prior(rng, 1).items()}
    data = adapter.simulate(truth, rng)
    sampler = SamplerSettings(draws=40, tune=40, chains=1, cores=1, progressbar=False,
                              random_seed=11)
    idata = adapter.calibrate(data, sampler)
    draws = adapter.posterior_draws(idata)
    assert set(draws) == set(adapter.parameters)
    assert set(idata.log_likelihood.data_vars) == {"q_obs", "eps_v_obs"}
    assert idata.log_likelihood["q_obs"].shape[-1] == len(adapter.tests[0])
    for name in ("G0", "H0"):                    # within the posterior's reach
        post = draws[name]
        assert abs(np.log(post.mean() / truth[name])) < 4 * np.log(post).std() + 0.05
    assert idata.posterior.attrs["simulation_failures_total"] == 0


@pytest.fixture(scope="module")
def joint():
    scene = load_scene(SCENE.parent / "joint_rockfill.toml")
    data = load_data(scene)
    from bayesgran.study import make_adapter
    return scene, data, make_adapter(scene, data)


def test_joint_parameters_add_the_sieve_block_to_the_triaxial_ones(joint):
    scene, (tests, iso, curves), adapter = joint
    kappa = [f"kappa_p[{c.sample}]" for c in curves]
    assert adapter.parameters[-len(kappa) - 2:] == ("lambda_pi", *kappa, "concentration")
    assert adapter.parameters[:len(scene.kind_spec["free"])] == adapter.spec.free_in_order
    draws = adapter.draw_prior(np.random.default_rng(0), 4000)
    log_pi = np.log(draws["lambda_pi"])      # scene: LogNormal(0, 1.5)
    assert abs(log_pi.mean()) < 0.07 and abs(log_pi.std() - 1.5) < 0.05
    assert abs(np.log(draws[kappa[0]]).std() - 1.0) < 0.04   # Tong kappa_p default


@pytest.mark.slow
def test_joint_curves_follow_b_lambda_of_the_reference_integrator(joint):
    """At the generating truth, the simulated curves scatter around the Tong curves of
    the file's lambda_p_true, computed from W_p of the SciPy Radau reference
    (data/make_joint_psd.py): the B_lambda channel and the T8.11 link."""
    from bayesgran.inference.sieve import class_probabilities
    from bayesgran.psd.models import get_model

    scene, (tests, iso, curves), adapter = joint
    truth = {**TABLE_8_1, "a": 1.0, "b": 1055.0, "lambda_pi": curves[0].metadata["lambda_p_true"],
             "concentration": 2000.0}
    truth.update({n: 0.0 for n in adapter.noise_names})
    truth.update({f"kappa_p[{c.sample}]": c.metadata["kappa_p_true"] for c in curves})
    rng = np.random.default_rng(3)
    sims = [adapter.simulate(truth, rng)[2] for _ in range(300)]
    arr = adapter.design
    for i, c in enumerate(curves):
        sizes = arr.sieve_mm[arr.present[i]]
        theta = {"lambda_p": np.float64(c.metadata["lambda_p_true"]),
                 "kappa_p": np.float64(c.metadata["kappa_p_true"])}
        p = class_probabilities(get_model("tong"), theta, sizes, float(arr.dmax[i]), 1e-3)
        exact = np.cumsum(p)[:-1]
        passing = np.array([s[i].passing[:-1] for s in sims])
        var = exact * (1 - exact) / 1000 * 3000 / 2001
        ok = var > 1e-7
        err = np.abs(passing.mean(axis=0) - exact)[ok]
        assert np.all(err < 4.5 * np.sqrt(var[ok] / len(sims)) + 1e-4), c.sample
        assert sims[0][i].metadata.get("test") == c.metadata.get("test")


@pytest.mark.slow
@pytest.mark.long
def test_one_joint_replicate_is_simulated_calibrated_and_written(tmp_path):
    from bayesgran.study import replicate
    from bayesgran.study.runner import configure

    scene = load_scene(SCENE.parent / "joint_rockfill.toml")
    config = configure(scene, load_data(scene), 1, out_dir=tmp_path,
                       sampler={"draws": 20, "tune": 20, "chains": 2}, sbc_draws=9)
    facts = replicate.run_replicate(config, 0)
    assert facts["status"] == "ok", facts["error"]
    ds = replicate.read_replicate(replicate.replicate_path(tmp_path, 0))
    assert "lambda_pi" in ds["parameter"].values and np.all(np.isfinite(ds["post_mean"]))
    with replicate.xr.open_dataset(replicate.replicate_path(tmp_path, 0), group="data") as d:
        assert d["passing"].shape[0] == len(load_data(scene)[2])
