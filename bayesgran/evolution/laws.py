"""Evolution laws of the Tong PSD parameters with loading (theory.md 1.3 and 5).

Each law maps a load covariate ``s`` (stress, strain, input work, plastic work or a
breakage index) and a few law parameters to ``lambda_p`` or ``kappa_p``. Laws are
written once over an array namespace ``xp`` (NumPy or PyTensor), so the same lines
serve the PyMC model and the predictions.

=================  =========================================================  =========
law                formula                                                    thesis
=================  =========================================================  =========
exponential        p = a + b exp(-r s)          (a, b, r > 0)                 T3.11
linear_br          lambda_p = lambda_initial - alpha_lambda Br*               T6.4
power_br           kappa_p = a Br*^(-b) + c     (published: 3.96, 0.11, -3.61) T6.6
hyperbolic_work    lambda_p = lambda_initial - W / (W/(lambda_initial -       T6.8
                   lambda_ultimate) + W_VR)     (alpha_W = 1/(li - lu))
power_work         kappa_p = a (W/W_ref)^(-b) + 0.35                          T6.9
b_lambda_work      lambda_p = lambda_initial - (lambda_initial - lambda_ultimate)  T8.15
                   * W_p/(b pr + W_p)           (B_lambda = W_p/(b pr + W_p))
=================  =========================================================  =========

The thesis writes T3.11 as ``a + b exp(c s)``; all its fits have ``c < 0``, so the
law is parametrised with the decay rate ``r = -c > 0`` (which keeps the parameter
positive for every load). In T6.9 the amplitude and the reference work ``W_VR`` are
not separately identifiable from a series (only ``a W_VR^b`` is), so ``W_ref`` is a
fixed constant (kPa) given with the law and ``a``, ``b`` are calibrated.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, ClassVar

import numpy as np

from .._math import NUMPY

__all__ = ["Law", "LAWS", "get_law", "lambda_initial_uniform", "b_lambda_from_work",
           "lambda_after_breakage"]

KAPPA_ULTIMATE = 0.35
"""kappa_p of the ultimate (fractal) grading in T6.9, thesis ch. 6."""


def lambda_initial_uniform(rd):
    """lambda_p of a uniformly graded sample with RD = dmax/dmin > 1 (T6.5).

    ``lambda_initial = (0.632 RD + 0.368) / (0.368 (RD - 1))``: lambda = d63.2/(dmax - d63.2)
    (T3.7) for a grading linear in d between dmin and dmax. The thesis prints 0.632 and
    0.368; they are 1 - 1/e and 1/e here, which is what reproduces all five values of its
    table 6.5 to the printed digits (with the rounded 0.632, RD = 2 gives 4.43, not 4.44).
    """
    rd = np.asarray(rd, dtype=float)
    if np.any(~(rd > 1.0)):
        raise ValueError(f"RD = dmax/dmin must be > 1 for a grading with a size range, got {rd}")
    p = 1.0 - np.exp(-1.0)
    return (p * rd + (1.0 - p)) / ((1.0 - p) * (rd - 1.0))


def b_lambda_from_work(w_p, b, pr=1.0):
    """Relative PSD index B_lambda = W_p / (b pr + W_p) (T8.15); W_p, pr in kPa."""
    return w_p / (b * pr + w_p)


def lambda_after_breakage(lambda_pi, lambda_pu, b_lambda):
    """lambda_p of the current PSD, T8.11 solved for it: ``lambda_pi - B_lambda
    (lambda_pi - lambda_pu)`` (-). Plain arithmetic: NumPy, PyTensor and JAX arrays."""
    return lambda_pi - b_lambda * (lambda_pi - lambda_pu)


@dataclass(frozen=True)
class Law:
    """An evolution law: ``value(s, params, xp)``, its parameter names and covariate."""

    name: str
    target: str                 # "lambda_p", "kappa_p" or "any"
    params: tuple[str, ...]
    covariate: str              # what s is: "load", "br_star", "work", "plastic_work"
    value: Callable
    positive_covariate: ClassVar[tuple[str, ...]] = ("work", "br_star")

    def __call__(self, s, params, xp=NUMPY):
        return self.value(s, params, xp)


def _exponential(s, p, xp):
    return p["a"] + p["b"] * xp.exp(-p["r"] * s)


def _linear_br(s, p, xp):
    return p["lambda_initial"] - p["alpha_lambda"] * s


def _power_br(s, p, xp):
    return p["a"] * xp.exp(-p["b"] * xp.log(s)) + p["c"]


def _hyperbolic_work(s, p, xp):
    li, lu = p["lambda_initial"], p["lambda_ultimate"]
    return li - s / (s / (li - lu) + p["w_vr"])


def _power_work(s, p, xp):
    return p["a"] * xp.exp(-p["b"] * (xp.log(s) - xp.log(p["w_ref"]))) + KAPPA_ULTIMATE


def _b_lambda_work(s, p, xp):
    return lambda_after_breakage(p["lambda_initial"], p["lambda_ultimate"],
                                 b_lambda_from_work(s, p["b"], p["pr"]))


LAWS: dict[str, Law] = {law.name: law for law in (
    Law("exponential", "any", ("a", "b", "r"), "load", _exponential),
    Law("linear_br", "lambda_p", ("lambda_initial", "alpha_lambda"), "br_star", _linear_br),
    Law("power_br", "kappa_p", ("a", "b", "c"), "br_star", _power_br),
    Law("hyperbolic_work", "lambda_p", ("lambda_initial", "lambda_ultimate", "w_vr"), "work",
        _hyperbolic_work),
    Law("power_work", "kappa_p", ("a", "b", "w_ref"), "work", _power_work),
    Law("b_lambda_work", "lambda_p", ("lambda_initial", "lambda_ultimate", "b", "pr"),
        "plastic_work", _b_lambda_work),
)}
"""The evolution laws by scene name."""


def get_law(name: str, target: str) -> Law:
    """The law ``name`` for PSD parameter ``target``; KeyError/ValueError if unsuitable."""
    if name not in LAWS:
        raise KeyError(f"unknown evolution law '{name}'; choose from {sorted(LAWS)}")
    law = LAWS[name]
    if law.target not in ("any", target):
        raise ValueError(f"law '{name}' gives {law.target}, not {target}")
    return law
