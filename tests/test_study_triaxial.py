"""The recovery-study adapter of triaxial scenes: prior draws, simulation, failures."""

from __future__ import annotations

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
    clean_tests, clean_iso = adapter.simulate(_truth(), rng)
    # the shipped curves are the same truth plus 2 % noise: within a few sds of it
    for clean, shipped in zip(clean_tests, adapter.tests):
        assert np.max(np.abs(clean.q_kPa - shipped.q_kPa)) < 0.1 * np.max(np.abs(clean.q_kPa))
        assert clean.axial_strain is shipped.axial_strain or np.array_equal(
            clean.axial_strain, shipped.axial_strain)
    iso = adapter.isotropic[0]
    p_icl = cm.icl_pressure(iso.metadata["e_init"], TABLE_8_1["N"], TABLE_8_1["lam"])
    np.testing.assert_allclose(clean_iso[0].e, cm.icl_void_ratio(
        iso.p_kPa, p_icl, TABLE_8_1["N"], TABLE_8_1["lam"]), rtol=1e-12)
    noisy_tests, noisy_iso = adapter.simulate(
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
        '[triaxial]\nfree = ["G0", "H0"]\nfixed = { mu = 0.10, lam = 0.2, M = 1.59, '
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
