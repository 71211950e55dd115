"""Parameter derivatives of the triaxial paths at extreme points vs central finite differences.

Outputs: the final deviator stress q and the final eps_v (drained) or pore pressure u
(undrained); derivatives with respect to all 12 parameters of table 8.1, float64.
Central differences with the step ``1e-6 |theta_i|``.

Points (from the extreme-case matrix of ``test_constitutive_extremes.py``, copied
here): a short path from eta = 0 (e1 to 1e-4, eta stays < 0.1), a dense drained path
through the peak into softening at 50 kPa (Changhe and Cambria), a loose undrained path
toward liquefaction that still succeeds (Changhe at 50 kPa cut at e1 = 1.5 %, where p
has fallen to ~11 % of p0; Cambria at 70 MPa to 30 %, p to ~2 % of p0), and 70 MPa
confinement (Cambria dense drained, Changhe loose undrained). Cambria uses the stiff
table-8.1 values N = 96800, lambda = 1.12.

(a) adaptive Dormand-Prince 5(4), ``jax.jacfwd`` (the ``while_loop`` is forward-mode
only). Its step-size decisions are under ``stop_gradient``, so jacfwd gives the
derivative of the discrete scheme on its own step sequence, while a finite difference
of the adaptive result also sees the step sequence move with the parameter. Both are
taken at a tight tolerance, rtol = 1e-10 (atol = 1e-12, relative to p0), where the
local error, and so the jump of the result when the step sequence changes, is far
below the FD step's effect: FD of the *same adaptive scheme* is then a clean check (its
noise is ~1e-10 / 1e-6 = 1e-4 at worst and measured ~1e-6, see below). As a second,
independent check that the adaptive derivative is the derivative of the solution (not
only of the scheme), jacfwd is also compared with FD of the fixed-step RK2 at 20000
steps, whose O(h^2) error is ~1e-5 here.

(b) fixed-step stiffness RK2 (``scheme="stiffness"``), ``jax.grad`` (reverse mode
through ``lax.scan``) at a fixed step count, against FD of the same scheme at the same
step count: the discrete map is smooth in the parameters, so they agree to ~1e-6.

Agreement measure, per output and parameter: ``|g_i - fd_i| / max(|fd_i|, floor_i)``
with ``floor_i = 1e-3 max_j |theta_j fd_j| / |theta_i|``, i.e. the relative error of
each derivative, except that a parameter whose normalised sensitivity
``|theta_i dy/dtheta_i|`` is below 1e-3 of the output's largest one is compared in
units of that floor. A wrong sign or a missing term in any derivative that matters
(normalised sensitivity above 1e-3 of the largest) gives an error >= O(1); the
tolerances below are ~25-100x the worst agreement measured.

Both derivative tests are marked slow: compiling ``jacfwd`` of the adaptive loop and
``grad`` of the 1000-step scan takes ~10 s each (the rest of a run is ~1 s per point).
"""

from __future__ import annotations

import functools

import numpy as np
import pytest

from bayesgran.constitutive import model as cm

jax = pytest.importorskip("jax")
jnp = pytest.importorskip("jax.numpy")
paths = pytest.importorskip("bayesgran.constitutive.paths")
ad = pytest.importorskip("bayesgran.constitutive.adaptive")

CH, CA = cm.CHANGHE_ROCKFILL, cm.CAMBRIA_SAND

# (id, params, p0 kPa, e_init, drained, final e1, kind)
POINTS = [
    ("changhe-dense-drained-50kPa-short-eta0", CH, 50.0, 0.20, True, 1e-4, "eta0"),
    ("changhe-dense-drained-50kPa-softening", CH, 50.0, 0.20, True, 0.30, "softening"),
    ("cambria-dense-drained-50kPa-softening", CA, 50.0, 0.22, True, 0.30, "softening"),
    ("changhe-loose-undrained-50kPa-to-1.5pc", CH, 50.0, 1.00, False, 0.015, "liquefaction"),
    ("cambria-loose-undrained-70MPa", CA, 7.0e4, 1.20, False, 0.30, "liquefaction"),
    ("cambria-dense-drained-70MPa", CA, 7.0e4, 0.10, True, 0.30, "dense"),
    ("changhe-loose-undrained-70MPa", CH, 7.0e4, 1.00, False, 0.30, "contractive"),
]
POINT_IDS = [p[0] for p in POINTS]

