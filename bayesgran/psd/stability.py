"""Internal stability of a grading by the Kenney & Lau (1985, 1986) criterion.

Theory: theory.md section 1.4 (thesis eqs. T3.12-T3.15, fig. 3.11).

Criterion
---------
For a particle size d (mm) let F(d) = P(d) be the fraction finer than d and
H(d) = P(4d) - P(d) the fraction between d and 4d. The shape curve H/F is scanned
over the finer part of the grading, the sizes with ``F <= F_lim``, and

    min H/F <  1   ->  unstable (T3.12)
    min H/F >= 1   ->  stable   (T3.15)

The scan limit (``f_limit="auto"``) follows Kenney & Lau's convention as it is
usually cited (e.g. Li & Fannin 2008): F_lim = 0.20 for widely graded soils,
Cu > 3, and F_lim = 0.30 for narrowly graded soils, Cu <= 3, with
Cu = d60/d10. The thesis states the two limits (20 % widely graded, 30 % uniformly
graded) without the Cu boundary. When Cu cannot be found (the curve does not
reach 10 % or 60 % where it is known), the scan uses 0.30 unless Cu is
certainly > 3: a longer scan can only lower min H/F, so this is the
cautious choice.

Scan range
----------
With ``y = dmax/d`` the thesis scans ``4 <= y <= 1600`` (d from 0.063 mm to
dmax/4 for dmax = 100 mm, T3.13-T3.14); ``y_range`` changes it. Leaving out
``y < 4`` never changes a verdict: there P(4d) = 1 and H/F = 1/F - 1, which is
at least 1/F_lim - 1 >= 2.3 wherever F <= F_lim. For a model curve the scan
is d = dmax/y on a log grid of ``n_grid`` sizes plus the size where
F = F_lim, found by bisection. For a measured curve, passing is linear in
log d between sieves (as in :mod:`bayesgran.psd.grading`). H and F are then
linear in log d between the sieve sizes and a quarter of each, so H/F is monotone
between those sizes, and the minimum over the sieve sizes, their quarters and
the ends of the scan is the exact minimum of the interpolated curve. The y range
applies to a measured curve only when ``dmax`` is given. Otherwise the scan covers
every size at which the data give both P(d) and P(4d): P(4d) = 1 when 4d is
beyond the largest sieve and the curve reached 100 %, and is unknown when it did
not.

Verdicts
--------
Integer codes (:data:`STABLE` = 0, :data:`UNSTABLE` = 1,
:data:`UNDETERMINED` = 2); :func:`verdict_names` turns them into names.
"undetermined" means the criterion cannot be applied, or its result depends on
parts of the curve that are not known:

* empty scan: no size in the scan range has 0 < F <= F_lim. For a model, this
  means F > F_lim already at d = dmax/y_max, so the whole F <= F_lim part of the
  grading is finer than the finest size the assessment considers (the thesis takes
  0.063 mm as the smallest particle, so the rest is silt and clay). For data, it
  means the finest sieve already passes more than F_lim, or P(4d) is unknown
  everywhere in the range. Sizes with F = 0 do not count: with no finer fraction,
  H/F is undefined;
* measured curves only: the scan reaches no value below 1, but its smallest value
  is at an end that is set by missing data, and H/F rises from that end into the
  scan. One such end is the finest sieve, when it passes material (F > 0) and lies
  above the fine end of the y range (or no ``dmax`` is given). The other is the
  coarse end 4d = largest sieve, when the curve did not reach 100 % there. The
  values fall toward the unmeasured part, so the data cannot decide. "At an
  end" means in the end interval: between the finest sieve and the next one, or
  with 4d in the coarsest sieve interval. The values there must be strictly below
  every other value, so a constant H/F (a power law) is not caught, while the
  small wiggles that interpolation puts on the sieve spacing are. A minimum
  below 1 is a verdict ("unstable") wherever it lies, because the criterion
  needs only one size that fails.

For a model the fine end y_max is part of the definition of the criterion, not a
gap in the data, so no end rule applies (``fine_edge`` still reports whether the
minimum is there). For the Tong model, H/F tends to 4^kappa_p - 1 as d -> 0,
so finer sizes change the verdict only where kappa_p is near 1/2. The thesis
areas 3 and 4 of fig. 3.11 are a different idea. They are the (lambda_p, kappa_p)
where the sign of H/F - 1 changes between y = 4 and y = 1600 when F is ignored.
The thesis says the F <= 20 % condition decides them, and this module applies
that condition. :func:`stability_map` returns those areas as ``thesis_area``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Mapping

import numpy as np

from ..io import SieveCurve
from .grading import grading_indices
from .interp import crossing, interpolate
from .models import PSDModel, Tong, get_model

__all__ = [
    "STABLE", "UNSTABLE", "UNDETERMINED", "VERDICTS", "verdict_names",
    "F_LIMIT_WIDE", "F_LIMIT_NARROW", "CU_NARROW_MAX", "Y_RANGE",
    "KenneyLau", "kenney_lau", "StabilityMap", "stability_map",
    "InstabilityProbability", "probability_unstable",
]

STABLE, UNSTABLE, UNDETERMINED = 0, 1, 2
VERDICTS = ("stable", "unstable", "undetermined")
"""Verdict names by code: ``VERDICTS[code]``."""

F_LIMIT_WIDE = 0.20
"""Scan limit F <= 0.20 for widely graded soils (Cu > 3)."""
F_LIMIT_NARROW = 0.30
"""Scan limit F <= 0.30 for narrowly graded soils (Cu <= 3)."""
CU_NARROW_MAX = 3.0
"""Largest Cu of a narrowly graded soil."""
Y_RANGE = (4.0, 1600.0)
"""Thesis scan range of y = dmax/d (T3.14)."""

_N_GRID = 513
_CHUNK = 2 ** 20          # grid values per chunk of a model scan (memory bound)
_BISECT = 64              # halvings of a bracket in ln d (to far below 1e-12)
_F_TOL = 1e-9             # relative slack of F <= F_lim at the bisected crossing
_EDGE_RTOL = 1e-9         # an end is "the minimum" only if lower by this much
_FULL = 1.0 - 1e-12       # a measured curve at or above this reached 100 %


def verdict_names(codes) -> np.ndarray:
    """Verdict names ("stable", "unstable", "undetermined") for integer codes."""
    codes = np.asarray(codes)
    if codes.size and (not np.issubdtype(codes.dtype, np.integer)
                       or codes.min() < 0 or codes.max() >= len(VERDICTS)):
        raise ValueError(f"verdict codes must be integers 0..{len(VERDICTS) - 1} "
                         f"({', '.join(f'{i} = {n}' for i, n in enumerate(VERDICTS))})")
    return np.asarray(np.array(VERDICTS)[codes])


@dataclass(frozen=True)
class KenneyLau:
    """Result of :func:`kenney_lau`; every field has the batch shape (``()`` for one curve).

    Attributes
    ----------
    min_hf : numpy.ndarray
        Minimum of H/F over the scan; NaN when the scan is empty.
    d_min : numpy.ndarray
        Size d (mm) at which the minimum occurs; NaN when the scan is empty.
    f_at_min : numpy.ndarray
        F = P(d_min), fraction finer; NaN when the scan is empty.
    f_limit : numpy.ndarray
        Scan limit F_lim used (0.20, 0.30 or the value given).
    verdict : numpy.ndarray
        Integer codes: 0 stable, 1 unstable, 2 undetermined (see the module notes).
    fine_edge : numpy.ndarray
        True where the minimum is strictly at the fine end of the scan: the first grid
        size of a model scan, or the finest sieve interval of a measured curve.
    """

    min_hf: np.ndarray
    d_min: np.ndarray
    f_at_min: np.ndarray
    f_limit: np.ndarray
    verdict: np.ndarray
    fine_edge: np.ndarray

    @property
    def names(self) -> np.ndarray:
        """Verdicts as names."""
        return verdict_names(self.verdict)

    @property
    def stable(self) -> np.ndarray:
        return self.verdict == STABLE

    @property
    def unstable(self) -> np.ndarray:
        return self.verdict == UNSTABLE

    @property
    def undetermined(self) -> np.ndarray:
        return self.verdict == UNDETERMINED


# --------------------------------------------------------------------------- checks

def _check_f_limit(f_limit):
    """None for "auto", else the limit as a float in (0, 1)."""
    if isinstance(f_limit, str):
        if f_limit != "auto":
            raise ValueError(f"f_limit must be 'auto' or a number in (0, 1), got {f_limit!r}")
        return None
    value = np.asarray(f_limit, dtype=float)
    if not np.all((value > 0) & (value < 1)):
        raise ValueError(f"f_limit must lie in (0, 1) (a fraction, not percent), got {f_limit!r}")
    return value


def _check_y_range(y_range) -> tuple[float, float]:
    try:
        y_min, y_max = (float(v) for v in y_range)
    except (TypeError, ValueError):
        raise ValueError(f"y_range must be two numbers (y_min, y_max), got {y_range!r}") from None
    if not (math.isfinite(y_max) and 1.0 <= y_min < y_max):
        raise ValueError(f"y_range = dmax/d must satisfy 1 <= y_min < y_max < inf, "
                         f"got {y_range!r}")
    return y_min, y_max


def _check_dmax(dmax, what: str) -> np.ndarray:
    if dmax is None:
        raise ValueError(f"dmax (mm) is required for {what}: the scan range is y = dmax/d")
    dmax = np.asarray(dmax, dtype=float)
    if not np.all(np.isfinite(dmax) & (dmax > 0)):
        raise ValueError(f"dmax must be finite and > 0 mm, got {dmax!r}")
    return dmax


def _f_limit_from_cu(cu, f_fixed):
    """Scan limit: the given one, else 0.30 for Cu <= 3 or unknown Cu, 0.20 for Cu > 3."""
    if f_fixed is not None:
        return np.broadcast_to(f_fixed, np.shape(cu)).astype(float)
    return np.where(np.asarray(cu) > CU_NARROW_MAX, F_LIMIT_WIDE, F_LIMIT_NARROW)


# ----------------------------------------------------------------------- model scan

def _bisect_log(logp, log_q, lo, hi):
    """Largest ln d in [lo, hi] (arrays) with logp(d) <= log_q, for a non-decreasing curve
    with logp(e^lo) <= log_q: bisection in ln d, vectorised over the batch."""
    for _ in range(_BISECT):
        mid = 0.5 * (lo + hi)
        below = logp(np.exp(mid)[..., None])[..., 0] <= log_q
        lo, hi = np.where(below, mid, lo), np.where(below, hi, mid)
    return lo


def _scan_function(logp, dmax, f_lim, y_range, n_grid) -> dict:
    """Kenney & Lau scan of a curve given as ``logp(d) = log P(d)``.

    ``dmax`` and ``f_lim`` have the batch shape B (or broadcast to it); ``logp`` takes
    sizes of shape (*B, m) and returns (*B, m).
    """
    y_min, y_max = y_range
    y = np.geomspace(y_max, y_min, n_grid)                   # fine -> coarse
    d = np.asarray(dmax, float)[..., None] / y               # (*B, n), ascending
    lp = logp(d)
    d = np.broadcast_to(d, lp.shape)
    shape = lp.shape[:-1]
    if np.any(np.isnan(lp)):
        raise ValueError("the PSD curve gives NaN passing fractions in the scan range")
    p = np.exp(lp)
    if np.any(np.diff(p, axis=-1) < -1e-12) or np.any(p > 1.0 + 1e-12):
        raise ValueError("passing P(d) must be a non-decreasing fraction in [0, 1] "
                         "(got a decrease or a value above 1 on the scan grid)")
    lp4 = logp(4.0 * d)
    log_lim = np.log(np.broadcast_to(f_lim, shape))

    # the size where F = F_lim: bracketed on the grid, then bisected
    k = np.sum(lp <= log_lim[..., None], axis=-1)
    cross = (k > 0) & (k < n_grid)
    kk = np.clip(k, 1, n_grid - 1)[..., None]
    log_d = np.log(d)
    lo = np.take_along_axis(log_d, kk - 1, axis=-1)[..., 0]
    hi = np.take_along_axis(log_d, kk, axis=-1)[..., 0]
    lo = np.where(cross, lo, log_d[..., 0])
    hi = np.where(cross, hi, log_d[..., 0])
    d_f = np.exp(_bisect_log(logp, log_lim, lo, hi))[..., None]
    lp_f, lp4_f = logp(d_f), logp(4.0 * d_f)

    L = np.concatenate([lp, lp_f], axis=-1)
    L4 = np.concatenate([lp4, lp4_f], axis=-1)
    D = np.concatenate([d, np.broadcast_to(d_f, shape + (1,))], axis=-1)
    tol = np.concatenate([np.zeros(shape + (n_grid,)),
                          np.full(shape + (1,), _F_TOL)], axis=-1)
    column_ok = np.concatenate([np.ones(shape + (n_grid,), bool), cross[..., None]], axis=-1)
    valid = column_ok & (L > -np.inf) & (L <= log_lim[..., None] + tol)
    hf = np.where(valid, np.expm1(np.where(valid, L4 - L, 0.0)), np.inf)

    defined = lp > -np.inf
    hf_all = np.expm1(np.where(defined, lp4 - lp, 0.0))
    return _summarise(hf, D, L, valid) | {
        "any_below": np.any(defined & (hf_all < 1.0), axis=-1),
        "any_above": np.any(defined & (hf_all >= 1.0), axis=-1),
    }


def _summarise(hf, D, L, valid) -> dict:
    """Minimum over the last axis and where it is; NaN where nothing is valid."""
    empty = ~np.any(valid, axis=-1)
    i = np.argmin(hf, axis=-1)[..., None]
    min_hf = np.take_along_axis(hf, i, axis=-1)[..., 0]
    d_min = np.take_along_axis(D, i, axis=-1)[..., 0]
    f_min = np.exp(np.take_along_axis(L, i, axis=-1)[..., 0])
    others = np.min(hf[..., 1:], axis=-1) if hf.shape[-1] > 1 else np.full(empty.shape, np.inf)
    fine_edge = valid[..., 0] & (hf[..., 0] < others * (1.0 - _EDGE_RTOL))
    nan = np.where(empty, np.nan, 1.0)
    verdict = np.where(empty, UNDETERMINED, np.where(min_hf < 1.0, UNSTABLE, STABLE))
    return {"min_hf": min_hf * nan, "d_min": d_min * nan, "f_at_min": f_min * nan,
            "verdict": verdict.astype(np.int8), "fine_edge": fine_edge & ~empty}


def _model_scan(model: PSDModel, theta, dmax, f_fixed, y_range, n_grid, extras=False):
    """Scan of a PSD model, vectorised over the parameter arrays (processed in chunks)."""
    missing = [name for name in model.params if name not in theta]
    if missing:
        raise ValueError(f"theta lacks parameter(s) {missing} of the {model.name} model "
                         f"(needs {list(model.params)})")
    arrays = {k: np.asarray(theta[k], dtype=float) for k in model.params}
    for k, v in arrays.items():
        if not np.all(np.isfinite(v)):
            raise ValueError(f"theta[{k!r}] has non-finite values")
    dmax = _check_dmax(dmax, "a model curve")
    shape = np.broadcast_shapes(*(v.shape for v in arrays.values()), dmax.shape,
                                np.shape(f_fixed) if f_fixed is not None else ())
    flat = {k: np.broadcast_to(v, shape).reshape(-1) for k, v in arrays.items()}
    dflat = np.broadcast_to(dmax, shape).reshape(-1)
    if f_fixed is None:
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            cu = grading_indices(model, flat, dflat)["Cu"]
        f_lim = _f_limit_from_cu(np.where(np.isfinite(cu), cu, np.nan), None)
    else:
        f_lim = np.broadcast_to(f_fixed, shape).reshape(-1).astype(float)
    n = flat[model.params[0]].size
    step = max(1, _CHUNK // n_grid)
    parts = []
    for start in range(0, n, step):
        sl = slice(start, min(n, start + step))
        th = {k: v[sl, None] for k, v in flat.items()}
        dm = dflat[sl, None]

        def logp(d, th=th, dm=dm):
            return model.logcdf(d, th, dm)

        with np.errstate(divide="ignore", invalid="ignore", over="ignore", under="ignore"):
            parts.append(_scan_function(logp, dflat[sl], f_lim[sl], y_range, n_grid))
    keys = parts[0].keys() if extras else ("min_hf", "d_min", "f_at_min", "verdict", "fine_edge")
    out = {k: np.concatenate([part[k] for part in parts], axis=0).reshape(
        shape + parts[0][k].shape[1:]) for k in keys}
    out["f_limit"] = f_lim.reshape(shape)
    return out


def _callable_scan(func: Callable, dmax, f_fixed, y_range, n_grid):
    """Scan of a user function P(d) (vectorised over d; parameters broadcast inside)."""
    dmax = _check_dmax(dmax, "a function P(d)")

    def logp(d):
        p = np.asarray(func(d), dtype=float)
        if np.any(p < 0):
            raise ValueError("P(d) returned a negative passing fraction")
        return np.log(p)

    with np.errstate(divide="ignore", invalid="ignore", over="ignore", under="ignore"):
        probe = logp(np.asarray(dmax, float)[..., None] / np.geomspace(*y_range[::-1], n_grid))
        shape = probe.shape[:-1]
        dm = np.broadcast_to(dmax, shape)
        if f_fixed is None:
            cu = _callable_cu(logp, dm)
            f_lim = _f_limit_from_cu(cu, None)
        else:
            f_lim = np.broadcast_to(f_fixed, shape).astype(float)
        out = _scan_function(logp, dm, f_lim, y_range, n_grid)
    out["f_limit"] = np.asarray(f_lim, float)
    return out


def _callable_cu(logp, dmax):
    """Cu = d60/d10 of a function P(d) by bisection on [1e-12 dmax, dmax]; NaN if not reached."""
    lo = np.log(dmax * 1e-12)
    hi = np.log(dmax) + 0.0 * lo
    sizes = []
    for q in (0.10, 0.60):
        log_q = np.log(q)
        ok = (logp(np.exp(lo)[..., None])[..., 0] <= log_q) & (
            logp(np.exp(hi)[..., None])[..., 0] >= log_q)
        sizes.append(np.where(ok, np.exp(_bisect_log(logp, log_q, lo, hi)), np.nan))
    return sizes[1] / sizes[0]


# ------------------------------------------------------------------------ data scan

def _check_sieves(size_mm, passing):
    size = np.asarray(size_mm, dtype=float)
    p = np.asarray(passing, dtype=float)
    if size.ndim != 1 or p.shape != size.shape:
        raise ValueError(f"size_mm and passing must be 1-D arrays of the same length "
                         f"(got shapes {size.shape} and {p.shape})")
    if size.size < 2:
        raise ValueError("a sieve curve needs at least 2 sieves")
    if not (np.all(np.isfinite(size)) and np.all(np.isfinite(p))):
        raise ValueError("sieve sizes and passing fractions must be finite")
    if np.any(size <= 0) or np.any(np.diff(size) <= 0):
        raise ValueError("sieve sizes must be > 0 mm and strictly increasing")
    if np.any(p < 0) or np.any(p > 1):
        raise ValueError(f"passing must be a fraction in [0, 1] (not percent); got values "
                         f"from {p.min():g} to {p.max():g}")
    bad = np.flatnonzero(np.diff(p) < 0)
    if bad.size:
        i = bad[0]
        raise ValueError(f"passing must not decrease with size: {p[i + 1]:g} at "
                         f"{size[i + 1]:g} mm < {p[i]:g} at {size[i]:g} mm")
    return size, p


def _data_scan(size_mm, passing, dmax, f_fixed, y_range) -> dict:
    size, p = _check_sieves(size_mm, passing)
    if f_fixed is not None and np.ndim(f_fixed):
        raise ValueError("f_limit must be a single number for one sieve curve")
    log_s = np.log(size)
    full = p[-1] >= _FULL
    domain_lo, domain_hi = 0.0, np.inf
    if dmax is not None:
        dmax = float(_check_dmax(dmax, "a sieve curve"))
        retaining = size[p < _FULL]
        if retaining.size and dmax < retaining[-1] * (1 - 1e-12):
            raise ValueError(f"dmax = {dmax:g} mm is smaller than the {retaining[-1]:g} mm "
                             "sieve, which retains material")
        domain_lo, domain_hi = dmax / y_range[1], dmax / y_range[0]

    def passing_at(d):
        """Passing at d (mm): the finest sieve's below it, 1 (or unknown) above the top."""
        d = np.asarray(d, dtype=float)
        inside = interpolate(log_s, p, np.log(np.clip(d, size[0], size[-1])).ravel())
        return np.where(d > size[-1], 1.0 if full else np.nan, inside.reshape(d.shape))

    def size_at(q):
        """Size (mm) where the interpolated curve first exceeds q (the finest sieve if it
        does there already); NaN if never."""
        return size[0] if q < p[0] else float(crossing(size, p, q, last=True))

    if f_fixed is None:
        d10, d60 = size_at(0.10), size_at(0.60)
        if p[0] > 0.10 and np.isfinite(d60):       # d10 below the finest sieve
            cu = d60 / size[0] if d60 / size[0] > CU_NARROW_MAX else np.nan  # a lower bound
        else:
            cu = d60 / d10
        f_lim = float(_f_limit_from_cu(cu, None))
    else:
        f_lim = float(f_fixed)

    # scan interval [a, b]: data, domain, F <= F_lim and P(4d) known
    a = max(size[0], domain_lo)
    d_f = size_at(f_lim)                               # sup{d: P(d) <= F_lim}
    d_f = size[-1] if np.isnan(d_f) else d_f
    known_4d = np.inf if full else size[-1] / 4.0
    b = min(d_f, domain_hi, known_4d)
    fine_cut = a == size[0] and size[0] > domain_lo and p[0] > 0
    coarse_cut = known_4d < min(d_f, domain_hi)
    nan = {"min_hf": np.nan, "d_min": np.nan, "f_at_min": np.nan, "fine_edge": False}
    if a > b * (1 + 1e-12) or p[0] > f_lim:
        return nan | {"verdict": UNDETERMINED, "f_limit": f_lim}
    b = max(a, b)
    cand = np.concatenate([[a], size, size / 4.0, [b]])
    cand = np.unique(cand[(cand >= a) & (cand <= b)])
    cand[0], cand[-1] = a, b
    F, P4 = passing_at(cand), passing_at(4.0 * cand)
    valid = (F > 0) & (F <= f_lim * (1 + _F_TOL)) & np.isfinite(P4)
    hf = np.where(valid, (P4 - F) / np.where(valid, F, 1.0), np.inf)
    out = _summarise(hf, cand, np.log(np.where(F > 0, F, 1.0)), valid)
    out = {k: np.asarray(v)[()] for k, v in out.items()}
    # the end zones: the finest sieve interval of the scan, and the coarsest interval of
    # the 4d sieve grid (interpolation makes H/F wiggle on the sieve spacing, so a
    # minimum "at the end" means in the end interval, strictly below the rest)
    above = size[size > a]
    fine_zone = cand < (above[0] if above.size else np.inf)
    quarters = size[size / 4.0 < b] / 4.0
    coarse_zone = cand > (quarters[-1] if quarters.size else -np.inf)
    fine_edge, coarse_edge = (_zone_is_minimum(hf, valid, zone)
                              for zone in (fine_zone, coarse_zone))
    out["fine_edge"] = fine_edge
    verdict = int(out["verdict"])
    if verdict == STABLE and ((fine_cut and fine_edge) or (coarse_cut and coarse_edge)):
        verdict = UNDETERMINED
    out["verdict"] = verdict
    out["f_limit"] = f_lim
    return out


