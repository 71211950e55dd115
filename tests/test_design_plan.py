"""``bayesgran design``: the candidates file's rules, the ranking and greedy batches, and
the command end to end from the prior and from a posterior."""

from __future__ import annotations

import json
from pathlib import Path

import arviz as az
import numpy as np
import pytest

from _design import refused_key
from bayesgran.cli import main
from bayesgran.design.crushing import CrushingDesign
from bayesgran.design.plan import Belief, rank_candidates, read_candidates
from bayesgran.kinds import load_data
from bayesgran.scene import load_scene

ROOT = Path(__file__).resolve().parents[1]
SCENE = ROOT / "models" / "weibull_silica_sand.toml"
CANDIDATES = ROOT / "models" / "design_weibull.toml"


def _file(tmp_path, text):
    path = tmp_path / "cands.toml"
    path.write_text(text, encoding="utf-8")
    return path


def _adapter():
    scene = load_scene(SCENE)
    return CrushingDesign(scene, load_data(scene))


@pytest.mark.parametrize("text, key", [
    ('[design]\ntarget = ["m"]\n', "candidate"),
    ('[[candidate]]\nkind = "triaxial"\nn = 3\nsize_mm = 1.0\n', "candidate[0].kind"),
    ('[[candidate]]\nkind = "crushing"\nn = 2.5\nsize_mm = 1.0\n', "candidate[0].n"),
    ('[[candidate]]\nkind = "crushing"\nn = 3\nsize_mm = -1.0\n', "candidate[0].size_mm"),
    ('[[candidate]]\nkind = "crushing"\nn = 3\nsize_mm = 1.0\ncolour = 1\n', "candidate[0]"),
    ('[design]\nprediction = { name = "q_peak" }\n[[candidate]]\nkind = "crushing"\n'
     'n = 3\nsize_mm = 1.0\n', "design.prediction"),
    ('[design]\ntarget = ["G0"]\n[[candidate]]\nkind = "crushing"\nn = 3\nsize_mm = 1.0\n',
     "design.target"),
    ('[design]\ndraws = 3\n[[candidate]]\nkind = "crushing"\nn = 3\nsize_mm = 1.0\n',
     "design.draws"),
    ('[design]\nbatchsize = 2\n[[candidate]]\nkind = "crushing"\nn = 3\nsize_mm = 1.0\n',
     "design"),
])
def test_candidates_file_errors_name_the_key(tmp_path, text, key):
    assert refused_key(tmp_path, _adapter(), text) == key


def test_more_particles_teach_more_and_greedy_batches_grow():
    adapter = _adapter()
    spec = read_candidates(CANDIDATES, adapter)
    rng = np.random.default_rng(0)
    draws = rng.multivariate_normal([np.log(4.2), np.log(18.5)],
                                    [[0.05, 0.005], [0.005, 0.01]], size=300)
    table = rank_candidates(spec, adapter, Belief(draws, {"d0_mm": 1.5}))
    eig = {r["name"]: r["eig"] for r in table["candidates"]}
    assert eig["10 of 1.5 mm, 50 N"] < eig["20 of 1.5 mm, 50 N"] < eig["40 of 1.5 mm, 50 N"]
    assert eig["20 of 1.5 mm, 50 N"] < eig["20 of 1.5 mm, no limit"]  # censoring loses some
    batches = table["greedy_batches"]
    assert [len(b["candidates"]) for b in batches] == [1, 2, 3]
    assert batches[0]["candidates"][0] == max(eig, key=eig.get)
    assert batches[0]["eig"] < batches[1]["eig"] < batches[2]["eig"]
    assert sorted(r["rank"] for r in table["candidates"]) == list(range(1, 11))
    assert table["rank_correlation_laplace_nested"] > 0.8


def _posterior(path, n=400):
    rng = np.random.default_rng(1)
    post = {"m": rng.lognormal(np.log(4.2), 0.15, (2, n // 2)),
            "sigma0": rng.lognormal(np.log(18.5), 0.05, (2, n // 2))}
    idata = az.from_dict(posterior=post)
    idata.posterior.attrs["d0_mm"] = 1.5
    idata.to_netcdf(path)
    return path


def test_design_command_from_the_prior_and_from_a_posterior(tmp_path):
    out = tmp_path / "prior"
    assert main(["design", str(SCENE), "--candidates", str(CANDIDATES), "--out", str(out)]) == 0
    prior = json.loads((out / "design.json").read_text())
    assert "ranking" in (out / "report.html").read_text(encoding="utf-8")
    assert (out / "design.csv").read_text().splitlines()[0].startswith("name,")
    assert main(["design", str(SCENE), "--candidates", str(CANDIDATES), "--out",
                 str(out)]) == 3
    post_out = tmp_path / "post"
    result = _posterior(tmp_path / "posterior.nc")
    assert main(["design", str(SCENE), "--candidates", str(CANDIDATES), "--out", str(post_out),
                 "--from", str(result), "--no-report"]) == 0
    post = json.loads((post_out / "design.json").read_text())
    assert post["belief"].startswith("posterior of")
    # a tight posterior leaves less to learn than the prior, candidate by candidate
    for a, b in zip(post["candidates"], prior["candidates"]):
        assert a["eig"] < b["eig"]


def test_batch_option_overrides_the_files_batch_and_is_checked(tmp_path, capsys):
    out = tmp_path / "b5"
    assert main(["design", str(SCENE), "--candidates", str(CANDIDATES), "--out", str(out),
                 "--batch", "5", "--no-report"]) == 0
    batches = json.loads((out / "design.json").read_text())["greedy_batches"]
    assert [len(b["candidates"]) for b in batches] == [1, 2, 3, 4, 5]  # the file says 3
    assert all(a["candidates"] == b["candidates"][:-1] for a, b in zip(batches, batches[1:]))
    assert main(["design", str(SCENE), "--candidates", str(CANDIDATES), "--out",
                 str(tmp_path / "b0"), "--batch", "0"]) == 2
    assert "--batch must be a whole number >= 1" in capsys.readouterr().err


@pytest.mark.parametrize("about", ["all", "prediction"])
def test_laplace_se_holds_the_error_of_the_belief_covariance(about):
    """The table's Laplace se is a Bayesian bootstrap over the belief draws. On a
    linear-Gaussian test (the same information at every draw, so the per-draw se is 0)
    from 60 draws of a 6-parameter belief, its mean over 80 independent sets of draws is
    the sd of the EIG over those sets within 30 %."""
    from bayesgran.design.plan import _laplace

    rng = np.random.default_rng(3)
    p, s = 6, 60
    a = rng.standard_normal((3, p))
    fisher = np.broadcast_to(4.0 * a.T @ a, (s, p, p))
    root = rng.standard_normal((p, p))
    cov = root @ root.T + 0.5 * np.eye(p)
    grad = None if about == "all" else rng.standard_normal(p)
    eigs, ses = [], []
    for r in range(80):
        draws = rng.multivariate_normal(np.zeros(p), cov, size=s)
        assert _laplace(fisher, np.ones(s, bool), draws, grad).se == pytest.approx(0, abs=1e-9)
        est = _laplace(fisher, np.ones(s, bool), draws, grad, np.random.default_rng(r))
        eigs.append(est.eig)
        ses.append(est.se)
    assert np.mean(ses) == pytest.approx(np.std(eigs, ddof=1), rel=0.3)
