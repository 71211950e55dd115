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
    runs the tests' loops as one loop vectorised by hand and records every attempted
    step (start state, step size, accepted) in row i of a tape, i the iteration, so
    the tape is written in place (a ``vmap`` of per-test loops indexes it by a
    batched counter and copies it every step: measured 26 ms against 2.2 ms for the
    forward programme). :func:`_adjoint` pulls the cotangent back through the
    accepted steps (the discrete adjoint), at a cost that does not grow with the
    number of parameters: the steps of :data:`_CHUNK` rows linearised in one
    vectorised call, their pullbacks applied to the state's cotangent row by row,
    the parameters' share of all rows in one vectorised call. Measured on the
    rockfill programme (8 tests, 9 free parameters, 55 rows, 2-core machine,
    ``benchmarks/triaxial_gradient.py``, one run): value and gradient 5.4x the
    forward programme, against 7.3x for ``jacfwd`` (and 28x for the per-step adjoint
    it replaced). On XLA's CPU backend a row's pullback costs ~70 us against ~30 us
    for a forward step: the cost is the number of small kernels per row, not
    arithmetic.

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


def _stepper(theta, e_s0, y0, p0, drained, ts, t_end, rtol, atol, max_steps, h_init, record):
    """One test's integration from ``y0`` (the start of shear) to ``t_end``, output at
    ``ts``, as ``(c0, cond, body, finish)`` of a loop ``while cond(c): c, att =
    body(c, row)``.

    ``att = (y, h, accepted, liquefied)`` of the attempt: its start state, step size,
    whether it was accepted and whether p crossed the liquefaction level within it.
    ``row`` is the loop's iteration count; with ``record`` (static) every output point
    remembers the row of the accepted step it lies in and its fraction of the step.
    ``finish(c)`` returns ``(out, status, n_rhs, n_accepted, n_rejected, liquefied,
    where)``: with ``record``, ``where = (s_out, x_out)`` (s_out -1 for points holding
    the final state), all :func:`_adjoint` needs besides the attempts; else None.
    """
    n_out = ts.shape[0]
    one = jnp.ones_like(p0)
    scale = jax.lax.stop_gradient(jnp.stack([p0, p0, one, one, one, p0]))
    f, f_det = _rhs(theta, e_s0, drained)
    floor = LIQUEFIED_P_RATIO * p0

    def write(outs, t0, t1, y0, q_mat, h, row, accept):
        # every output point in (t0, t1] of an accepted step, from its continuous
        # extension: one masked pass over all points (no inner loop, which vmap would
        # turn into a select of the whole buffer per iteration)
        o, s, xs = outs
        sel = accept & (ts > t0) & (ts <= t1)
        x = jnp.clip((ts - t0) / jnp.where(h > 0, h, 1.0), 0.0, 1.0)
        o = jnp.where(sel[:, None], y0 + h * (_powers(x).T @ q_mat.T), o)
        if record:
            s, xs = jnp.where(sel, row, s), jnp.where(sel, x, xs)
        return o, s, xs

    zero = jnp.zeros_like(p0)
    f0, sign0 = f_det(y0)
    where0 = (jnp.zeros(n_out, jnp.int32), jnp.zeros(n_out)) if record else (None, None)
    outs0 = (jnp.zeros((n_out, 6)) + y0, *where0)     # points at e1 = 0 hold y0

    # carry: t, y, f, h, err_prev, (out, s_out, x_out), t_done, n_acc, n_rej, n_rhs,
    # status, rejected_last, liquefied, sign of the drainage determinant at y0
    def cond(c):
        t, n_acc, n_rej, status = c[0], c[7], c[8], c[10]
        return (t < t_end) & (status == 0) & (n_acc + n_rej < max_steps)

    def body(c, row):
        (t, y, fy, h, err_prev, outs, t_done, n_acc, n_rej, n_rhs, status, rej_last, _,
         sign0) = c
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
        outs = write(outs, t, t_ev, y, q_mat, h, row, accept)
        tiny = (~accept) & (h_next < 1e-12 * t_end)
        return ((jnp.where(liq, t_end, jnp.where(accept, t_new, t)),  # liquefied: done
                 jnp.where(accept, y_ev, y),
                 jnp.where(accept, f_new, fy), h_next,
                 jnp.where(accept, jnp.maximum(err, 1e-4), err_prev),
                 outs, jnp.where(accept, t_ev, t_done),
                 n_acc + accept, n_rej + (~accept), n_rhs + 6,
                 jnp.where(tiny, 2, status), ~accept, liq, sign0),
                (y, h, accept, liq))

    c0 = (zero, y0, f0, h_init, jnp.asarray(1e-4), outs0, zero, jnp.int32(0),
          jnp.int32(0), jnp.int32(1), jnp.int32(0), jnp.asarray(False), jnp.asarray(False),
          sign0)

    def finish(c):
        (t, y, _, _, _, (out, s_out, x_out), t_done, n_acc, n_rej, n_rhs, status, _,
         liquefied, _) = c
        status = jnp.where((status == 0) & (t < t_end), 1, status)
        frozen = ts > t_done                            # after a failure or the event
        out = jnp.where(frozen[:, None], y, out)
        where = (jnp.where(frozen, -1, s_out), x_out) if record else None
        return out, status, n_rhs, n_acc, n_rej, liquefied, where

    return c0, cond, body, finish


