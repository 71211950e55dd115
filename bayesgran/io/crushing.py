"""Read, validate and write single-particle crushing tests stored as CSV files.

File format
-----------
Optional leading ``#`` lines (provenance, kept in :attr:`CrushingTests.header`),
then a header row, then one row per particle crushed between two platens::

    # Silica sand, 1.4-1.7 mm, lab sheet 3; machine limit 48 N
    sample,size_mm,force_N,broken,material
    p01,1.52,38.1,true,silica sand
    p02,1.61,48.0,false,silica sand

Column names are case-insensitive and stripped of whitespace.

* ``size_mm`` (required): particle size, i.e. the platen gap at first contact, mm, > 0.
* ``force_N`` (required): peak force, N, > 0. For an unbroken particle, the largest
  force applied (the particle is right-censored there).
* ``broken`` (required): ``true/false``, ``yes/no`` or ``1/0`` (case-insensitive);
  nothing else is read as a flag.
* ``sample`` (optional): a label per particle (free text, non-empty).
* ``coordination`` (optional): number of contacts C of the crushed particle (> 1),
  for the strengthening factor h(C) of :mod:`bayesgran.strength.weibull`.
* any other column (``material``, ``source``, ...) is metadata of the whole file and
  must hold the same value on every row: one file is one population of particles,
  which the Weibull calibration pools.

The Jaeger stress ``F / d^2`` (N/mm^2 = MPa, T2.13) is computed on reading.
At least 3 particles must have broken.

Every broken rule is reported, naming the file, line, column (as the file spells it)
and value in the file's own units; all the problems of a file are raised together as
one :class:`bayesgran.errors.DataProblems` (a :class:`~bayesgran.errors.DataError`).
A missing required column stops the reading (the rows cannot be read without it);
every cell is then checked on its own, and every row against the first for the
file-wide columns. The count of broken particles is checked only when every
censoring flag is readable (an unreadable flag may be a broken particle).
"""

from __future__ import annotations

import csv
import os
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from ._csv import finite_vector, format_value, meta_value
from .atomic import atomic_open
from ._table import ProblemLog, Row, Schema, Table, shown_names
from ..errors import DataError
from ..strength.weibull import jaeger_stress

__all__ = ["CrushingTests", "LIMITS", "MIN_BROKEN", "crushing_tests", "read_crushing_csv",
           "write_crushing_csv"]

MIN_BROKEN = 3
"""Fewest broken particles a data set must hold (two points make any line)."""

_REQUIRED = ("size_mm", "force_n", "broken")
_RESERVED = frozenset({*_REQUIRED, "sample", "coordination"})
LIMITS = {"size_mm": (0.01, 1000.0), "force_n": (0.0, 1e7), "jaeger_stress_mpa": (0.01, 1e4)}
"""Plausible ranges (mm, N, MPa): particles of 10 um to 1 m; forces to 10 MN;
and the Jaeger stress ``F / d^2`` of a broken particle from 10 kPa (pumice, chalk) to
10 GPa (above any mineral's strength; quartz sand grains break at ~10-300 MPa). The
stress range catches sizes written in another unit (micrometres under ``size_mm``
give stresses 10^6 times too small)."""


def _range_hint(key: str, above: bool) -> str:
    if key == "size_mm" and above:
        return " (sizes in micrometres? the size_mm column holds millimetres)"
    if key == "jaeger_stress_mpa":
        return (" (from force_N / size_mm^2: sizes in micrometres, or forces in kN?)"
                if not above else " (from force_N / size_mm^2: sizes in centimetres or "
                "metres, or forces in mN?)")
    return ""


_SCHEMA = Schema({"size_mm": "size_mm", "force_n": "force_N", "broken": "broken",
                  "sample": "sample", "coordination": "coordination"},
                 stems=(("size", ("size_mm",), "millimetres"),
                        ("force", ("force_N",), "newtons")), others=True,
                 block="crushing", limits=LIMITS,
                 derived={"jaeger_stress_mpa": "jaeger_stress_MPa"}, range_hint=_range_hint)
_TRUE, _FALSE = frozenset({"true", "yes", "1"}), frozenset({"false", "no", "0"})
_CANONICAL = {"size_mm": "size_mm", "force_n": "force_N", "broken": "broken"}


