"""Tests of the lab-file plumbing (bayesgran.io._table) and the oedometer reader (issue 13):
column mapping, metadata lines, constants, every cleaning rule with the rows it lists,
the collection of all problems of a file, on small files and on the shipped Dobrany
sand files (read unedited)."""

from __future__ import annotations

import csv
import re
from pathlib import Path

import numpy as np
import pytest

from bayesgran.io._table import MAX_LISTED, CleaningPolicy, DataProblems, cleaning_policy
from bayesgran.errors import DataError, SceneError
from bayesgran.io.oedometer import read_oedometer_csv
from bayesgran.io.triaxial import read_isotropic_csv, read_triaxial_csv

DOBRANY = Path(__file__).resolve().parents[1] / "data" / "dobrany_sand"
LABEL = "initial void ratio (at the start of the shear)"
CID = dict(header_line=2,
           columns={"epax=dh/h0 [%]": "axial_strain_pct", "sigrad' [kPa]": "p0_kPa",
                    "q [kPa]": "q_kPa", "epv=dV/V0 [%] (dilatancy is negative)": "eps_v_pct"},
           metadata={LABEL: "e_shear"})
OED = dict(header_line=2,
           columns={"sigax [kPa]": "sigma_v_kPa", "epax = dh/h0 [-]": "axial_strain"},
           metadata={LABEL: "e0"})
HEAD = "drainage,p0_kPa,axial_strain_pct,q_kPa,eps_v_pct"


def write(tmp_path, *lines, name="lab.csv"):
    path = tmp_path / name
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def refused(reader, path, **kwargs) -> DataProblems:
    with pytest.raises(DataError) as info:
        reader(path, **kwargs)
    assert isinstance(info.value, DataProblems)
    return info.value


def raw_rows(name):
    """The shipped file's data rows as floats, by editor line (independent of the reader)."""
    with open(DOBRANY / name, newline="", encoding="utf-8") as fh:
        rows = list(csv.reader(fh))
    return {i: [float(c) for c in row] for i, row in enumerate(rows, start=1) if i > 2}


def read_cid(n, cleaning=None):
    return read_triaxial_csv(DOBRANY / f"CID_REC_{n}.csv", **CID, cleaning=cleaning,
                             constants={"drainage": "drained", "test": f"CID_REC_{n}"})


# ---------------------------------------------------------------- shipped Dobrany files

def test_shipped_files_are_the_lab_exports():
    first = (DOBRANY / "CID_REC_1.csv").read_bytes().split(b"\r\n")[:2]
    assert first == [b"initial void ratio (at the start of the shear),0.5242124679714515,,",
                     b"epax=dh/h0 [%],sigrad' [kPa],q [kPa],"
                     b"epv=dV/V0 [%] (dilatancy is negative)"]
    readme = (DOBRANY / "README.md").read_text(encoding="utf-8")
    for words in ("3d5605fdd3018d0db8c5d405e07d928af5d771d7", "MEASURED", "116698",
                  "soilmodels.com", "Copyright (c) 2025 Filippo Masi"):
        assert words in readme
    assert "Copyright (c) 2025 Filippo Masi" in (DOBRANY / "LICENSE").read_text()


def test_cid_rec_1_refused_by_default_listing_both_repeated_runs():
    err = refused(read_cid, 1)
    assert [(p.line, p.column) for p in err.problems] == [(199, "epax=dh/h0 [%]"),
                                                          (203, "epax=dh/h0 [%]")]
    message = str(err)
    assert "24.1334 % on 4 consecutive rows (lines 198-201)" in message
    assert "24.1347 % on 4 consecutive rows (lines 202-205)" in message
    assert message.count("set cleaning merge_repeated = true") == 2
    assert "0.241334" not in message  # percent printed as percent


