"""Report sections of a triaxial calibration (scene kind ``"triaxial"``), from the file.

Everything is read from the results InferenceData written by
:func:`bayesgran.inference.triaxial.calibrate_triaxial`: the stored posterior
predictive curves (``predictions``), the programme (``constant_data``), the prior
draws (``prior``) and the run's attrs. The compression lines are evaluated with the
NumPy functions of :mod:`bayesgran.constitutive.model`; nothing here imports JAX or
re-runs a simulation. Files written before a variable or attr existed (``e_shear``,
the oedometer block, ``identifiability``, ``cleaning``) are reported without it.
The file is read by :mod:`.triaxial_data` and the figures are drawn by
:mod:`.triaxial_figures`; this module builds the tables and the HTML around them.

Sections (:func:`triaxial_sections`, a list of ``(heading, html)``):

1. stress-strain curves and effective stress paths, observed points over the
   posterior predictive median, the 90 % band of the model curve and the 90 %
   predictive band (model + noise);
2. residuals per test and channel (observed minus the posterior median model curve
   at the recorded strains) with the noise band and their lag-1 autocorrelation;
3. e - ln p: isotropic and oedometer data with their bands (where present), the
   compression lines, and the model and measured end-of-test states;
4. parameter table: truth (when known), posterior mean, sd, 5 %/95 %, coverage of
   the truth, contraction, and what identifies each parameter, computed from the
   stored Fisher contraction per test group and the identifiability findings;
5. identifiability warnings with their remedies, and the data cleaning records;
6. run facts: sampler, draws, times, divergences, simulations, convergence,
   integrator, residual model and the run's attributes as readable text;
7. for a joint result (:mod:`bayesgran.inference.joint`), the PSD after each test:
   observed passing over the posterior band of the Tong curve whose lambda_p follows
   from the simulated B_lambda at the end of the test, and a table of B_lambda,end.
"""

from __future__ import annotations

import html
import math
import os

import numpy as np

from .._arviz import RHAT_MAX, az
from ..constitutive import model as cm
from ..inference.identifiability import (
    correlated_pairs,
    identifiability_report,
    posterior_contraction,
    uninformed_parameters,
)
from ._html import cell, num, readable, seconds, table
from .kinds import _png
from .triaxial_data import (
    NOISE_PARAMS,
    Programme,
    draws,
    json_attr,
    median_params,
    triaxial_params,
    truth,
)
from .triaxial_figures import (
    e_lnp_figure,
    lag1_autocorrelation,
    measured_end_states,
    paths_figure,
    psd_after_tests_figure,
    residuals,
    residuals_figure,
)

__all__ = [
    "NOISE_PARAMS",
    "lag1_autocorrelation",
    "measured_end_states",
    "parameter_summary",
    "psd_after_tests_figure",
    "psd_after_tests_section",
    "residuals",
    "run_facts",
    "triaxial_params",
    "triaxial_sections",
]

_UNITS = {"G0": "-", "mu": "-", "lam": "-", "M": "-", "N": "-", "e_cs_ref": "-",
          "a": "-", "b": "kPa", "m": "-", "d0": "-", "n": "-", "H0": "-",
          "sigma_q": "rel. to max |q|", "sigma_eps_v": "rel. to max |eps_v|",
          "sigma_u": "rel. to max |u|", "sigma_e": "e (abs.)",
          "ell_q": "axial strain", "ell_eps_v": "axial strain", "ell_u": "axial strain"}

_MEANING = {
    "G0": "elastic shear modulus constant (Richart)", "mu": "Poisson ratio",
    "lam": "slope of the compression lines (double-log)",
    "N": "void ratio of the LCL at p = 1 kPa", "M": "critical-state stress ratio q/p",
    "e_cs_ref": "critical void ratio of the RCL before breakage",
    "a": "drop of e_CS0 with breakage", "b": "plastic-work scale of breakage (kPa)",
    "m": "dilatancy: state dependence", "d0": "dilatancy constant",
    "n": "virtual peak stress ratio: state dependence", "H0": "plastic modulus constant",
    "sigma_q": "noise sd of q", "sigma_eps_v": "noise sd of eps_v",
    "sigma_u": "noise sd of u", "sigma_e": "noise sd of e (compression tests)",
    "ell_q": "residual correlation length, q",
    "ell_eps_v": "residual correlation length, eps_v",
    "ell_u": "residual correlation length, u",
}
"""What each quantity is (not what identifies it: that column is computed)."""