@dataclass(frozen=True, eq=False)
class CrushingTests:
    """Single-particle crushing tests of one population of particles.

    Build validated data with :func:`crushing_tests` or :func:`read_crushing_csv`;
    the constructor only converts the arrays (read-only) and computes the stress.

    Parameters
    ----------
    size_mm : numpy.ndarray
        Particle size (platen gap), mm.
    force_N : numpy.ndarray
        Peak force (broken) or largest force applied (unbroken), N.
    broken : numpy.ndarray of bool
        True if the particle failed at ``force_N``.
    coordination : numpy.ndarray, optional
        Number of contacts C (> 1) per particle; None if not recorded.
    sample : tuple of str
        Particle labels (empty tuple: none recorded).
    metadata : dict
        File-wide columns (numbers as float, else str).
    path : str, optional
        The file read (None for arrays or simulations).
    header : tuple of str
        The ``#`` comment lines of the file, without the ``# ``.

    Attributes
    ----------
    stress_MPa : numpy.ndarray
        Jaeger tensile stress ``force_N / size_mm^2``, MPa (failure stress if broken,
        censoring stress if not).
    """

    size_mm: np.ndarray
    force_N: np.ndarray
    broken: np.ndarray
    coordination: np.ndarray | None = None
    sample: tuple[str, ...] = ()
    metadata: dict = field(default_factory=dict)
    path: str | None = None
    header: tuple[str, ...] = ()
    stress_MPa: np.ndarray = field(init=False, repr=False)

    def __post_init__(self):
        arrays = {"size_mm": np.float64, "force_N": np.float64, "broken": np.bool_}
        if self.coordination is not None:
            arrays["coordination"] = np.float64
        for name, dtype in arrays.items():
            array = np.array(getattr(self, name), dtype=dtype)
            array.setflags(write=False)
            object.__setattr__(self, name, array)
        stress = jaeger_stress(self.force_N, self.size_mm)
        stress.setflags(write=False)
        object.__setattr__(self, "stress_MPa", stress)
        object.__setattr__(self, "sample", tuple(self.sample))
        object.__setattr__(self, "metadata", dict(self.metadata))
        object.__setattr__(self, "header", tuple(self.header))

    def __len__(self) -> int:
        return int(self.size_mm.size)

    @property
    def n_broken(self) -> int:
        """Number of particles that broke."""
        return int(self.broken.sum())

    @property
    def n_censored(self) -> int:
        """Number of particles that survived the largest force applied."""
        return len(self) - self.n_broken

    @property
    def name(self) -> str:
        """File stem, the ``material`` metadata, or ``"crushing tests"``."""
        if self.path:
            return os.path.splitext(os.path.basename(self.path))[0]
        return str(self.metadata.get("material", "crushing tests"))