def test_cid_rec_1_merged_rows_are_the_mean_of_the_readings():
    (test,) = read_cid(1, CleaningPolicy(merge_repeated=True))
    raw = raw_rows("CID_REC_1.csv")
    assert [(r.line, r.rule, r.action) for r in test.cleaning] == [
        (198, "merge_repeated", "merged"), (202, "merge_repeated", "merged")]
    assert "lines 198-201" in test.cleaning[0].detail
    assert "lines 202-205" in test.cleaning[1].detail
    assert len(test) == 203 - 6 and test.name == "CID_REC_1"
    for k, lines in ((-2, range(198, 202)), (-1, range(202, 206))):
        assert test.axial_strain[k] == raw[lines[0]][0] / 100
        assert test.q_kPa[k] == pytest.approx(sum(raw[i][2] for i in lines) / 4, rel=1e-15)
        assert test.eps_v[k] == pytest.approx(sum(raw[i][3] for i in lines) / 400, rel=1e-15)
    np.testing.assert_array_equal(test.q_kPa[:-2], [raw[i][2] for i in range(3, 198)])
    assert test.drained and test.p0_kPa == 50.0
    assert test.metadata["e_shear"] == 0.5242124679714515 and "e_init" not in test.metadata


def test_cid_rec_3_backward_step_needs_the_tolerance():
    err = refused(read_cid, 3, cleaning=CleaningPolicy(backward_tolerance=0.00131))
    (problem,) = err.problems
    assert (problem.line, problem.column) == (21, "epax=dh/h0 [%]")
    assert "0.139474 % after 0.140789 %" in problem.rule
    assert "backward_tolerance >= 0.00131579 (in %)" in problem.rule
    assert err.problems == refused(read_cid, 3).problems
    (test,) = read_cid(3, CleaningPolicy(backward_tolerance=0.00132))
    ((record),) = test.cleaning
    assert (record.line, record.rule, record.action) == (21, "backward_tolerance", "dropped")
    raw = raw_rows("CID_REC_3.csv")
    kept = [raw[i][0] / 100 for i in range(3, 183) if i != 21]
    np.testing.assert_array_equal(test.axial_strain, kept)
    assert test.p0_kPa == 200.0 and test.metadata["e_shear"] == 0.5877091284264355


def test_cid_rec_2_reads_as_delivered():
    (test,) = read_cid(2)
    raw = raw_rows("CID_REC_2.csv")
    assert len(test) == 204 and test.cleaning == () and test.p0_kPa == 100.0
    np.testing.assert_array_equal(test.eps_v, [raw[i][3] / 100 for i in range(3, 207)])
    assert np.all(np.diff(test.axial_strain) > 0)


def test_oedometer_refused_without_split_naming_the_option():
    err = refused(read_oedometer_csv, DOBRANY / "OED_REC_1.csv", **OED)
    (problem,) = err.problems
    assert (problem.line, problem.column) == (12, "sigax [kPa]")
    assert "lines 12-15" in problem.rule and "split_unloading = true" in problem.rule


def test_oedometer_split_and_void_ratio():
    (test,) = read_oedometer_csv(DOBRANY / "OED_REC_1.csv", **OED,
                                 cleaning={"split_unloading": True})
    np.testing.assert_array_equal(test.sigma_v_kPa, [8, 10, 20, 40, 80, 150, 300, 600, 1200])
    np.testing.assert_array_equal(test.unloading_sigma_v_kPa, [600, 150, 40, 10])
    assert test.e0 == 0.9960928301919441 and test.name == "OED_REC_1"
    assert test.axial_strain[0] == 0 and test.e[0] == test.e0
    # by hand: e = e0 - (1 + e0) dh/h0 at 1200 kPa
    assert test.e[-1] == pytest.approx(0.99609283 - 1.99609283 * 0.106347305, abs=1e-8)
    assert test.unloading_e[-1] == pytest.approx(
        0.9960928301919441 - 1.9960928301919441 * 0.08958083832335337, rel=1e-15)
    assert np.all(np.diff(test.unloading_e) > 0)  # swelling on unloading
    ((record),) = test.cleaning
    assert (record.line, record.rule, record.action) == (12, "split_unloading", "split")
    assert "lines 12-15" in record.detail and "1200 kPa" in record.detail


# ---------------------------------------------------------------- cleaning rules, small files

