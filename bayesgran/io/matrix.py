"""Reading breakage-matrix and mixture tables (the file formats of
:mod:`bayesgran.evolution.matrix`, whose module docstring describes them).

:func:`read_breakage_matrices` returns validated
:class:`~bayesgran.evolution.matrix.BreakageMatrix` objects; :func:`read_mixtures` a
:class:`MixtureTable` of initial gradings, published predictions and measured outputs.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from ..errors import DataError
from ..evolution.matrix import (_INPUT, _MEASURED, _PREDICTED, PERCENT_SUM_TOL, ROW_SUM_TOL,
                                BreakageMatrix, breakage_matrix)
from ._csv import comment_block, read_lines, records
from ._table import ProblemLog, cell_number

__all__ = ["MixtureRecord", "MixtureTable", "read_breakage_matrices", "read_mixtures"]


def _read_records(path: str, log: ProblemLog, fixed: tuple[str, ...]
                  ) -> tuple[tuple[str, ...], int, tuple[str, ...], list[tuple[int, list[str]]]]:
    """Leading comments, header line, class labels and the data records as (line,
    cells); a problem of the header raised at once (all of them)."""
    lines = read_lines(path)
    comments, start = comment_block(lines)
    found = list(records(path, lines[start:], start))
    if not found:
        log.fail("no header row (the file holds only comment lines)")
    (head_line, head), rows = found[0], found[1:]
    classes = _header(log, head_line, head, fixed)
    log.check()
    if not rows:
        log.fail("no rows after the header", head_line)
    width = len(fixed) + len(classes)
    for line, cells in rows:
        if len(cells) != width:
            log.add(f"row has {len(cells)} fields but the header has {width} columns", line)
    return comments, head_line, classes, [row for row in rows if len(row[1]) == width]


def _header(log: ProblemLog, line: int, cells: list[str], fixed: tuple[str, ...]
            ) -> tuple[str, ...]:
    names = [c.lower() for c in cells[:len(fixed)]]
    if names != list(fixed):
        log.add(f"the header must start with {','.join(fixed)} and then name the "
                f"size classes fine -> coarse; got {','.join(cells)}", line)
    classes = tuple(cells[len(fixed):])
    if not classes:
        log.add(f"the header names no size classes after {','.join(fixed)}", line)
    for k, label in enumerate(classes):
        if not label:
            log.add(f"size class column {k + 1} has no label", line)
        elif classes.index(label) != k:
            log.add(f"size class '{label}' appears twice", line, label)
    return classes


def _numbers(log: ProblemLog, line: int, cells: list[str],
             classes: tuple[str, ...]) -> np.ndarray:
    """The numbers of one row's class columns (NaN, and a problem, where there is none)."""
    return np.array([cell_number(log, text, None, line, label)
                     for label, text in zip(classes, cells)])


def read_breakage_matrices(path, *, row_sum_tol: float = ROW_SUM_TOL,
                           renormalise: bool = False) -> dict[str, BreakageMatrix]:
    """Read every matrix of a CSV file (format in the module docstring).

    Returns ``{name: BreakageMatrix}`` in file order; each matrix carries the class
    labels of the header. ``row_sum_tol`` and ``renormalise`` as in
    :func:`breakage_matrix`.

    Raises
    ------
    DataProblems
        Every problem of the file (a :class:`~bayesgran.errors.DataError`): a header
        problem stops the reading; then each row is checked on its own (width, matrix
        name, parent class in order, numbers). A matrix whose rows all read is checked
        for its number of rows and as a breakage matrix, up to its first broken rule.
    """
    path = str(path)
    log = ProblemLog(path)
    _comments, head_line, classes, found = _read_records(path, log, ("matrix", "parent_class"))
    rows: dict[str, list[tuple[int, np.ndarray]]] = {}
    unread: set[str] = set()  # matrices with a row that did not read
    for line, cells in found:
        name, parent = cells[0], cells[1]
        if not name:
            log.add("missing matrix name", line, "matrix")
            continue
        got = rows.setdefault(name, [])
        if len(got) == len(classes):
            log.add(f"matrix '{name}' already has its {len(classes)} rows; "
                    "give each matrix a unique name", line, "matrix")
            continue
        before = len(log.problems)
        expected = classes[len(got)]
        if parent != expected:
            log.add(f"matrix '{name}': row {len(got) + 1} must be parent class "
                    f"'{expected}' (rows in the header's class order, fine -> "
                    f"coarse), got '{parent}'", line, "parent_class")
        got.append((line, _numbers(log, line, cells[2:], classes)))
        if len(log.problems) > before:
            unread.add(name)
    out = {}
    for name, got in rows.items():
        if name in unread:
            continue
        if len(got) != len(classes):
            log.add(f"matrix '{name}' has {len(got)} rows; it needs one per size "
                    f"class ({len(classes)}: {', '.join(classes)})", got[-1][0])
            continue
        try:
            out[name] = breakage_matrix([v for _, v in got], classes, name,
                                        row_sum_tol=row_sum_tol, renormalise=renormalise,
                                        path=path, lines=[ln for ln, _ in got])
        except DataError as exc:
            log.problems.extend(exc.problems)
    log.check()
    return out


