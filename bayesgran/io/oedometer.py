"""Read and validate oedometer (1D, K0) compression tests stored as CSV files (issue 13).

Layout
------
Optional leading ``#`` lines, optional ``label,value`` metadata lines, a header row,
then one row per reading::

    test,e0,sigma_v_kPa,axial_strain
    OED1,0.996,8,0.0
    OED1,0.996,20,0.0124
    OED1,0.996,40,0.0236

Canonical columns (case-insensitive; the lab's own names are mapped with ``columns``,
see :mod:`bayesgran.io._table`):

* ``sigma_v_kPa``: vertical effective stress, kPa, > 0, required; strictly increasing
  along the loading branch.
* ``axial_strain`` (fraction, dh/h0, compression positive) or ``axial_strain_pct``
  (percent), required, exactly one.
* ``e0``: void ratio at zero axial strain (the specimen height h0 that dh/h0 refers
  to; the first loading reading when its strain is 0, as in most lab sheets), in
  (0, 3), required, one value per test (a column, a metadata line mapped to ``e0`` or
  a constant). A first reading with a seating strain has ``e = e0 - (1 + e0) eps``.
* ``test``: label of the test a row belongs to; without it the file is one test named
  after the file stem.

The rows after the (last) maximum of ``sigma_v_kPa`` are the unloading branch: refused
unless the cleaning policy sets ``split_unloading``, which keeps them apart
(``OedometerTest.unloading_*``; they must decrease strictly). ``merge_repeated``,
``backward_tolerance`` (kPa) and ``skip_blank_rows`` act on the loading branch as in
:mod:`bayesgran.io.triaxial`. The void ratio follows from 1D compression,
``dh/h0 = -de / (1 + e0)``: ``e = e0 - (1 + e0) * axial_strain``.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from ._table import CleaningPolicy, CleaningRecord, Row, Schema, Table, freeze, line_span
from .triaxial import MIN_POINTS, STEMS, limits_of

__all__ = ["OedometerTest", "oedometer_void_ratio", "read_oedometer_csv"]

_COLUMNS = ("test", "e0", "sigma_v_kPa", "axial_strain", "axial_strain_pct")
_SCHEMA = Schema({name.lower(): name for name in _COLUMNS}, frozenset({"test", "e0"}),
                 (*STEMS, ("e0", ("e0",), "dimensionless"),
                  ("sigma_v", ("sigma_v_kPa",), "kilopascals")), block="oedometer",
                 limits=limits_of(name.lower() for name in _COLUMNS))


def oedometer_void_ratio(e0, axial_strain):
    """Void ratio in 1D compression, ``e0 - (1 + e0) * axial_strain`` (dh/h0 =
    -de/(1 + e0)); `axial_strain` a fraction, compression positive."""
    return e0 - (1.0 + e0) * axial_strain


@dataclass(frozen=True, eq=False)
class OedometerTest:
    """One oedometer (1D, K0) compression test.

    Parameters
    ----------
    name : str
        The ``test`` label, or the sheet name or file stem (as for triaxial tests).
    sigma_v_kPa : numpy.ndarray
        Vertical effective stress of the loading branch, kPa, strictly increasing.
    axial_strain : numpy.ndarray
        Axial strain dh/h0 of the loading branch, fraction, compression positive.
    e0 : float
        Void ratio at zero axial strain (height h0).
    unloading_sigma_v_kPa, unloading_axial_strain : numpy.ndarray
        The branch after the maximum stress (empty unless ``split_unloading``).
    metadata : dict
        The file's unmapped metadata lines by label, and ``header`` (``#`` lines).
    path : str, optional
        The file read.
    cleaning : tuple of CleaningRecord
        The rows dropped, merged or split off.
    """

    name: str
    sigma_v_kPa: np.ndarray
    axial_strain: np.ndarray
    e0: float
    unloading_sigma_v_kPa: np.ndarray = field(default_factory=lambda: np.zeros(0))
    unloading_axial_strain: np.ndarray = field(default_factory=lambda: np.zeros(0))
    metadata: dict = field(default_factory=dict)
    path: str | None = None
    cleaning: tuple[CleaningRecord, ...] = ()

    def __post_init__(self):
        freeze(self, "sigma_v_kPa", "axial_strain", "unloading_sigma_v_kPa",
               "unloading_axial_strain")
        object.__setattr__(self, "e0", float(self.e0))
        object.__setattr__(self, "metadata", dict(self.metadata))
        object.__setattr__(self, "cleaning", tuple(self.cleaning))

    def __len__(self) -> int:
        return int(self.sigma_v_kPa.size)

    @property
    def e(self) -> np.ndarray:
        """Void ratio along the loading branch."""
        return oedometer_void_ratio(self.e0, self.axial_strain)

    @property
    def unloading_e(self) -> np.ndarray:
        """Void ratio along the unloading branch."""
        return oedometer_void_ratio(self.e0, self.unloading_axial_strain)


def read_oedometer_csv(path: str | os.PathLike, columns: Mapping[str, str] | None = None,
                       metadata: Mapping[str, str] | None = None,
                       constants: Mapping[str, str | float] | None = None,
                       cleaning: CleaningPolicy | Mapping | None = None,
                       header_line: int | None = None,
                       sheet: str | int | None = None,
                       limits: Mapping[str, object] | None = None) -> list[OedometerTest]:
    """Read and validate a CSV file of oedometer tests (layout: module docstring).

    Parameters
    ----------
    path : str or os.PathLike
        The file.
    columns, metadata, constants, cleaning, header_line, sheet, limits : optional
        The lab's layout, the opt-in cleaning and widened plausible ranges
        (:mod:`bayesgran.io._table`, :data:`bayesgran.io.triaxial.LIMITS`; ``sheet`` for a
        workbook).

    Returns
    -------
    list of OedometerTest
        One per test, in file order; strains as fractions.

    Raises
    ------
    DataError
        Listing every problem of the file (line, column, rule, in the file's units).
    """
    t = Table(path, _SCHEMA, columns=columns, metadata=metadata, constants=constants,
              cleaning=cleaning, header_line=header_line, sheet=sheet, limits=limits)
    strain = t.require("axial_strain", "axial_strain_pct")
    t.require("sigma_v_kpa")
    if not t.has("e0"):
        t.add("missing e0 (void ratio at zero axial strain, height h0): give an e0 column, "
              "a metadata line mapped to e0, or constants e0", t.header_line, "e0")
    t.check()
    groups = t.groups()
    t.check()
    tests = [_oedometer_test(t, name, rows, strain) for name, rows in groups]
    t.check()
    return tests


def _oedometer_test(t: Table, name: str, rows: list[Row], strain: str) -> OedometerTest | None:
    before, first_record = len(t.problems), len(t.cleaning)
    text, line0 = t.constant(rows, "e0", "initial void ratio e0")
    e0 = t.number(rows[0], "e0", "initial void ratio")
    if not np.isnan(e0) and not 0 < e0 < 3:
        t.add(f"void ratio must lie in (0, 3) (got {text})", line0, t.label("e0"))
    lines, sigma, eps = [], [], []
    for row in t.drop_gaps(rows, ["sigma_v_kpa", strain]):
        s = t.number(row, "sigma_v_kpa", "vertical stress", True)
        if s <= 0:
            t.fail_at(f"vertical stress must be > 0 (got {row.cells['sigma_v_kpa']} kPa)",
                      "sigma_v_kpa", row.line)
        a = t.number(row, strain, "axial strain", True)
        if not strain.endswith("_pct") and abs(a) > 1:
            t.fail_at(f"axial strain {row.cells[strain]} > 1 looks like percent; name the "
                      f"column {t.label(strain)}_pct or give a fraction", strain, row.line)
        elif s > 0 and not np.isnan(a):
            lines.append(row.line)
            sigma.append(s)
            eps.append(a / 100.0 if strain.endswith("_pct") else a)
    peak = _last_peak(sigma)
    unloading = _unloading(t, lines[peak + 1:], sigma[peak:], eps[peak + 1:])
    groups = t.increasing(lines[:peak + 1], sigma[:peak + 1], "sigma_v_kpa",
                          "vertical stress")
    if len(t.problems) > before:
        return None
    if len(groups) < MIN_POINTS:
        t.add(f"test {name!r} has {len(groups)} loading point(s); at least {MIN_POINTS} "
              "are needed", rows[0].line, t.label("sigma_v_kpa"))
        return None
    s, a = np.array([[np.mean([sigma[i] for i in g]), np.mean([eps[i] for i in g])]
                     for g in groups]).T
    return OedometerTest(name, s, a, e0, *unloading, {"header": t.header, **t.info},
                         t.path, tuple(t.cleaning[first_record:]))


def _last_peak(sigma: list[float]) -> int:
    """Index of the last reading at the maximum stress (-1 if there is none)."""
    if not sigma:
        return -1
    top = max(sigma)
    return max(i for i, s in enumerate(sigma) if s == top)


def _unloading(t: Table, lines: list[int], sigma: list[float], eps: list[float]):
    """The unloading branch (`sigma` starts with the peak): split off with
    ``split_unloading`` (recorded, must decrease strictly), else one problem."""
    if not lines:
        return np.zeros(0), np.zeros(0)
    column, at = t.label("sigma_v_kpa"), line_span(lines)
    if not t.policy.split_unloading:
        t.add(f"vertical stress decreases after its maximum {sigma[0]:g} kPa: {at} "
              f"({len(lines)} rows) are an unloading branch; set cleaning split_unloading "
              "= true to keep them apart from the loading branch", lines[0], column)
        return np.zeros(0), np.zeros(0)
    for line, previous, s in zip(lines, sigma, sigma[1:]):
        if s >= previous:
            t.add(f"the unloading branch must decrease strictly ({s:g} kPa after "
                  f"{previous:g} kPa); reloading is not supported", line, column)
    t.record(lines[0], "split_unloading", "split",
             f"vertical stress {', '.join(f'{s:g}' for s in sigma[1:])} kPa after the "
             f"maximum {sigma[0]:g} kPa ({at}, {len(lines)} rows): kept apart as the "
             "unloading branch")
    return np.array(sigma[1:]), np.array(eps)
