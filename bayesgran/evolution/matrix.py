"""Breakage matrix of Broadbent & Callcott (1956): ``p = f T`` (theory.md §4.1, T4.1-T4.3).

Mass fractions are row vectors over size classes ordered fine -> coarse (class 1
is the finest). ``T`` is n x n and lower-triangular: row i says where the mass of
parent class i ends up, ``t_ij >= 0``, ``sum_j t_ij = 1`` and ``t_11 = 1`` (the finest
class does not break). The diagonal holds the survivors (selection function), the
entries below it the fragments (breakage function). Because every row sums to 1,
``sum p = sum f``: the product conserves mass exactly for an exact matrix.

Row-sum tolerance
-----------------
Published matrices are printed to three decimals, so a row of k entries can miss 1
by up to k * 0.0005 (0.0025 for the thesis' five classes); the thesis' Tm1 and
Tm_mean have a row summing to 1.001. :data:`ROW_SUM_TOL` = 0.005 accepts such rows
(twice the worst rounding of five entries) and still refuses a mistyped entry
(a digit off in the second decimal moves a row sum by >= 0.01). Pass
``renormalise=True`` to divide each accepted row by its sum, which makes the matrix
exact (what a likelihood or a long chain of products needs).

File formats
------------
Matrices (:func:`read_breakage_matrices`): optional leading ``#`` lines (the first
cell of the line starts with ``#``, quoted or not), a header
``matrix,parent_class,<class 1>,...,<class n>`` with the class labels fine -> coarse,
then for each matrix its n rows in class order, entries as fractions::

    matrix,parent_class,lt1mm,1-2mm
    Tm1,lt1mm,1,0
    Tm1,1-2mm,0.251,0.749

Mixtures (:func:`read_mixtures`): header ``test,kind,matrix,<class 1>,...``, mass
fractions in percent. ``kind`` is ``input`` (the initial grading f, ``matrix`` empty),
``measured`` (a measured output p, ``matrix`` empty) or ``predicted_<source>``
(a published prediction, ``matrix`` naming the matrix it used)::

    test,kind,matrix,lt1mm,1-2mm
    NCS1,input,,0,100
    NCS1,predicted_thesis,Tm1,25.1,74.9

Every broken rule is reported naming the file, line, column, matrix and row; a
reader collects all the problems of a file and raises them together as one
:class:`bayesgran.errors.DataProblems` (a :class:`~bayesgran.errors.DataError`).

Known bias (thesis §4.4): a matrix measured on uniformly graded samples always
under-predicts the coarsest class of a mixture, because in a mixture the coarse
particles have more contacts (higher coordination number), which cushions them
(Muir Wood & Maeda 2008). :func:`coarse_class_bias` measures it when measured
outputs are at hand.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from ..io._csv import comment_block, read_lines, records
from ..io._table import ProblemLog, cell_number
from ..errors import DataError

__all__ = ["ROW_SUM_TOL", "PERCENT_SUM_TOL", "BreakageMatrix", "MixtureRecord", "MixtureTable",
           "breakage_matrix", "coarse_class_bias", "mean_matrix", "predict",
           "read_breakage_matrices", "read_mixtures"]

ROW_SUM_TOL = 0.005
"""Largest accepted ``|sum_j t_ij - 1|`` (see the module docstring)."""

PERCENT_SUM_TOL = 0.5
"""Largest accepted deviation of a mixture row's sum from 100 %, in percentage points
(the printed thesis outputs sum to 99.9-100.1)."""

_INPUT, _MEASURED, _PREDICTED = "input", "measured", "predicted_"


# ----------------------------------------------------------------------------- matrices

@dataclass(frozen=True, eq=False)
class BreakageMatrix:
    """A validated breakage matrix (build it with :func:`breakage_matrix` to renormalise).

    Parameters
    ----------
    values : numpy.ndarray
        ``(n, n)`` lower-triangular mass fractions, row = parent class, column =
        destination class, classes fine -> coarse; stored read-only.
    classes : tuple of str
        Class labels, fine -> coarse.
    name : str
        Used in messages and as a label (e.g. ``"Tm1"``).
    row_sum_tol : float
        Accepted ``|row sum - 1|``.
    """

    values: np.ndarray
    classes: tuple[str, ...]
    name: str = "T"
    row_sum_tol: float = ROW_SUM_TOL

    def __post_init__(self):
        values = np.array(self.values, dtype=np.float64)
        classes = tuple(str(c) for c in self.classes)
        _check_matrix(values, classes, self.name, self.row_sum_tol)
        values.setflags(write=False)
        object.__setattr__(self, "values", values)
        object.__setattr__(self, "classes", classes)

    @property
    def n(self) -> int:
        """Number of size classes."""
        return len(self.classes)

    @property
    def row_sums(self) -> np.ndarray:
        """``sum_j t_ij`` of each row."""
        return self.values.sum(axis=1)

    @property
    def survival(self) -> np.ndarray:
        """The diagonal ``t_ii``: mass fraction of each class that does not break."""
        return np.diag(self.values).copy()

    def renormalised(self) -> BreakageMatrix:
        """The matrix with each row divided by its sum (exact rows)."""
        return BreakageMatrix(self.values / self.row_sums[:, None], self.classes, self.name,
                              self.row_sum_tol)

    def predict(self, f) -> np.ndarray:
        """``p = f T`` (see :func:`predict`)."""
        return predict(f, self)


def breakage_matrix(values, classes: Sequence[str] | None = None, name: str = "T", *,
                    row_sum_tol: float = ROW_SUM_TOL, renormalise: bool = False,
                    path: str | None = None, lines: Sequence[int] | None = None
                    ) -> BreakageMatrix:
    """Validate an array as a breakage matrix.

    Parameters
    ----------
    values : array_like
        ``(n, n)`` mass fractions, row = parent class (fine -> coarse).
    classes : sequence of str, optional
        Class labels; default ``"1" .. "n"``.
    name : str
        Matrix name for messages.
    row_sum_tol : float
        Accepted ``|row sum - 1|`` (default :data:`ROW_SUM_TOL` = 0.005).
    renormalise : bool
        Divide each row by its sum after the checks (rows must still be within
        ``row_sum_tol``: renormalising never hides a typo).
    path, lines : optional
        File and 1-based line of each row, for messages.

    Raises
    ------
    DataError
        Not square, non-finite or negative entries, an entry above the diagonal,
        ``t_11 != 1`` or a row sum off 1 by more than ``row_sum_tol``.
    """
    values = np.array(values, dtype=np.float64)
    if classes is None:
        classes = tuple(str(i + 1) for i in range(values.shape[0] if values.ndim else 0))
    classes = tuple(str(c) for c in classes)
    _check_matrix(values, classes, name, row_sum_tol, path, lines)
    if renormalise:
        values = values / values.sum(axis=1, keepdims=True)
    return BreakageMatrix(values, classes, name, row_sum_tol)


def _entry(i: int, j: int) -> str:
    """Name of the entry at 0-based (i, j), 1-based as in the thesis: t_32, t_10,2."""
    return f"t_{i + 1}{j + 1}" if max(i, j) < 9 else f"t_{i + 1},{j + 1}"


def _check_matrix(values: np.ndarray, classes: tuple[str, ...], name: str, tol: float,
                  path: str | None = None, lines: Sequence[int] | None = None) -> None:
    def fail(rule, row=None, column=None):
        where = f"matrix '{name}'"
        if row is not None:
            where += f", row {row + 1} (parent class '{classes[row]}')"
        line = lines[row] if lines is not None and row is not None else None
        raise DataError(f"{where}: {rule}", path, line,
                        classes[column] if column is not None else None)

    if not (isinstance(tol, (int, float)) and 0.0 <= tol < 1.0):
        raise ValueError(f"row_sum_tol must be in [0, 1), got {tol!r}")
    if values.ndim != 2 or values.shape[0] != values.shape[1] or values.shape[0] == 0:
        fail(f"a breakage matrix is square n x n (one row and one column per size class), "
             f"got shape {values.shape}")
    n = values.shape[0]
    if len(classes) != n:
        fail(f"{n} x {n} matrix but {len(classes)} class labels {list(classes)}")
    if len(set(classes)) != n:
        fail(f"class labels repeat: {list(classes)}")
    for i, j in zip(*np.nonzero(~np.isfinite(values))):
        fail(f"{_entry(i, j)} = {values[i, j]} is not a finite number", i, j)
    for i, j in zip(*np.nonzero(values < 0)):
        fail(f"{_entry(i, j)} = {values[i, j]:g} is negative; mass fractions are >= 0", i, j)
    for i, j in zip(*np.nonzero(np.triu(values, k=1))):
        fail(f"{_entry(i, j)} = {values[i, j]:g} lies above the diagonal: a parent cannot "
             "produce particles coarser than itself, so the matrix is lower-triangular "
             "(check that the classes run fine -> coarse)", i, j)
    if abs(values[0, 0] - 1.0) > tol:
        fail(f"t_11 = {values[0, 0]:g}, must be 1: the finest class does not break "
             f"(tolerance {tol:g})", 0, 0)
    for i, total in enumerate(values.sum(axis=1)):
        if abs(total - 1.0) > tol:
            fail(f"row sums to {total:.6g}, not 1 within {tol:g}: each row is where the "
                 "parent's mass ends up (mass conservation, T4.3); fix the entries, or "
                 "raise row_sum_tol if they are printed to fewer digits", i)


def _values(matrix) -> np.ndarray:
    return matrix.values if isinstance(matrix, BreakageMatrix) else np.asarray(matrix, float)


def predict(f, matrix) -> np.ndarray:
    """Output grading ``p = f T`` (T4.2), vectorised.

    Parameters
    ----------
    f : array_like, shape ``(..., n)``
        Initial mass fractions per class, fine -> coarse (fractions or percent: the
        output has the same unit).
    matrix : BreakageMatrix or array_like, shape ``(..., n, n)``
        One matrix, or a stack (e.g. posterior draws) broadcasting against ``f``.

    Returns
    -------
    numpy.ndarray, shape ``broadcast(...) + (n,)``
    """
    f = np.asarray(f, dtype=np.float64)
    t = _values(matrix)
    if f.shape[-1:] != t.shape[-1:] or t.shape[-2] != t.shape[-1]:
        raise ValueError(f"f has {f.shape[-1:]} classes but the matrix is {t.shape[-2:]}; "
                         "both need one entry per size class")
    return np.matmul(f[..., None, :], t)[..., 0, :]


def mean_matrix(matrices: Sequence[BreakageMatrix] | Mapping[str, BreakageMatrix],
                name: str = "T_mean") -> BreakageMatrix:
    """Entry-wise mean of replicate matrices (thesis T4.10); they must share classes."""
    mats = list(matrices.values()) if isinstance(matrices, Mapping) else list(matrices)
    if not mats:
        raise ValueError("mean_matrix needs at least one matrix")
    for m in mats[1:]:
        if m.classes != mats[0].classes:
            raise ValueError(f"matrix '{m.name}' has classes {list(m.classes)}, "
                             f"'{mats[0].name}' has {list(mats[0].classes)}")
    return BreakageMatrix(np.mean([m.values for m in mats], axis=0), mats[0].classes, name,
                          max(m.row_sum_tol for m in mats))


def coarse_class_bias(pred, observed) -> np.ndarray:
    """Predicted minus observed mass fraction of the coarsest class.

    Negative values are the under-prediction the thesis reports for a matrix measured
    on uniform samples (§4.4: coordination-number cushioning of coarse particles in a
    mixture is missing from it).

    Parameters
    ----------
    pred : array_like, shape ``(..., n)``
        Predicted fractions, class last: one prediction, or posterior draws such as
        ``idata.posterior_predictive["p_replicate"].sel(mixture="NCS2").values``.
    observed : array_like, shape ``(n,)`` or broadcasting against ``pred``
        Measured fractions in the same unit.

    Returns
    -------
    numpy.ndarray, shape ``pred.shape[:-1]`` (broadcast)
    """
    pred = np.asarray(pred, dtype=np.float64)
    observed = np.asarray(observed, dtype=np.float64)
    if pred.shape[-1] != observed.shape[-1]:
        raise ValueError(f"pred has {pred.shape[-1]} classes, observed {observed.shape[-1]}")
    return pred[..., -1] - observed[..., -1]


# ----------------------------------------------------------------------------- files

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
