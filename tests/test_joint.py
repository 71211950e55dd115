"""Joint triaxial + PSD model (issue 6 item 1): the B_lambda coupling, its gradients,
the scene kind and one tiny end-to-end run."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from bayesgran.errors import DataError, SceneError
from bayesgran.scene import load_scene

from scenes import DATA, write_scene

ROOT = Path(__file__).resolve().parents[1]
TESTS = ("D1200", "U1200")
FREE = ("M", "a", "b")


def _curves(tests=TESTS):
    from bayesgran.io import read_sieve_csv

    return [c for c in read_sieve_csv(DATA / "changhe_rockfill_psd_after_tests.csv")
            if c.metadata.get("test") in (None, *tests)]


@pytest.fixture(scope="module")
def joint():
    """A two-test joint model at tight integrator tolerances (one JAX compilation)."""
    pytest.importorskip("jax")
    from pytensor.graph.traversal import ancestors

    from bayesgran.constitutive import CHANGHE_ROCKFILL, PARAM_NAMES
    from bayesgran.inference import joint as jt
    from bayesgran.inference import triaxial as tx
    from bayesgran.io.triaxial import read_isotropic_csv, read_triaxial_csv

    tests = [t for t in read_triaxial_csv(DATA / "changhe_rockfill_triaxial.csv")
             if t.name in TESTS]
    prog = tx.programme(tests, read_isotropic_csv(DATA / "changhe_rockfill_isotropic.csv"))
    spec = tx.TriaxialSpec(free=FREE, rtol=1e-10, atol=1e-12,
                           fixed={n: getattr(CHANGHE_ROCKFILL, n) for n in PARAM_NAMES
                                  if n not in FREE})
    psd = jt.PsdAfterTests(du=2.7)
    curves = _curves()
    model, arr = jt.build_joint_model(prog, spec, curves, psd)
    op = next(v.owner.op for v in ancestors([model["b_lambda_end"]])
              if v.owner is not None and isinstance(v.owner.op, tx.ProgrammeOp))
    truth = {n: getattr(CHANGHE_ROCKFILL, n) for n in FREE}
    truth.update(sigma_q=0.02, sigma_eps_v=0.02, sigma_u=0.02, sigma_e=0.002,
                 concentration=2000.0, lambda_pi=curves[0].metadata["lambda_p_true"])
    point = _point(model, truth, kappa_p=[c.metadata["kappa_p_true"] for c in curves])
    return {"model": model, "arr": arr, "op": op, "prog": prog, "spec": spec, "psd": psd,
            "curves": curves, "point": point, "theta": CHANGHE_ROCKFILL,
            "x": np.array([truth[n] for n in spec.free_in_order])}


def _point(model, values, kappa_p):
    """The unconstrained point of the model at constrained ``values``."""
    point = {}
    for rv in model.free_RVs:
        value = np.asarray(kappa_p if rv.name == "kappa_p" else values[rv.name], float)
        tr = model.rvs_to_transforms[rv]
        point[model.rvs_to_values[rv].name] = np.asarray(
            tr.forward(value, *rv.owner.inputs).eval() if tr is not None else value)
    return point


@pytest.mark.slow
def test_final_lambda_p_is_the_radau_b_lambda(joint):
    """The model's final PSDs at the truth have the d63.2 of the reference B_lambda."""
    from bayesgran.constitutive.model import breakage_index
    from bayesgran.constitutive.reference import reference_triaxial
    from bayesgran.psd.indices import P632, b_lambda, lambda_from_d632, ultimate_d632
    from bayesgran.psd.models import Tong

    model, prog, th = joint["model"], joint["prog"], joint["theta"]
    outs = model.replace_rvs_by_values([model["lambda_p"], model["kappa_p"],
                                        model["b_lambda_end"]])
    f = model.compile_fn(outs, inputs=model.value_vars, on_unused_input="ignore")
    lambda_p, kappa_p, b_end = f(joint["point"])
    dmax = joint["arr"].dmax[0]
    lambda_pi = joint["curves"][0].metadata["lambda_p_true"]
    lambda_pu = lambda_from_d632(ultimate_d632(dmax, 2.7), dmax)
    for k, curve in enumerate(joint["curves"][1:], start=1):
        i = prog.names.index(curve.metadata["test"])
        ref = reference_triaxial(th, prog.p0[i], prog.e_init[i], prog.axial_strain[i],
                                 bool(prog.drained[i]), e1_eval=prog.e1[i, -1:])
        b_ref = breakage_index(ref.w_p[-1], th.b)
        assert b_end[i] == pytest.approx(b_ref, rel=1e-6)
        d632 = Tong().quantile(P632, {"lambda_p": lambda_p[k], "kappa_p": kappa_p[k]}, dmax)
        measured = b_lambda(lambda_pi, lambda_from_d632(d632, dmax), lambda_pu)
        assert measured == pytest.approx(b_ref, rel=1e-6), curve.sample
        # and the generator's truth for the shipped file (same reference, same link)
        assert curve.metadata["b_lambda_true"] == pytest.approx(b_ref, rel=1e-6)
    assert lambda_p[0] == pytest.approx(lambda_pi, rel=1e-12)     # the initial grading


