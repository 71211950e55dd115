"""Report sections of a triaxial calibration (scene kind ``"triaxial"``), from the file.

Everything is read from the results InferenceData written by
:func:`bayesgran.inference.triaxial.calibrate_triaxial`: the stored posterior
predictive curves (``predictions``), the programme (``constant_data``), the prior
draws (``prior``) and the run's attrs. The compression lines are evaluated with the
NumPy functions of :mod:`bayesgran.constitutive.model`; nothing here imports JAX or
re-runs a simulation.

Sections (:func:`triaxial_sections`, a list of ``(heading, html)``):

1. stress-strain curves and effective stress paths, observed points over the
   posterior predictive median, the 90 % band of the model curve and the 90 %
   predictive band (model + noise);
2. e - ln p: isotropic compression points with the ICL band, the LCL, the RCL before
   breakage and at the largest end-of-test B_lambda, and the end-of-test states;
3. parameter table: truth, posterior mean, sd, 5 %/95 %, coverage of the truth and
   the posterior/prior contraction; what in the programme identifies each parameter;
4. run facts: sampler, draws, time, divergences, simulations, convergence, integrator;
5. for a joint result (:mod:`bayesgran.inference.joint`), the PSD after each test:
   observed passing over the posterior band of the Tong curve whose lambda_p follows
   from the simulated B_lambda at the end of the test, and a table of B_lambda,end.
"""

from __future__ import annotations

import html
import json
import math

import numpy as np
from matplotlib import colormaps
from matplotlib.colors import LogNorm, Normalize
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch

from .._arviz import RHAT_MAX, az
from ..constitutive import model as cm
from ._html import cell, num, table
from .kinds import _png

__all__ = [
    "NOISE_PARAMS",
    "parameter_summary",
    "psd_after_tests_figure",
    "psd_after_tests_section",
    "run_facts",
    "triaxial_params",
    "triaxial_sections",
]

NOISE_PARAMS = ("sigma_q", "sigma_eps_v", "sigma_u", "sigma_e")
"""Noise sds of the triaxial likelihood, in this order."""

_NOISE_TRUTH = {"sigma_q": "sd_rel_q", "sigma_eps_v": "sd_rel_eps_v",
                "sigma_u": "sd_rel_u", "sigma_e": "sd_e"}
"""Noise parameter -> its key in the truth of ``data/make_triaxial.py``."""

_UNITS = {"G0": "-", "mu": "-", "lam": "-", "M": "-", "N": "-", "e_cs_ref": "-",
          "a": "-", "b": "kPa", "m": "-", "d0": "-", "n": "-", "H0": "-",
          "sigma_q": "rel. to max |q|", "sigma_eps_v": "rel. to max |eps_v|",
          "sigma_u": "rel. to max |u|", "sigma_e": "e (abs.)"}

_IDENTIFIED_BY = {
    "G0": "initial slope of every q-e1 curve (with mu)",
    "mu": "initial eps_v slope (drained) and initial u (undrained) against G0",
    "lam": "slope of the isotropic compression test; spread of the end states in e-ln p",
    "N": "position of the isotropic compression test (with e_init); of the RCL",
    "M": "end-of-test q/p of every test (critical state)",
    "e_cs_ref": "end-of-test eps_v (drained) and p', u (undrained): where the "
                "critical state lies",
    "a": "shift of the critical state between low and high p0 (with b, e_cs_ref)",
    "b": "shift of the critical state between low and high p0 (with a, e_cs_ref)",
    "m": "dilatancy: shape of the eps_v (drained) and u (undrained) curves",
    "d0": "dilatancy: size of the eps_v (drained) and u (undrained) changes",
    "n": "peak q of the drained tests; turn of the undrained stress paths",
    "H0": "hardening: curvature of q-e1 before the peak",
    "sigma_q": "scatter of q about the model curves",
    "sigma_eps_v": "scatter of eps_v about the drained model curves",
    "sigma_u": "scatter of u about the undrained model curves",
    "sigma_e": "scatter of e about the ICL",
}

