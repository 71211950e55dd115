"""Every reader reports all the problems of a file (capped), in the file's own units:
the sieve and crushing readers, the breakage-matrix and mixture readers, and the
error types they share (bayesgran.errors.DataProblems)."""

from __future__ import annotations

import re

import numpy as np
import pytest

from bayesgran.io import _table
from bayesgran.errors import MAX_LISTED, DataError, DataProblems, Problem
from bayesgran.io.matrix import read_breakage_matrices, read_mixtures
from bayesgran.io import read_sieve_csv, sieve_curve
from bayesgran.io.crushing import crushing_tests, read_crushing_csv


def write(tmp_path, *lines, name="lab.csv"):
    path = tmp_path / name
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def problems(reader, path) -> DataProblems:
    with pytest.raises(DataProblems) as info:
        reader(path)
    return info.value


def places(err: DataError) -> list[tuple[int | None, str | None]]:
    return [(p.line, p.column) for p in err.problems]


# --- the error types ---------------------------------------------------------------------------

def test_a_plain_data_error_holds_itself_as_its_one_problem():
    err = DataError("must be > 0", "f.csv", 4, "size_mm")
    assert err.problems == (Problem(4, "size_mm", "must be > 0"),)
    assert str(err) == "f.csv, line 4, column 'size_mm': must be > 0"
    assert DataError("no curves").problems == (Problem(None, None, "no curves"),)


def test_one_problem_reads_as_the_plain_error_and_table_reexports_the_types():
    one = DataProblems("f.csv", [Problem(4, "size_mm", "must be > 0")])
    assert str(one) == str(DataError("must be > 0", "f.csv", 4, "size_mm"))
    assert (one.line, one.column, one.rule, one.path) == (4, "size_mm", "must be > 0", "f.csv")
    assert _table.DataProblems is DataProblems and _table.Problem is Problem
    assert _table.MAX_LISTED == MAX_LISTED == 20


def test_problems_are_ordered_by_line_and_the_rest_counted_past_the_cap():
    found = [Problem(n, "c", f"rule {n}") for n in range(30, 5, -1)] + [Problem(None, None, "x")]
    err = DataProblems("f.csv", found)
    assert [p.line for p in err.problems] == [None, *range(6, 31)]
    message = str(err)
    assert message.startswith("f.csv: x\n25 more problems in this file:\n  line 6, column 'c'")
    assert len(re.findall(r"^  line \d+, column 'c': rule \d+$", message, re.M)) == MAX_LISTED - 1
    assert message.endswith("  ... and 6 more not listed")  # 26 = 1 + 19 listed + 6


def test_problem_log_collects_and_fail_raises_with_those_collected():
    log = _table.ProblemLog("f.csv")
    log.check()  # nothing collected: no error
    log.add("first", 3, "a")
    with pytest.raises(DataProblems) as info:
        log.fail("stop", 2)
    assert places(info.value) == [(2, None), (3, "a")]


# --- the sieve reader --------------------------------------------------------------------------

def test_sieve_file_lists_every_independent_problem_with_its_line(tmp_path):
    path = write(tmp_path,
                 "# lab sheet 7",
                 "sample,size_mm,passing_pct,stress_kPa",
                 "A,0.3,12.5,0",          # 3
                 "A,0.6,4O.1,0",          # 4: not a number
                 "A,1.18,100,0",          # 5
                 "B,0.3,10,500",          # 6
                 "B,0.6,20,500",          # 7
                 "B,1.18,15,500",         # 8: decreases
                 "B,2.36,101,800",        # 9: stress changes, above 100 %
                 "C,-0.6,10,0",           # 10: size <= 0
                 "C,0.3,30,0",            # 11
                 "C,1.18,20,0",           # 12: decreases
                 "C,2.36,100,0")
    err = problems(read_sieve_csv, path)
    assert places(err) == [(4, "passing_pct"), (8, "passing_pct"), (9, "stress_kPa"),
                           (9, "passing_pct"), (10, "size_mm"), (12, "passing_pct")]
    rules = [p.rule for p in err.problems]
    assert rules[0] == "'4O.1' is not a number"
    assert rules[1] == ("percent passing must not decrease with size (1.18 mm: 15 % < 20 % at "
                        "0.6 mm)")
    assert "'800' here but '500' at line 6" in rules[2]
    assert rules[3] == "percent passing must be between 0 and 100 % (got 101 %)"
    assert rules[4] == "sieve size must be > 0 (got -0.6 mm)"
    assert rules[5] == ("percent passing must not decrease with size (1.18 mm: 20 % < 30 % at "
                        "0.3 mm)")
    message = str(err)
    assert message.startswith(f"{path}, line 4, column 'passing_pct': '4O.1' is not")
    assert "5 more problems in this file:" in message
    assert "  line 12, column 'passing_pct': percent passing must not decrease" in message