def test_merge_repeated_small_file(tmp_path):
    path = write(tmp_path, HEAD, "drained,100,0,0,0", "drained,100,1,10,0.1",
                 "drained,100,1,20,0.3", "drained,100,1,60,0.5", "drained,100,2,70,0.6")
    err = refused(read_triaxial_csv, path)
    assert [p.line for p in err.problems] == [4]
    assert "1 % on 3 consecutive rows (lines 3-5)" in err.rule
    (test,) = read_triaxial_csv(path, cleaning={"merge_repeated": True})
    np.testing.assert_allclose(test.axial_strain, [0, 0.01, 0.02], rtol=0, atol=1e-16)
    np.testing.assert_allclose(test.q_kPa, [0, 30, 70], rtol=1e-15)
    np.testing.assert_allclose(test.eps_v, [0, 0.003, 0.006], rtol=1e-14)
    assert [(r.line, r.rule) for r in test.cleaning] == [(3, "merge_repeated")]


def test_backward_tolerance_small_file(tmp_path):
    path = write(tmp_path, HEAD, "drained,100,0,0,0", "drained,100,2,10,0.1",
                 "drained,100,1.999,11,0.1", "drained,100,3,12,0.2", "drained,100,2.5,13,0.2",
                 "drained,100,4,14,0.3")
    err = refused(read_triaxial_csv, path, cleaning={"backward_tolerance": 0.01})
    (problem,) = err.problems  # line 7 is 0.5 % back: still an error
    assert problem.line == 6 and "2.5 % after 3 %" in problem.rule
    assert "backward_tolerance >= 0.5 (in %)" in problem.rule
    assert [p.line for p in refused(read_triaxial_csv, path).problems] == [4, 6]
    (test,) = read_triaxial_csv(path, cleaning={"backward_tolerance": 0.5})
    assert [(r.line, r.action) for r in test.cleaning] == [(4, "dropped"), (6, "dropped")]
    np.testing.assert_allclose(test.q_kPa, [0, 10, 12, 14])


def test_skip_blank_rows(tmp_path):
    path = write(tmp_path, HEAD + ",u_kPa", "drained,100,0,0,0,", "drained,100,1,,0.1,",
                 ",,,,,", "drained,100,2,20,,", "drained,100,3,30,0.3,",
                 "drained,100,4,40,0.4,")
    err = refused(read_triaxial_csv, path)
    assert [(p.line, p.column) for p in err.problems] == [(3, "q_kPa"), (5, "eps_v_pct")]
    assert "set cleaning skip_blank_rows = true" in str(err)
    (test,) = read_triaxial_csv(path, cleaning=CleaningPolicy(skip_blank_rows=True))
    assert [(r.line, r.rule, r.action) for r in test.cleaning] == [
        (3, "skip_blank_rows", "dropped"), (5, "skip_blank_rows", "dropped")]
    assert "'q_kPa'" in test.cleaning[0].detail
    np.testing.assert_allclose(test.q_kPa, [0, 30, 40])  # line 4 (all empty): skipped


def test_text_in_a_cell_stays_an_error_with_skip_blank_rows(tmp_path):
    path = write(tmp_path, HEAD, "drained,100,0,0,0", "drained,100,1,n/a,0.1",
                 "drained,100,2,20,0.2", "drained,100,3,30,0.3")
    err = refused(read_triaxial_csv, path, cleaning={"skip_blank_rows": True})
    assert (err.line, err.column) == (3, "q_kPa") and "'n/a' is not a number" in err.rule


def test_split_unloading_only_for_oedometer(tmp_path):
    path = write(tmp_path, HEAD, "drained,100,0,0,0", "drained,100,1,1,0", "drained,100,2,2,0")
    assert "oedometer files only" in refused(read_triaxial_csv, path,
                                             cleaning={"split_unloading": True}).rule


# ---------------------------------------------------------------- oedometer rules