@dataclass(frozen=True, eq=False)
class MixtureRecord:
    """One row of a mixtures file: mass fractions (0-1) per class."""

    test: str
    kind: str
    matrix: str | None
    fractions: np.ndarray
    line: int | None = None

    def __post_init__(self):
        values = np.array(self.fractions, dtype=np.float64)
        values.setflags(write=False)
        object.__setattr__(self, "fractions", values)


@dataclass(frozen=True)
class MixtureTable:
    """Initial gradings, measured and published outputs of breakage tests on mixtures.

    Attributes
    ----------
    path : str
    classes : tuple of str
        Class labels, fine -> coarse.
    records : tuple of MixtureRecord
        File rows in order, fractions 0-1 (the file holds percent).
    header : tuple of str
        Leading comment lines.
    """

    path: str
    classes: tuple[str, ...]
    records: tuple[MixtureRecord, ...]
    header: tuple[str, ...] = field(default=())

    @property
    def inputs(self) -> dict[str, np.ndarray]:
        """``{test: f}``: the initial mass fractions."""
        return {r.test: r.fractions for r in self.records if r.kind == _INPUT}

    @property
    def measured(self) -> dict[str, np.ndarray]:
        """``{test: p}``: measured outputs (none in the thesis file)."""
        return {r.test: r.fractions for r in self.records if r.kind == _MEASURED}

    def select(self, tests: Sequence[str]) -> MixtureTable:
        """The rows of the named tests only (in file order)."""
        known = {r.test for r in self.records}
        missing = [t for t in tests if t not in known]
        if missing:
            raise KeyError(f"no tests {missing} in {self.path}; tests: {sorted(known)}")
        keep = set(tests)
        return MixtureTable(self.path, self.classes,
                            tuple(r for r in self.records if r.test in keep), self.header)

    def predicted(self, kind: str = "predicted_thesis") -> dict[tuple[str, str], np.ndarray]:
        """``{(test, matrix): p}``: the published predictions of one ``kind``."""
        return {(r.test, r.matrix): r.fractions for r in self.records if r.kind == kind}


def read_mixtures(path, *, percent_sum_tol: float = PERCENT_SUM_TOL) -> MixtureTable:
    """Read a mixtures CSV (format in the module docstring); percent -> fractions.

    Each row must hold values in [0, 100] summing to 100 within ``percent_sum_tol``
    percentage points; outputs need an input row of the same test; ``(test, kind,
    matrix)`` is unique.

    Raises
    ------
    DataProblems
        Every problem of the file (a :class:`~bayesgran.errors.DataError`): a header
        problem stops the reading; then every row is checked on its own (the sum only
        when all its cells read as numbers), and each output for an input row of its
        test (a refused input row counts as present).
    """
    path = str(path)
    log = ProblemLog(path)
    comments, _head_line, classes, found = _read_records(path, log, ("test", "kind", "matrix"))
    out, seen = [], set()
    for line, cells in found:
        record = _mixture_record(log, line, cells, classes, seen, percent_sum_tol)
        if record is not None:
            out.append(record)
    inputs = {cells[0] for _, cells in found if cells[1] == _INPUT}  # refused ones too
    for r in out:
        if r.kind != _INPUT and r.test not in inputs:
            log.add(f"{r.kind} output of test '{r.test}' has no input row "
                    "(kind 'input') giving its initial grading", r.line, "test")
    log.check()
    return MixtureTable(path, classes, tuple(out), comments)


def _mixture_record(log: ProblemLog, line: int, cells: list[str], classes: tuple[str, ...],
                    seen: set, percent_sum_tol: float) -> MixtureRecord | None:
    """One row of a mixtures file, or None (its problems collected) if it breaks a rule."""
    before = len(log.problems)
    test, kind, matrix = cells[:3]
    if not test:
        log.add("missing test name", line, "test")
    if kind not in (_INPUT, _MEASURED) and not (kind.startswith(_PREDICTED)
                                                 and len(kind) > len(_PREDICTED)):
        log.add(f"kind must be 'input', 'measured' or 'predicted_<source>' "
                f"(e.g. predicted_thesis), got {kind!r}", line, "kind")
    elif kind.startswith(_PREDICTED) and not matrix:
        log.add(f"a {kind} row must name the matrix it was computed with", line, "matrix")
    elif not kind.startswith(_PREDICTED) and matrix:
        log.add(f"an {kind} row takes no matrix (got {matrix!r}); leave it empty",
                line, "matrix")
    key = (test, kind, matrix)
    if test and key in seen:
        log.add(f"test '{test}' has a second {kind} row"
                + (f" for matrix '{matrix}'" if matrix else ""), line)
    seen.add(key)
    pct = _numbers(log, line, cells[3:], classes)
    for label, v in zip(classes, pct):
        if not 0.0 <= v <= 100.0 and not math.isnan(v):
            log.add(f"mass fraction {v:g} % is outside 0-100 %", line, label)
    if not np.isnan(pct).any() and abs(pct.sum() - 100.0) > percent_sum_tol:
        log.add(f"mass fractions sum to {pct.sum():.4g} %, not 100 % within "
                f"{percent_sum_tol:g} percentage points", line)
    if len(log.problems) > before:
        return None
    return MixtureRecord(test, kind, matrix or None, pct / 100.0, line)
