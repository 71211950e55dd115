"""``bayesgran design`` on a PSD series with evolution laws: the exact Dirichlet-multinomial
Fisher information, the adapter's law values and gradients, both estimators, and the
command on the Bard (1993) series."""

from __future__ import annotations

import copy
import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

from _design import refused_key
from bayesgran.cli import main
from bayesgran.design.evolution import EvolutionDesign, dm_fisher, dm_log_pmf
from bayesgran.design.plan import Belief, rank_candidates, read_candidates
from bayesgran.errors import SceneError
from bayesgran.evolution.laws import Law
from bayesgran.kinds import get_kind, load_data
from bayesgran.scene import load_scene

ROOT = Path(__file__).resolve().parents[1]
SCENE = ROOT / "models" / "evolution_bard1993.toml"
CANDIDATES = ROOT / "models" / "design_bard1993.toml"
# thesis fig. 3.9a fit of the Bard series (MPa): lambda_p = 0.1712 + 1.7561 exp(-0.1088 s),
# kappa_p = 0.6928 + 0.2925 exp(-0.1913 s)
TRUTH = {"lambda_p_a": 0.1712, "lambda_p_b": 1.7561, "lambda_p_r": 0.1088,
         "kappa_p_a": 0.6928, "kappa_p_b": 0.2925, "kappa_p_r": 0.1913}


@pytest.fixture(scope="module")
def adapter():
    scene = load_scene(SCENE)
    return EvolutionDesign(scene, load_data(scene))


def _near_truth(adapter, n, sd, seed=0):
    """A Gaussian belief in log parameters about the thesis fit (concentration 2000, the
    noise of data/bard1993_synthetic.csv)."""
    z0 = np.log([TRUTH[p] for p in adapter.parameters])
    draws = z0 + sd * np.random.default_rng(seed).standard_normal((n, z0.size))
    return Belief(draws, {"concentration": 2000.0})


def _classes(z):
    """Four class fractions of two log parameters (a test function, not a PSD)."""
    w = np.exp(np.stack([z[..., 0], 0.5 * z[..., 1], np.zeros_like(z[..., 0]),
                         -z[..., 0] + z[..., 1] - 3.0], axis=-1))
    return w / w.sum(axis=-1, keepdims=True)


def test_dm_log_pmf_is_scipys_dirichlet_multinomial():
    rng = np.random.default_rng(1)
    alpha = np.array([0.7, 3.0, 12.0, 0.2])
    for _ in range(5):
        x = rng.multinomial(30, rng.dirichlet(alpha))
        assert dm_log_pmf(x, alpha) == pytest.approx(
            stats.dirichlet_multinomial.logpmf(x, alpha, 30), rel=1e-12)


def test_dm_fisher_is_the_mean_outer_product_of_simulated_scores():
    """The exact information against E[s s'] over 200,000 simulated analyses, the score s
    by central differences of the log pmf (no digamma identity used)."""
    z0, c, n, h = np.array([-1.0, 0.4]), 40.0, 200, 1e-5
    eye = h * np.eye(2)
    jac = np.stack([(_classes(z0 + e) - _classes(z0 - e)) / (2 * h) for e in eye], axis=-1)
    exact = dm_fisher(jac[None], _classes(z0)[None], c, n)[0]
    rng = np.random.default_rng(2)
    x = rng.multinomial(n, rng.dirichlet(c * _classes(z0), size=200_000))
    score = np.stack([(dm_log_pmf(x, c * _classes(z0 + e)) - dm_log_pmf(x, c * _classes(z0 - e)))
                      / (2 * h) for e in eye], axis=-1)
    mc = score.T @ score / len(x)
    assert np.allclose(mc, exact, rtol=0.02, atol=0.02 * np.abs(exact).max())
    # large alpha: the quasi-likelihood form n (1 + c)/(n + c) J' diag(1/p) J
    big = dm_fisher(jac[None], _classes(z0)[None], 1e5, n)[0]
    quasi = n * (1 + 1e5) / (n + 1e5) * jac.T @ (jac / _classes(z0)[:, None])
    assert np.allclose(big, quasi, rtol=0.01)
    # small classes: the exact information exceeds the quasi-likelihood form
    small = n * (1 + c) / (n + c) * jac.T @ (jac / _classes(z0)[:, None])
    assert np.all(np.linalg.eigvalsh(exact - small) > 0)


