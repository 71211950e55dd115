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
Matrices (:func:`bayesgran.io.matrix.read_breakage_matrices`): optional leading ``#`` lines (the first
cell of the line starts with ``#``, quoted or not), a header
``matrix,parent_class,<class 1>,...,<class n>`` with the class labels fine -> coarse,
then for each matrix its n rows in class order, entries as fractions::

    matrix,parent_class,lt1mm,1-2mm
    Tm1,lt1mm,1,0
    Tm1,1-2mm,0.251,0.749

Mixtures (:func:`bayesgran.io.matrix.read_mixtures`): header ``test,kind,matrix,<class 1>,...``, mass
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

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from ..errors import DataError

__all__ = ["ROW_SUM_TOL", "PERCENT_SUM_TOL", "BreakageMatrix", "breakage_matrix",
           "coarse_class_bias", "mean_matrix", "predict"]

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