def test_sieve_header_problems_are_raised_together(tmp_path):
    err = problems(read_sieve_csv, write(tmp_path, "Size,passing_pct,mass_g", "0.3,1,2"))
    assert places(err) == [(1, "Size"), (1, None)]
    assert err.problems[0].rule.startswith("the size column must name its unit")
    assert err.problems[1].rule.startswith("expected exactly one value column")


def test_sieve_problems_are_in_the_files_units_and_spelling(tmp_path):
    path = write(tmp_path, "Size_um,Passing", "300,0.1", "600,0.3", "600,0.2", "1180,0.25",
                 "2360,1")
    err = problems(read_sieve_csv, path)
    assert [p.rule for p in err.problems] == [
        "duplicate size 600 um in sample 'lab' (also at line 3)",
        "fraction passing must not decrease with size (1180 um: 0.25 < 0.3 at 600 um)"]
    assert places(err) == [(4, "Size_um"), (5, "Passing")]


def test_sieve_checks_of_the_whole_curve_wait_for_readable_rows(tmp_path):
    # two sieves and an unreadable size: the count (>= 3 sieves) is not judged, the
    # decrease between the readable rows is
    err = problems(read_sieve_csv, write(tmp_path, "size_mm,passing_pct", "0.3,40", "x,50",
                                         "1.18,30"))
    assert [p.rule for p in err.problems] == [
        "'x' is not a number",
        "percent passing must not decrease with size (1.18 mm: 30 % < 40 % at 0.3 mm)"]
    # the same curve readable: the count is judged
    err = problems(read_sieve_csv, write(tmp_path, "size_mm,passing_pct", "0.3,40", "1.18,50",
                                         name="two.csv"))
    assert [p.rule for p in err.problems] == [
        "sample 'two' has 2 sieve size(s); at least 3 are needed"]


def test_sieve_retained_layout_sums_only_once_every_amount_reads(tmp_path):
    # a negative amount: the sum (which would be off 100 %) is not judged; the other
    # curve's sum and its mass total are
    path = write(tmp_path, "sample,size_mm,mass_g,total_mass_g",
                 "A,pan,10,100", "A,0.3,-20,100", "A,0.6,30,100", "A,1.18,40,100",
                 "B,pan,10,90", "B,0.3,20,90", "B,0.6,30,90", "B,1.18,40,90",
                 "C,0.3,20,", "C,0.6,30,", "C,1.18,50,")
    err = problems(read_sieve_csv, path)
    assert places(err) == [(3, "mass_g"), (6, "total_mass_g"), (10, "size_mm")]
    assert err.problems[0].rule == "retained mass must not be negative (got -20 g)"
    assert err.problems[1].rule.startswith("retained masses sum to 100 g but total_mass_g is "
                                           "90 g (difference 11.11 %")
    assert err.problems[2].rule.startswith("sample 'C' has no pan row")


def test_sieve_file_with_more_problems_than_the_cap(tmp_path):
    rows = [f"{0.1 * (i + 1):.1f},{'n/a' if i % 2 else i}" for i in range(60)]
    err = problems(read_sieve_csv, write(tmp_path, "size_mm,passing_pct", *rows))
    assert len(err.problems) == 30
    assert [p.line for p in err.problems] == list(range(3, 62, 2))
    message = str(err)
    assert "29 more problems in this file:" in message
    assert len(re.findall(r"^  line \d+, column 'passing_pct': 'n/a' is not a number$",
                          message, re.M)) == MAX_LISTED - 1
    assert message.endswith("  ... and 10 more not listed")


def test_sieve_arrays_list_every_entry():
    with pytest.raises(DataProblems) as info:
        sieve_curve([0.3, 0.6, 0.6, 1.18], [0.1, 0.5, 0.6, 0.4])
    assert [p.rule for p in info.value.problems] == [
        "duplicate size 0.6 mm in sample 'curve' (also at entry 1) (entry 2)",
        "fraction passing must not decrease with size (1.18 mm: 0.4 < 0.5 at 0.6 mm) (entry 3)"]
    assert "1 more problem in these arrays:" in str(info.value)


# --- the crushing reader -----------------------------------------------------------------------

