""".xlsx workbooks read as labs deliver them (issue 14): the shipped workbooks read to
the same values as their CSV exports, sheet selection, and the refusals."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from bayesgran.cli import main
from bayesgran.errors import DataError, SceneError
from bayesgran.io import read_sieve_csv
from bayesgran.io.oedometer import read_oedometer_csv
from bayesgran.io.triaxial import read_triaxial_csv
from bayesgran.scene import load_scene

openpyxl = pytest.importorskip("openpyxl")

ROOT = Path(__file__).resolve().parents[1]
QUARRY = ROOT / "data" / "crushed_stone_quarry"
DOBRANY = ROOT / "data" / "dobrany_sand"
BOOK = DOBRANY / "SoilModels-labProtocol-Sand.xlsx"
GRADING = {"columns": {"id": "sample", "x": "size_mm", "y": "passing_pct"}}
LABEL = "initial void ratio (at the start of the shear)"
CID = dict(header_line=2, constants={"drainage": "drained"}, metadata={LABEL: "e_shear"},
           columns={"epax=dh/h0 [%]": "axial_strain_pct", "sigrad' [kPa]": "p0_kPa",
                    "q [kPa]": "q_kPa", "epv=dV/V0 [%] (dilatancy is negative)": "eps_v_pct"},
           cleaning={"merge_repeated": True, "backward_tolerance": 0.002})


def test_quarry_workbook_reads_as_its_csv_export():
    book = read_sieve_csv(QUARRY / "lab_gradations.xlsx", **GRADING)
    text = read_sieve_csv(QUARRY / "lab_gradations.csv", **GRADING)
    assert len(book.curves) == len(text.curves) == 22
    for a, b in zip(book.curves, text.curves):
        assert a.sample == b.sample and a.metadata == b.metadata
        np.testing.assert_array_equal(a.size_mm, b.size_mm)
        np.testing.assert_array_equal(a.passing, b.passing)
    assert [c.rule for c in book.cleaning] == [c.rule for c in text.cleaning]   # pan rows


@pytest.mark.parametrize("n", [1, 2, 3])
def test_dobrany_triaxial_sheets_read_as_the_csv_exports(n):
    (book,) = read_triaxial_csv(BOOK, sheet=f"CID-REC-{n}", **CID)
    (text,) = read_triaxial_csv(DOBRANY / f"CID_REC_{n}.csv", **CID)
    assert book.name == f"CID-REC-{n}" and text.name == f"CID_REC_{n}"   # sheet, file stem
    assert book.metadata["e_shear"] == text.metadata["e_shear"]
    for field in ("axial_strain", "q_kPa", "eps_v"):
        np.testing.assert_array_equal(getattr(book, field), getattr(text, field))


def test_dobrany_oedometer_sheet_by_position_reads_as_the_csv_export():
    layout = dict(header_line=2, metadata={LABEL: "e0"}, cleaning={"split_unloading": True},
                  columns={"sigax [kPa]": "sigma_v_kPa", "epax = dh/h0 [-]": "axial_strain"})
    (book,) = read_oedometer_csv(BOOK, sheet=3, **layout)        # 3rd sheet: OED-REC-1
    (text,) = read_oedometer_csv(DOBRANY / "OED_REC_1.csv", **layout)
    np.testing.assert_array_equal(book.sigma_v_kPa, text.sigma_v_kPa)
    np.testing.assert_array_equal(book.axial_strain, text.axial_strain)
    assert book.e0 == text.e0
    assert book.name == "SoilModels-labProtocol-Sand"     # a position names no sheet


def test_a_workbook_refusal_names_the_sheet_row():
    """Without cleaning the repeated end readings of CID-REC-1 are refused at the same
    rows as in the CSV export: the sheet's row numbers are the line numbers."""
    layout = {k: v for k, v in CID.items() if k != "cleaning"}
    with pytest.raises(DataError) as book:
        read_triaxial_csv(BOOK, sheet="CID-REC-1", **layout)
    with pytest.raises(DataError) as text:
        read_triaxial_csv(DOBRANY / "CID_REC_1.csv", **layout)
    assert [p.line for p in book.value.problems] == [p.line for p in text.value.problems]
    assert [p.line for p in book.value.problems] == [199, 203]


def test_sheet_selection_refusals(tmp_path):
    with pytest.raises(DataError, match="has 6 sheets .*'CID-REC-1'.*name one with sheet"):
        read_triaxial_csv(BOOK, **CID)
    with pytest.raises(DataError, match="sheet 9 does not exist: the workbook has 6"):
        read_triaxial_csv(BOOK, sheet=9, **CID)
    with pytest.raises(DataError, match="no sheet 'CID_REC_1'; the workbook has"):
        read_triaxial_csv(BOOK, sheet="CID_REC_1", **CID)
    with pytest.raises(DataError, match="is for workbooks .*this is a text file"):
        read_sieve_csv(QUARRY / "lab_gradations.csv", sheet=1, **GRADING)
    fake = tmp_path / "old.xlsx"
    fake.write_bytes(b"\xd0\xcf\x11\xe0 an old binary .xls renamed")
    with pytest.raises(DataError, match="not a readable .xlsx workbook.*saved as .xlsx or CSV"):
        read_sieve_csv(fake)
    with pytest.raises(DataError, match="file not found"):
        read_sieve_csv(tmp_path / "missing.xlsx")


def _book(path, rows):
    wb = openpyxl.Workbook()
    for row in rows:
        wb.active.append(row)
    wb.save(path)
    return path


def test_comment_and_blank_rows_and_empty_sheets(tmp_path):
    path = _book(tmp_path / "s.xlsx", [["# Lab 7, sieve report"], [], ["size_mm", "passing_pct"],
                                       [0.075, 2.5], [], [0.6, 40], [2.0, 100]])
    data = read_sieve_csv(path, constants={"sample": "S1"})
    (curve,) = data.curves
    assert data.header == ("Lab 7, sieve report",)
    np.testing.assert_array_equal(curve.size_mm, [0.075, 0.6, 2.0])
    np.testing.assert_allclose(curve.passing, [0.025, 0.40, 1.0], rtol=1e-15)
    with pytest.raises(DataError, match="sheet is empty"):
        read_sieve_csv(_book(tmp_path / "empty.xlsx", []))
    # a cell that is not a number is named by its sheet row
    bad = _book(tmp_path / "bad.xlsx", [["size_mm", "passing_pct"], [0.6, "forty"], [2.0, 100]])
    with pytest.raises(DataError) as info:
        read_sieve_csv(bad, constants={"sample": "S1"})
    assert [p.line for p in info.value.problems] == [2]


def test_scene_sheet_key(tmp_path):
    scene = tmp_path / "s.toml"
    base = (f'[data]\npath = "{QUARRY / "lab_gradations.xlsx"}"\n'
            '[data.format.sieve]\ncolumns = { "id" = "sample", "x" = "size_mm", '
            '"y" = "passing_pct" }\n{sheet}[model]\npsd = "fredlund"\n')
    scene.write_text(base.replace("{sheet}", 'sheet = "Planilha1"\n'))
    assert load_scene(scene).formats["sieve"]["sheet"] == "Planilha1"
    assert main(["validate", str(scene)]) == 0
    for bad, fragment in (("sheet = 0\n", "> 0"), ("sheet = 1.5\n", "must be str or int"),
                          ("sheet = true\n", "a sheet name or a position")):
        scene.write_text(base.replace("{sheet}", bad))
        with pytest.raises(SceneError, match=fragment) as info:
            load_scene(scene)
        assert info.value.key == "data.format.sieve.sheet"
