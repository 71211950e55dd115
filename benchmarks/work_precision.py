"""Work-precision of the triaxial integrators against the SciPy Radau reference (rtol 1e-10).

Schemes: ``thesis`` (explicit Euler, compliance form) and ``stiffness`` (RK2 midpoint,
stiffness form) of :mod:`bayesgran.constitutive.paths` at several constant step counts,
and the adaptive Dormand-Prince 5(4) of :mod:`bayesgran.constitutive.adaptive` at
several rtol (atol = rtol / 100).

Parameter sets and paths:

* the two table-8.1 programmes (theory §6): Changhe rockfill (e_init = 0.35, chosen,
  not in the thesis; e1 to 25 %) and Cambria sand (e_init = 0.52; e1 to 40 %), a few
  drained and undrained p0 each, all tests of a programme in one ``vmap``;
* "prior draws": 24 parameter sets drawn with ``draw_prior`` from
  ``CONSTITUTIVE_PRIORS`` with N overridden by the rockfill scene's prior
  LogNormal(ln 2, 0.5), fixed seed (:data:`PRIOR_SEED`); each a programme of a drained
  and an undrained test at p0 = 400 and 4000 kPa (4 tests), e_init = 0.35, e1 to 25 %;
* "extremes": the 12 cases of the extreme-case matrix
  (:data:`bayesgran.constitutive.cases.EXTREME_CASES`, shared with the tests: Psi0
  -0.4 .. +0.4, 50 kPa and 70 MPa, dense drained through the peak, loose undrained
  toward liquefaction), one test each, e1 to 30 %.

Errors at 51 equally spaced e1 points per test, each normalised by the peak magnitude
of that reference curve: ``|x - x_ref| / max|x_ref|``; "max" is the largest over points
and tests, "rms" the RMS over all of them; q for all tests, eps_v for drained and pore
pressure u for undrained tests. Errors are taken only over the paths where both the
scheme (status 0) and the reference succeed; failures are counted, never dropped
silently: ``n_failed`` (scheme status != 0), ``n_ref_failed`` (the Radau reference
raised, stopped before the final strain or went non-finite), ``n_ok_ref_failed`` (the
scheme reports success where the reference failed: nothing to check it against),
``n_ref_liquefied`` (reference succeeded with min p < 1e-6 p0). For the two sets, each
setting is summarised over the parameter sets ("members") by the median and the max
of the per-member max error.

Wall time: median of repeats of the jit-compiled programme after a warm-up call. rhs
evaluations: total over the programme (Euler 1, RK2 2 per step; adaptive as counted).
A Radau reference solve that takes longer than :data:`REF_TIMEOUT_S` is stopped and
counted as a reference failure (none did in the runs so far; they take < 1 s).

Speed against NumPy, measured in the same run:

* the calibration default, adaptive DP5(4) at rtol = 1e-6, atol = 1e-9
  (:func:`~bayesgran.constitutive.adaptive.simulate_programme_adaptive`, all tests in
  one ``vmap``) against ``scipy.integrate.solve_ivp(method="RK45")`` (the same
  Dormand-Prince 5(4) pair, stepping in a Python loop) on the NumPy right-hand side
  ``model.triaxial_rates(xp=numpy)``, test by test, with the same rtol and the same
  atol scaling (atol relative to p0 for p, q and W_p, absolute for the strains and e)
  and the same step limit (10000 attempted steps = 60001 rhs evaluations; without it
  RK45 creeps on for ever with steps of ~1e-13 at a drained limit point of one prior
  draw); both timed as the median of repeats, both errors against the reference. The
  speed-up is reported per programme and, for the sets, as median/min/max over the
  members (also over the members where neither fails: a failed path costs RK45 its
  whole step limit, while the JAX scheme may stop early);
* the stiffness RK2 as a plain NumPy per-step Python loop over the same model
  functions (xp=numpy) against the JAX programme at the same step count.

Outputs: reports/bench/work_precision.json (``results``: the two programmes;
``sets``: ``prior_draws`` and ``extremes``, each with per-member results, ``summary``
per scheme and setting, and ``default_vs_scipy_rk45``) and work_precision.png (one row
per programme / set: the worst of the q, eps_v, u max errors against wall time and
against rhs evaluations; for the sets the median (solid) and max (dashed) over the
members, with the count of failed paths next to a point).
Usage: python benchmarks/work_precision.py [--quick]; about 2 min on 2 cores, --quick
(one drained + one undrained test per programme, 2 settings per scheme, 4 prior draws,
all 12 extremes) about 1 min.
"""

from __future__ import annotations

import argparse
import contextlib
import math
import os
import signal
import statistics
import subprocess
import sys
import time
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import jax

jax.config.update("jax_enable_x64", True)

