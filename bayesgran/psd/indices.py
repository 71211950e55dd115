"""Breakage indices of granular soils on measured sieve data and on model curves.

Theory: theory.md section 2 (thesis §2.2, eqs. T2.56-T2.57, T7.2, T8.10-T8.13).

Representation
--------------
Every PSD is its cumulative passing fraction ``P`` (0-1) sampled on a common,
strictly increasing size grid ``d`` (mm), which is the **last** axis of ``P``.
``P`` may have any leading axes (e.g. ``(chain, draw)`` of posterior draws, or
several samples); ``P`` and ``P0`` broadcast against each other on those axes and
every index comes back shaped like the broadcast leading axes (no Python loop over
draws anywhere). Between grid nodes a PSD is **linear in ln d**, which is how sieve
curves are read; integrals are therefore exact trapezoid sums over the grid for
any curve that is piecewise linear in ln d with its nodes on the grid (measured
curves: build the grid with :func:`log_grid` and ``extra=`` the sieve sizes). Model
curves are smooth, and the trapezoid sums converge as ``h^2`` (h = ln-size step):
with ``n = 400`` nodes over 2.4 decades (h ~ 0.014) the area indices of Tong curves
are within ~1e-6 (relative) of the exact integrals (tests/test_indices.py).
Characteristic sizes (d10, d50, ...) of model curves are read from the grid the
same way (error ~h^2 too); use the model's closed-form quantile when it matters.

``dmax`` (mm) is the largest size of the initial PSD: the areas end there and P0 is
expected to reach 1 at ``dmax`` (mass coarser than ``dmax`` is not counted).

``NaN`` in ``P`` means "unknown at that size" (a sieve curve below its finest
sieve when that passes more than 0 %, see :func:`passing_from_sieves`). An index that needs a size where a curve
is unknown raises :class:`IndexDomainError` (a ``ValueError``) naming the index,
the size it needs and where the curve is known; so do the quantile-based indices
when a curve does not reach the needed passing fraction on the known part of the
grid. :func:`all_indices` skips such indices.

Areas are integrated in ``P - ln d``. Hardin (1985) and Einav (2007a) draw them in
``P - log10 d``; every area index is a ratio of two areas in the same plane, so the
log base cancels.

Ultimate PSD: the fractal ``Pu(d) = (d/dmax)^(3 - Du)``, ``2 < Du < 3`` (2.6 for
carbonate sand). Its areas are integrated in closed form, not on the grid, so an
index of measured data carries no grid error; the price is that a PSD equal to
``Pu`` *sampled on the grid* gives ``Br* = 1`` only to the grid accuracy above.
"""

from __future__ import annotations

from typing import Callable, Mapping

import numpy as np

from .interp import crossing, interpolate, interpolate_each
from .models import MODELS, PSDModel

__all__ = [
    "P632", "HARDIN_D_FINE", "BBI_D_LOW", "BBI_TOP", "UNITS", "DESCRIPTIONS",
    "IndexDomainError",
    "log_grid", "passing_from_sieves", "passing_from_model", "passing_at",
    "quantile_from_grid", "ultimate_fractal", "einav_interpolated_psd",
    "br_star", "hardin_br", "muir_wood_ig", "indraratna_bbi", "marsal_bg",
    "lee_b15", "lade_b10", "xiao_br50", "hu_bu", "bf", "bp10",
    "fractal_dimension", "fractal_index_bd",
    "b_lambda", "b_lambda_from_psd", "lambda_from_d632", "ultimate_d632",
    "all_indices",
]

P632 = 1.0 - np.exp(-1.0)
"""Passing fraction at d63.2, ``1 - 1/e = 0.63212...`` (the thesis prints 0.632)."""
HARDIN_D_FINE = 0.074
"""mm, Hardin's (1985) finest size (No. 200 sieve): particles are assumed not to break below."""
BBI_D_LOW = 2.36
"""mm, lower end of Indraratna's (2005) arbitrary boundary of maximum breakage."""
BBI_TOP = 0.95
"""The boundary reaches 100 % passing at ``BBI_TOP * dmax``."""

_TOL = 1e-9  # tolerance of the [0, 1] and monotonicity checks (as bayesgran.io)

UNITS: dict[str, str] = {
    "Br_star": "1", "Br": "1", "IG": "1", "BBI": "1", "Bg": "1", "B15": "1", "B10": "1",
    "Br50": "1", "Bu": "1", "Bf": "1", "BP10": "1", "D": "1", "BD": "1", "B_lambda": "1",
}
"""Unit of every index returned by :func:`all_indices` (all dimensionless)."""

