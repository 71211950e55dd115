"""The shipped measured sieve files read unedited through their scenes' layouts, and the
rules real gradings need: side notes above the header, curves that never reach 100 %
(unbounded models only), a constant sample name."""

import numpy as np
import pytest

from bayesgran.errors import DataError, SceneError
from bayesgran.inference.sieve import sieve_arrays
from bayesgran.io import read_sieve_csv
from bayesgran.kinds import cleaning_records, load_data
from bayesgran.psd.models import MODELS
from bayesgran.scene import load_scene

from scenes import DATA, write_scene

ROOT = DATA.parent


def test_dobrany_grading_reads_as_delivered():
    """16 points, 125 mm to 0.0014 mm; the index properties and the lab's fraction
    boundaries above the header are kept as metadata lines, the boundary columns beside
    the curve ignored."""
    scene = load_scene(ROOT / "models" / "dobrany_psd.toml")
    (curve,) = load_data(scene)
    assert curve.sample == "Dobrany sand"
    assert curve.size_mm.size == 16
    assert curve.size_mm[0] == pytest.approx(0.0014042728534748876)
    assert curve.size_mm[-1] == 125.0
    assert curve.passing[0] == pytest.approx(0.01558956893839994)
    assert curve.dmax_mm == 16.0
    data = read_sieve_csv(scene.data_path, **scene.formats["sieve"])
    assert data.cleaning == ()


def test_crushed_stone_table_reads_with_its_pan_rows_listed():
    """22 curves of 5-14 sieves; the 22 closing pan rows (0 mm, 0 %) are skipped and each
    is listed; eight curves never reach 100 %."""
    scene = load_scene(ROOT / "models" / "crushed_stone_psd.toml")
    curves = load_data(scene)
    assert len(curves) == 22
    assert sorted(c.size_mm.size for c in curves)[::7] == [5, 8, 14, 14]
    records = cleaning_records(curves)
    assert len(records) == 22 and {r["rule"] for r in records} == {"pan_row"}
    assert records[0]["path"] == "lab_gradations.csv" and records[0]["line"] == 16
    assert sum(c.dmax_mm is None for c in curves) == 8
    assert max(c.size_mm[-1] for c in curves) == 250.0
    assert curves[0].metadata == {"stream": "lab"}


def test_an_unbounded_model_takes_a_curve_below_100_percent_a_bounded_one_says_what_to_give():
    scene = load_scene(ROOT / "models" / "crushed_stone_psd.toml")
    curves = [c for c in load_data(scene) if c.dmax_mm is None][:2]
    arr = sieve_arrays(curves, bounded=False)
    assert np.all(np.isinf(arr.dmax))
    # every sieve kept; the top class holds what passed no sieve: n - units at the top
    for i, c in enumerate(curves):
        assert arr.present[i].sum() == c.size_mm.size
        top = arr.is_top[i]
        assert arr.units[i][top][0] == 1000 - round(1000 * c.passing[-1])
        assert np.all(np.isfinite(arr.lower[i])) and np.all(np.isfinite(arr.upper[i]))
    model = MODELS["rosin_rammler"]
    log_p_top = model.logsf(arr.lower[0][arr.is_top[0]], {"a": 5.0, "b": 1.0})
    assert np.isfinite(log_p_top).all()
    with pytest.raises(DataError, match="never reaches 100 % passing.*dmax_mm column"):
        sieve_arrays(curves, bounded=True)


def test_side_notes_above_the_header_are_kept_a_mapped_line_must_be_label_value(tmp_path):
    path = tmp_path / "lab.csv"
    path.write_text("Specific gravity [-],2.65,,\nAngle of repose [deg],35.5,,clay\n"
                    ",,fine,medium\nsieve [mm],passing [%],,\n0.1,10,,\n0.5,60,,\n2,100,,\n")
    columns = {"sieve [mm]": "size_mm", "passing [%]": "passing_pct"}
    curve = read_sieve_csv(path, header_line=4, columns=columns)[0]
    np.testing.assert_array_equal(curve.size_mm, [0.1, 0.5, 2.0])
    with pytest.raises(DataError, match="'Angle of repose \\[deg\\]' must read label,value"):
        read_sieve_csv(path, header_line=4, columns=columns,
                       metadata={"Angle of repose [deg]": "sample"})


def test_a_sieve_format_belongs_to_sieve_scenes(tmp_path):
    text = (f'[scene]\nkind = "markov"\n[data]\npath = "{DATA}/markov_silica_sand_synthetic.csv"'
            '\n[data.format.triaxial]\nheader_line = 2\n[markov]\nd_min_mm = 1.4\n'
            'd_max_mm = 1.7\nd0_mm = 1.5\ne0 = 0.67\n')
    with pytest.raises(SceneError, match=r"\[data.format.triaxial\] does not apply"):
        load_scene(write_scene(tmp_path, text))
    with pytest.raises(DataError, match="no cleaning policy"):
        read_sieve_csv(DATA / "bard1993_synthetic.csv", cleaning={"merge_repeated": True})


def test_sieving_loss_tolerance_is_a_sieve_format_value(tmp_path):
    data = tmp_path / "masses.csv"
    data.write_text("size_mm,mass_g,total_mass_g\npan,10,101\n0.3,20,101\n0.6,30,101\n"
                    "1.18,40,101\n2.36,0,101\n")
    text = f'[scene]\nname = "s"\n[data]\npath = "{data}"\n'
    with pytest.raises(DataError, match="limit 0.3 % \\(ASTM C136\\)"):
        load_data(load_scene(write_scene(tmp_path, text)))
    scene = load_scene(write_scene(tmp_path, text + "[data.format.sieve]\n"
                                               "sieving_loss_pct = 1.0   # EN 933-1\n"))
    (curve,) = load_data(scene)
    assert curve.passing[-1] == 1.0
    bad = text + "[data.format.sieve]\nsieving_loss_pct = 0\n"
    with pytest.raises(SceneError, match="sieving_loss_pct"):
        load_scene(write_scene(tmp_path, bad))