from _benchutil import OUT_DIR, REPO, save_figure, write_json
from scipy.integrate import solve_ivp

from bayesgran.constitutive import model as cm
from bayesgran.constitutive.adaptive import simulate_programme_adaptive
from bayesgran.constitutive.cases import EXTREME_AXIAL_STRAIN, EXTREME_CASES
from bayesgran.constitutive.paths import simulate_programme
from bayesgran.constitutive.reference import reference_triaxial
from bayesgran.inference.priors import CONSTITUTIVE_PRIORS, draw_prior

N_OUT = 51
PROGRAMMES_FULL = {
    "changhe": {"theta": cm.CHANGHE_ROCKFILL, "e_init": 0.35, "axial_strain": 0.25,
              "drained_p0": [400.0, 2000.0, 4000.0], "undrained_p0": [400.0, 2000.0, 4000.0]},
    "cambria": {"theta": cm.CAMBRIA_SAND, "e_init": 0.52, "axial_strain": 0.40,
              "drained_p0": [2100.0, 15000.0, 52000.0],
              "undrained_p0": [6400.0, 34000.0, 68900.0]},
}
PROGRAMMES_QUICK = {
    "changhe": {**PROGRAMMES_FULL["changhe"], "drained_p0": [800.0], "undrained_p0": [2000.0]},
    "cambria": {**PROGRAMMES_FULL["cambria"], "drained_p0": [4000.0], "undrained_p0": [34000.0]},
}
SETTINGS_FULL = {"thesis": [100, 400, 1600, 6400], "stiffness": [50, 200, 800, 3200],
                 "adaptive": [1e-3, 1e-4, 1e-6, 1e-8, 1e-10]}
SETTINGS_QUICK = {"thesis": [100, 1000], "stiffness": [50, 500],
                  "adaptive": [1e-4, 1e-8]}

DEFAULT_RTOL, DEFAULT_ATOL, DEFAULT_MAX_STEPS = 1e-6, 1e-9, 10000
"""The calibration default of the adaptive scheme (``simulate_programme_adaptive``)."""
REF_TIMEOUT_S = 120.0
"""Wall-time limit of one Radau reference solve (counted as a reference failure)."""

PRIOR_SEED = 20240501
N_DRAWS_FULL, N_DRAWS_QUICK = 24, 4
DRAW_E_INIT, DRAW_AXIAL_STRAIN = 0.35, 0.25
DRAW_P0 = [400.0, 4000.0, 400.0, 4000.0]
DRAW_DRAINED = [True, True, False, False]
PRIOR_SPEC = {**CONSTITUTIVE_PRIORS,
              "N": {"dist": "LogNormal", "mu": math.log(2.0), "sigma": 0.5}}
"""The default constitutive priors with the rockfill scene's prior of N."""

KEYS = ("q", "eps_v", "u")


@contextlib.contextmanager
def _quiet():
    """NumPy floating-point warnings off (the reference and RK45 probe p <= 0 states)."""
    with warnings.catch_warnings(), np.errstate(all="ignore"):
        warnings.simplefilter("ignore")
        yield


class _Timeout(Exception):
    pass


@contextlib.contextmanager
def _time_limit(seconds):
    """Raise :class:`_Timeout` in the block after ``seconds`` of wall time (SIGALRM)."""
    def handler(signum, frame):
        raise _Timeout(f"reference exceeded {seconds:g} s")

    old = signal.signal(signal.SIGALRM, handler)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)


def _member(mid, theta, e_init, axial_strain, p0, drained):
    """One programme: a parameter set and its tests (p0, drained per test)."""
    return {"id": mid, "theta": cm.Params(*(float(v) for v in theta)), "e_init": e_init,
            "axial_strain": axial_strain, "p0": np.asarray(p0, dtype=float),
            "drained": np.asarray(drained, dtype=bool)}


def prior_draws(n):
    """The first ``n`` of 24 parameter sets drawn from :data:`PRIOR_SPEC` (fixed seed)."""
    rng = np.random.default_rng(PRIOR_SEED)
    cols = {k: draw_prior(PRIOR_SPEC[k], rng, N_DRAWS_FULL) for k in cm.PARAM_NAMES}
    return [cm.Params(*(float(cols[k][i]) for k in cm.PARAM_NAMES)) for i in range(n)]


