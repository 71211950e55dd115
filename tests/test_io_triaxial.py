"""Tests of bayesgran.io.triaxial: reading and validating triaxial and isotropic
compression tests (issue 5)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from bayesgran.errors import DataError
from bayesgran.io.triaxial import (IsotropicTest, TriaxialTest, read_isotropic_csv,
                                   read_triaxial_csv)

DATA = Path(__file__).resolve().parent / "data" / "triaxial"

HEAD = "drainage,p0_kPa,axial_strain,q_kPa,eps_v"
GOOD = ["drained,100,0.0,0.0,0.0", "drained,100,0.01,100,0.001",
        "drained,100,0.02,150,0.002"]


def write(tmp_path, text, name="tests.csv"):
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def table(*rows, header=HEAD):
    return "\n".join([header, *rows]) + "\n"


def refuse(tmp_path, text, *words, line, column, reader=read_triaxial_csv):
    """Reading `text` raises DataError naming the file, line, column and `words`."""
    path = write(tmp_path, text)
    with pytest.raises(DataError) as info:
        reader(path)
    message = str(info.value)
    assert message.startswith(str(path)), message
    assert info.value.line == line, message
    assert f", line {line}" in message, message
    assert info.value.column == column, message
    assert f"column '{column}'" in message, message
    for word in words:
        assert word in message, message
    return info.value


# ---------------------------------------------------------------- valid files

def test_two_tests_round_trip_values():
    tests = read_triaxial_csv(DATA / "two_tests.csv")
    assert [t.name for t in tests] == ["D100", "U200"]
    d, u = tests
    assert isinstance(d, TriaxialTest)
    assert d.drained and not u.drained
    assert d.p0_kPa == 100.0 and u.p0_kPa == 200.0
    np.testing.assert_array_equal(d.axial_strain, [0.0, 0.01, 0.02, 0.05])
    np.testing.assert_array_equal(d.q_kPa, [0.0, 150.5, 210.0, 250.0])
    np.testing.assert_array_equal(d.eps_v, [0.0, 0.002, 0.001, -0.004])
    assert d.u_kPa is None and u.eps_v is None
    np.testing.assert_array_equal(u.axial_strain, [0.0, 0.005, 0.02])
    np.testing.assert_array_equal(u.q_kPa, [0.0, 120.0, 180.0])
    np.testing.assert_array_equal(u.u_kPa, [0.0, 35.5, 60.0])
    assert d.metadata["e_init"] == 0.65 and u.metadata["e_init"] == 0.7
    assert d.metadata["header"] == ("Synthetic triaxial tests (hand-built, NOT measured data)",)
    assert d.path == str(DATA / "two_tests.csv") and len(d) == 4
    assert d.cleaning == () and u.cleaning == ()
    with pytest.raises(ValueError):
        d.q_kPa[0] = 1.0  # read-only
    with pytest.raises(AttributeError):
        d.p0_kPa = 5.0  # frozen


def test_single_test_named_after_file_and_case_insensitive(tmp_path):
    path = write(tmp_path, table(*GOOD, header="Drainage,P0_KPA,Axial_Strain,Q_kPa,EPS_V"),
                 "sand_a.csv")
    (test,) = read_triaxial_csv(path)
    assert test.name == "sand_a" and test.drained and "e_init" not in test.metadata


def test_percent_columns_are_divided_by_100(tmp_path):
    text = table("drained,100,0,0,0", "drained,100,1.5,100,0.2", "drained,100,3,150,0.5",
                 header="drainage,p0_kPa,axial_strain_pct,q_kPa,eps_v_pct")
    (test,) = read_triaxial_csv(write(tmp_path, text))
    np.testing.assert_allclose(test.axial_strain, [0.0, 0.015, 0.03], rtol=0, atol=1e-15)
    np.testing.assert_allclose(test.eps_v, [0.0, 0.002, 0.005], rtol=0, atol=1e-15)


def test_isotropic_file():
    (test,) = read_isotropic_csv(DATA / "isotropic.csv")
    assert isinstance(test, IsotropicTest) and test.name == "isotropic"
    np.testing.assert_array_equal(test.e, [0.80, 0.76, 0.71, 0.66])
    np.testing.assert_array_equal(test.p_kPa, [50, 100, 200, 400])
    assert "e_init" not in test.metadata


ISO_HEAD = "test,e_init,e,p_kPa"
ISO_GOOD = ["A,0.85,0.80,50", "A,0.85,0.76,100", "A,0.85,0.71,200"]


def test_isotropic_initial_void_ratio(tmp_path):
    rows = [*ISO_GOOD, "B,0.9,0.84,50", "B,0.9,0.80,100", "B,0.9,0.75,200"]
    a, b = read_isotropic_csv(write(tmp_path, table(*rows, header="Test,E_init,e,p_kPa")))
    assert (a.name, b.name) == ("A", "B")
    assert a.metadata["e_init"] == 0.85 and b.metadata["e_init"] == 0.9
    np.testing.assert_array_equal(b.e, [0.84, 0.80, 0.75])
    assert a.metadata["header"] == ()


# ---------------------------------------------------------------- one test per rule

def test_axial_strain_not_strictly_increasing(tmp_path):
    refuse(tmp_path, table(*GOOD, "drained,100,0.02,160,0.003"), "increase strictly",
           line=5, column="axial_strain")


def test_missing_required_column(tmp_path):
    refuse(tmp_path, table("drained,0.0,0.0,0.0", header="drainage,axial_strain,q_kPa,eps_v"),
           "missing required column p0_kPa", line=1, column="p0_kPa")


def test_unknown_column_lists_accepted(tmp_path):
    err = refuse(tmp_path, table(*[r + ",x" for r in GOOD], header=HEAD + ",operator"),
                 "unknown column 'operator'", "accepted columns", "q_kPa", "drainage",
                 line=1, column="operator")
    assert "axial_strain_pct" in str(err)


def test_void_ratio_column_in_triaxial_points_to_isotropic(tmp_path):
    refuse(tmp_path, table(*[r + ",0.7" for r in GOOD], header=HEAD + ",e"),
           "read_isotropic_csv", line=1, column="e")


@pytest.mark.parametrize("p0", ["0", "-50"])
def test_confining_pressure_must_be_positive(tmp_path, p0):
    rows = [r.replace(",100,", f",{p0},") for r in GOOD]
    refuse(tmp_path, table(*rows), "confining pressure must be > 0", line=2, column="p0_kPa")


def test_confining_pressure_constant_within_test(tmp_path):
    rows = [*GOOD[:2], GOOD[2].replace(",100,", ",110,")]
    refuse(tmp_path, table(*rows), "constant within a test", line=4, column="p0_kPa")


@pytest.mark.parametrize("e0", ["0", "3.2", "-0.1"])
def test_initial_void_ratio_range(tmp_path, e0):
    refuse(tmp_path, table(*[r + f",{e0}" for r in GOOD], header=HEAD + ",e_init"),
           "(0, 3)", line=2, column="e_init")


def test_isotropic_void_ratio_range(tmp_path):
    refuse(tmp_path, "e,p_kPa\n0.8,50\n3.5,100\n0.7,200\n", "(0, 3)", line=3, column="e",
           reader=read_isotropic_csv)


def test_isotropic_initial_void_ratio_constant_within_test(tmp_path):
    rows = [*ISO_GOOD[:2], ISO_GOOD[2].replace("0.85", "0.86")]
    refuse(tmp_path, table(*rows, header=ISO_HEAD), "constant within a test", "e_init",
           line=4, column="e_init", reader=read_isotropic_csv)


@pytest.mark.parametrize("e0", ["0", "3.2", "-0.1"])
def test_isotropic_initial_void_ratio_range(tmp_path, e0):
    rows = [r.replace("0.85", e0) for r in ISO_GOOD]
    refuse(tmp_path, table(*rows, header=ISO_HEAD), "(0, 3)", line=2, column="e_init",
           reader=read_isotropic_csv)


def test_isotropic_initial_void_ratio_not_a_number(tmp_path):
    rows = [r.replace("0.85", "dense") for r in ISO_GOOD]
    refuse(tmp_path, table(*rows, header=ISO_HEAD), "'dense' is not a number", line=2,
           column="e_init", reader=read_isotropic_csv)


def test_isotropic_pressure_positive(tmp_path):
    refuse(tmp_path, "e,p_kPa\n0.8,0\n0.7,100\n0.6,200\n", "> 0", line=2, column="p_kPa",
           reader=read_isotropic_csv)


def test_mixed_units(tmp_path):
    refuse(tmp_path, table(*[r + ",0.1" for r in GOOD], header=HEAD + ",q_MPa"),
           "mixed units", line=1, column="q_MPa")


def test_mixed_strain_units(tmp_path):
    refuse(tmp_path, table(*[r + ",1" for r in GOOD], header=HEAD + ",axial_strain_pct"),
           "mixed units", line=1, column="axial_strain_pct")


@pytest.mark.parametrize("name", ["q", "q_MPa"])
def test_stress_without_or_with_other_unit(tmp_path, name):
    refuse(tmp_path, table(*GOOD, header=HEAD.replace("q_kPa", name)), "q_kPa",
           line=1, column=name)


def test_percent_in_fraction_column(tmp_path):
    refuse(tmp_path, table(*GOOD[:2], "drained,100,2.5,150,0.002"),
           "looks like percent; name the column axial_strain_pct", line=4,
           column="axial_strain")


def test_drained_without_eps_v(tmp_path):
    refuse(tmp_path, table("drained,100,0,0,0", "drained,100,0.01,1,1",
                           "drained,100,0.02,2,2", header="drainage,p0_kPa,axial_strain,"
                           "q_kPa,u_kPa"),
           "drained test requires volumetric strain", line=2, column="eps_v")


def test_drained_with_u(tmp_path):
    rows = [r + "," for r in GOOD]
    rows[1] = GOOD[1] + ",5"
    refuse(tmp_path, table(*rows, header=HEAD + ",u_kPa"), "drained test must not give u_kPa",
           "undrained requires u_kPa", line=3, column="u_kPa")


def test_undrained_without_u(tmp_path):
    refuse(tmp_path, table(*[r.replace("drained", "undrained") for r in GOOD]),
           "undrained test requires pore pressure", line=2, column="u_kPa")


def test_undrained_with_eps_v(tmp_path):
    rows = ["undrained,100,0.0,0.0,0.001,0", "undrained,100,0.01,100,,10",
            "undrained,100,0.02,150,,20"]
    refuse(tmp_path, table(*rows, header=HEAD + ",u_kPa"), "undrained test must not give eps_v",
           line=2, column="eps_v")


def test_undrained_empty_u_cell(tmp_path):
    rows = ["undrained,100,0.0,0.0,,0", "undrained,100,0.01,100,,",
            "undrained,100,0.02,150,,20"]
    refuse(tmp_path, table(*rows, header=HEAD + ",u_kPa"), "missing pore pressure (empty cell)",
           line=3, column="u_kPa")


def test_non_numeric_cell(tmp_path):
    refuse(tmp_path, table(*GOOD[:2], "drained,100,0.02,abc,0.002"), "'abc' is not a number",
           line=4, column="q_kPa")


def test_empty_cell(tmp_path):
    refuse(tmp_path, table(GOOD[0], "drained,100,0.01,,0.001", GOOD[2]), "empty cell",
           "skip_blank_rows", line=3, column="q_kPa")


def test_empty_per_test_cell_names_no_cleaning_option(tmp_path):
    err = refuse(tmp_path, table(GOOD[0].replace(",100,", ",,"), GOOD[1], GOOD[2]),
                 "missing confining pressure (empty cell)", line=2, column="p0_kPa")
    assert "skip_blank_rows" not in str(err)


def test_drainage_value(tmp_path):
    refuse(tmp_path, table(*[r.replace("drained", "consolidated") for r in GOOD]),
           "drained or undrained", "'consolidated'", line=2, column="drainage")


def test_fewer_than_three_points(tmp_path):
    refuse(tmp_path, table(*GOOD[:2]), "at least 3", line=2, column="axial_strain")


def test_fewer_than_three_points_in_second_test(tmp_path):
    rows = ["A," + r for r in GOOD] + ["B," + r for r in GOOD[:2]]
    refuse(tmp_path, table(*rows, header="test," + HEAD), "test 'B' has 2 point(s)",
           line=5, column="axial_strain")


def test_test_rows_must_be_contiguous(tmp_path):
    rows = ["A," + GOOD[0], "B," + GOOD[0], "A," + GOOD[1]]
    refuse(tmp_path, table(*rows, header="test," + HEAD), "contiguous", line=4, column="test")


def test_row_length_and_empty_file(tmp_path):
    path = write(tmp_path, table(*GOOD, "drained,100"))
    with pytest.raises(DataError, match="line 5: row has 2 fields"):
        read_triaxial_csv(path)
    with pytest.raises(DataError, match="file is empty"):
        read_triaxial_csv(write(tmp_path, "\n", "empty.csv"))
