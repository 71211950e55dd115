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

Differentiation, two ways with the same values and derivative (that of the discrete
scheme on its accepted step sequence: the step-size decisions are under
``stop_gradient``):

``gradient="forward"`` (default)
    the loop is a ``jax.lax.while_loop``, which JAX differentiates in forward mode only
    (``jax.jvp``, ``jax.jacfwd``; ``jax.grad`` raises). For the 12 parameters,
    ``jacfwd`` is one batched forward pass with 12 tangents.
``gradient="reverse"``
    a ``jax.custom_vjp`` (``jax.grad`` / ``jax.vjp``; ``jvp`` raises): the forward pass
    records the state at every accepted step and where each output point lies, and
    :func:`_adjoint` pulls the cotangent back step by step (the discrete adjoint), at a
    cost that does not grow with the number of parameters. Measured on the rockfill
    programme (8 tests, 9 free parameters, 2-core machine, one run): forward 2.2 ms,
    value + gradient 58 ms in reverse mode against 18 ms for ``jacfwd`` (26x and 8.5x).
    Each derivative pass through the 6 stages of a step costs ~8x the step on XLA's
    CPU backend (the rates are ~150 scalar operations, many divisions), and the
    vmapped forward pass copies its tape on every step; so forward mode stays the
    default until the model has many more parameters.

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


def _rhs(theta, e_s0, drained):
    """The right-hand side ``f(y)`` and ``f_det(y) = (f(y), sign of the drainage
    determinant)`` of the state ``y = (p, q, eps_v, eps_s, e, W_p)``."""
    def f(y):
        return jnp.stack(triaxial_rates(y[0], y[1], y[4], y[5], theta, e_s0, drained, jnp))

    def f_det(y):
        rates, det = triaxial_rates_and_determinant(y[0], y[1], y[4], y[5], theta, e_s0,
                                                    drained, jnp)
        return jnp.stack(rates), jnp.sign(det)

    return f, f_det


def _stages(f, y, fy, h):
    """The first 6 stages (``fy = f(y)`` first) and the 5th-order solution of one step."""
    ks = [fy]
    for i in range(1, 6):
        ks.append(f(y + h * sum(a * k for a, k in zip(_A[i], ks))))
    return ks, y + h * sum(float(b) * k for b, k in zip(_B, ks) if b != 0.0)


def _event_state(y, h, q_mat, floor):
    """(fraction of the step, state) where the step's continuous extension reaches p =
    ``floor`` (see :func:`_crossing`)."""
    x_ev = _crossing(y[0], h * q_mat[0], floor)
    return x_ev, y + h * (q_mat @ _powers(x_ev))


