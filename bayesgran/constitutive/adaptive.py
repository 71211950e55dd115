"""Adaptive strain-controlled triaxial paths: Dormand-Prince 5(4) with error control (JAX).

Same equations and state as :mod:`bayesgran.constitutive.paths` (stiffness form
:func:`~bayesgran.constitutive.model.triaxial_rates`, state ``(p, q, eps_v, eps_s, e,
W_p)``, independent variable e1), integrated with the embedded Dormand-Prince 5(4) pair
(FSAL, local extrapolation, 6 new right-hand-side evaluations per attempted step), a PI
step-size controller and the 4th-order continuous extension of Shampine (1986) (the
``P`` matrix of SciPy's ``RK45``) for output at arbitrary ``e1_eval``, so the step
sequence does not depend on the output points.

Error norm: RMS over the 6 components of ``err_i / (atol s_i + rtol max(|y_i|, |y_new_i|))``
with the scales ``s = (p0, p0, 1, 1, 1, p0)`` (as in the SciPy reference), so ``atol``
is relative to p0 for the stresses and the plastic work and absolute for strains and e.

Liquefaction (:data:`~bayesgran.constitutive.model.LIQUEFIED_P_RATIO`): an accepted step
whose p falls below ``LIQUEFIED_P_RATIO * p0`` ends the path at the strain where the
step's continuous extension crosses that level (2 safeguarded Newton iterations on the
quartic from the linear estimate, then one differentiable Newton step, so the event
strain and state carry their implicit derivative); every later output holds that
state, ``liquefied`` is True and the status is 0. The event does not move with rtol
(beyond the interpolant's accuracy), where following p -> 0 succeeded at one tolerance
and failed at another.

Status: 0 ok (liquefied or not); 1 the step limit ``max_steps`` (accepted + rejected
attempts) was hit before the final strain; 2 a non-finite state or ``p <= 0`` that
step-size reduction could not avoid (step below ``1e-12 * axial_strain``),
or a drained limit point (a step across a sign change of
:func:`~bayesgran.constitutive.model.drainage_determinant` is rejected like a
non-finite one, so a loose rtol cannot step over the singularity; the determinant
comes with the FSAL evaluation at no extra cost).
On failure the outputs beyond the last accepted e1 are frozen at the last accepted
state (finite); a likelihood should treat ``status != 0`` as a simulation failure.

Differentiation: the loop is a ``jax.lax.while_loop``, which JAX differentiates in
forward mode only (``jax.jvp``, ``jax.jacfwd``); ``jax.grad`` / ``jax.vjp`` raise. The
step-size decisions are wrapped in ``stop_gradient``, so the derivative is that of the
discrete scheme on its (accepted) step sequence. For the 12 parameters, ``jacfwd`` is
one batched forward pass with 12 tangents.

Counters in the result: ``n_rhs`` (right-hand-side evaluations, including the first
one), ``n_accepted``, ``n_rejected``. This module imports JAX, with float64 on
(:mod:`bayesgran._jax`).
"""

from __future__ import annotations

import functools
from typing import NamedTuple

from .._jax import jax, jnp
import numpy as np

from .model import (
    LIQUEFIED_P_RATIO,
    Params,
    isotropic_plastic_work,
    shearing_void_ratio,
    triaxial_rates,
    triaxial_rates_and_determinant,
)

__all__ = ["AdaptivePath", "simulate_programme_adaptive", "simulate_triaxial_adaptive"]

# Dormand-Prince 5(4) tableau (as in scipy.integrate RK45 / Hairer's DOPRI5).
_C = np.array([0.0, 1 / 5, 3 / 10, 4 / 5, 8 / 9, 1.0])
_A = [[], [1 / 5], [3 / 40, 9 / 40], [44 / 45, -56 / 15, 32 / 9],
      [19372 / 6561, -25360 / 2187, 64448 / 6561, -212 / 729],
      [9017 / 3168, -355 / 33, 46732 / 5247, 49 / 176, -5103 / 18656]]
