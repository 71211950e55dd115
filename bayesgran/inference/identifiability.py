"""Identifiability of a calibration: from the posterior, and before sampling from the data.

Three findings, each with a remedy (:func:`remedy`):

* **correlated pairs** (:func:`correlated_pairs`): posterior correlations in the
  space the sampler works in. Every constitutive parameter, noise sd and residual
  correlation length is positive, so a parameter whose posterior and prior draws are
  all > 0 is taken in log (PyMC samples LogNormal and HalfNormal parameters in log;
  for the bounded TruncatedNormal ones, mu, M and e_cs_ref, log is close to PyMC's
  log-odds away from the bounds), any other in its own units. ``|r| > 0.95`` means
  the data fix a combination of the two (ln G0 + ln H0 on triaxial curves: the
  plastic modulus is ``H0 G``), not each.
* **weak contraction** (:func:`weak_contraction`): ``1 - var_post/var_prior`` in the
  same space, from the result's ``prior`` group, below
  :data:`CONTRACTION_THRESHOLD` = 0.5. Why 0.5: for a Gaussian prior and likelihood
  ``var_post/var_prior = 1/(1 + I_data/I_prior)`` with I the precisions, so a
  contraction below 0.5 is exactly ``I_data < I_prior``: the data carry less
  information about the parameter than the prior, and its interval reports the
  prior more than the tests.
* **uninformed parameters** (:func:`uninformed_parameters`), at validate time with
  no sampling: free parameters that no data block informs (lambda and N without
  compression data, breakage a and b without a test that reaches breakage, see there).

:func:`identifiability_report` gathers them in the JSON-able dict stored as
``posterior.attrs["identifiability"]``; :func:`format_warnings` gives the lines for
stderr. NumPy only (no JAX, no PyMC): ``bayesgran validate`` runs it.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Mapping, Sequence
from typing import NamedTuple

import numpy as np

from .priors import CONSTITUTIVE_PRIORS

__all__ = ["BREAKAGE_REACH", "CONTRACTION_THRESHOLD", "CORRELATION_THRESHOLD", "Finding",
           "b_reference", "breakage_reach", "correlated_pairs", "format_warnings",
           "identifiability_report", "posterior_contraction", "remedy",
           "uninformed_parameters", "weak_contraction"]

CORRELATION_THRESHOLD = 0.95
"""|r| above which a pair of parameters is reported as identified only together."""

CONTRACTION_THRESHOLD = 0.5
"""Contraction below which a parameter is reported as barely informed (module doc)."""

BREAKAGE_REACH = 0.2
"""Upper bound of B_lambda below which no test reaches breakage (:func:`breakage_reach`):
there ``d ln B / d ln W = 1 - B >= 0.8``, so B is within 20 % of proportional to W/b and
the tests see a and b (nearly) only as a/b (see :func:`uninformed_parameters`)."""

CONSOLIDATION_STRAIN = 0.05
"""Default volumetric strain of the isotropic consolidation before shear (fraction)."""


class Finding(NamedTuple):
    """One identifiability finding: the parameters, why, and what to do about it."""

    params: tuple[str, ...]
    reason: str
    remedy: str


_COMPRESSION = ("add an isotropic or oedometer test, or, where there is one, one over a "
                "wider stress range (a compression curve over 1-2 log cycles fixes the "
                "line's position well and its slope less well)")
_REMEDIES = {
    frozenset({"G0", "H0"}): "fix G0 (e.g. from a bender-element or small-strain test) or "
                             "reparameterise as G0*H0",
    frozenset({"G0", "mu"}): "fix mu (Poisson ratio, e.g. from lateral strain or the "
                             "literature) or G0 from a small-strain test",
    frozenset({"lam", "N"}): "give N a LogNormal prior: N is then sampled through the LCL "
                             "void ratio at the data's pressures (e_lcl_ref), which removes "
                             "the trade-off of the intercept at 1 kPa with the slope",
    frozenset({"lam", "e_lcl_ref"}): _COMPRESSION,
    frozenset({"a", "b"}): "fix a and b or add the PSD after the tests (joint_triaxial_psd)",
}
_ONE = {"G0": "fix G0 (e.g. from a bender-element or small-strain test)",
        "H0": _REMEDIES[frozenset({"G0", "H0"})],
        "mu": _REMEDIES[frozenset({"G0", "mu"})]}
_INHERITED = {frozenset({"lam", "N", "e_lcl_ref"}): _COMPRESSION,
              frozenset({"a", "b"}): _REMEDIES[frozenset({"a", "b"})]}


def remedy(params: Iterable[str]) -> str:
    """The remedy text of a finding on ``params`` (one parameter or a pair).

    A pair or a parameter with a known cause gets its own remedy (G0 and H0: fix G0
    or reparameterise as G0*H0; lam and N: a LogNormal prior on N, which samples it
    through e_lcl_ref; lam and e_lcl_ref: a compression test over a wider range; a and
    b: fix them or add the PSD after the tests), any other finding with a compression
    or breakage parameter that of the compression data or of a and b, anything else
    the generic one.
    """
    params = frozenset(params)
    if params in _REMEDIES:
        return _REMEDIES[params]
    if {p for p in params if p.startswith("sigma_")} and {p for p in params
                                                          if p.startswith("ell_")}:
        return ("none needed for the model parameters: on a curve a few correlation "
                "lengths long the data fix sigma^2/ell of an Ornstein-Uhlenbeck residual "
                "(Ying 1991), not each, so the two trade off; more tests narrow both")
    for group, text in _INHERITED.items():
        if params & group:
            return text
    if len(params) > 1:
        return ("fix one of them at an independent measurement, or reparameterise by "
                "their product or ratio")
    (name,) = params
    if name.startswith("tau_"):
        return ("expected with few tests (k tests give k - 1 contrasts of the test "
                "effects): the predictive band of a new test carries it; more tests at "
                "other confining pressures or densities narrow it")
    if name.startswith("ell_"):
        return ("fix the correlation length (e.g. at a few recorded strain steps), or use "
                "residuals = \"iid\" where the residuals show no correlation")
    return _ONE.get(name, "fix it at an independent value, or add a test that loads it "
                    "(another p0, drainage or strain range)")


# --- from the posterior -----------------------------------------------------------------

def _scalar_draws(ds, name: str) -> np.ndarray | None:
    if ds is None or name not in ds or set(ds[name].dims) - {"chain", "draw"}:
        return None
    return np.asarray(ds[name].values, dtype=float).reshape(-1)


def _sampled_space(idata, names: Sequence[str]) -> dict[str, tuple]:
    """name -> (posterior draws, prior draws or None), 1-D arrays in the sampled space
    (module docstring); parameters without finite scalar posterior draws are left out."""
    prior = idata.prior if "prior" in idata.groups() else None
    out = {}
    for name in names:
        post = _scalar_draws(idata.posterior, name)
        if post is None or not np.all(np.isfinite(post)):
            continue
        pri = _scalar_draws(prior, name)
        if pri is not None and not np.all(np.isfinite(pri)):
            pri = None
        positive = np.all(post > 0) and (pri is None or np.all(pri > 0))
        out[name] = ((np.log(post), None if pri is None else np.log(pri)) if positive
                     else (post, pri))
    return out


def correlated_pairs(idata, names: Sequence[str],
                     threshold: float = CORRELATION_THRESHOLD) -> list[tuple[str, str, float]]:
    """Pairs of ``names`` whose posterior correlation in the sampled space exceeds
    ``threshold`` in absolute value.

    Parameters
    ----------
    idata : arviz.InferenceData
        With ``posterior`` (and ``prior``, which decides with the posterior whether a
        parameter is positive, so taken in log; see the module docstring).
    names : sequence of str
        The calibrated quantities; those without scalar draws are skipped.
    threshold : float
        |r| limit (-), default :data:`CORRELATION_THRESHOLD`.

    Returns
    -------
    list of (str, str, float)
        ``(p1, p2, r)`` in the order of ``names``, sorted by decreasing |r|.
    """
    draws = {n: post for n, (post, _) in _sampled_space(idata, names).items()
             if post.size > 2 and np.std(post) > 0}
    if len(draws) < 2:
        return []
    keys = list(draws)
    r = np.corrcoef(np.stack([draws[k] for k in keys]))
    pairs = [(keys[i], keys[j], float(r[i, j])) for i in range(len(keys))
             for j in range(i + 1, len(keys)) if abs(r[i, j]) > threshold]
    return sorted(pairs, key=lambda p: -abs(p[2]))


def posterior_contraction(idata, names: Sequence[str]) -> dict[str, float]:
    """``1 - var_post/var_prior`` (-) of each of ``names`` in the sampled space, from
    the ``prior`` group's draws; parameters without prior draws are left out.

    1: the data alone fix the parameter; 0: the prior returned; < 0: a posterior wider
    than the prior (an unconverged run, or data in conflict with the prior).
    """
    out = {}
    for name, (post, prior) in _sampled_space(idata, names).items():
        if prior is not None and prior.size > 1 and np.var(prior) > 0:
            out[name] = 1.0 - float(np.var(post)) / float(np.var(prior))
    return out


def weak_contraction(idata, names: Sequence[str],
                     threshold: float = CONTRACTION_THRESHOLD) -> list[tuple[str, float]]:
    """The parameters of ``names`` whose :func:`posterior_contraction` is below
    ``threshold`` (default 0.5: the data carry less information about them than the
    prior, see the module docstring), as ``(name, contraction)`` from the least
    contracted on."""
    weak = [(n, c) for n, c in posterior_contraction(idata, names).items() if c < threshold]
    return sorted(weak, key=lambda item: item[1])


# --- before sampling: which data block informs what -------------------------------------

def _default_b() -> float:
    return b_reference({}, {})


def b_reference(fixed: Mapping[str, float], priors: Mapping[str, Mapping]) -> float:
    """The b (kPa) a scene's breakage reach is judged with: its fixed value, else the
    median of its prior (``exp(mu)`` of a LogNormal; the scene's prior where it gives
    one, else the default :data:`~bayesgran.inference.priors.CONSTITUTIVE_PRIORS`).
    A scene prior of another family falls back to the default prior's median."""
    if "b" in fixed:
        return float(fixed["b"])
    prior = priors.get("b", CONSTITUTIVE_PRIORS["b"])
    if prior.get("dist") != "LogNormal":
        prior = CONSTITUTIVE_PRIORS["b"]
    return math.exp(float(prior["mu"]))


