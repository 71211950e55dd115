"""What a triaxial calibration infers and how it integrates (no JAX: scenes check it).

See :mod:`bayesgran.inference.triaxial` for the model, noise model and failures.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from collections.abc import Mapping

from ..constitutive import model as cm
from ..errors import SceneError
from .residuals import RESIDUAL_MODELS

__all__ = ["CORRELATION", "NOISE", "NOISE_PARAMETERS", "NUTS_SAMPLERS", "RESIDUAL_MODELS",
           "TEST_EFFECT", "TriaxialSpec"]

TRIAXIAL_METHODS = ("nuts", "laplace")
"""``[sampler] method`` choices of a triaxial scene: NUTS from the Laplace start
(default), or the Laplace approximation corrected by Pareto-smoothed importance
sampling, with NUTS where its Pareto k exceeds 0.7
(:func:`~bayesgran.inference.laplace.laplace_psis`)."""
NUTS_SAMPLERS = ("pymc", "numpyro")
"""``[triaxial] nuts_sampler`` choices: PyMC's NUTS (default; failures counted per draw)
or numpyro's, run through ``pm.sample(nuts_sampler="numpyro")``. blackjax is not
offered: PyMC 5.28 cannot drive blackjax >= 1.6 (PyMC issue #8367: it passes
``progress_bar`` on to the NUTS kernel, a TypeError), and blackjax < 1.6 cannot start
its adaptation from the Laplace covariance, without which this model's first draws run
at the maximum tree depth."""

NOISE = {"q": "sigma_q", "eps_v": "sigma_eps_v", "u": "sigma_u", "e": "sigma_e"}
"""Channel -> noise parameter (see the module docstring)."""

CORRELATION = {"q": "ell_q", "eps_v": "ell_eps_v", "u": "ell_u"}
"""Channel -> correlation length of the ``"ar1"`` residuals (fraction of axial strain)."""

TEST_EFFECT = {"q": "tau_q", "eps_v": "tau_eps_v", "u": "tau_u"}
"""Channel -> between-test sd of the log scale factor of the test effects (-); the
latent per-test values are ``z_<channel>`` (N(0, 1)) and ``beta_<channel>``, tau times
the centred z (:func:`bayesgran.inference.triaxial.centred_effects`)."""

NOISE_PARAMETERS = (*NOISE.values(), *CORRELATION.values(), *TEST_EFFECT.values())
"""Every scalar noise parameter a triaxial result may hold (sds, AR(1) correlation
lengths, between-test sds), in this order."""


@dataclass(frozen=True)
class TriaxialSpec:
    """What a triaxial calibration infers and how it integrates.

    free: names of the parameters with a prior (table 8.1 names, see
    :data:`bayesgran.constitutive.PARAM_NAMES`); fixed: values of all the others;
    priors: overrides of the default priors (free parameters and noise sd);
    rtol, atol, max_steps: the adaptive integrator's settings; residuals: the residual
    model of the curves, ``"iid"`` (independent) or ``"ar1"`` (Ornstein-Uhlenbeck in
    axial strain, :mod:`bayesgran.inference.residuals`); k0: the earth-pressure
    coefficient of the oedometer tests' loading branch, ``None`` for Jaky's
    ``1 - sin phi_cs`` from the model's M, or a fixed value in (0, 1]; test_effects:
    with True each test's model curve of each channel is scaled by its own factor
    ``exp(beta)``, ``beta ~ N(0, tau^2)`` (a between-test discrepancy, see
    :mod:`bayesgran.inference.triaxial`), under the residuals.
    """

    free: tuple[str, ...]
    fixed: Mapping[str, float] = field(default_factory=dict)
    priors: Mapping[str, dict] = field(default_factory=dict)
    rtol: float = 1e-6
    atol: float = 1e-9
    max_steps: int = 10000
    residuals: str = "iid"
    k0: float | None = None
    test_effects: bool = False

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
        if self.residuals not in RESIDUAL_MODELS:
            raise SceneError(f"residuals must be one of {list(RESIDUAL_MODELS)}, got "
                             f"{self.residuals!r}", source, "triaxial.residuals")
        if self.k0 is not None and not (isinstance(self.k0, (int, float))
                                        and math.isfinite(self.k0) and 0.0 < self.k0 <= 1.0):
            raise SceneError(f"k0 must be \"jaky\" (K0 = 1 - sin phi_cs from M) or a number in "
                             f"(0, 1] (normally consolidated loading branch), got {self.k0!r}",
                             source, "triaxial.k0")
        if not isinstance(self.test_effects, bool):
            raise SceneError(f"test_effects must be true or false, got {self.test_effects!r}",
                             source, "triaxial.test_effects")
        for name in self.priors:
            if name not in self.free and name not in self.noise_parameters:
                raise SceneError(f"a prior for '{name}', which is not free; free: "
                                 f"{list(self.free)}", source, f"priors.{name}")

    @property
    def noise_parameters(self) -> tuple[str, ...]:
        """Every noise sd and, with ``"ar1"`` residuals, correlation length (with test
        effects, between-test sd) a prior may name."""
        return tuple(n for n in NOISE_PARAMETERS
                     if (n not in CORRELATION.values() or self.residuals == "ar1")
                     and (n not in TEST_EFFECT.values() or self.test_effects))

    @property
    def k0_label(self) -> str:
        """``"jaky"`` or the fixed K0 as a string (the ``k0`` posterior attr)."""
        return "jaky" if self.k0 is None else repr(float(self.k0))

    @property
    def free_in_order(self) -> tuple[str, ...]:
        """The free parameters in table 8.1 order (the order of the Jacobian's columns)."""
        return tuple(n for n in cm.PARAM_NAMES if n in self.free)