@pytest.mark.slow
def test_b_lambda_channel_jacobian_matches_finite_differences(joint):
    op, x = joint["op"], joint["x"]
    y, failed, jac = (np.asarray(a) for a in op.jacobian.jitted(x))
    assert y.shape[0] == 3 and failed == 0 and np.all(np.isfinite(jac))
    mask = joint["prog"].mask
    assert np.all((y[2][mask] >= 0) & (y[2][mask] < 1))
    for j, name in enumerate(joint["spec"].free_in_order):
        h = 1e-6 * x[j]
        up, down = x.copy(), x.copy()
        up[j] += h
        down[j] -= h
        fd = (np.asarray(op.value(up)[0][2]) - np.asarray(op.value(down)[0][2])) / (2 * h)
        scale = np.abs(fd).max()
        assert scale > 0, name       # M, a and b all move B_lambda (a through e_CS0)
        assert np.max(np.abs(jac[2, ..., j] - fd)) < 1e-5 * scale, name


@pytest.mark.slow
def test_joint_logp_gradient_matches_finite_differences(joint):
    model, point = joint["model"], joint["point"]
    logp, dlogp = model.compile_logp(), model.compile_dlogp()
    assert np.isfinite(logp(point))
    grad = dlogp(point)
    offset = 0
    for value in model.value_vars:
        size = int(np.prod(point[value.name].shape, dtype=int))
        for i in range(size):
            up = {k: np.array(v, float) for k, v in point.items()}
            down = {k: np.array(v, float) for k, v in point.items()}
            up[value.name].flat[i] += 1e-6
            down[value.name].flat[i] -= 1e-6
            fd = (logp(up) - logp(down)) / 2e-6
            assert grad[offset + i] == pytest.approx(fd, rel=1e-4, abs=1e-3), value.name
        offset += size
    # the sieve terms: one per curve and sieve, in the same model as the triaxial ones
    assert model["retained"].shape.eval().tolist() == [3, joint["arr"].sieve_mm.size]
    assert {"q_obs", "eps_v_obs", "u_obs", "e_obs"} <= set(model.named_vars)


def test_curves_must_name_programme_tests_and_one_initial_grading():
    from bayesgran.evolution.laws import lambda_after_breakage

    pytest.importorskip("jax")
    from bayesgran.inference.joint import curve_tests

    curves = _curves()
    assert curve_tests(curves, TESTS).tolist() == [-1, 0, 1]
    with pytest.raises(DataError, match="not in the triaxial programme"):
        curve_tests(curves, ("D1200",))
    with pytest.raises(DataError, match="exactly one initial grading"):
        curve_tests(curves[1:], TESTS)
    # T8.11 solved for lambda_c: B = 0 is the initial grading, B = 1 the ultimate one
    np.testing.assert_allclose(lambda_after_breakage(2.0, 0.3, np.array([0.0, 1.0])), [2.0, 0.3],
                               rtol=1e-15)


SCENE = f"""
[scene]
kind = "joint_triaxial_psd"
[data]
path = "{DATA}/changhe_rockfill_triaxial.csv"
isotropic = "{DATA}/changhe_rockfill_isotropic.csv"
psd = "{DATA}/changhe_rockfill_psd_after_tests.csv"
[triaxial]
free = ["M", "b"]
residuals = "iid"
[triaxial.fixed]
G0 = 400.0
mu = 0.1
lam = 0.2
N = 2.05
e_cs_ref = 0.59
a = 1.0
m = 0.3
d0 = 1.5
n = 1.0
H0 = 0.35
[psd_after_tests]
du = 2.7
"""