IDENTIFIED_MIN = 0.5
"""Fisher contraction of a test group from which it is named as identifying a parameter."""

INTEGRATOR_NOTE = (
    "Why this integrator is the default: adaptive Dormand-Prince 5(4) at rtol 1e-6: "
    "error ~1e-6 "
    "relative in q against a Radau reference at rtol 1e-10, about 1/10 of the "
    "right-hand-side evaluations of the fixed-step RK2 at the same accuracy "
    "(benchmarks/work_precision.py).")

CONTRACTION_NOTE = (
    "Contraction = 1 - var(posterior)/var(prior), from the stored prior draws, in the "
    "space the sampler works in (log of the positive parameters): 1 means "
    "the data alone fix the parameter (the posterior is much narrower than the prior), "
    "0 that the prior returned (the data carry no information about it); a negative "
    "value (a posterior wider than the prior) means an unconverged run or data in "
    "conflict with the prior.")

COVERAGE_NOTE = ("Coverage: whether the equal-tailed 90 % interval [5 %, 95 %] contains "
                 "the truth.")



# --- section 2: residuals ---------------------------------------------------------------

def residuals_section(prog: Programme, out_dir) -> str:
    """The residual figure and a table of the lag-1 autocorrelations."""
    rows = residuals(prog)
    if not rows:
        return "<p>No test has a successful predictive simulation: no residuals.</p>"
    img = _png(residuals_figure(prog, rows), out_dir, "triaxial_residuals")
    body = [[cell(html.escape(r["test"]), "name"), cell(html.escape(r["channel"])),
             cell(str(r["residual"].size)), cell(f"{r['lag1']:.2f}"),
             cell(num(100 * r["inside"]))] for r in rows]
    return img + (
        "<p>Residuals: observed minus the posterior median model curve (interpolated onto "
        "the recorded axial strains); grey: +-1.645 sd of the noise model (posterior median "
        "sd), which holds 90 % of the residuals when the noise model describes them. A "
        "lag-1 autocorrelation near 0 is what independent noise means; near 1, the points "
        "of a curve miss the model together (a systematic misfit that independent noise "
        "counts as many independent pieces of evidence, so its intervals are too "
        "narrow).</p>") + table(["test", "channel", "points", "lag-1 autocorrelation",
                                 "% inside +-1.645 sd"], body, "params")


# --- section 3: e - ln p ----------------------------------------------------------------

def _k0(idata, theta) -> tuple[float, str]:
    """K0 of the oedometer loading branch, and how it was set (``posterior.attrs["k0"]``:
    "jaky" or the fixed value)."""
    raw = str(idata.posterior.attrs.get("k0", "jaky")).strip()
    if raw.lower() == "jaky":
        k0 = float(cm.jaky_k0(theta.get("M", np.nan)))
        return k0, f"K0 = {k0:.3g} (Jaky, 1 - sin phi_cs at the median M)"
    return float(raw), f"K0 = {float(raw):g} (fixed)"


# --- sections 4 and 5: parameters, identifiability, cleaning ----------------------------

def parameter_summary(idata) -> list[dict]:
    """Per parameter (:func:`triaxial_params`): truth (None when unknown), mean, sd,
    q5, q95, ``covered`` (truth in [q5, q95], None without truth) and ``contraction``
    (1 - var_post/var_prior in the sampled space, by
    :func:`~bayesgran.inference.identifiability.posterior_contraction`; NaN without
    prior draws)."""
    known = truth(idata)
    names = triaxial_params(idata)
    contractions = posterior_contraction(idata, names)
    rows = []
    for name in names:
        x = draws(idata.posterior, name)
        q5, q95 = np.quantile(x, [0.05, 0.95])
        t = known.get(name)
        contraction = contractions.get(name, math.nan)
        rows.append({"name": name, "truth": t, "mean": float(np.mean(x)),
                     "sd": float(np.std(x, ddof=1)) if x.size > 1 else math.nan,
                     "q5": float(q5), "q95": float(q95),
                     "covered": None if t is None else bool(q5 <= t <= q95),
                     "contraction": contraction})
    return rows