def test_crushing_file_lists_every_cell_with_its_line_and_unit(tmp_path):
    path = write(tmp_path,
                 "# sheet 3",
                 "sample,Size_mm,Force_N,broken,coordination,material",
                 "p1,1.5,30,true,3,sand",        # 3
                 "p2,-1.5,20,true,3,sand",       # 4: size
                 "p3,1.5,0,maybe,3,sand",        # 5: force, flag
                 ",1.5mm,12,true,1,glass",       # 6: label, size, coordination, material
                 "p5,1.4,14,true,4,sand")
    err = problems(read_crushing_csv, path)
    assert places(err) == [(4, "Size_mm"), (5, "Force_N"), (5, "broken"), (6, "Size_mm"),
                           (6, "coordination"), (6, "sample"), (6, "material")]
    rules = [p.rule for p in err.problems]
    assert rules[0] == "particle size must be > 0 (got -1.5 mm)"
    assert rules[1] == "force must be > 0 (got 0 N)"
    assert rules[2].startswith("censoring flag must be true/false, yes/no or 1/0 (got 'maybe')")
    assert rules[3] == "particle size '1.5mm' is not a number"
    assert rules[4] == "coordination number must be > 1 (got 1); h(C) needs ln(C - 1)"
    assert rules[5] == "missing sample label (empty cell)"
    assert "'glass' here but 'sand' at line 3" in rules[6]


def test_crushing_broken_count_waits_for_readable_flags(tmp_path):
    head = "size_mm,force_N,broken"
    err = problems(read_crushing_csv, write(tmp_path, head, "1,10,true", "1,11,?", "1,12,no"))
    assert places(err) == [(3, "broken")]  # '?' may be a broken particle: no count
    err = problems(read_crushing_csv, write(tmp_path, head, "1,10,true", "1,-11,yes",
                                            "1,12,no", name="count.csv"))
    assert places(err) == [(1, "broken"), (3, "force_N")]
    assert err.problems[0].rule.startswith("only 2 of 3 particles broke")


def test_crushing_file_with_more_problems_than_the_cap(tmp_path):
    rows = [f"1.{i},{-i - 1},true" for i in range(25)]
    err = problems(read_crushing_csv, write(tmp_path, "size_mm,force_N,broken", *rows))
    assert [p.line for p in err.problems] == list(range(2, 27))
    assert err.problems[24].rule == "force must be > 0 (got -25 N)"
    assert str(err).endswith("  ... and 5 more not listed")


def test_crushing_arrays_list_every_entry():
    with pytest.raises(DataProblems) as info:
        crushing_tests([1, 0, 2, -1], [1, 2, -3, 4], [1, 1, 1, 1], coordination=[2, 2, 1, 3])
    assert [p.rule for p in info.value.problems] == [
        "particle size must be > 0 (got 0 mm at entry 1)",
        "particle size must be > 0 (got -1 mm at entry 3)",
        "force must be > 0 (got -3 N at entry 2)",
        "coordination number must be > 1 (got 1 at entry 2); h(C) needs ln(C - 1)"]


# --- the breakage-matrix and mixture readers ---------------------------------------------------

def test_matrix_file_lists_the_problems_of_every_matrix(tmp_path):
    path = write(tmp_path,
                 '"# quoted comment, with a comma"',
                 "matrix,parent_class,a,b",
                 "T1,a,1,0",        # 3
                 "T1,b,0.3,x",      # 4: not a number (T1 is not checked further)
                 "T2,a,1,0.1",      # 5: above the diagonal (T2's first broken rule)
                 "T2,b,0.3,0.7",
                 ",a,1,0",          # 7: no name
                 "T3,a,1,0",        # 8: T3 has one row
                 "T4,a,1")          # 9: width
    err = problems(read_breakage_matrices, path)
    assert places(err) == [(4, "b"), (5, "b"), (7, "matrix"), (8, None), (9, None)]
    rules = [p.rule for p in err.problems]
    assert rules[0] == "'x' is not a number"
    assert rules[1].startswith("matrix 'T2', row 1 (parent class 'a'): t_12 = 0.1 lies above")
    assert rules[3].startswith("matrix 'T3' has 1 rows; it needs one per size class")
    assert rules[4] == "row has 3 fields but the header has 4 columns"


def test_matrix_header_problems_are_raised_together(tmp_path):
    err = problems(read_breakage_matrices, write(tmp_path, "matrix,parent,a,,a", "T,a,1,0,0"))
    assert [p.rule for p in err.problems] == [
        "the header must start with matrix,parent_class and then name the size classes fine "
        "-> coarse; got matrix,parent,a,,a",
        "size class column 2 has no label", "size class 'a' appears twice"]