DESCRIPTIONS: dict[str, str] = {
    "Br_star": "Einav Br*: area between P and P0 / area between the fractal ultimate PSD "
               "and P0 (P - log d plane, dm to dmax)",
    "Br": "Hardin Br: area between P and P0 / area between the vertical at 0.074 mm and P0 "
          "(P - log d plane, 0.074 mm to dmax)",
    "IG": "Muir Wood IG: area between P and a uniform PSD at dmax / same for the fractal "
          "ultimate PSD (dm to dmax)",
    "BBI": "Indraratna BBI: area between P and P0 / area between the boundary line "
           "(0 % at 2.36 mm, 100 % at 0.95 dmax) and P0 (2.36 mm to dmax)",
    "Bg": "Marsal Bg: sum of the decreases of the retained fractions of the sieve classes",
    "B15": "Lee & Farhoomand B15 = d15 initial / d15 final",
    "B10": "Lade B10 = 1 - d10 final / d10 initial",
    "Br50": "Xiao & Liu Br50 = (d50 - d50 initial) / (d50 ultimate - d50 initial)",
    "Bu": "Hu relative uniformity Bu = (Cu - Cu initial) / (Cu ultimate - Cu initial)",
    "Bf": "Leslie / Nakata Bf: fraction finer than the initial dmin after the test",
    "BP10": "Cohen & Leslie BP10: increase of the fraction passing the initial d10",
    "D": "fractal dimension of P: 3 - slope of ln P against ln(d/dmax) (least squares)",
    "BD": "fractal index BD = (D - D initial) / (Du - D initial) (T7.2)",
    "B_lambda": "relative PSD index B_lambda = (lambda_i - lambda_c) / (lambda_i - lambda_u), "
                "lambda = d63.2/(dmax - d63.2) (T8.11-T8.13)",
}
"""One-line definition of every index returned by :func:`all_indices`, for reports."""


class IndexDomainError(ValueError):
    """A PSD lacks what an index needs: sizes (where it is unknown or off the grid), a
    quantile it does not reach, or a non-zero denominator. :func:`all_indices` skips
    the index; every other input error is a plain ``ValueError``."""


# --------------------------------------------------------------------------- checks

def _grid(d, name="size grid d") -> np.ndarray:
    d = np.asarray(d, dtype=float)
    if d.ndim != 1 or d.size < 2:
        raise ValueError(f"{name} must be a 1-D array of at least 2 sizes (got shape {d.shape})")
    bad = np.flatnonzero(~(np.isfinite(d) & (d > 0)))
    if bad.size:
        raise ValueError(f"{name} must hold finite sizes > 0 mm ({name}[{bad[0]}] = {d[bad[0]]})")
    bad = np.flatnonzero(np.diff(d) <= 0)
    if bad.size:
        i = bad[0] + 1
        raise ValueError(f"{name} must be strictly increasing ({name}[{i}] = {d[i]:g} mm <= "
                         f"{name}[{i - 1}] = {d[i - 1]:g} mm)")
    return d


def _psd(d: np.ndarray, P, name: str, allow_nan: bool = True) -> np.ndarray:
    """P as float, last axis on the grid, values in [0, 1] (or NaN), non-decreasing."""
    P = np.asarray(P, dtype=float)
    if P.ndim == 0 or P.shape[-1] != d.size:
        raise ValueError(f"{name} must have the {d.size} grid sizes on its last axis "
                         f"(got shape {P.shape})")
    bad = np.isinf(P) if allow_nan else ~np.isfinite(P)
    if bad.any():
        where = np.argwhere(bad)[0]
        raise ValueError(f"{name} must be finite{' or NaN (unknown)' if allow_nan else ''} "
                         f"(got {P[tuple(where)]} at d = {d[where[-1]]:g} mm)")
    bad = (P < -_TOL) | (P > 1.0 + _TOL)  # NaN compares False
    if bad.any():
        where = np.argwhere(bad)[0]
        raise ValueError(f"{name} must be a passing fraction in [0, 1] (got "
                         f"{P[tuple(where)]:g} at d = {d[where[-1]]:g} mm); percent? divide by 100")
    drop = np.diff(P, axis=-1) < -_TOL
    if drop.any():
        where = np.argwhere(drop)[0]
        k, lead = where[-1], tuple(where[:-1])
        raise ValueError(f"{name} must not decrease with size ({P[lead + (k,)]:g} at "
                         f"d = {d[k]:g} mm, {P[lead + (k + 1,)]:g} at d = {d[k + 1]:g} mm)")
    return P


def _du(Du, name="Du") -> np.ndarray:
    Du = np.asarray(Du, dtype=float)
    if not np.all((Du > 2.0) & (Du < 3.0)):
        bad = Du if Du.ndim == 0 else Du[~((Du > 2.0) & (Du < 3.0))][0]
        raise ValueError(f"ultimate fractal dimension {name} must be in (2, 3), got {bad}")
    return Du


def _positive(value, name: str) -> float:
    value = float(value)
    if not (np.isfinite(value) and value > 0):
        raise ValueError(f"{name} must be a finite size > 0 mm, got {value}")
    return value


def _dmax(d: np.ndarray, dmax, index: str) -> float:
    dmax = _positive(dmax, "dmax")
    if dmax > d[-1]:
        raise ValueError(f"{index} integrates up to dmax = {dmax:g} mm but the grid ends "
                               f"at {d[-1]:g} mm; extend the grid to dmax")
    return dmax


def _pair(d, P, P0):
    d = _grid(d)
    return d, _psd(d, P, "P"), _psd(d, P0, "P0")


def _known(d: np.ndarray, *curves) -> np.ndarray:
    """Grid nodes where every curve (all leading entries) is known (not NaN)."""
    ok = np.ones(d.size, dtype=bool)
    for P in curves:
        ok &= np.isfinite(P).reshape(-1, d.size).all(axis=0)
    return ok