def breakage_reach(p0_kPa, q_max_kPa, final_axial_strain, *, b_kPa: float | None = None,
                   consolidation_strain: float = CONSOLIDATION_STRAIN) -> np.ndarray:
    """An upper estimate of B_lambda at the end of each test, from the data alone.

    The plastic work of a test is at most its work input: the isotropic consolidation,
    ``<= p0 eps_cons``, plus the shear, ``int sigma3 d eps_v + int q d e1 <=
    (p0 + q_max) e1_end`` (constant cell pressure, ``|eps_v| <= e1`` in triaxial
    compression; undrained tests have ``eps_v = 0``), less the stored elastic energy
    (strains of order q/3G < 1 %, neglected). So ``W <= p0 (e1_end + eps_cons) + q_max
    e1_end`` (kPa) and ``B_lambda = W/(b pr + W)`` (T8.15, pr = 1 kPa) is at most
    ``W/(b + W)``.

    Parameters
    ----------
    p0_kPa, q_max_kPa, final_axial_strain : array_like
        Per test: confining pressure (kPa), largest measured |q| (kPa) and last axial
        strain (fraction).
    b_kPa : float, optional
        The breakage work scale b (kPa) the reach is judged with: its fixed value, or
        the median of its prior; default the median of the default prior, 2000 kPa.
    consolidation_strain : float
        Volumetric strain of the consolidation before shear (fraction); the default
        5 % is more than sands and rockfill show below their crushing pressures; pass
        ``(e_init - e_shear)/(1 + e_init)`` when both are known.

    Returns
    -------
    numpy.ndarray
        The upper estimate of B_lambda,end per test (-).
    """
    b = _default_b() if b_kPa is None else float(b_kPa)
    p0, q_max, e1 = (np.asarray(v, dtype=float) for v in (p0_kPa, q_max_kPa,
                                                          final_axial_strain))
    work = p0 * (e1 + consolidation_strain) + np.abs(q_max) * e1
    return work / (b + work)