_B = np.array([35 / 384, 0.0, 500 / 1113, 125 / 192, -2187 / 6784, 11 / 84])
_E = np.array([-71 / 57600, 0.0, 71 / 16695, -71 / 1920, 17253 / 339200, -22 / 525, 1 / 40])
_P = np.array([
    [1, -8048581381 / 2820520608, 8663915743 / 2820520608, -12715105075 / 11282082432],
    [0, 0, 0, 0],
    [0, 131558114200 / 32700410799, -68118460800 / 10900136933, 87487479700 / 32700410799],
    [0, -1754552775 / 470086768, 14199869525 / 1410260304, -10690763975 / 1880347072],
    [0, 127303824393 / 49829197408, -318862633887 / 49829197408, 701980252875 / 199316789632],
    [0, -282668133 / 205662961, 2019193451 / 616988883, -1453857185 / 822651844],
    [0, 40617522 / 29380423, -110615467 / 29380423, 69997945 / 29380423]])

_SAFETY, _FAC_MIN, _FAC_MAX = 0.9, 0.2, 10.0
_BETA1, _BETA2 = 0.7 / 5.0, 0.4 / 5.0      # PI controller exponents (Gustafsson / Hairer)


class AdaptivePath(NamedTuple):
    """Outputs at ``e1`` (shape (n_out,), or (n_tests, n_out) for a programme).

    Fields as :class:`~bayesgran.constitutive.paths.TriaxialPath` (u = 0 when drained),
    plus status (0 ok, 1 step limit, 2 non-finite / p <= 0), the work counters and
    ``liquefied`` (the path reached ``LIQUEFIED_P_RATIO * p0`` and holds that state).
    """

    e1: jnp.ndarray
    p: jnp.ndarray
    q: jnp.ndarray
    eps_v: jnp.ndarray
    eps_s: jnp.ndarray
    e: jnp.ndarray
    w_p: jnp.ndarray
    u: jnp.ndarray
    status: jnp.ndarray
    n_rhs: jnp.ndarray
    n_accepted: jnp.ndarray
    n_rejected: jnp.ndarray
    liquefied: jnp.ndarray


def _powers(x):
    return jnp.stack([x, x * x, x ** 3, x ** 4])


def _crossing(p_start, dp, level):
    """Fraction x of a step where its continuous extension ``p_start + dp . (x, x^2, x^3,
    x^4)`` (dp: h times the p row of the interpolant) falls to ``level``, given p(0) >
    level >= p(1): Newton from the linear estimate, clipped to [0, 1], under
    ``stop_gradient``, then one Newton step outside it, whose derivative is the implicit
    one, ``dx = -dp(x) / p'(x)``."""
    def poly(x, p0_, d):
        return p0_ + d @ _powers(x), d @ jnp.stack([jnp.ones_like(x), 2 * x, 3 * x * x,
                                                    4 * x ** 3])

    ps, ds = jax.lax.stop_gradient(p_start), jax.lax.stop_gradient(dp)
    drop = -jnp.sum(ds)                                     # p(0) - p(1)
    x = jnp.clip((ps - level) / jnp.where(drop > 0, drop, 1.0), 0.0, 1.0)
    for _ in range(2):
        value, slope = poly(x, ps, ds)
        x = jnp.clip(x - (value - level) / jnp.where(slope < 0, slope, -1.0), 0.0, 1.0)
    x = jax.lax.stop_gradient(x)
    value, slope = poly(x, p_start, dp)
    return x - jnp.where(slope < 0, (value - level) / jnp.where(slope < 0, slope, -1.0), 0.0)


def _bad(y):
    return ~(jnp.all(jnp.isfinite(y)) & (y[0] > 0.0))