FD_REL_STEP = 1e-6
FLOOR = 1e-3
ADAPTIVE_RTOL, ADAPTIVE_ATOL, MAX_STEPS = 1e-10, 1e-12, 50000
N_STEPS = 1000            # fixed-step RK2 for jax.grad and its FD
N_STEPS_FINE = 20000      # fixed-step RK2 for the independent FD check of (a)

# Worst agreement measured (7 points x 2 outputs x 12 parameters, jax 0.10.2, x86-64):
#   (a) jacfwd(adaptive) vs FD(adaptive), rtol 1e-10:   9.5e-7 (cambria-dense-drained-50kPa;
#       eta0 9.4e-7, changhe softening 5.5e-7, the undrained / 70 MPa points 2e-8 - 1e-7)
#       jacfwd(adaptive) vs FD(RK2, 20000 steps):      2.0e-5 (cambria softening; the RK2
#       O(h^2) error of the derivative, 1.5e-5 changhe softening, others 4e-7 - 2e-6)
#   (b) grad(RK2, 1000 steps) vs FD(RK2, 1000 steps):  1.2e-6 (cambria softening; changhe
#       softening 1.2e-6, eta0 7.9e-7, others 2e-8 - 2e-7)
TOL_ADAPTIVE_VS_FD = 1e-4
TOL_ADAPTIVE_VS_FINE_RK2 = 1e-3
TOL_RK2_VS_FD = 3e-5


def _outputs(out, drained):
    return jnp.stack([out.q[-1], jnp.where(drained, out.eps_v[-1], out.u[-1])])


def _adaptive(x, p0, e_init, drained, e1_end):
    out = ad.simulate_triaxial_adaptive(cm.Params(*x), p0, e_init, e1_end, drained, n_out=2,
                                        rtol=ADAPTIVE_RTOL, atol=ADAPTIVE_ATOL,
                                        max_steps=MAX_STEPS)
    return _outputs(out, drained), out.status


def _rk2(x, p0, e_init, drained, e1_end, n_steps):
    out = paths.simulate_triaxial(cm.Params(*x), p0, e_init, e1_end, drained,
                                  n_steps=n_steps, scheme="stiffness")
    return _outputs(out, drained), out.status


_adaptive_jit = jax.jit(_adaptive)
_adaptive_jacfwd = jax.jit(jax.jacfwd(lambda x, *a: _adaptive(x, *a)[0]))
_rk2_jit = jax.jit(_rk2, static_argnums=5)
# jax.grad of w . outputs, called with w = (1, 0) and (0, 1): one compilation for both
_rk2_grad = jax.jit(jax.grad(lambda x, w, *a: w @ _rk2(x, *a, N_STEPS)[0]))


def _point(point_id):
    _, theta, p0, e_init, drained, e1_end, kind = POINTS[POINT_IDS.index(point_id)]
    return np.array(theta, dtype=np.float64), (p0, e_init, drained, e1_end), kind


def _fd(fn, x):
    """Central differences of fn (-> (2,)) w.r.t. each x_i, step FD_REL_STEP |x_i|: (2, 12)."""
    cols = []
    for i in range(len(x)):
        dx = FD_REL_STEP * abs(x[i])
        xp, xm = x.copy(), x.copy()
        xp[i] += dx
        xm[i] -= dx
        cols.append((np.asarray(fn(xp)) - np.asarray(fn(xm))) / (xp[i] - xm[i]))
    return np.array(cols).T


def agreement(g, fd, x):
    """Worst ``|g - fd| / max(|fd|, floor)`` over outputs and parameters (see docstring)."""
    sens = np.abs(fd * x[None, :])
    floor = FLOOR * np.max(sens, axis=1, keepdims=True) / np.abs(x)[None, :]
    return float(np.max(np.abs(g - fd) / np.maximum(np.abs(fd), floor)))


@functools.cache
def adaptive_case(point_id):
    x, args, _ = _point(point_id)
    _, status = _adaptive_jit(x, *args)
    jac = np.asarray(_adaptive_jacfwd(x, *args))
    fd_same = _fd(lambda z: _adaptive_jit(z, *args)[0], x)
    fd_fine = _fd(lambda z: _rk2_jit(z, *args, N_STEPS_FINE)[0], x)
    return int(status), jac, fd_same, fd_fine


@functools.cache
def rk2_case(point_id):
    x, args, _ = _point(point_id)
    _, status = _rk2_jit(x, *args, N_STEPS)
    grad = np.array([np.asarray(_rk2_grad(x, w, *args)) for w in np.eye(2)])
    fd = _fd(lambda z: _rk2_jit(z, *args, N_STEPS)[0], x)
    return int(status), grad, fd