def _require(index: str, d: np.ndarray, ok: np.ndarray, lo: float, hi: float) -> None:
    """Raise unless [lo, hi] is on the grid and every curve is known on the nodes used."""
    if lo < d[0]:
        raise IndexDomainError(f"{index} needs sizes down to {lo:g} mm but the grid starts "
                               f"at {d[0]:g} mm")
    if hi > d[-1]:
        raise IndexDomainError(f"{index} needs sizes up to {hi:g} mm but the grid ends at "
                               f"{d[-1]:g} mm")
    i0 = int(np.searchsorted(d, lo, side="right")) - 1  # node <= lo
    i1 = int(np.searchsorted(d, hi, side="left"))  # node >= hi
    used = ok[i0:i1 + 1]
    if used.all():
        return
    if not ok[i1]:
        known = np.flatnonzero(ok[:i1])
        above = f"above {d[known[-1]]:g} mm" if known.size else "everywhere"
        raise IndexDomainError(
            f"{index} needs sizes up to {hi:g} mm but a PSD is unknown (NaN) {above}: a sieve "
            "curve that does not reach 100 % needs dmax (passing_from_sieves(..., dmax=))")
    first = i0 + int(np.flatnonzero(~used)[-1]) + 1
    raise IndexDomainError(
        f"{index} needs sizes down to {lo:g} mm but a PSD is only known from {d[first]:g} mm "
        "up (a sieve curve is unknown below its finest sieve unless that passes 0 %)")


def _ratio(num, den, index: str, what: str, positive: bool = False):
    """num / den; a zero (or, for a breakage potential, non-positive) den is an error."""
    den = np.asarray(den, dtype=float)
    if positive and not np.all(den > 0):
        raise IndexDomainError(f"{index} is undefined: {what} is <= 0 (got {np.min(den):.6g}); "
                               "the initial PSD is not coarser than the limit PSD")
    if not np.all(den != 0):
        raise IndexDomainError(f"{index} is undefined: {what} is 0")
    return num / den


def _out(x):
    """Index value: float64 array shaped like the leading axes (np.float64 if 0-d)."""
    return np.asarray(x, dtype=float)[()]


# ------------------------------------------------------------------- interpolation

def _value_at(t: np.ndarray, F: np.ndarray, tx: float) -> np.ndarray:
    """F (..., n) at one point tx inside the nodes t."""
    return interpolate(t, F, np.array([tx]))[..., 0]


def _integral(t: np.ndarray, F: np.ndarray, ta: float, tb: float) -> np.ndarray:
    """Exact integral over [ta, tb] of F (..., n), linear between the nodes t (ln d)."""
    inner = (t > ta) & (t < tb)
    x = np.concatenate(([ta], t[inner], [tb]))
    Y = np.concatenate((_value_at(t, F, ta)[..., None], F[..., inner],
                        _value_at(t, F, tb)[..., None]), axis=-1)
    return 0.5 * np.sum((Y[..., 1:] + Y[..., :-1]) * np.diff(x), axis=-1)


def _fractal_area(lo: float, hi: float, dmax: float, beta) -> np.ndarray:
    """int_lo^hi (d/dmax)^beta dln d, closed form (lo <= hi <= dmax)."""
    return ((hi / dmax) ** beta - (lo / dmax) ** beta) / beta


# --------------------------------------------------------------------- PSD on a grid

def log_grid(d_min: float, d_max: float, n: int = 400, extra=()) -> np.ndarray:
    """Log-spaced size grid (mm) from ``d_min`` to ``d_max`` with the ``extra`` nodes.

    ``n`` log-spaced sizes (endpoints exact) plus every ``extra`` size (e.g. the sieve
    sizes of the curves, 0.074 mm, 2.36 mm, 0.95 dmax) inside ``[d_min, d_max]``;
    extras outside are dropped. A log-spaced node within 1e-9 (relative) of an extra
    node is dropped in favour of the exact extra. Returns a sorted, strictly
    increasing 1-D array. With the sieve sizes as extras, the integrals of sieve
    curves (piecewise linear in ln d) on the grid are exact.
    """
    d_min, d_max = _positive(d_min, "d_min"), _positive(d_max, "d_max")
    if not d_max > d_min:
        raise ValueError(f"d_max ({d_max:g} mm) must exceed d_min ({d_min:g} mm)")
    if int(n) != n or n < 2:
        raise ValueError(f"n must be an integer >= 2, got {n}")
    base = np.geomspace(d_min, d_max, int(n))
    base[0], base[-1] = d_min, d_max
    extra = np.asarray(extra, dtype=float).ravel()
    if not np.all(np.isfinite(extra) & (extra > 0)):
        raise ValueError("extra sizes must be finite and > 0 mm")
    extra = extra[(extra >= d_min) & (extra <= d_max)]
    if extra.size:
        gap = np.min(np.abs(np.log(base)[:, None] - np.log(extra)[None, :]), axis=1)
        base = base[gap > 1e-9]
    return np.unique(np.concatenate((base, extra)))


