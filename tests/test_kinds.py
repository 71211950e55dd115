"""Scene kinds weibull, breakage_matrix and markov: validation and end-to-end runs."""

import pytest

from bayesgran._arviz import az
from bayesgran.cli import main
from bayesgran.errors import SceneError
from bayesgran.scene import load_scene

from scenes import MARKOV, MATRIX, WEIBULL, write_scene

FAST = """
[sampler]
draws = 200
tune = 300
chains = 4
cores = 2
random_seed = 1
"""
SCENES = {"weibull": WEIBULL,
          "breakage_matrix": MATRIX + 'replicates = ["Tm1", "Tm2", "Tm3"]\n',
          "markov": MARKOV + "xi = 0.75\n"}


@pytest.mark.parametrize("text, key, fragment", [
    ('[scene]\nkind = "ring_shear"\n[data]\npath = "x.csv"\n', "scene.kind", "unknown scene kind"),
    (SCENES["weibull"] + '[model]\npsd = "tong"\n', "model", r"has no \[model\]"),
    (SCENES["weibull"] + "[markov]\nd0_mm = 1.0\n", "markov", "another scene kind"),
    (SCENES["markov"].replace("e0 = 0.67\n", ""), "markov.e0", "void ratio e0"),
    (SCENES["markov"].replace("d_min_mm = 1.4", "d_min_mm = 1.8"), "markov.d_min_mm",
     "below d_max_mm"),
    (SCENES["breakage_matrix"] + '[matrix]\nconcentration = "each"\n',
     "matrix.concentration", "shared"),
    (SCENES["weibull"].replace("d0_mm = 1.5", 'infer = ["m"]'), "strength.infer", "unknown"),
])
def test_kind_scene_errors_name_the_key(tmp_path, text, key, fragment):
    with pytest.raises(SceneError, match=fragment) as err:
        load_scene(write_scene(tmp_path, text))
    assert err.value.key == key


def test_missing_replicate_fails_before_sampling(tmp_path, capsys):
    text = SCENES["breakage_matrix"].replace('"Tm3"]', '"Tm9"]')
    assert main(["run", str(write_scene(tmp_path, text)), "--out", str(tmp_path / "out")]) == 2
    assert "Tm9" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


@pytest.mark.slow
@pytest.mark.parametrize("kind", sorted(SCENES))
def test_kind_scene_runs_and_reports_from_the_file(tmp_path, kind):
    out = tmp_path / "out"
    assert main(["run", str(write_scene(tmp_path, SCENES[kind] + FAST)), "--out", str(out),
                 "--quiet"]) == 0
    idata = az.from_netcdf(out / "posterior.nc")
    assert idata.posterior.attrs["scene_kind"] == kind
    assert "log_likelihood" in idata.groups()
    html = (out / "report.html").read_text()
    assert "data:image/png;base64," in html and "Parameters" in html
    rebuilt = tmp_path / "again"
    assert main(["report", str(out / "posterior.nc"), "--out", str(rebuilt)]) == 0
    assert (rebuilt / "report.html").exists()