INTEGRATOR_NOTE = (
    "Why this integrator is the default: adaptive Dormand-Prince 5(4) at rtol 1e-6: "
    "error ~1e-6 "
    "relative in q against a Radau reference at rtol 1e-10, about 1/10 of the "
    "right-hand-side evaluations of the fixed-step RK2 at the same accuracy "
    "(benchmarks/work_precision.py).")

CONTRACTION_NOTE = (
    "Contraction = 1 - var(posterior)/var(prior), from the stored prior draws: 1 means "
    "the data alone fix the parameter (the posterior is much narrower than the prior), "
    "0 that the prior returned (the data carry no information about it); a negative "
    "value (a posterior wider than the prior) means an unconverged run or data in "
    "conflict with the prior. "
    "Coverage: whether the equal-tailed 90 % interval [5 %, 95 %] contains the truth.")

_DATA_MS = 3.5

_STYLE = ("<style>img{max-width:100%}"
          "table.params,table.facts{border-collapse:collapse;margin:0.5em 0}"
          "table.params td,table.params th,table.facts td,table.facts th"
          "{border:1px solid #ccc;padding:3px 6px}"
          "table.params td{text-align:right}"
          "table.params td.name,table.params td.text{text-align:left}</style>")


# --- reading the results -------------------------------------------------------------

def _json_attr(attrs, key: str, default):
    text = attrs.get(key, "")
    if isinstance(text, bytes):
        text = text.decode()
    if text is None or (isinstance(text, str) and not text.strip()):
        return default
    return json.loads(text) if isinstance(text, str) else text


def triaxial_params(idata) -> list[str]:
    """The free parameters (``posterior.attrs["free"]``) and the noise sds present."""
    free = _json_attr(idata.posterior.attrs, "free", [])
    if not free:
        free = [n for n in cm.PARAM_NAMES if n in idata.posterior]
    return [n for n in free if n in idata.posterior] + [n for n in NOISE_PARAMS
                                                        if n in idata.posterior]


def _truth(idata) -> dict[str, float]:
    raw = _json_attr(idata.posterior.attrs, "truth", {})
    truth = {k: float(v) for k, v in raw.items() if k in cm.PARAM_NAMES}
    truth.update({s: float(raw[t]) for s, t in _NOISE_TRUTH.items() if t in raw})
    return truth


def _draws(ds, name: str) -> np.ndarray:
    """All draws of ``name`` (chains stacked) as a 1-D array."""
    return np.asarray(ds[name].values, dtype=float).reshape(-1)


def _median_params(idata) -> dict[str, float]:
    """Posterior median of the free parameters, fixed values of the others."""
    fixed = _json_attr(idata.posterior.attrs, "fixed", {})
    out = {k: float(v) for k, v in fixed.items()}
    for name in cm.PARAM_NAMES:
        if name in idata.posterior:
            out[name] = float(np.median(_draws(idata.posterior, name)))
    return out


def _no_chain(da) -> np.ndarray:
    """A predictions variable without its sample dims (older files kept a chain dim)."""
    for dim in ("chain", "draw"):
        if dim in da.dims:
            da = da.isel({dim: 0})
    return np.asarray(da.values, dtype=float)


def _samples(da) -> np.ndarray:
    """A predictions variable with chain and draw stacked into the first axis."""
    dims = [d for d in ("chain", "draw") if d in da.dims]
    da = da.transpose(*dims, ...)
    return np.asarray(da.values, dtype=float).reshape(-1, *da.shape[len(dims):])


def _quantiles(a: np.ndarray, ok: np.ndarray) -> np.ndarray:
    """5 %, 50 %, 95 % over the draws (axis 0) of ``a`` (S, T, K) using the draws with
    ``ok`` (S, T); NaN for a test without a successful draw. Shape (3, T, K)."""
    out = np.full((3, *a.shape[1:]), np.nan)
    for t in range(a.shape[1]):
        if ok[:, t].any():
            out[:, t] = np.quantile(a[ok[:, t], t], [0.05, 0.5, 0.95], axis=0)
    return out