def _identifiability(idata, prog: Programme) -> tuple[dict, bool]:
    """The run's identifiability record (``posterior.attrs["identifiability"]``), or,
    for a file without one, the same findings computed now from the file (posterior,
    prior and programme); and whether it was stored."""
    stored = json_attr(idata.posterior.attrs, "identifiability", None)
    if stored is not None:
        return stored, True
    free = json_attr(idata.posterior.attrs, "free", [])
    if "psd_after_tests" in str(idata.posterior.attrs.get("joint_blocks", "")):
        free = [n for n in free if n not in ("a", "b")]   # the PSDs after the tests see them
    fixed = json_attr(idata.posterior.attrs, "fixed", {})
    b_kPa = fixed.get("b")
    if b_kPa is None and "prior" in idata.groups() and "b" in idata.prior:
        b_kPa = float(np.median(draws(idata.prior, "b")))
    uninformed = uninformed_parameters(
        free, has_compression_data=prog.iso is not None or prog.oed is not None,
        p0_kPa=prog.p0, q_max_kPa=[np.max(np.abs(o[1])) for o in prog.obs],
        final_axial_strain=[o[0][-1] for o in prog.obs], b_kPa=b_kPa)
    return identifiability_report(idata, triaxial_params(idata), uninformed=uninformed), False


def _identified_by(ident: dict | None, findings: dict, name: str, tests) -> str:
    """The computed "identified by" text of a parameter: the test groups whose Fisher
    contraction of it is >= :data:`IDENTIFIED_MIN` (or the best one, with its value),
    and the identifiability findings on it."""
    parts = []
    if ident and name in ident["parameters"]:
        j = ident["parameters"].index(name)
        value = {g: row[j] for g, row in zip(ident["groups"], ident["contraction"])}
        singles = [t for t in tests if t in value]
        strong = [t for t in singles if value[t] >= IDENTIFIED_MIN]
        if strong and len(strong) == len(singles):
            v = [value[t] for t in singles]
            parts.append(f"each test alone ({min(v):.2f}-{max(v):.2f})")
        else:
            parts += [f"{t} {value[t]:.2f}" for t in strong]
        others = [g for g in value if g not in singles and not g.startswith("all")]
        parts += [f"{g} {value[g]:.2f}" for g in others if value[g] >= IDENTIFIED_MIN]
        if not parts:
            groups = [g for g in value if g.startswith("all ") and value[g] >= IDENTIFIED_MIN]
            parts += [f"only {g} together {value[g]:.2f}" for g in groups]
        if not parts:
            best = max(value, key=value.get)
            parts.append(f"no group of tests; best: {best} {value[best]:.2f}")
    parts += findings.get(name, [])
    return "; ".join(parts)


def _findings_by_parameter(report: dict) -> dict[str, list[str]]:
    """Parameter -> short texts of the findings of an identifiability report on it."""
    out: dict[str, list[str]] = {}
    pairs = set()
    for p1, p2, r in report.get("correlated_pairs", []):
        out.setdefault(p1, []).append(f"correlated with {p2} at r = {r:+.2f}")
        out.setdefault(p2, []).append(f"correlated with {p1} at r = {r:+.2f}")
        pairs.add(frozenset((p1, p2)))
    for name, c in report.get("weak_contraction", []):
        out.setdefault(name, []).append(f"barely contracted: {c:.2f}")
    for params, _, _ in report.get("uninformed", []):
        if frozenset(params) not in pairs:  # a correlated pair is named above
            for name in params:
                out.setdefault(name, []).append("no data block informs it")
    return out