def _zone_is_minimum(hf, valid, zone) -> bool:
    """True if the valid values in ``zone`` reach strictly below all values outside it."""
    if not np.any(valid & zone):
        return False
    rest = hf[~zone]
    return bool(rest.size == 0 or hf[zone].min() < rest.min() * (1.0 - _EDGE_RTOL))


# --------------------------------------------------------------------------- public

def kenney_lau(curve, theta: Mapping | None = None, dmax=None, *, f_limit="auto",
               y_range=Y_RANGE, n_grid: int = _N_GRID) -> KenneyLau:
    """Kenney & Lau internal stability (min H/F over F <= F_lim) of a grading.

    Parameters
    ----------
    curve : SieveCurve, (size_mm, passing), PSDModel, str or callable
        A measured curve: a :class:`~bayesgran.io.SieveCurve`, or a pair of 1-D arrays
        of sieve sizes (mm, increasing) and passing fractions (0-1, non-decreasing).
        A model curve: a :class:`PSDModel` or a model name, with ``theta``. Or a
        function ``P(d)`` of size in mm that broadcasts: for ``d`` of shape
        (..., m) it returns shape (..., m), with any parameter arrays given a
        trailing length-1 axis inside the function.
    theta : mapping, optional
        Model parameters (for a model). Arrays with any common leading shape,
        e.g. posterior draws (chain, draw). The result has that shape and is
        computed without a Python loop over draws.
    dmax : float or array, optional
        Largest particle size (mm). Required for models and functions, because
        the scan range is y = dmax/d in ``y_range``. Optional for data: when
        given, the scan is also limited to that y range.
    f_limit : "auto" or float in (0, 1)
        Scan limit F_lim. "auto" uses 0.20 for Cu > 3 (widely graded) and 0.30
        for Cu <= 3 (narrowly graded, or Cu unknown).
    y_range : (y_min, y_max)
        Range of dmax/d, default (4, 1600) as in the thesis.
    n_grid : int
        Log-spaced sizes of a model scan (the F = F_lim size is added exactly).

    Returns
    -------
    KenneyLau
        min H/F, the size where it occurs, F there, F_lim, verdict codes.
    """
    f_fixed = _check_f_limit(f_limit)
    y_range = _check_y_range(y_range)
    if isinstance(curve, SieveCurve) or (isinstance(curve, (tuple, list)) and len(curve) == 2):
        if theta is not None:
            raise ValueError("theta is for model curves; a sieve curve takes none")
        size, passing = ((curve.size_mm, curve.passing) if isinstance(curve, SieveCurve)
                         else curve)
        out = _data_scan(size, passing, dmax, f_fixed, y_range)
    else:
        n_grid = int(n_grid)
        if n_grid < 3:
            raise ValueError(f"n_grid must be >= 3, got {n_grid}")
        if isinstance(curve, str):
            curve = get_model(curve)
        if isinstance(curve, PSDModel):
            if theta is None:
                raise ValueError(f"theta (parameters {list(curve.params)}) is required "
                                 f"for the {curve.name} model")
            out = _model_scan(curve, theta, dmax, f_fixed, y_range, n_grid)
        elif callable(curve):
            if theta is not None:
                raise ValueError("theta is for PSDModel curves; a function P(d) "
                                 "carries its own parameters")
            out = _callable_scan(curve, dmax, f_fixed, y_range, n_grid)
        else:
            raise ValueError("curve must be a SieveCurve, a (size_mm, passing) pair, a "
                             f"PSDModel, a model name or a function P(d); got {type(curve)}")
    return KenneyLau(**{k: np.asarray(out[k], dtype=float) for k in
                        ("min_hf", "d_min", "f_at_min", "f_limit")},
                     verdict=np.asarray(out["verdict"], dtype=np.int8),
                     fine_edge=np.asarray(out["fine_edge"], dtype=bool))


