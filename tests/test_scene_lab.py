"""Scenes on laboratory files as delivered: several test files, an oedometer block,
``[data.format.<block>]`` (lab column names, metadata lines, cleaning) and the residual
model, checked before anything runs; the Dobrany scene reads the shipped files unedited."""

from __future__ import annotations

from pathlib import Path

import pytest

from bayesgran.errors import SceneError
from bayesgran.kinds import cleaning_records, load_data
from bayesgran.provenance import provenance
from bayesgran.scene import load_scene

from scenes import DATA, TRIAXIAL, write_scene

REPO = Path(__file__).resolve().parents[1]
DOBRANY = REPO / "models" / "dobrany_triaxial.toml"
LAB = DATA / "dobrany_sand"

_CID_FORMAT = """
[data.format.triaxial]
header_line = 2
columns = { "epax=dh/h0 [%]" = "axial_strain_pct", "sigrad' [kPa]" = "p0_kPa", "q [kPa]" = "q_kPa", "epv=dV/V0 [%] (dilatancy is negative)" = "eps_v_pct" }
metadata = { "initial void ratio (at the start of the shear)" = "e_shear" }
constants = { drainage = "drained" }
"""


def _lab_scene(files, fmt=_CID_FORMAT, extra="") -> str:
    paths = ", ".join(f'"{LAB / f}"' for f in files)
    return f"""
[scene]
kind = "triaxial"
[data]
path = [{paths}]
{extra}
{fmt}
[triaxial]
free = ["G0", "M", "H0"]
fixed = {{ mu = 0.2, lam = 0.06, N = 1.2, e_cs_ref = 0.7, a = 1.0, b = 5408.0, m = 0.5, d0 = 1.0, n = 1.0 }}
residuals = "ar1"
"""


def test_dobrany_scene_reads_the_unedited_lab_files():
    scene = load_scene(DOBRANY)
    assert [p.name for p in scene.data_paths] == ["CID_REC_1.csv", "CID_REC_2.csv",
                                                   "CID_REC_3.csv"]
    tests, iso, oed = load_data(scene)
    assert [t.name for t in tests] == ["CID_REC_1", "CID_REC_2", "CID_REC_3"]
    assert [t.p0_kPa for t in tests] == [50.0, 100.0, 200.0]
    assert [round(t.metadata["e_shear"], 4) for t in tests] == [0.5242, 0.5453, 0.5877]
    assert all(t.drained for t in tests) and iso == []
    assert len(oed) == 1 and oed[0].sigma_v_kPa.size == 9
    assert oed[0].unloading_sigma_v_kPa.size == 4
    records = cleaning_records((tests, iso, oed))
    assert {Path(r["path"]).name for r in records} == {"CID_REC_1.csv", "CID_REC_3.csv",
                                                       "OED_REC_1.csv"}
    assert any(Path(r["path"]).name == "CID_REC_3.csv" and r["line"] == 21 for r in records)
    # the residual model chosen by leave-one-test-out: AR(1) with test effects
    assert scene.kind_spec["residuals"] == "ar1" and scene.kind_spec["test_effects"] is True


def test_provenance_records_every_lab_file():
    prov = provenance(load_scene(DOBRANY), argv=["bayesgran"])
    names = {k: Path(v).name for k, v in prov.items() if k.startswith("data_file_")}
    assert names == {"data_file_data": "CID_REC_1.csv", "data_file_data_2": "CID_REC_2.csv",
                     "data_file_data_3": "CID_REC_3.csv", "data_file_oedometer": "OED_REC_1.csv"}
    assert all(len(prov[k.replace("file", "sha256")]) == 64 for k in names)


def test_lab_file_without_its_cleaning_is_refused_naming_the_option(tmp_path):
    scene = load_scene(write_scene(tmp_path, _lab_scene(["CID_REC_1.csv"])))
    with pytest.raises(Exception, match="merge_repeated"):
        load_data(scene)