def uninformed_parameters(free: Iterable[str], *, has_compression_data: bool,
                          p0_kPa=(), q_max_kPa=(), final_axial_strain=(),
                          b_kPa: float | None = None,
                          consolidation_strain: float = CONSOLIDATION_STRAIN,
                          reach: float = BREAKAGE_REACH) -> list[Finding]:
    """Free parameters that no data block of the scene informs (validate time).

    Rules (only FREE parameters are considered):

    * ``lam`` and ``N`` without an isotropic or oedometer test. The shear tests see
      them only through the void ratio at the start of shear (from the ICL through
      e_init) and the RCL in the state parameter, over the tests' p0 range; with e
      given at the start of shear, N and lam trade off along that line.
    * breakage ``a`` and ``b`` when no test reaches breakage: the largest
      :func:`breakage_reach` of the programme is below ``reach`` (default 0.2).
      ``B_lambda = W/(b + W)`` has ``d ln B / d ln W = 1 - B``: below 0.2 it is within
      20 % of proportional to ``W/b`` over the whole programme, so the tests see
      ``e_CS0 = e_cs_ref exp(-a B_lambda)`` (nearly) through ``a/b`` only: a and b trade
      off, and the shift ``a B_lambda`` is small besides. The bound is generous (it is
      the work input, most of which is not plastic work), so a warning is safe.
      Examples: drained tests at p0 = 50 and 100 kPa, q_max = 3 p0, 15 % axial strain,
      b = 2000 kPa: ``W <= 65 kPa``, ``B_lambda <= 0.031`` (fires); Dobrany sand's three
      tests (p0 50-200 kPa, 22-25 % strain): at most 0.082 (fires); the Changhe rockfill
      programme (p0 400-4000 kPa, 25 %, b = 1055 kPa): 0.35-0.82 (does not).

    Parameters
    ----------
    free : iterable of str
        The scene's free parameters.
    has_compression_data : bool
        Whether the scene has an isotropic or oedometer test.
    p0_kPa, q_max_kPa, final_axial_strain : array_like
        The triaxial tests' confining pressures (kPa), largest |q| (kPa) and last
        axial strains (fraction), see :func:`breakage_reach`.
    b_kPa, consolidation_strain : float, optional
        As in :func:`breakage_reach`.
    reach : float
        B_lambda a test must be able to reach to inform a and b (-).

    Returns
    -------
    list of Finding
    """
    free = list(free)
    out = []
    compression = [n for n in ("lam", "N") if n in free]
    if compression and not has_compression_data:
        out.append(Finding(tuple(compression), (
            f"{' and '.join(compression)} free without an isotropic or oedometer test: the "
            "shear tests see them only through the void ratio at the start of shear and "
            "the RCL over their p0 range; with e given at the start of shear N and lam "
            "trade off"), _COMPRESSION))
    breakage = [n for n in ("a", "b") if n in free]
    if breakage:
        b = _default_b() if b_kPa is None else float(b_kPa)
        b_lam = breakage_reach(p0_kPa, q_max_kPa, final_axial_strain, b_kPa=b,
                               consolidation_strain=consolidation_strain)
        top = float(np.max(b_lam)) if b_lam.size else 0.0
        if top < reach:
            out.append(Finding(tuple(breakage), (
                f"{' and '.join(breakage)} free but no test reaches breakage: B_lambda at "
                f"the end of a test is at most {top:.3g} (< {reach:g}; plastic work at "
                "most p0 (e1_end + eps_cons) + q_max e1_end against b = "
                f"{b:g} kPa), so the tests "
                "see a/b only and a B_lambda cannot shift e_CS0 measurably"),
                remedy(breakage)))
    return out