def _median_time(fn, repeats):
    jax.block_until_ready(fn())                       # compile + warm-up
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        jax.block_until_ready(fn())
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def _median_time_numpy(fn, repeats):
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def _reference(m, e1):
    """Radau reference of every test of a member; failed tests are NaN and not ``ok``."""
    n = len(m["p0"])
    arrays = {k: np.full((n, N_OUT), np.nan) for k in KEYS}
    ok, liquefied, notes, nfev = np.zeros(n, bool), np.zeros(n, bool), [None] * n, 0
    t = time.perf_counter()
    for i, (a, d) in enumerate(zip(m["p0"], m["drained"])):
        with _quiet(), _time_limit(REF_TIMEOUT_S):
            try:
                r = reference_triaxial(m["theta"], float(a), m["e_init"], m["axial_strain"],
                                       bool(d), e1_eval=e1)
            except (ValueError, ArithmeticError, np.linalg.LinAlgError, _Timeout) as exc:
                notes[i] = f"{type(exc).__name__}: {exc}"
                continue
        nfev += r.nfev
        if not r.success or len(r.e1) != N_OUT:
            reached = float(r.e1[-1]) if len(r.e1) else 0.0
            notes[i] = f"solver stopped, last output e1 = {reached:.4g}"
            continue
        if not all(np.all(np.isfinite(getattr(r, k))) for k in ("p", *KEYS)) or r.p.min() <= 0:
            notes[i] = "non-finite or p <= 0"
            continue
        for k in KEYS:
            arrays[k][i] = getattr(r, k)
        ok[i] = True
        liquefied[i] = r.p.min() < 1e-6 * a
    return {"arrays": arrays, "ok": ok, "liquefied": liquefied, "notes": notes,
            "nfev_total": nfev, "wall_s_numpy_scipy": time.perf_counter() - t}


def _errors(sim, ref, drained, mask):
    """Per-curve peak-normalised errors over the tests in ``mask`` (both succeeded)."""
    def rel(key, sel):
        sel = sel & mask
        if not np.any(sel):
            return None
        e = np.abs(sim[key][sel] - ref[key][sel])
        e = e / np.maximum(np.max(np.abs(ref[key][sel]), axis=1, keepdims=True), 1e-300)
        return {"max": float(np.max(e)), "rms": float(np.sqrt(np.mean(e ** 2)))}

    return {"q": rel("q", np.ones_like(drained)), "eps_v": rel("eps_v", drained),
            "u": rel("u", ~drained)}


def _worst(errors):
    """Largest "max" over q, eps_v and u (None if nothing was compared)."""
    vals = [v["max"] for v in errors.values() if v is not None]
    return max(vals) if vals else None


def _fail_counts(status_ok, ref):
    return {"n_paths": len(status_ok), "n_failed": int(np.sum(~status_ok)),
            "n_ref_failed": int(np.sum(~ref["ok"])),
            "n_ok_ref_failed": int(np.sum(status_ok & ~ref["ok"])),
            "n_failed_ref_ok": int(np.sum(~status_ok & ref["ok"])),
            "n_compared": int(np.sum(status_ok & ref["ok"]))}


def _numpy_rk2(theta, p0, e_init, axial_strain, drained, n_steps):
    """Stiffness-form RK2 midpoint, one test, plain NumPy per-step Python loop."""
    e_s0 = cm.shearing_void_ratio(p0, e_init, theta.N, theta.lam)
    y = np.array([p0, 0.0, 0.0, 0.0, e_s0, cm.isotropic_plastic_work(p0, e_init, theta.N,
                                                                     theta.lam)])
    h = axial_strain / n_steps

    def f(y):
        return np.array(cm.triaxial_rates(y[0], y[1], y[4], y[5], theta, e_s0, drained))

    out = [y]
    for _ in range(n_steps):
        y = y + h * f(y + 0.5 * h * f(y))
        out.append(y)
    return np.array(out)


class _StepLimit(Exception):
    """SciPy RK45 hit the step limit of the JAX default (see :func:`_scipy_rk45`)."""


def _scipy_rk45(theta, p0, e_init, axial_strain, drained, e1, rtol, atol,
                max_steps=DEFAULT_MAX_STEPS):
    """One test by ``solve_ivp(method="RK45")`` on the NumPy rhs, atol scaled as adaptive.py.

    The error norm of SciPy's RK45 is the RMS of ``err / (atol_i + rtol max(|y|, |y_new|))``,
    so the vector ``atol_i = atol (p0, p0, 1, 1, 1, p0)`` is the scaling of adaptive.py.
    The step limit is the JAX default's, ``max_steps`` attempted steps, i.e.
    ``1 + 6 max_steps`` rhs evaluations: without it RK45 creeps on forever with steps of
    ~1e-13 at a drained limit point (det -> 0 of the drainage constraint, e.g. prior draw
    3 at 400 kPa) where the JAX scheme stops with status 1 or 2.
    Returns (p, q, eps_v, u at e1 or NaN, ok, nfev).
    """
    e_s0 = cm.shearing_void_ratio(p0, e_init, theta.N, theta.lam)
    w_p0 = cm.isotropic_plastic_work(p0, e_init, theta.N, theta.lam)
    y0 = np.array([p0, 0.0, 0.0, 0.0, e_s0, w_p0])
    atol_vec = atol * np.array([p0, p0, 1.0, 1.0, 1.0, p0])
    max_nfev = 1 + 6 * max_steps
    nfev = [0]

    def rhs(_, y):
        nfev[0] += 1
        if nfev[0] > max_nfev:
            raise _StepLimit
        return np.array(cm.triaxial_rates(y[0], y[1], y[4], y[5], theta, e_s0, drained))

    nan = np.full(len(e1), np.nan)
    with _quiet():
        try:
            sol = solve_ivp(rhs, (0.0, axial_strain), y0, method="RK45", rtol=rtol,
                            atol=atol_vec, t_eval=e1)
        except _StepLimit:
            return nan, nan, nan, nan, False, nfev[0] - 1
    ok = bool(sol.success) and sol.y.shape[1] == len(e1) and bool(np.all(np.isfinite(sol.y)))
    ok = ok and bool(np.min(sol.y[0]) > 0.0)
    if not ok:
        return nan, nan, nan, nan, False, int(sol.nfev)
    p, q = sol.y[0], sol.y[1]
    u = np.zeros_like(p) if drained else p0 + q / 3.0 - p
    return p, q, sol.y[2], u, True, int(sol.nfev)