def parameter_section(idata, prog: Programme) -> str:
    """The parameter table (truth columns only when the result has a truth)."""
    rows = parameter_summary(idata)
    has_truth = any(r["truth"] is not None for r in rows)
    ident = json_attr(idata.posterior.attrs, "identification", None)
    findings = _findings_by_parameter(_identifiability(idata, prog)[0])
    header = ["parameter", "units", *(["truth"] if has_truth else []), "mean", "sd", "5 %",
              "95 %", *(["90 % covers truth"] if has_truth else []), "contraction",
              "identified by (computed)", "meaning"]
    body = []
    for r in rows:
        cells = [cell(html.escape(r["name"]), "name"),
                 cell(html.escape(_UNITS.get(r["name"], "")))]
        if has_truth:
            cells.append(cell(num(r["truth"]) if r["truth"] is not None else "&mdash;"))
        cells += [cell(num(r[k])) for k in ("mean", "sd", "q5", "q95")]
        if has_truth:
            cov = {True: "yes", False: "<b>no</b>", None: "&mdash;"}[r["covered"]]
            cells.append(cell(cov, "covered" if r["covered"] else ""))
        cells.append(cell(num(r["contraction"])))
        by = _identified_by(ident, findings, r["name"], prog.names)
        cells.append(cell(html.escape(by) if by else "&mdash;", "text"))
        cells.append(cell(html.escape(_MEANING.get(r["name"], "")), "text"))
        body.append(cells)
    fixed = json_attr(idata.posterior.attrs, "fixed", {})
    parts = [table(header, body, "params"), f"<p>{html.escape(CONTRACTION_NOTE)}"
             + (f" {html.escape(COVERAGE_NOTE)}" if has_truth else "") + "</p>"]
    if has_truth:
        free_rows = [r for r in rows if r["covered"] is not None]
        parts.append(f"<p>The 90 % interval covers the truth for "
                     f"<b>{sum(r['covered'] for r in free_rows)} of {len(free_rows)}</b> "
                     "parameters with a known truth (about 90 % of them are expected to, "
                     "for a converged run).</p>")
    if fixed:
        parts.append("<p>Fixed (not calibrated): " + html.escape(", ".join(
            f"{k} = {v:g}" for k, v in fixed.items())) + ".</p>")
    pairs = correlated_pairs(idata, [r["name"] for r in rows], threshold=0.8)
    parts.append(
        "<p>&ldquo;Identified by&rdquo; is computed from this run: the test groups whose "
        f"linearised contraction of the parameter (next section) is at least "
        f"{IDENTIFIED_MIN:g}, or the best group with its value, and the identifiability "
        "findings on it (section &ldquo;Identifiability&rdquo;). Posterior correlations "
        "with |r| &ge; 0.8 in the sampled (log) space: "
        + (html.escape("; ".join(f"{a}-{b} {r:+.2f}" for a, b, r in pairs)) if pairs
           else "none") + ".</p>")
    return "\n".join(parts)


def identifiability_section(idata, prog: Programme) -> str:
    """The identifiability warnings with their remedies."""
    report, stored = _identifiability(idata, prog)
    origin = ("" if stored else " (computed when this report was built: the file holds no "
              "identifiability record of its run)")
    if not report["warnings"]:
        return ("<p>No finding" + origin + ": no pair of calibrated quantities with |r| "
                "&gt; 0.95 in the sampled space, every one contracted by at least 0.5 from "
                "its prior, and a data block informs every free parameter.</p>")
    items = "".join(f"<li>{html.escape(w)}</li>" for w in report["warnings"])
    return (f"<p>{len(report['warnings'])} finding(s){origin}. Pairs with |r| &gt; 0.95 in "
            "the sampled space (log of the positive parameters) are fixed by the data only "
            "together; a contraction below 0.5 means the data carry less information on "
            "the parameter than its prior; an uninformed parameter has no data block that "
            f"sees it.</p><ul>{items}</ul>")