# ------------------------------------------------------------------------------ map

@dataclass(frozen=True)
class StabilityMap:
    """Kenney & Lau verdicts of the Tong model on a (lambda_p, kappa_p) grid.

    2-D fields are indexed ``[i_kappa, j_lambda]`` (rows kappa_p, columns lambda_p),
    as ``contourf(lambda_p, kappa_p, field)`` expects. The Tong model depends
    on d only through y = dmax/d, so the map does not depend on dmax.

    Attributes
    ----------
    lambda_p, kappa_p : numpy.ndarray
        The grids (1-D).
    verdict : numpy.ndarray
        Codes 0 stable, 1 unstable, 2 undetermined (F > F_lim already at y_max).
    min_hf : numpy.ndarray
        min H/F over the scan (NaN where undetermined).
    f_limit : numpy.ndarray
        Scan limit used at each point.
    thesis_area : numpy.ndarray
        The thesis' fig. 3.11 areas, which ignore F: 1 where H/F < 1 at every y
        in ``y_range`` (area 1, unstable), 2 where H/F >= 1 at every y (area 2,
        stable), 0 where the sign changes with y (areas 3 and 4, which the F limit
        decides).
    y_range : tuple
        Scan range of y = dmax/d.
    """

    lambda_p: np.ndarray
    kappa_p: np.ndarray
    verdict: np.ndarray
    min_hf: np.ndarray
    f_limit: np.ndarray
    thesis_area: np.ndarray
    y_range: tuple


