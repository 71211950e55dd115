"""Recovery studies without sampling: the SBC statistics against independent truths,
seeds, the PSD adapter (prior and simulator) and the study folder's refusals.

The studies that sample on Dask are in test_recover_dask.py.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

from bayesgran._arviz import az
from bayesgran.cli import main
from bayesgran.errors import BayesgranError, SceneError, SimulationError
from bayesgran.kinds import load_data
from bayesgran.report.study import build_study_report, read_study
from bayesgran.scene import load_scene
from bayesgran.study import PsdAdapter, draw_truth, make_adapter, replicate, summary
from bayesgran.study.replicate import replicate_seeds
from bayesgran.study.runner import configure, prepare_folder
from bayesgran.study.sbc import (binomial_interval, default_bins, rank_counts, sbc_rank, thin,
                                 uniformity_test)

ROOT = Path(__file__).resolve().parents[1]
SCENE = ROOT / "models" / "recover_psd.toml"
DATA = ROOT / "data" / "bard1993_synthetic.csv"


def _conjugate_ranks(rng, n_reps, n_draws, shift=0.0, scale=1.0, n_obs=5):
    """SBC ranks of theta ~ N(0, 1), y_j ~ N(theta, 1), j = 1..n_obs, against draws from
    the exact posterior N(sum(y) / (n_obs + 1), 1 / (n_obs + 1)), its mean shifted by
    ``shift`` and its sd scaled by ``scale`` posterior sds."""
    theta = rng.normal(size=n_reps)
    y_sum = rng.normal(theta[:, None], 1.0, (n_reps, n_obs)).sum(axis=1)
    sd = 1.0 / np.sqrt(n_obs + 1)
    draws = rng.normal(y_sum / (n_obs + 1) + shift * sd, scale * sd, (n_draws, n_reps))
    return np.array([sbc_rank(t, draws[:, i]) for i, t in enumerate(theta)])


def test_uniformity_test_is_pearsons_chi_square():
    counts = np.array([12, 7, 9, 15, 11, 6, 10, 10])
    chi2, p = uniformity_test(counts)
    ref = stats.chisquare(counts)
    assert chi2 == pytest.approx(ref.statistic, rel=1e-12)
    assert p == pytest.approx(ref.pvalue, rel=1e-12)


def test_ranks_from_the_exact_posterior_are_uniform():
    ranks = _conjugate_ranks(np.random.default_rng(1), 1000, 99)
    assert uniformity_test(rank_counts(ranks, 100, 20))[1] > 0.05


@pytest.mark.parametrize("shift, scale", [(0.5, 1.0), (0.0, 0.6), (0.0, 1.6)],
                         ids=["biased", "overconfident", "underconfident"])
def test_ranks_from_a_wrong_posterior_are_rejected(shift, scale):
    ranks = _conjugate_ranks(np.random.default_rng(2), 1000, 99, shift, scale)
    assert uniformity_test(rank_counts(ranks, 100, 20))[1] < 0.01


def test_uniformity_p_values_are_uniform_under_a_calibrated_posterior():
    """The test's size: over 300 studies of 200 exact replicates, p < 0.05 about 5 % of
    the time (Binomial(300, 0.05): 99.9 % within 4 .. 29)."""
    rng = np.random.default_rng(3)
    p = [uniformity_test(rank_counts(_conjugate_ranks(rng, 200, 19), 20, 10))[1]
         for _ in range(300)]
    assert 4 <= np.sum(np.array(p) < 0.05) <= 29


def test_rank_counts_and_default_bins():
    assert list(rank_counts([0, 4, 5, 9, 19, 10], 20, 4)) == [2, 2, 1, 1]
    assert default_bins(100, 200) == 25  # 8 expected per bin; 50 bins would give 4
    assert default_bins(100, 50) == 10
    assert default_bins(100, 4) == 2
    with pytest.raises(ValueError, match="do not divide"):
        rank_counts([1], 20, 3)


def test_binomial_interval_is_clopper_pearson():
    k, n = 171, 200
    lo, hi = binomial_interval(k, n, 0.95)
    assert lo == pytest.approx(stats.beta.ppf(0.025, k, n - k + 1), rel=1e-9)
    assert hi == pytest.approx(stats.beta.ppf(0.975, k + 1, n - k), rel=1e-9)


def test_thin_spreads_the_draws_over_every_chain():
    draws = np.arange(4 * 500, dtype=float).reshape(4, 500)
    kept = thin(draws, 99)
    assert kept.size == 99 and np.unique(kept).size == 99
    chains = kept // 500
    assert list(np.bincount(chains.astype(int))) == [25, 25, 25, 24]
    assert {0.0, 499.0, 1500.0, 1999.0} <= set(kept)  # first and last draw of chains
    with pytest.raises(ValueError, match="cannot keep"):
        thin(draws, 2001)


def test_replicate_seeds_are_spawned_from_the_base_seed():
    root = np.random.SeedSequence(2020).spawn(2)[0].spawn(10)[7].spawn(3)
    truth, data, sampler = replicate_seeds(2020, 7)
    assert truth.generate_state(4).tolist() == root[0].generate_state(4).tolist()
    assert data.generate_state(4).tolist() == root[1].generate_state(4).tolist()
    assert sampler == int(root[2].generate_state(1)[0])
    assert replicate_seeds(2020, 8)[2] != sampler


def _scene(tmp_path, body: str, name="s"):
    path = tmp_path / f"{name}.toml"
    path.write_text(f'[data]\npath = "{DATA}"\n' + body)
    scene = load_scene(path)
    return scene, load_data(scene)


def test_psd_adapter_draws_truths_from_the_calibration_prior(tmp_path):
    """The adapter's NumPy prior draws against PyMC's draws of the built model."""
    import pymc as pm

    from bayesgran.inference.calibrate import build_model

    scene, curves = _scene(tmp_path, 'samples = ["VS=20MPa"]\n[priors]\n'
                           'kappa_p = { dist = "Gamma", alpha = 4.0, beta = 4.0 }\n')
    adapter = make_adapter(scene, curves)
    assert adapter.parameters == ("lambda_p", "kappa_p", "concentration")
    ours = adapter.draw_prior(np.random.default_rng(0), 4000)
    model, _ = build_model(curves, scene.spec)
    theirs = pm.draw([model[n] for n in adapter.parameters], draws=4000, random_seed=1)
    for name, ref in zip(adapter.parameters, theirs):
        assert stats.ks_2samp(ours[name], ref.ravel()).pvalue > 0.01, name
    assert np.mean(ours["kappa_p"]) == pytest.approx(1.0, rel=0.05)  # Gamma(4, 4), not default


def test_psd_adapter_simulates_on_the_scene_sieves(tmp_path):
    scene, curves = _scene(tmp_path, 'samples = ["VS=5MPa", "VS=20MPa"]\n'
                           '[model]\nshared = ["kappa_p"]\n')
    adapter = make_adapter(scene, curves)
    assert adapter.parameters == ("lambda_p[VS=5MPa]", "lambda_p[VS=20MPa]", "kappa_p",
                                  "concentration")
    truth = {"lambda_p[VS=5MPa]": 1.3, "lambda_p[VS=20MPa]": 0.4, "kappa_p": 0.8,
             "concentration": 500.0}
    rng = np.random.default_rng(0)
    sims = [adapter.simulate(truth, rng) for _ in range(400)]
    psd = scene.spec.psd_model()
    for i, (original, lam) in enumerate(zip(curves, (1.3, 0.4))):
        assert all(np.array_equal(sim[i].size_mm, original.size_mm) for sim in sims)
        passing = np.array([sim[i].passing[:-1] for sim in sims])
        assert np.allclose(passing * 1000, np.round(passing * 1000))  # 0.001 mass units
        exact = psd.cdf(original.size_mm[:-1], {"lambda_p": lam, "kappa_p": 0.8}, 2.0)
        # the scene's class floor f = 0.001 on K + 1 classes: (P + m f) / (1 + (K + 1) f)
        k = exact.size
        exact = (exact + np.arange(1, k + 1) * 1e-3) / (1 + (k + 1) * 1e-3)
        # Dirichlet-multinomial, n = 1000 units: var = P (1 - P) / n (n + c) / (1 + c)
        var = exact * (1 - exact) / 1000 * 1500 / 501
        assert np.all(np.abs(passing.mean(axis=0) - exact) < 4 * np.sqrt(var / 400))
        assert np.allclose(passing.var(axis=0, ddof=1), var, rtol=0.3)


@pytest.mark.slow
def test_psd_adapter_calibrates_every_replicate_with_one_compiled_model(tmp_path):
    """For successive data sets of one design (the second through pm.set_data), the
    adapter's compiled log density and gradient are those of the model calibrate()
    builds for that data set, and so is its posterior; other designs are refused."""
    from pymc.blocking import DictToArrayBijection

    from bayesgran.inference.calibrate import build_model, calibrate
    from bayesgran.inference.sampler import SamplerSettings

    scene, curves = _scene(tmp_path, 'samples = ["VS=5MPa", "VS=20MPa"]\n'
                           '[model]\nshared = ["kappa_p"]\n')
    adapter = make_adapter(scene, curves)
    settings = SamplerSettings(draws=200, tune=200, chains=2, cores=1, random_seed=9,
                               progressbar=False)
    rng = np.random.default_rng(3)
    compiled = []
    for _ in range(2):
        data = adapter.simulate(draw_truth(adapter, rng, {}), rng)
        ours = adapter.calibrate(data, settings)
        nuts = adapter._compiled["nuts"]
        model, _ = build_model(data, scene.spec)
        fresh = model.logp_dlogp_function(ravel_inputs=True)
        start = DictToArrayBijection.map(model.initial_point()).data
        for q in start + rng.normal(0.0, 0.3, (5, start.size)):
            (lp, grad), (lp_ref, grad_ref) = (f([q], extra_vars={})
                                              for f in (nuts._logp_dlogp, fresh))
            assert lp == pytest.approx(lp_ref, rel=1e-12)
            np.testing.assert_allclose(grad, grad_ref, rtol=1e-10, atol=1e-12)
        ref = calibrate(data, scene.spec, settings).posterior
        for name in ("lambda_p", "kappa_p", "concentration"):
            # the same seeds and start, but round-off apart the chains part after a few
            # hundred steps: the means agree within Monte Carlo error
            mine, theirs = ours.posterior[name], ref[name]
            diff = abs(mine.mean(("chain", "draw")) - theirs.mean(("chain", "draw")))
            mc_sd = theirs.std(("chain", "draw")) * np.sqrt(
                1 / az.ess(ours.posterior)[name] + 1 / az.ess(ref)[name])
            assert np.all(diff < 4 * mc_sd), name
        compiled.append(nuts)
    assert compiled[0] is compiled[1]
    with pytest.raises(ValueError, match="not on the sieves and dmax"):
        adapter.calibrate(data[:1], settings)


def test_truths_are_prior_draws_with_the_fixed_ones_replaced(tmp_path):
    scene, curves = _scene(tmp_path, 'samples = ["VS=20MPa"]\n')
    adapter = make_adapter(scene, curves)
    free = draw_truth(adapter, np.random.default_rng(5), {})
    held = draw_truth(adapter, np.random.default_rng(5), {"kappa_p": 1.5})
    assert held == {**free, "kappa_p": 1.5}
    with pytest.raises(SceneError, match="cannot fix"):
        draw_truth(adapter, np.random.default_rng(5), {"m": 1.0})


@pytest.mark.parametrize("body, key", [
    ('[likelihood]\nkind = "normal"\n', "likelihood.kind"),
    ('[evolution]\ncovariate = "stress_kPa"\n[evolution.lambda_p]\nlaw = "exponential"\n',
     "evolution"),
])
def test_psd_adapter_refuses_what_it_cannot_simulate(tmp_path, body, key):
    scene, curves = _scene(tmp_path, body)
    with pytest.raises(SceneError, match=key.replace(".", r"\.")):
        make_adapter(scene, curves)


def test_a_kind_without_an_adapter_is_refused_with_the_kinds_that_have_one():
    from bayesgran.kinds.base import SceneKind

    class Plain(SceneKind):
        name = "plain"

    with pytest.raises(SceneError, match="scene.kind") as err:
        Plain().recovery_adapter(load_scene(SCENE), None)
    assert "'plain'" in str(err.value) and "'weibull'" in str(err.value)


def _config(out, n=4, **kw):
    scene = load_scene(SCENE)
    return configure(scene, load_data(scene), n, out_dir=out, sampler={"draws": 40}, **kw)


def test_configure_names_the_bad_option():
    with pytest.raises(BayesgranError, match="--sbc-draws"):
        _config("x", sbc_draws=40 * 4 + 1)
    with pytest.raises(BayesgranError, match="--fix m"):
        _config("x", fixed={"m": 1.0})
    with pytest.raises(BayesgranError, match="--replicates"):
        _config("x", n=0)


def _recover(out, *extra):
    return main(["recover", str(SCENE), "--replicates", "4", "--draws", "40", "--out",
                 str(out), *extra])


def test_existing_study_is_refused_without_resume_or_force(tmp_path, capsys):
    out = tmp_path / "study"
    prepare_folder(_config(out))
    before = (out / "manifest.json").read_bytes()
    assert _recover(out) == 3
    assert "--resume" in capsys.readouterr().err
    assert (out / "manifest.json").read_bytes() == before
    other = tmp_path / "other"
    other.mkdir()
    (other / "notes.txt").write_text("mine")
    assert _recover(other) == 3  # any non-empty folder
    assert _recover(tmp_path / "empty", "--resume") == 2
    assert "no recovery study to resume" in capsys.readouterr().err


@pytest.mark.parametrize("extra, key", [
    (["--replicates", "5"], "n_replicates"),
    (["--seed", "7"], "base_seed"),
    (["--tune", "30"], "sampler"),
    (["--fix", "kappa_p=1.1"], "fixed"),
])
def test_resume_refuses_a_different_study(tmp_path, capsys, extra, key):
    out = tmp_path / "study"
    prepare_folder(_config(out))
    argv = ["recover", str(SCENE), "--replicates", "4", "--draws", "40", "--out", str(out),
            "--resume", *extra]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert f"'{key}'" in err and "does not match" in err
    assert not (out / "replicates").exists()


def test_resume_refuses_when_the_scene_file_changed(tmp_path, capsys):
    scene_path = tmp_path / "recover_psd.toml"
    scene_path.write_text(SCENE.read_text().replace("../data/", f"{ROOT}/data/"))
    scene = load_scene(scene_path)
    out = tmp_path / "study"
    prepare_folder(configure(scene, load_data(scene), 4, out_dir=out))
    scene_path.write_text(scene_path.read_text() + "# edited\n")
    assert main(["recover", str(scene_path), "--replicates", "4", "--out", str(out),
                 "--resume"]) == 2
    assert "'input_sha256'" in capsys.readouterr().err
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["result_kind"] == "recovery_study"


@dataclass(frozen=True)
class _Stub(PsdAdapter):
    """The PSD adapter with a stand-in sampler (NumPy draws, no PyMC): ``made`` draws
    per chain instead of the ones asked, a failing simulation, or a stuck sampler
    (every draw divergent, each chain at its own value)."""

    made: int | None = None
    fail: bool = False
    stuck: bool = False

    def simulate(self, truth, rng):
        if self.fail:
            raise SimulationError("the stand-in simulator fails")
        return super().simulate(truth, rng)

    def calibrate(self, data, sampler):
        rng = np.random.default_rng(sampler.random_seed)
        shape = (sampler.chains, self.made or sampler.draws)
        offset = np.arange(shape[0])[:, None] * 10.0 if self.stuck else 0.0
        return az.from_dict(
            posterior={p: rng.lognormal(offset, 1, shape) for p in self.parameters},
            sample_stats={"diverging": np.full(shape, self.stuck)})

    def posterior_draws(self, idata):
        return {p: idata.posterior[p].values for p in self.parameters}


def _stub(monkeypatch, config, **kw):
    """Replicates of ``config`` run with a :class:`_Stub` of its PSD adapter."""
    scene, adapter = replicate.study_scene(config)
    fake = _Stub(**{f.name: getattr(adapter, f.name) for f in fields(PsdAdapter) if f.init},
                 **kw)
    for module in (replicate, summary):
        monkeypatch.setattr(module, "study_scene", lambda c: (scene, fake))


def test_a_sampler_that_stops_early_writes_nothing(tmp_path, monkeypatch):
    config = _config(tmp_path / "study", n=1, sbc_draws=19)
    _stub(monkeypatch, config, made=10)
    with pytest.raises(replicate.IncompleteSamplingError, match="10 draws of 4 x 40"):
        replicate.run_replicate(config, 0)
    assert not replicate.replicate_path(config.out_dir, 0).exists()


@pytest.mark.parametrize("n_ok", [0, 1, 3])
def test_failed_replicates_are_recorded_and_left_out(tmp_path, monkeypatch, n_ok):
    config = _config(tmp_path / "study", n=4, sbc_draws=19)
    n_failed = 4 - n_ok
    _stub(monkeypatch, config, fail=True)
    for i in range(n_failed):
        facts = replicate.run_replicate(config, i)
        assert facts["status"] == "failed" and "stand-in simulator" in facts["error"]
    monkeypatch.undo()
    _stub(monkeypatch, config)
    for i in range(n_failed, 4):
        assert replicate.run_replicate(config, i)["status"] == "ok"
    study = summary.summarise(config)
    assert study.attrs["n_ok"] == n_ok and study.attrs["n_failed"] == n_failed
    assert list(study["failed"].values) == [1] * n_failed + [0] * n_ok
    assert np.isnan(study["rank"].values[:n_failed]).all()
    assert np.isnan(study["truth"].values[:n_failed]).sum() == 0  # the truth is kept
    assert int(study["rank_counts"].sum()) == 3 * n_ok
    covered = study["covered_90"].values[n_failed:]
    expected = covered.mean(axis=0) if n_ok else np.full(3, np.nan)
    np.testing.assert_array_equal(study["coverage_90"].values, expected)
    assert f"{n_ok} of 4 replicates calibrated" in summary.format_summary(study)
    page = build_study_report(study, tmp_path / "report").read_text()
    assert ("No replicate calibrated" in page) == (n_ok == 0)
    assert (tmp_path / "report" / "figures" / "sbc_ranks.png").exists() == (n_ok > 0)
    assert f"({n_ok} calibrated, {n_failed} failed; 0 did not converge" in page
    assert page.count("the stand-in simulator fails") == n_failed  # flagged, with the error


def test_a_replicate_whose_sampler_is_stuck_is_named_and_left_out(tmp_path, monkeypatch):
    config = _config(tmp_path / "study", n=4, sbc_draws=19)
    for i in range(4):
        _stub(monkeypatch, config, stuck=i == 2)
        assert replicate.run_replicate(config, i)["status"] == "ok"  # it ran...
        monkeypatch.undo()
    _stub(monkeypatch, config)
    study = summary.summarise(config)
    assert list(study["converged"].values) == [1, 1, 0, 1]  # ...but did not converge
    assert list(study["used"].values) == [1, 1, 0, 1]
    assert study.attrs["n_ok"] == 4 and study.attrs["n_used"] == 3
    assert json.loads(study.attrs["unconverged_replicates"]) == [2]
    assert float(study["r_hat_max"][2]) > summary.STUCK_R_HAT  # its values are kept
    assert np.isnan(study["rank"].values[2]).all() and np.isnan(study["covered_90"][2]).all()
    assert int(study["rank_counts"].sum()) == 3 * 3
    kept = study["covered_90"].values[[0, 1, 3]]
    np.testing.assert_array_equal(study["coverage_90"].values, kept.mean(axis=0))
    text = summary.format_summary(study)
    assert "did not converge" in text and "replicates 2; aggregates over 3" in text
    page = build_study_report(study, tmp_path / "report").read_text()
    assert "1 did not converge and are left out, 3 in the aggregates" in page
    assert page.count("not converged, left out") == 1


def test_replicates_of_another_source_version_are_named(tmp_path, monkeypatch):
    from bayesgran import provenance as prov
    from bayesgran.study import runner

    config = _config(tmp_path / "study", n=4, sbc_draws=19)
    for i in range(4):
        _stub(monkeypatch, config)
        if i < 2:  # as if run before an edit of the package
            monkeypatch.setattr(prov, "source_sha256", lambda: "ab" * 32)
        replicate.run_replicate(config, i)
        monkeypatch.undo()
    current = prov.source_sha256()
    assert runner._other_sources(config, [3], current) == [0, 1]
    assert runner._other_sources(config, [0, 1], current) == []
    assert runner._other_sources(config, [0, 1], "ab" * 32) == [2, 3]
    _stub(monkeypatch, config)
    study = summary.summarise(config)
    assert list(study["source"].values) == ["ab" * 32] * 2 + [current] * 2
    assert summary.source_versions(study) == {"ab" * 6: [0, 1], current[:12]: [2, 3]}
    text = summary.format_summary(study)
    assert (f"2 versions of the bayesgran source ({'ab' * 6}: replicates 0, 1; "
            f"{current[:12]}: replicates 2, 3)") in text
    page = build_study_report(study, tmp_path / "report").read_text()
    assert '<p class="flag">The replicates ran under 2 versions' in page
    monkeypatch.undo()
    config = _config(tmp_path / "one", n=2, sbc_draws=19)  # one version: no warning
    _stub(monkeypatch, config)
    for i in range(2):
        replicate.run_replicate(config, i)
    study = summary.summarise(config)
    assert summary.mixed_sources(study.attrs) == ""
    assert "versions of the bayesgran source" not in summary.format_summary(study)
    page = build_study_report(study, tmp_path / "report_one").read_text()
    assert f"{current[:12]} (replicates 0, 1)" in page and "versions of the" not in page


def test_a_study_summary_without_the_used_flag_is_refused_with_the_remedy(tmp_path):
    import xarray as xr
    path = tmp_path / "study.nc"
    xr.Dataset({"failed": ("replicate", [0])}, attrs={"result_kind": "recovery_study"}
               ).to_netcdf(path, engine="netcdf4")
    with pytest.raises(BayesgranError, match="--resume"):
        read_study(path)


@pytest.mark.parametrize("fix", ["kappa_p", "kappa_p=abc"])
def test_a_malformed_fix_option_is_refused(tmp_path, capsys, fix):
    with pytest.raises(SystemExit) as info:  # an argument error, as argparse's own
        _recover(tmp_path / "study", "--fix", fix)
    assert info.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"--fix: {fix}: write name=value" in err[0]
    assert not (tmp_path / "study").exists()


def test_resume_accepts_the_scene_values_named_explicitly(tmp_path):
    out = tmp_path / "study"
    prepare_folder(_config(out))  # --draws 40, the scene's tune (500) and chains (4)
    scene = load_scene(SCENE)
    again = configure(scene, load_data(scene), 4, out_dir=out,
                      sampler={"draws": 40, "tune": 500, "chains": 4})
    prepare_folder(again, resume=True)  # the same study: no StudyMismatchError
    assert json.loads((out / "manifest.json").read_text())["study"]["sampler"] == {
        "draws": 40, "tune": 500, "chains": 4, "target_accept": 0.9}


def test_convergence_flags_count_stuck_chains_among_the_calibrated_replicates():
    import xarray as xr
    study = xr.Dataset({"failed": ("replicate", [0, 0, 1, 0]),
                        "r_hat_max": ("replicate", [1.005, 1.7e7, np.nan, 1.02]),
                        "ess_bulk_min": ("replicate", [900.0, 2.0, np.nan, 399.0])})
    assert summary.convergence_flags(study) == {"r_hat_max": 1.7e7, "above_r_hat": 2,
                                                "ess_min": 2.0, "below_ess": 2}
    study["r_hat_max"][2] = 99.0  # a failed replicate's values are never counted
    assert summary.convergence_flags(study)["r_hat_max"] == 1.7e7


def test_a_crashing_replicate_lets_the_others_finish_then_is_named():
    from concurrent.futures import ThreadPoolExecutor, as_completed

    from bayesgran.study.runner import ReplicateCrashError, collect

    def replicate(i):
        if i in (1, 3):
            raise ValueError(f"bug in replicate {i}")
        time.sleep(0.05 * i)  # finishes after the crashes
        return {"replicate": i, "status": "ok", "wall_seconds": 0.1, "divergences": 0}

    lines = []
    with ThreadPoolExecutor(2) as pool:
        futures = {pool.submit(replicate, i): i for i in range(5)}
        with pytest.raises(ReplicateCrashError, match=r"2 of 5 .*replicates \[1, 3\]; "
                           r"replicate 1: ValueError: bug in replicate 1\); the other 3") as err:
            collect(futures, as_completed, lines.append)
    assert all(f.done() and not f.cancelled() for f in futures)
    assert isinstance(err.value.__cause__, ValueError)
    assert sorted(line.split()[1] for line in lines if " ok " in line) == ["0", "2", "4"]
    assert sum("Traceback" in line and "bug in replicate" in line for line in lines) == 2
