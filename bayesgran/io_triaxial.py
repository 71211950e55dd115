"""Read and validate triaxial and isotropic compression tests stored as CSV files (issue 5).

Triaxial files
--------------
Optional leading ``#`` lines (provenance), a header row, then one row per recorded
point::

    # Dense sand, lab sheet 7
    test,drainage,p0_kPa,e_init,axial_strain,q_kPa,eps_v,u_kPa
    D100,drained,100,0.65,0.000,0.0,0.0000,
    D100,drained,100,0.65,0.010,150.0,0.0020,
    U200,undrained,200,0.66,0.000,0.0,,0.0

Column names are case-insensitive and stripped of whitespace. Accepted columns:

* ``axial_strain`` (fraction) or ``axial_strain_pct`` (percent, divided by 100 on
  reading): required, exactly one; strictly increasing within a test. Values > 1 in
  the fraction column are refused as looking like percent.
* ``q_kPa``: deviator stress, kPa, required.
* ``eps_v`` (fraction) or ``eps_v_pct`` (percent): volumetric strain of drained tests.
* ``u_kPa``: pore pressure of undrained tests, kPa.
* ``p0_kPa``: confining pressure, kPa, > 0, required, one value per test.
* ``drainage``: ``drained`` or ``undrained`` (case-insensitive), required, one value
  per test.
* ``e_init``: initial void ratio in (0, 3), optional, one value per test.
* ``test``: label of the test the row belongs to (several tests per file); the rows
  of one test must be contiguous. Without it the file is one test named after the
  file stem.

Drainage rule: a drained test requires ``eps_v`` on every row and must leave ``u_kPa``
empty; an undrained test requires ``u_kPa`` on every row and must leave ``eps_v``
empty (a file mixing both kinds carries both columns, with the other kind's cells
empty).

Isotropic compression files
---------------------------
Columns ``e`` (void ratio, in (0, 3)), ``p_kPa`` (mean stress, kPa, > 0), the
optional ``e_init`` (void ratio before compression, at p = 0, in (0, 3), one value per
test) and the optional ``test`` label, with the same conventions::

    test,e_init,e,p_kPa
    ICL1,0.80,0.78,50
    ICL1,0.80,0.76,100
    ICL1,0.80,0.71,200

Every test needs at least 3 points. Unknown columns, a quantity named without its
unit (``q``) or in another unit (``q_MPa``), and one quantity given twice in two
units are refused. Every refusal is a :class:`bayesgran.errors.DataError` naming the
file, line, column and rule.
"""

from __future__ import annotations

import math
import os
import re
from dataclasses import dataclass, field
from typing import NoReturn

import numpy as np

from ._csv import comment_block, meta_value, read_lines, records
from .errors import DataError

__all__ = ["IsotropicTest", "MIN_POINTS", "TriaxialTest", "read_isotropic_csv",
           "read_triaxial_csv"]

MIN_POINTS = 3
"""Fewest points a test must hold."""