class _Programme:
    """The programme and its stored predictions, as NumPy arrays (see the module)."""

    def __init__(self, idata):
        cd, pr = idata.constant_data, idata.predictions
        self.names = [str(t) for t in cd["test"].values]
        self.p0 = cd["p0"].values.astype(float)
        self.drained = cd["drained"].values.astype(bool)
        mask = cd["mask"].values.astype(bool)
        self.obs = [(cd["e1_obs"].values[i][mask[i]], cd["q_kPa"].values[i][mask[i]],
                     cd["second"].values[i][mask[i]]) for i in range(len(self.names))]
        self.e1 = _no_chain(pr["e1"])
        status = _samples(pr["status"]) if "status" in pr else None
        q = _samples(pr["q"])
        self.ok = (np.ones(q.shape[:2], bool) if status is None else status == 0)
        self.ok &= np.all(np.isfinite(q), axis=2)
        self.n_draws = q.shape[0]
        self.failed = int((~self.ok).sum())
        second = np.where(self.drained[None, :, None], _samples(pr["eps_v"]),
                          _samples(pr["u"]))
        self.q = _quantiles(q, self.ok)
        self.second = _quantiles(second, self.ok)
        self.q_rep = _quantiles(_samples(pr["q_rep"]), self.ok)
        self.second_rep = _quantiles(_samples(pr["second_rep"]), self.ok)
        self.p = _quantiles(_samples(pr["p"]), self.ok)
        self.end_p = self.p[1, :, -1]
        self.end_e = _quantiles(_samples(pr["e"]), self.ok)[1, :, -1]
        self.end_b = (_quantiles(_samples(pr["b_lambda"]), self.ok)[1, :, -1]
                      if "b_lambda" in pr else np.full(len(self.names), np.nan))
        self.iso = None
        if "e_iso" in pr and "iso_e" in cd:
            imask = cd["iso_mask"].values.astype(bool)
            self.iso = {
                "names": [str(t) for t in cd["iso_test"].values],
                "p": _no_chain(pr["p_iso"]),
                "band": np.quantile(_samples(pr["e_iso"]), [0.05, 0.5, 0.95], axis=0),
                "rep": np.quantile(_samples(pr["e_iso_rep"]), [0.05, 0.95], axis=0)
                if "e_iso_rep" in pr else None,
                "obs": [(cd["iso_p_kPa"].values[i][imask[i]], cd["iso_e"].values[i][imask[i]])
                        for i in range(imask.shape[0])]}

    def colors(self):
        lo, hi = self.p0.min(), self.p0.max()
        norm = LogNorm(lo, hi) if hi > lo else Normalize(lo - 1.0, hi + 1.0)
        cmap = colormaps["viridis"]
        return [cmap(0.85 * float(norm(p))) for p in self.p0]


def _stress_unit(values) -> tuple[float, str]:
    """kPa, or MPa when the stresses reach 20 MPa."""
    big = np.nanmax(np.abs(values)) if np.size(values) else 0.0
    return (1e-3, "MPa") if big > 2e4 else (1.0, "kPa")


# --- section 1: curves and stress paths ------------------------------------------------

def _curve(ax, x, band, rep, obs_x, obs_y, color, scale):
    lo, mid, hi = band * scale
    ax.fill_between(x, lo, hi, color=color, alpha=0.28, lw=0)
    ax.plot(x, mid, color=color, lw=1.5)
    for edge in rep * scale:
        ax.plot(x, edge, color=color, lw=0.8, ls="--", alpha=0.9)
    ax.plot(obs_x, obs_y * scale, "o", color=color, ms=_DATA_MS, mec="k", mew=0.4)


