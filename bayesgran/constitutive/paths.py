"""Strain-controlled triaxial compression paths in JAX (float64, ``lax.scan``, ``vmap``).

A test is isotropic compression along the ICL from ``e_init`` (at p = 0) to ``p0``,
then shearing at constant ``d e1 = axial_strain / n_steps``, drained (dq = 3 dp) or
undrained (d eps_v = 0, pore pressure ``u = p0 + q/3 - p``). The state is
``(p, q, eps_v, eps_s, e, W_p)``; W_p starts at the plastic work of the isotropic
stage (:func:`~bayesgran.constitutive.model.isotropic_plastic_work`), which sets the
initial B_lambda, and accumulates ``<p d eps_v^p + q d eps_s^p>``.

Schemes (``scheme=``):

``"thesis"``
    explicit Euler on the compliance form of appendix 8.A (A, B, C, D). At eta = 0
    the "large H_p" is ``H_p = L / max(eta, 1e-9)`` (``model.H_P_ETA_FLOOR``).
    Divides by H_p, so it is ill-conditioned near the peak (H_p -> 0).
``"stiffness"``
    explicit midpoint rule (RK2, second order) on the stiffness form D_ep, finite at
    eta = 0 and at H_p = 0. See :func:`~bayesgran.constitutive.model.triaxial_rates`
    for the 2x2 solve of the drainage constraint.
``"stiffness_euler"``
    explicit Euler on the stiffness form (first order; for convergence studies).

Failure: if a step produces a non-finite state, ``p <= 0``, or crosses a drained limit
point (the sign of :func:`~bayesgran.constitutive.model.drainage_determinant` changes:
a fixed step would otherwise jump over the singularity and report a wrong path as
good; measured on a prior draw, RK2 at 200 steps ended at q = 2e5 kPa there) the
state is frozen at the last valid one for the rest of the path and ``status = 1`` (0 = ok); outputs stay
finite. Gradients of a failed path are not meaningful (they may be NaN): a likelihood
should treat ``status == 1`` as a simulation failure (-inf), and the fix is more steps
or a parameter set away from liquefaction (p -> 0).

This module imports JAX, with float64 on (:mod:`bayesgran._jax`).
"""

from __future__ import annotations

import functools
from typing import NamedTuple

from .._jax import jax, jnp

from .model import (
    Params,
    drainage_determinant,
    isotropic_plastic_work,
    shearing_void_ratio,
    triaxial_rates,
    triaxial_rates_compliance,
)

__all__ = ["SCHEMES", "TriaxialPath", "simulate_programme", "simulate_triaxial"]

SCHEMES = ("thesis", "stiffness", "stiffness_euler")


class TriaxialPath(NamedTuple):
    """Per-step outputs (length ``n_steps + 1``, index 0 = start of shearing).

    e1, eps_v, eps_s: strains (-); p, q, u: effective mean stress, deviator stress and
    excess pore pressure (kPa; u = 0 for drained tests); e: void ratio; w_p: plastic
    work (kPa, including the isotropic stage); status: 0 ok, 1 failed (state frozen).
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


def _path(theta: Params, p0, e_init, axial_strain, drained, n_steps: int, scheme: str):
    if scheme not in SCHEMES:
        raise ValueError(f"scheme must be one of {SCHEMES}, got {scheme!r}")
    p0 = jnp.asarray(p0, dtype=jnp.float64)
    drained = jnp.asarray(drained, dtype=bool)
    e_s0 = shearing_void_ratio(p0, e_init, theta.N, theta.lam, jnp)
    w_p0 = isotropic_plastic_work(p0, e_init, theta.N, theta.lam, jnp)
    h = axial_strain / n_steps
    rates = triaxial_rates_compliance if scheme == "thesis" else triaxial_rates

    def f(y):
        return jnp.stack(rates(y[0], y[1], y[4], y[5], theta, e_s0, drained, jnp))

    def det(y):
        return drainage_determinant(y[0], y[1], y[4], y[5], theta, drained, jnp)

    def step(carry, _):
        y, status = carry
        if scheme == "stiffness":
            y_new = y + h * f(y + 0.5 * h * f(y))
        else:
            y_new = y + h * f(y)
        ok = ((status == 0) & jnp.all(jnp.isfinite(y_new)) & (y_new[0] > 0.0)
              & (jnp.sign(det(y_new)) == sign0))
        y_next = jnp.where(ok, y_new, y)
        status = jnp.where(ok, status, 1)
        return (y_next, status), y_next

    zero = jnp.zeros_like(p0)
    y0 = jnp.stack([p0, zero, zero, zero, e_s0, w_p0])
    sign0 = jnp.sign(det(y0))
    (_, status), ys = jax.lax.scan(step, (y0, jnp.int32(0)), None, length=n_steps)
    ys = jnp.concatenate([y0[None, :], ys], axis=0)
    p, q = ys[:, 0], ys[:, 1]
    u = jnp.where(drained, 0.0, p0 + q / 3.0 - p)
    e1 = h * jnp.arange(n_steps + 1, dtype=jnp.float64)
    return TriaxialPath(e1, p, q, ys[:, 2], ys[:, 3], ys[:, 4], ys[:, 5], u, status)


@functools.partial(jax.jit, static_argnames=("n_steps", "scheme"))
def simulate_triaxial(theta: Params, p0, e_init, axial_strain, drained=True,
                      n_steps: int = 2000, scheme: str = "stiffness") -> TriaxialPath:
    """One strain-controlled triaxial compression test (jit-compiled).

    theta: :class:`~bayesgran.constitutive.model.Params`; p0 confining pressure (kPa);
    e_init void ratio before isotropic compression; axial_strain final e1 (-);
    drained: True (dq = 3 dp) or False (undrained); n_steps constant d e1 steps;
    scheme: one of :data:`SCHEMES`.
    """
    return _path(theta, p0, e_init, axial_strain, drained, n_steps, scheme)


@functools.partial(jax.jit, static_argnames=("n_steps", "scheme"))
def simulate_programme(theta: Params, p0, e_init, axial_strain, drained=True,
                       n_steps: int = 2000, scheme: str = "stiffness") -> TriaxialPath:
    """A programme of tests (``vmap`` over the leading axis of p0).

    e_init, axial_strain and drained broadcast to the shape of p0 (1-D), so drained
    and undrained tests can be mixed. Outputs have shape (n_tests, n_steps + 1) and
    status (n_tests,).
    """
    p0 = jnp.atleast_1d(jnp.asarray(p0, dtype=jnp.float64))
    shape = p0.shape
    e_init = jnp.broadcast_to(jnp.asarray(e_init, dtype=jnp.float64), shape)
    axial_strain = jnp.broadcast_to(jnp.asarray(axial_strain, dtype=jnp.float64), shape)
    drained = jnp.broadcast_to(jnp.asarray(drained, dtype=bool), shape)
    run = jax.vmap(lambda a, b, c, d: _path(theta, a, b, c, d, n_steps, scheme))
    return run(p0, e_init, axial_strain, drained)