def test_oedometer_small_file_with_test_column_and_reloading(tmp_path):
    path = write(tmp_path, "test,e0,sigma_v_kPa,axial_strain_pct",
                 "A,0.8,10,0", "A,0.8,20,1", "A,0.8,40,2", "A,0.8,20,1.8", "A,0.8,30,1.9",
                 "B,0.7,10,0", "B,0.7,20,0.5", "B,0.7,40,1")
    err = refused(read_oedometer_csv, path, cleaning={"split_unloading": True})
    (problem,) = err.problems
    assert problem.line == 6 and "reloading" in problem.rule and "30 kPa after 20" in \
        problem.rule
    path = write(tmp_path, "test,e0,sigma_v_kPa,axial_strain_pct",
                 "A,0.8,10,0", "A,0.8,20,1", "A,0.8,40,2", "A,0.8,20,1.8",
                 "B,0.7,10,0", "B,0.7,20,0.5", "B,0.7,40,1", name="two.csv")
    a, b = read_oedometer_csv(path, cleaning={"split_unloading": True})
    np.testing.assert_allclose(a.e, 0.8 - 1.8 * np.array([0, 0.01, 0.02]), rtol=1e-15)
    np.testing.assert_allclose(a.unloading_e, [0.8 - 1.8 * 0.018], rtol=1e-15)
    assert b.name == "B" and b.e0 == 0.7 and b.unloading_sigma_v_kPa.size == 0


def test_oedometer_e0_is_at_zero_strain_so_a_seating_strain_lowers_the_first_e(tmp_path):
    path = write(tmp_path, "sigma_v_kPa,axial_strain", "5,0.004", "20,0.01", "40,0.02")
    (test,) = read_oedometer_csv(path, constants={"e0": 0.75})
    np.testing.assert_allclose(test.e, 0.75 - 1.75 * np.array([0.004, 0.01, 0.02]),
                               rtol=1e-15)


def test_oedometer_needs_e0_and_positive_stress(tmp_path):
    path = write(tmp_path, "sigma_v_kPa,axial_strain", "10,0", "20,0.01", "40,0.02")
    assert refused(read_oedometer_csv, path).column == "e0"
    (test,) = read_oedometer_csv(path, constants={"e0": 0.75})
    assert test.e0 == 0.75
    path = write(tmp_path, "sigma_v_kPa,axial_strain", "0,0", "20,0.01", "40,2",
                 name="bad.csv")
    err = refused(read_oedometer_csv, path, constants={"e0": 0.75})
    assert [(p.line, p.column) for p in err.problems] == [(2, "sigma_v_kPa"),
                                                          (4, "axial_strain")]


# ---------------------------------------------------------------- mapping, metadata, errors

def test_unmapped_columns_are_listed(tmp_path):
    path = write(tmp_path, "Strain [%],deviator [kPa],operator,remark,eps_v_pct",
                 "0,0,x,,0", "1,10,x,,0.1", "2,20,x,,0.2")
    err = refused(read_triaxial_csv, path, columns={"strain  [%]": "axial_strain_pct"},
                  constants={"drainage": "drained", "p0_kPa": 100})
    assert [p.column for p in err.problems] == ["deviator [kPa]", "operator", "remark"]
    assert "map the lab's name with columns" in err.rule
    (test,) = read_triaxial_csv(path, columns={"STRAIN [%]": "axial_strain_pct",
                                               "deviator [kPa]": "q_kPa",
                                               "operator": "ignore", "remark": "ignore"},
                                constants={"drainage": "drained", "p0_kPa": 100})
    assert test.p0_kPa == 100 and test.name == "lab"
    np.testing.assert_allclose(test.q_kPa, [0, 10, 20])


def test_mapping_errors(tmp_path):
    path = write(tmp_path, HEAD, "drained,100,0,0,0", "drained,100,1,1,0", "drained,100,2,2,0")
    err = refused(read_triaxial_csv, path, columns={"q_kPa": "deviator", "missing": "test"},
                  constants={"operator": "me"})
    rules = [p.rule for p in err.problems]
    assert any("'deviator', which is not a column of this reader" in r for r in rules)
    assert any("'missing', which name no column of this file" in r for r in rules)
    assert any("constants give 'operator'" in r for r in rules)


def test_unnamed_columns(tmp_path):
    path = write(tmp_path, HEAD + ",,", "drained,100,0,0,0,,", "drained,100,1,1,0,,",
                 "drained,100,2,2,0,,")
    (test,) = read_triaxial_csv(path)  # empty unnamed columns: dropped silently
    assert len(test) == 3 and test.cleaning == ()
    path = write(tmp_path, HEAD + ",", "drained,100,0,0,0,", "drained,100,1,1,0,7",
                 "drained,100,2,2,0,", name="named.csv")
    assert "column 6 has no name" in refused(read_triaxial_csv, path).rule


