"""Residual models of the constitutive likelihood: independent or AR(1) in axial strain.

Array code only (an array namespace ``xp``: ``numpy``, ``jax.numpy`` or
:func:`bayesgran._math.pytensor_namespace`), shared by the PyMC model, the held-out
densities and the recovery simulator of :mod:`bayesgran.inference.triaxial`.

``"ar1"``: per test and channel the residual ``r = y_obs - y_model`` is a stationary
Gaussian Ornstein-Uhlenbeck process in the axial strain e1, sd ``s`` and correlation
length ``ell``: ``corr(r_i, r_j) = exp(-|e1_i - e1_j| / ell)``. It is Markov, so the
joint density of a test's points factorises exactly into

    r_1 ~ N(0, s_1^2),   r_i | r_(i-1) ~ N(phi_i r_(i-1), s_i^2 (1 - phi_i^2)),
    phi_i = exp(-(e1_i - e1_(i-1)) / ell)

(``s`` is constant within a test and channel). ``1 - phi^2`` is formed as
``-expm1(-2 d/ell)``. Equal strains (``d = 0``, ``phi = 1``) make the density
degenerate and are refused before (``programme``). ``ell -> 0`` gives the independent
density (``"iid"``).
"""

from __future__ import annotations

import numpy as np

__all__ = ["RESIDUAL_MODELS", "ar1_conditional", "ar1_log_terms", "normal_log_density",
           "ou_path", "previous_points"]

RESIDUAL_MODELS = ("iid", "ar1")
"""``[triaxial] residuals`` choices."""

_LOG_2PI = float(np.log(2.0 * np.pi))


def previous_points(first: np.ndarray) -> np.ndarray:
    """Index of each flattened point's predecessor in its test (itself for a first point)."""
    idx = np.arange(first.size)
    return np.where(first, idx, idx - 1)


def ar1_conditional(r_prev, d_e1, first, ell, xp=np):
    """``(phi r_prev, sqrt(1 - phi^2))`` of the AR(1) conditional of every point.

    r_prev: the residual at the previous point of the test; d_e1: the strain step to
    it (> 0; ignored at first points, where ``phi = 0``); first: bool; ell: the
    correlation length (fraction of axial strain). The conditional of a point is
    ``N(y_model + phi r_prev, (s sqrt(1 - phi^2))^2)``.
    """
    d_safe = xp.where(first, 1.0, d_e1)
    phi = xp.where(first, 0.0, xp.exp(-d_safe / ell))
    one_minus = xp.where(first, 1.0, -xp.expm1(-2.0 * d_safe / ell))
    return phi * r_prev, xp.sqrt(one_minus)


def normal_log_density(x, sd, xp=np):
    """``log N(x; 0, sd^2)`` elementwise."""
    z = x / sd
    return -0.5 * _LOG_2PI - xp.log(sd) - 0.5 * z * z


def ar1_log_terms(r, d_e1, first, ell, sd, xp=np):
    """Pointwise AR(1) log-likelihood terms of flattened residuals ``r`` (last axis, test
    order; leading axes e.g. draws, with ``ell`` and ``sd`` broadcasting against ``r``).

    ``sd`` per point, constant within a test (see the module docstring); summed over a
    test they are its exact joint log density. ``ell=None``: the independent terms.
    """
    if ell is None:
        return normal_log_density(r, sd, xp)
    prev = previous_points(np.asarray(first))
    shift, factor = ar1_conditional(r[..., prev], d_e1, first, ell, xp)
    return normal_log_density(r - shift, sd * factor, xp)


def ou_path(e1, ell, sd, rng) -> np.ndarray:
    """Draws of the stationary OU process at the sorted strains ``e1`` (last axis).

    ``ell`` and ``sd``: one value per path (broadcast against ``e1[..., 0]``);
    ``ell=None`` gives independent noise. Marginally ``N(0, sd^2)`` at every point,
    with the covariance of the module docstring (NumPy).
    """
    e1 = np.asarray(e1, dtype=float)
    sd = np.asarray(sd, dtype=float)[..., None]
    lead = [e1.shape, sd.shape] + ([] if ell is None else [np.shape(ell) + (1,)])
    shape = np.broadcast_shapes(*lead)
    z = rng.standard_normal(shape)
    if ell is None:
        return z * sd
    d = np.diff(np.broadcast_to(e1, shape), axis=-1)
    ell = np.asarray(ell, dtype=float)[..., None]
    phi = np.exp(-d / ell)
    factor = np.sqrt(-np.expm1(-2.0 * d / ell))
    out = np.empty(shape)
    out[..., 0] = z[..., 0]
    for i in range(1, shape[-1]):
        out[..., i] = phi[..., i - 1] * out[..., i - 1] + factor[..., i - 1] * z[..., i]
    return out * sd