def _solve(theta, e_s0, y0, p0, drained, ts, t_end, rtol, atol, max_steps, h_init):
    """:func:`_stepper`'s loop for one test (differentiable in forward mode): ``(out,
    status, n_rhs, n_accepted, n_rejected, liquefied)``."""
    c0, cond, body, finish = _stepper(theta, e_s0, y0, p0, drained, ts, t_end, rtol, atol,
                                      max_steps, h_init, record=False)
    return finish(jax.lax.while_loop(cond, lambda c: body(c, 0)[0], c0))[:-1]


def _solve_recorded(theta, e_s0, y0, p0, drained, ts, t_end, rtol, atol, max_steps,
                    h_init):
    """:func:`_stepper`'s loops for all tests of a programme (leading axis) in one
    ``while_loop`` vectorised by hand, recording every attempt in row ``i`` (the
    iteration, the same for all tests, so each row is written in place: a ``vmap`` of
    per-test loops would index its tape by a batched counter and copy it every step).

    Returns the outputs of ``finish`` (tests axis first) and the tape ``(n_rows, ys,
    hs, steps, liqs, s_out, x_out)``: rows ``< n_rows`` of the attempts' start states
    (rows, tests, 6), step sizes, ``steps`` (attempt accepted while the test was
    running) and ``liqs`` (that step liquefied).
    """
    args = (e_s0, y0, p0, drained, ts, t_end, h_init)

    def parts(a):           # one test's (c0, cond, body, finish)
        e, y, p, d, t, te, h = a
        return _stepper(theta, e, y, p, d, t, te, rtol, atol, max_steps, h, record=True)

    running = jax.vmap(lambda a, c: parts(a)[1](c))
    bodies = jax.vmap(lambda a, c, row: parts(a)[2](c, row), in_axes=(0, 0, None))
    n_tests = y0.shape[0]
    n = max_steps + _CHUNK                     # whole chunks for the adjoint
    tape0 = (jnp.zeros((n, n_tests, 6)), jnp.zeros((n, n_tests)), jnp.zeros((n, n_tests), bool),
             jnp.zeros((n, n_tests), bool))

    def body(s):                   # run: the tests still integrating (once per row)
        c, run, i, tape = s
        new, (y, h, accept, liq) = bodies(args, c, i)
        c = jax.tree_util.tree_map(   # finished tests keep their carry
            lambda a, b: jnp.where(run.reshape(run.shape + (1,) * (a.ndim - 1)), a, b), new, c)
        rows = (y, h, run & accept, run & liq)
        return c, running(args, c), i + 1, tuple(t.at[i].set(r) for t, r in zip(tape, rows))

    c0 = jax.vmap(lambda a: parts(a)[0])(args)
    c, _, n_rows, tape = jax.lax.while_loop(lambda s: jnp.any(s[1]), body,
                                            (c0, running(args, c0), jnp.int32(0), tape0))
    *out, (s_out, x_out) = jax.vmap(lambda a, c: parts(a)[3](c))(args, c)
    return tuple(out), (n_rows, *tape, s_out, x_out)