def passing_from_sieves(size_mm, passing, d, dmax=None) -> np.ndarray:
    """Passing fraction of a measured sieve curve on the grid ``d`` (mm).

    ``passing`` (fraction, 0-1) has the sieve sizes ``size_mm`` (mm, increasing) on
    its last axis and may have leading axes (several curves on one sieve set), e.g.
    ``passing_from_sieves(curve.size_mm, curve.passing, d, curve.metadata.get("dmax_mm"))``.

    Conventions (how a sieve curve is read):

    * between sieves: linear in ln d (as :func:`bayesgran.psd.grading.sieve_quantile`);
    * below the finest sieve: 0 if the finest sieve passes 0 % (passing cannot be
      negative nor decrease), else **NaN**: the curve is unknown there and cannot be
      extrapolated (linear in ln d never reaches 0). Indices needing those sizes
      raise :class:`IndexDomainError`;
    * ``dmax`` (mm, optional: the largest particle size) is a node where the curve
      reaches 1, linear in ln d from the last sieve below it; every sieve at or above
      ``dmax`` must pass 100 %. P = 1 above ``dmax``;
    * without ``dmax``, above the largest sieve: 1 if the curve passes 100 % there
      (within 1e-9), else NaN.

    Returns an array of shape ``passing.shape[:-1] + d.shape``.
    """
    s = _grid(size_mm, "size_mm")
    p = _psd(s, passing, "passing", allow_nan=False)
    d = _grid(d)
    full = p[..., -1] >= 1.0 - _TOL
    if dmax is not None:
        dmax = _positive(dmax, "dmax")
        at_top = s >= dmax
        short = (p[..., at_top] < 1.0 - _TOL).any(axis=tuple(range(p.ndim - 1)))
        if short.any():
            k = np.flatnonzero(at_top)[np.flatnonzero(short)[0]]
            raise ValueError(f"dmax = {dmax:g} mm but the curve passes less than 100 % at the "
                             f"{s[k]:g} mm sieve (>= dmax)")
        keep = ~at_top
        s = np.append(s[keep], dmax)
        p = np.concatenate((p[..., keep], np.ones(p.shape[:-1] + (1,))), axis=-1)
        full = np.ones(p.shape[:-1], dtype=bool)
        if s.size < 2:
            raise ValueError(f"no sieve below dmax = {dmax:g} mm")
    t, ts = np.log(d), np.log(s)
    out = interpolate(ts, p, t)
    below = (t < ts[0])[None, :]
    above = (t > ts[-1])[None, :]
    lead = out.shape[:-1]
    out = out.reshape(-1, d.size)
    zero = (p[..., 0] == 0).reshape(-1, 1)
    top = np.broadcast_to(full, lead).reshape(-1, 1)
    out = np.where(below & zero, 0.0, out)
    out = np.where(above & top, 1.0, out)
    return out.reshape(lead + d.shape)


def passing_from_model(model: PSDModel | str, theta: Mapping, dmax, d) -> np.ndarray:
    """Model cdf on the grid ``d`` (mm): shape ``broadcast(theta, dmax) + d.shape``.

    ``model`` is a :class:`PSDModel` or a name in :data:`bayesgran.psd.models.MODELS`.
    Each ``theta`` value (and ``dmax``, mm, ignored by unbounded models) is a scalar
    or an array of leading axes, e.g. posterior draws of shape ``(chain, draw)``.
    """
    if isinstance(model, str):
        if model not in MODELS:
            raise KeyError(f"unknown PSD model '{model}'; choose one of {sorted(MODELS)}")
        model = MODELS[model]
    missing = set(model.params) - set(theta)
    if missing:
        raise ValueError(f"theta lacks the {model.name} parameter(s) {sorted(missing)}")
    d = _grid(d)
    th = {k: np.asarray(theta[k], dtype=float)[..., None] for k in model.params}
    if dmax is not None:
        dmax = np.asarray(dmax, dtype=float)[..., None]
    elif model.bounded:
        raise ValueError(f"the {model.name} model is bounded: give dmax (mm)")
    lead = np.broadcast_shapes(*(v.shape[:-1] for v in th.values()),
                               () if dmax is None else dmax.shape[:-1])
    return np.broadcast_to(model.cdf(d, th, dmax), lead + d.shape).copy()


def passing_at(d, P, sizes) -> np.ndarray:
    """Grid PSD ``P`` (..., n) at other ``sizes`` (mm, 1-D), linear in ln d: (..., m).
    NaN at sizes off the grid or where P is unknown."""
    d = _grid(d)
    P = _psd(d, P, "P")
    sizes = np.atleast_1d(np.asarray(sizes, dtype=float))
    if sizes.ndim != 1 or not np.all(np.isfinite(sizes) & (sizes > 0)):
        raise ValueError("sizes must be a 1-D array of finite sizes > 0 mm")
    return interpolate(np.log(d), P, np.log(sizes))


def quantile_from_grid(d, P, q) -> np.ndarray:
    """Size (mm) at which the grid PSD ``P`` first reaches passing fraction ``q``.

    Linear in ln d between the bracketing nodes (exact for sieve curves whose sieves
    are on the grid); where ``P`` is flat at ``q`` the smallest such size is
    returned (as :func:`bayesgran.psd.grading.sieve_quantile`). NaN where ``q`` lies
    outside the known part of the curve. ``q`` broadcasts against the leading axes
    of ``P``; vectorised, no loop over curves.
    """
    d = _grid(d)
    P = _psd(d, P, "P")
    q = np.asarray(q, dtype=float)
    if not np.all((q >= 0) & (q <= 1)):
        raise ValueError(f"q must be passing fractions in [0, 1], got {q}")
    return crossing(d, P, q)