def test_mixture_file_lists_every_row_and_keeps_refused_inputs(tmp_path):
    path = write(tmp_path, "test,kind,matrix,a,b",
                 "M,input,,50,40",                 # 2: sum 90 %
                 "M,predicted_thesis,T,40,60",     # 3: fine (its input row is present)
                 "N,input,,120,-20",               # 4: two values outside 0-100 %
                 "N,output,,50,50",                # 5: kind
                 "P,measured,,40,6O",              # 6: not a number; no input row
                 "Q,input,T,50,50")                # 7: an input takes no matrix
    err = problems(read_mixtures, path)
    assert places(err) == [(2, None), (4, "a"), (4, "b"), (5, "kind"), (6, "b"), (7, "matrix")]
    rules = [p.rule for p in err.problems]
    assert rules[0] == "mass fractions sum to 90 %, not 100 % within 0.5 percentage points"
    assert rules[1:3] == ["mass fraction 120 % is outside 0-100 %",
                          "mass fraction -20 % is outside 0-100 %"]
    assert rules[4] == "'6O' is not a number"
    # a refused measured row is not judged against the inputs; a readable one is
    err = problems(read_mixtures, write(tmp_path, "test,kind,matrix,a,b", "M,input,,50,50",
                                        "P,measured,,40,60", "M,measured,,40,6O",
                                        name="outputs.csv"))
    assert places(err) == [(3, "test"), (4, "b")]
    assert err.problems[0].rule.startswith("measured output of test 'P' has no input row")


def test_a_quoted_comment_line_is_a_comment_for_every_reader(tmp_path):
    path = write(tmp_path, '"# sieved by A, checked by B"', "size_mm,passing_pct", "0.3,10",
                 "0.6,30", "1.18,100")
    assert read_sieve_csv(path).header == ("sieved by A, checked by B",)
    np.testing.assert_allclose(read_sieve_csv(path)[0].passing, [0.1, 0.3, 1.0])


# --- what a refusal quotes of a file (issue 16, hole 10) -------------------------------------

from bayesgran.io.oedometer import read_oedometer_csv  # noqa: E402
from bayesgran.io.triaxial import read_isotropic_csv, read_triaxial_csv  # noqa: E402

READERS = [read_sieve_csv, read_crushing_csv, read_triaxial_csv, read_isotropic_csv,
           read_oedometer_csv]


@pytest.mark.parametrize("reader", READERS, ids=lambda r: r.__name__)
def test_a_file_that_is_not_a_table_is_refused_without_quoting_it(tmp_path, reader):
    """A scene naming a system file as data printed its first line ("columns found:
    root:x:0:0:root:/root:/bin/bash")."""
    path = write(tmp_path, "root:x:0:0:root:/root:/bin/bash",
                 "daemon:x:1:1:daemon:/usr/sbin:/usr/sbin/nologin", name="passwd")
    err = problems(reader, path)
    assert places(err) == [(1, None)]
    assert [p.rule for p in err.problems] == [
        "the header has 1 column; every table has at least 2, separated by commas"]


def test_quoted_header_names_and_cells_are_cut_and_listed_at_most_twelve(tmp_path):
    names = [f"{'x' * 60}{i}" for i in range(15)]
    err = problems(read_crushing_csv, write(tmp_path, ",".join(names), ",".join("1" * 15)))
    text = str(err)
    assert "x" * 37 + "..." in text and "x" * 41 not in text and "and 3 more" in text
    assert text.count("...") == 12
    path = write(tmp_path, "size_mm,force_N,broken", f"1.0,{'y' * 100},1")
    text = str(problems(read_crushing_csv, path))
    assert "'" + "y" * 37 + "...'" in text and "y" * 41 not in text
    assert _table.shown("a\x00b") == "a?b"


def test_an_implausible_value_is_refused_once_and_not_computed_with(tmp_path):
    """1e308 g retained masses overflowed the sums (NaN passing, RuntimeWarnings) behind
    the refusal; a 1e308 N force also failed the Jaeger stress computed from it."""
    err = problems(read_sieve_csv, write(tmp_path, "size_mm,mass_g", "pan,10", "0.1,1e308",
                                         "0.2,1e308", "0.4,100"))
    assert places(err) == [(3, "mass_g"), (4, "mass_g")]
    assert err.problems[0].rule.startswith("retained mass 1e308 g lies outside the plausible "
                                           "range 0 to 1e+08 g")
    err = problems(read_crushing_csv, write(tmp_path, "size_mm,force_N,broken", "1.5,1e308,true",
                                            "1.5,40,true", "1.6,45,true", "1.4,30,true",
                                            name="c.csv"))
    assert places(err) == [(2, "force_N")]