def read_crushing_csv(path: str | os.PathLike, **layout) -> CrushingTests:
    """Read and validate a CSV file of single-particle crushing tests.

    Parameters
    ----------
    path : str or os.PathLike
        CSV file in the layout of the module docstring.
    **layout
        The lab's layout, as a scene's ``[data.format.crushing]`` gives it:
        ``header_line``, ``columns``, ``metadata``, ``constants``, ``sheet``, ``limits``
        (widened plausible ranges, :data:`LIMITS`) (:mod:`bayesgran.io._table`).

    Returns
    -------
    CrushingTests
        Particles in file order, with the Jaeger stress in MPa.

    Raises
    ------
    DataProblems
        If the file breaks a rule: every problem (module docstring), each naming the
        line, column and rule; a :class:`~bayesgran.errors.DataError`.
    """
    if "cleaning" in layout:
        raise DataError("crushing files take no cleaning policy: one row is one particle; "
                        "drop 'cleaning' from [data.format.crushing]", path)
    table = Table(path, _SCHEMA, **layout)
    missing = [_CANONICAL[key] for key in _REQUIRED if not table.has(key)]
    if missing:
        table.log.fail(f"missing required column(s) {', '.join(missing)} (columns found: "
                       f"{shown_names(table.names)})", table.header_line)
    meta = table.others()
    sizes, forces, flags, contacts, labels, meta_rows = [], [], [], [], [], []
    for row in table.rows:
        sizes.append(_positive(table, row, "size_mm", "particle size", "mm"))
        forces.append(_positive(table, row, "force_n", "force", "N"))
        flags.append(_flag(table, row))
        if flags[-1] and sizes[-1] > 0 and forces[-1] > 0:
            stress = float(jaeger_stress(forces[-1], sizes[-1]))
            table.plausible(stress, "jaeger_stress_mpa", f"{stress:.3g}", row.line,
                            "Jaeger stress")
        if table.has("coordination"):
            contacts.append(_contacts(table, row))
        if table.has("sample"):
            if not row.cells["sample"]:
                table.fail_at("missing sample label (empty cell)", "sample", row.line)
            labels.append(row.cells["sample"])
        meta_rows.append((row.line, {table.label(key): row.cells[key] for key in meta}))
    if None not in flags:
        _check_broken_count(table.log, np.array(flags, bool), table.header_line,
                            table.label("broken"))
    metadata = _file_metadata(table.log, meta_rows)
    table.check()
    return CrushingTests(np.array(sizes), np.array(forces), np.array(flags, bool),
                         np.array(contacts) if table.has("coordination") else None,
                         tuple(labels), metadata, table.path, table.header)


def crushing_tests(size_mm, force_N, broken, coordination=None, sample: Sequence[str] = (),
                   metadata: dict | None = None, header: Sequence[str] = ()) -> CrushingTests:
    """Build validated crushing tests from arrays, with the rules of the reader.

    Parameters
    ----------
    size_mm, force_N : array_like
        Sizes (mm) and forces (N), finite and > 0, same length.
    broken : array_like of bool
        Failure flags (bool or 0/1), same length.
    coordination : array_like, optional
        Coordination numbers (> 1).
    sample : sequence of str, optional
        Particle labels, one per particle if given.
    metadata : dict, optional
        Stored as given.
    header : sequence of str, optional
        Provenance lines (written by :func:`write_crushing_csv`).

    Raises
    ------
    DataError
        If a rule is broken (a :class:`~bayesgran.errors.DataProblems` listing every
        value problem); entries are numbered from 0.
    """
    log = ProblemLog(None)
    sizes = finite_vector(size_mm, "size_mm", log.fail)
    forces = finite_vector(force_N, "force_N", log.fail)
    flags = np.asarray(broken)
    if flags.shape != sizes.shape or forces.shape != sizes.shape:
        log.fail(f"size_mm, force_N and broken must have the same length (got "
                 f"{sizes.size}, {forces.size}, {flags.size})")
    if flags.dtype != np.bool_ and not np.isin(flags, (0, 1)).all():
        log.fail("broken must hold booleans or 0/1", column="broken")
    for name, values, label, unit in (("size_mm", sizes, "particle size", "mm"),
                                      ("force_N", forces, "force", "N")):
        for i in np.flatnonzero(values <= 0):
            log.add(f"{label} must be > 0 (got {values[i]:g} {unit} at entry {i})",
                    column=name)
    contacts = None
    if coordination is not None:
        contacts = finite_vector(coordination, "coordination", log.fail)
        if contacts.shape != sizes.shape:
            log.fail("coordination must have one value per particle", column="coordination")
        for i in np.flatnonzero(contacts <= 1):
            log.add(f"coordination number must be > 1 (got {contacts[i]:g} at entry {i}); "
                    "h(C) needs ln(C - 1)", column="coordination")
    labels = tuple(str(s) for s in sample)
    if labels and len(labels) != sizes.size:
        log.add(f"sample must have one label per particle (got {len(labels)} for "
                f"{sizes.size})", column="sample")
    flags = flags.astype(bool)
    _check_broken_count(log, flags, None, "broken")
    log.check()
    return CrushingTests(sizes, forces, flags, contacts, labels, dict(metadata or {}),
                         None, tuple(header))