def cleaning_section(idata) -> str:
    """The rows the readers dropped, merged or split off (``posterior.attrs["cleaning"]``)."""
    records = json_attr(idata.posterior.attrs, "cleaning", [])
    if not records:
        return "<p>No rows were dropped or merged: the data files were used as read.</p>"
    body = [[cell(html.escape(os.path.basename(str(r.get("path", "")))), "name"),
             cell(html.escape(str(r.get("line", "")))),
             *(cell(html.escape(readable(r.get(k, ""))), "text")
               for k in ("rule", "action", "detail"))] for r in records]
    return (f"<p>{len(records)} row(s) changed by the scene's cleaning policy (the files "
            "themselves are unedited; line numbers as an editor shows them).</p>"
            + table(["file", "line", "rule", "action", "detail"], body, "params"))


def identification_section(idata) -> str | None:
    """The per-test contraction table of ``posterior.attrs["identification"]``."""
    ident = json_attr(idata.posterior.attrs, "identification", None)
    if not ident:
        return None
    params = ident["parameters"]
    body = [[cell(html.escape(g), "name")]
            + [cell(f'<span style="background:rgba(33,113,181,{max(0.0, v):.2f});'
                    f'padding:0 4px">{v:.2f}</span>') for v in row]
            for g, row in zip(ident["groups"], ident["contraction"])]
    body.append([cell("sampled posterior (all)", "name")]
                + [cell(f"{v:.3f}") for v in ident["posterior_log_contraction"]])
    return (table(["tests", *params], body, "params")
            + "<p>Linearised contraction of each log parameter when only that group of "
              "tests is used: 1 - var/var_prior with the Fisher information of the group "
              f"at the {html.escape(ident.get('at', 'posterior mean'))} (simulator "
              "Jacobian, noise model) and a Gaussian prior with the prior's variance of "
              "the log parameter. 1: that group alone pins the parameter down; 0: it says "
              "nothing about it. The last row is the same quantity from the posterior "
              "draws, against which the linearised 'all' row (of a joint result: 'all + final "
              "PSDs') can be checked.</p>")


# --- section 6: run facts -----------------------------------------------------------------

def run_facts(idata) -> dict[str, object]:
    """Sampler, chains, draws, times, divergences, simulations, convergence, integrator."""
    post, stats = idata.posterior, idata.sample_stats
    attrs, sattrs = post.attrs, stats.attrs
    params = triaxial_params(idata)
    if "diverging" in stats:
        divergences = int(stats["diverging"].values.sum())
    else:
        divergences = int(attrs.get("divergences", 0))
    if "simulations_total" in sattrs:          # start, tuning and draws of every chain
        sims = int(sattrs["simulations_total"])
        fails = int(sattrs["simulation_failures_total"])
    elif "simulations" in stats:
        sims = int(stats["simulations"].values.sum())
        fails = int(stats["simulation_failures"].values.sum())
    else:
        sims = sattrs.get("simulations_in_this_process")
        fails = sattrs.get("simulation_failures_in_this_process")
    rhat = ess = math.nan
    if post.sizes["chain"] > 1 and params:
        rhat = float(max(float(az.rhat(post[params])[n]) for n in params))
    if params:
        ess = float(min(float(az.ess(post[params], method="bulk")[n]) for n in params))
    return {
        "sampler": sattrs.get("method") or (
            f"{sattrs.get('nuts_sampler', attrs.get('inference_library', '?'))} NUTS"),
        "pareto_k": sattrs.get("pareto_k"),
        "chains": int(post.sizes["chain"]), "draws": int(post.sizes["draw"]),
        "tune": sattrs.get("tuning_steps", attrs.get("tuning_steps")),
        "run_seconds": attrs.get("run_seconds"),
        "sampling_time": sattrs.get("sampling_time", attrs.get("sampling_time")),
        "divergences": divergences, "simulations": sims, "simulation_failures": fails,
        "map_evaluations": sattrs.get("map_evaluations"),
        "map_starts": sattrs.get("map_starts"),
        "map_logps": (None if sattrs.get("map_logps") is None
                      else [float(v) for v in np.atleast_1d(sattrs["map_logps"])]),
        "r_hat_max": rhat, "ess_bulk_min": ess,
        "scheme": attrs.get("scheme", "?"), "rtol": attrs.get("rtol"),
        "atol": attrs.get("atol"), "max_steps": attrs.get("max_steps"),
        "residuals": str(attrs.get("residuals", "iid")), "k0": attrs.get("k0"),
        "test_effects": bool(int(attrs.get("test_effects", 0))),
    }


