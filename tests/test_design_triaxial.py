"""Designs of constitutive programmes: the Fisher information of candidate isotropic,
oedometer and triaxial tests against finite differences of the closed-form ICL, of the
K0 compression line and of the forward simulation, and the ranking of small candidates
files on the rockfill scene."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("jax")

from bayesgran.constitutive import model as cm  # noqa: E402
from bayesgran.design.plan import Belief, rank_candidates, read_candidates  # noqa: E402
from bayesgran.design.triaxial import (ISO_P_MIN_KPA, TriaxialCandidate,  # noqa: E402
                                       TriaxialDesign, candidate_programme, iso_pressures)
from bayesgran.errors import SceneError  # noqa: E402
from bayesgran.kinds import load_data  # noqa: E402
from bayesgran.scene import load_scene  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
SCENE = ROOT / "models" / "rockfill_triaxial.toml"
NOISE = {"sigma_q": np.float64(0.02), "sigma_eps_v": np.float64(0.03),
         "sigma_u": np.float64(0.03), "sigma_e": np.float64(0.002)}


def _adapter(k0=None):
    scene = load_scene(SCENE)
    adapter = TriaxialDesign(scene, load_data(scene))
    adapter.spec = dataclasses.replace(adapter.spec, k0=k0)  # None: Jaky's K0 from M
    return adapter


def _truth(adapter):
    return np.array([getattr(cm.CHANGHE_ROCKFILL, n) for n in adapter.parameters])


def _fd_jacobian(f, lx, h=1e-5):
    return np.stack([(f(lx + h * e) - f(lx - h * e)) / (2 * h) for e in np.eye(lx.size)],
                    axis=-1)


def test_isotropic_candidate_information_by_finite_differences_of_the_icl():
    adapter = _adapter()
    cand = TriaxialCandidate("iso", "isotropic", 8000.0, 0.35, points=12)
    lx = np.log(_truth(adapter))
    names = list(adapter.parameters)

    def e(lx):
        n, lam = math.exp(lx[names.index("N")]), math.exp(lx[names.index("lam")])
        p = iso_pressures(cand)
        return cm.icl_void_ratio(p, cm.icl_pressure(0.35, n, lam), n, lam)

    j = _fd_jacobian(e, lx)
    want = j.T @ j / NOISE["sigma_e"] ** 2
    got, ok = adapter.fisher([cand], Belief(lx[None], {"noise": NOISE}))
    np.testing.assert_allclose(got["iso"][0], want, rtol=1e-6, atol=1e-6 * want.max())
    assert ok["iso"].all()
    informed = {names[i] for i in np.nonzero(np.abs(want).sum(axis=0) > 0)[0]}
    assert informed == {"N", "lam"}  # the ICL depends on nothing else


OED = TriaxialCandidate("oed", "oedometer", 20000.0, 0.35, points=12)


def _oed_draws(adapter):
    """The truth and two draws about it (log parameters)."""
    rng = np.random.default_rng(3)
    lx = np.log(_truth(adapter))
    return np.vstack([lx, lx + 0.1 * rng.standard_normal((2, lx.size))])


def _oed_closed_form(adapter, draws):
    """NumPy ``ln x -> e`` of OED after its anchor, the anchor held at the ICL of e_init
    at the draws' mean (K0: the spec's, or Jaky's from M)."""
    names = list(adapter.parameters)

    def theta(lx):
        n, lam, m = (math.exp(lx[names.index(k)]) for k in ("N", "lam", "M"))
        return n, lam, adapter.spec.k0 if adapter.spec.k0 is not None else cm.jaky_k0(m)

    n, lam, k0 = theta(draws.mean(axis=0))
    e_anchor = cm.icl_void_ratio(cm.k0_mean_stress(ISO_P_MIN_KPA, k0),
                                 cm.icl_pressure(OED.e_init, n, lam), n, lam)

    def e(lx):
        n, lam, k0 = theta(lx)
        return cm.oedometer_void_ratio(iso_pressures(OED)[1:], ISO_P_MIN_KPA, e_anchor, k0,
                                       n, lam)

    return e


@pytest.mark.parametrize("k0, informed", [(None, {"N", "lam", "M"}), (0.45, {"N", "lam"})])
def test_oedometer_candidate_information_by_finite_differences_of_the_k0_line(k0, informed):
    """J' J / sigma_e^2 at three draws, J by central differences of the closed-form K0
    line with the anchor held fixed; it informs N, lam and (through Jaky's K0) M only,
    and not M when the spec fixes K0."""
    adapter = _adapter(k0)
    draws = _oed_draws(adapter)
    e = _oed_closed_form(adapter, draws)
    got, ok = adapter.fisher([OED], Belief(draws, {"noise": NOISE}))
    assert ok["oed"].all()
    names = list(adapter.parameters)
    for s, lx in enumerate(draws):
        j = _fd_jacobian(e, lx, h=1e-6)
        want = j.T @ j / NOISE["sigma_e"] ** 2
        np.testing.assert_allclose(got["oed"][s], want, rtol=1e-6, atol=1e-6 * want.max())
        peak = np.abs(got["oed"][s]).max()
        rows = np.abs(got["oed"][s]).max(axis=0)
        assert {names[i] for i in np.nonzero(rows > 1e-12 * peak)[0]} == informed