def _solve(theta, e_s0, y0, p0, drained, ts, t_end, rtol, atol, max_steps, h_init, record):
    """Integrate from ``y0`` (the start of shear) to ``t_end``, output at ``ts``.

    Returns ``(out, status, n_rhs, n_accepted, n_rejected, liquefied, tape)``. With
    ``record`` (static), ``tape = (ys, hs, s_out, x_out)``: the state at the start of
    every accepted step (``ys[k]``, k = 0..n_accepted, the last one the final state),
    its step size ``hs[k]``, and for every output point the step it lies in (``s_out``,
    n_accepted for points holding the final state) and its fraction of that step
    (``x_out``), all :func:`_adjoint` needs; else ``tape`` is None.
    """
    n_out = ts.shape[0]
    one = jnp.ones_like(p0)
    scale = jax.lax.stop_gradient(jnp.stack([p0, p0, one, one, one, p0]))
    f, f_det = _rhs(theta, e_s0, drained)
    floor = LIQUEFIED_P_RATIO * p0

    def write(outs, t0, t1, y0, q_mat, h, step, accept):
        # every output point in (t0, t1] of an accepted step, from its continuous
        # extension: one masked pass over all points (no inner loop, which vmap would
        # turn into a select of the whole buffer per iteration)
        o, s, xs = outs
        sel = accept & (ts > t0) & (ts <= t1)
        x = jnp.clip((ts - t0) / jnp.where(h > 0, h, 1.0), 0.0, 1.0)
        o = jnp.where(sel[:, None], y0 + h * (_powers(x).T @ q_mat.T), o)
        if record:
            s, xs = jnp.where(sel, step, s), jnp.where(sel, x, xs)
        return o, s, xs

    zero = jnp.zeros_like(p0)
    f0, sign0 = f_det(y0)
    tape_out = (jnp.zeros(n_out, jnp.int32), jnp.zeros(n_out)) if record else (None, None)
    outs0 = (jnp.zeros((n_out, 6)) + y0, *tape_out)     # points at e1 = 0 hold y0
    steps = ((jnp.zeros((max_steps + 1 + _CHUNK, 6)).at[0].set(y0),
              jnp.zeros(max_steps + _CHUNK))
             if record else (None, None))

    # carry: t, y, f, h, err_prev, (out, s_out, x_out), t_done, n_acc, n_rej, n_rhs,
    # status, rejected_last, liquefied, (ys, hs)
    def cond(c):
        t, n_acc, n_rej, status = c[0], c[7], c[8], c[10]
        return (t < t_end) & (status == 0) & (n_acc + n_rej < max_steps)

    def body(c):
        t, y, fy, h, err_prev, outs, t_done, n_acc, n_rej, n_rhs, status, rej_last, _, steps = c
        last = t + h >= t_end
        h = jnp.where(last, t_end - t, h)
        ks, y_new = _stages(f, y, fy, h)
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
        x_ev, y_ev = _event_state(y, h, q_mat, floor)
        t_ev = jnp.where(liq, t + x_ev * h, t_new)
        y_ev = jnp.where(liq, y_ev, y_new)
        outs = write(outs, t, t_ev, y, q_mat, h, n_acc, accept)
        if record:   # rejected attempts are overwritten by the next accepted one
            steps = (steps[0].at[n_acc + 1].set(y_ev), steps[1].at[n_acc].set(h))
        tiny = (~accept) & (h_next < 1e-12 * t_end)
        return (jnp.where(liq, t_end, jnp.where(accept, t_new, t)),  # liquefied: done
                jnp.where(accept, y_ev, y),
                jnp.where(accept, f_new, fy), h_next,
                jnp.where(accept, jnp.maximum(err, 1e-4), err_prev),
                outs, jnp.where(accept, t_ev, t_done),
                n_acc + accept, n_rej + (~accept), n_rhs + 6,
                jnp.where(tiny, 2, status), ~accept, liq, steps)

    c0 = (zero, y0, f0, h_init, jnp.asarray(1e-4), outs0, zero, jnp.int32(0),
          jnp.int32(0), jnp.int32(1), jnp.int32(0), jnp.asarray(False), jnp.asarray(False),
          steps)
    (t, y, _, _, _, (out, s_out, x_out), t_done, n_acc, n_rej, n_rhs, status, _, liquefied,
     steps) = jax.lax.while_loop(cond, body, c0)
    status = jnp.where((status == 0) & (t < t_end), 1, status)
    frozen = ts > t_done                                # after a failure or the event
    out = jnp.where(frozen[:, None], y, out)
    tape = (steps[0], steps[1], jnp.where(frozen, n_acc, s_out), x_out) if record else None
    return out, status, n_rhs, n_acc, n_rej, liquefied, tape


@functools.partial(jax.custom_vjp, nondiff_argnums=(0,))
def _integrate(max_steps, theta_vec, e_s0, y0, p0, drained, ts, t_end, rtol, atol, h_init):
    """:func:`_solve` for a programme (leading axis: tests; theta_vec (12,) and the
    tolerances shared, ``drained`` as 0./1.) as a function of (theta_vec, e_s0, y0)
    with a reverse-mode derivative (:func:`_adjoint`). Returns ``(out, status, n_rhs,
    n_accepted, n_rejected, liquefied)``, each with the tests axis first."""
    return _integrate_fwd(max_steps, theta_vec, e_s0, y0, p0, drained, ts, t_end, rtol,
                          atol, h_init)[0]


def _integrate_fwd(max_steps, theta_vec, e_s0, y0, p0, drained, ts, t_end, rtol, atol,
                   h_init):
    theta = Params(*theta_vec)
    run = jax.vmap(lambda e, y, p, d, t, te, h: _solve(theta, e, y, p, d > 0.5, t, te, rtol,
                                                       atol, max_steps, h, record=True))
    *primal, tape = run(e_s0, y0, p0, drained, ts, t_end, h_init)
    return tuple(primal), (theta_vec, e_s0, p0, drained, tape, primal[1], primal[3],
                           primal[5], (ts, t_end, rtol, atol, h_init))


