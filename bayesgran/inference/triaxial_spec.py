"""What a triaxial calibration infers and how it integrates (no JAX: scenes check it).

See :mod:`bayesgran.inference.triaxial` for the model, noise model and failures.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from collections.abc import Mapping

from ..constitutive import model as cm
from ..errors import SceneError

__all__ = ["NOISE", "NUTS_SAMPLERS", "TriaxialSpec"]

NUTS_SAMPLERS = ("pymc", "numpyro")
"""``[triaxial] nuts_sampler`` choices: PyMC's NUTS (default; failures counted per draw)
or numpyro's, run through ``pm.sample(nuts_sampler="numpyro")``. blackjax is not
offered: PyMC 5.28 cannot drive blackjax >= 1.6 (PyMC issue #8367: it passes
``progress_bar`` on to the NUTS kernel, a TypeError), and blackjax < 1.6 cannot start
its adaptation from the Laplace covariance, without which this model's first draws run
at the maximum tree depth."""

NOISE = {"q": "sigma_q", "eps_v": "sigma_eps_v", "u": "sigma_u", "e": "sigma_e"}
"""Channel -> noise parameter (see the module docstring)."""


@dataclass(frozen=True)
class TriaxialSpec:
    """What a triaxial calibration infers and how it integrates.

    free: names of the parameters with a prior (table 8.1 names, see
    :data:`bayesgran.constitutive.PARAM_NAMES`); fixed: values of all the others;
    priors: overrides of the default priors (free parameters and noise sd);
    rtol, atol, max_steps: the adaptive integrator's settings.
    """

    free: tuple[str, ...]
    fixed: Mapping[str, float] = field(default_factory=dict)
    priors: Mapping[str, dict] = field(default_factory=dict)
    rtol: float = 1e-6
    atol: float = 1e-9
    max_steps: int = 10000

    def check(self, source=None) -> None:
        """Every parameter free or fixed, not both; priors name known parameters."""
        names = set(cm.PARAM_NAMES)
        unknown = [n for n in (*self.free, *self.fixed) if n not in names]
        if unknown:
            raise SceneError(f"unknown parameters {unknown}; the model has "
                             f"{list(cm.PARAM_NAMES)}", source, "triaxial")
        both = sorted(set(self.free) & set(self.fixed))
        if both:
            raise SceneError(f"parameters {both} are both free and fixed", source,
                             "triaxial.fixed")
        missing = [n for n in cm.PARAM_NAMES if n not in self.free and n not in self.fixed]
        if missing:
            raise SceneError(f"parameters {missing} are neither free nor fixed: list them in "
                             "free or give their values in fixed", source, "triaxial")
        if not self.free:
            raise SceneError("no free parameter", source, "triaxial.free")
        for name in self.priors:
            if name not in self.free and name not in NOISE.values():
                raise SceneError(f"a prior for '{name}', which is not free; free: "
                                 f"{list(self.free)}", source, f"priors.{name}")

    @property
    def free_in_order(self) -> tuple[str, ...]:
        """The free parameters in table 8.1 order (the order of the Jacobian's columns)."""
        return tuple(n for n in cm.PARAM_NAMES if n in self.free)