def _path(theta, p0, e_init, axial_strain, drained, e1_eval, rtol, atol, max_steps, h0):
    p0 = jnp.asarray(p0, dtype=jnp.float64)
    t_end = jnp.asarray(axial_strain, dtype=jnp.float64)
    drained = jnp.asarray(drained, dtype=bool)
    ts = jnp.asarray(e1_eval, dtype=jnp.float64)
    n_out = ts.shape[0]
    e_s0 = shearing_void_ratio(p0, e_init, theta.N, theta.lam, jnp)
    w_p0 = isotropic_plastic_work(p0, e_init, theta.N, theta.lam, jnp)
    one = jnp.ones_like(p0)
    scale = jax.lax.stop_gradient(jnp.stack([p0, p0, one, one, one, p0]))

    def f(y):
        return jnp.stack(triaxial_rates(y[0], y[1], y[4], y[5], theta, e_s0, drained, jnp))

    def f_det(y):
        rates, det = triaxial_rates_and_determinant(y[0], y[1], y[4], y[5], theta, e_s0,
                                                    drained, jnp)
        return jnp.stack(rates), jnp.sign(det)

    def write(out, idx, t0, t1, y0, q_mat, h):
        # fill out[idx], ... for every output point ts[k] <= t1 (ts sorted)
        def cond(c):
            _, k = c
            return (k < n_out) & (ts[jnp.minimum(k, n_out - 1)] <= t1)

        def body(c):
            o, k = c
            x = jnp.clip((ts[k] - t0) / jnp.where(h > 0, h, 1.0), 0.0, 1.0)
            powers = jnp.stack([x, x * x, x ** 3, x ** 4])
            return o.at[k].set(y0 + h * (q_mat @ powers)), k + 1

        return jax.lax.while_loop(cond, body, (out, idx))

    zero = jnp.zeros_like(p0)
    y0 = jnp.stack([p0, zero, zero, zero, e_s0, w_p0])
    f0, sign0 = f_det(y0)
    out0 = jnp.zeros((n_out, 6), dtype=jnp.float64) + y0
    out0, idx0 = write(out0, jnp.int32(0), zero, zero, y0, jnp.zeros((6, 4)), zero)
    h_init = jax.lax.stop_gradient(jnp.asarray(h0 * t_end if h0 is not None else 1e-4 * t_end,
                                               dtype=jnp.float64))

    # carry: t, y, f, h, err_prev, out, idx, n_acc, n_rej, n_rhs, status, rejected_last,
    # liquefied
    def cond(c):
        t, _, _, _, _, _, _, n_acc, n_rej, _, status, _, _ = c
        return (t < t_end) & (status == 0) & (n_acc + n_rej < max_steps)

    def body(c):
        t, y, fy, h, err_prev, out, idx, n_acc, n_rej, n_rhs, status, rej_last, _ = c
        last = t + h >= t_end
        h = jnp.where(last, t_end - t, h)
        ks = [fy]
        for i in range(1, 6):
            ks.append(f(y + h * sum(a * k for a, k in zip(_A[i], ks))))
        y_new = y + h * sum(float(b) * k for b, k in zip(_B, ks) if b != 0.0)
        f_new, sign_new = f_det(y_new)
        ks.append(f_new)
        kmat = jnp.stack(ks)                                # (7, 6)
        err_vec = h * (jnp.asarray(_E) @ kmat)
        tol = atol * scale + rtol * jnp.maximum(jnp.abs(y), jnp.abs(y_new))
        err = jnp.sqrt(jnp.mean((err_vec / tol) ** 2))
        bad = _bad(y_new) | ~jnp.all(jnp.isfinite(kmat)) | (sign_new != sign0)
        err = jax.lax.stop_gradient(jnp.where(bad, jnp.inf, err))
        accept = err <= 1.0
        err_c = jnp.maximum(err, 1e-10)
        fac_acc = _SAFETY * err_c ** (-_BETA1) * err_prev ** _BETA2
        fac_acc = jnp.clip(fac_acc, _FAC_MIN, jnp.where(rej_last, 1.0, _FAC_MAX))
        fac_rej = jnp.where(jnp.isfinite(err),
                            jnp.maximum(_FAC_MIN, _SAFETY * err_c ** (-0.2)), _FAC_MIN)
        h_next = jax.lax.stop_gradient(h * jnp.where(accept, fac_acc, fac_rej))
        t_new = jnp.where(last, t_end, t + h)
        q_mat = kmat.T @ jnp.asarray(_P)                    # (6, 4)
        liq = accept & (y_new[0] < floor)                   # liquefied within the step
        x_ev = _crossing(y[0], h * q_mat[0], floor)
        t_ev = jnp.where(liq, t + x_ev * h, t_new)
        y_ev = jnp.where(liq, y + h * (q_mat @ _powers(x_ev)), y_new)
        out_a, idx_a = write(out, idx, t, t_ev, y, q_mat, h)
        tiny = (~accept) & (h_next < 1e-12 * t_end)
        return (jnp.where(liq, t_end, jnp.where(accept, t_new, t)),  # liquefied: done
                jnp.where(accept, y_ev, y),
                jnp.where(accept, f_new, fy), h_next,
                jnp.where(accept, jnp.maximum(err, 1e-4), err_prev),
                jnp.where(accept, out_a, out), jnp.where(accept, idx_a, idx),
                n_acc + accept, n_rej + (~accept), n_rhs + 6,
                jnp.where(tiny, 2, status), ~accept, liq)

    floor = LIQUEFIED_P_RATIO * p0
    c0 = (zero, y0, f0, h_init, jnp.asarray(1e-4), out0, idx0, jnp.int32(0), jnp.int32(0),
          jnp.int32(1), jnp.int32(0), jnp.asarray(False), jnp.asarray(False))
    t, y, _, _, _, out, idx, n_acc, n_rej, n_rhs, status, _, liquefied = jax.lax.while_loop(
        cond, body, c0)
    status = jnp.where((status == 0) & (t < t_end), 1, status)
    out = jnp.where((jnp.arange(n_out) >= idx)[:, None], y, out)   # freeze after failure
    p, q = out[:, 0], out[:, 1]
    u = jnp.where(drained, 0.0, p0 + q / 3.0 - p)
    return AdaptivePath(ts, p, q, out[:, 2], out[:, 3], out[:, 4], out[:, 5], u, status,
                        n_rhs, n_acc, n_rej, liquefied)


