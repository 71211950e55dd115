"""Reader plumbing shared by the lab-file readers: column mapping, metadata lines,
constants, an opt-in cleaning policy and the collection of every problem of a file.

A reader describes its layout with a :class:`Schema` (the canonical columns it takes)
and reads the file into a :class:`Table`; the lab's own layout is described by the
reader keywords, which mirror a scene's TOML table (one per data block)::

    [data.format.triaxial]
    header_line = 2    # 1-based line of the column header; the lines above are metadata
    columns = { "epax=dh/h0 [%]" = "axial_strain_pct", "q [kPa]" = "q_kPa",
                "operator" = "ignore" }
    metadata = { "initial void ratio (at the start of the shear)" = "e_shear" }
    constants = { drainage = "drained" }
    cleaning = { merge_repeated = true, backward_tolerance = 0.002 }
    limits = { q_kPa = [-2e6, 2e6] }   # a plausible range widened (kPa)

* ``header_line``: the lines before it (after any ``#`` comment lines) are metadata
  lines ``label,value`` (trailing empty cells allowed, as Excel leaves them); a line
  that ``metadata`` does not map is kept as it is, whatever its cells (a lab sheet's
  side notes). Without
  it, leading lines whose label is a key of ``metadata`` are metadata lines and the
  next line is the header.
* ``columns``: lab column name (matched case- and whitespace-insensitively) ->
  canonical column name, or ``"ignore"``. A lab column that is neither mapped nor a
  canonical name is refused, all such columns listed. Columns with an empty header
  whose cells are all empty are dropped silently.
* ``metadata``: label of a metadata line -> canonical per-test field (``e_shear``,
  ``e0``, ...). Metadata lines whose label is not mapped are kept in the datasets'
  ``metadata`` under the lab's label.
* ``constants``: canonical per-test field -> value the file does not carry
  (``drainage = "drained"``, ``test = "CID_REC_1"``).
* ``cleaning``: the fields of :class:`CleaningPolicy`, every rule off by default.
* ``sheet``: for a workbook (``.xlsx``, ``.xlsm``; read with openpyxl, stored values of
  formulas), the sheet's name or 1-based position; a single-sheet workbook needs none.
  Line numbers are then the sheet's row numbers.
* ``limits``: canonical column (or derived quantity) -> ``[lo, hi]``, replacing the
  reader's plausible range of it (in the unit the name carries). Every physical column
  has one (:attr:`Schema.limits`: magnitudes no laboratory measures, such as q = 1e300
  kPa or a 1e308 N crushing force, and the unit slips they reveal); a value outside is
  refused with the range and this key named.

Every problem of a file is collected and raised as one :class:`DataProblems` (a
:class:`bayesgran.errors.DataError`) listing them by line and column, in the file's own
units; a rule that a cleaning option would relax names the option.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, fields
from typing import NamedTuple, NoReturn

import numpy as np

from ._csv import (WORKBOOK_SUFFIXES, comment_block, is_workbook, meta_value, parse_number,
                   read_lines, records, workbook_records)
from ..errors import MAX_LISTED, DataError, DataProblems, Problem, SceneError

__all__ = ["CleaningPolicy", "CleaningRecord", "DataProblems", "MAX_LISTED", "Problem",
           "ProblemLog", "Row", "Schema", "Table", "cell_number", "cleaning_policy",
           "freeze", "limit_bounds", "line_span", "parse_number", "shown", "shown_names", "unit_of"]

IGNORE = "ignore"


@dataclass(frozen=True)
class CleaningPolicy:
    """Opt-in rules for the imperfections of real lab files; every rule is off by default.

    Parameters
    ----------
    merge_repeated : bool
        Consecutive rows with the same independent variable (axial strain of a triaxial
        test, vertical stress of an oedometer loading branch) are merged into one row
        holding the MEAN of the other channels. A stuck strain reading while q and eps_v
        go on being logged gives several readings of one nominal state: the mean uses
        them all and does not favour the last, which keeping one row would do.
    backward_tolerance : float
        A row whose independent variable lies below the running maximum of the rows
        kept so far by at most this amount (in the column's own unit: percent for a
        ``_pct`` column, kPa for stresses) is dropped (transducer noise). Larger
        backward steps stay errors. 0 (default): none is dropped.
    skip_blank_rows : bool
        A gap row, i.e. a row with an empty cell in one of the channels its test
        needs (independent variable or a measured channel; e.g. ``eps_v`` of a drained
        test, not its empty ``u_kPa``), is dropped. Cells that hold text that is not a
        number stay errors. Wholly empty lines are always skipped.
    split_unloading : bool
        Oedometer tests: the rows after the (last) maximum vertical stress form the
        unloading branch, kept separately and not an error.
    """

    merge_repeated: bool = False
    backward_tolerance: float = 0.0
    skip_blank_rows: bool = False
    split_unloading: bool = False


@dataclass(frozen=True)
class CleaningRecord:
    """One row (or run of rows) that a cleaning rule dropped, merged or split off.

    Parameters
    ----------
    path : str
        The file.
    line : int
        1-based line of the first row concerned.
    rule : str
        The :class:`CleaningPolicy` field that applied.
    action : str
        ``"dropped"``, ``"merged"`` or ``"split"``.
    detail : str
        What and where, in the file's own units.
    """

    path: str
    line: int
    rule: str
    action: str
    detail: str


class ProblemLog:
    """The problems of one file (or one set of arrays), collected to be raised together.

    Parameters
    ----------
    path : str or None
        The file (None for arrays).
    """

    def __init__(self, path: str | None):
        self.path = path
        self.problems: list[Problem] = []

    def add(self, rule: str, line: int | None = None, column: str | None = None) -> None:
        """Collect a problem (raised by :meth:`check`)."""
        self.problems.append(Problem(line, column, rule))

    def check(self) -> None:
        """Raise every problem collected so far, as one :class:`DataProblems`."""
        if self.problems:
            raise DataProblems(self.path, self.problems)

    def fail(self, rule: str, line: int | None = None, column: str | None = None) -> NoReturn:
        """A problem that stops the checks: raised at once, with those collected so far."""
        self.add(rule, line, column)
        raise DataProblems(self.path, self.problems)


@dataclass(frozen=True)
class Schema:
    """What a reader accepts.

    Parameters
    ----------
    columns : mapping
        Lower-case key -> canonical column name.
    fields : frozenset of str
        Keys that a metadata line or a constant may give (per-test values).
    stems : tuple
        ``(stem, spellings, unit words)``: a column named ``stem`` or ``stem_<unit>``
        is that quantity, and only the spellings carry an accepted unit.
    hint : callable, optional
        Key of an unknown column -> text appended to its refusal.
    others : bool
        Other columns are kept (the reader reads them as metadata) instead of refused.
    block : str
        The scene's ``[data.format.<block>]`` of this reader (named in messages).
    limits : mapping
        Key -> ``(lo, hi)``: the plausible range of a quantity, in the unit its key
        names (a file's unit), bounds included; a value outside is refused unless the
        layout's ``limits`` widens the range. Keys that are not columns (a derived
        quantity such as the Jaeger stress) are named in messages as ``derived`` gives.
    derived : mapping
        Key -> display name of the derived quantities in ``limits``.
    range_hint : callable, optional
        ``(key, above)`` -> text appended to an out-of-range refusal (a likely unit slip).
    """

    columns: Mapping[str, str]
    fields: frozenset = frozenset()
    stems: tuple = ()
    hint: Callable[[str], str] = field(default=lambda key: "")
    others: bool = False
    block: str = ""
    limits: Mapping[str, tuple[float, float]] = field(default_factory=dict)
    derived: Mapping[str, str] = field(default_factory=dict)
    range_hint: Callable[[str, bool], str] = field(default=lambda key, above: "")

    def name(self, key: str) -> str:
        """The canonical spelling of a key (a column's or a derived quantity's)."""
        return self.columns.get(key) or self.derived.get(key, key)


class _Fixed(NamedTuple):
    text: str
    line: int | None  # the metadata line; None for a constant
    label: str


class Row(NamedTuple):
    """A data row: editor line and cell text by key (fixed values included)."""

    line: int
    cells: dict


def freeze(obj, *names: str) -> None:
    """Store the named attributes of a frozen dataclass as read-only float64 arrays
    (None stays None)."""
    for name in names:
        value = getattr(obj, name)
        if value is not None:
            array = np.array(value, dtype=np.float64)
            array.setflags(write=False)
            object.__setattr__(obj, name, array)


def cell_number(log: ProblemLog, text: str, label: str | None, line: int | None,
                column: str | None, empty_hint: str = "") -> float:
    """The finite number a cell holds; NaN and a problem in `log` if there is none:
    ``missing <label> (empty cell)<empty_hint>`` or ``<label> '<text>' is not a
    number`` (without a label: ``missing value (empty cell)``, ``'<text>' is not a
    number``)."""
    value = parse_number(text)
    if not text:
        log.add(f"missing {label or 'value'} (empty cell){empty_hint}", line, column)
    elif value is None:
        hint = (f" (a decimal comma? write {text.replace(',', '.')})"
                if parse_number(text.replace(",", ".")) is not None else "")
        quoted = repr(shown(text))
        log.add((f"{label} {quoted} is not a number" if label else f"{quoted} is not a number")
                + hint, line, column)
    return math.nan if value is None else value


_UNITS = {"pct": " %", "kpa": " kPa", "mpa": " MPa", "mm": " mm", "um": " um", "m": " m",
          "n": " N", "g": " g"}


def unit_of(key: str) -> str:
    """Unit a canonical key carries, for messages (`` %``, `` kPa``, `` mm``, ... or
    empty), from its suffix."""
    stem, _, suffix = key.rpartition("_")
    return _UNITS.get(suffix, "") if stem else ""


def line_span(lines: list[int]) -> str:
    """``"lines 198-201"`` for consecutive lines, else ``"lines 4, 6"``."""
    if lines[-1] - lines[0] == len(lines) - 1:
        return f"lines {lines[0]}-{lines[-1]}"
    return f"lines {', '.join(map(str, lines))}"


SHOWN_CHARS = 40
"""Longest text of a file that a message quotes; longer text is cut (``...``)."""
SHOWN_NAMES = 12
"""Most column names a message lists."""


def shown(text: str) -> str:
    """Text of a file as a message quotes it: non-printable characters as ``?``, cut to
    :data:`SHOWN_CHARS` characters."""
    text = "".join(c if c.isprintable() else "?" for c in text)
    return text if len(text) <= SHOWN_CHARS else text[:SHOWN_CHARS - 3] + "..."


def shown_names(names) -> str:
    """A header's column names as a message lists them (:func:`shown`, at most
    :data:`SHOWN_NAMES`)."""
    listed = [shown(n) for n in names[:SHOWN_NAMES]]
    more = len(names) - SHOWN_NAMES
    return ", ".join(listed) + (f" and {more} more" if more > 0 else "")


def limit_bounds(bounds) -> tuple[float, float] | None:
    """A ``limits`` entry as ``(lo, hi)``: two finite numbers with lo < hi; None if it is
    not one."""
    pair = list(bounds) if isinstance(bounds, (list, tuple)) else []
    if len(pair) != 2 or not all(isinstance(b, (int, float)) and not isinstance(b, bool)
                                 and math.isfinite(b) for b in pair) or pair[0] >= pair[1]:
        return None
    return float(pair[0]), float(pair[1])


def _one_column(names: list[str]) -> str:
    """Why a header of one column is refused; its text is not quoted."""
    for sep, name in ((";", "semicolon"), ("\t", "tab")):
        if any(sep in n for n in names):
            return (f"the header holds {name}s: the file is {name}-separated; bayesgran "
                    "reads comma-separated files (save as CSV with commas, decimal points)")
    return "the header has 1 column; every table has at least 2, separated by commas"


def _norm(name: str) -> str:
    return " ".join(name.split()).lower()


class Table:
    """A lab file read against a schema: comment lines, metadata, header, data rows.

    Header problems are raised at once (all of them); row problems are collected with
    :meth:`add` and raised by :meth:`check`.
    """

    def __init__(self, path, schema: Schema, *, header_line: int | None = None,
                 columns: Mapping[str, str] | None = None,
                 metadata: Mapping[str, str] | None = None,
                 constants: Mapping[str, str | float] | None = None,
                 cleaning: CleaningPolicy | Mapping | None = None,
                 sheet: str | int | None = None,
                 limits: Mapping[str, object] | None = None):
        self.path, self.schema = os.fspath(path), schema
        self.policy = (cleaning if isinstance(cleaning, CleaningPolicy)
                       else cleaning_policy(cleaning or {}))
        self.log = ProblemLog(self.path)
        self.problems = self.log.problems  # the log's list, for counting
        self.cleaning: list[CleaningRecord] = []
        self.info: dict = {}  # unmapped metadata lines, by the lab's label
        self.fixed: dict[str, _Fixed] = {}
        # the name of a file's only test or curve: the sheet it was read from, if named,
        # else the file's stem
        self.default_name = (str(sheet) if isinstance(sheet, str)
                             else os.path.splitext(os.path.basename(self.path))[0])
        if is_workbook(self.path):
            self.header, found = workbook_records(self.path, sheet)
        else:
            if sheet is not None:
                raise DataError(f"sheet = {sheet!r} is for workbooks "
                                f"({', '.join(WORKBOOK_SUFFIXES)}); this is a text file",
                                path=self.path)
            lines = read_lines(self.path)
            self.header, start = comment_block(lines)
            found = list(records(self.path, lines[start:], start))
        head = self._metadata_lines(found, header_line, metadata or {})
        if head is None:
            self.check()
            self.add("no header row: the file holds only comment lines")
            self.check()
        self.header_line, names = found[head]
        if len(names) < 2:  # not a table: its line is not quoted (it may be any file)
            self.log.fail(_one_column(names), self.header_line)
        data = found[head + 1:]
        self._constants(constants or {})
        self.limits = self._limits(limits or {})
        self.names, self.keys = self._resolve(names, data, columns or {})
        self.check()
        self.index = {key: i for i, key in enumerate(self.keys) if key}
        self.rows = []
        for line, cells in data:
            if len(cells) != len(names):
                self.add(f"row has {len(cells)} fields but the header has {len(names)} "
                         "columns", line)
                continue
            row = {key: cells[i] for i, key in enumerate(self.keys) if key}
            self.rows.append(Row(line, row | {k: f.text for k, f in self.fixed.items()}))
        if not data:
            self.add("no data rows after the header", self.header_line)
        self.check()

    # ------------------------------------------------------------ problems and records
    def add(self, rule: str, line: int | None = None, column: str | None = None) -> None:
        """Collect a problem (raised by :meth:`check`)."""
        self.log.add(rule, line, column)

    def check(self) -> None:
        """Raise every problem collected so far, as one DataProblems."""
        self.log.check()

    def record(self, line: int, rule: str, action: str, detail: str) -> None:
        self.cleaning.append(CleaningRecord(self.path, line, rule, action, detail))

    # ------------------------------------------------------------ layout
    def _metadata_lines(self, found, header_line, metadata) -> int | None:
        """Read the metadata lines; return the index of the header record in `found`."""
        wanted = {_norm(label): target for label, target in metadata.items()}
        if header_line is not None:
            head = next((i for i, (line, _) in enumerate(found) if line >= header_line), None)
            if head is None:
                self.add(f"header_line {header_line} is past the end of the file")
                return None
            if found[head][0] != header_line:
                self.add(f"header_line {header_line} is blank or a comment line",
                         header_line)
                return None
        else:
            head = 0
            while (head < len(found) and _norm(found[head][1][0]) in wanted
                   and len(found) > head + 1):
                head += 1
        if head is None or head >= len(found):
            return None
        seen = set()
        for line, cells in found[:head]:
            label, value = cells[0], cells[1] if len(cells) > 1 else ""
            target = wanted.get(_norm(label))
            if target is None:  # kept as it is: a lab sheet's side notes are no error
                self.info[label or f"line {line}"] = (
                    ", ".join(c for c in cells[1:] if c) if any(cells[2:])
                    else meta_value(value))
                seen.add(_norm(label))
                continue
            if len(cells) < 2 or any(cells[2:]):
                self.add(f"the metadata line {label!r} must read label,value (further cells "
                         f"empty); found {sum(1 for c in cells if c)} non-empty cells", line)
                continue
            seen.add(_norm(label))
            if target.lower() not in self.schema.fields:
                self.add(f"metadata maps {label!r} to {target!r}, which is not a per-test "
                         f"field of this reader; fields: {self._field_list()}", line, label)
            else:
                self.fixed[target.lower()] = _Fixed(value, line, label)
        labels = [label for label in metadata if _norm(label) not in seen]
        if labels:
            before = ", ".join(repr(shown(cells[0])) for _, cells in found[:head]) or "none"
            self.add(f"metadata maps {', '.join(map(repr, labels))}, which label no line "
                     f"before the header (labels found: {before})")
        return head

    def _constants(self, constants) -> None:
        for name, value in constants.items():
            key = name.lower()
            if key not in self.schema.fields:
                self.add(f"constants give {name!r}, which is not a per-test field of this "
                         f"reader; fields: {self._field_list()}", column=name)
            elif key in self.fixed:
                self.add(f"{name} is given both by a metadata line (line "
                         f"{self.fixed[key].line}) and by constants; keep one", column=name)
            else:
                text = value if isinstance(value, str) else repr(value)
                self.fixed[key] = _Fixed(text, None, f"constants.{name}")

    def _limits(self, given: Mapping[str, object]) -> dict[str, tuple[float, float]]:
        """The schema's plausible ranges, widened (or narrowed) by the layout's."""
        limits = dict(self.schema.limits)
        for name, bounds in given.items():
            key = name.lower()
            if key not in self.schema.limits:
                self.add(f"limits names {name!r}, which has no plausible range; ranges: "
                         f"{', '.join(self.schema.name(k) for k in self.schema.limits)}",
                         column=name)
                continue
            pair = limit_bounds(bounds)
            if pair is None:
                self.add(f"limits.{name} must be [lo, hi], two finite numbers with lo < hi "
                         f"(got {bounds!r})", column=name)
                continue
            limits[key] = pair
        return limits

    def plausible(self, value: float, key: str, text: str, line: int | None,
                  label: str) -> bool:
        """Whether ``value`` (file units; the cell's ``text``) lies in the plausible range
        of ``key``; if not, a problem naming the range and how to widen it."""
        bounds = self.limits.get(key)
        if bounds is None or not math.isfinite(value) or bounds[0] <= value <= bounds[1]:
            return True
        if value <= 0 <= bounds[0]:  # a positive quantity's sign is the reader's own rule
            return True
        lo, hi = bounds
        unit, name = unit_of(key), self.schema.name(key)
        self.add(f"{label} {shown(text)}{unit} lies outside the plausible range "
                 f"{lo:g} to {hi:g}{unit}{self.schema.range_hint(key, value > hi)}; if it is "
                 f"right, widen the range: limits = {{ {name} = [lo, hi] }} in "
                 f"[data.format.{self.schema.block}]", line,
                 self.label(key) if key in self.schema.columns else None)
        return False

    def _field_list(self) -> str:
        return ", ".join(sorted(self.schema.columns[k] for k in self.schema.fields))

    def _resolve(self, names, data, columns) -> tuple[list[str], list[str | None]]:
        """Lab names and canonical keys per column (None: ignored or dropped)."""
        line, accepted = self.header_line, self.schema.columns
        mapping = {_norm(lab): target for lab, target in columns.items()}
        keys: list[str | None] = []
        for i, name in enumerate(names):
            target = mapping.get(_norm(name))
            if not name and target is None:
                if not data or any(len(cells) > i and cells[i] for _, cells in data):
                    self.add(f"column {i + 1} has no name; name it or remove it", line)
                keys.append(None)
            elif target is None:
                keys.append(name.lower())
            elif target.lower() == IGNORE:
                keys.append(None)
            elif target.lower() not in accepted:
                self.add(f"columns maps {name!r} to {target!r}, which is not a column of "
                         f"this reader; accepted: {', '.join(accepted.values())} or "
                         f"{IGNORE!r}", line, name)
                keys.append(None)
            else:
                keys.append(target.lower())
        missing = [lab for lab in columns if _norm(lab) not in {_norm(n) for n in names}]
        if missing:
            self.add(f"columns maps {', '.join(map(repr, missing))}, which name no column "
                     f"of this file (columns found: {shown_names(names)})", line)
        self._check_keys(names, keys)
        return list(names), keys

    def _check_keys(self, names, keys) -> None:
        line, accepted = self.header_line, self.schema.columns
        flagged = set()
        for i, key in enumerate(keys):
            if key is not None and keys.index(key) != i:
                first = names[keys.index(key)]
                what = (f"column {names[i]!r} appears twice" if _norm(first) == _norm(names[i])
                        else
                        f"columns {first!r} and {names[i]!r} both give {accepted[key]}")
                self.add(what, line, names[i])
                flagged.add(i)
            if key in self.fixed:
                self.add(f"{accepted[key]} is given by column {names[i]!r} and by "
                         f"{self.fixed[key].label!r}; keep one", line, names[i])
        for stem, spellings, unit in self.schema.stems:
            wanted = [s for s in spellings if s.lower() in accepted]
            if not wanted:
                continue
            present = [i for i, key in enumerate(keys) if key and self._stem(key) == stem]
            if len(present) > 1:
                self.add(f"mixed units: columns {' and '.join(names[i] for i in present)} "
                         "give the same quantity twice; keep one", line, names[present[1]])
                flagged.update(present)
            for i in present:
                if i not in flagged and keys[i] not in {s.lower() for s in wanted}:
                    self.add(f"column {names[i]!r}: unit missing or not accepted; this "
                             f"reader takes {' or '.join(wanted)} ({unit}); convert the "
                             "values and rename the column", line, names[i])
                    flagged.add(i)
        for i, key in enumerate(keys):
            if (key is not None and key not in accepted and i not in flagged
                    and not self.schema.others):
                self.add(f"unknown column {names[i]!r}; accepted columns: "
                         f"{', '.join(accepted.values())}; map the lab's name with columns "
                         f"(or to {IGNORE!r}){self.schema.hint(key)}", line, names[i])

    def _stem(self, key: str) -> str | None:
        """The longest stem `key` spells (``stem`` or ``stem_<unit>``), if any."""
        matches = [stem for stem, _, _ in self.schema.stems
                   if key == stem or key.startswith(stem + "_")]
        return max(matches, key=len) if matches else None

    # ------------------------------------------------------------ cells
    def others(self) -> list[str]:
        """Keys of the columns outside the schema (kept when ``Schema.others``)."""
        return [key for key in self.index if key not in self.schema.columns]

    def has(self, key: str) -> bool:
        return key in self.index or key in self.fixed

    def label(self, key: str) -> str:
        """The column's name as the file (or the format) spells it."""
        if key in self.fixed:
            return self.fixed[key].label
        return self.names[self.index[key]] if key in self.index else self.schema.columns[key]

    def line_of(self, key: str, line: int) -> int | None:
        """Where the value of `key` for the row at `line` is written."""
        return self.fixed[key].line if key in self.fixed else line

    def fail_at(self, rule: str, key: str, line: int) -> None:
        """Collect a problem with the cell of `key` of the row at `line`."""
        self.add(rule, self.line_of(key, line), self.label(key))

    def require(self, *alternatives: str) -> str | None:
        """The first present alternative; a problem naming the header otherwise."""
        for key in alternatives:
            if self.has(key):
                return key
        columns = self.schema.columns
        self.add(f"missing required column {' or '.join(columns[k] for k in alternatives)} "
                 f"(columns found: {shown_names(self.names)})", self.header_line,
                 columns[alternatives[0]])
        return None

    def number(self, row: Row, key: str, label: str, channel: bool = False) -> float:
        """The number in the cell (file units); NaN and a problem if there is none or it
        lies outside its plausible range (:meth:`plausible`). An empty cell of a
        `channel` (a measurement that ``skip_blank_rows`` checks) names that option."""
        hint = ("; set cleaning skip_blank_rows = true to drop rows with an empty "
                "measurement" if channel else "")
        line = self.line_of(key, row.line)
        value = cell_number(self.log, row.cells[key], label, line, self.label(key), hint)
        if not self.plausible(value, key, row.cells[key], line, label):
            return math.nan  # refused: not read further, as an unreadable cell
        return value

    def groups(self) -> list[tuple[str, list[Row]]]:
        """Rows by test, in file order (one test named :attr:`default_name` without a
        test column)."""
        if not self.has("test"):
            return [(self.default_name, self.rows)]
        groups: dict[str, list[Row]] = {}
        previous = None
        for row in self.rows:
            label = row.cells["test"]
            if not label:
                self.fail_at("missing test label (empty cell)", "test", row.line)
                continue
            if label != previous and label in groups:
                self.fail_at(f"rows of test {label!r} must be contiguous (it already "
                             f"appeared at line {groups[label][0].line})", "test", row.line)
            groups.setdefault(label, []).append(row)
            previous = label
        return list(groups.items())

    def constant(self, rows: list[Row], key: str, label: str) -> tuple[str, int | None]:
        """The text of `key`, which must be the same on every row of one test, and its
        line."""
        text = rows[0].cells[key]
        for row in rows[1:]:
            other = row.cells[key]
            if meta_value(other) != meta_value(text):
                self.fail_at(f"{label} must be constant within a test: {other!r} here but "
                             f"{text!r} at line {rows[0].line}", key, row.line)
                break
        return text, self.line_of(key, rows[0].line)

    # ------------------------------------------------------------ cleaning
    def drop_gaps(self, rows: list[Row], keys: list[str]) -> list[Row]:
        """Without ``skip_blank_rows`` all rows; with it, the rows whose cells of
        `keys` are all filled (each dropped row recorded)."""
        if not self.policy.skip_blank_rows:
            return rows
        kept = []
        for row in rows:
            empty = [self.label(k) for k in keys if not row.cells[k]]
            if empty:
                self.record(row.line, "skip_blank_rows", "dropped",
                            f"empty cell in {', '.join(map(repr, empty))}: row dropped")
            else:
                kept.append(row)
        return kept

    def increasing(self, lines: list[int], values: list[float], key: str,
                   label: str) -> list[list[int]]:
        """Indices of the rows kept, grouped into runs of one value (one group = one
        row after merging), for an independent variable that must increase strictly.

        `values` are in the file's units. Backward steps within ``backward_tolerance``
        of the running maximum are dropped, repeated values merged with
        ``merge_repeated`` (each recorded); otherwise each is a problem naming the
        option.
        """
        unit, column = unit_of(key), self.label(key)
        in_unit = f"in{unit}" if unit else "a fraction, as the column"
        groups: list[list[int]] = []
        for i, x in enumerate(values):
            top = values[groups[-1][0]] if groups else -math.inf
            if x == top:
                groups[-1].append(i)
            elif x > top:
                groups.append([i])
            elif top - x <= self.policy.backward_tolerance:
                self.record(lines[i], "backward_tolerance", "dropped",
                            f"{label} {x:g}{unit} after {top:g}{unit} (a backward step of "
                            f"{top - x:.6g}{unit}, within the tolerance "
                            f"{self.policy.backward_tolerance:g}{unit}): row dropped")
            else:
                self.add(f"{label} must increase strictly within a test ({x:g}{unit} after "
                         f"{top:g}{unit}, a backward step of {top - x:.6g}{unit}); set "
                         f"cleaning backward_tolerance >= {top - x:.6g} ({in_unit}) to "
                         "drop backward steps this small", lines[i], column)
        for group in groups:
            if len(group) > 1:
                self._repeated(lines, values, group, unit, label, column)
        return groups if self.policy.merge_repeated else [g[:1] for g in groups]

    def _repeated(self, lines, values, group, unit, label, column) -> None:
        at = [lines[i] for i in group]
        span = line_span(at)
        what = f"{label} {values[group[0]]:g}{unit} on {len(group)} consecutive rows ({span})"
        if self.policy.merge_repeated:
            self.record(at[0], "merge_repeated", "merged",
                        f"{what}: merged into one row, the mean of the other channels")
        else:
            self.add(f"{label} must increase strictly within a test: {what}; set cleaning "
                     "merge_repeated = true to merge repeated readings", at[1], column)


# ---------------------------------------------------------------- scene tables
_POLICY_TYPES = {f.name: f.type for f in fields(CleaningPolicy)}


def cleaning_policy(mapping: Mapping, source: str | None = None) -> CleaningPolicy:
    """A :class:`CleaningPolicy` from a TOML ``cleaning`` table.

    Raises
    ------
    SceneError
        Naming the key (relative to the table) and the choices, for an unknown key, a
        flag that is not a boolean or a tolerance that is not a finite number >= 0.
    """
    if not isinstance(mapping, Mapping):
        raise SceneError("cleaning must be a table of "
                         f"{', '.join(_POLICY_TYPES)}", source)
    for key, value in mapping.items():
        if key not in _POLICY_TYPES:
            raise SceneError(f"unknown cleaning rule {key!r}; choices: "
                             f"{', '.join(_POLICY_TYPES)}", source, key)
        if _POLICY_TYPES[key] == "bool" and not isinstance(value, bool):
            raise SceneError(f"must be true or false (got {value!r})", source, key)
        if _POLICY_TYPES[key] == "float" and (
                isinstance(value, bool) or not isinstance(value, (int, float))
                or not math.isfinite(value) or value < 0):
            raise SceneError(f"must be a finite number >= 0, in the column's own unit "
                             f"(got {value!r})", source, key)
    return CleaningPolicy(**{k: float(v) if _POLICY_TYPES[k] == "float" else v
                             for k, v in mapping.items()})