def _scipy_programme(m, e1, rtol, atol):
    res = [_scipy_rk45(m["theta"], float(a), m["e_init"], m["axial_strain"], bool(d), e1,
                       rtol, atol) for a, d in zip(m["p0"], m["drained"])]
    sim = {"q": np.array([r[1] for r in res]), "eps_v": np.array([r[2] for r in res]),
           "u": np.array([r[3] for r in res])}
    return sim, np.array([r[4] for r in res]), sum(r[5] for r in res)


def _runner(scheme, v, m, e1, atol=None, max_steps=20000):
    """A no-argument call of one programme: n_steps = v (fixed) or rtol = v (adaptive)."""
    theta, p0, e_init, ea, drained = (m["theta"], m["p0"], m["e_init"], m["axial_strain"],
                                      m["drained"])
    if scheme == "adaptive":
        atol = v * 1e-2 if atol is None else atol
        return lambda: simulate_programme_adaptive(theta, p0, e_init, ea, drained, e1_eval=e1,
                                                   rtol=v, atol=atol, max_steps=max_steps)
    return lambda: simulate_programme(theta, p0, e_init, ea, drained, n_steps=v, scheme=scheme)


def _run_setting(scheme, v, m, e1, ref, repeats):
    """Time one scheme/setting on a member and compare with the reference."""
    fn = _runner(scheme, v, m, e1)
    wall = _median_time(fn, repeats)
    out = fn()
    if scheme == "adaptive":
        sim = {k: np.asarray(getattr(out, k)) for k in KEYS}
        n_rhs = int(np.sum(out.n_rhs))
        extra = {"rtol": v, "atol": v * 1e-2, "n_accepted": np.asarray(out.n_accepted),
                 "n_rejected": np.asarray(out.n_rejected)}
    else:
        if v % (N_OUT - 1):
            raise ValueError(f"n_steps must be a multiple of {N_OUT - 1}, got {v}")
        stride = v // (N_OUT - 1)
        sim = {k: np.asarray(getattr(out, k))[:, ::stride] for k in KEYS}
        n_rhs = len(m["p0"]) * v * (1 if scheme == "thesis" else 2)
        extra = {"n_steps": v}
    status = np.asarray(out.status)
    ok = status == 0
    errors = _errors(sim, ref["arrays"], m["drained"], ok & ref["ok"])
    return {**extra, "wall_s": wall, "n_rhs_total": n_rhs, "status": status,
            **_fail_counts(ok, ref), "errors": errors, "worst_max_error": _worst(errors)}


def _default_vs_scipy(m, e1, ref, repeats):
    """The calibration default (JAX adaptive, rtol 1e-6, atol 1e-9) vs SciPy RK45."""
    fn = _runner("adaptive", DEFAULT_RTOL, m, e1, atol=DEFAULT_ATOL,
                 max_steps=DEFAULT_MAX_STEPS)
    jax_wall = _median_time(fn, repeats)
    out = fn()
    jax_ok = np.asarray(out.status) == 0
    jax_sim = {k: np.asarray(getattr(out, k)) for k in KEYS}
    sp_sim, sp_ok, sp_nfev = _scipy_programme(m, e1, DEFAULT_RTOL, DEFAULT_ATOL)
    sp_wall = _median_time_numpy(lambda: _scipy_programme(m, e1, DEFAULT_RTOL, DEFAULT_ATOL),
                                 repeats)
    jax_err = _errors(jax_sim, ref["arrays"], m["drained"], jax_ok & ref["ok"])
    sp_err = _errors(sp_sim, ref["arrays"], m["drained"], sp_ok & ref["ok"])
    return {"rtol": DEFAULT_RTOL, "atol": DEFAULT_ATOL,
            "jax_adaptive": {"wall_s": jax_wall, "n_rhs_total": int(np.sum(out.n_rhs)),
                             "status": np.asarray(out.status), **_fail_counts(jax_ok, ref),
                             "errors": jax_err, "worst_max_error": _worst(jax_err)},
            "scipy_rk45": {"wall_s": sp_wall, "n_rhs_total": sp_nfev, "ok": sp_ok,
                           **_fail_counts(sp_ok, ref), "errors": sp_err,
                           "worst_max_error": _worst(sp_err)},
            "speedup_jax_vs_scipy": sp_wall / jax_wall}