def test_oedometer_draw_whose_lcl_lies_below_the_anchor_fails():
    """A draw with N so low that the anchor is above its LCL (the calibration's
    ``oedometer_above_lcl``: -inf) is left out, in both estimators; the truth is not."""
    adapter = _adapter()
    lx = np.log(_truth(adapter))
    low = lx.copy()
    low[adapter.parameters.index("N")] -= 1.5
    belief = Belief(np.vstack([lx, low]), {"noise": NOISE})
    fisher, ok = adapter.fisher([OED], belief)
    assert ok["oed"].tolist() == [True, False] and not fisher["oed"][1].any()
    assert adapter._oed_draws(OED, belief, False)[1].tolist() == [True, False]


def _write_candidates(tmp_path, design, *candidates):
    path = tmp_path / "cands.toml"
    path.write_text(f"[design]\n{design}\n" + "".join(
        "[[candidate]]\n" + "".join(f"{k} = {json.dumps(v)}\n" for k, v in c.items())
        for c in candidates), encoding="utf-8")
    return path


@pytest.mark.parametrize("cand, key, match", [
    ({"e_init": 0.35}, "candidate[0].sigma_v_kPa", "must be a finite number > 0"),
    ({"sigma_v_kPa": 40.0, "e_init": 0.35}, "candidate[0].sigma_v_kPa", "must exceed"),
    ({"sigma_v_kPa": 4000.0, "e_init": 0.35, "points": 1}, "candidate[0].points",
     "at least 2 points"),
    ({"p0_kPa": 4000.0, "sigma_v_kPa": 4000.0, "e_init": 0.35}, "candidate[0]",
     r"unknown keys \['p0_kPa'\] for a candidate of kind 'oedometer'")])
def test_oedometer_candidates_file_names_the_broken_key(tmp_path, cand, key, match):
    adapter = _adapter()
    path = _write_candidates(tmp_path, "", {"kind": "oedometer", **cand})
    with pytest.raises(SceneError, match=match) as err:
        read_candidates(path, adapter)
    assert err.value.key == key


def test_oedometer_candidate_parses_and_describes_its_vertical_stress(tmp_path):
    adapter = _adapter()
    path = _write_candidates(tmp_path, "", {"name": "oed", "kind": "oedometer",
                                            "sigma_v_kPa": 20000.0, "e_init": 0.35})
    (c,) = read_candidates(path, adapter).candidates
    assert (c.kind, c.p0_kPa, c.points) == ("oedometer", 20000.0, 15)
    assert c.describe() == {"name": "oed", "kind": "oedometer", "sigma_v_kPa": 20000.0,
                            "e_init": 0.35, "axial_strain": None, "points": 15}


def test_oedometer_to_a_higher_stress_informs_more_and_nested_mc_agrees(tmp_path):
    """Two oedometer candidates, 400 draws about the truth (sd 0.05 in ln x): the one to
    20 MPa has at least the Laplace EIG of the one to 1 MPa, and each one's nested Monte
    Carlo EIG (a reference here: inner ESS >= 10) is within 4 se of its Laplace EIG."""
    adapter = _adapter()
    path = _write_candidates(
        tmp_path, "draws = 400\nnested_outer = 1000\nnested_inner = 400",
        {"name": "1 MPa", "kind": "oedometer", "sigma_v_kPa": 1000.0, "e_init": 0.35},
        {"name": "20 MPa", "kind": "oedometer", "sigma_v_kPa": 20000.0, "e_init": 0.35})
    spec = read_candidates(path, adapter)
    rng = np.random.default_rng(0)
    draws = np.log(_truth(adapter)) + 0.05 * rng.standard_normal((400, len(adapter.parameters)))
    table = rank_candidates(spec, adapter, Belief(draws, {"noise": NOISE}))
    row = {r["name"]: r for r in table["candidates"]}
    assert row["20 MPa"]["eig_all_laplace"] >= row["1 MPa"]["eig_all_laplace"] > 0.1
    for r in row.values():
        assert r["nested_reliable"] and r["failed_draws"] == 0
        se = math.hypot(r["eig_all_nested_se"], r["eig_all_laplace_se"])
        assert abs(r["eig_all_nested"] - r["eig_all_laplace"]) < 4 * se


