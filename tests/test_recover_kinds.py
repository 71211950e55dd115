"""Recovery adapters of the Weibull, breakage-matrix and Markov kinds: prior draws
against PyMC's draws of the calibration model, simulations against closed forms, and
one replicate of each kind simulated, calibrated and written."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

from bayesgran.evolution.assembly import psd_after_compression
from bayesgran.inference.markov import build_markov_model
from bayesgran.inference.matrix import build_breakage_matrix_model
from bayesgran.inference.strength import build_strength_model
from bayesgran.kinds import load_data
from bayesgran.scene import load_scene
from bayesgran.strength import weibull
from bayesgran.study import make_adapter, replicate
from bayesgran.study.runner import configure

ROOT = Path(__file__).resolve().parents[1]
MODELS = ROOT / "models"


def _adapter(name: str):
    scene = load_scene(MODELS / name)
    data = load_data(scene)
    return scene, data, make_adapter(scene, data)


def _same_prior(adapter, model, names, n=4000):
    """The adapter's NumPy prior draws and PyMC's draws of ``model[name]`` agree (KS)."""
    import pymc as pm

    ours = adapter.draw_prior(np.random.default_rng(0), n)
    theirs = pm.draw([model[v] for v, _ in names.values()], draws=n, random_seed=1)
    for (name, (_, pick)), ref in zip(names.items(), theirs):
        assert stats.ks_2samp(ours[name], pick(ref)).pvalue > 0.01, name


@pytest.fixture(scope="module")
def weibull_scene():
    return _adapter("weibull_silica_sand.toml")


def test_weibull_prior_is_the_calibration_prior_frozen_at_the_scene_data(weibull_scene):
    scene, tests, adapter = weibull_scene
    assert adapter.parameters == ("m", "sigma0")
    assert adapter.units == {"m": "1", "sigma0": "MPa"}
    assert adapter.spec.d0_mm == 1.5
    assert adapter.force_limit_N == 50.0     # the file's unbroken particles, at the limit
    model = build_strength_model(tests, scene.kind_spec)
    _same_prior(adapter, model, {"m": ("m", np.ravel), "sigma0": ("sigma0", np.ravel)})
    # a simulated data set has another median stress; its calibration keeps the prior
    sim = adapter.simulate({"m": 2.0, "sigma0": 5.0}, np.random.default_rng(3))
    assert np.median(sim.stress_MPa) < 0.5 * np.median(tests.stress_MPa)
    _same_prior(adapter, build_strength_model(sim, adapter.spec),
                {"sigma0": ("sigma0", np.ravel)})


def test_weibull_simulation_breaks_each_particle_with_its_weibull_probability(weibull_scene):
    _, tests, adapter = weibull_scene
    truth = {"m": 3.0, "sigma0": 20.0}
    rng = np.random.default_rng(1)
    sims = [adapter.simulate(truth, rng) for _ in range(2000)]
    limit = 50.0 / tests.size_mm**2
    p_break = 1 - np.exp(weibull.log_survival(tests.size_mm, limit, 3.0, 20.0, 1.5))
    broken = np.array([s.broken for s in sims])
    se = np.sqrt(p_break * (1 - p_break) / len(sims))
    assert np.all(np.abs(broken.mean(axis=0) - p_break) < 4.5 * se)
    unbroken = np.array([s.stress_MPa for s in sims])[~broken]
    assert np.allclose(unbroken, np.broadcast_to(limit, broken.shape)[~broken])
    assert all(np.array_equal(s.size_mm, tests.size_mm) for s in sims[:5])


def test_weibull_truth_that_breaks_almost_nothing_is_simulated_not_refused(weibull_scene):
    _, _, adapter = weibull_scene
    sim = adapter.simulate({"m": 4.0, "sigma0": 400.0}, np.random.default_rng(0))
    assert sim.n_broken < 3          # a reader refuses this file; the likelihood does not
    model = build_strength_model(sim, adapter.spec)
    assert np.isfinite(model.compile_logp()(model.initial_point()))


@pytest.fixture(scope="module")
def matrix_scene():
    return _adapter("breakage_matrix_ch4.toml")


def test_matrix_parameters_are_every_row_entry_and_the_concentration(matrix_scene):
    scene, (matrices, _), adapter = matrix_scene
    classes = matrices[0].classes
    assert adapter.parameters[0] == "concentration"
    assert len(adapter.parameters) == 1 + sum(range(2, len(classes) + 1))
    assert adapter.parameters[1:3] == (f"theta_row2[{classes[0]}]", f"theta_row2[{classes[1]}]")
    model, _ = build_breakage_matrix_model(matrices)
    _same_prior(adapter, model, {
        "concentration": ("concentration", np.ravel),
        f"theta_row3[{classes[1]}]": ("theta_row3", lambda a: a[:, 1]),
        f"theta_row5[{classes[4]}]": ("theta_row5", lambda a: a[:, 4])})


def test_matrix_replicates_have_the_dirichlet_mean_and_variance(matrix_scene):
    _, (matrices, _), adapter = matrix_scene
    truth = adapter.draw_prior(np.random.default_rng(2), 1)
    truth = {k: float(v[0]) for k, v in truth.items()} | {"concentration": 300.0}
    rng = np.random.default_rng(4)
    sims = np.array([[m.values for m in adapter.simulate(truth, rng)] for _ in range(1500)])
    assert sims.shape[1] == len(matrices)
    k, c = 4, matrices[0].classes
    theta = np.array([truth[f"theta_row{k}[{name}]"] for name in c[:k]])
    row = sims[:, :, k - 1, :k].reshape(-1, k)
    var = theta * (1 - theta) / 301
    assert np.all(np.abs(row.mean(axis=0) - theta) < 4.5 * np.sqrt(var / len(row)))
    assert np.allclose(row.var(axis=0, ddof=1), var, rtol=0.1)
    assert np.all(np.triu(sims[0, 0], 1) == 0)


def test_matrix_per_row_concentrations_are_one_parameter_per_breaking_class(matrix_scene):
    scene, data, _ = matrix_scene
    scene = replace(scene, kind_spec={"concentration": "per_row"})
    adapter = make_adapter(scene, data)
    classes = data[0][0].classes
    assert adapter.parameters[:len(classes) - 1] == tuple(f"concentration[{c}]"
                                                          for c in classes[1:])
    truth = {k: float(v[0]) for k, v in adapter.draw_prior(np.random.default_rng(0), 1).items()}
    assert len(adapter.simulate(truth, np.random.default_rng(1))) == len(data[0])


@pytest.fixture(scope="module")
def markov_scene():
    return _adapter("markov_silica_sand.toml")


def test_markov_prior_is_the_calibration_prior(markov_scene):
    scene, curves, adapter = markov_scene
    assert adapter.parameters == ("m", "sigma0", "a", "b", "concentration")
    assert adapter.units["sigma0"] == "kPa"
    model, _ = build_markov_model(curves, scene.kind_spec)
    _same_prior(adapter, model, {n: (n, np.ravel) for n in adapter.parameters})


def test_markov_curves_scatter_around_the_chain_as_the_dirichlet_multinomial(markov_scene):
    scene, curves, adapter = markov_scene
    truth = {"m": 4.2, "sigma0": 18500.0, "a": 0.5, "b": 1.2, "concentration": 800.0}
    spec = scene.kind_spec
    params = {**truth, "k_c": spec.k_c, "d0": spec.d0, "xi": spec.xi, "e0": spec.e0,
              "d_min": spec.d_min, "d_max": spec.d_max}
    order = np.argsort(adapter.stresses)
    frac = np.empty((len(order), adapter.class_sizes.size))
    frac[order] = psd_after_compression(adapter.initial, adapter.class_sizes,
                                        adapter.stresses[order], params)
    exact = np.cumsum(frac, axis=1)[:, :-1]
    rng = np.random.default_rng(0)
    sims = [adapter.simulate(truth, rng) for _ in range(600)]
    assert [c.sample for c in sims[0]] == [c.sample for c in curves]
    passing = np.array([[c.passing[:-1] for c in sim] for sim in sims])
    n = 1000     # mass units at resolution 0.001: var = P (1 - P) / n (n + c) / (1 + c)
    var = exact * (1 - exact) / n * (n + 800) / 801
    ok = var > 1e-6
    err = np.abs(passing.mean(axis=0) - exact)
    assert np.all(err[ok] < 4.5 * np.sqrt(var[ok] / len(sims)))
    assert np.allclose(passing.var(axis=0, ddof=1)[ok], var[ok], rtol=0.25)


def test_markov_simulations_carry_the_scene_stress_column(markov_scene):
    from bayesgran.inference.markov import class_data

    scene, curves, _ = markov_scene
    spec = replace(scene.kind_spec, stress_column="sigma_v_kPa")
    renamed = [replace(c, metadata={"sigma_v_kPa": c.metadata["stress_kPa"]}) for c in curves]
    adapter = make_adapter(replace(scene, kind_spec=spec), renamed)
    truth = {"m": 4.2, "sigma0": 18500.0, "a": 0.5, "b": 1.2, "concentration": 800.0}
    sims = adapter.simulate(truth, np.random.default_rng(0))
    assert np.array_equal(class_data(sims, spec)[1], adapter.stresses)


@pytest.mark.slow
@pytest.mark.parametrize("name", ["weibull_silica_sand.toml", "breakage_matrix_ch4.toml",
                                  "markov_silica_sand.toml"])
def test_one_replicate_of_each_kind_is_simulated_calibrated_and_written(tmp_path, name):
    scene = load_scene(MODELS / name)
    config = configure(scene, load_data(scene), 1, out_dir=tmp_path,
                       sampler={"draws": 100, "tune": 100, "chains": 2}, sbc_draws=19)
    facts = replicate.run_replicate(config, 0)
    assert facts["status"] == "ok", facts["error"]
    ds = replicate.read_replicate(replicate.replicate_path(tmp_path, 0))
    assert ds.attrs["method"] == "nuts (pymc)"             # which sampler ran
    adapter = replicate.study_scene(config)[1]
    assert list(ds["parameter"].values) == list(adapter.parameters)
    assert np.all(np.isfinite(ds["post_mean"])) and np.all(np.isfinite(ds["truth"]))
    q = ds["post_quantile"].values
    assert np.all(np.diff(q, axis=1) >= 0)