@functools.partial(jax.custom_vjp, nondiff_argnums=(0,))
def _integrate(max_steps, theta_vec, e_s0, y0, p0, drained, ts, t_end, rtol, atol, h_init):
    """:func:`_solve_recorded` (leading axis: tests; theta_vec (12,) and the tolerances
    shared, ``drained`` as 0./1.) as a function of (theta_vec, e_s0, y0) with a
    reverse-mode derivative (:func:`_adjoint`). Returns ``(out, status, n_rhs,
    n_accepted, n_rejected, liquefied)``, each with the tests axis first."""
    return _integrate_fwd(max_steps, theta_vec, e_s0, y0, p0, drained, ts, t_end, rtol,
                          atol, h_init)[0]


def _integrate_fwd(max_steps, theta_vec, e_s0, y0, p0, drained, ts, t_end, rtol, atol,
                   h_init):
    primal, tape = _solve_recorded(Params(*theta_vec), e_s0, y0, p0, drained > 0.5, ts,
                                   t_end, rtol, atol, max_steps, h_init)
    return primal, (theta_vec, e_s0, p0, drained, tape, primal[1],
                    (ts, t_end, rtol, atol, h_init))


_CHUNK = 64
"""Tape rows linearised together by :func:`_adjoint` (one vectorised call)."""


def _step_map(y, k1, theta_vec, e_s0, drained, floor, h, g_sum, g_pow, liq):
    """One accepted step as the adjoint sees it, from its start state ``y`` and first
    stage ``k1 = f(y)`` (the previous step's last, FSAL): ``(y_next, k7, s)`` with
    ``y_next`` the 5th-order solution (the event state on a liquefying step), ``k7 =
    f(5th-order solution)`` and ``s = g_sum . y + h sum(Q * g_pow)`` the step's output
    points' share of ``g . outputs``."""
    f, _ = _rhs(Params(*theta_vec), e_s0, drained)
    ks, y_new = _stages(f, y, k1, h)
    k7 = f(y_new)
    q_mat = jnp.stack(ks + [k7]).T @ jnp.asarray(_P)
    y_next = jnp.where(liq, _event_state(y, h, q_mat, floor)[1], y_new)
    return y_next, k7, g_sum @ y + h * jnp.sum(q_mat * g_pow)