def paths_figure(prog: _Programme, M: float) -> Figure:
    """Rows: drained, undrained tests (those present); columns: q-e1, eps_v-e1 or u-e1,
    q-p (model median, observed p' = p0 + q/3 - u)."""
    groups = [(label, np.nonzero(prog.drained == flag)[0])
              for label, flag in (("drained", True), ("undrained", False))]
    groups = [(label, idx) for label, idx in groups if idx.size]
    colors = prog.colors()
    fq, uq = _stress_unit(np.concatenate([o[1] for o in prog.obs]))
    fig = Figure(figsize=(15, 4.4 * len(groups)), layout="constrained")
    axes = fig.subplots(len(groups), 3, squeeze=False)
    for row, (label, idx) in enumerate(groups):
        ax_q, ax_2, ax_p = axes[row]
        drained = label == "drained"
        fu, u2 = (100.0, "%") if drained else _stress_unit(
            np.concatenate([prog.obs[i][2] for i in idx]))
        pmax = 0.0
        for i in idx:
            c, x = colors[i], 100.0 * prog.e1[i]
            e1_o, q_o, s_o = prog.obs[i]
            _curve(ax_q, x, prog.q[:, i], prog.q_rep[[0, 2], i], 100 * e1_o, q_o, c, fq)
            _curve(ax_2, x, prog.second[:, i], prog.second_rep[[0, 2], i], 100 * e1_o,
                   s_o, c, fu)
            p_obs = prog.p0[i] + q_o / 3.0 - (0.0 if drained else s_o)
            ax_p.plot(prog.p[1, i] * fq, prog.q[1, i] * fq, color=c, lw=1.5,
                      label=f"{prog.names[i]}  (p0 = {prog.p0[i]:g} kPa)")
            ax_p.plot(p_obs * fq, q_o * fq, "o", color=c, ms=_DATA_MS, mec="k", mew=0.4)
            pmax = max(pmax, np.nanmax(prog.p[1, i]), np.nanmax(p_obs))
        if math.isfinite(M) and pmax > 0:
            pl = np.array([0.0, 1.05 * pmax])
            ax_p.plot(pl * fq, M * pl * fq, color="0.35", lw=1.0, ls=":",
                      label=f"CSL q = M p (M = {M:.3g})")
        ax_q.set_ylabel(f"deviator stress q ({uq})")
        ax_2.set_ylabel("volumetric strain eps_v (%, + = contraction)" if drained
                        else f"excess pore pressure u ({u2})")
        ax_p.set_xlabel(f"mean effective stress p' ({uq})")
        ax_p.set_ylabel(f"q ({uq})")
        for ax in (ax_q, ax_2):
            ax.set_xlabel("axial strain e1 (%)")
            ax.set_xlim(left=0)
        if not drained:
            ax_2.axhline(0.0, color="0.6", lw=0.6)
        ax_q.set_title(f"{label} tests: q - e1", fontsize=10)
        ax_2.set_title(f"{label} tests: " + ("eps_v - e1" if drained else "u - e1"),
                       fontsize=10)
        ax_p.set_title(f"{label} tests: effective stress path", fontsize=10)
        ax_p.set_xlim(left=0)
        ax_p.set_ylim(bottom=min(0.0, ax_p.get_ylim()[0]))
        for ax in axes[row]:
            ax.grid(True, alpha=0.3)
        ax_p.legend(loc="upper left", bbox_to_anchor=(1.02, 1.0), fontsize=8,
                    title="test (colour: p0)", title_fontsize=8, frameon=False)
    style = [Line2D([], [], color="0.3", marker="o", ls="", ms=_DATA_MS, label="observed"),
             Line2D([], [], color="0.3", lw=1.5, label="posterior predictive median"),
             Patch(color="0.3", alpha=0.28, lw=0, label="90 % band of the model curve"),
             Line2D([], [], color="0.3", lw=0.8, ls="--",
                    label="90 % predictive band (model + noise)")]
    fig.legend(handles=style, loc="outside lower center", ncol=4, fontsize=8,
               frameon=False)
    return fig


# --- section 2: e - ln p ----------------------------------------------------------------