def _fmt(v, kind: str = "g") -> str:
    if v is None:
        return "&mdash;"
    if isinstance(v, (int, np.integer)):
        return f"{int(v)}"
    return num(float(v), kind)


def _seconds(v) -> str:
    return "&mdash;" if v is None else seconds(v)


_RESIDUAL_MODELS = {"iid": "iid: independent Gaussian noise on every point",
                    "ar1": "ar1: first-order autoregressive residuals along the axial "
                           "strain of each test and channel"}

_TEST_EFFECTS = ("; with test effects: each test's model curve of each channel scaled by "
                 "exp(beta), beta ~ N(0, tau^2) per test (tau_q, tau_eps_v, tau_u)")

_SHOWN_ATTRS = {"free", "fixed", "truth", "identification", "identifiability", "cleaning",
                "scene_kind", "rtol", "atol", "max_steps", "scheme", "run_seconds",
                "sampling_time", "divergences", "tuning_steps", "residuals", "k0",
                "test_effects",
                "inference_library", "interrupted"}
"""Posterior attrs shown elsewhere in the report (the others are listed as run facts)."""


def _attr_rows(idata) -> list[tuple[str, str]]:
    """The run's other posterior attrs (``scene``, ``scene_file``, ``complete``, ...) as
    readable text; paths relative to the scene file's folder (:func:`display_path`)."""
    attrs = idata.posterior.attrs
    scene = str(attrs.get("prov_scene_file", attrs.get("scene_file", "")))
    base = os.path.dirname(scene) if os.path.isabs(scene) else None
    return [(html.escape(k.replace("_", " ")), html.escape(readable(v, k, base)))
            for k, v in attrs.items() if k not in _SHOWN_ATTRS and not k.startswith("prov_")]


def run_section(idata, prog: Programme) -> str:
    """The run facts table: plain values with units, no reprs."""
    f = run_facts(idata)
    rows = [
        ("sampler", html.escape(str(f["sampler"]))),
        ("chains &times; draws", f"{f['chains']} &times; {f['draws']}"
         + (f", after {_fmt(f['tune'])} tuning steps" if f["tune"] is not None else "")),
        ("wall time of the run", _seconds(f["run_seconds"])
         + (f"; sampling {_seconds(f['sampling_time'])}" if f["sampling_time"] is not None
            else "")),
        (("divergences", _fmt(f["divergences"])) if f["pareto_k"] is None else
         ("Pareto k of the importance weights (trusted up to 0.7)",
          _fmt(float(f["pareto_k"])))),
        ("simulations, failed", f"{_fmt(f['simulations'])}, {_fmt(f['simulation_failures'])}"),
        ("start: posterior mode by L-BFGS-B, Laplace covariance",
         f"{_fmt(f['map_evaluations'])} evaluations"
         + (f" from {_fmt(f['map_starts'])} starts" if f["map_starts"] is not None else "")
         + ("; log posterior of the refined optima: " + ", ".join(
             f"{v:.6g}" for v in sorted(f["map_logps"], reverse=True))
            if f["map_logps"] else "")),
        ("r_hat, largest", _fmt(f["r_hat_max"], "rhat")),
        ("ess_bulk, smallest", _fmt(f["ess_bulk_min"], "ess")),
        ("integrator", html.escape(str(f["scheme"])) + f", rtol {_fmt(f['rtol'])}, atol "
         f"{_fmt(f['atol'])}, at most {_fmt(f['max_steps'])} steps"),
        ("predictive draws, failed test simulations", f"{prog.n_draws}, {prog.failed}"),
        ("residual model", html.escape(_RESIDUAL_MODELS.get(f["residuals"], f["residuals"])
                                       + (_TEST_EFFECTS if f["test_effects"] else ""))),
    ]
    if prog.oed is not None:
        k0 = str(f["k0"] or "jaky")
        rows.append(("K0 of the oedometer loading branch", html.escape(
            "Jaky, 1 - sin phi_cs from M" if k0 == "jaky" else f"{readable(k0)}, fixed")))
    body = [[cell(k, "name"), cell(v)] for k, v in rows + _attr_rows(idata)]
    notes = [INTEGRATOR_NOTE]
    if math.isfinite(f["r_hat_max"]) and f["r_hat_max"] > RHAT_MAX:
        notes.insert(0, f"r_hat up to {f['r_hat_max']:.3g}: the chains disagree and the "
                     "intervals above are not to be trusted; run longer.")
    return table(["", "value"], body, "facts") + "".join(
        f"<p>{html.escape(n)}</p>" for n in notes)