def test_metadata_lines_and_e_shear_exclusivity(tmp_path):
    lines = ["Operator,J. Doe,,", "e at shear,0.61,,", HEAD + ",e_init",
             "drained,100,0,0,0,0.7", "drained,100,1,1,0,0.7", "drained,100,2,2,0,0.7"]
    path = write(tmp_path, *lines)
    err = refused(read_triaxial_csv, path, header_line=3, metadata={"E at  shear": "e_shear"})
    assert (err.line, err.column) == (2, "e at shear") and "not both" in err.rule
    (test,) = read_triaxial_csv(write(tmp_path, *lines[:2], HEAD, *(r[:-4] for r in lines[3:]),
                                      name="ok.csv"), metadata={"e at shear": "e_shear"},
                                header_line=3)
    assert test.metadata["e_shear"] == 0.61 and test.metadata["Operator"] == "J. Doe"
    # without header_line: the mapped leading lines are metadata, the next is the header
    (test,) = read_triaxial_csv(write(tmp_path, lines[1], HEAD, *(r[:-4] for r in lines[3:]),
                                      name="no_header_line.csv"),
                                metadata={"e at shear": "e_shear"})
    assert test.metadata["e_shear"] == 0.61


def test_e_shear_column_range_and_p0_from_a_radial_stress_column(tmp_path):
    path = write(tmp_path, "sigrad' [kPa],e_shear,axial_strain,q_kPa,eps_v",
                 "50,0.55,0,0,0", "50,0.55,0.01,10,0", "51,0.55,0.02,20,0")
    err = refused(read_triaxial_csv, path, columns={"sigrad' [kPa]": "p0_kPa"},
                  constants={"drainage": "drained"})
    assert (err.line, err.column) == (4, "sigrad' [kPa]") and "constant within" in err.rule
    path = write(tmp_path, "e_shear,axial_strain,q_kPa,eps_v", "3.5,0,0,0", "3.5,0.01,10,0",
                 "3.5,0.02,20,0", name="range.csv")
    err = refused(read_triaxial_csv, path, constants={"drainage": "drained", "p0_kPa": 50})
    assert (err.line, err.column) == (2, "e_shear") and "(0, 3)" in err.rule


def test_every_problem_listed_and_capped(tmp_path):
    rows = [f"drained,100,{i},{'x' if i % 2 else i},0" for i in range(50)]
    err = refused(read_triaxial_csv, write(tmp_path, HEAD, *rows))
    assert len(err.problems) == 25 and [p.line for p in err.problems] == list(range(3, 53, 2))
    message = str(err)
    assert message.startswith(f"{err.path}, line 3, column 'q_kPa': deviator stress 'x'")
    assert "24 more problems in this file" in message
    assert len(re.findall(r"^  line \d+", message, re.M)) == MAX_LISTED - 1
    assert "... and 5 more not listed" in message


def test_isotropic_reader_takes_the_format_keywords(tmp_path):
    path = write(tmp_path, "sample,Lab sheet 4", "p [kPa],void ratio", "50,0.8", "100,0.76",
                 "200,0.71")
    layout = dict(header_line=2, columns={"p [kPa]": "p_kPa", "void ratio": "e"})
    (test,) = read_isotropic_csv(path, **layout)
    assert test.metadata["sample"] == "Lab sheet 4"
    np.testing.assert_array_equal(test.p_kPa, [50, 100, 200])
    assert "only skip_blank_rows" in refused(read_isotropic_csv, path, **layout,
                                             cleaning={"merge_repeated": True}).rule


# ---------------------------------------------------------------- scene tables

def test_cleaning_policy_table():
    assert cleaning_policy({}) == CleaningPolicy()
    policy = cleaning_policy({"merge_repeated": True, "backward_tolerance": 1})
    assert policy.backward_tolerance == 1.0 and isinstance(policy.backward_tolerance, float)
    with pytest.raises(SceneError) as info:
        cleaning_policy({"merge_repeats": True}, "scene.toml")
    assert info.value.key == "merge_repeats" and "split_unloading" in info.value.rule
    for bad in ({"merge_repeated": 1}, {"backward_tolerance": -0.1},
                {"backward_tolerance": True}, {"backward_tolerance": float("nan")}):
        with pytest.raises(SceneError):
            cleaning_policy(bad)