_CHUNK = 32
"""Accepted steps linearised together by :func:`_adjoint` (one vectorised call)."""
_MOVING = np.array([0, 1, 4, 5])
"""The state components the rates depend on (p, q, e, W_p); the strains only add up."""
_STILL = np.array([2, 3])


def _step_map(y, theta_vec, e_s0, drained, floor, h, g_sum, g_pow, liq):
    """One accepted step as the adjoint sees it: ``(y_next, s)`` with ``y_next`` the
    5th-order solution (the event state on a liquefying step) and ``s = g_sum . y + h
    sum(Q * g_pow)`` the step's output points' share of ``g . outputs``."""
    f, _ = _rhs(Params(*theta_vec), e_s0, drained)
    ks, y_new = _stages(f, y, f(y), h)
    q_mat = jnp.stack(ks + [f(y_new)]).T @ jnp.asarray(_P)
    y_next = jnp.where(liq, _event_state(y, h, q_mat, floor)[1], y_new)
    return y_next, g_sum @ y + h * jnp.sum(q_mat * g_pow)


def _chunk_adjoint(c_idx, lam, theta_vec, e_s0, p0, drained, tape, n_acc, liquefied, g_out):
    """One test's adjoint over the accepted steps ``c_idx * _CHUNK ...`` (see
    :func:`_adjoint`): ``lam`` the cotangent of the state after the chunk. Returns the
    cotangent of the state at its start and the chunk's share of the cotangents of
    theta_vec and e_s0."""
    ys, hs, s_out, x_out = tape
    floor = LIQUEFIED_P_RATIO * p0
    k = c_idx * _CHUNK + jnp.arange(_CHUNK)
    valid = k < n_acc
    onehot = ((s_out[None, :] == k[:, None]) & valid[:, None]).astype(g_out.dtype)
    g_sum = onehot @ g_out                                           # (chunk, 6)
    g_pow = jnp.einsum("kj,ji,jm->kim", onehot, g_out, jax.vmap(_powers)(x_out))
    y_k = jax.lax.dynamic_slice_in_dim(ys, c_idx * _CHUNK, _CHUNK)
    h_k = jax.lax.dynamic_slice_in_dim(hs, c_idx * _CHUNK, _CHUNK)
    liq = liquefied & (k == n_acc - 1)

    def step_map(y, tv, e, h, gs, gp, lq):
        return _step_map(y, tv, e, drained > 0.5, floor, h, gs, gp, lq)

    def moving_jacobian(y, h, gs, gp, lq):             # (7, 4): rows y_next and s
        def of_moving(z):
            y_next, s = step_map(y.at[_MOVING].set(z), theta_vec, e_s0, h, gs, gp, lq)
            return jnp.concatenate([y_next, s[None]])
        return jax.jacfwd(of_moving)(y[_MOVING])

    def parameter_share(y, h, gs, gp, lq, lam_next):
        def of_params(tv, e):
            y_next, s = step_map(y, tv, e, h, gs, gp, lq)
            return lam_next @ y_next + s
        return jax.grad(of_params, argnums=(0, 1))(theta_vec, e_s0)

    jac = jax.vmap(moving_jacobian)(y_k, h_k, g_sum, g_pow, liq)

    def back(i, carry):                                 # step j = chunk - 1 - i
        lam, lams = carry
        j = _CHUNK - 1 - i
        new = jnp.zeros(6).at[_MOVING].set(jac[j, :6].T @ lam + jac[j, 6])
        new = new.at[_STILL].set(lam[_STILL] + g_sum[j, _STILL])
        return jnp.where(valid[j], new, lam), lams.at[j].set(lam)

    lam, lam_next = jax.lax.fori_loop(0, _CHUNK, back, (lam, jnp.zeros((_CHUNK, 6))))
    d_theta, d_e = jax.vmap(parameter_share)(y_k, h_k, g_sum, g_pow, liq, lam_next)
    return (lam, jnp.sum(jnp.where(valid[:, None], d_theta, 0.0), axis=0),
            jnp.sum(jnp.where(valid, d_e, 0.0)))