def write_crushing_csv(tests: CrushingTests, path: str | os.PathLike,
                       header: Sequence[str] = (), *, overwrite: bool = False) -> None:
    """Write crushing tests in the reader's layout, atomically.

    Columns: ``sample`` (if labelled), ``size_mm``, ``force_N``, ``broken``
    (``true``/``false``), ``coordination`` (if recorded), then one column per metadata
    key (the same value on every row). Numbers are written with ``repr`` (exact).

    Parameters
    ----------
    tests : CrushingTests
    path : str or os.PathLike
        Destination; written to a temporary file beside it, then renamed.
    header : sequence of str, optional
        Provenance lines written as ``# line``; default: ``tests.header``.
    overwrite : bool, optional
        Replace an existing file (default: refuse).

    Raises
    ------
    FileExistsError
        If `path` exists and `overwrite` is False.
    DataError
        If a header line holds a line break or a metadata key is reserved.
    """
    path = os.fspath(path)
    lines = tuple(header) or tests.header
    if os.path.exists(path) and not overwrite:
        raise FileExistsError(f"{path} exists; pass overwrite=True to replace it")
    if any("\n" in text or "\r" in text for text in lines):
        raise DataError("header lines must not contain line breaks")
    keys = list(tests.metadata)
    for key in keys:
        if not key.strip() or key.strip().lower() in _RESERVED:
            raise DataError(f"metadata key {key!r} is empty or a reserved column name")
    names = (["sample"] if tests.sample else []) + ["size_mm", "force_N", "broken"] + (
        ["coordination"] if tests.coordination is not None else []) + keys
    meta = [format_value(tests.metadata[key]) for key in keys]
    with atomic_open(path) as fh:
        for text in lines:
            fh.write(f"# {text}\n" if text else "#\n")
        writer = csv.writer(fh, lineterminator="\n")
        writer.writerow(names)
        for i in range(len(tests)):
            row = ([tests.sample[i]] if tests.sample else []) + [
                repr(float(tests.size_mm[i])), repr(float(tests.force_N[i])),
                "true" if tests.broken[i] else "false"]
            if tests.coordination is not None:
                row.append(repr(float(tests.coordination[i])))
            writer.writerow(row + meta)


def _positive(table: Table, row: Row, key: str, label: str, unit: str) -> float:
    """The number in the cell, > 0; NaN (and the problem collected) otherwise."""
    value = table.number(row, key, label)
    if value <= 0:
        table.fail_at(f"{label} must be > 0 (got {row.cells[key]} {unit})", key, row.line)
    return value


def _flag(table: Table, row: Row) -> bool | None:
    """The censoring flag; None (and the problem collected) if it is not one."""
    text = row.cells["broken"]
    if text.lower() in _TRUE | _FALSE:
        return text.lower() in _TRUE
    shown = repr(text) if text else "an empty cell"
    table.fail_at(f"censoring flag must be true/false, yes/no or 1/0 (got {shown}); write "
                  "false for a particle that did not break at the largest force applied",
                  "broken", row.line)
    return None


def _contacts(table: Table, row: Row) -> float:
    """The coordination number, > 1; NaN (and the problem collected) otherwise."""
    value = table.number(row, "coordination", "coordination number")
    if value <= 1:
        table.fail_at(f"coordination number must be > 1 (got {row.cells['coordination']}); "
                      "h(C) needs ln(C - 1)", "coordination", row.line)
    return value


def _check_broken_count(log: ProblemLog, broken: np.ndarray, line: int | None,
                        column: str) -> None:
    if broken.sum() < MIN_BROKEN:
        log.add(f"only {int(broken.sum())} of {broken.size} particles broke; at least "
                f"{MIN_BROKEN} broken particles are needed to estimate the Weibull "
                "parameters", line, column)


def _file_metadata(log: ProblemLog, rows: list[tuple[int, dict[str, str]]]) -> dict:
    """The file-wide columns (the first row's); each row that differs is a problem."""
    first_line, first = rows[0]
    for line, meta in rows[1:]:
        for name, text in meta.items():
            if meta_value(text) != meta_value(first[name]):
                log.add(f"column {name!r} must hold one value for the whole file (one "
                        f"file = one population of particles): {text!r} here but "
                        f"{first[name]!r} at line {first_line}; split the file", line, name)
    return {name: meta_value(text) for name, text in first.items() if text}