@pytest.mark.parametrize("point", POINTS, ids=POINT_IDS)
def test_point_is_what_it_claims(point):
    """Each point succeeds and is the regime it is named after (RK2 path, N_STEPS)."""
    _, theta, p0, e_init, drained, e1_end, kind = point
    out = paths.simulate_triaxial(theta, p0, e_init, e1_end, drained, n_steps=N_STEPS)
    assert int(out.status) == 0
    p, q = np.asarray(out.p), np.asarray(out.q)
    assert q[0] == 0.0                                   # every path starts at eta = 0
    if kind == "eta0":
        assert q[-1] / p[-1] < 0.1
    elif kind == "softening":
        k = int(np.argmax(q))
        assert 0 < k < len(q) - 1 and q[-1] < 0.9 * q[k]
    elif kind == "liquefaction":
        assert p[-1] < 0.15 * p0
    elif kind == "contractive":
        assert p[-1] < 0.6 * p0
    assert p0 in (50.0, 7.0e4)


def test_points_cover_the_required_regimes():
    kinds = {p[-1] for p in POINTS}
    assert {"eta0", "softening", "liquefaction"} <= kinds
    assert {p[2] for p in POINTS} == {50.0, 7.0e4}
    assert any(p[1].N == 96800.0 and p[1].lam == 1.12 for p in POINTS)
    assert any(not p[4] for p in POINTS) and any(p[4] for p in POINTS)


@pytest.mark.slow
@pytest.mark.parametrize("point", POINT_IDS)
def test_adaptive_jacfwd_matches_fd(point):
    status, jac, fd_same, fd_fine = adaptive_case(point)
    assert status == 0
    assert jac.shape == (2, 12)
    assert np.all(np.isfinite(jac)) and np.all(np.isfinite(fd_same))
    x = _point(point)[0]
    err = agreement(jac, fd_same, x)
    assert err < TOL_ADAPTIVE_VS_FD, (point, err)
    err_fine = agreement(jac, fd_fine, x)
    assert err_fine < TOL_ADAPTIVE_VS_FINE_RK2, (point, err_fine)


@pytest.mark.slow
@pytest.mark.parametrize("point", POINT_IDS)
def test_rk2_grad_matches_fd_same_scheme(point):
    status, grad, fd = rk2_case(point)
    assert status == 0
    assert grad.shape == (2, 12)
    assert np.all(np.isfinite(grad)) and np.all(np.isfinite(fd))
    err = agreement(grad, fd, _point(point)[0])
    assert err < TOL_RK2_VS_FD, (point, err)


def test_agreement_catches_a_sign_error():
    """The measure flags a flipped or missing derivative of a relevant parameter."""
    x = np.array(CH, dtype=np.float64)
    fd = np.vstack([np.linspace(1.0, 12.0, 12), np.linspace(-3.0, 3.5, 12)]) / x
    assert agreement(fd, fd, x) == 0.0
    flipped = fd.copy()
    flipped[0, 4] *= -1.0
    assert agreement(flipped, fd, x) >= 2.0 - 1e-12
    missing = fd.copy()
    missing[1, 0] = 0.0
    assert agreement(missing, fd, x) >= 1.0 - 1e-12


@pytest.mark.slow
def test_adaptive_jacfwd_of_a_liquefied_path_matches_fd():
    """Changhe at 50 kPa loose undrained to 5 %: the path liquefies at e1 = 2.2 % and holds
    that state. Its final q and u are the event's, whose strain moves with the parameters:
    the derivative carries the implicit term of the located event (one Newton step outside
    stop_gradient), and matches FD of the same scheme like the paths without an event."""
    x, args = np.array(CH, dtype=np.float64), (50.0, 1.00, False, 0.05)
    out = ad.simulate_triaxial_adaptive(CH, *args[:2], args[3], args[2], n_out=2,
                                        rtol=ADAPTIVE_RTOL, atol=ADAPTIVE_ATOL,
                                        max_steps=MAX_STEPS)
    assert int(out.status) == 0 and bool(out.liquefied)
    jac = np.asarray(_adaptive_jacfwd(x, *args))
    fd = _fd(lambda z: _adaptive_jit(z, *args)[0], x)
    assert np.all(np.isfinite(jac))
    assert agreement(jac, fd, x) < TOL_ADAPTIVE_VS_FD
    # without the implicit term the derivative of q would miss dq/de1 * de1_event/dtheta
    assert np.max(np.abs(jac[0] * x)) > 1e-3 * abs(float(out.q[-1]))