def _check_grid(grid, name: str) -> np.ndarray:
    g = np.asarray(grid, dtype=float)
    if g.ndim != 1 or g.size < 2:
        raise ValueError(f"{name} must be a 1-D grid of at least 2 values (got shape {g.shape})")
    if not np.all(np.isfinite(g) & (g > 0)):
        raise ValueError(f"{name} grid values must be finite and > 0 (got min {np.min(g):g})")
    if np.any(np.diff(g) <= 0):
        raise ValueError(f"{name} grid must be strictly increasing")
    return g


_DEFAULT_LAMBDA = (1e-3, 1e2)
_DEFAULT_KAPPA = (0.1, 4.0)


def stability_map(lambda_grid=None, kappa_grid=None, *, f_limit="auto", y_range=Y_RANGE,
                  n_grid: int = 257) -> StabilityMap:
    """Kenney & Lau verdict and min H/F of the Tong model over a (lambda_p, kappa_p) grid.

    The criterion is the one in :func:`kenney_lau`. The default grids are 121 log-spaced
    lambda_p in [1e-3, 1e2] and 121 log-spaced kappa_p in [0.1, 4]. The map is the
    thesis' fig. 3.11 with the F <= F_lim condition applied, which decides the
    thesis' areas 3 and 4.
    """
    lam = _check_grid(np.geomspace(*_DEFAULT_LAMBDA, 121) if lambda_grid is None
                      else lambda_grid, "lambda_grid")
    kap = _check_grid(np.geomspace(*_DEFAULT_KAPPA, 121) if kappa_grid is None
                      else kappa_grid, "kappa_grid")
    y_range = _check_y_range(y_range)
    theta = {"lambda_p": lam[None, :], "kappa_p": kap[:, None]}
    out = _model_scan(Tong(), theta, 1.0, _check_f_limit(f_limit), y_range, int(n_grid),
                      extras=True)
    area = np.where(~out["any_above"], 1, np.where(~out["any_below"], 2, 0)).astype(np.int8)
    return StabilityMap(lam, kap, out["verdict"], out["min_hf"], out["f_limit"], area, y_range)