@pytest.mark.parametrize("fmt, key", [
    ("[data.format.triaxal]\nheader_line = 2", "data.format.triaxal"),
    ("[data.format.triaxial]\nheader = 2", "data.format.triaxial.header"),
    ("[data.format.triaxial]\nheader_line = 0", "data.format.triaxial.header_line"),
    ("[data.format.triaxial]\nheader_line = \"2\"", "data.format.triaxial.header_line"),
    ("[data.format.triaxial]\ncolumns = { \"q [kPa]\" = 3 }",
     "data.format.triaxial.columns.q [kPa]"),
    ("[data.format.oedometer]\nheader_line = 2", "data.format.oedometer"),
    ("[data.format.triaxial]\ncleaning = { merge_repeat = true }",
     "data.format.triaxial.cleaning"),
])
def test_format_errors_name_the_key(tmp_path, fmt, key):
    with pytest.raises(SceneError) as err:
        load_scene(write_scene(tmp_path, _lab_scene(["CID_REC_2.csv"], fmt)))
    assert err.value.key is not None and err.value.key.startswith(key)


def test_lab_keys_belong_to_triaxial_scenes(tmp_path):
    text = f"""
[data]
path = ["{DATA}/bard1993_synthetic.csv", "{DATA}/coop2004_vs1_synthetic.csv"]
"""
    with pytest.raises(SceneError, match="list of data files") as err:
        load_scene(write_scene(tmp_path, text))
    assert err.value.key == "data.path"
    text = f"""
[data]
path = "{DATA}/bard1993_synthetic.csv"
oedometer = "{LAB}/OED_REC_1.csv"
"""
    with pytest.raises(SceneError, match="oedometer is a key of triaxial scenes") as err:
        load_scene(write_scene(tmp_path, text))
    assert err.value.key == "data.oedometer"


def test_missing_listed_file_and_duplicate_test_names(tmp_path):
    with pytest.raises(SceneError, match="not found") as err:
        load_scene(write_scene(tmp_path, _lab_scene(["CID_REC_2.csv", "CID_REC_9.csv"])))
    assert err.value.key == "data.path"
    with pytest.raises(SceneError, match="listed twice"):
        load_scene(write_scene(tmp_path, _lab_scene(["CID_REC_2.csv", "CID_REC_2.csv"])))


def test_unknown_residual_model_is_refused(tmp_path):
    text = TRIAXIAL.replace('residuals = "iid"', 'residuals = "ar2"')
    with pytest.raises(SceneError) as err:
        load_scene(write_scene(tmp_path, text))
    assert err.value.key == "triaxial.residuals" and "ar1" in str(err.value)


def test_test_effects_reach_the_spec_and_must_be_a_boolean(tmp_path):
    from bayesgran.kinds.triaxial import triaxial_spec

    text = _lab_scene(["CID_REC_2.csv"]) + "test_effects = true\n"
    spec = triaxial_spec(load_scene(write_scene(tmp_path, text)))
    assert spec.test_effects and "tau_q" in spec.noise_parameters
    plain = load_scene(write_scene(tmp_path, _lab_scene(["CID_REC_2.csv"])))
    assert not triaxial_spec(plain).test_effects
    with pytest.raises(SceneError) as err:
        load_scene(write_scene(tmp_path, _lab_scene(["CID_REC_2.csv"])
                               + 'test_effects = "yes"\n'))
    assert err.value.key == "triaxial.test_effects"


def _validate(path, capsys) -> str:
    from bayesgran.cli import main

    assert main(["validate", str(path)]) == 0
    return capsys.readouterr().err


def test_validate_warns_of_lam_and_n_without_compression_data(tmp_path, capsys):
    text = _lab_scene(["CID_REC_2.csv"]).replace(
        'free = ["G0", "M", "H0"]', 'free = ["G0", "M", "H0", "lam", "N"]').replace(
        "lam = 0.06, N = 1.2, ", "")
    err = _validate(write_scene(tmp_path, text), capsys)
    assert "identifiability" in err and "lam and N" in err and "oedometer" in err


def test_validate_warns_of_breakage_the_tests_do_not_reach(tmp_path, capsys):
    text = _lab_scene(["CID_REC_2.csv"]).replace(
        'free = ["G0", "M", "H0"]', 'free = ["G0", "M", "H0", "a", "b"]').replace(
        "a = 1.0, b = 5408.0, ", "")
    err = _validate(write_scene(tmp_path, text), capsys)
    assert "a and b" in err and "breakage" in err


@pytest.mark.parametrize("scene", ["dobrany_triaxial", "rockfill_triaxial"])
def test_shipped_scenes_validate_without_identifiability_warnings(scene, capsys):
    assert "identifiability" not in _validate(REPO / "models" / f"{scene}.toml", capsys)
