"""Grading indices of a PSD: characteristic sizes d10..d63.2 and Cu, Cc.

Works on model curves (through the model's quantile, vectorised over posterior
draws) and on measured sieve curves, interpolated between the bracketing sieves in
one of the two conventions labs use (:data:`INTERPOLATIONS`): passing linear in
log size (``"log"``, the default: straight lines on the semi-log grading chart) or
linear in size (``"linear"``). Between the same two sieves the linear reading is
the larger size (an arithmetic against a geometric mean of the sieve sizes), by up to
~6 % on standard sieve sets.
"""

from __future__ import annotations

import numpy as np

from .interp import crossing
from .models import PSDModel

__all__ = ["INTERPOLATIONS", "PERCENTILES", "grading_indices", "indices_from_sizes",
           "sieve_indices", "sieve_quantile"]

INTERPOLATIONS = ("log", "linear")
"""How a measured curve is read between sieves: passing linear in log size or in size."""

PERCENTILES: dict[str, float] = {
    "d10": 0.10, "d30": 0.30, "d50": 0.50, "d60": 0.60, "d63_2": 1.0 - np.exp(-1.0),
}
"""Characteristic sizes and the passing fraction that defines each (d63_2: 1 - 1/e)."""


def indices_from_sizes(sizes: dict) -> dict:
    """Add Cu = d60/d10 and Cc = d30^2/(d10 d60) to a dict of characteristic sizes (mm)."""
    out = dict(sizes)
    out["Cu"] = sizes["d60"] / sizes["d10"]
    out["Cc"] = sizes["d30"] ** 2 / (sizes["d10"] * sizes["d60"])
    return out


def grading_indices(model: PSDModel, theta, dmax=None) -> dict:
    """Characteristic sizes (mm) and Cu, Cc (dimensionless) of a model curve.

    ``theta`` values may be arrays (e.g. posterior draws); results broadcast.
    """
    sizes = {k: model.quantile(q, theta, dmax) for k, q in PERCENTILES.items()}
    return indices_from_sizes(sizes)


def sieve_quantile(size_mm, passing, q, interp: str = "log") -> np.ndarray:
    """Size (mm) at which a measured curve passes fraction ``q``.

    Interpolation of passing between the bracketing sieves, linear in log size
    (``interp="log"``) or in size (``"linear"``); NaN where ``q`` lies outside the
    measured range (no extrapolation).
    """
    if interp not in INTERPOLATIONS:
        raise ValueError(f"interp must be one of {INTERPOLATIONS}, got {interp!r}")
    q = np.atleast_1d(np.asarray(q, float))
    return crossing(np.asarray(size_mm, float), np.asarray(passing, float), q, interp)


def sieve_indices(size_mm, passing, interp: str = "log") -> dict:
    """Characteristic sizes (mm), Cu and Cc of a measured curve (:func:`sieve_quantile`);
    NaN where an index lies outside the measured range."""
    sizes = sieve_quantile(size_mm, passing, list(PERCENTILES.values()), interp)
    return indices_from_sizes(dict(zip(PERCENTILES, sizes)))