def e_lnp_figure(prog: _Programme, theta: dict[str, float]) -> Figure:
    """Isotropic compression data with the ICL band, LCL, RCL at B = 0 and at the
    largest end-of-test B_lambda, and the end-of-test states (posterior medians)."""
    fig = Figure(figsize=(9, 5.5), layout="constrained")
    ax = fig.add_subplot()
    colors = prog.colors()
    ps, es = [prog.end_p[np.isfinite(prog.end_p)]], [prog.end_e[np.isfinite(prog.end_e)]]
    if prog.iso is not None:
        p = prog.iso["p"]
        for j, name in enumerate(prog.iso["names"]):
            lo, mid, hi = prog.iso["band"][:, j]
            ax.fill_between(p, lo, hi, color="#2c7fb8", alpha=0.3, lw=0,
                            label="ICL: 90 % band of the model" if j == 0 else None)
            ax.plot(p, mid, color="#08306b", lw=1.3,
                    label="ICL: posterior median" if j == 0 else None)
            if prog.iso["rep"] is not None:
                for k, edge in enumerate(prog.iso["rep"][:, j]):
                    ax.plot(p, edge, color="#2c7fb8", lw=0.8, ls="--",
                            label="ICL: 90 % predictive band" if j == k == 0 else None)
            po, eo = prog.iso["obs"][j]
            ax.plot(po, eo, "s", color="#d7301f", ms=4, mec="white", mew=0.4,
                    label="isotropic compression (observed)" if j == 0 else None)
            ps.append(po)
            es.append(eo)
    ps, es = np.concatenate(ps), np.concatenate(es)
    ps, es = ps[ps > 0], es[np.isfinite(es)]
    lo_p = ps.min() / 2 if ps.size else 10.0
    hi_p = ps.max() * 2 if ps.size else 1e4
    pg = np.geomspace(lo_p, hi_p, 200)
    N, lam = theta.get("N", np.nan), theta.get("lam", np.nan)
    e_cs_ref, a = theta.get("e_cs_ref", np.nan), theta.get("a", np.nan)
    b_max = np.nanmax(prog.end_b) if np.isfinite(prog.end_b).any() else np.nan
    with np.errstate(all="ignore"):
        ax.plot(pg, cm.lcl_void_ratio(pg, N, lam), color="k", lw=1.2,
                label=f"LCL e = N (p/pr)^-lam (N = {N:.3g}, lam = {lam:.3g})")
        ax.plot(pg, cm.rcl_void_ratio(pg, e_cs_ref, N, lam), color="#e6550d", lw=1.2,
                label=f"RCL at B_lambda = 0 (e_CS0 = e_cs_ref = {e_cs_ref:.3g})")
        if math.isfinite(b_max):
            e_cs0 = float(cm.critical_void_ratio(b_max, e_cs_ref, a))
            ax.plot(pg, cm.rcl_void_ratio(pg, e_cs0, N, lam), color="#e6550d", lw=1.2,
                    ls="--", label=f"RCL at B_lambda = {b_max:.3g} (largest at the end "
                                   f"of a test; e_CS0 = {e_cs0:.3g})")
    own = []
    for i, name in enumerate(prog.names):
        pe, ee, be = prog.end_p[i], prog.end_e[i], prog.end_b[i]
        if not (math.isfinite(pe) and math.isfinite(ee)):
            continue
        ax.plot(pe, ee, "o" if prog.drained[i] else "^", color=colors[i], ms=7, mec="k",
                mew=0.6, ls="", label=f"end of {name} (B_lambda = {be:.2g})")
        if math.isfinite(be):  # the RCL of the test's own B_lambda at its end p
            with np.errstate(all="ignore"):
                e_rcl = float(cm.rcl_void_ratio(pe, cm.critical_void_ratio(be, e_cs_ref, a),
                                                N, lam))
            if math.isfinite(e_rcl):
                ax.plot([pe, pe], [ee, e_rcl], color=colors[i], lw=0.8, alpha=0.8)
                ax.plot(pe, e_rcl, "x", color=colors[i], ms=6, mew=1.2)
                own.append(e_rcl)
    if own:
        ax.plot([], [], "x", color="0.3", ms=6, mew=1.2,
                label="RCL of the test's own B_lambda at its end p\n(gap: state parameter "
                      "Psi at the end of the test)")
        es = np.concatenate([es, own])
    ax.set_xscale("log")
    ax.set_xlim(lo_p, hi_p)
    if es.size:
        span = max(es.max() - es.min(), 0.02)
        ax.set_ylim(es.min() - 0.25 * span, es.max() + 0.25 * span)
    ax.set_xlabel("mean effective stress p (kPa, log scale)")
    ax.set_ylabel("void ratio e (-)")
    ax.grid(True, which="major", alpha=0.35)
    ax.grid(True, which="minor", alpha=0.12)
    ax.legend(loc="upper left", bbox_to_anchor=(1.02, 1.0), fontsize=8, frameon=False,
              title="end states: posterior median; o drained, ^ undrained",
              title_fontsize=8)
    return fig