def _fmt(x):
    return "     -   " if x is None else f"{x:9.2e}"


def _fx(x):
    return "-" if x is None else f"{x:.0f}x"


def _evaluate_member(m, settings, repeats, verbose):
    e1 = np.linspace(0.0, m["axial_strain"], N_OUT)
    ref = _reference(m, e1)
    schemes = {}
    for scheme, values in settings.items():
        rows = []
        for v in values:
            rows.append(_run_setting(scheme, v, m, e1, ref, repeats))
            if verbose:
                r, err = rows[-1], rows[-1]["errors"]
                print(f"{m['id']:8s} {scheme:9s} {v:<8g} max err q={_fmt(err['q'] and err['q']['max'])} "
                      f"eps_v={_fmt(err['eps_v'] and err['eps_v']['max'])} "
                      f"u={_fmt(err['u'] and err['u']['max'])} wall={r['wall_s'] * 1e3:8.2f} ms "
                      f"rhs={r['n_rhs_total']:8d} failed={r['n_failed']}", flush=True)
        schemes[scheme] = rows
    default = _default_vs_scipy(m, e1, ref, repeats)
    reference = {"all_success": bool(np.all(ref["ok"])), "ok": ref["ok"],
                 "n_ref_failed": int(np.sum(~ref["ok"])),
                 "n_ref_liquefied": int(np.sum(ref["liquefied"])), "notes": ref["notes"],
                 "nfev_total": ref["nfev_total"],
                 "wall_s_numpy_scipy": ref["wall_s_numpy_scipy"]}
    return {"p0_kPa": m["p0"], "drained": m["drained"], "e_init": m["e_init"],
            "axial_strain": m["axial_strain"], "reference": reference, "schemes": schemes,
            "default_vs_scipy_rk45": default}, ref


def _print_default(name, d):
    j, s = d["jax_adaptive"], d["scipy_rk45"]
    print(f"{name:8s} default adaptive (rtol {d['rtol']:g}, atol {d['atol']:g}): JAX "
          f"{j['wall_s'] * 1e3:.2f} ms, worst err {_fmt(j['worst_max_error'])}, failed "
          f"{j['n_failed']} | SciPy RK45 {s['wall_s'] * 1e3:.1f} ms, worst err "
          f"{_fmt(s['worst_max_error'])}, failed {s['n_failed']} | speed-up "
          f"{d['speedup_jax_vs_scipy']:.0f}x", flush=True)


def run_programmes(quick, settings, repeats):
    programmes = PROGRAMMES_QUICK if quick else PROGRAMMES_FULL
    results = {}
    for name, prog in programmes.items():
        m = _member(name, prog["theta"], prog["e_init"], prog["axial_strain"],
                    prog["drained_p0"] + prog["undrained_p0"],
                    [True] * len(prog["drained_p0"]) + [False] * len(prog["undrained_p0"]))
        entry, ref = _evaluate_member(m, settings, repeats, verbose=True)
        _print_default(name, entry["default_vs_scipy_rk45"])
        # NumPy per-step loop of the stiffness RK2 vs the JAX programme, same n_steps
        n_np = 200 if quick else 800
        t = time.perf_counter()
        loop = [_numpy_rk2(m["theta"], float(a), m["e_init"], m["axial_strain"], bool(d), n_np)
                for a, d in zip(m["p0"], m["drained"])]
        np_wall = time.perf_counter() - t
        stride = n_np // (N_OUT - 1)
        ys = np.array([y[::stride] for y in loop])            # (n_tests, N_OUT, 6)
        ok = np.all(np.isfinite(ys), axis=(1, 2)) & np.all(ys[:, :, 0] > 0, axis=1)
        u = np.where(m["drained"][:, None], 0.0, m["p0"][:, None] + ys[:, :, 1] / 3.0 - ys[:, :, 0])
        np_err = _errors({"q": ys[:, :, 1], "eps_v": ys[:, :, 2], "u": u}, ref["arrays"],
                         m["drained"], ok & ref["ok"])
        e1 = np.linspace(0.0, m["axial_strain"], N_OUT)
        jax_wall = _median_time(_runner("stiffness", n_np, m, e1), repeats)
        entry["numpy_loop_vs_jax_stiffness"] = {
            "n_steps": n_np, "numpy_loop_wall_s": np_wall, "jax_wall_s": jax_wall,
            "speedup": np_wall / jax_wall, "n_rhs_total": len(m["p0"]) * 2 * n_np,
            "numpy_loop_errors": np_err, "numpy_loop_worst_max_error": _worst(np_err)}
        print(f"{name:8s} numpy loop {np_wall:.3f} s vs jax stiffness {jax_wall * 1e3:.2f} ms "
              f"(n_steps={n_np}): speed-up {np_wall / jax_wall:.0f}x", flush=True)
        results[name] = entry
    return results


