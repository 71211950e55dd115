"""Tight-tolerance reference for triaxial paths: the same equations (NumPy) with SciPy.

The stiffness-form rates :func:`~bayesgran.constitutive.model.triaxial_rates` are
integrated with ``scipy.integrate.solve_ivp`` (implicit Radau by default,
``rtol = 1e-10``) with the axial strain e1 as the independent variable, and the
isotropic-stage plastic work is taken with adaptive ``scipy.integrate.quad`` in e (an
independent check of the Gauss-Legendre rule used by the JAX paths). Liquefaction
(:data:`~bayesgran.constitutive.model.LIQUEFIED_P_RATIO`) is a terminal event of the
solver (``p = LIQUEFIED_P_RATIO * p0``, located by SciPy's root finding on the dense
output); the outputs after it hold the event state, as in
:mod:`bayesgran.constitutive.adaptive`. A path the solver cannot finish (SciPy's
``ValueError`` on a non-finite state, a failed step) is reported with ``success =
False`` and NaN outputs beyond the last solved point, not raised. No JAX import.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from scipy import integrate

from .model import (
    LIQUEFIED_P_RATIO,
    PR,
    Params,
    icl_pressure,
    shearing_void_ratio,
    triaxial_rates,
)

__all__ = ["ReferencePath", "isotropic_plastic_work_quad", "reference_triaxial"]


class ReferencePath(NamedTuple):
    """Reference outputs at the requested e1 values (arrays), plus the solver result."""

    e1: np.ndarray
    p: np.ndarray
    q: np.ndarray
    eps_v: np.ndarray
    eps_s: np.ndarray
    e: np.ndarray
    w_p: np.ndarray
    u: np.ndarray
    success: bool
    nfev: int
    liquefied: bool


def isotropic_plastic_work_quad(p0, e_init, N, lam) -> float:
    """``int_{e_s0}^{e_init} p(e) de/(1 + e)`` on the ICL by adaptive quadrature (kPa)."""
    p_icl = float(icl_pressure(e_init, N, lam))
    e_s0 = float(shearing_void_ratio(p0, e_init, N, lam))

    def integrand(e):
        return (PR * (N / e) ** (1.0 / lam) - p_icl) / (1.0 + e)

    value, _ = integrate.quad(integrand, e_s0, e_init, epsabs=0.0, epsrel=1e-13, limit=200)
    return value


def reference_triaxial(theta: Params, p0: float, e_init: float, axial_strain: float,
                       drained: bool = True, n_out: int = 201, e1_eval=None,
                       method: str = "Radau", rtol: float = 1e-10,
                       atol: float = 1e-12) -> ReferencePath:
    """Solve the triaxial path to ``axial_strain`` with ``solve_ivp``.

    Output at ``e1_eval`` (default: ``n_out`` equally spaced points from 0). The
    state vector is scaled by (p0, p0, 1, 1, 1, p0) so one ``atol`` fits all entries.
    """
    theta = Params(*(float(v) for v in theta))
    e_s0 = float(shearing_void_ratio(p0, e_init, theta.N, theta.lam))
    w_p0 = isotropic_plastic_work_quad(p0, e_init, theta.N, theta.lam)
    scale = np.array([p0, p0, 1.0, 1.0, 1.0, p0])

    def rhs(_, z):
        p, q, _ev, _es, e, w_p = z * scale
        return np.array(triaxial_rates(p, q, e, w_p, theta, e_s0, drained)) / scale

    if e1_eval is None:
        e1_eval = np.linspace(0.0, axial_strain, n_out)
    e1_eval = np.asarray(e1_eval, dtype=float)
    z0 = np.array([p0, 0.0, 0.0, 0.0, e_s0, w_p0]) / scale

    def liquefied(_, z):
        return z[0] - LIQUEFIED_P_RATIO
    liquefied.terminal, liquefied.direction = True, -1.0

    y = np.full((6, e1_eval.size), np.nan)
    try:
        sol = integrate.solve_ivp(rhs, (0.0, axial_strain), z0, method=method, rtol=rtol,
                                  atol=atol, t_eval=e1_eval, events=liquefied)
    except ValueError:  # a non-finite state inside the solver
        return ReferencePath(e1_eval, *y, np.full(e1_eval.size, np.nan), False, 0, False)
    y[:, :sol.t.size] = sol.y * scale[:, None]
    event = sol.status == 1
    if event:  # hold the state at the event for the later output points
        y[:, sol.t.size:] = sol.y_events[0][0][:, None] * scale[:, None]
    p, q = y[0], y[1]
    u = np.zeros_like(p) if drained else p0 + q / 3.0 - p
    return ReferencePath(e1_eval, p, q, y[2], y[3], y[4], y[5], u, bool(sol.success),
                         int(sol.nfev), bool(event))
