"""N sampled through the LCL void ratio at a pressure inside the data.

The LCL (T8.3) is ``ln e = ln N - lam ln(p/pr)``: N is its void ratio at pr = 1 kPa,
two to four log cycles below the pressures a programme tests (50 kPa - 70 MPa). The
data fix the line's position where they are, ``ln e_ref = ln N - lam L`` with
``L = ln(p_ref/pr)``, and its slope; so in the sampled space (ln N, ln lam) the
posterior is a ridge along ``d ln N = L d lam`` (measured: r = +0.993 on the rockfill
programme at 400-4000 kPa, +0.986 on Dobrany sand at 8-1200 kPa), although both are
identified.

With lam free and a LogNormal(mu, sigma) prior on N, the model samples instead

    e_lcl_ref | lam ~ LogNormal(mu - lam L, sigma),   N = e_lcl_ref exp(lam L),

the same prior: ``ln N = ln e_lcl_ref + lam L`` is Normal(mu, sigma) whatever lam is,
and the map (ln N, lam) -> (ln e_lcl_ref, lam) has Jacobian 1. So the posterior of N and
lam is unchanged and ``N`` is a deterministic of the result. p_ref is
:func:`reference_pressure`, the geometric mean of the pressures the programme's tests
sit at. A prior of another family keeps N sampled as it is.

Measured on ``models/rockfill_triaxial.toml`` (4 x 600 draws, same seed, side by side
with N sampled directly): the same posterior (means and sds of the 9 parameters within
1 %), r(ln lam, ln e_lcl_ref) = 0.933 at p_ref = 680 kPa against r(ln lam, ln N) =
0.993, 0 divergences against 5, bulk ESS of lam and N 2057 and 1972 against 925 and
919, mean tree depth 3.07 against 3.65, sampling 1015 s against 1508 s.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from ..constitutive import model as cm

__all__ = ["LCL_REFERENCE", "lcl_intercept", "reference_pressure", "sampled_start",
           "uses_reference"]

LCL_REFERENCE = "e_lcl_ref"
"""Name of the sampled LCL void ratio at the reference pressure (-)."""


def reference_pressure(prog) -> float:
    """p_ref (kPa): the geometric mean of the triaxial tests' p0 and the isotropic
    (p) and oedometer (sigma_v) points of a programme, to 2 significant figures."""
    pressures = [prog.p0, prog.iso_p[prog.iso_mask], prog.oed_sigma_v[prog.oed_mask]]
    mean_log = float(np.mean(np.log(np.concatenate(pressures))))
    return float(f"{np.exp(mean_log):.2g}")


def uses_reference(free, priors: Mapping[str, Mapping]) -> bool:
    """Whether N is sampled through :data:`LCL_REFERENCE`: N and lam free, and N's
    prior LogNormal with ``mu`` and ``sigma``."""
    prior = priors["N"]
    return ("N" in free and "lam" in free and prior.get("dist") == "LogNormal"
            and set(prior) == {"dist", "mu", "sigma"})


def lcl_intercept(lam, prior: Mapping[str, float], p_ref: float):
    """Inside a PyMC model: ``e_lcl_ref`` (module docstring) and the deterministic
    ``N``, which is returned; ``lam`` the sampled compression index."""
    import pymc as pm
    import pytensor.tensor as pt

    shift = np.float64(np.log(p_ref / cm.PR))
    e_ref = pm.LogNormal(LCL_REFERENCE, mu=np.float64(prior["mu"]) - lam * shift,
                         sigma=np.float64(prior["sigma"]))
    return pm.Deterministic("N", e_ref * pt.exp(lam * shift))


def sampled_start(values: Mapping[str, float], p_ref: float | None) -> dict[str, float]:
    """Start values in the sampled space: ``N`` (with ``lam``) as ``e_lcl_ref`` at
    ``p_ref`` (kPa) where N is sampled through it (``p_ref`` not None)."""
    out = dict(values)
    if p_ref is not None and "N" in out and "lam" in out:
        out[LCL_REFERENCE] = float(cm.lcl_void_ratio(p_ref, out.pop("N"), out["lam"]))
    return out
