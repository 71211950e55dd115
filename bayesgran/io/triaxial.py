"""Read and validate triaxial and isotropic compression tests stored as CSV files (issues 5, 13).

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
* ``eps_v`` (fraction) or ``eps_v_pct`` (percent): volumetric strain of drained tests,
  compression positive (dilation negative).
* ``u_kPa``: pore pressure of undrained tests, kPa.
* ``p0_kPa``: confining pressure, kPa, > 0, required, one value per test (a drained
  test's radial effective stress column, e.g. the lab's ``sigrad' [kPa]``, must then
  be constant within the test).
* ``drainage``: ``drained`` or ``undrained`` (case-insensitive), required, one value
  per test.
* ``e_init``: void ratio before isotropic compression (p = 0), in (0, 3), optional,
  one value per test; or ``e_shear``: void ratio at the start of shear (after
  consolidation), in (0, 3). At most one of the two per test; stored in
  ``TriaxialTest.metadata``.
* ``test``: label of the test the row belongs to (several tests per file); the rows
  of one test must be contiguous. Without it the file is one test named after the
  file stem.

The per-test values (``test``, ``drainage``, ``p0_kPa``, ``e_init``, ``e_shear``) may
also come from a metadata line above the header or from ``constants``; the lab's own
column names are mapped with ``columns`` and real-file imperfections are handled by an
opt-in ``cleaning`` policy (``merge_repeated``, ``backward_tolerance`` in the strain
column's unit, ``skip_blank_rows``): see :mod:`bayesgran.io._table` for these reader
keywords and the TOML table they mirror.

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

Of the cleaning rules only ``skip_blank_rows`` applies. Every test needs at least 3
points. Unknown columns, a quantity named without its unit (``q``) or in another unit
(``q_MPa``), and one quantity given twice in two units are refused. A file's problems
are all reported in one :class:`bayesgran.errors.DataError` naming the file, line,
column and rule of each.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from ._table import CleaningPolicy, CleaningRecord, Row, Schema, Table, freeze

__all__ = ["IsotropicTest", "LIMITS", "MIN_POINTS", "TriaxialTest", "limits_of",
           "read_isotropic_csv", "read_triaxial_csv"]

MIN_POINTS = 3
"""Fewest points a test must hold."""

_TRIAXIAL_COLUMNS = ("test", "drainage", "p0_kPa", "e_init", "e_shear", "axial_strain",
                     "axial_strain_pct", "q_kPa", "eps_v", "eps_v_pct", "u_kPa")
_ISOTROPIC_COLUMNS = ("test", "e_init", "e", "p_kPa")

# quantity stem -> accepted spellings (a key belongs to the longest stem it spells)
STEMS = (("axial_strain", ("axial_strain", "axial_strain_pct"), "a fraction or percent"),
         ("eps_v", ("eps_v", "eps_v_pct"), "a fraction or percent"),
         ("e_init", ("e_init",), "dimensionless"),
         ("e_shear", ("e_shear",), "dimensionless"),
         ("p0", ("p0_kPa",), "kilopascals"),
         ("q", ("q_kPa",), "kilopascals"),
         ("u", ("u_kPa",), "kilopascals"),
         ("p", ("p_kPa",), "kilopascals"),
         ("e", ("e",), "dimensionless"))


STRESS_LIMIT_KPA = 1e6
"""Largest stress (|q|, |u|, p0, p, sigma_v) read without a widened range, kPa: 1 GPa, well
above any soil or rockfill test (the thesis' rockfill programme reaches 69 MPa)."""
LIMITS = {"p0_kpa": (0.0, STRESS_LIMIT_KPA), "q_kpa": (-STRESS_LIMIT_KPA, STRESS_LIMIT_KPA),
          "u_kpa": (-STRESS_LIMIT_KPA, STRESS_LIMIT_KPA), "p_kpa": (0.0, STRESS_LIMIT_KPA),
          "sigma_v_kpa": (0.0, STRESS_LIMIT_KPA),
          "axial_strain_pct": (-100.0, 100.0), "eps_v_pct": (-100.0, 100.0)}
"""Plausible ranges of the stress and percent-strain columns of the triaxial, isotropic
and oedometer readers, in their own units (:class:`bayesgran.io._table.Schema`). Void
ratios have their rule, (0, 3), and a strain above 1 in a fraction column is refused
as a percentage."""


def limits_of(columns) -> dict[str, tuple[float, float]]:
    """The entries of :data:`LIMITS` for a schema's columns."""
    return {key: LIMITS[key] for key in columns if key in LIMITS}


def _canonical(names) -> dict[str, str]:
    return {name.lower(): name for name in names}


def _hint(kind: str):
    other = _canonical(_ISOTROPIC_COLUMNS if kind == "triaxial" else _TRIAXIAL_COLUMNS)
    text = ("; e vs p data is an isotropic file: use read_isotropic_csv" if kind == "triaxial"
            else "; this is a triaxial column: use read_triaxial_csv")
    return lambda key: text if key in other else ""


_TRIAXIAL = Schema(_canonical(_TRIAXIAL_COLUMNS),
                   frozenset({"test", "drainage", "p0_kpa", "e_init", "e_shear"}), STEMS,
                   _hint("triaxial"), block="triaxial",
                   limits=limits_of(_canonical(_TRIAXIAL_COLUMNS)))
_ISOTROPIC = Schema(_canonical(_ISOTROPIC_COLUMNS), frozenset({"test", "e_init"}), STEMS,
                    _hint("isotropic"), block="isotropic",
                    limits=limits_of(_canonical(_ISOTROPIC_COLUMNS)))


@dataclass(frozen=True, eq=False)
class TriaxialTest:
    """One triaxial compression test.

    Parameters
    ----------
    name : str
        The ``test`` label, or (no ``test`` column) the sheet name of a workbook read by
        sheet name, else the file stem.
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
        ``e_init`` (void ratio at p = 0) or ``e_shear`` (void ratio at the start of
        shear, after consolidation) if given, the file's unmapped metadata lines by
        label, and ``header``: the ``#`` comment lines of the file.
    path : str, optional
        The file read.
    cleaning : tuple of CleaningRecord
        The rows of this test that the cleaning policy dropped or merged.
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
    cleaning: tuple[CleaningRecord, ...] = ()

    def __post_init__(self):
        freeze(self, "axial_strain", "q_kPa", "eps_v", "u_kPa")
        object.__setattr__(self, "drained", bool(self.drained))
        object.__setattr__(self, "p0_kPa", float(self.p0_kPa))
        object.__setattr__(self, "metadata", dict(self.metadata))
        object.__setattr__(self, "cleaning", tuple(self.cleaning))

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
        The ``test`` label, or the sheet name or file stem (as for triaxial tests).
    metadata : dict
        ``e_init`` (void ratio before compression, at p = 0) if given, the file's
        unmapped metadata lines, and ``header``: the ``#`` comment lines of the file.
    path : str, optional
        The file read.
    cleaning : tuple of CleaningRecord
        The rows of this test that the cleaning policy dropped.
    """

    e: np.ndarray
    p_kPa: np.ndarray
    name: str = "isotropic test"
    metadata: dict = field(default_factory=dict)
    path: str | None = None
    cleaning: tuple[CleaningRecord, ...] = ()

    def __post_init__(self):
        freeze(self, "e", "p_kPa")
        object.__setattr__(self, "metadata", dict(self.metadata))
        object.__setattr__(self, "cleaning", tuple(self.cleaning))

    def __len__(self) -> int:
        return int(self.e.size)


def read_triaxial_csv(path: str | os.PathLike, columns: Mapping[str, str] | None = None,
                      metadata: Mapping[str, str] | None = None,
                      constants: Mapping[str, str | float] | None = None,
                      cleaning: CleaningPolicy | Mapping | None = None,
                      header_line: int | None = None,
                      sheet: str | int | None = None,
                      limits: Mapping[str, object] | None = None) -> list[TriaxialTest]:
    """Read and validate a CSV file of triaxial tests (layout: module docstring).

    Parameters
    ----------
    path : str or os.PathLike
        The file.
    columns, metadata, constants, cleaning, header_line, sheet, limits : optional
        The lab's layout, the opt-in cleaning and widened plausible ranges
        (:mod:`bayesgran.io._table`, :data:`LIMITS`; ``sheet`` for a workbook); by default
        the canonical layout, nothing cleaned.

    Returns
    -------
    list of TriaxialTest
        One per test, in file order; strains as fractions.

    Raises
    ------
    DataError
        Listing every problem of the file (line, column, rule, in the file's units).
    """
    t = Table(path, _TRIAXIAL, columns=columns, metadata=metadata, constants=constants,
              cleaning=cleaning, header_line=header_line, sheet=sheet, limits=limits)
    if t.policy.split_unloading:
        t.add("cleaning split_unloading applies to oedometer files only")
    strain = t.require("axial_strain", "axial_strain_pct")
    for key in ("q_kpa", "p0_kpa", "drainage"):
        t.require(key)
    t.check()
    groups = t.groups()
    t.check()  # a test split over the file: its points would not be one test
    tests = [_triaxial_test(t, name, rows, strain) for name, rows in groups]
    t.check()
    return tests


def _triaxial_test(t: Table, name: str, rows: list[Row], strain: str) -> TriaxialTest | None:
    """One test from its rows; None (and problems collected) if it breaks a rule."""
    before, first_record = len(t.problems), len(t.cleaning)
    drainage, line0 = t.constant(rows, "drainage", "drainage")
    if drainage.lower() not in ("drained", "undrained"):
        shown = repr(drainage) if drainage else "an empty cell"
        t.add(f"drainage must be drained or undrained (got {shown})", line0,
              t.label("drainage"))
    drained = drainage.lower() != "undrained"
    text, line0 = t.constant(rows, "p0_kpa", "confining pressure p0_kPa")
    p0 = t.number(rows[0], "p0_kpa", "confining pressure")
    if p0 <= 0:
        t.add(f"confining pressure must be > 0 (got {text} kPa)", line0, t.label("p0_kpa"))
    metadata = {"header": t.header, **t.info, **_void_ratios(t, rows)}
    volume = next((k for k in ("eps_v", "eps_v_pct") if t.has(k)), None)
    other = "u_kpa" if drained else volume
    channel = volume if drained else ("u_kpa" if t.has("u_kpa") else None)
    if channel is None:
        t.add("drained test requires volumetric strain: add an eps_v column (fraction) or "
              "eps_v_pct" if drained else
              "undrained test requires pore pressure: add a u_kPa column", rows[0].line,
              "eps_v" if drained else "u_kPa")
        return None
    lines, values = [], []
    for row in t.drop_gaps(rows, [strain, "q_kpa", channel]):
        point = (_strain(t, row, strain, "axial strain"),
                 t.number(row, "q_kpa", "deviator stress", True),
                 _strain(t, row, channel, "volumetric strain") if drained
                 else t.number(row, "u_kpa", "pore pressure", True))
        if other is not None and t.has(other) and row.cells[other]:
            kind = ("drained test must not give u_kPa" if drained
                    else "undrained test must not give eps_v")
            t.fail_at(f"{kind} (leave the cell empty); rule: drained requires eps_v, "
                      "undrained requires u_kPa", other, row.line)
        if not np.isnan(point).any():
            lines.append(row.line)
            values.append(point)
    scale = 100.0 if strain.endswith("_pct") else 1.0
    groups = t.increasing(lines, [v[0] * scale for v in values], strain, "axial strain")
    if len(t.problems) > before:
        return None
    _enough(t, groups, name, rows[0].line, strain)
    a, q, c = np.array([np.mean([values[i] for i in g], axis=0) for g in groups]).T
    return TriaxialTest(name, drained, p0, a, q, c if drained else None,
                        None if drained else c, metadata, t.path,
                        tuple(t.cleaning[first_record:]))


def read_isotropic_csv(path: str | os.PathLike, columns: Mapping[str, str] | None = None,
                       metadata: Mapping[str, str] | None = None,
                       constants: Mapping[str, str | float] | None = None,
                       cleaning: CleaningPolicy | Mapping | None = None,
                       header_line: int | None = None,
                       sheet: str | int | None = None,
                       limits: Mapping[str, object] | None = None) -> list[IsotropicTest]:
    """Read and validate a CSV file of isotropic compression tests (``e``, ``p_kPa``,
    optional ``e_init`` and ``test``; keywords as :func:`read_triaxial_csv`).

    Returns
    -------
    list of IsotropicTest
        One per test, in file order.

    Raises
    ------
    DataError
        Listing every problem of the file (line, column, rule).
    """
    t = Table(path, _ISOTROPIC, columns=columns, metadata=metadata, constants=constants,
              cleaning=cleaning, header_line=header_line, sheet=sheet, limits=limits)
    if t.policy != CleaningPolicy(skip_blank_rows=t.policy.skip_blank_rows):
        t.add("of the cleaning rules only skip_blank_rows applies to isotropic files")
    t.require("e")
    t.require("p_kpa")
    t.check()
    groups = t.groups()
    t.check()
    tests = []
    for name, rows in groups:
        before, first_record = len(t.problems), len(t.cleaning)
        metadata = {"header": t.header, **t.info, **_void_ratios(t, rows)}
        e, p = [], []
        for row in t.drop_gaps(rows, ["e", "p_kpa"]):
            e.append(t.number(row, "e", "void ratio", True))
            _check_void_ratio(t, e[-1], row.cells["e"], row.line, "e")
            p.append(t.number(row, "p_kpa", "mean stress", True))
            if p[-1] <= 0:
                t.fail_at(f"mean stress must be > 0 (got {row.cells['p_kpa']} kPa)", "p_kpa",
                          row.line)
        if len(t.problems) == before:
            _enough(t, e, name, rows[0].line, "p_kpa")
            tests.append(IsotropicTest(np.array(e), np.array(p), name, metadata, t.path,
                                       tuple(t.cleaning[first_record:])))
    t.check()
    return tests


def _enough(t: Table, points, name: str, line: int, key: str) -> None:
    if len(points) < MIN_POINTS:
        t.add(f"test {name!r} has {len(points)} point(s); at least {MIN_POINTS} are needed",
              line, t.label(key))


def _strain(t: Table, row: Row, key: str, label: str) -> float:
    """A strain as a fraction (percent columns divided by 100); NaN if refused."""
    value = t.number(row, key, label, True)
    if key.endswith("_pct"):
        return value / 100.0
    if abs(value) > 1:
        t.fail_at(f"{label} {row.cells[key]} > 1 looks like percent; name the column "
                  f"{t.label(key)}_pct or give a fraction", key, row.line)
        return np.nan
    return value


def _void_ratios(t: Table, rows: list[Row]) -> dict:
    """``{"e_init": e}`` or ``{"e_shear": e}`` of one test, if given (constant, in (0, 3),
    not both)."""
    found = {}
    for key, label in (("e_init", "initial void ratio"),
                       ("e_shear", "void ratio at the start of shear")):
        if not t.has(key):
            continue
        text, line0 = t.constant(rows, key, f"{label} {key}")
        if text:
            found[key] = t.number(rows[0], key, label)
            _check_void_ratio(t, found[key], text, rows[0].line, key)
    if len(found) == 2:
        t.add("give e_init (void ratio at p = 0) or e_shear (void ratio at the start of "
              "shear), not both", t.line_of("e_shear", rows[0].line), t.label("e_shear"))
    return found


def _check_void_ratio(t: Table, value: float, text: str, line: int, key: str) -> None:
    if not np.isnan(value) and not 0 < value < 3:
        t.fail_at(f"void ratio must lie in (0, 3) (got {text})", key, line)
