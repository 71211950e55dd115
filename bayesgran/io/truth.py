"""Truth files of synthetic data: the parameters a data set was generated with.

A CSV file with ``#`` provenance lines, then the header ``material,parameter,value`` and
one row per parameter (``data/triaxial_truth.csv``). Calibrations never read it; runs
and reports show the truth beside the posterior.
"""

from __future__ import annotations

from ..errors import DataError
from ._csv import comment_block, parse_number, read_lines, records

__all__ = ["read_truth"]

_HEADER = ["material", "parameter", "value"]


def read_truth(path, material: str) -> dict[str, float]:
    """The ``parameter -> value`` rows of ``material`` in a truth file.

    Raises
    ------
    DataError
        The header is not ``material,parameter,value``, a row has another number of
        cells or a value that is not a finite number (naming its line), or no row names
        ``material`` (naming those that are there).
    """
    path = str(path)
    lines = read_lines(path)
    _, start = comment_block(lines)
    rows = records(path, lines[start:], start)
    line, header = next(rows, (start + 1, []))
    if [c.lower() for c in header] != _HEADER:
        raise DataError(f"the header must be {','.join(_HEADER)}, got {','.join(header)}",
                        path, line)
    truth, materials = {}, []
    for line, cells in rows:
        if len(cells) != 3:
            raise DataError(f"a truth row is material,parameter,value ({len(cells)} cells)",
                            path, line)
        value = parse_number(cells[2])
        if value is None:
            raise DataError(f"value {cells[2]!r} is not a finite number", path, line, "value")
        materials.append(cells[0])
        if cells[0] == material:
            truth[cells[1]] = value
    if not truth:
        raise DataError(f"no rows for material '{material}'; the file has "
                        f"{sorted(set(materials))}", path)
    return truth