def ultimate_fractal(d, dmax, Du=2.6) -> np.ndarray:
    """Ultimate fractal PSD ``Pu = (d/dmax)^(3 - Du)`` (T2.56), 1 for d >= dmax.

    ``d`` is the grid (mm); ``Du`` in (2, 3) may be an array of leading axes.
    """
    d = _grid(d)
    dmax = _positive(dmax, "dmax")
    beta = 3.0 - _du(Du)[..., None]
    return np.where(d < dmax, (np.minimum(d, dmax) / dmax) ** beta, 1.0)


def einav_interpolated_psd(P0, Pu, br) -> np.ndarray:
    """Einav's interpolated PSD (T2.57): ``P_B = P0 (1 - Br*) + Pu Br*``.

    ``P0``, ``Pu`` (..., n) on one grid; ``br`` scalar or array of leading axes.
    Its Br* is ``br`` up to the grid error of ``Pu`` (see the module notes).
    """
    P0, Pu = np.asarray(P0, dtype=float), np.asarray(Pu, dtype=float)
    br = np.asarray(br, dtype=float)[..., None]
    return P0 * (1.0 - br) + Pu * br


# -------------------------------------------------------------------- area indices

def _default_dm(d, ok, dmax, index):
    bad = np.flatnonzero(~ok & (d <= dmax))
    if not bad.size:
        return float(d[0])
    if bad[-1] + 1 >= d.size or d[bad[-1] + 1] >= dmax:
        raise IndexDomainError(f"{index}: the PSDs are not known (NaN) just below dmax = "
                               f"{dmax:g} mm")
    return float(d[bad[-1] + 1])


def _dm(d, ok, dmax, dm, index):
    if dm is None:
        return _default_dm(d, ok, dmax, index)
    dm = _positive(dm, "dm")
    if not dm < dmax:
        raise ValueError(f"{index}: dm ({dm:g} mm) must be smaller than dmax ({dmax:g} mm)")
    return dm


def br_star(d, P, P0, dmax, Du=2.6, dm=None):
    """Einav's modified relative breakage index Br* (T2.56), dimensionless.

    ``Br* = int (P - P0) dln d / int (Pu - P0) dln d`` over ``[dm, dmax]``, with the
    ultimate fractal ``Pu = (d/dmax)^(3 - Du)``. ``dm`` (mm) is the smallest size
    considered; default: the smallest grid size from which P and P0 are both known
    (the finest sieve of a measured curve; the grid start for model curves). The
    ``Pu`` area is exact (closed form), the others are grid integrals. 0 for P = P0,
    1 for P = Pu; signed (a P locally coarser than P0 subtracts).
    """
    d, P, P0 = _pair(d, P, P0)
    beta = 3.0 - _du(Du)
    dmax = _dmax(d, dmax, "Br*")
    ok = _known(d, P, P0)
    dm = _dm(d, ok, dmax, dm, "Br*")
    _require("Br*", d, ok, dm, dmax)
    t, ta, tb = np.log(d), np.log(dm), np.log(dmax)
    num = _integral(t, P - P0, ta, tb)
    den = _fractal_area(dm, dmax, dmax, beta) - _integral(t, P0, ta, tb)
    return _out(_ratio(num, den, "Br*", "the area between Pu and P0 (breakage potential)",
                       positive=True))


def hardin_br(d, P, P0, dmax, d_fine=HARDIN_D_FINE):
    """Hardin's (1985) relative breakage index Br, dimensionless.

    ``Br = int (P - P0) dln d / int (1 - P0) dln d`` over ``[0.074 mm, dmax]``.
    Reading of the potential: the area between the vertical line at 0.074 mm, the
    100 % line and P0, i.e. ``int (1 - P0)``; it equals Hardin's
    ``int log(d/0.074) dP0`` when P0(dmax) = 1. Needs the PSDs down to ``d_fine``
    (mm, 0.074 by default): a sieve curve must include the 0.074 mm sieve (or pass
    0 % at a coarser one).
    """
    d, P, P0 = _pair(d, P, P0)
    dmax = _dmax(d, dmax, "Hardin Br")
    d_fine = _positive(d_fine, "d_fine")
    if not d_fine < dmax:
        raise IndexDomainError(f"Hardin Br needs dmax ({dmax:g} mm) above {d_fine:g} mm")
    _require("Hardin Br", d, _known(d, P, P0), d_fine, dmax)
    t, ta, tb = np.log(d), np.log(d_fine), np.log(dmax)
    num = _integral(t, P - P0, ta, tb)
    den = _integral(t, 1.0 - P0, ta, tb)
    return _out(_ratio(num, den, "Hardin Br", "the area between the 0.074 mm line and P0",
                       positive=True))