def _eval_points(axial_strain, e1_eval, n_out):
    if e1_eval is None:
        return jnp.linspace(0.0, 1.0, n_out) * axial_strain
    return jnp.asarray(e1_eval, dtype=jnp.float64)


@functools.partial(jax.jit, static_argnames=("n_out", "max_steps"))
def simulate_triaxial_adaptive(theta: Params, p0, e_init, axial_strain, drained=True,
                               e1_eval=None, n_out: int = 201, rtol=1e-6, atol=1e-9,
                               max_steps: int = 10000, h0=1e-4) -> AdaptivePath:
    """One strain-controlled triaxial test by adaptive Dormand-Prince 5(4) (jit-compiled).

    theta, p0 (kPa), e_init, axial_strain (final e1), drained as
    :func:`~bayesgran.constitutive.paths.simulate_triaxial`. Output at ``e1_eval``
    (sorted, within [0, axial_strain]; default ``n_out`` equally spaced points from 0).
    rtol, atol: error tolerances (see module doc); max_steps: limit on attempted
    steps (status 1 when hit); h0: first step as a fraction of axial_strain.
    """
    ts = _eval_points(axial_strain, e1_eval, n_out)
    return _path(theta, p0, e_init, axial_strain, drained, ts, rtol, atol, max_steps, h0)


@functools.partial(jax.jit, static_argnames=("n_out", "max_steps"))
def simulate_programme_adaptive(theta: Params, p0, e_init, axial_strain, drained=True,
                                e1_eval=None, n_out: int = 201, rtol=1e-6, atol=1e-9,
                                max_steps: int = 10000, h0=1e-4) -> AdaptivePath:
    """A programme of tests (``vmap`` over p0; e_init, axial_strain, drained broadcast).

    e1_eval: None (``n_out`` equally spaced points per test), shape (n_out,) shared,
    or (n_tests, n_out). Outputs (n_tests, n_out); status and counters (n_tests,).
    """
    p0 = jnp.atleast_1d(jnp.asarray(p0, dtype=jnp.float64))
    shape = p0.shape
    e_init = jnp.broadcast_to(jnp.asarray(e_init, dtype=jnp.float64), shape)
    axial_strain = jnp.broadcast_to(jnp.asarray(axial_strain, dtype=jnp.float64), shape)
    drained = jnp.broadcast_to(jnp.asarray(drained, dtype=bool), shape)
    if e1_eval is None:
        ts = jnp.linspace(0.0, 1.0, n_out)[None, :] * axial_strain[:, None]
    else:
        ts = jnp.broadcast_to(jnp.asarray(e1_eval, dtype=jnp.float64),
                              shape + (jnp.shape(e1_eval)[-1],))
    run = jax.vmap(lambda a, b, c, d, t: _path(theta, a, b, c, d, t, rtol, atol,
                                               max_steps, h0))
    return run(p0, e_init, axial_strain, drained, ts)