@pytest.mark.slow
def test_triaxial_candidate_information_by_finite_differences_of_the_simulation():
    """J' D^-1 J of a drained and an undrained candidate, J by central differences of the
    forward simulation (channels q and eps_v or u, sds held at the truth's scales)."""
    from bayesgran._jax import jax
    from bayesgran.inference.triaxial.model import channel_scales
    from bayesgran.inference.triaxial.simulator import make_forward

    adapter = _adapter()
    cands = [TriaxialCandidate("d", "drained", 1000.0, 0.35, 0.2, 8),
             TriaxialCandidate("u", "undrained", 2000.0, 0.35, 0.2, 8)]
    x = _truth(adapter)
    prog = candidate_programme(cands)
    forward = jax.jit(make_forward(prog, adapter.spec))

    def y(lx):
        return np.asarray(forward(np.exp(lx))[0])[:2]

    y0 = y(np.log(x))
    scales = channel_scales(y0, prog.mask)
    second = np.where(prog.drained, NOISE["sigma_eps_v"], NOISE["sigma_u"])
    sd = np.stack([NOISE["sigma_q"] * scales[0], second * scales[1]])[:, :, None]
    j = _fd_jacobian(y, np.log(x), h=1e-6) / sd[..., None]
    got, ok = adapter.fisher(cands, Belief(np.log(x)[None], {"noise": NOISE}))
    for t, c in enumerate(cands):
        want = np.einsum("cpi,cpj->ij", j[:, t], j[:, t])
        np.testing.assert_allclose(got[c.name][0], want, rtol=2e-4, atol=2e-6 * want.max())
        assert ok[c.name].all()


@pytest.mark.slow
def test_rockfill_design_ranks_compression_for_n_and_lam_and_not_for_g0(tmp_path):
    """Two candidates at 20 draws around the truth: the isotropic test says nothing about
    G0 (no shear), the drained test does; both estimators are finite."""
    adapter = _adapter()
    path = tmp_path / "cands.toml"
    path.write_text('[design]\ntarget = ["G0"]\ndraws = 20\nnested_outer = 200\n'
                    'nested_inner = 20\n'
                    '[[candidate]]\nname = "drained"\nkind = "drained"\np0_kPa = 1000.0\n'
                    'e_init = 0.35\npoints = 10\n'
                    '[[candidate]]\nname = "iso"\nkind = "isotropic"\np0_kPa = 8000.0\n'
                    'e_init = 0.35\n', encoding="utf-8")
    spec = read_candidates(path, adapter)
    rng = np.random.default_rng(0)
    z = rng.standard_normal((20, len(adapter.parameters)))
    q, _ = np.linalg.qr(z - z.mean(axis=0))  # uncorrelated draws: no information leaks
    draws = np.log(_truth(adapter)) + 0.05 * np.sqrt(19) * (q - q.mean(axis=0))
    table = rank_candidates(spec, adapter, Belief(draws, {"noise": NOISE}))
    eig = {r["name"]: r for r in table["candidates"]}
    assert eig["iso"]["eig"] < 1e-9 and eig["drained"]["eig"] > 0.1
    assert eig["drained"]["rank"] == 1
    for r in eig.values():
        assert np.isfinite(r["eig_all_nested"]) and r["failed_draws"] == 0


def test_candidate_jacobian_is_the_derivative_of_its_outcome():
    """``_jacobian`` (used by the Laplace importance-sampling reference) against central
    differences of ``_outcomes``, in the same order of points, for a shear, an isotropic
    and an oedometer candidate."""
    adapter = _adapter()
    cands = [TriaxialCandidate("u", "undrained", 2000.0, 0.35, 0.2, 6),
             TriaxialCandidate("iso", "isotropic", 8000.0, 0.35, points=5),
             TriaxialCandidate("oed", "oedometer", 5000.0, 0.35, points=5)]
    lx = np.log(_truth(adapter))
    at = {"noise": NOISE}
    anchors = {"oed": adapter._oed_anchor(cands[2], Belief(lx[None], at))}
    for c in cands:
        def outcome(v, c=c):
            return adapter._outcomes([c], Belief(v[None], at), anchors)[0][c.name][0]

        want = _fd_jacobian(outcome, lx, h=1e-6)
        got = adapter._jacobian(c, Belief(lx[None], at), anchors)[0]
        np.testing.assert_allclose(got, want, rtol=1e-4, atol=1e-6 * np.abs(want).max())


@pytest.mark.slow
def test_laplace_importance_sampling_agrees_with_laplace_where_the_test_is_nearly_linear():
    """A belief of sd 0.02 in ln x about the truth: the simulations are nearly linear over
    it, so the importance-sampling reference (its inner ESS near half of M) and the
    Laplace EIG agree about q at 20 % in a drained test at 5 MPa, within 4 se."""
    adapter = _adapter()
    cand = TriaxialCandidate("d", "drained", 1000.0, 0.35, 0.2, 8)
    prediction = {"kind": "drained", "p0_kPa": 5000.0, "e_init": 0.35, "axial_strain": 0.2}
    rng = np.random.default_rng(0)
    draws = np.log(_truth(adapter)) + 0.02 * rng.standard_normal((300, len(adapter.parameters)))
    belief = Belief(draws, {"noise": NOISE})
    got = adapter.laplace_is([cand], prediction, belief, 30, 20, np.random.default_rng(1))["d"]
    info, _ = adapter.fisher([cand], belief)
    from bayesgran.design.eig import laplace_eig
    laplace = laplace_eig(info["d"], np.cov(draws.T),
                          adapter.prediction_gradient(prediction, belief))
    assert got.n == 30 and got.inner_ess > 5
    assert abs(got.target.eig - laplace.eig) < 4 * math.hypot(got.target.se, laplace.se)
    assert got.target.eig > 0.1