def test_shipped_joint_scene_is_valid_without_jax_import():
    import subprocess
    import sys

    scene = load_scene(ROOT / "models" / "joint_rockfill.toml")
    assert scene.kind == "joint_triaxial_psd" and scene.psd_path.is_file()
    assert {"a", "b"} <= set(scene.kind_spec["free"])
    assert scene.kind_spec["psd"]["du"] == 2.7
    assert "lambda_pi" in scene.kind_spec["psd"]["priors"]
    assert "lambda_pi" not in scene.kind_spec["priors"]         # the triaxial block's
    code = ("import sys; from bayesgran.scene import load_scene; "
            f"load_scene({str(ROOT / 'models' / 'joint_rockfill.toml')!r}); "
            "print('jax' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True)
    assert out.stdout.strip() == "False"


@pytest.mark.parametrize("edit, key, fragment", [
    ((f'psd = "{DATA}/changhe_rockfill_psd_after_tests.csv"\n', ""), "data.psd",
     "needs \\[data\\] psd"),
    (("du = 2.7", "du = 3.2"), "psd_after_tests.du", "in \\(0, 3\\)"),
    (("du = 2.7", "dmax = 60.0"), "psd_after_tests.dmax", "unknown key"),
    (("du = 2.7", 'dmax_mm = "6 cm"'), "psd_after_tests.dmax_mm", "dmax_mm = 60"),
    (("[psd_after_tests]", '[priors]\nlambda_p = { dist = "LogNormal", mu = 0.0, '
                           'sigma = 1.0 }\n[psd_after_tests]'), "priors.lambda_p",
     "priors.lambda_pi"),
    (("[psd_after_tests]", '[priors]\nkappa_q = { dist = "LogNormal", mu = 0.0, '
                           'sigma = 1.0 }\n[psd_after_tests]'), "priors.kappa_q", "not free"),
    (('free = ["M", "b"]', 'free = ["M", "c"]'), "triaxial.free", "unknown"),
])
def test_joint_scene_errors_name_the_key(tmp_path, edit, key, fragment):
    text = SCENE.replace(*edit)
    assert text != SCENE
    with pytest.raises(SceneError, match=fragment) as err:
        load_scene(write_scene(tmp_path, text))
    assert err.value.key == key


def test_psd_block_belongs_to_joint_scenes(tmp_path):
    text = SCENE.replace('kind = "joint_triaxial_psd"', 'kind = "triaxial"')
    with pytest.raises(SceneError, match="belongs to another scene kind") as err:
        load_scene(write_scene(tmp_path, text))
    assert err.value.key == "psd_after_tests"
    text = text.replace("[psd_after_tests]\ndu = 2.7\n", "")
    with pytest.raises(SceneError, match="psd is a key of joint_triaxial_psd scenes") as err:
        load_scene(write_scene(tmp_path, text))
    assert err.value.key == "data.psd"


def _subset(src: Path, dst: Path, keep) -> Path:
    lines = src.read_text().splitlines()
    header = next(i for i, ln in enumerate(lines) if not ln.startswith("#"))
    dst.write_text("\n".join(lines[:header + 1] + [ln for ln in lines[header + 1:]
                                                   if keep(ln)]) + "\n")
    return dst


@pytest.mark.slow
def test_joint_scene_runs_and_reports(tmp_path):
    """Two tests, two free parameters, one short chain: the workflow, not the study."""
    pytest.importorskip("jax")
    from bayesgran._arviz import az
    from bayesgran.cli import main

    tri = _subset(DATA / "changhe_rockfill_triaxial.csv", tmp_path / "tri.csv",
                  lambda ln: ln.split(",")[0] in TESTS)
    psd = _subset(DATA / "changhe_rockfill_psd_after_tests.csv", tmp_path / "psd.csv",
                  lambda ln: ln.split(",")[0] in ("initial", *(f"after {t}" for t in TESTS)))
    text = (SCENE.replace(f"{DATA}/changhe_rockfill_triaxial.csv", str(tri))
            .replace(f"{DATA}/changhe_rockfill_psd_after_tests.csv", str(psd))
            .replace('free = ["M", "b"]', f'free = ["M", "b"]\ntruth_path = '
                     f'"{DATA}/triaxial_truth.csv"\ntruth_material = "changhe_rockfill"\n'
                     "predictive_draws = 10")
            + "[sampler]\ndraws = 20\ntune = 20\nchains = 1\ncores = 1\nrandom_seed = 3\n")
    out = tmp_path / "out"
    assert main(["run", str(write_scene(tmp_path, text)), "--out", str(out), "--quiet"]) == 0
    idata = az.from_netcdf(out / "posterior.nc")
    post = idata.posterior
    assert post.attrs["scene_kind"] == "triaxial"
    assert "psd_after_tests" in post.attrs["joint_blocks"]
    assert post["lambda_p"].dims == ("chain", "draw", "sample")
    assert post["b_lambda_end"].dims == ("chain", "draw", "test")
    assert post.sizes["draw"] == 20
    pred = idata.predictions
    assert pred["passing_rep"].dims == ("chain", "draw", "sample", "sieve")
    assert pred.sizes["draw"] == 10                  # every 2nd of the 20 draws
    # the PSD predictions are on the draws of the triaxial ones: the B_lambda,end of
    # the stored paths and the lambda_p of the stored curves obey the same link
    from bayesgran.psd.indices import P632

    cd = idata.constant_data
    d632 = np.array([np.interp(P632, pred["passing_model"].values[0, j, k],
                               pred["size"].values) for j in range(10) for k in (1, 2)])
    lam = d632 / (cd["dmax"].values[0] - d632)
    b_path = pred["b_lambda"].values[0, :, :, -1]            # (draw, test) at the end
    lam_pi = post["lambda_pi"].values[0, ::2]
    lam_link = lam_pi[:, None] - b_path * (lam_pi[:, None] - cd.attrs["lambda_pu"])
    np.testing.assert_allclose(lam, lam_link.reshape(-1), rtol=2e-2)
    assert "retained" in idata.log_likelihood and "q_obs" in idata.log_likelihood
    ident = __import__("json").loads(post.attrs["identification"])
    assert ident["groups"][-2:] == ["final PSDs", "all + final PSDs"]
    b = ident["parameters"].index("b")
    all_row, joint_row = ident["contraction"][-3], ident["contraction"][-1]
    assert joint_row[b] > all_row[b]                  # the sieve curves inform b
    html = (out / "report.html").read_text()
    assert "PSD after each test" in html and "data:image/png;base64," in html