def test_law_value_and_prediction_gradient_are_the_exponential_law(adapter):
    assert adapter.parameters == tuple(TRUTH)
    belief = _near_truth(adapter, 5, 0.2)
    v = np.exp(belief.draws)
    s = 50.0
    a, b, r = v[:, 0], v[:, 1], v[:, 2]
    assert np.allclose(adapter.law_value("lambda_p", s, belief.draws), a + b * np.exp(-r * s),
                       rtol=1e-13)
    grad = adapter.prediction_gradient({"name": "lambda_p", "load": s}, belief)
    e = np.exp(-r * s)
    assert np.allclose(grad[:, :3], np.column_stack([a, b * e, -b * r * s * e]), rtol=1e-7)
    assert np.all(grad[:, 3:] == 0.0)


def test_a_curve_informs_two_directions_and_fewer_sieves_teach_less(adapter):
    """One sieve curve measures lambda_p and kappa_p at its load: the information about
    the six law parameters has rank 2. Sieving on a subset of the sieves merges classes,
    which cannot add information: the difference is positive semi-definite for the plain
    Dirichlet-multinomial, which is closed under merging classes (class floor 0; the
    floor, one mass unit per class, is not, and moves the difference by ~3e-4)."""
    spec = read_candidates(CANDIDATES, adapter)
    adapter = copy.copy(adapter)
    adapter.spec = replace(adapter.spec, class_floor=0.0)
    by_name = {c.name: c for c in spec.candidates}
    belief = _near_truth(adapter, 8, 0.1)
    full = by_name["1D compression to 50 MPa"]
    fewer = by_name["1D compression to 50 MPa, 4 sieves"]
    info, ok = adapter.fisher([full, fewer], belief)
    assert ok[full.name].all()
    for f, g in zip(info[full.name], info[fewer.name]):
        lam = np.linalg.eigvalsh(f)
        assert lam[-2] > 1.0 and np.all(np.abs(lam[:-2]) < 1e-6 * lam[-1])
        assert np.linalg.eigvalsh(f - g).min() > -1e-8 * lam[-1]
        assert np.trace(f - g) > 0.01 * np.trace(f)


def test_a_draw_whose_law_leaves_its_support_is_a_failed_draw(adapter):
    """A lambda_p law that falls linearly (a + b (1 - r s/5), as ``linear_br`` does in
    Br*) is negative at 50 MPa for some draws: those draws are failed draws of the candidate
    (zero information, out of the nested reference), not floored to a tiny lambda_p."""
    adapter = copy.copy(adapter)
    falling = Law("falling", "lambda_p", ("a", "b", "r"), "load",
                  lambda s, p, xp: p["a"] + p["b"] * (1 - p["r"] * s / 5))
    adapter.laws = {**adapter.laws, "lambda_p": (falling, *adapter.laws["lambda_p"][1:])}
    spec = read_candidates(CANDIDATES, adapter)
    cand = next(c for c in spec.candidates if c.name == "1D compression to 50 MPa")
    belief = _near_truth(adapter, 200, 0.3, seed=5)
    v = np.exp(belief.draws)
    negative = v[:, 0] + v[:, 1] * (1 - v[:, 2] * 10.0) <= 0
    assert 20 < negative.sum() < 180
    info, ok = adapter.fisher([cand], belief)
    assert np.array_equal(ok[cand.name], ~negative)
    assert np.all(info[cand.name][negative] == 0.0)
    seen, class_probs = [], adapter.class_probs
    adapter.class_probs = lambda c, z: seen.append(np.atleast_2d(z)) or class_probs(c, z)
    adapter.nested([cand], belief, 20, 20, np.random.default_rng(0))
    z = np.concatenate(seen)
    assert np.all(np.exp(z[:, 0]) + np.exp(z[:, 1]) * (1 - np.exp(z[:, 2]) * 10.0) > 0)