# --- section 7: the PSD after each test (joint results) ------------------------------------

def psd_after_tests_section(idata, out_dir, prog: Programme) -> str:
    """The figure of :func:`psd_after_tests_figure` and a B_lambda,end table."""
    img = _png(psd_after_tests_figure(idata, prog), out_dir, "psd_after_tests")
    post, attrs = idata.posterior, idata.constant_data.attrs
    b_end = post["b_lambda_end"]
    body = []
    for test in prog.names:
        q5, q50, q95 = np.quantile(b_end.sel(test=test).values.reshape(-1),
                                   [0.05, 0.5, 0.95])
        body.append([cell(html.escape(test), "name"), cell(num(q50)),
                     cell(f"{num(q5)} &ndash; {num(q95)}")])
    lam_pi = draws(post, "lambda_pi")
    note = (f"<p>Dots: observed passing. Line: posterior median of the Tong curve; "
            f"shaded: its 90 % band; dashed: 90 % predictive band of a sieve analysis "
            f"(Dirichlet-multinomial). After a test, lambda_p = lambda_pi - B_lambda,end "
            f"(lambda_pi - lambda_pu) with B_lambda,end = W_p/(b pr + W_p) from the "
            f"simulated plastic work; lambda_pi = {num(float(np.median(lam_pi)))} "
            f"(posterior median), lambda_pu = {num(float(attrs['lambda_pu']))} "
            f"(ultimate fractal PSD, Du = {num(float(attrs['du']))}); kappa_p free per "
            "curve.</p>")
    return img + note + table(["test", "B_lambda,end median", "90 % interval"], body,
                              "params")


# --- all sections -------------------------------------------------------------------------

def triaxial_sections(idata, out_dir) -> list[tuple[str, str]]:
    """The report sections of a triaxial result, as ``(heading, html)``; figures are
    also written to ``out_dir/figures``."""
    prog = Programme(idata)
    theta = median_params(idata)
    n = prog.n_draws
    fig = paths_figure(prog, theta.get("M", math.nan))
    paths = _png(fig, out_dir, "triaxial_paths") + (
        f"<p>Dots: observed points. Line: posterior predictive median; shaded: 90 % band "
        f"of the model curve; dashed: 90 % predictive band (model + noise); from {n} "
        "stored posterior draws. Right: effective stress paths (model median; dots: "
        "observed p' = p0 + q/3 - u) with the critical state line of the median M. "
        "Strains in percent; colour: p0.</p>")
    fig, caption = e_lnp_figure(prog, theta, _k0(idata, theta) if prog.oed is not None
                                else (math.nan, ""))
    elnp = _png(fig, out_dir, "triaxial_e_lnp") + f"<p>{html.escape(caption)}</p>"

    ident = identification_section(idata)
    has_truth = bool(truth(idata))
    return [("Triaxial tests: observed curves and posterior predictive bands", paths),
            ("Residuals: observed minus the posterior median model",
             residuals_section(prog, out_dir)),
            ("e - ln p: compression lines and end-of-test states", elnp),
            ("Parameters: truth, intervals and contraction" if has_truth
             else "Parameters: intervals and contraction", parameter_section(idata, prog)),
            *([("Which tests identify which parameter", ident)] if ident else []),
            ("Identifiability", identifiability_section(idata, prog)),
            ("Data cleaning", cleaning_section(idata)),
            *([("PSD after each test: observed and posterior predictive",
                psd_after_tests_section(idata, out_dir, prog))]
              if "passing_model" in idata.predictions else []),
            ("Run facts", run_section(idata, prog))]
