"""The sd of an AR(1) residual sampled through ``sigma / sqrt(ell)``.

An Ornstein-Uhlenbeck residual of sd sigma and correlation length ell, recorded densely
on a fixed strain range, fixes ``sigma^2 / ell`` (its increments have variance
``2 sigma^2 h / ell`` over a strain step h << ell) and fixes sigma and ell each only
through the record's length and the prior (Zhang 2004, J. Am. Stat. Assoc. 99, 250-261,
for the Matern family; the exponential kernel is its nu = 1/2 member). In the sampled
space (ln sigma, ln ell) the posterior is then a ridge along ``d ln sigma = d ln ell / 2``
(measured on Dobrany sand, 4 x 500 draws: r = +0.964 for q, +0.972 for eps_v, against
r = +0.13 between ln(sigma^2 / ell) and ln ell for eps_v).

So with ``"ar1"`` residuals the model samples ell and ``w = sigma / sqrt(ell)``
(``<sigma name>_per_root_ell``). Given ell, ``sigma = sqrt(ell) w`` is a change of
scale, and the prior families used for the sds are scale families, so w has the same
family with its scale divided by sqrt(ell):

    HalfNormal(s)       ->  w | ell ~ HalfNormal(s / sqrt(ell))
    LogNormal(mu, s)    ->  w | ell ~ LogNormal(mu - ln(ell) / 2, s)

The joint prior of (sigma, ell) is the one written in the scene, and so is the
posterior; ``sigma`` is a deterministic of the result. A prior of another family keeps
sigma sampled as it is.

Measured on ``models/dobrany_triaxial.toml`` (AR(1) with test effects, 2 x 150 draws,
same seed, one run each, side by side): r(ln w, ln ell) = -0.21 (q) and +0.32 (eps_v);
bulk ESS of e_cs_ref, M, n 78, 98, 101 -> 298, 211, 176, of tau_q 75 -> 118, of the sds
and ells 339-363 -> 252-286; 0 divergences both; 649 s -> 673 s.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from .priors import check_prior, make_prior

__all__ = ["RESCALED_FAMILIES", "per_root_ell_name", "residual_sd", "rescaled"]

RESCALED_FAMILIES = ("HalfNormal", "LogNormal")
"""Prior families of a residual sd that are sampled through sigma / sqrt(ell)."""


def per_root_ell_name(sigma_name: str) -> str:
    """Name of the sampled ``sigma / sqrt(ell)`` of the sd ``sigma_name``."""
    return f"{sigma_name}_per_root_ell"


def rescaled(dist: str, args: Mapping[str, float], ell, xp=np) -> dict:
    """The arguments of the prior of ``w = sigma / sqrt(ell)`` given ell (same family
    ``dist``, one of :data:`RESCALED_FAMILIES`), from those of sigma's prior (``xp``: the
    namespace of ``ell``)."""
    if dist == "HalfNormal":
        return {"sigma": args["sigma"] / xp.sqrt(ell)}
    return {"mu": args["mu"] - 0.5 * xp.log(ell), "sigma": args["sigma"]}


def residual_sd(name: str, prior: Mapping[str, float], ell, source=None):
    """Inside a PyMC model: the residual sd ``name`` with prior ``prior``; with a
    correlation length ``ell`` (a model variable, or None for independent residuals) and a
    prior of :data:`RESCALED_FAMILIES`, sampled as :func:`per_root_ell_name` (module
    docstring) and returned as the deterministic ``name``."""
    import pymc as pm
    import pytensor.tensor as pt

    if ell is None or prior.get("dist") not in RESCALED_FAMILIES:
        return make_prior(name, prior, None, source)
    dist, args = check_prior(name, prior, source)
    conditional = rescaled(dist, {k: np.float64(v) for k, v in args.items()}, ell, pt)
    w = getattr(pm, dist)(per_root_ell_name(name), **conditional)
    return pm.Deterministic(name, w * pt.sqrt(ell))