# ---------------------------------------------------------------------- probability

@dataclass(frozen=True)
class InstabilityProbability:
    """Posterior probability that a grading is internally unstable (Kenney & Lau).

    Attributes
    ----------
    p_unstable : float
        Fraction of all draws whose verdict is "unstable" (undetermined draws are in
        the denominator and not counted as unstable).
    se : float
        Monte Carlo standard error sqrt(p (1 - p) / n_eff).
    interval : tuple of float
        95 % Wilson score interval with n_eff (not empty-width at p = 0 or 1).
    n_draws, n_unstable, n_stable, n_undetermined : int
        Counts of draws.
    n_eff : float
        Effective sample size used (n_draws unless ``ess`` was given).
    stability : KenneyLau
        The per-draw results (leading shape of the draws).
    """

    p_unstable: float
    se: float
    interval: tuple
    n_draws: int
    n_unstable: int
    n_stable: int
    n_undetermined: int
    n_eff: float
    stability: KenneyLau

    @property
    def p_unstable_max(self) -> float:
        """Upper bound if every undetermined draw were unstable."""
        return (self.n_unstable + self.n_undetermined) / self.n_draws

    def __str__(self) -> str:
        lo, hi = self.interval
        return (f"P(unstable) = {self.p_unstable:.3f} +/- {self.se:.3f} (MC s.e.; 95 % "
                f"{lo:.3f}-{hi:.3f}) from {self.n_draws} draws: {self.n_unstable} unstable, "
                f"{self.n_stable} stable, {self.n_undetermined} undetermined "
                f"(n_eff = {self.n_eff:g})")


