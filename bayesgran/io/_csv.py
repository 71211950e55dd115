"""CSV and workbook plumbing shared by the data readers.

Reading keeps editor line numbers (a workbook's row numbers) for every record so that
each refusal can say where it is; writing goes through a temporary file renamed over
the target.
"""

from __future__ import annotations

import csv
import math
import os
import re
from collections.abc import Iterator

import numpy as np

from ..errors import DataError

__all__ = ["WORKBOOK_SUFFIXES", "read_lines", "comment_block", "records", "is_workbook",
           "workbook_records", "parse_number", "meta_value", "format_value",
           "finite_vector"]

WORKBOOK_SUFFIXES = (".xlsx", ".xlsm")
"""File endings read as Excel workbooks (openpyxl), one sheet per file."""

_NUMBER = re.compile(r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?")


def read_lines(path: str) -> list[str]:
    """The file's lines (UTF-8, an Excel byte-order mark accepted); DataError if unreadable."""
    try:
        with open(path, encoding="utf-8-sig", newline="") as fh:
            lines = fh.readlines()
    except FileNotFoundError:
        raise DataError("file not found", path=path) from None
    except UnicodeDecodeError as exc:
        raise DataError(f"not UTF-8 text ({exc.reason} at byte {exc.start})", path=path) from None
    except OSError as exc:
        raise DataError(f"cannot read the file ({exc.strerror})", path=path) from None
    if not any(text.strip() for text in lines):
        raise DataError("file is empty", path=path)
    return lines


def comment_block(lines: list[str]) -> tuple[tuple[str, ...], int]:
    """Leading ``#`` lines without the ``# ``, and the index of the first other line.

    A line is a comment when its first cell starts with ``#``, quoted or not (a
    spreadsheet quotes a cell such as ``"# a, b"`` that holds a comma)."""
    comments = []
    for index, text in enumerate(lines):
        text = text.strip()
        if text.startswith('"#'):
            text = next(csv.reader([text]), [""])[0]
        if text and not text.startswith("#"):
            return tuple(comments), index
        if text:
            body = text[1:]
            comments.append(body[1:] if body.startswith(" ") else body)
    return tuple(comments), len(lines)


def records(path: str, lines: list[str], offset: int) -> Iterator[tuple[int, list[str]]]:
    """Non-blank CSV records as (editor line number where they start, stripped cells)."""
    reader = csv.reader(lines, strict=True)
    first = 1  # line where the next record starts (a quoted field may span lines)
    try:
        for cells in reader:
            if any(cell.strip() for cell in cells):
                yield offset + first, [cell.strip() for cell in cells]
            first = reader.line_num + 1
    except csv.Error as exc:
        raise DataError(f"malformed CSV ({exc})", path=path, line=offset + first) from None


def is_workbook(path: str) -> bool:
    """Whether ``path`` is read as a workbook (:data:`WORKBOOK_SUFFIXES`)."""
    return os.fspath(path).lower().endswith(WORKBOOK_SUFFIXES)


def _cell_text(value) -> str:
    if value is None:
        return ""
    if isinstance(value, float):
        return repr(value)
    return str(value).strip()


def _sheet_rows(path: str, sheet: str | int | None) -> list[list[str]]:
    """The rows (cells as text) of the worksheet ``sheet`` (name, or 1-based position) of
    the workbook at ``path``; the only one when ``sheet`` is None."""
    try:
        import openpyxl
    except ImportError:  # pragma: no cover - a dependency of the package
        raise DataError("reading a workbook needs openpyxl (pip install openpyxl)",
                        path=path) from None
    if not os.path.exists(path):
        raise DataError("file not found", path=path)
    try:
        book = openpyxl.load_workbook(path, read_only=True, data_only=True)
    except Exception as exc:  # zipfile.BadZipFile, KeyError, InvalidFileException, ...
        raise DataError(f"not a readable .xlsx workbook ({type(exc).__name__}: {exc}); an "
                        "old binary .xls must be saved as .xlsx or CSV first",
                        path=path) from None
    try:
        names = book.sheetnames
        shown = ", ".join(repr(n) for n in names)
        if sheet is None and len(names) > 1:
            raise DataError(f"the workbook has {len(names)} sheets ({shown}): name one with "
                            "sheet = \"...\" (or its position, 1 = first) in the scene's "
                            "[data.format.<block>] table", path=path)
        if isinstance(sheet, int) and not 1 <= sheet <= len(names):
            raise DataError(f"sheet {sheet} does not exist: the workbook has {len(names)} "
                            f"sheets ({shown})", path=path)
        if isinstance(sheet, str) and sheet not in names:
            raise DataError(f"no sheet {sheet!r}; the workbook has {shown}", path=path)
        name = (names[0] if sheet is None else names[sheet - 1] if isinstance(sheet, int)
                else sheet)
        return [[_cell_text(v) for v in row] for row in book[name].iter_rows(values_only=True)]
    finally:
        book.close()   # a read-only workbook keeps its file open until closed


def workbook_records(path: str, sheet: str | int | None = None
                     ) -> tuple[tuple[str, ...], list[tuple[int, list[str]]]]:
    """The comment block and the non-blank records of one sheet, as :func:`comment_block`
    and :func:`records` give them for a CSV file: (row number, cells as text). Rows are
    cut to the sheet's last column holding a value (a CSV export's width); numbers are
    written exactly (floats by repr), formulas by their stored values."""
    rows = _sheet_rows(os.fspath(path), sheet)
    width = max((max((i + 1 for i, c in enumerate(r) if c), default=0) for r in rows),
                default=0)
    if width == 0:
        raise DataError("sheet is empty", path=path)
    lines = [(n, (r + [""] * width)[:width]) for n, r in enumerate(rows, start=1)]
    comments, found = [], []
    for n, cells in lines:
        if not any(cells):
            continue
        if not found and cells[0].startswith("#"):
            body = ",".join(c for c in cells if c)[1:]
            comments.append(body[1:] if body.startswith(" ") else body)
        else:
            found.append((n, cells))
    return tuple(comments), found


def parse_number(text: str) -> float | None:
    """The finite number a cell holds, or None."""
    if not _NUMBER.fullmatch(text) or not math.isfinite(float(text)):
        return None
    return float(text)


def meta_value(text: str) -> float | str:
    """A metadata cell: a float when it reads as a finite number, else the text."""
    value = parse_number(text)
    return text if value is None else value


def format_value(value) -> str:
    """A metadata value as written back (floats exactly, by repr)."""
    return repr(float(value)) if isinstance(value, (float, np.floating)) else str(value)


def finite_vector(values, column: str, fail) -> np.ndarray:
    """A 1-D float64 array of finite numbers; ``fail(rule, column=...)`` raises otherwise."""
    try:
        array = np.asarray(values, dtype=np.float64)
    except (TypeError, ValueError):
        fail(f"{column} must be an array of numbers", column=column)
    if array.ndim != 1:
        fail(f"{column} must be one-dimensional (got shape {array.shape})", column=column)
    bad = np.flatnonzero(~np.isfinite(array))
    if bad.size:
        fail(f"{column}[{bad[0]}] is {array[bad[0]]}; values must be finite", column=column)
    return array