def _summary(values, ids):
    pairs = [(v, i) for v, i in zip(values, ids) if v is not None]
    if not pairs:
        return {"median": None, "max": None, "argmax": None, "n_members": 0}
    vals = [v for v, _ in pairs]
    return {"median": float(np.median(vals)), "max": float(max(vals)),
            "argmax": max(pairs)[1], "n_members": len(vals)}


def _summarise_rows(rows, ids):
    """Over the members of a set: failure counts (summed), error median/max, work."""
    counts = {k: sum(r[k] for r in rows) for k in ("n_paths", "n_failed", "n_ref_failed",
                                                   "n_ok_ref_failed", "n_failed_ref_ok",
                                                   "n_compared")}
    errs = {k: _summary([r["errors"][k] and r["errors"][k]["max"] for r in rows], ids)
            for k in KEYS}
    errs["worst"] = _summary([r["worst_max_error"] for r in rows], ids)
    walls = [r["wall_s"] for r in rows]
    rhs = [r["n_rhs_total"] for r in rows]
    return {**counts, "max_error": errs,
            "failed_members": [i for i, r in zip(ids, rows) if r["n_failed"]],
            "wall_s": {"median": float(np.median(walls)), "total": float(np.sum(walls))},
            "n_rhs": {"median": float(np.median(rhs)), "total": int(np.sum(rhs))}}


def run_set(name, members, settings, repeats):
    """Every scheme/setting on every member; per-member results and the summaries."""
    ids = [m["id"] for m in members]
    per_member = {}
    t0 = time.perf_counter()
    for m in members:
        entry, _ = _evaluate_member(m, settings, repeats, verbose=False)
        entry["theta"] = dict(m["theta"]._asdict())
        per_member[m["id"]] = entry
        d = entry["default_vs_scipy_rk45"]
        print(f"{name} {m['id']:38s} ref failed {entry['reference']['n_ref_failed']}/"
              f"{len(m['p0'])}; default adaptive worst err "
              f"{_fmt(d['jax_adaptive']['worst_max_error'])} failed "
              f"{d['jax_adaptive']['n_failed']}; RK45 worst err "
              f"{_fmt(d['scipy_rk45']['worst_max_error'])} failed {d['scipy_rk45']['n_failed']};"
              f" speed-up {d['speedup_jax_vs_scipy']:.0f}x", flush=True)
    summary = {}
    for scheme, values in settings.items():
        summary[scheme] = []
        for j, v in enumerate(values):
            rows = [per_member[i]["schemes"][scheme][j] for i in ids]
            s = {("rtol" if scheme == "adaptive" else "n_steps"): v,
                 **_summarise_rows(rows, ids)}
            summary[scheme].append(s)
            e = s["max_error"]
            print(f"{name} {scheme:9s} {v:<8g} max err over members: q med/max "
                  f"{_fmt(e['q']['median'])}/{_fmt(e['q']['max'])}  eps_v "
                  f"{_fmt(e['eps_v']['median'])}/{_fmt(e['eps_v']['max'])}  u "
                  f"{_fmt(e['u']['median'])}/{_fmt(e['u']['max'])}  failed {s['n_failed']}/"
                  f"{s['n_paths']} (ref failed {s['n_ref_failed']}, ok where ref failed "
                  f"{s['n_ok_ref_failed']})", flush=True)
    dj = [per_member[i]["default_vs_scipy_rk45"] for i in ids]
    default = {
        "rtol": DEFAULT_RTOL, "atol": DEFAULT_ATOL,
        "jax_adaptive": _summarise_rows([d["jax_adaptive"] for d in dj], ids),
        "scipy_rk45": _summarise_rows([d["scipy_rk45"] for d in dj], ids),
        "speedup_jax_vs_scipy": {
            "median": float(np.median([d["speedup_jax_vs_scipy"] for d in dj])),
            "min": float(np.min([d["speedup_jax_vs_scipy"] for d in dj])),
            "max": float(np.max([d["speedup_jax_vs_scipy"] for d in dj])),
            "total_wall_ratio": float(sum(d["scipy_rk45"]["wall_s"] for d in dj)
                                      / sum(d["jax_adaptive"]["wall_s"] for d in dj))}}
    # failed paths distort the ratio (RK45 runs to its step limit, JAX may stop early)
    clean = [d["speedup_jax_vs_scipy"] for d in dj
             if d["jax_adaptive"]["n_failed"] == 0 and d["scipy_rk45"]["n_failed"] == 0]
    default["speedup_jax_vs_scipy"]["members_all_ok"] = {
        "n": len(clean), "median": float(np.median(clean)) if clean else None,
        "min": float(np.min(clean)) if clean else None,
        "max": float(np.max(clean)) if clean else None}
    sp = default["speedup_jax_vs_scipy"]
    c = sp["members_all_ok"]
    print(f"{name} default adaptive vs SciPy RK45 speed-up per member: median "
          f"{sp['median']:.0f}x (min {sp['min']:.0f}x, max {sp['max']:.0f}x); over the "
          f"{c['n']} members where both succeed on every path: median {_fx(c['median'])}, "
          f"min {_fx(c['min'])}, max {_fx(c['max'])}; failed JAX "
          f"{default['jax_adaptive']['n_failed']}, RK45 {default['scipy_rk45']['n_failed']} of "
          f"{default['jax_adaptive']['n_paths']} paths; {time.perf_counter() - t0:.1f} s",
          flush=True)
    return {"n_members": len(members), "members": per_member, "summary": summary,
            "default_vs_scipy_rk45": default}