def probability_unstable(model, theta_draws: Mapping, dmax, *, ess: float | None = None,
                         **options) -> InstabilityProbability:
    """Fraction of posterior draws that the Kenney & Lau criterion finds unstable.

    Parameters
    ----------
    model : PSDModel or str
        The PSD model.
    theta_draws : mapping
        Parameter draws, arrays with any common leading shape (for example (chain, draw)).
    dmax : float or array
        Largest particle size (mm), broadcast with the draws.
    ess : float, optional
        Effective sample size of the draws for the standard error. By default the draws
        are treated as independent (n_eff = number of draws). For MCMC draws, pass the
        ESS of the unstable indicator, e.g. ``arviz.ess`` of
        ``stability.unstable``.
    **options
        ``f_limit``, ``y_range``, ``n_grid`` of :func:`kenney_lau`.
    """
    if isinstance(model, str):
        model = get_model(model)
    if not isinstance(model, PSDModel):
        raise ValueError(f"model must be a PSDModel or a model name, got {type(model)}")
    result = kenney_lau(model, theta_draws, dmax, **options)
    n = int(result.verdict.size)
    if n == 0:
        raise ValueError("theta_draws holds no draws")
    n_unstable = int(np.sum(result.unstable))
    n_stable = int(np.sum(result.stable))
    n_eff = float(n if ess is None else ess)
    if not (math.isfinite(n_eff) and n_eff > 0):
        raise ValueError(f"ess must be a finite number > 0, got {ess!r}")
    p = n_unstable / n
    se = math.sqrt(p * (1.0 - p) / n_eff)
    z = 1.959963984540054
    denom = 1.0 + z * z / n_eff
    centre = (p + z * z / (2.0 * n_eff)) / denom
    half = z * math.sqrt(p * (1.0 - p) / n_eff + z * z / (4.0 * n_eff * n_eff)) / denom
    return InstabilityProbability(p, se, (max(0.0, centre - half), min(1.0, centre + half)),
                                  n, n_unstable, n_stable, n - n_unstable - n_stable, n_eff,
                                  result)
