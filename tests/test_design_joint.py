"""Designs of joint triaxial + PSD programmes: a sieve analysis after a candidate test.
lambda_p after the test against finite differences of the simulation, the sieve's
information against the exact Dirichlet-multinomial one by hand, Laplace against nested
Monte Carlo, and the command on joint_rockfill.toml."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("jax")

from _design import refused_key  # noqa: E402
from bayesgran.cli import main  # noqa: E402
from bayesgran.constitutive import CHANGHE_ROCKFILL  # noqa: E402
from bayesgran.design.evolution import dm_fisher  # noqa: E402
from bayesgran.design.joint import JointDesign, SievedCandidate  # noqa: E402
from bayesgran.design.plan import Belief, DesignSpec, rank_candidates  # noqa: E402
from bayesgran.kinds import load_data  # noqa: E402
from bayesgran.scene import load_scene  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
SCENE = ROOT / "models" / "joint_rockfill.toml"
CANDIDATES = ROOT / "models" / "design_joint_rockfill.toml"
NOISE = {"sigma_q": np.float64(0.02), "sigma_eps_v": np.float64(0.03),
         "sigma_u": np.float64(0.03), "sigma_e": np.float64(0.002)}
LAMBDA_PI = 3.0      # lambda_p of a uniform initial grading (data/make_joint_psd.py: ~3)
D1000 = SievedCandidate("D1000", "drained", 1000.0, 0.35, points=15)
D1000_SIEVED = replace(D1000, name="D1000 + sieve", sieve=True)


@pytest.fixture(scope="module")
def adapter():
    scene = load_scene(SCENE)
    return JointDesign(scene, load_data(scene))


def _belief(adapter, n, sd, seed=0):
    """n draws about table 8.1's Changhe rockfill (and lambda_pi), sd in each log
    parameter; the noise of data/make_triaxial.py, concentration 1000."""
    z0 = np.log([*(getattr(CHANGHE_ROCKFILL, p) for p in adapter.constitutive), LAMBDA_PI])
    draws = z0 + sd * np.random.default_rng(seed).standard_normal((n, z0.size))
    return Belief(draws, {"noise": NOISE, "concentration": 1000.0})


def test_lambda_p_after_a_test_by_finite_differences_of_the_simulation(adapter):
    belief = _belief(adapter, 2, 0.05)
    _, good, lam, d_lam = adapter._breakage([D1000_SIEVED], belief)
    assert good.all() and np.all((lam > adapter.psd.lambda_pu) & (lam < LAMBDA_PI * 1.2))
    h = 1e-5
    for s, z in enumerate(belief.draws):
        fd = []
        for e in np.eye(z.size):
            up = adapter._breakage([D1000_SIEVED], Belief((z + h * e)[None], belief.extra))[2]
            down = adapter._breakage([D1000_SIEVED], Belief((z - h * e)[None], belief.extra))[2]
            fd.append((up - down)[0, 0] / (2 * h))
        np.testing.assert_allclose(d_lam[s, 0], fd, rtol=2e-4, atol=1e-6 * np.abs(fd).max())


def test_a_sieve_adds_the_dirichlet_multinomial_information_of_lambda_p(adapter):
    """Sieved minus unsieved information is g g' times the information about ln
    lambda_pc with kappa_p marginalised, built here from dm_fisher by hand; it is rank 1
    and informs lambda_pi, which the test alone does not."""
    belief = _belief(adapter, 3, 0.05)
    info, ok = adapter.fisher([D1000, D1000_SIEVED], belief)
    assert ok[D1000.name].all() and ok[D1000_SIEVED.name].all()
    extra = info[D1000_SIEVED.name] - info[D1000.name]
    assert np.all(info[D1000.name][:, -1, :] == 0.0)
    _, _, lam, d_lam = adapter._breakage([D1000_SIEVED], belief)
    lam, g = lam[:, 0], d_lam[:, 0] / lam[:, :1]
    kappa = adapter._kappa_draws(3)
    h = 1e-6

    def probs(dl, dk):
        return adapter._class_probs(lam * np.exp(dl), kappa * np.exp(dk))

    jac = np.stack([(probs(h, 0) - probs(-h, 0)) / (2 * h),
                    (probs(0, h) - probs(0, -h)) / (2 * h)], axis=-1)
    i2 = dm_fisher(jac, probs(0, 0), 1000.0, adapter.n_units)
    sigma = adapter.kappa_prior[1]
    post = np.linalg.inv(i2 + np.diag([1e-12, sigma ** -2]))   # flat on ln lambda_pc
    marginal = 1.0 / post[:, 0, 0]                               # its precision
    want = marginal[:, None, None] * g[:, :, None] * g[:, None, :]
    np.testing.assert_allclose(extra, want, rtol=1e-6, atol=1e-9 * np.abs(want).max())
    assert np.all(extra[:, -1, -1] > 0)
    for m in extra:
        lam_m = np.linalg.eigvalsh(m)
        assert np.all(np.abs(lam_m[:-1]) < 1e-8 * lam_m[-1])


def test_laplace_agrees_with_nested_monte_carlo_for_a_sieved_test(adapter):
    """Nested Monte Carlo is a reference (inner ESS >= 10) where the test teaches about
    1 nat: a belief of sd 0.05 in each log parameter, 20 times the synthetic data's noise
    on the curves and a sieve concentration of 200 (at the data's noise a drained test
    teaches ~5 nats against that belief, inner ESS 2). About all parameters the two
    estimators agree within 3 se + 10 %. About lambda_p after the 5 MPa test Laplace is
    lower: measured 0.129 against 0.162 +- 0.008 for the plain test and 0.331 against
    0.364 +- 0.013 sieved (M = 120, inner ESS 43 and 32); within 3 se + 25 %. Sieving
    adds information by both estimators."""
    noise = {k: 20.0 * v for k, v in NOISE.items()}
    belief = _belief(adapter, 120, 0.05, seed=5)
    belief = replace(belief, extra={"noise": noise, "concentration": 200.0})
    spec = DesignSpec(prediction={"name": "lambda_p", "kind": "drained", "p0_kPa": 5000.0,
                                  "e_init": 0.35, "axial_strain": 0.25},
                      batch=1, draws=120, nested_outer=400, nested_inner=120, seed=2,
                      candidates=(D1000, D1000_SIEVED))
    rows = {r["name"]: r for r in rank_candidates(spec, adapter, belief)["candidates"]}
    for r in rows.values():
        assert r["nested_reliable"] and r["failed_draws"] == 0, r
        for fast, ref, rel in (("eig_all_laplace", "eig_all_nested", 0.1),
                               ("eig", "eig_nested", 0.25)):
            assert abs(r[fast] - r[ref]) < 3 * r[ref + "_se"] + rel * r[ref], (fast, r)
    sieved, plain = rows[D1000_SIEVED.name], rows[D1000.name]
    assert sieved["eig"] > plain["eig"] + 0.1
    assert sieved["eig_nested"] > plain["eig_nested"] + 3 * sieved["eig_nested_se"]


@pytest.mark.parametrize("text, key", [
    ('[[candidate]]\nkind = "drained"\np0_kPa = 1000.0\ne_init = 0.35\nsieve = "yes"\n',
     "candidate[0].sieve"),
    ('[[candidate]]\nkind = "oedometer"\nsigma_v_kPa = 1000.0\ne_init = 0.35\n',
     "candidate[0].kind"),
    ('[[candidate]]\nkind = "isotropic"\np0_kPa = 1000.0\ne_init = 0.35\nsieve = true\n',
     "candidate[0]"),
    ('[design]\nprediction = { name = "kappa_p", kind = "drained", p0_kPa = 1.0, '
     'e_init = 0.35, axial_strain = 0.2 }\n[[candidate]]\nkind = "isotropic"\n'
     'p0_kPa = 1000.0\ne_init = 0.35\n', "design.prediction"),
])
def test_candidates_file_errors_name_the_key(tmp_path, adapter, text, key):
    assert refused_key(tmp_path, adapter, text) == key


def test_design_command_on_the_joint_scene_from_the_prior(tmp_path):
    """From the prior (small sizes), every sieved test teaches more about lambda_p after
    the 5 MPa test than the same test unsieved, and the table says which is sieved."""
    cands = tmp_path / "cands.toml"
    text = CANDIDATES.read_text(encoding="utf-8")
    cands.write_text(text.replace("draws = 100", "draws = 20").replace(
        "nested_outer = 1000", "nested_outer = 20").replace("nested_inner = 100",
                                                            "nested_inner = 20"))
    out = tmp_path / "design"
    assert main(["design", str(SCENE), "--candidates", str(cands), "--out", str(out),
                 "--no-report"]) == 0
    table = json.loads((out / "design.json").read_text())
    rows = {r["name"]: r for r in table["candidates"]}
    assert table["target"].startswith("lambda_p after a drained test at p0 = 5000 kPa")
    for name, row in rows.items():
        if row.get("sieve"):
            assert row["eig"] > rows[name.removesuffix(" + sieve")]["eig"], name
    assert sum(bool(r.get("sieve")) for r in rows.values()) == 5


def test_belief_from_a_posterior_keeps_each_draws_lambda_pi(adapter):
    """lambda_pi of each belief draw is the same posterior draw's as its constitutive
    parameters (the posterior here has lambda_pi = G0 / 100 in every draw)."""
    import arviz as az

    rng = np.random.default_rng(1)
    post = {p: getattr(CHANGHE_ROCKFILL, p) * np.exp(0.1 * rng.standard_normal((2, 300)))
            for p in adapter.constitutive}
    post.update(lambda_pi=post["G0"] / 100.0, concentration=np.full((2, 300), 800.0),
                sigma_q=np.full((2, 300), 0.03))
    belief = adapter.belief(50, np.random.default_rng(3), az.from_dict(posterior=post))
    g0 = adapter.parameters.index("G0")
    np.testing.assert_allclose(belief.draws[:, -1], belief.draws[:, g0] - np.log(100.0),
                               rtol=0, atol=1e-12)
    assert len(np.unique(belief.draws[:, g0])) == 50
    assert belief.extra["concentration"] == 800.0
    assert belief.extra["noise"]["sigma_q"] == pytest.approx(0.03)