def muir_wood_ig(d, P, dmax, Du=2.6, dm=None):
    """Muir Wood's (2007) grading state index IG, dimensionless.

    Both areas are measured from a perfectly uniform PSD (all mass at dmax, P = 0
    below dmax): ``IG = int P dln d / int Pu dln d`` over ``[dm, dmax]``, Pu the
    ultimate fractal (closed form). ``dm`` as in :func:`br_star` (default: smallest
    grid size where P is known). IG > 0 for any real initial PSD; 1 for P = Pu.
    """
    d = _grid(d)
    P = _psd(d, P, "P")
    beta = 3.0 - _du(Du)
    dmax = _dmax(d, dmax, "IG")
    ok = _known(d, P)
    dm = _dm(d, ok, dmax, dm, "IG")
    _require("IG", d, ok, dm, dmax)
    t = np.log(d)
    num = _integral(t, P, np.log(dm), np.log(dmax))
    return _out(num / _fractal_area(dm, dmax, dmax, beta))


def indraratna_bbi(d, P, P0, dmax, d_low=BBI_D_LOW, top=BBI_TOP):
    """Indraratna et al.'s (2005) ballast breakage index BBI, dimensionless.

    Reading: the arbitrary boundary of maximum breakage is the straight line in the
    P - log d plane from 0 % at ``d_low`` = 2.36 mm to 100 % at ``top * dmax`` =
    0.95 dmax (100 % above). ``BBI = A / (A + B) = int (P - P0) dln d /
    int (P_boundary - P0) dln d``, both over ``[2.36 mm, dmax]`` (breakage finer
    than 2.36 mm is not counted). The boundary area is exact (closed form). Needs
    ``2.36 mm < 0.95 dmax`` (a coarse grading) and the PSDs down to 2.36 mm.
    """
    d, P, P0 = _pair(d, P, P0)
    dmax = _dmax(d, dmax, "BBI")
    d_low = _positive(d_low, "d_low")
    if not 0 < top <= 1:
        raise ValueError(f"top must be in (0, 1], got {top}")
    if not d_low < top * dmax:
        raise IndexDomainError(
            f"BBI needs its lower boundary {d_low:g} mm below {top:g} dmax = {top * dmax:g} mm "
            f"(dmax = {dmax:g} mm); it is meant for coarse (ballast) gradings")
    _require("BBI", d, _known(d, P, P0), d_low, dmax)
    t, t1, t2, tb = np.log(d), np.log(d_low), np.log(top * dmax), np.log(dmax)
    boundary = 0.5 * (t2 - t1) + (tb - t2)  # int of clip((t - t1)/(t2 - t1), 0, 1), t1..tb
    num = _integral(t, P - P0, t1, tb)
    den = boundary - _integral(t, P0, t1, tb)
    return _out(_ratio(num, den, "BBI", "the area between the boundary line and P0",
                       positive=True))


def marsal_bg(sizes, P, P0):
    """Marsal's (1967) breakage index Bg on a sieve set, as a fraction (x 100: Marsal's %).

    ``P``, ``P0`` are the passing fractions at the sieve ``sizes`` (mm, increasing;
    last axis). The classes are the pan (< sizes[0]), each (sizes[k-1], sizes[k]]
    and the class coarser than the top sieve; with retained fractions ``W``,
    ``Bg = sum over classes of max(W0 - W, 0)`` (= half the sum of |W0 - W|).
    For grid PSDs resample first: ``marsal_bg(s, passing_at(d, P, s), passing_at(d, P0, s))``.
    """
    s = _grid(sizes, "sizes")
    P, P0 = _psd(s, P, "P"), _psd(s, P0, "P0")
    if not (np.isfinite(P).all() and np.isfinite(P0).all()):
        raise IndexDomainError("Bg needs P and P0 at every sieve size, but a PSD is unknown "
                               "(NaN) at some of them")

    def retained(F):
        F = np.concatenate((np.zeros(F.shape[:-1] + (1,)), F, np.ones(F.shape[:-1] + (1,))), -1)
        return np.diff(F, axis=-1)

    return _out(np.sum(np.maximum(retained(P0) - retained(P), 0.0), axis=-1))


# ----------------------------------------------------------- characteristic sizes

def _quantile(d, P, q, index, which):
    size = quantile_from_grid(d, P, q)
    if np.isnan(size).any():
        known = np.flatnonzero(_known(d, P))
        span = (f"known from {d[known[0]]:g} to {d[known[-1]]:g} mm" if known.size
                else "unknown everywhere")
        raise IndexDomainError(f"{index} needs d{100 * q:g} of the {which} PSD, but it does not "
                               f"reach {q:g} on the known part of the grid ({span})")
    return size


def lee_b15(d, P, P0):
    """Lee & Farhoomand (1967) B15 = d15 initial / d15 final (>= 1), sizes from the grid
    (linear in ln d)."""
    d, P, P0 = _pair(d, P, P0)
    return _out(_quantile(d, P0, 0.15, "B15", "initial") / _quantile(d, P, 0.15, "B15", "final"))


def lade_b10(d, P, P0):
    """Lade et al. (1996) B10 = 1 - d10 final / d10 initial, in [0, 1)."""
    d, P, P0 = _pair(d, P, P0)
    d10i = _quantile(d, P0, 0.1, "B10", "initial")
    return _out(1.0 - _quantile(d, P, 0.1, "B10", "final") / d10i)