def test_laplace_agrees_with_nested_monte_carlo_from_a_tight_belief(adapter):
    """With a belief of sd 0.03 in each log parameter (a well-calibrated series) nested
    Monte Carlo is a reference (inner ESS >= 10), and the Laplace EIG matches it within
    3 se + 5 % at three loads, about all parameters and about the target (lambda_p at
    50 MPa, whose nested reference weighs the inner draws)."""
    spec = read_candidates(CANDIDATES, adapter)
    picks = [c for c in spec.candidates if c.load in (2.0, 50.0, 250.0) and
             len(c.sieves_mm) > 4]
    spec = replace(spec, candidates=tuple(picks), nested_outer=300, nested_inner=300)
    table = rank_candidates(spec, adapter, _near_truth(adapter, 300, 0.03, seed=4))
    for row in table["candidates"]:
        assert row["nested_reliable"], row
        gap = abs(row["eig_all_laplace"] - row["eig_all_nested"])
        assert gap < 3 * row["eig_all_nested_se"] + 0.05 * row["eig_all_nested"], row
        assert abs(row["eig"] - row["eig_nested"]) < (3 * row["eig_nested_se"]
                                                      + 0.05 * row["eig_nested"]), row


@pytest.mark.parametrize("text, key", [
    ('[[candidate]]\nkind = "compression"\n', "candidate[0].load"),
    ('[[candidate]]\nkind = "compression"\nload = 5.0\nsieves_mm = [0.3, 0.2]\n',
     "candidate[0].sieves_mm"),
    ('[[candidate]]\nkind = "compression"\nload = 5.0\nsieves_mm = [0.3, 2.5]\n',
     "candidate[0].sieves_mm"),
    ('[[candidate]]\nkind = "compression"\nload = 5.0\np0_kPa = 100.0\n', "candidate[0]"),
    ('[design]\nprediction = { name = "lambda_p", stress = 5.0 }\n[[candidate]]\n'
     'kind = "compression"\nload = 5.0\n', "design.prediction"),
])
def test_candidates_file_errors_name_the_key(tmp_path, adapter, text, key):
    assert refused_key(tmp_path, adapter, text) == key


@pytest.mark.parametrize("scene, key", [("coop2004_vs1.toml", "evolution"),
                                        ("energy_carbonate_sand.toml", "evolution.group")])
def test_series_the_design_cannot_plan_are_refused_with_the_reason(scene, key):
    scene = load_scene(ROOT / "models" / scene)
    with pytest.raises(SceneError) as err:
        get_kind(scene.kind, scene.path).design_adapter(scene, load_data(scene))
    assert err.value.key == key


def test_design_command_on_the_bard_series_from_the_prior(tmp_path):
    """From the prior, 50 MPa (the prediction's own load) ranks first; every candidate's
    EIG is positive and finite, and the table names the prediction."""
    out = tmp_path / "design"
    cands = tmp_path / "cands.toml"
    text = CANDIDATES.read_text(encoding="utf-8")
    cands.write_text(text.replace("draws = 400", "draws = 200").replace(
        "nested_outer = 600", "nested_outer = 50").replace("nested_inner = 400",
                                                           "nested_inner = 50"))
    assert main(["design", str(SCENE), "--candidates", str(cands), "--out", str(out)]) == 0
    table = json.loads((out / "design.json").read_text())
    rows = sorted(table["candidates"], key=lambda r: r["rank"])
    assert rows[0]["name"] == "1D compression to 50 MPa"
    assert all(np.isfinite(r["eig"]) and r["eig"] > 0 for r in rows)
    assert table["target"] == "lambda_p from its law at 50 MPa"
    assert (out / "report.html").exists()