# --- the report of a run ------------------------------------------------------------------

def _finding_json(f: Finding) -> list:
    return [list(f.params), f.reason, f.remedy]


def identifiability_report(idata, names: Sequence[str], *,
                           uninformed: Sequence[Finding] = (),
                           correlation_threshold: float = CORRELATION_THRESHOLD,
                           contraction_threshold: float = CONTRACTION_THRESHOLD) -> dict:
    """The identifiability findings of a run, JSON-able.

    Parameters
    ----------
    idata : arviz.InferenceData
        The result, with ``posterior`` and ``prior``.
    names : sequence of str
        The calibrated quantities (free parameters, noise sds, correlation lengths).
        A parameter sampled through another quantity (``posterior.attrs["sampled_as"]``,
        JSON: N as e_lcl_ref, :mod:`bayesgran.inference.lcl`; an AR(1) residual sd as
        ``<sd>_per_root_ell``, :mod:`bayesgran.inference.ou_scale`) enters the
        correlations as that quantity, the contraction as itself.
    uninformed : sequence of Finding
        The validate-time findings of :func:`uninformed_parameters`.
    correlation_threshold, contraction_threshold : float
        See :func:`correlated_pairs` and :func:`weak_contraction`.

    Returns
    -------
    dict
        ``correlated_pairs``: ``[[p1, p2, r], ...]``; ``weak_contraction``:
        ``[[param, contraction], ...]``; ``uninformed``: ``[[[params], reason,
        remedy], ...]``, the validate-time findings and the run-time ones with a
        structural cause (a correlated G0-H0 pair); ``warnings``: one text per finding,
        each with its remedy.
    """
    sampled = json.loads(idata.posterior.attrs.get("sampled_as") or "{}")
    pairs = correlated_pairs(idata, [sampled.get(n, n) for n in names], correlation_threshold)
    weak = weak_contraction(idata, names, contraction_threshold)
    structural = list(uninformed)
    pair_findings = []
    for p1, p2, r in pairs:
        finding = Finding((p1, p2), f"{p1} and {p2} correlate at r = {r:+.3f} in the sampled "
                          "space: the data fix a combination of them, not each",
                          remedy((p1, p2)))
        pair_findings.append(finding)
        if frozenset((p1, p2)) == frozenset({"G0", "H0"}):
            structural.append(finding._replace(reason=finding.reason + " (only G0*H0: the "
                                               "plastic modulus is H0 G)"))
    weak_findings = [Finding((n,), f"{n} barely contracted: contraction {c:.2f} (< "
                             f"{contraction_threshold:g}), the posterior keeps "
                             f"{100 * (1 - c):.0f} % of the prior variance", remedy((n,)))
                     for n, c in weak]
    warnings = [f"{f.reason}; remedy: {f.remedy}"
                for f in [*uninformed, *pair_findings, *weak_findings]]
    return {"correlated_pairs": [[a, b, r] for a, b, r in pairs],
            "weak_contraction": [[n, c] for n, c in weak],
            "uninformed": [_finding_json(f) for f in structural],
            "warnings": warnings}


def format_warnings(report: Mapping) -> list[str]:
    """The warnings of an :func:`identifiability_report` as lines for stderr."""
    return [f"bayesgran: warning: identifiability: {text}"
            for text in report.get("warnings", [])]