def xiao_br50(d, P, P0, dmax, Du=2.6):
    """Xiao & Liu (2017) Br50 = (d50 - d50i) / (d50u - d50i); d50u = dmax 0.5^(1/(3 - Du))
    from the ultimate fractal PSD."""
    d, P, P0 = _pair(d, P, P0)
    dmax = _positive(dmax, "dmax")
    d50u = dmax * 0.5 ** (1.0 / (3.0 - _du(Du)))
    d50i = _quantile(d, P0, 0.5, "Br50", "initial")
    d50 = _quantile(d, P, 0.5, "Br50", "final")
    return _out(_ratio(d50 - d50i, d50u - d50i, "Br50", "d50 ultimate - d50 initial"))


def hu_bu(d, P, P0, Du=2.6):
    """Hu et al. (2018) relative uniformity Bu = (Cu - Cui) / (Cuu - Cui), Cu = d60/d10;
    the ultimate fractal PSD has Cuu = 6^(1/(3 - Du)) whatever dmax."""
    d, P, P0 = _pair(d, P, P0)
    cuu = 6.0 ** (1.0 / (3.0 - _du(Du)))
    cui = _quantile(d, P0, 0.6, "Bu", "initial") / _quantile(d, P0, 0.1, "Bu", "initial")
    cu = _quantile(d, P, 0.6, "Bu", "final") / _quantile(d, P, 0.1, "Bu", "final")
    return _out(_ratio(cu - cui, cuu - cui, "Bu", "Cu ultimate - Cu initial"))


def bf(d, P, P0, dmin=None):
    """Leslie (1963) / Nakata et al. (1999) Bf: fraction of P finer than the initial dmin.

    ``dmin`` (mm) default: the largest grid size at which P0 is 0 (for a sieve curve,
    the coarsest sieve passing 0 %, as the curve is linear in ln d from there). A
    model P0 is > 0 at every size: give ``dmin``.
    """
    d, P, P0 = _pair(d, P, P0)
    t = np.log(d)
    if dmin is None:
        zero = P0 == 0
        if not zero.any(axis=-1).all():
            raise IndexDomainError("Bf needs the initial dmin, but P0 is > 0 at every grid size "
                                   f"down to {d[0]:g} mm; pass dmin (mm)")
        k = d.size - 1 - np.argmax(zero[..., ::-1], axis=-1)
        tx = t[k]
    else:
        tx = np.log(_positive(dmin, "dmin"))
    value = interpolate_each(t, P, tx)
    if np.isnan(value).any():
        raise IndexDomainError(f"Bf needs P at the initial dmin ({np.exp(np.max(tx)):g} mm) "
                               "where it is unknown or off the grid")
    return _out(value)


def bp10(d, P, P0):
    """Cohen & Leslie (1975) BP10 = P(d10 initial) - 0.10: increase of the fraction
    passing the initial d10."""
    d, P, P0 = _pair(d, P, P0)
    t = np.log(d)
    d10i = _quantile(d, P0, 0.1, "BP10", "initial")
    value = interpolate_each(t, P, np.log(d10i))
    if np.isnan(value).any():
        raise IndexDomainError("BP10 needs P at the initial d10, where it is unknown")
    return _out(value - 0.1)


# ------------------------------------------------------------------ fractal indices

def fractal_dimension(d, P, dmax, p_range=(0.01, 1.0)):
    """Fractal dimension D of a PSD: ``3 - slope`` of the least-squares line of ln P on
    ln(d/dmax), slope and intercept free.

    Fitted over the grid nodes with ``d <= dmax`` and ``p_range[0] <= P <= p_range[1]``
    (P > 0 is needed for the log; the default drops the fine tail below 1 %), each
    node weighted by the ln-size width it stands for, so that the fit approximates the
    continuous least squares in ln d whatever the node spacing. Closed-form weighted
    regression, vectorised. A straight fractal line (d/dmax)^(3 - D) gives D exactly.
    To fit the sieve points alone, pass the sieve sizes as ``d``.
    """
    d = _grid(d)
    P = _psd(d, P, "P")
    dmax = _positive(dmax, "dmax")
    lo, hi = (float(v) for v in p_range)
    if not 0 < lo < hi <= 1:
        raise ValueError(f"p_range must satisfy 0 < low < high <= 1, got {p_range}")
    t = np.log(d)
    width = np.zeros(d.size)
    width[:-1] += 0.5 * np.diff(t)
    width[1:] += 0.5 * np.diff(t)
    use = (P >= lo) & (P <= hi) & (d <= dmax)  # NaN compares False
    if not (use.sum(axis=-1) >= 2).all():
        raise IndexDomainError(f"fractal dimension needs at least 2 grid nodes with P in "
                               f"[{lo:g}, {hi:g}] at d <= dmax")
    w = np.where(use, width, 0.0)
    x = t - np.log(dmax)
    y = np.log(np.where(use, P, 1.0))
    sw = w.sum(axis=-1, keepdims=True)
    xm = (w * x).sum(axis=-1, keepdims=True) / sw
    ym = (w * y).sum(axis=-1, keepdims=True) / sw
    sxx = (w * (x - xm) ** 2).sum(axis=-1)
    slope = (w * (x - xm) * (y - ym)).sum(axis=-1) / sxx
    return _out(3.0 - slope)