_NUMBER = re.compile(r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?")

# canonical spelling of every accepted column, by lower-case key
_TRIAXIAL = {"test": "test", "drainage": "drainage", "p0_kpa": "p0_kPa",
             "e_init": "e_init", "axial_strain": "axial_strain",
             "axial_strain_pct": "axial_strain_pct", "q_kpa": "q_kPa", "eps_v": "eps_v",
             "eps_v_pct": "eps_v_pct", "u_kpa": "u_kPa"}
_ISOTROPIC = {"test": "test", "e_init": "e_init", "e": "e", "p_kpa": "p_kPa"}

# quantity stem -> accepted spellings (checked in this order: longest stems first)
_STEMS = (("axial_strain", ("axial_strain", "axial_strain_pct"), "a fraction or percent"),
          ("eps_v", ("eps_v", "eps_v_pct"), "a fraction or percent"),
          ("e_init", ("e_init",), "dimensionless"),
          ("p0", ("p0_kPa",), "kilopascals"),
          ("q", ("q_kPa",), "kilopascals"),
          ("u", ("u_kPa",), "kilopascals"),
          ("p", ("p_kPa",), "kilopascals"),
          ("e", ("e",), "dimensionless"))


@dataclass(frozen=True, eq=False)
class TriaxialTest:
    """One triaxial compression test.

    Parameters
    ----------
    name : str
        The ``test`` label, or the file stem if the file has no ``test`` column.
    drained : bool
        True for a drained test (``eps_v`` recorded), False for undrained (``u_kPa``).
    p0_kPa : float
        Confining pressure, kPa (> 0).
    axial_strain : numpy.ndarray
        Axial strain, fraction (percent files are divided by 100), strictly increasing.
    q_kPa : numpy.ndarray
        Deviator stress, kPa.
    eps_v : numpy.ndarray or None
        Volumetric strain, fraction (drained tests only).
    u_kPa : numpy.ndarray or None
        Pore pressure, kPa (undrained tests only).
    metadata : dict
        ``e_init`` if given, and ``header``: the ``#`` comment lines of the file.
    path : str, optional
        The file read.
    """

    name: str
    drained: bool
    p0_kPa: float
    axial_strain: np.ndarray
    q_kPa: np.ndarray
    eps_v: np.ndarray | None = None
    u_kPa: np.ndarray | None = None
    metadata: dict = field(default_factory=dict)
    path: str | None = None

    def __post_init__(self):
        for name in ("axial_strain", "q_kPa", "eps_v", "u_kPa"):
            _freeze(self, name)
        object.__setattr__(self, "drained", bool(self.drained))
        object.__setattr__(self, "p0_kPa", float(self.p0_kPa))
        object.__setattr__(self, "metadata", dict(self.metadata))

    def __len__(self) -> int:
        return int(self.axial_strain.size)


@dataclass(frozen=True, eq=False)
class IsotropicTest:
    """One isotropic compression test: void ratio against mean stress.

    Parameters
    ----------
    e : numpy.ndarray
        Void ratio, in (0, 3).
    p_kPa : numpy.ndarray
        Mean effective stress, kPa (> 0).
    name : str
        The ``test`` label, or the file stem.
    metadata : dict
        ``e_init`` (void ratio before compression, at p = 0) if given, and ``header``:
        the ``#`` comment lines of the file.
    path : str, optional
        The file read.
    """

    e: np.ndarray
    p_kPa: np.ndarray
    name: str = "isotropic test"
    metadata: dict = field(default_factory=dict)
    path: str | None = None

    def __post_init__(self):
        for name in ("e", "p_kPa"):
            _freeze(self, name)
        object.__setattr__(self, "metadata", dict(self.metadata))

    def __len__(self) -> int:
        return int(self.e.size)


def _freeze(obj, name: str) -> None:
    value = getattr(obj, name)
    if value is not None:
        array = np.array(value, dtype=np.float64)
        array.setflags(write=False)
        object.__setattr__(obj, name, array)


class _File:
    """A parsed CSV: header names by key, data rows, and failure reporting."""

    def __init__(self, path, accepted: dict[str, str], kind: str):
        self.path = os.fspath(path)
        lines = read_lines(self.path)
        self.header, start = comment_block(lines)
        rows = records(self.path, lines[start:], start)
        first = next(rows, None)
        if first is None:
            self.fail("no header row: the file holds only comment lines")
        self.header_line, self.names = first
        self.index = self._parse_header(accepted, kind)
        self.rows = []
        for line, cells in rows:
            if len(cells) != len(self.names):
                self.fail(f"row has {len(cells)} fields but the header has "
                          f"{len(self.names)} columns", line)
            self.rows.append((line, cells))
        if not self.rows:
            self.fail("no data rows after the header", self.header_line)

    def fail(self, rule: str, line: int | None = None,
             column: str | None = None) -> NoReturn:
        raise DataError(rule, path=self.path, line=line, column=column)

    def _parse_header(self, accepted: dict[str, str], kind: str) -> dict[str, int]:
        line, names = self.header_line, self.names
        keys = [name.lower() for name in names]
        for i, key in enumerate(keys):
            if not key:
                self.fail(f"column {i + 1} has no name; name it or remove it", line)
            if keys.index(key) != i:
                self.fail(f"column {names[i]!r} appears twice", line, names[i])
        listing = ", ".join(accepted.values())
        for stem, spellings, unit in _STEMS:
            wanted = [s for s in spellings if s.lower() in accepted]
            if not wanted:
                continue
            present = [i for i, key in enumerate(keys)
                       if key == stem or key.startswith(stem + "_")]
            if stem == "e":  # e_init is its own quantity
                present = [i for i in present if not keys[i].startswith("e_init")]
            if stem == "p":
                present = [i for i in present if not keys[i].startswith("p0")]
            if len(present) > 1:
                self.fail(f"mixed units: columns {' and '.join(names[i] for i in present)} "
                          "give the same quantity twice; keep one", line, names[present[1]])
            for i in present:
                if keys[i] not in {s.lower() for s in wanted}:
                    self.fail(f"column {names[i]!r}: unit missing or not accepted; this "
                              f"reader takes {' or '.join(wanted)} ({unit}); convert the "
                              "values and rename the column", line, names[i])
        for i, key in enumerate(keys):
            if key not in accepted:
                hint = ""
                if kind == "triaxial" and key in _ISOTROPIC:
                    hint = "; e vs p data is an isotropic file: use read_isotropic_csv"
                elif kind == "isotropic" and key in _TRIAXIAL:
                    hint = "; this is a triaxial column: use read_triaxial_csv"
                self.fail(f"unknown column {names[i]!r}; accepted columns: {listing}{hint}",
                          line, names[i])
        return {key: i for i, key in enumerate(keys)}

    def require(self, *alternatives: str) -> str:
        """The key of the first present alternative; fail naming the header otherwise."""
        for key in alternatives:
            if key in self.index:
                return key
        canonical = {**_TRIAXIAL, **_ISOTROPIC}
        wanted = " or ".join(canonical[key] for key in alternatives)
        self.fail(f"missing required column {wanted} (columns found: "
                  f"{', '.join(self.names)})", self.header_line, canonical[alternatives[0]])

    def name_of(self, key: str) -> str:
        return self.names[self.index[key]]

    def cell(self, cells: list[str], key: str) -> str:
        return cells[self.index[key]]

    def number(self, cells, key, line, label) -> float:
        column = self.name_of(key)
        text = self.cell(cells, key)
        if not text:
            self.fail(f"missing {label} (empty cell)", line, column)
        if not _NUMBER.fullmatch(text) or not math.isfinite(float(text)):
            self.fail(f"{label} {text!r} is not a number", line, column)
        return float(text)

    def groups(self, stem: str) -> list[tuple[str, list[tuple[int, list[str]]]]]:
        """Rows by test, in file order; a test's rows must be contiguous."""
        if "test" not in self.index:
            return [(stem, self.rows)]
        column = self.name_of("test")
        groups: dict[str, list] = {}
        previous = None
        for line, cells in self.rows:
            label = self.cell(cells, "test")
            if not label:
                self.fail("missing test label (empty cell)", line, column)
            if label != previous and label in groups:
                self.fail(f"rows of test {label!r} must be contiguous (it already appeared "
                          f"at line {groups[label][0][0]})", line, column)
            groups.setdefault(label, []).append((line, cells))
            previous = label
        return list(groups.items())

    def constant(self, rows, key, label) -> tuple[str, int]:
        """The cell of `key`, which must be the same on every row of one test."""
        column = self.name_of(key)
        first_line, first = rows[0]
        text = self.cell(first, key)
        for line, cells in rows[1:]:
            other = self.cell(cells, key)
            if meta_value(other) != meta_value(text):
                self.fail(f"{label} must be constant within a test: {other!r} here but "
                          f"{text!r} at line {first_line}", line, column)
        return text, first_line

    def enough(self, rows, name: str, key: str) -> None:
        if len(rows) < MIN_POINTS:
            self.fail(f"test {name!r} has {len(rows)} point(s); at least {MIN_POINTS} are "
                      "needed", rows[0][0], self.name_of(key))


def read_triaxial_csv(path: str | os.PathLike) -> list[TriaxialTest]:
    """Read and validate a CSV file of triaxial tests (layout: module docstring).

    Returns
    -------
    list of TriaxialTest
        One per test, in file order; strains as fractions.

    Raises
    ------
    DataError
        If the file breaks a rule; the message names the line, column and rule.
    """
    f = _File(path, _TRIAXIAL, "triaxial")
    strain = f.require("axial_strain", "axial_strain_pct")
    f.require("q_kpa")
    f.require("p0_kpa")
    f.require("drainage")
    volume = next((k for k in ("eps_v", "eps_v_pct") if k in f.index), None)
    has_u = "u_kpa" in f.index
    stem = os.path.splitext(os.path.basename(f.path))[0]
    tests = []
    for name, rows in f.groups(stem):
        drainage, line0 = f.constant(rows, "drainage", "drainage")
        if drainage.lower() not in ("drained", "undrained"):
            shown = repr(drainage) if drainage else "an empty cell"
            f.fail(f"drainage must be drained or undrained (got {shown})", line0,
                   f.name_of("drainage"))
        drained = drainage.lower() == "drained"
        text, line0 = f.constant(rows, "p0_kpa", "confining pressure p0_kPa")
        p0 = f.number(rows[0][1], "p0_kpa", line0, "confining pressure")
        if p0 <= 0:
            f.fail(f"confining pressure must be > 0 (got {text} kPa)", line0,
                   f.name_of("p0_kpa"))
        metadata = {"header": f.header, **_initial_void_ratio(f, rows)}
        if drained and volume is None:
            f.fail("drained test requires volumetric strain: add an eps_v column "
                   "(fraction) or eps_v_pct", rows[0][0], "eps_v")
        if not drained and not has_u:
            f.fail("undrained test requires pore pressure: add a u_kPa column",
                   rows[0][0], "u_kPa")
        a, q, v, u = [], [], [], []
        for line, cells in rows:
            a.append(_strain(f, cells, strain, line, "axial strain"))
            q.append(f.number(cells, "q_kpa", line, "deviator stress"))
            if drained:
                v.append(_strain(f, cells, volume, line, "volumetric strain"))
                if has_u and f.cell(cells, "u_kpa"):
                    f.fail("drained test must not give u_kPa (leave the cell empty); "
                           "rule: drained requires eps_v, undrained requires u_kPa",
                           line, f.name_of("u_kpa"))
            else:
                u.append(f.number(cells, "u_kpa", line, "pore pressure"))
                if volume is not None and f.cell(cells, volume):
                    f.fail("undrained test must not give eps_v (leave the cell empty); "
                           "rule: drained requires eps_v, undrained requires u_kPa",
                           line, f.name_of(volume))
            if len(a) > 1 and a[-1] <= a[-2]:
                f.fail(f"axial strain must increase strictly within a test ({a[-1]:g} "
                       f"after {a[-2]:g})", line, f.name_of(strain))
        f.enough(rows, name, strain)
        tests.append(TriaxialTest(name, drained, p0, np.array(a), np.array(q),
                                  np.array(v) if drained else None,
                                  None if drained else np.array(u), metadata, f.path))
    return tests


def read_isotropic_csv(path: str | os.PathLike) -> list[IsotropicTest]:
    """Read and validate a CSV file of isotropic compression tests (``e``, ``p_kPa``,
    optional ``e_init`` and ``test``).

    Returns
    -------
    list of IsotropicTest
        One per test, in file order.

    Raises
    ------
    DataError
        If the file breaks a rule; the message names the line, column and rule.
    """
    f = _File(path, _ISOTROPIC, "isotropic")
    f.require("e")
    f.require("p_kpa")
    stem = os.path.splitext(os.path.basename(f.path))[0]
    tests = []
    for name, rows in f.groups(stem):
        metadata = {"header": f.header, **_initial_void_ratio(f, rows)}
        e, p = [], []
        for line, cells in rows:
            e.append(f.number(cells, "e", line, "void ratio"))
            _check_void_ratio(f, e[-1], f.cell(cells, "e"), line, "e")
            p.append(f.number(cells, "p_kpa", line, "mean stress"))
            if p[-1] <= 0:
                f.fail(f"mean stress must be > 0 (got {f.cell(cells, 'p_kpa')} kPa)", line,
                       f.name_of("p_kpa"))
        f.enough(rows, name, "p_kpa")
        tests.append(IsotropicTest(np.array(e), np.array(p), name, metadata, f.path))
    return tests


def _strain(f: _File, cells, key: str, line: int, label: str) -> float:
    value = f.number(cells, key, line, label)
    if key.endswith("_pct"):
        return value / 100.0
    if abs(value) > 1:
        f.fail(f"{label} {f.cell(cells, key)} > 1 looks like percent; name the column "
               f"{f.name_of(key)}_pct or give a fraction", line, f.name_of(key))
    return value


def _initial_void_ratio(f: _File, rows) -> dict:
    """``{"e_init": value}`` of one test if the file gives it (constant, in (0, 3))."""
    if "e_init" not in f.index:
        return {}
    text, line0 = f.constant(rows, "e_init", "initial void ratio e_init")
    if not text:
        return {}
    e0 = f.number(rows[0][1], "e_init", line0, "initial void ratio")
    _check_void_ratio(f, e0, text, line0, "e_init")
    return {"e_init": e0}


def _check_void_ratio(f: _File, value: float, text: str, line: int, key: str) -> None:
    if not 0 < value < 3:
        f.fail(f"void ratio must lie in (0, 3) (got {text})", line, f.name_of(key))
