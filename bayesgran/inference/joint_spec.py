"""The sieve block of a joint triaxial + PSD model (no JAX: scenes check it).

See :mod:`bayesgran.inference.joint` for the model.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

from ..psd.indices import lambda_from_d632, ultimate_d632
from .psd_spec import CalibrationSpec

__all__ = ["PSD_PRIORS", "PsdAfterTests"]

PSD_PRIORS = ("lambda_pi", "kappa_p", "concentration")
"""Parameters of the sieve block that take a prior in the scene's [priors]: lambda_p of
the initial grading, kappa_p of every curve, the Dirichlet-multinomial concentration."""


@dataclass(frozen=True)
class PsdAfterTests:
    """The sieve block of a joint scene (``[psd_after_tests]``).

    du : ultimate fractal dimension Du (-), sets lambda_pu (T8.12).
    dmax_mm : largest particle size (mm) of every curve; default their ``dmax_mm``
        metadata, else each curve's smallest sieve passing 100 %. All curves must share
        it (B_lambda compares lambdas of one dmax).
    resolution : mass unit of the Dirichlet-multinomial, fraction of the sample.
    priors : priors of :data:`PSD_PRIORS` overriding the defaults (lambda_pi: the Tong
        lambda_p prior; kappa_p, concentration: :mod:`bayesgran.inference.priors`).
    """

    du: float = 2.6
    dmax_mm: float | None = None
    resolution: float = 1e-3
    priors: Mapping[str, dict] = field(default_factory=dict)

    @property
    def lambda_pu(self) -> float:
        """lambda_p of the ultimate fractal PSD (-); the same for every dmax."""
        return float(lambda_from_d632(ultimate_d632(1.0, self.du), 1.0))

    def calibration_spec(self) -> CalibrationSpec:
        """The Tong / Dirichlet-multinomial spec of the sieve block (lambda_pi's prior
        as the Tong lambda_p prior, concentration shared)."""
        priors = {("lambda_p" if k == "lambda_pi" else k): v for k, v in self.priors.items()}
        return CalibrationSpec(model="tong", likelihood="dirichlet_multinomial",
                               priors=priors, shared=("concentration",),
                               dmax_mm=self.dmax_mm, resolution=self.resolution)