def fractal_index_bd(d, P, P0, dmax, Du=2.6, p_range=(0.01, 1.0)):
    """Fractal breakage index BD = (D - D_i) / (Du - D_i) (T7.2), D and D_i the fractal
    dimensions of P and P0 (:func:`fractal_dimension`), Du the ultimate one."""
    d, P, P0 = _pair(d, P, P0)
    Du = _du(Du)
    D = fractal_dimension(d, P, dmax, p_range)
    Di = fractal_dimension(d, P0, dmax, p_range)
    return _out(_ratio(D - Di, Du - Di, "BD", "Du - D initial"))


def lambda_from_d632(d632, dmax):
    """Tong scale parameter lambda_p = d63.2 / (dmax - d63.2) (T3.7, T8.10); 0 < d63.2 < dmax."""
    d632, dmax = np.asarray(d632, dtype=float), np.asarray(dmax, dtype=float)
    if not np.all((d632 > 0) & (d632 < dmax)):
        raise ValueError("d63.2 must be in (0, dmax)")
    return _out(d632 / (dmax - d632))


def ultimate_d632(dmax, D=2.6, passing=P632):
    """d63.2 of the ultimate fractal PSD (T8.12): ``dmax * passing^(1/(3 - D))``.

    ``passing`` is ``1 - 1/e`` (= 0.63212..., consistent with lambda_p and
    :data:`bayesgran.psd.grading.PERCENTILES`); the thesis prints the rounded 0.632,
    pass ``passing=0.632`` to reproduce its numbers (relative difference ~1e-3).
    """
    dmax = np.asarray(dmax, dtype=float)
    if not np.all(dmax > 0):
        raise ValueError("dmax must be > 0 mm")
    return _out(dmax * float(passing) ** (1.0 / (3.0 - _du(D, "D"))))


def b_lambda(lambda_i, lambda_c, lambda_u):
    """Relative PSD index (T8.11): ``B_lambda = (lambda_i - lambda_c) / (lambda_i - lambda_u)``,
    0 at the initial and 1 at the ultimate state. Arrays broadcast."""
    li, lc, lu = (np.asarray(v, dtype=float) for v in (lambda_i, lambda_c, lambda_u))
    return _out(_ratio(li - lc, li - lu, "B_lambda", "lambda_i - lambda_u"))


def b_lambda_from_psd(d, P, P0, dmax, Du=2.6):
    """B_lambda (T8.13) of grid PSDs: lambda from the grid d63.2 of P0 and P
    (:func:`quantile_from_grid`), lambda_u from :func:`ultimate_d632`."""
    d, P, P0 = _pair(d, P, P0)
    dmax = _positive(dmax, "dmax")
    li = lambda_from_d632(_quantile(d, P0, P632, "B_lambda", "initial"), dmax)
    lc = lambda_from_d632(_quantile(d, P, P632, "B_lambda", "final"), dmax)
    lu = lambda_from_d632(ultimate_d632(dmax, Du), dmax)
    return b_lambda(li, lc, lu)


# ----------------------------------------------------------------------- all at once

def all_indices(d, P, P0, dmax, Du=2.6, sizes=None, dm=None, p_range=(0.01, 1.0),
                strict=False) -> dict:
    """Every index of :data:`DESCRIPTIONS` that the PSDs allow, as a dict.

    Each value is a float64 array shaped like the broadcast leading axes of P and P0
    (np.float64 for single curves). ``sizes`` (mm): the sieve set of Marsal's Bg
    (omitted without it). ``dm``: lower integration bound of Br* and IG. Indices that
    raise :class:`IndexDomainError` (sizes not on the known grid, BBI on a fine
    grading, Bf without an initial dmin on the grid, ...) are left out, unless
    ``strict`` (then the error propagates). Malformed inputs always raise.
    """
    d, P, P0 = _pair(d, P, P0)
    Du = _du(Du)
    dmax = _positive(dmax, "dmax")
    lead = np.broadcast_shapes(P.shape[:-1], P0.shape[:-1])
    jobs: dict[str, Callable] = {
        "Br_star": lambda: br_star(d, P, P0, dmax, Du, dm),
        "Br": lambda: hardin_br(d, P, P0, dmax),
        "IG": lambda: muir_wood_ig(d, P, dmax, Du, dm),
        "BBI": lambda: indraratna_bbi(d, P, P0, dmax),
        "B15": lambda: lee_b15(d, P, P0),
        "B10": lambda: lade_b10(d, P, P0),
        "Br50": lambda: xiao_br50(d, P, P0, dmax, Du),
        "Bu": lambda: hu_bu(d, P, P0, Du),
        "Bf": lambda: bf(d, P, P0),
        "BP10": lambda: bp10(d, P, P0),
        "D": lambda: fractal_dimension(d, P, dmax, p_range),
        "BD": lambda: fractal_index_bd(d, P, P0, dmax, Du, p_range),
        "B_lambda": lambda: b_lambda_from_psd(d, P, P0, dmax, Du),
    }
    if sizes is not None:
        jobs["Bg"] = lambda: marsal_bg(sizes, passing_at(d, P, sizes), passing_at(d, P0, sizes))
    out = {}
    for name in DESCRIPTIONS:
        if name not in jobs:
            continue
        try:
            value = jobs[name]()
        except IndexDomainError:
            if strict:
                raise
            continue
        out[name] = _out(np.array(np.broadcast_to(value, lead)))
    return out
