"""Exception types raised by bayesgran.

Every message names where the problem is (file, line, column) and the rule that
was broken, so a user can fix the input without reading the code.
"""

from __future__ import annotations

from typing import NamedTuple

__all__ = ["BayesgranError", "DataError", "DataProblems", "MAX_LISTED", "Problem",
           "ResultExistsError", "SceneError", "SimulationError"]

MAX_LISTED = 20
"""Most problems a :class:`DataProblems` message lists; the rest are counted."""


class BayesgranError(Exception):
    """Base class of the errors bayesgran raises on purpose."""


class Problem(NamedTuple):
    """One broken rule: 1-based line (None: not on a line), column (lab name), rule."""

    line: int | None
    column: str | None
    rule: str


class DataError(BayesgranError, ValueError):
    """A data file breaks a rule (format, units, physical consistency).

    ``problems`` holds every problem found (one :class:`Problem` for a plain DataError,
    all of them for a :class:`DataProblems`), so a caller can always iterate over it.

    Parameters
    ----------
    rule : str
        The rule that was broken, phrased so the fix is obvious.
    path : str, optional
        The file the data came from.
    line : int, optional
        1-based line number in the file (as an editor shows it).
    column : str, optional
        Column name.
    """

    def __init__(self, rule: str, path: str | None = None, line: int | None = None,
                 column: str | None = None):
        self.rule, self.path, self.line, self.column = rule, path, line, column
        self.problems: tuple[Problem, ...] = (Problem(line, column, rule),)
        where = [str(path)] if path else []
        if line is not None:
            where.append(f"line {line}")
        if column is not None:
            where.append(f"column '{column}'")
        super().__init__(f"{', '.join(where)}: {rule}" if where else rule)


class DataProblems(DataError):
    """Every problem of one file (or one set of arrays).

    ``line``/``column``/``rule`` are the first problem's (by line; problems off a line
    first, then in the order found); ``problems`` holds them all. The message is the
    first problem's, as a DataError states it, then the others, one a line,
    :data:`MAX_LISTED` in all at most and the rest counted.

    Parameters
    ----------
    path : str or None
        The file (None for arrays).
    problems : sequence of Problem
        At least one.
    """

    def __init__(self, path: str | None, problems):
        problems = sorted(problems, key=lambda p: p.line or 0)
        first = problems[0]
        super().__init__(first.rule, path, first.line, first.column)
        self.problems = tuple(problems)
        if len(problems) > 1:
            more = len(problems) - 1
            listed = [f"  {_where(p.line, p.column)}{p.rule}"
                      for p in problems[1:MAX_LISTED]]
            if len(problems) > MAX_LISTED:
                listed.append(f"  ... and {len(problems) - MAX_LISTED} more not listed")
            source = "this file" if path else "these arrays"
            head = f"{self.args[0]}\n{more} more problem{'s' if more > 1 else ''} in {source}:"
            self.args = ("\n".join([head, *listed]),)


def _where(line: int | None, column: str | None) -> str:
    """``"line 4, column 'q_kPa': "`` (the parts that are known), or empty."""
    where = [f"line {line}"] if line is not None else []
    if column is not None:
        where.append(f"column '{column}'")
    return f"{', '.join(where)}: " if where else ""


class SceneError(BayesgranError, ValueError):
    """A scene file is malformed or asks for something that does not exist.

    Parameters
    ----------
    rule : str
        What is wrong and what to write instead.
    path : str, optional
        The scene file.
    key : str, optional
        Dotted TOML key, e.g. ``"likelihood.kind"``.
    """

    def __init__(self, rule: str, path: str | None = None, key: str | None = None):
        self.rule, self.path, self.key = rule, path, key
        where = [str(path)] if path else []
        if key:
            where.append(f"key '{key}'")
        super().__init__(f"{', '.join(where)}: {rule}" if where else rule)


class SimulationError(BayesgranError, RuntimeError):
    """A model evaluation failed (non-finite result, solver did not converge)."""


class ResultExistsError(BayesgranError, FileExistsError):
    """A result file exists and ``force`` was not given."""
