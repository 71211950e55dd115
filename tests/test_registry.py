"""The scene-kind registry: every kind resolved by name, nothing else; a kind added in
one module plus one registry line validates, runs, reports and recovers."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from bayesgran._arviz import az
from bayesgran.cli import main
from bayesgran.errors import SceneError
from bayesgran.kinds import (REGISTRY, SceneKind, added_kinds, get_kind, known_kinds,
                             recovering_kinds, register_kind)
from bayesgran.report.study import read_study
from bayesgran.scene import load_scene

from scenes import write_scene

ROOT = Path(__file__).resolve().parents[1]
TOY = """
[scene]
kind = "toy"
[data]
path = "readings.csv"
[toy]
sd = 0.5
[sampler]
draws = 200
tune = 200
chains = 2
cores = 1
random_seed = 3
"""


@pytest.fixture
def toy(tmp_path, monkeypatch):
    """The toy kind registered (and removed again), and a scene of 8 readings."""
    monkeypatch.setitem(REGISTRY, "toy", "toy_kind:ToyKind")
    (tmp_path / "readings.csv").write_text("x\n" + "\n".join(
        f"{v}" for v in (2.1, 1.7, 2.4, 1.9, 2.2, 2.0, 1.6, 2.3)) + "\n")
    yield write_scene(tmp_path, TOY)
    from bayesgran import kinds
    kinds._LOADED.pop("toy", None)


def test_every_registered_kind_resolves_to_a_kind_of_its_name():
    assert known_kinds() == sorted(["psd", "weibull", "breakage_matrix", "markov",
                                    "triaxial", "joint_triaxial_psd"])
    for name in known_kinds():
        kind = get_kind(name)
        assert isinstance(kind, SceneKind) and kind.name == name
    assert recovering_kinds() == known_kinds()     # every shipped kind recovers


def test_an_unknown_kind_is_refused_with_the_known_ones(tmp_path):
    with pytest.raises(SceneError, match="unknown scene kind 'ring_shear'") as err:
        load_scene(write_scene(tmp_path, '[scene]\nkind = "ring_shear"\n[data]\npath = "x"\n'))
    assert err.value.key == "scene.kind"
    assert all(name in err.value.rule for name in known_kinds())


def test_a_registration_names_module_and_class():
    with pytest.raises(ValueError, match="module:Class"):
        register_kind("toy", "toy_kind.ToyKind")


def test_a_psd_scene_imports_no_jax():
    code = ("import sys\nfrom bayesgran.kinds import load_data\n"
            "from bayesgran.scene import load_scene\n"
            f"scene = load_scene({str(ROOT / 'models' / 'demo.toml')!r})\n"
            "load_data(scene)\nassert 'jax' not in sys.modules, 'jax imported'\n")
    subprocess.run([sys.executable, "-c", code], check=True, cwd=ROOT)


def test_a_section_of_the_toy_kind_is_known_only_with_it(toy, tmp_path):
    assert load_scene(toy).kind_spec == {"sd": 0.5}
    assert added_kinds("toy") == {"toy": "toy_kind:ToyKind"} and added_kinds("psd") == {}
    text = toy.read_text().replace('kind = "toy"', 'kind = "weibull"')
    other = tmp_path / "other"
    other.mkdir()
    with pytest.raises(SceneError, match=r"has no \[toy\] section") as err:
        load_scene(write_scene(other, text))
    assert "toy" in err.value.rule


@pytest.mark.slow
def test_a_toy_kind_validates_runs_reports_and_recovers(toy, tmp_path, capsys):
    assert main(["validate", str(toy)]) == 0
    assert "valid; toy scene" in capsys.readouterr().out
    out = tmp_path / "out"
    assert main(["run", str(toy), "--out", str(out), "--quiet"]) == 0
    idata = az.from_netcdf(out / "posterior.nc")
    assert idata.posterior.attrs["scene_kind"] == "toy"
    # conjugate posterior of the mean: N(n xbar / (n + s^2/10^2), s^2 / (n + s^2/10^2))
    mean = idata.posterior["mu"].values.mean()
    assert abs(mean - 2.025) < 0.05
    assert "Parameters" in (out / "report.html").read_text()
    again = tmp_path / "again"
    assert main(["report", str(out / "posterior.nc"), "--out", str(again)]) == 0
    assert (again / "report.html").exists()
    study = tmp_path / "study"
    assert main(["recover", str(toy), "--replicates", "4", "--workers", "2", "--draws", "100",
                 "--tune", "100", "--sbc-draws", "19", "--out", str(study),
                 "--no-report"]) == 0
    assert "scene: 4 of 4 replicates calibrated" in capsys.readouterr().out
    result = read_study(study / "study.nc")
    assert list(result["parameter"].values) == ["mu"]
    # the conjugate posterior sd is 0.5 / sqrt(8) = 0.18; the prior's is 10
    assert float(result["contraction_median"].sel(parameter="mu")) > 0.99