# --- section 3: parameters ----------------------------------------------------------------

def parameter_summary(idata) -> list[dict]:
    """Per parameter (:func:`triaxial_params`): truth (None when unknown), mean, sd,
    q5, q95, ``covered`` (truth in [q5, q95], None without truth) and ``contraction``
    (1 - var_post/var_prior, NaN without prior draws)."""
    truth = _truth(idata)
    prior = idata.prior if "prior" in idata.groups() else None
    rows = []
    for name in triaxial_params(idata):
        x = _draws(idata.posterior, name)
        q5, q95 = np.quantile(x, [0.05, 0.95])
        t = truth.get(name)
        contraction = math.nan
        if prior is not None and name in prior:
            var_prior = float(np.var(_draws(prior, name)))
            if var_prior > 0:
                contraction = 1.0 - float(np.var(x)) / var_prior
        rows.append({"name": name, "truth": t, "mean": float(np.mean(x)),
                     "sd": float(np.std(x, ddof=1)) if x.size > 1 else math.nan,
                     "q5": float(q5), "q95": float(q95),
                     "covered": None if t is None else bool(q5 <= t <= q95),
                     "contraction": contraction})
    return rows


def _correlations(idata, names, threshold: float = 0.8) -> list[tuple[str, str, float]]:
    free = [n for n in names if n in cm.PARAM_NAMES]
    if len(free) < 2:
        return []
    x = np.stack([_draws(idata.posterior, n) for n in free])
    if x.shape[1] < 3 or np.any(np.std(x, axis=1) == 0):
        return []
    r = np.corrcoef(x)
    pairs = [(free[i], free[j], float(r[i, j])) for i in range(len(free))
             for j in range(i + 1, len(free)) if abs(r[i, j]) >= threshold]
    return sorted(pairs, key=lambda p: -abs(p[2]))


def parameter_section(idata) -> str:
    rows = parameter_summary(idata)
    has_truth = any(r["truth"] is not None for r in rows)
    header = ["parameter", "units", *(["truth"] if has_truth else []), "mean", "sd", "5 %",
              "95 %", *(["90 % covers truth"] if has_truth else []), "contraction",
              "identified by"]
    body = []
    for r in rows:
        cells = [cell(html.escape(r["name"]), "name"), cell(html.escape(_UNITS.get(r["name"], "")))]
        if has_truth:
            cells.append(cell(num(r["truth"]) if r["truth"] is not None else "&mdash;"))
        cells += [cell(num(r[k])) for k in ("mean", "sd", "q5", "q95")]
        if has_truth:
            cov = {True: "yes", False: "<b>no</b>", None: "&mdash;"}[r["covered"]]
            cells.append(cell(cov, "covered" if r["covered"] else ""))
        cells.append(cell(num(r["contraction"])))
        cells.append(cell(html.escape(_IDENTIFIED_BY.get(r["name"], "")), "text"))
        body.append(cells)
    fixed = _json_attr(idata.posterior.attrs, "fixed", {})
    parts = [table(header, body, "params"), f"<p>{html.escape(CONTRACTION_NOTE)}</p>"]
    if has_truth:
        free_rows = [r for r in rows if r["covered"] is not None]
        parts.append(f"<p>The 90 % interval covers the truth for "
                     f"<b>{sum(r['covered'] for r in free_rows)} of {len(free_rows)}</b> "
                     "parameters with a known truth (about 90 % of them are expected to, "
                     "for a converged run; the noise truths are relative to the true "
                     "curve's largest value, the model's sds to the observed one's).</p>")
    if fixed:
        parts.append("<p>Fixed (not calibrated): " + html.escape(", ".join(
            f"{k} = {v:g}" for k, v in fixed.items())) + ".</p>")
    pairs = _correlations(idata, [r["name"] for r in rows])
    shown = pairs[:6]
    parts.append("<p>&ldquo;Identified by&rdquo; names the part of the programme that "
                 "constrains each parameter, from the structure of the model (not "
                 "computed from this run). Parameters the data identify only together "
                 "show as strong posterior correlations: "
                 + (html.escape("; ".join(f"{a}-{b} {r:+.2f}" for a, b, r in shown))
                    + (f" (the strongest {len(shown)} of {len(pairs)} pairs with |r| "
                       "&ge; 0.8)" if len(pairs) > len(shown) else "")
                    if pairs else "none with |r| &ge; 0.8") + ".</p>")
    return "\n".join(parts)


