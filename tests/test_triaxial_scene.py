"""Triaxial scenes (issue 5): validation before anything runs, and one end-to-end run."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from bayesgran.cli import main
from bayesgran.errors import SceneError
from bayesgran.scene import load_scene

from scenes import DATA, TRIAXIAL, TRUTH, write_scene

ROOT = Path(__file__).resolve().parents[1]

@pytest.mark.parametrize("name", ["rockfill_triaxial", "cambria_triaxial"])
def test_shipped_triaxial_scenes_are_valid(name):
    scene = load_scene(ROOT / "models" / f"{name}.toml")
    assert scene.kind == "triaxial" and scene.isotropic_path.is_file()
    assert len(scene.kind_spec["free"]) >= 8
    assert scene.kind_spec["truth_path"].is_file()


@pytest.mark.parametrize("edit, key, fragment", [
    (('free = ["G0", "M", "H0"]', 'free = ["G0", "M", "H1"]'), "triaxial.free", "unknown"),
    (("mu = 0.1,", "mu = 0.1, G0 = 400.0,"), "triaxial.fixed", "both free and fixed"),
    (("mu = 0.1,", ""), "triaxial", "neither free nor fixed"),
    (("mu = 0.1,", 'mu = "low",'), "triaxial.fixed.mu", "a number"),
    (("mu = 0.1,", "mu = 0.1, zeta = 1.0,"), "triaxial.fixed.zeta", "unknown parameter"),
    (("[triaxial]", '[triaxial]\nnuts_sampler = "emcee"'), "triaxial.nuts_sampler", "numpyro"),
    (("[triaxial]", "[triaxial]\nrtol = -1e-6"), "triaxial.rtol", "> 0"),
    (("[triaxial]", '[triaxial]\ntruth_path = "t.csv"'), "triaxial.truth_path", "both"),
    (("[triaxial]", "[triaxial]\nsteps = 100"), "triaxial.steps", "unknown key"),
    (("[triaxial]", '[priors]\nm = { dist = "LogNormal", mu = 0.0, sigma = 1.0 }\n[triaxial]'),
     "priors.m", "not free"),
])
def test_triaxial_scene_errors_name_the_key(tmp_path, edit, key, fragment):
    text = TRIAXIAL.replace(*edit)
    assert text != TRIAXIAL
    with pytest.raises(SceneError, match=fragment) as err:
        load_scene(write_scene(tmp_path, text))
    assert err.value.key == key


def test_isotropic_key_belongs_to_triaxial_scenes(tmp_path):
    text = f'[data]\npath = "{DATA}/bard1993_synthetic.csv"\nisotropic = "x.csv"\n'
    with pytest.raises(SceneError, match="isotropic is a key of triaxial, joint_triaxial_psd scenes") as err:
        load_scene(write_scene(tmp_path, text))
    assert err.value.key == "data.isotropic"


def test_bad_triaxial_data_fails_before_sampling(tmp_path, capsys):
    bad = tmp_path / "bad.csv"
    lines = (DATA / "changhe_rockfill_triaxial.csv").read_text().splitlines()
    header = next(i for i, ln in enumerate(lines) if ln.startswith("test,"))
    row = lines[header + 3].split(",")
    row[2] = "-400"                                   # negative confining pressure
    lines[header + 3] = ",".join(row)
    bad.write_text("\n".join(lines) + "\n")
    text = TRIAXIAL.replace(f"{DATA}/changhe_rockfill_triaxial.csv", str(bad))
    out = tmp_path / "out"
    assert main(["run", str(write_scene(tmp_path, text)), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "bad.csv" in err and "p0_kPa" in err
    assert not out.exists()


@pytest.mark.slow
def test_triaxial_scene_runs_end_to_end(tmp_path):
    """Three free parameters, short chains: the workflow, not the converged study."""
    text = TRIAXIAL + TRUTH + """predictive_draws = 20
[sampler]
draws = 60
tune = 60
chains = 2
cores = 2
random_seed = 4
"""
    out = tmp_path / "out"
    assert main(["run", str(write_scene(tmp_path, text)), "--out", str(out), "--quiet"]) == 0
    from bayesgran._arviz import az

    idata = az.from_netcdf(out / "posterior.nc")
    assert idata.posterior.attrs["scene_kind"] == "triaxial"
    assert json.loads(idata.posterior.attrs["truth"])["G0"] == 400.0
    for group in ("prior", "predictions", "constant_data", "log_likelihood"):
        assert group in idata.groups()
    ss = idata.sample_stats
    assert int(ss.simulations.sum()) > 0 and "simulation_failures" in ss
    pred = idata.predictions
    assert pred.q.dims == ("chain", "draw", "test", "step") and pred.e1.dims == ("test", "step")
    assert np.all(pred.status.values == 0)
    for name, truth in (("G0", 400.0), ("M", 1.59), ("H0", 0.35)):
        lo, hi = np.quantile(idata.posterior[name].values, [0.005, 0.995])
        assert lo < truth < hi, name
    html = (out / "report.html").read_text()
    assert "data:image/png;base64," in html