def _adjoint(max_steps, res, cts):
    """The discrete adjoint of the accepted step sequence of every test.

    Step k maps its start state ``y_k`` to ``y_{k+1}`` and its output points to the
    continuous extension ``y_k + h_k Q_k(y_k) P(x)`` (:func:`_step_map`). With ``lam_k``
    the cotangent of ``y_k``: ``lam_N`` collects the output points holding the final
    state, ``lam_k = A_k^T lam_{k+1} + ds_k/dy_k`` (``A_k = dy_{k+1}/dy_k``), and the
    parameters' cotangent sums ``(dy_{k+1}/dtheta)^T lam_{k+1} + ds_k/dtheta``. The
    steps are taken :data:`_CHUNK` at a time, last chunk first, the same chunk of every
    test together: ``A_k`` of the chunk by forward mode in the 4 components the rates
    depend on (the strain columns of A are the identity), all steps in one vectorised
    call; the short recursion; then one vectorised ``vjp`` for the parameters. The
    step sizes are constants (as under ``stop_gradient`` in forward mode), so this is
    the exact derivative of the discrete scheme, the one ``jax.jacfwd`` of
    :func:`simulate_programme_adaptive` gives. Zero for a test whose simulation failed
    (status != 0).
    """
    theta_vec, e_s0, p0, drained, tape, status, n_acc, liquefied, zeros = res
    g_out = cts[0]
    s_out = tape[2]
    lam_end = jnp.sum(jnp.where((s_out == n_acc[:, None])[..., None], g_out, 0.0), axis=1)
    per_test = jax.vmap(_chunk_adjoint, in_axes=(None, 0, None, 0, 0, 0, 0, 0, 0, 0))

    def chunk(c):
        c_idx, lam, g_theta, g_e = c
        lam, d_theta, d_e = per_test(c_idx, lam, theta_vec, e_s0, p0, drained, tape, n_acc,
                                     liquefied, g_out)
        return c_idx - 1, lam, g_theta + d_theta, g_e + d_e

    c_last = (jnp.max(n_acc) - 1) // _CHUNK
    _, lam, g_theta, g_e = jax.lax.while_loop(
        lambda c: c[0] >= 0, chunk,
        (c_last, lam_end, jnp.zeros((n_acc.shape[0],) + theta_vec.shape), jnp.zeros_like(e_s0)))
    ok = status == 0
    g_theta = jnp.sum(jnp.where(ok[:, None], g_theta, 0.0), axis=0)
    return (g_theta, jnp.where(ok, g_e, 0.0), jnp.where(ok[:, None], lam, 0.0),
            jnp.zeros_like(p0), jnp.zeros_like(drained),
            *jax.tree_util.tree_map(jnp.zeros_like, zeros))


_integrate.defvjp(_integrate_fwd, _adjoint)


def _start(theta, p0, e_init, axial_strain, drained, e1_eval, h0):
    """(p0, t_end, drained, ts, e_s0, y0, h_init) of one test as arrays: the state at
    the start of shear on the ICL and the first step."""
    p0 = jnp.asarray(p0, dtype=jnp.float64)
    t_end = jnp.asarray(axial_strain, dtype=jnp.float64)
    e_s0 = shearing_void_ratio(p0, e_init, theta.N, theta.lam, jnp)
    w_p0 = isotropic_plastic_work(p0, e_init, theta.N, theta.lam, jnp)
    zero = jnp.zeros_like(p0)
    y0 = jnp.stack([p0, zero, zero, zero, e_s0, w_p0])
    h_init = jax.lax.stop_gradient(jnp.asarray(h0 * t_end if h0 is not None else 1e-4 * t_end,
                                               dtype=jnp.float64))
    return (p0, t_end, jnp.asarray(drained, dtype=bool), jnp.asarray(e1_eval, jnp.float64),
            e_s0, y0, h_init)


def _finish(ts, p0, drained, out, status, n_rhs, n_acc, n_rej, liquefied) -> AdaptivePath:
    p, q = out[..., 0], out[..., 1]
    u = jnp.where(drained[..., None] if p.ndim > drained.ndim else drained, 0.0,
                  (p0[..., None] if p.ndim > p0.ndim else p0) + q / 3.0 - p)
    return AdaptivePath(ts, p, q, out[..., 2], out[..., 3], out[..., 4], out[..., 5], u,
                        status, n_rhs, n_acc, n_rej, liquefied)


def _path(theta, p0, e_init, axial_strain, drained, e1_eval, rtol, atol, max_steps, h0):
    """One test, differentiable in forward mode."""
    p0, t_end, drained, ts, e_s0, y0, h_init = _start(theta, p0, e_init, axial_strain,
                                                       drained, e1_eval, h0)
    *res, _ = _solve(theta, e_s0, y0, p0, drained, ts, t_end, jnp.asarray(rtol, jnp.float64),
                     jnp.asarray(atol, jnp.float64), max_steps, h_init, False)
    return _finish(ts, p0, drained, *res)