def identification_section(idata) -> str | None:
    """The per-test contraction table of ``posterior.attrs["identification"]``."""
    ident = _json_attr(idata.posterior.attrs, "identification", None)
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


# --- section 4: run facts -----------------------------------------------------------------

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
        "sampler": f"NUTS ({sattrs.get('nuts_sampler', attrs.get('inference_library', '?'))})",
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
    }


def _fmt(v, kind: str = "g") -> str:
    if v is None:
        return "&mdash;"
    if isinstance(v, (int, np.integer)):
        return f"{int(v)}"
    return num(float(v), kind)


def _seconds(v) -> str:
    if v is None:
        return "&mdash;"
    v = float(v)
    return f"{v:.4g} s" + (f" = {v / 60:.3g} min" if v >= 120 else "")


def run_section(idata, prog: _Programme) -> str:
    f = run_facts(idata)
    rows = [
        ("sampler", html.escape(str(f["sampler"]))),
        ("chains &times; draws", f"{f['chains']} &times; {f['draws']}"
         + (f" (after {_fmt(f['tune'])} tuning steps)" if f["tune"] is not None else "")),
        ("wall time of the run", _seconds(f["run_seconds"])
         + (f" (sampling {_seconds(f['sampling_time'])})" if f["sampling_time"] is not None
            else "")),
        ("divergences", _fmt(f["divergences"])),
        ("simulations (failed)", f"{_fmt(f['simulations'])} ({_fmt(f['simulation_failures'])})"),
        ("start: posterior mode (L-BFGS-B) and Laplace covariance",
         f"{_fmt(f['map_evaluations'])} evaluations"
         + (f" from {_fmt(f['map_starts'])} starts" if f["map_starts"] is not None else "")
         + ("; log posterior of the refined optima: " + ", ".join(
             f"{v:.6g}" for v in sorted(f["map_logps"], reverse=True))
            if f["map_logps"] else "")),
        ("r_hat, largest", _fmt(f["r_hat_max"], "rhat")),
        ("ess_bulk, smallest", _fmt(f["ess_bulk_min"], "ess")),
        ("integrator", html.escape(str(f["scheme"])) + f", rtol {_fmt(f['rtol'])}, atol "
         f"{_fmt(f['atol'])}, at most {_fmt(f['max_steps'])} steps"),
        ("predictive draws (failed test simulations)",
         f"{prog.n_draws} ({prog.failed})"),
    ]
    body = [[cell(k, "name"), cell(v)] for k, v in rows]
    notes = [INTEGRATOR_NOTE]
    if math.isfinite(f["r_hat_max"]) and f["r_hat_max"] > RHAT_MAX:
        notes.insert(0, f"r_hat up to {f['r_hat_max']:.3g}: the chains disagree and the "
                     "intervals above are not to be trusted; run longer.")
    return table(["", "value"], body, "facts") + "".join(
        f"<p>{html.escape(n)}</p>" for n in notes)


