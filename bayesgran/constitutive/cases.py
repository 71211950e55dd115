"""The stiff and extreme triaxial cases every integrator is checked on (issue 5).

Used by ``tests/test_constitutive_extremes.py`` (finite result or clean failure,
reference agreement, initial Psi in its range) and ``benchmarks/work_precision.py``
(error against run time on the same matrix). NumPy only.
"""

from __future__ import annotations

from typing import NamedTuple

from .model import CAMBRIA_SAND, CHANGHE_ROCKFILL, Params

__all__ = ["EXTREME_AXIAL_STRAIN", "EXTREME_CASES", "ExtremeCase"]

EXTREME_AXIAL_STRAIN = 0.30
"""Final axial strain of every case (-)."""


class ExtremeCase(NamedTuple):
    """One case: a drained or undrained test from isotropic compression to ``p0_kPa``.

    ``psi0_range`` is the intended range of the state parameter at the start of
    shearing; ``kind`` what the path must do: ``"softening"`` (dense drained, through
    the peak), ``"liquefaction"`` (loose undrained, p falls; p -> 0 at 50 kPa),
    ``"dilative"`` / ``"contractive"`` (dense undrained p rises / loose drained) or
    ``"dense"`` (at 70 MPa, where breakage pulls every e_init close to the RCL).
    """

    case_id: str
    params: Params
    p0_kPa: float
    e_init: float
    drained: bool
    psi0_range: tuple[float, float]
    kind: str


_CH, _CA = CHANGHE_ROCKFILL, CAMBRIA_SAND
EXTREME_CASES = tuple(ExtremeCase(*c) for c in [
    ("changhe-dense-drained-50kPa", _CH, 50.0, 0.20, True, (-0.40, -0.35), "softening"),
    ("changhe-dense-drained-50kPa-psi-0.2", _CH, 50.0, 0.38, True, (-0.25, -0.15),
     "softening"),
    ("cambria-dense-drained-50kPa", _CA, 50.0, 0.22, True, (-0.40, -0.30), "softening"),
    ("changhe-dense-undrained-50kPa", _CH, 50.0, 0.20, False, (-0.40, -0.35), "dilative"),
    ("changhe-loose-undrained-50kPa", _CH, 50.0, 1.00, False, (0.20, 0.30), "liquefaction"),
    ("cambria-loose-undrained-50kPa-psi0.2", _CA, 50.0, 0.80, False, (0.18, 0.25),
     "liquefaction"),
    ("cambria-loose-undrained-50kPa-psi0.4", _CA, 50.0, 0.98, False, (0.35, 0.40),
     "liquefaction"),
    ("cambria-loose-drained-50kPa", _CA, 50.0, 0.98, True, (0.35, 0.40), "contractive"),
    ("changhe-dense-drained-70MPa", _CH, 7.0e4, 0.10, True, (-0.15, -0.10), "dense"),
    ("changhe-loose-undrained-70MPa", _CH, 7.0e4, 1.00, False, (0.005, 0.02), "liquefaction"),
    ("cambria-dense-drained-70MPa", _CA, 7.0e4, 0.10, True, (-0.15, -0.10), "dense"),
    ("cambria-loose-undrained-70MPa", _CA, 7.0e4, 1.20, False, (0.10, 0.15), "liquefaction"),
])
"""The extreme-case matrix: confining pressures 50 kPa and 70 MPa, Psi0 from -0.4 to
+0.4 (the +-0.4 extremes are reachable only at 50 kPa), Changhe rockfill and Cambria
sand (N = 96800, lambda = 1.12) of table 8.1."""