def _programme_reverse(theta, p0, e_init, axial_strain, drained, ts, rtol, atol, max_steps,
                       h0):
    """The tests of a programme (1-D arrays, ts (tests, points)), differentiable in
    reverse mode through :func:`_integrate`."""
    p0, t_end, drained, ts, e_s0, y0, h_init = jax.vmap(
        lambda a, b, c, d, t: _start(theta, a, b, c, d, t, h0))(p0, e_init, axial_strain,
                                                                drained, ts)
    theta_vec = jnp.stack([jnp.asarray(v, jnp.float64) for v in theta])
    res = _integrate(max_steps, theta_vec, e_s0, y0, p0, drained.astype(jnp.float64), ts,
                     t_end, jnp.asarray(rtol, jnp.float64), jnp.asarray(atol, jnp.float64),
                     h_init)
    return _finish(ts, p0, drained, *res)


def _eval_points(axial_strain, e1_eval, n_out):
    if e1_eval is None:
        return jnp.linspace(0.0, 1.0, n_out) * axial_strain
    return jnp.asarray(e1_eval, dtype=jnp.float64)


@functools.partial(jax.jit, static_argnames=("n_out", "max_steps", "gradient"))
def simulate_triaxial_adaptive(theta: Params, p0, e_init, axial_strain, drained=True,
                               e1_eval=None, n_out: int = 201, rtol=1e-6, atol=1e-9,
                               max_steps: int = 10000, h0=1e-4,
                               gradient: str = "forward") -> AdaptivePath:
    """One strain-controlled triaxial test by adaptive Dormand-Prince 5(4) (jit-compiled).

    theta, p0 (kPa), e_init, axial_strain (final e1), drained as
    :func:`~bayesgran.constitutive.paths.simulate_triaxial`. Output at ``e1_eval``
    (sorted, within [0, axial_strain]; default ``n_out`` equally spaced points from 0).
    rtol, atol: error tolerances (see module doc); max_steps: limit on attempted
    steps (status 1 when hit); h0: first step as a fraction of axial_strain;
    gradient: ``"forward"`` (differentiable by ``jax.jvp`` / ``jax.jacfwd``) or
    ``"reverse"`` (by ``jax.grad`` / ``jax.vjp``, through the discrete adjoint; the same
    values and derivative, see the module doc).
    """
    ts = _eval_points(axial_strain, e1_eval, n_out)
    _check_gradient(gradient)
    if gradient == "forward":
        return _path(theta, p0, e_init, axial_strain, drained, ts, rtol, atol, max_steps, h0)
    one = [jnp.atleast_1d(jnp.asarray(v)) for v in (p0, e_init, axial_strain, drained)]
    path = _programme_reverse(theta, *one, ts[None, :], rtol, atol, max_steps, h0)
    return jax.tree_util.tree_map(lambda a: a[0], path)._replace(e1=ts)


@functools.partial(jax.jit, static_argnames=("n_out", "max_steps", "gradient"))
def simulate_programme_adaptive(theta: Params, p0, e_init, axial_strain, drained=True,
                                e1_eval=None, n_out: int = 201, rtol=1e-6, atol=1e-9,
                                max_steps: int = 10000, h0=1e-4,
                                gradient: str = "forward") -> AdaptivePath:
    """A programme of tests (``vmap`` over p0; e_init, axial_strain, drained broadcast).

    e1_eval: None (``n_out`` equally spaced points per test), shape (n_out,) shared,
    or (n_tests, n_out). Outputs (n_tests, n_out); status and counters (n_tests,).
    gradient: as :func:`simulate_triaxial_adaptive`.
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
    _check_gradient(gradient)
    if gradient == "reverse":
        return _programme_reverse(theta, p0, e_init, axial_strain, drained, ts, rtol, atol,
                                  max_steps, h0)
    run = jax.vmap(lambda a, b, c, d, t: _path(theta, a, b, c, d, t, rtol, atol,
                                               max_steps, h0))
    return run(p0, e_init, axial_strain, drained, ts)


def _check_gradient(gradient):
    if gradient not in ("forward", "reverse"):
        raise ValueError(f"gradient must be 'forward' or 'reverse', got {gradient!r}")