# --- section 5: the PSD after each test (joint results) ------------------------------------

def psd_after_tests_figure(idata, prog: _Programme) -> Figure:
    """Passing (%) against size (log): the initial grading and the PSD after each test,
    drained and undrained side by side; observed points, model band and predictive band."""
    cd, pr = idata.constant_data, idata.predictions
    tests = [str(t) for t in cd["curve_test"].values]
    grid, sieves = pr["size"].values, pr["sieve"].values
    model = _samples(pr["passing_model"].transpose("chain", "draw", "sample", "size"))
    rep = _samples(pr["passing_rep"].transpose("chain", "draw", "sample", "sieve"))
    colors = prog.colors()
    fig = Figure(figsize=(13, 4.8), layout="constrained")
    axes = dict(zip(("drained", "undrained"), fig.subplots(1, 2, sharey=True)))
    for k, test in enumerate(tests):
        if test:
            i = prog.names.index(test)
            targets = [axes["drained" if prog.drained[i] else "undrained"]]
            color, label = colors[i], f"after {test}"
        else:
            targets, color, label = list(axes.values()), "k", "initial grading"
        lo, mid, hi = 100 * np.quantile(model[:, k], [0.05, 0.5, 0.95], axis=0)
        r_lo, r_hi = 100 * np.nanquantile(rep[:, k], [0.05, 0.95], axis=0)
        obs = cd["passing_obs"].values[k]
        for ax in targets:
            ax.fill_between(grid, lo, hi, color=color, alpha=0.25, lw=0)
            ax.plot(grid, mid, color=color, lw=1.3, label=label)
            ax.plot(sieves, r_lo, color=color, lw=0.7, ls="--")
            ax.plot(sieves, r_hi, color=color, lw=0.7, ls="--")
            ax.plot(sieves, 100 * obs, "o", color=color, ms=_DATA_MS, mec="k", mew=0.4)
    for name, ax in axes.items():
        ax.set_xscale("log")
        ax.set_xlabel("particle size d (mm)")
        ax.set_title(f"PSD before and after the {name} tests", fontsize=10)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8, loc="upper left", frameon=False)
    axes["drained"].set_ylabel("percent passing (%)")
    axes["drained"].set_ylim(0, 100)
    return fig


def psd_after_tests_section(idata, out_dir, prog: _Programme) -> str:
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
    lam_pi = _draws(post, "lambda_pi")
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
    prog = _Programme(idata)
    theta = _median_params(idata)
    n = prog.n_draws
    fig = paths_figure(prog, theta.get("M", math.nan))
    paths = _png(fig, out_dir, "triaxial_paths") + (
        f"<p>Dots: observed points. Line: posterior predictive median; shaded: 90 % band "
        f"of the model curve; dashed: 90 % predictive band (model + noise); from {n} "
        "stored posterior draws. Right: effective stress paths (model median; dots: "
        "observed p' = p0 + q/3 - u) with the critical state line of the median M. "
        "Strains in percent; colour: p0.</p>")
    fig = e_lnp_figure(prog, theta)
    elnp = _png(fig, out_dir, "triaxial_e_lnp") + (
        "<p>Isotropic compression data with the ICL band (posterior), the LCL, the RCL "
        "before breakage (e_CS0 = e_cs_ref) and at the largest end-of-test B_lambda "
        "(posterior median parameters, fixed ones at their values), and the end-of-test "
        "states of the triaxial tests, which lie near the RCL of their own B_lambda "
        "when the tests reach critical state.</p>")
    paths = _STYLE + paths
    ident = identification_section(idata)
    return [("Triaxial tests: observed curves and posterior predictive bands", paths),
            ("e - ln p: compression lines and end-of-test states", elnp),
            ("Parameters: truth, intervals and contraction", parameter_section(idata)),
            *([("Which tests identify which parameter", ident)] if ident else []),
            *([("PSD after each test: observed and posterior predictive",
                psd_after_tests_section(idata, out_dir, prog))]
              if "passing_model" in idata.predictions else []),
            ("Run facts", run_section(idata, prog))]