def draw_members(n):
    return [_member(f"draw-{i:02d}", th, DRAW_E_INIT, DRAW_AXIAL_STRAIN, DRAW_P0, DRAW_DRAINED)
            for i, th in enumerate(prior_draws(n))]


def extreme_members():
    return [_member(cid, th, e_init, EXTREME_AXIAL_STRAIN, [p0], [drained])
            for cid, th, p0, e_init, drained, _, _ in EXTREME_CASES]


def run(quick: bool):
    settings = SETTINGS_QUICK if quick else SETTINGS_FULL
    repeats = 3 if quick else 5
    results = run_programmes(quick, settings, repeats)
    sets = {"prior_draws": run_set("draws", draw_members(N_DRAWS_QUICK if quick else
                                                         N_DRAWS_FULL), settings, 3),
            "extremes": run_set("extremes", extreme_members(), settings, 3)}
    return results, sets


# --- figure ------------------------------------------------------------------------

_COLORS = {"thesis": "tab:blue", "stiffness": "tab:orange", "adaptive": "tab:green"}
_FLOOR = 1e-16


def _y(v):
    return np.nan if v is None else max(v, _FLOOR)


def plot(results, sets, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D
    from matplotlib.ticker import NullFormatter

    rows = list(results.items()) + list(sets.items())
    fig, axes = plt.subplots(len(rows), 2, figsize=(12, 3.9 * len(rows)), squeeze=False)
    for i, (name, entry) in enumerate(rows):
        is_set = name in sets
        ax_w, ax_r = axes[i]
        if is_set:
            for scheme, summ in entry["summary"].items():
                x_w = [s["wall_s"]["median"] for s in summ]
                x_r = [s["n_rhs"]["median"] for s in summ]
                med = [_y(s["max_error"]["worst"]["median"]) for s in summ]
                mx = [_y(s["max_error"]["worst"]["max"]) for s in summ]
                for ax, x in ((ax_w, x_w), (ax_r, x_r)):
                    ax.loglog(x, med, "o-", color=_COLORS[scheme])
                    ax.loglog(x, mx, "^--", color=_COLORS[scheme], alpha=0.8)
                    for xx, yy, s in zip(x, mx, summ):
                        if s["n_failed"] and np.isfinite(yy):
                            ax.annotate(f"{s['n_failed']}F", (xx, yy), fontsize=7,
                                        color=_COLORS[scheme], xytext=(3, 3),
                                        textcoords="offset points")
            d = entry["default_vs_scipy_rk45"]
            pts = [("jax_adaptive", "*", "k"), ("scipy_rk45", "s", "tab:red")]
            for key, marker, color in pts:
                summ = d[key]
                for ax, x in ((ax_w, summ["wall_s"]["median"]), (ax_r, summ["n_rhs"]["median"])):
                    ax.loglog([x], [_y(summ["max_error"]["worst"]["median"])], marker,
                              color=color, ms=10)
                    ax.loglog([x], [_y(summ["max_error"]["worst"]["max"])], marker,
                              color=color, ms=10, mfc="none")
            n_paths = entry["summary"]["adaptive"][0]["n_paths"]
            n_ref_failed = entry["summary"]["adaptive"][0]["n_ref_failed"]
            title = (f"{name}: {entry['n_members']} parameter sets, {n_paths} paths "
                     f"(reference failed on {n_ref_failed})")
            ax_w.set_xlabel("wall time per programme (s, median over sets, after compilation)")
            ax_r.set_xlabel("rhs evaluations per programme (median over sets)")
            ylabel = "max rel. error (worst of q, eps_v, u)\nmedian (filled) / max (open) over sets"
        else:
            for scheme, rws in entry["schemes"].items():
                err = [_y(r["worst_max_error"]) for r in rws]
                ax_w.loglog([r["wall_s"] for r in rws], err, "o-", color=_COLORS[scheme])
                ax_r.loglog([r["n_rhs_total"] for r in rws], err, "o-", color=_COLORS[scheme])
            d = entry["default_vs_scipy_rk45"]
            for key, marker, color in (("jax_adaptive", "*", "k"), ("scipy_rk45", "s", "tab:red")):
                ax_w.loglog([d[key]["wall_s"]], [_y(d[key]["worst_max_error"])], marker,
                            color=color, ms=10)
                ax_r.loglog([d[key]["n_rhs_total"]], [_y(d[key]["worst_max_error"])], marker,
                            color=color, ms=10)
            nl = entry["numpy_loop_vs_jax_stiffness"]
            ax_w.loglog([nl["numpy_loop_wall_s"]], [_y(nl["numpy_loop_worst_max_error"])], "D",
                        color="tab:purple", ms=8)
            title = f"{name} programme ({len(entry['p0_kPa'])} tests)"
            ax_w.set_xlabel("wall time per programme (s, after compilation)")
            ax_r.set_xlabel("rhs evaluations per programme")
            ylabel = "max rel. error (worst of q, eps_v, u)"
        for ax in (ax_w, ax_r):
            ax.xaxis.set_minor_formatter(NullFormatter())     # no overlapping minor labels
            ax.yaxis.set_minor_formatter(NullFormatter())
            ax.set_ylabel(ylabel)
            ax.set_title(title, fontsize=10)
            ax.grid(True, which="both", alpha=0.3)
    handles = [Line2D([], [], color=c, marker="o", label=f"{s} (JAX)") for s, c in _COLORS.items()]
    handles += [
        Line2D([], [], color="gray", marker="o", ls="-", label="sets: median over parameter sets"),
        Line2D([], [], color="gray", marker="^", ls="--", label="sets: max over parameter sets"),
        Line2D([], [], color="k", marker="*", ls="", ms=10,
               label=f"JAX adaptive default (rtol {DEFAULT_RTOL:g}, atol {DEFAULT_ATOL:g})"),
        Line2D([], [], color="tab:red", marker="s", ls="", ms=8,
               label=f"SciPy RK45 on NumPy rhs (rtol {DEFAULT_RTOL:g}, same atol)"),
        Line2D([], [], color="tab:purple", marker="D", ls="", ms=7,
               label="NumPy per-step loop, stiffness RK2"),
        Line2D([], [], color="gray", ls="", marker="$nF$", ms=14,
               label="n paths with failure status"),
    ]
    fig.tight_layout(rect=(0, 0.05, 1, 1))
    fig.legend(handles=handles, loc="lower center", ncol=3, fontsize=9, frameon=False)
    save_figure(fig, path)
    plt.close(fig)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true",
                    help="fewer tests, settings and prior draws (about a minute)")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    results, sets = run(args.quick)
    commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=REPO, capture_output=True,
                            text=True, check=False).stdout.strip()
    meta = {"quick": args.quick, "jax": jax.__version__, "numpy": np.__version__,
            "cpu_count": os.cpu_count(), "loadavg": list(os.getloadavg()),
            "git_commit": commit, "total_wall_s": time.perf_counter() - t0,
            "error_definition": "|x - x_ref| / max|x_ref| per test curve, 51 e1 points, "
                                "over paths where both the scheme and the reference succeed",
            "reference": "scipy Radau rtol 1e-10 atol 1e-12 (scaled state)",
            "prior_draws": {"seed": PRIOR_SEED, "spec": PRIOR_SPEC, "e_init": DRAW_E_INIT,
                            "axial_strain": DRAW_AXIAL_STRAIN, "p0_kPa": DRAW_P0,
                            "drained": DRAW_DRAINED},
            "default_scheme": {"scheme": "adaptive", "rtol": DEFAULT_RTOL,
                               "atol": DEFAULT_ATOL}}
    write_json(OUT_DIR / "work_precision.json", {"meta": meta, "results": results, "sets": sets})
    plot(results, sets, OUT_DIR / "work_precision.png")
    print(f"wrote {OUT_DIR / 'work_precision.json'} and .png in {meta['total_wall_s']:.1f} s")


if __name__ == "__main__":
    main()
