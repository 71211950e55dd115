"""Tests of bayesgran.io: reading, validating and writing CSV sieve analyses."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from bayesgran.errors import DataError
from bayesgran.io import SieveCurve, SieveData, read_sieve_csv, sieve_curve, write_sieve_csv

DATA = Path(__file__).parent / "data"

GOOD = """\
# provenance line
size_mm,passing_pct
0.3,10.0
0.6,30.0
1.18,100.0
"""


def write(tmp_path, text, name="sample.csv"):
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def refuse(tmp_path, text, *words, line=None, column=None):
    """Assert that reading `text` raises DataError mentioning `words` and the place."""
    path = write(tmp_path, text)
    with pytest.raises(DataError) as info:
        read_sieve_csv(path)
    message = str(info.value)
    assert message.startswith(str(path))
    if line is not None:
        assert info.value.line == line and f", line {line}" in message
    if column is not None:
        assert info.value.column == column and f"column '{column}'" in message
    for word in words:
        assert word in message, message
    return info.value


# --- reading valid files ------------------------------------------------------------------------

def test_single_curve_named_after_stem_with_header(tmp_path):
    data = read_sieve_csv(write(tmp_path, GOOD, "coke_a.csv"))
    assert isinstance(data, SieveData) and len(data) == 1
    assert data.header == ("provenance line",)
    curve = data["coke_a"]
    assert curve is data[0] and data.samples() == ["coke_a"]
    assert curve.size_mm.dtype == np.float64 and curve.passing.dtype == np.float64
    np.testing.assert_allclose(curve.size_mm, [0.3, 0.6, 1.18])
    np.testing.assert_allclose(curve.passing, [0.1, 0.3, 1.0])
    np.testing.assert_allclose(curve.retained, [0.1, 0.2, 0.7])
    assert curve.dmax_mm == 1.18
    assert curve.metadata == {}


def test_rows_sorted_fraction_column_and_case_insensitive_names(tmp_path):
    text = " Size_MM , PASSING \n1.18,1\n0.3,0.1\n0.6,0.3\n"
    curve = read_sieve_csv(write(tmp_path, text))[0]
    np.testing.assert_allclose(curve.size_mm, [0.3, 0.6, 1.18])
    np.testing.assert_allclose(curve.passing, [0.1, 0.3, 1.0])


def test_size_um_converted_to_mm(tmp_path):
    curve = read_sieve_csv(write(tmp_path, "size_um,passing_pct\n300,10\n600,30\n1180,90\n"))[0]
    np.testing.assert_allclose(curve.size_mm, [0.3, 0.6, 1.18])
    assert curve.dmax_mm is None


def test_multi_sample_fixture_keeps_metadata(tmp_path):
    data = read_sieve_csv(DATA / "coke_compression.csv")
    assert data.samples() == ["initial", "s5000"]
    assert data.header[0].startswith("Synthetic test fixture")
    initial, loaded = data["initial"], data["s5000"]
    np.testing.assert_allclose(initial.size_mm, [0.3, 0.6, 1.18, 2.36])
    np.testing.assert_allclose(initial.passing, [0.015, 0.08, 0.412, 1.0])
    np.testing.assert_allclose(loaded.passing, [0.125, 0.3, 0.724, 1.0])
    assert loaded.metadata == {"material": "petroleum coke", "test": "1D compression",
                               "stress_kPa": 5000.0}
    assert initial.metadata["stress_kPa"] == 0.0
    with pytest.raises(KeyError, match="initial, s5000"):
        data["missing"]


def test_mass_g_hand_computed(tmp_path):
    # retained on 1.18 is 40 g -> 60 % passing; on 0.6 30 g -> 30 %; on 0.3 20 g -> 10 %.
    text = "size_mm,mass_g,total_mass_g\npan,10,100\n0.3,20,100\n0.6,30,100\n1.18,40,100\n"
    curve = read_sieve_csv(write(tmp_path, text))[0]
    np.testing.assert_allclose(curve.size_mm, [0.3, 0.6, 1.18])
    np.testing.assert_allclose(curve.passing, [0.10, 0.30, 0.60])
    assert curve.dmax_mm is None
    assert curve.metadata == {"total_mass_g": 100.0}


def test_retained_pct_hand_computed_pan_as_zero_and_unsorted(tmp_path):
    # 0 % on 2.36 -> 100 % passing; 25 % on 1.18 -> 75 %; 45 % on 0.6 -> 30 %; 20 % on 0.3 -> 10 %.
    text = "size_mm,retained_pct\n1.18,25\n0,10\n2.36,0\n0.3,20\n0.6,45\n"
    curve = read_sieve_csv(write(tmp_path, text))[0]
    np.testing.assert_allclose(curve.size_mm, [0.3, 0.6, 1.18, 2.36])
    np.testing.assert_allclose(curve.passing, [0.10, 0.30, 0.75, 1.0])
    np.testing.assert_allclose(curve.retained, [0.10, 0.20, 0.45, 0.25])
    assert curve.dmax_mm == 2.36


def test_mass_within_astm_limit_is_accepted(tmp_path):
    rows = "pan,10,100.25\n0.3,20,100.25\n0.6,30,100.25\n1.18,40,100.25\n"
    text = "size_mm,mass_g,total_mass_g\n" + rows
    curve = read_sieve_csv(write(tmp_path, text))[0]
    np.testing.assert_allclose(curve.passing, [0.10, 0.30, 0.60])  # normalised by measured sum


# --- rule 1: file, header, layout ---------------------------------------------------------------

def test_rule1_missing_file(tmp_path):
    with pytest.raises(DataError, match="file not found"):
        read_sieve_csv(tmp_path / "nope.csv")


def test_rule1_empty_file(tmp_path):
    refuse(tmp_path, "\n  \n", "file is empty")


def test_rule1_only_comments(tmp_path):
    refuse(tmp_path, "# a\n# b\n", "no header row")


def test_rule1_no_data_rows(tmp_path):
    refuse(tmp_path, "# a\nsize_mm,passing_pct\n\n", "no data rows", line=2)


def test_rule1_no_value_column_lists_accepted_names(tmp_path):
    refuse(tmp_path, "# a\nsize_mm,percent\n0.3,1\n", "passing_pct, passing, cumulative_retained_pct, retained_pct, mass_g",
           "size_mm, percent", line=2)


def test_rule1_two_value_columns(tmp_path):
    refuse(tmp_path, "size_mm,passing_pct,mass_g\n0.3,1,2\n", "exactly one value column", line=1)


def test_rule1_no_size_column(tmp_path):
    refuse(tmp_path, "diameter,passing_pct\n0.3,1\n", "size_mm, size_um or size_m", line=1)


def test_rule1_size_without_unit(tmp_path):
    refuse(tmp_path, "# a\nsize,passing_pct\n0.3,1\n", "size_mm", "size_um", "unit",
           line=2, column="size")


def test_rule1_wrong_number_of_fields(tmp_path):
    refuse(tmp_path, "size_mm,passing_pct\n0.3,1\n0.6\n", "1 fields", "2 columns", line=3)


def test_rule1_malformed_csv_reports_record_start_line(tmp_path):
    refuse(tmp_path, 'size_mm,passing_pct,note\n0.3,1,"a\nb"\n0.6,"30\n', "malformed CSV",
           line=4)


def test_quoted_field_spanning_lines_counts_from_record_start(tmp_path):
    text = 'size_mm,passing_pct,note\n0.3,1,"a\nb"\n0.6,30,"a\nb"\n1.18,100,c\n'
    refuse(tmp_path, text, "'c' here but 'a\\nb' at line 2", line=6, column="note")


# --- rule 2: non-numeric or missing values ------------------------------------------------------

def test_rule2_non_numeric_value(tmp_path):
    refuse(tmp_path, "# a\nsize_mm,passing_pct\n0.3,1\n0.6,3O.5\n1.18,100\n", "'3O.5'",
           "not a number", line=4, column="passing_pct")


def test_rule2_missing_size(tmp_path):
    refuse(tmp_path, "size_mm,passing_pct\n0.3,1\n,30\n1.18,100\n", "missing value",
           line=3, column="size_mm")


def test_rule2_nan_is_not_a_number(tmp_path):
    refuse(tmp_path, "size_mm,passing_pct\n0.3,nan\n", "'nan'", line=2, column="passing_pct")


# --- rule 3: sizes <= 0 -------------------------------------------------------------------------

def test_rule3_negative_size(tmp_path):
    refuse(tmp_path, "size_mm,passing_pct\n0.3,1\n-0.6,30\n1.18,100\n", "must be > 0", "-0.6",
           line=3, column="size_mm")


def test_rule3_negative_size_in_mass_layout(tmp_path):
    refuse(tmp_path, "size_mm,mass_g\npan,1\n-0.6,30\n1.18,100\n", "must be > 0", line=3)


# --- rule 4: duplicate sizes --------------------------------------------------------------------

def test_rule4_duplicate_size(tmp_path):
    refuse(tmp_path, "size_mm,passing_pct\n0.6,30\n0.3,1\n0.6,31\n1.18,100\n",
           "duplicate size 0.6 mm", "also at line 2", line=4, column="size_mm")


def test_rule4_duplicate_pan(tmp_path):
    refuse(tmp_path, "size_mm,mass_g\npan,1\n0.3,1\n0,2\n0.6,3\n1.18,4\n", "duplicate pan",
           line=4)


# --- rule 5: value ranges -----------------------------------------------------------------------

def test_rule5_percent_above_100(tmp_path):
    refuse(tmp_path, "size_mm,passing_pct\n0.3,1\n0.6,30\n1.18,100.5\n", "between 0 and 100",
           "100.5", line=4, column="passing_pct")


def test_rule5_negative_fraction(tmp_path):
    refuse(tmp_path, "size_mm,passing\n0.3,-0.01\n0.6,0.3\n1.18,1\n", "between 0 and 1",
           "-0.01", line=2, column="passing")


def test_rule5_negative_mass(tmp_path):
    refuse(tmp_path, "size_mm,mass_g\npan,1\n0.3,-2\n0.6,3\n1.18,4\n", "must not be negative",
           "-2 g", line=3, column="mass_g")


# --- rule 6: passing decreasing with size -------------------------------------------------------

def test_rule6_decreasing_passing_reports_both_sizes(tmp_path):
    text = "# c1\n# c2\nsize_mm,passing_pct\n0.3,20.0\n0.425,45.0\n1.18,100\n0.6,41.2\n"
    error = refuse(tmp_path, text, line=7, column="passing_pct")
    assert str(error).endswith("line 7, column 'passing_pct': percent passing must not decrease "
                               "with size (0.6 mm: 41.2 % < 45.0 % at 0.425 mm)")


# --- rule 7: too few sieves ---------------------------------------------------------------------

def test_rule7_fewer_than_three_sizes(tmp_path):
    refuse(tmp_path, "sample,size_mm,passing_pct\nA,0.3,1\nA,0.6,30\nA,1.18,100\nB,0.3,2\nB,1,9\n",
           "sample 'B' has 2 sieve size(s)", "at least 3", line=5)


def test_rule7_pan_does_not_count_as_sieve(tmp_path):
    refuse(tmp_path, "size_mm,mass_g\npan,1\n0.3,2\n0.6,3\n", "has 2 sieve size(s)")


# --- rule 8: retained amounts must sum ----------------------------------------------------------

def test_rule8_masses_do_not_match_total(tmp_path):
    text = "size_mm,mass_g,total_mass_g\npan,10,101\n0.3,20,101\n0.6,30,101\n1.18,40,101\n"
    refuse(tmp_path, text, "retained masses sum to 100 g but total_mass_g is 101 g",
           "difference 0.99 %", "limit 0.3 % (ASTM C136)", "sieving_loss_pct = 1.0",
           line=2, column="total_mass_g")


def test_rule8_en_933_1_sieving_loss_of_1_percent_by_option(tmp_path):
    """0.99 % lost: refused under ASTM C136 (0.3 %), accepted under EN 933-1 (1 %)."""
    text = "size_mm,mass_g,total_mass_g\npan,10,101\n0.3,20,101\n0.6,30,101\n1.18,40,101\n"
    curve = read_sieve_csv(write(tmp_path, text), sieving_loss_pct=1.0)[0]
    np.testing.assert_allclose(curve.passing, [0.1, 0.3, 0.6])


def test_rule8_retained_percent_do_not_sum_to_100(tmp_path):
    refuse(tmp_path, "size_mm,retained_pct\npan,10\n0.3,20\n0.6,30\n1.18,39\n", "sums to 99 %",
           "0.5 percentage points", line=2, column="retained_pct")


def test_rule8_pan_required(tmp_path):
    refuse(tmp_path, "size_mm,retained_pct\n0.3,20\n0.6,30\n1.18,50\n", "no pan row", line=2)


# --- rule 9: unit sanity ------------------------------------------------------------------------

def test_rule9_mm_column_larger_than_1000(tmp_path):
    refuse(tmp_path, "size_mm,passing_pct\n75,1\n150,50\n1180,100\n",
           "sieve size 1180 mm lies outside the plausible range 0.0001 to 1000 mm",
           "rename the column to size_um", "limits = { size_mm = [lo, hi] }",
           line=4, column="size_mm")


def test_rule9_millimetres_in_a_micrometre_column(tmp_path):
    """Issue 16, hole 5: mm values under size_um ran to a result with 6.3e-5 mm sieves."""
    err = refuse(tmp_path, "size_um,passing_pct\n0.063,10\n0.6,30\n2,100\n",
                 "sieve size 0.063 um lies outside the plausible range 0.1 to 1e+06 um",
                 "if the sizes are millimetres, rename the column to size_mm",
                 "in [data.format.sieve]", line=2, column="size_um")
    assert len(err.problems) == 1


def test_rule9_a_widened_size_range_accepts_the_file(tmp_path):
    path = write(tmp_path, "size_mm,passing_pct\n75,1\n150,50\n1180,100\n")
    curve = read_sieve_csv(path, limits={"size_mm": [1e-4, 2000]})[0]
    assert curve.dmax_mm == 1180
    with pytest.raises(DataError, match="limits names 'size', which has no plausible range; "
                                        "ranges: size_mm, size_um, size_m"):
        read_sieve_csv(path, limits={"size": [0, 1]})
    with pytest.raises(DataError, match=r"limits.size_mm must be \[lo, hi\]"):
        read_sieve_csv(path, limits={"size_mm": [2000, 1]})


@pytest.mark.parametrize("sizes", [(20, 25, 63, 90, 125), (75, 150, 300, 600, 1000),
                                   (0.075, 4.75, 250)])
def test_rule9_standard_coarse_and_rockfill_sieves_are_accepted(tmp_path, sizes):
    """Rockfill and ballast screens in mm (20-1000 mm; several are also micrometre
    apertures, which the old heuristic refused) read as millimetres."""
    rows = "".join(f"{d},{100 * (i + 1) / len(sizes):g}\n" for i, d in enumerate(sizes))
    curve = read_sieve_csv(write(tmp_path, "size_mm,passing_pct\n" + rows))[0]
    np.testing.assert_array_equal(curve.size_mm, sizes)


def test_rule9_coarse_mm_sizes_are_accepted(tmp_path):
    curve = read_sieve_csv(write(tmp_path, "size_mm,passing_pct\n4.75,10\n19,50\n37.5,100\n"))[0]
    assert curve.dmax_mm == 37.5


def test_rule9_fraction_column_holding_percent(tmp_path):
    refuse(tmp_path, "size_mm,passing\n0.3,10\n0.6,30\n1.18,100\n", "looks like percent",
           "passing_pct", line=2, column="passing")


# --- rule 10: pan in passing layouts ------------------------------------------------------------

@pytest.mark.parametrize("pan", ["pan", "PAN", "0"])
def test_rule10_pan_row_passing_mass_in_passing_layout(tmp_path, pan):
    refuse(tmp_path, f"size_mm,passing_pct\n{pan},2\n0.3,1\n0.6,30\n1.18,100\n", "pan row",
           "retained_pct or mass_g", line=2, column="size_mm")


@pytest.mark.parametrize("pan", ["pan", "0"])
def test_rule10_pan_row_passing_0_is_skipped_and_listed(tmp_path, pan):
    """The crushed-stone lab table ends every curve with (0 mm, 0 %)."""
    data = read_sieve_csv(write(tmp_path, f"size_mm,passing_pct\n0.3,1\n0.6,30\n1.18,100\n"
                                          f"{pan},0\n"))
    np.testing.assert_array_equal(data[0].size_mm, [0.3, 0.6, 1.18])
    (record,) = data.cleaning
    assert (record.line, record.rule, record.action) == (5, "pan_row", "dropped")
    assert "nothing passes size 0" in record.detail


def test_identical_duplicate_point_is_merged_and_listed(tmp_path):
    """Sieve and hydrometer curves meeting at 0.063 mm with the same value: kept once;
    the same size with another value stays an error."""
    data = read_sieve_csv(write(tmp_path, "size_mm,passing_pct\n0.02,5\n0.063,9.5\n"
                                          "0.063,9.5\n0.5,60\n2,100\n"))
    np.testing.assert_array_equal(data[0].size_mm, [0.02, 0.063, 0.5, 2.0])
    (record,) = data.cleaning
    assert (record.line, record.rule, record.action) == (4, "identical_duplicate", "merged")
    assert "repeats line 3" in record.detail
    refuse(tmp_path, "size_mm,passing_pct\n0.02,5\n0.063,9.5\n0.063,9.7\n0.5,60\n2,100\n",
           "duplicate size 0.063 mm", line=4)


# --- metadata -----------------------------------------------------------------------------------

def test_metadata_must_be_constant_within_sample(tmp_path):
    text = ("sample,size_mm,passing_pct,Stress_kPa\nA,0.3,1,100\nB,0.3,1,5\nA,0.6,30,200\n"
            "A,1.18,100,100\nB,0.6,2,5\nB,1.18,100,5\n")
    refuse(tmp_path, text, "constant within sample 'A'", "'200'", "line 2",
           line=4, column="Stress_kPa")


def test_missing_sample_name(tmp_path):
    refuse(tmp_path, "sample,size_mm,passing_pct\nA,0.3,1\n,0.6,30\n", "missing sample name",
           line=3, column="sample")


# --- sieve_curve --------------------------------------------------------------------------------

def test_sieve_curve_sorts_and_validates():
    curve = sieve_curve([1.18, 0.3, 0.6], [1.0, 0.1, 0.3], sample="x", metadata={"a": 1.0})
    assert isinstance(curve, SieveCurve) and curve.sample == "x" and curve.metadata == {"a": 1.0}
    np.testing.assert_allclose(curve.passing, [0.1, 0.3, 1.0])
    assert not curve.passing.flags.writeable


@pytest.mark.parametrize("sizes, passing, words", [
    ([0.3, 0.6, 1.18], [0.1, 0.4, 0.3],
     "must not decrease with size (1.18 mm: 0.3 < 0.4 at 0.6 mm)"),
    ([0.3, 0.6, 0.6], [0.1, 0.3, 0.4], "duplicate size 0.6 mm"),
    ([0.3, 0.6], [0.1, 0.3], "at least 3"),
    ([0.0, 0.6, 1.18], [0.0, 0.3, 1.0], "pan row"),
    ([0.3, 0.6, 1.18], [10, 30, 100], "looks like percent"),
    ([0.3, np.nan, 1.18], [0.1, 0.3, 1.0], "size_mm[1] is nan"),
    ([0.3, 0.6, 1.18], [0.1, 0.3], "3 entries but passing has 2"),
])
def test_sieve_curve_refusals_are_path_less(sizes, passing, words):
    with pytest.raises(DataError) as info:
        sieve_curve(sizes, passing)
    assert words in str(info.value) and info.value.path is None and info.value.line is None


# --- writing ------------------------------------------------------------------------------------

def test_round_trip(tmp_path):
    original = read_sieve_csv(DATA / "coke_compression.csv")
    out = tmp_path / "out.csv"
    write_sieve_csv(original, out)
    again = read_sieve_csv(out)
    assert again.header == original.header and again.samples() == original.samples()
    for a, b in zip(original, again):
        np.testing.assert_array_equal(a.size_mm, b.size_mm)
        np.testing.assert_allclose(a.passing, b.passing, rtol=1e-12)
        assert a.metadata == b.metadata
    assert [p.name for p in tmp_path.iterdir()] == ["out.csv"]  # no temporary file left


def test_write_curves_with_explicit_header(tmp_path):
    curve = sieve_curve([0.3, 0.6, 1.18], [1 / 3, 0.5, 1.0], sample="c", metadata={"m": "x, y"})
    out = tmp_path / "c.csv"
    write_sieve_csv([curve], out, header=["made by a test", ""])
    assert out.read_text().splitlines()[:3] == ["# made by a test", "#",
                                               "sample,size_mm,passing_pct,m"]
    again = read_sieve_csv(out)
    assert again.header == ("made by a test", "") and again["c"].metadata == {"m": "x, y"}
    np.testing.assert_allclose(again["c"].passing, curve.passing, rtol=1e-10)


def test_write_refuses_to_overwrite(tmp_path):
    out = write(tmp_path, "keep me\n", "exists.csv")
    curve = sieve_curve([0.3, 0.6, 1.18], [0.1, 0.3, 1.0])
    with pytest.raises(FileExistsError, match="overwrite=True"):
        write_sieve_csv([curve], out)
    assert out.read_text() == "keep me\n"
    os.chmod(out, 0o640)
    write_sieve_csv([curve], out, overwrite=True)
    assert read_sieve_csv(out).samples() == ["curve"]
    assert os.stat(out).st_mode & 0o777 == 0o640


def test_write_refuses_unreadable_output(tmp_path):
    curve = sieve_curve([0.3, 0.6, 1.18], [0.1, 0.3, 1.0])
    with pytest.raises(DataError, match="unique"):
        write_sieve_csv([curve, curve], tmp_path / "dup.csv")
    with pytest.raises(DataError, match="reserved"):
        write_sieve_csv([SieveCurve("c", curve.size_mm, curve.passing, {"size": 1.0})],
                        tmp_path / "bad.csv")
    with pytest.raises(DataError, match="must not decrease"):
        write_sieve_csv([SieveCurve("c", [0.3, 0.6, 1.18], [0.5, 0.3, 1.0])], tmp_path / "x.csv")
    assert list(tmp_path.iterdir()) == []


# --- layouts labs deliver -------------------------------------------------------------------

def test_cumulative_retained_and_metres_are_read(tmp_path):
    """Percent retained on and above each sieve is 100 - passing; sizes in metres are
    multiplied by 1000; the closing pan row (100 % retained) is skipped and listed."""
    data = read_sieve_csv(write(tmp_path, "size_m,cumulative_retained_pct\n0,100\n"
                                          "0.0003,90\n0.0006,70\n0.00118,0\n"))
    curve = data[0]
    np.testing.assert_allclose(curve.size_mm, [0.3, 0.6, 1.18])
    np.testing.assert_allclose(curve.passing, [0.1, 0.3, 1.0])
    assert [r.rule for r in data.cleaning] == ["pan_row"]
    refuse(tmp_path, "size_mm,cumulative_retained_pct\n0.3,90\n0.6,95\n1.18,0\n",
           "must not increase with size", line=3)


@pytest.mark.parametrize("text, words", [
    ("0.3,10\n0.6,30\n1.18,100\n", ("expected exactly one size column", "no header row",
                                     "size_mm,passing_pct")),
    ("size_mm;passing_pct\n0.3;10\n0.6;30\n1.18;100\n", ("semicolon-separated",
                                                         "save as CSV with commas")),
    ("size_mm\tpassing_pct\n0.3\t10\n0.6\t30\n1.18\t100\n", ("tab-separated",)),
    ("Sieve,Passing\n0.3,10\n0.6,30\n1.18,100\n", ("expected exactly one size column",
                                                    "[data.format.sieve] columns")),
])
def test_layouts_that_are_not_read_say_what_to_write(tmp_path, text, words):
    refuse(tmp_path, text, *words, line=1)


def test_decimal_comma_says_what_to_write(tmp_path):
    refuse(tmp_path, 'size_mm,passing_pct\n"0,3",10\n0.6,30\n1.18,100\n',
           "'0,3' is not a number (a decimal comma? write 0.3)", line=2)