def _adjoint(max_steps, res, cts):
    """The discrete adjoint of the accepted step sequence of every test.

    Step k maps its start state ``y_k`` and first stage ``k1_k = f(y_k)`` to
    ``(y_{k+1}, k1_{k+1})`` and its output points to the continuous extension ``y_k +
    h_k Q_k P(x)`` (:func:`_step_map`). With ``lam_k`` the cotangent of ``(y_k, k1_k)``:
    ``lam_N`` collects the output points holding the final state, ``lam_k`` is the
    step's pullback of ``lam_{k+1}`` plus its outputs' share, and the parameters'
    cotangent sums the pullbacks' parameter parts; finally ``k1_0 = f(y_0)`` is pulled
    back into ``y_0``. The tape rows are taken :data:`_CHUNK` at a time, last chunk
    first: the steps of a chunk (all tests) are linearised in one vectorised call, the
    recursion applies their pullbacks to the state's cotangent row by row (a test's
    rejected or finished rows leave it as it is), then the parameter parts of all rows
    in one vectorised call again (XLA's CPU loop fusions would recompute a row's
    shared cotangent chain once per parameter). The step sizes are constants (as
    under ``stop_gradient`` in forward mode), so this is the exact derivative of the
    discrete scheme, the one ``jax.jacfwd`` of :func:`simulate_programme_adaptive`
    gives. Zero for a test whose simulation failed (status != 0).
    """
    theta_vec, e_s0, p0, drained, tape, status, zeros = res
    n_rows, ys, hs, steps, liqs, s_out, x_out = tape
    g_out = cts[0]
    lam_end = jnp.sum(jnp.where((s_out == -1)[..., None], g_out, 0.0), axis=1)
    # each point's cotangent times its powers of x: (tests, points, 6, 4)
    g_pow_point = g_out[..., None] * jax.vmap(jax.vmap(_powers))(x_out)[..., None, :]
    floor = LIQUEFIED_P_RATIO * p0

    def rates(y, tv, e, d):
        return _rhs(Params(*tv), e, d > 0.5)[0](y)

    def linearise(y, h, g_sum, g_pow, liq, e, d, fl):      # one step of one test
        return jax.vjp(lambda y_, k1, tv, e_: _step_map(y_, k1, tv, e_, d > 0.5, fl, h,
                                                         g_sum, g_pow, liq),
                       y, rates(y, theta_vec, e, d), theta_vec, e)[1]

    # over (rows, tests); the tests' constants (e_s0, drained, floor) shared by the rows
    linearise_rows = jax.vmap(jax.vmap(linearise), in_axes=(0,) * 5 + (None,) * 3)
    pull_tests = jax.vmap(lambda pullback, lam, mu: pullback((lam, mu, jnp.ones(()))))

    def chunk(c):
        first, lam, mu, g_theta, g_e = c
        rows = first + jnp.arange(_CHUNK)
        onehot = (s_out[None] == rows[:, None, None]).astype(g_out.dtype)  # (R, tests, pts)
        g_sum = jnp.einsum("rtj,tji->rti", onehot, g_out)
        g_pow = jnp.einsum("rtj,tjim->rtim", onehot, g_pow_point)
        take = lambda a: jax.lax.dynamic_slice_in_dim(a, first, _CHUNK)
        pullbacks = linearise_rows(take(ys), take(hs), g_sum, g_pow, take(liqs), e_s0,
                                   drained, floor)
        step = take(steps)

        def back(j, c):               # the cotangents of the state and k1 only
            lam, mu, lams, mus = c
            pullback = jax.tree_util.tree_map(lambda r: r[j], pullbacks)
            d_y, d_k1 = pull_tests(pullback, lam, mu)[:2]
            return (jnp.where(step[j][:, None], d_y, lam), jnp.where(step[j][:, None], d_k1, mu),
                    lams.at[j].set(lam), mus.at[j].set(mu))

        n = jnp.minimum(n_rows - first, _CHUNK)        # rows of this chunk, last first
        zero = jnp.zeros((_CHUNK,) + lam.shape)
        lam, mu, lams, mus = jax.lax.fori_loop(0, n, lambda k, c: back(n - 1 - k, c),
                                               (lam, mu, zero, zero))
        # the parameters' cotangents of all rows at once, from the cotangents after them
        d_theta, d_e = jax.vmap(pull_tests)(pullbacks, lams, mus)[2:]
        return (first - _CHUNK, lam, mu,
                g_theta + jnp.sum(jnp.where(step[..., None], d_theta, 0.0), axis=0),
                g_e + jnp.sum(jnp.where(step, d_e, 0.0), axis=0))

    _, lam, mu, g_theta, g_e = jax.lax.while_loop(
        lambda c: c[0] >= 0, chunk,
        (((n_rows - 1) // _CHUNK) * _CHUNK, lam_end, jnp.zeros_like(lam_end),
         jnp.zeros((e_s0.shape[0],) + theta_vec.shape), jnp.zeros_like(e_s0)))
    # k1_0 = f(y_0)
    d_y0, d_theta0, d_e0 = jax.vmap(
        lambda y, e, d, m: jax.vjp(lambda y_, tv, e_: rates(y_, tv, e_, d), y, theta_vec,
                                   e)[1](m))(ys[0], e_s0, drained, mu)
    lam, g_theta, g_e = lam + d_y0, g_theta + d_theta0, g_e + d_e0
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
    res = _solve(theta, e_s0, y0, p0, drained, ts, t_end, jnp.asarray(rtol, jnp.float64),
                 jnp.asarray(atol, jnp.float64), max_steps, h_init)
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
