"""Tests of bayesgran.io.crushing: reading, validating and writing single-particle
crushing tests, and the shipped synthetic data files."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

from bayesgran.errors import DataError
from bayesgran.io.crushing import (CrushingTests, crushing_tests, read_crushing_csv,
                                   write_crushing_csv)

DATA = Path(__file__).resolve().parent.parent / "data"

GOOD = """\
# provenance line
#
# NOT measured data
Sample,Size_mm,Force_N,Broken,material
p1,2.0,100,true,silica sand
p2,1.0,10,YES,silica sand
p3,2.0,40,1,silica sand

p4,1.5,45,no,silica sand
p5,1.5,20,False,silica sand
p6,1.5,30,0,silica sand
"""


def write(tmp_path, text, name="tests.csv"):
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def refuse(tmp_path, text, *words, line=None, column=None):
    """Reading `text` raises DataError naming the file, the place and `words`."""
    path = write(tmp_path, text)
    with pytest.raises(DataError) as info:
        read_crushing_csv(path)
    message = str(info.value)
    assert message.startswith(str(path)), message
    assert info.value.line == line, message
    if line is not None:
        assert f", line {line}" in message
    assert info.value.column == column, message
    if column is not None:
        assert f"column '{column}'" in message
    for word in words:
        assert word in message, message
    return info.value


def table(*rows, header="size_mm,force_N,broken"):
    """A file with three good rows after `rows` (data lines start at line 2)."""
    good = ["1.0,10,true", "1.2,12,true", "1.4,14,true"]
    return "\n".join([header, *rows, *good]) + "\n"


# --- valid files -------------------------------------------------------------------------------

def test_reads_flags_labels_metadata_and_jaeger_stress(tmp_path):
    tests = read_crushing_csv(write(tmp_path, GOOD, "silica.csv"))
    assert isinstance(tests, CrushingTests) and len(tests) == 6
    assert tests.header == ("provenance line", "", "NOT measured data")
    assert tests.sample == ("p1", "p2", "p3", "p4", "p5", "p6")
    assert tests.broken.tolist() == [True, True, True, False, False, False]
    assert tests.n_broken == 3 and tests.n_censored == 3
    assert tests.metadata == {"material": "silica sand"}
    assert tests.coordination is None and tests.name == "silica"
    assert tests.path == str(tmp_path / "silica.csv")
    # Jaeger: F / d^2, N / mm^2 = MPa (100 N on a 2 mm particle -> 25 MPa)
    np.testing.assert_allclose(tests.stress_MPa, [25.0, 10.0, 10.0, 20.0, 20 / 2.25, 30 / 2.25])
    for name in ("size_mm", "force_N", "broken", "stress_MPa"):
        assert not getattr(tests, name).flags.writeable


def test_minimal_columns_and_coordination(tmp_path):
    tests = read_crushing_csv(write(tmp_path, table("2.0,40,false")))
    assert tests.sample == () and tests.metadata == {} and tests.n_censored == 1
    text = "size_mm,force_N,broken,coordination\n1,10,true,2\n1,11,true,3.5\n1,12,true,60\n"
    tests = read_crushing_csv(write(tmp_path, text, "c.csv"))
    np.testing.assert_array_equal(tests.coordination, [2.0, 3.5, 60.0])


def test_round_trip_through_the_writer(tmp_path):
    first = read_crushing_csv(write(tmp_path, GOOD))
    out = tmp_path / "out.csv"
    write_crushing_csv(first, out)
    again = read_crushing_csv(out)
    for name in ("size_mm", "force_N", "broken", "stress_MPa"):
        np.testing.assert_array_equal(getattr(again, name), getattr(first, name))
    assert again.sample == first.sample and again.metadata == first.metadata
    assert again.header == first.header
    with pytest.raises(FileExistsError):
        write_crushing_csv(first, out)
    tests = crushing_tests([1, 2, 3, 4], [5, 6, 7, 8], [1, 1, 0, 1], coordination=[2, 3, 4, 5])
    write_crushing_csv(tests, out, ["arrays"], overwrite=True)
    np.testing.assert_array_equal(read_crushing_csv(out).coordination, [2, 3, 4, 5])


def test_writer_refuses_reserved_metadata_and_line_breaks(tmp_path):
    tests = crushing_tests([1, 2, 3], [5, 6, 7], [True] * 3, metadata={"broken": "x"})
    with pytest.raises(DataError, match="reserved"):
        write_crushing_csv(tests, tmp_path / "a.csv")
    tests = crushing_tests([1, 2, 3], [5, 6, 7], [True] * 3)
    with pytest.raises(DataError, match="line breaks"):
        write_crushing_csv(tests, tmp_path / "b.csv", ["two\nlines"])


# --- every refusal of the reader ---------------------------------------------------------------

@pytest.mark.parametrize("cell, words", [
    ("0", ("particle size must be > 0", "got 0 mm")),
    ("-1.5", ("particle size must be > 0",)),
    ("", ("missing particle size",)),
    ("1.5mm", ("'1.5mm' is not a number",)),
    ("nan", ("'nan' is not a number",)),
    ("inf", ("'inf' is not a number",)),
])
def test_refuses_bad_sizes(tmp_path, cell, words):
    refuse(tmp_path, table(f"{cell},10,true"), *words, line=2, column="size_mm")


@pytest.mark.parametrize("cell, words", [
    ("0", ("force must be > 0", "got 0 N")),
    ("-3", ("force must be > 0",)),
    ("", ("missing force",)),
    ("12 N", ("'12 N' is not a number",)),
])
def test_refuses_bad_forces(tmp_path, cell, words):
    refuse(tmp_path, table(f"1.0,{cell},true"), *words, line=2, column="force_N")


@pytest.mark.parametrize("cell", ["maybe", "2", "t", "y", "broken", "-1", "1.0"])
def test_refuses_a_censoring_flag_that_is_not_boolean(tmp_path, cell):
    refuse(tmp_path, table(f"1.0,10,{cell}"), "censoring flag must be true/false",
           repr(cell), line=2, column="broken")


def test_refuses_an_empty_censoring_flag(tmp_path):
    refuse(tmp_path, table("1.0,10,"), "an empty cell", line=2, column="broken")


def test_refuses_fewer_than_three_broken_particles(tmp_path):
    text = "size_mm,force_N,broken\n1,10,true\n1,11,true\n1,12,false\n1,13,false\n"
    refuse(tmp_path, text, "only 2 of 4 particles broke", "at least 3", line=1,
           column="broken")


@pytest.mark.parametrize("cell, words", [
    ("1", ("coordination number must be > 1",)),
    ("0.5", ("must be > 1",)),
    ("", ("missing coordination number",)),
    ("four", ("'four' is not a number",)),
])
def test_refuses_bad_coordination_numbers(tmp_path, cell, words):
    header = "size_mm,force_N,broken,coordination"
    text = "\n".join([header, f"1,10,true,{cell}", "1,11,true,2", "1,12,true,2"]) + "\n"
    refuse(tmp_path, text, *words, line=2, column="coordination")


def test_refuses_rows_of_the_wrong_width(tmp_path):
    refuse(tmp_path, table("1.0,10"), "row has 2 fields but the header has 3", line=2)


def test_refuses_missing_required_columns(tmp_path):
    refuse(tmp_path, "size_mm,force_N\n1,10\n", "missing required column(s) broken",
           "columns found: size_mm, force_N", line=1)
    refuse(tmp_path, "# c\nsample,broken\na,true\n", "size_mm, force_N", line=2)


@pytest.mark.parametrize("name, wanted", [("force_kN", "force_N"), ("size_um", "size_mm"),
                                          ("size", "size_mm"), ("force", "force_N")])
def test_refuses_columns_in_other_units(tmp_path, name, wanted):
    header = "size_mm,force_N,broken".replace(wanted, name)
    refuse(tmp_path, table(header=header), f"takes {wanted}", "convert", line=1, column=name)


def test_refuses_duplicate_and_unnamed_columns(tmp_path):
    refuse(tmp_path, table(header="size_mm,force_N,broken,Broken"), "appears twice", line=1,
           column="Broken")
    refuse(tmp_path, "size_mm,,force_N,broken\n", "column 2 has no name", line=1)


def test_refuses_metadata_that_changes_within_the_file(tmp_path):
    text = ("size_mm,force_N,broken,material\n1,10,true,sand\n1,11,true,sand\n"
            "1,12,true,glass\n")
    refuse(tmp_path, text, "one value for the whole file", "'glass' here but 'sand' at line 2",
           line=4, column="material")


def test_refuses_an_empty_sample_label(tmp_path):
    text = table(",1.0,10,true", header="sample,size_mm,force_N,broken").replace(
        "\n1.0,10,true\n1.2,12,true\n1.4,14,true", "\na,1.0,10,true\nb,1.2,12,true\nc,1.4,14,true")
    refuse(tmp_path, text, "missing sample label", line=2, column="sample")


@pytest.mark.parametrize("text, words, line", [
    ("size_mm,force_N,broken\n", ("no data rows",), 1),
    ("# only a comment\n", ("no header row",), None),
    ("\n  \n", ("file is empty",), None),
    ('size_mm,force_N,broken\n"1,10,true\n', ("malformed CSV",), 2),
])
def test_refuses_empty_or_malformed_files(tmp_path, text, words, line):
    refuse(tmp_path, text, *words, line=line)


def test_refuses_missing_and_binary_files(tmp_path):
    with pytest.raises(DataError, match="file not found"):
        read_crushing_csv(tmp_path / "nope.csv")
    path = tmp_path / "latin1.csv"
    path.write_bytes("size_mm,force_N,broken,material\n1,2,true,\xe9\n".encode("latin-1"))
    with pytest.raises(DataError, match="not UTF-8"):
        read_crushing_csv(path)


# --- arrays -------------------------------------------------------------------------------------

@pytest.mark.parametrize("kwargs, words", [
    (dict(size_mm=[1, 2], force_N=[1, 2, 3], broken=[1, 1, 1]), "same length"),
    (dict(size_mm=[1, 0, 2], force_N=[1, 2, 3], broken=[1, 1, 1]), "particle size must be > 0"),
    (dict(size_mm=[1, 2, 3], force_N=[1, -2, 3], broken=[1, 1, 1]), "force must be > 0"),
    (dict(size_mm=[1, np.nan, 3], force_N=[1, 2, 3], broken=[1, 1, 1]), "must be finite"),
    (dict(size_mm=[1, 2, 3], force_N=[1, 2, 3], broken=[1, 2, 1]), "booleans or 0/1"),
    (dict(size_mm=[1, 2, 3], force_N=[1, 2, 3], broken=[1, 1, 0]), "only 2 of 3"),
    (dict(size_mm=[1, 2, 3], force_N=[1, 2, 3], broken=[1, 1, 1], coordination=[2, 1, 3]),
     "coordination number must be > 1"),
    (dict(size_mm=[1, 2, 3], force_N=[1, 2, 3], broken=[1, 1, 1], sample=["a"]),
     "one label per particle"),
])
def test_array_constructor_applies_the_same_rules(kwargs, words):
    with pytest.raises(DataError, match=words):
        crushing_tests(**kwargs)


# --- shipped data ------------------------------------------------------------------------------

# theory: Tong (2020) §5.3.1 (silica sand, Nakata et al. 2001: m = 4.2, sigma0 = 18.5 MPa,
# d0 = 1.5 mm, d 1.4-1.7 mm) and §5.3.3 (glass beads, Hagerty et al. 1993: m = 8,
# sigma0 = 150 MPa, d0 = 0.7 mm, d 0.6-0.84 mm)
SHIPPED = {"crushing_silica_sand_synthetic.csv": (4.2, 18.5, 1.5, 1.4, 1.7),
           "crushing_glass_beads_synthetic.csv": (8.0, 150.0, 0.7, 0.6, 0.84)}


@pytest.mark.parametrize("name", sorted(SHIPPED))
def test_shipped_files_carry_their_provenance_and_truth(name):
    m, sigma0, d0, low, high = SHIPPED[name]
    tests = read_crushing_csv(DATA / name)
    assert len(tests) == 30 and 0 < tests.n_censored < 10
    assert any("NOT measured data" in line for line in tests.header)
    assert any("Generator: data/make_crushing.py" in line for line in tests.header)
    assert any("seed" in line for line in tests.header)
    assert tests.metadata["m_true"] == m and tests.metadata["sigma0_true_MPa"] == sigma0
    assert tests.metadata["d0_true_mm"] == d0
    assert low <= tests.size_mm.min() and tests.size_mm.max() <= high
    limit = tests.metadata["machine_limit_N"]
    np.testing.assert_array_equal(tests.force_N[~tests.broken], limit)
    assert (tests.force_N[tests.broken] <= limit).all()


def test_generator_reproduces_the_shipped_files(tmp_path, monkeypatch):
    spec = importlib.util.spec_from_file_location("make_crushing", DATA / "make_crushing.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    monkeypatch.setattr(module, "HERE", tmp_path)
    for name, settings in module.SERIES.items():
        module.make(name, settings, force=False)
        assert (tmp_path / name).read_bytes() == (DATA / name).read_bytes(), name
