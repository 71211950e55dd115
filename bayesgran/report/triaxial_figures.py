"""Figures of a triaxial calibration report, drawn from a :class:`~.triaxial_data.Programme`.

Observed curves and effective stress paths over the posterior predictive bands; the
residuals against the posterior median model curve; e - ln p with the compression
data, compression lines and end-of-test states; for a joint result, the PSD after each
test. Each function returns a :class:`matplotlib.figure.Figure` (e - ln p: with its
caption); the HTML around them is :mod:`bayesgran.report.triaxial`'s.
"""

from __future__ import annotations

import math

import numpy as np
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch

from ..constitutive import model as cm
from .triaxial_data import Programme, samples, stress_unit

__all__ = ["e_lnp_figure", "lag1_autocorrelation", "measured_end_states", "paths_figure",
           "psd_after_tests_figure", "residuals", "residuals_figure"]

_DATA_MS = 3.5


# --- section 1: curves and stress paths ------------------------------------------------

def _curve(ax, x, band, rep, obs_x, obs_y, color, scale):
    lo, mid, hi = band * scale
    ax.fill_between(x, lo, hi, color=color, alpha=0.28, lw=0)
    ax.plot(x, mid, color=color, lw=1.5)
    for edge in rep * scale:
        ax.plot(x, edge, color=color, lw=0.8, ls="--", alpha=0.9)
    ax.plot(obs_x, obs_y * scale, "o", color=color, ms=_DATA_MS, mec="k", mew=0.4)


def paths_figure(prog: Programme, M: float) -> Figure:
    """Rows: drained, undrained tests (those present); columns: q-e1, eps_v-e1 or u-e1,
    q-p (model median, observed p' = p0 + q/3 - u)."""
    groups = [(label, np.nonzero(prog.drained == flag)[0])
              for label, flag in (("drained", True), ("undrained", False))]
    groups = [(label, idx) for label, idx in groups if idx.size]
    colors = prog.colors()
    fq, uq = stress_unit(np.concatenate([o[1] for o in prog.obs]))
    fig = Figure(figsize=(15, 4.4 * len(groups)), layout="constrained")
    axes = fig.subplots(len(groups), 3, squeeze=False)
    for row, (label, idx) in enumerate(groups):
        ax_q, ax_2, ax_p = axes[row]
        drained = label == "drained"
        fu, u2 = (100.0, "%") if drained else stress_unit(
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


# --- section 2: residuals ---------------------------------------------------------------

def lag1_autocorrelation(r) -> float:
    """Lag-1 sample autocorrelation ``sum (r_t - rbar)(r_t+1 - rbar) / sum (r_t - rbar)^2``
    of a series (NaN for fewer than 3 points or a constant series)."""
    r = np.asarray(r, dtype=float)
    d = r - r.mean() if r.size else r
    denom = float(np.sum(d * d))
    if r.size < 3 or denom == 0.0:
        return math.nan
    return float(np.sum(d[:-1] * d[1:]) / denom)


def residuals(prog: Programme) -> list[dict]:
    """Observed minus the posterior median model curve at the recorded axial strains.

    The median curve (stored on the dense ``predictions.e1`` grid) is interpolated
    linearly onto the recorded strains ``constant_data.e1_obs``. One dict per test and
    channel: ``test``, ``channel`` (``"q"``, ``"eps_v"`` or ``"u"``), ``e1``
    (fraction), ``residual`` and ``sd`` (the posterior median noise sd, read from the
    stored replicates; AR(1) residuals have the same marginal sd), in the channel's
    units (kPa or -), ``lag1`` (:func:`lag1_autocorrelation`) and ``inside`` (the
    fraction within +-1.645 sd, 0.90 expected for the noise model's residuals).
    Tests without a successful predictive draw are left out.
    """
    out = []
    for i, name in enumerate(prog.names):
        e1, q_obs, s_obs = prog.obs[i]
        for k, (channel, obs, median) in enumerate(
                (("q", q_obs, prog.q[1, i]),
                 (prog.second_label(i)[0], s_obs, prog.second[1, i]))):
            if not np.all(np.isfinite(median)):
                continue
            r = obs - np.interp(e1, prog.e1[i], median)
            sd = float(prog.noise_sd[k, i])
            out.append({"test": name, "channel": channel, "e1": e1, "residual": r, "sd": sd,
                        "lag1": lag1_autocorrelation(r),
                        "inside": float(np.mean(np.abs(r) <= 1.645 * sd))
                        if math.isfinite(sd) else math.nan})
    return out


def residuals_figure(prog: Programme, rows: list[dict]) -> Figure:
    """One row per test, q and the second channel side by side: residual points over
    the +-1.645 sd noise band, lag-1 autocorrelation in the title."""
    tests = list(dict.fromkeys(r["test"] for r in rows))
    colors = dict(zip(prog.names, prog.colors()))
    fig = Figure(figsize=(11, 2.3 * len(tests)), layout="constrained")
    axes = fig.subplots(len(tests), 2, squeeze=False)
    for r in rows:
        i = prog.names.index(r["test"])
        ax = axes[tests.index(r["test"]), 0 if r["channel"] == "q" else 1]
        factor, units = (1.0, "kPa") if r["channel"] == "q" else prog.second_label(i)[1:]
        x = 100 * r["e1"]
        if math.isfinite(r["sd"]):
            ax.axhspan(-1.645 * r["sd"] * factor, 1.645 * r["sd"] * factor, color="0.85",
                       lw=0)
        ax.axhline(0.0, color="0.4", lw=0.8)
        ax.plot(x, r["residual"] * factor, "o-", color=colors[r["test"]], ms=_DATA_MS,
                lw=0.6, mec="k", mew=0.3)
        ax.set_title(f"{r['test']}, {r['channel']}: lag-1 autocorrelation {r['lag1']:.2f}, "
                     f"{100 * r['inside']:.0f} % inside the band", fontsize=9)
        ax.set_ylabel(f"observed - model ({units})", fontsize=8)
        ax.grid(True, alpha=0.3)
    for ax in axes[-1]:
        ax.set_xlabel("axial strain e1 (%)")
    return fig


# --- section 3: e - ln p ----------------------------------------------------------------

def measured_end_states(prog: Programme, theta: dict[str, float]):
    """The measured end-of-test state of each drained test: ``p = p0 + q_end/3`` (kPa)
    and ``e_end = e_s0 - (1 + e_s0) eps_v,end`` with e_s0 the void ratio at the start of
    shear given in the file (``e_shear``), else the model's (on the ICL through e_init
    at the posterior median N and lam). NaN for undrained tests. Returns ``(p, e,
    e_s0_given)`` arrays over the tests."""
    p = np.full(len(prog.names), np.nan)
    e = np.full(len(prog.names), np.nan)
    given = np.isfinite(prog.e_shear)
    with np.errstate(all="ignore"):
        e_s0 = np.where(given, prog.e_shear, cm.shearing_void_ratio(
            prog.p0, prog.e_init, theta.get("N", np.nan), theta.get("lam", np.nan)))
    for i in np.nonzero(prog.drained)[0]:
        _, q_o, s_o = prog.obs[i]
        p[i] = prog.p0[i] + q_o[-1] / 3.0
        e[i] = e_s0[i] - (1.0 + e_s0[i]) * s_o[-1]
    return p, e, given


def _compression_data(ax, prog: Programme, k0: float) -> list[tuple[np.ndarray, np.ndarray]]:
    """Draw the isotropic and oedometer data with their bands; returns the (p, e) drawn."""
    drawn = []
    if prog.iso is not None:
        p = prog.iso["p"]
        for j in range(len(prog.iso["names"])):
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
            drawn.append((po, eo))
    oed = prog.oed
    if oed is not None:
        for j in range(len(oed["names"])):
            if oed["band"] is not None:
                p = cm.k0_mean_stress(oed["sigma_v"][j], k0)
                lo, mid, hi = oed["band"][:, j]
                ax.fill_between(p, lo, hi, color="#31a354", alpha=0.3, lw=0,
                                label="oedometer loading: 90 % band of the model"
                                if j == 0 else None)
                ax.plot(p, mid, color="#006d2c", lw=1.3)
                if oed["rep"] is not None:
                    for edge in oed["rep"][:, j]:
                        ax.plot(p, edge, color="#31a354", lw=0.8, ls="--")
            sv, eo = oed["load"][j]
            ax.plot(cm.k0_mean_stress(sv, k0), eo, "D", color="#006d2c", ms=4, mec="white",
                    mew=0.4, label="oedometer loading (observed)" if j == 0 else None)
            drawn.append((cm.k0_mean_stress(sv, k0), eo))
            if oed["unload"] and oed["unload"][j][0].size:
                sv, eo = oed["unload"][j]
                ax.plot(cm.k0_mean_stress(sv, k0), eo, "D", mfc="none", mec="#006d2c",
                        ms=4, label="oedometer unloading: not in the likelihood"
                        if j == 0 else None)
                drawn.append((cm.k0_mean_stress(sv, k0), eo))
    return drawn


def e_lnp_figure(prog: Programme, theta: dict[str, float],
                 k0: tuple[float, str] = (math.nan, "")):
    """Compression data with their bands (isotropic: ICL; oedometer: loading branch at
    ``p = sigma_v (1 + 2 K0)/3``, unloading hollow), the LCL, the RCL at B = 0 and at
    the largest end-of-test B_lambda, the model end-of-test states (posterior medians)
    and the measured ones of the drained tests. Returns the figure and its caption,
    which names only what is drawn."""
    fig = Figure(figsize=(9, 5.5), layout="constrained")
    ax = fig.add_subplot()
    colors = prog.colors()
    drawn = _compression_data(ax, prog, k0[0])
    caption = []
    if prog.iso is not None:
        caption.append("Isotropic compression data (squares) with the ICL: 90 % band of the "
                       "model, median and 90 % predictive band (dashed).")
    if prog.oed is not None:
        caption.append("Oedometer loading points (diamonds) at p = sigma_v (1 + 2 K0)/3, "
                       + k0[1]
                       + (" with the 90 % band of the model's loading branch" if
                          prog.oed["band"] is not None else "") + "."
                       + (" Hollow diamonds: unloading points, not in the likelihood."
                          if any(u[0].size for u in prog.oed["unload"]) else ""))
    ps = [prog.end_p[np.isfinite(prog.end_p)], *(d[0] for d in drawn)]
    es = [prog.end_e[np.isfinite(prog.end_e)], *(d[1] for d in drawn)]
    p_meas, e_meas, given = measured_end_states(prog, theta)
    ok = np.isfinite(p_meas) & np.isfinite(e_meas)
    ps.append(p_meas[ok])
    es.append(e_meas[ok])
    ps, es = np.concatenate(ps), np.concatenate(es)
    ps, es = ps[ps > 0], es[np.isfinite(es)]
    lo_p = ps.min() / 2 if ps.size else 10.0
    hi_p = ps.max() * 2 if ps.size else 1e4
    caption.append(_lines(ax, prog, theta, np.geomspace(lo_p, hi_p, 200)))
    own = _end_states(ax, prog, theta, colors)
    if own:
        es = np.concatenate([es, own])
    caption.append("Circles (drained) and triangles (undrained): model end-of-test states "
                   "(posterior median)" + ("; x: the RCL of the test's own B_lambda at its "
                                           "end p, the gap is the state parameter Psi"
                                           if own else "") + ".")
    for i in np.nonzero(ok)[0]:
        ax.plot(p_meas[i], e_meas[i], "*", color=colors[i], ms=11, mec="k", mew=0.6,
                label="measured end of a drained test" if i == np.nonzero(ok)[0][0] else None)
    if ok.any():
        source = ("the void ratio at the start of shear given in the file" if given[ok].all()
                  else "the model's, on the ICL through e_init at the median N and lam"
                  if not given[ok].any() else
                  "given in the file where it is, else the model's at the median N and lam")
        caption.append("Stars: measured end-of-test states of the drained tests, e_end = "
                       "e_s0 - (1 + e_s0) eps_v,end at p = p0 + q_end/3, with e_s0 "
                       f"{source}.")
    ax.set_xscale("log")
    ax.set_xlim(lo_p, hi_p)
    if es.size:
        span = max(es.max() - es.min(), 0.02)
        ax.set_ylim(es.min() - 0.25 * span, es.max() + 0.25 * span)
    ax.set_xlabel("mean effective stress p (kPa, log scale)")
    ax.set_ylabel("void ratio e (-)")
    ax.grid(True, which="major", alpha=0.35)
    ax.grid(True, which="minor", alpha=0.12)
    ax.legend(loc="upper left", bbox_to_anchor=(1.02, 1.0), fontsize=8, frameon=False)
    return fig, " ".join(caption)


def _lines(ax, prog: Programme, theta, pg) -> str:
    """Draw the LCL and the RCLs; returns their caption."""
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
    return ("The LCL and the RCL before breakage (e_CS0 = e_cs_ref)"
            + (" and at the largest end-of-test B_lambda" if math.isfinite(b_max) else "")
            + ", at the posterior median parameters (fixed ones at their values).")


def _end_states(ax, prog: Programme, theta, colors) -> list[float]:
    """Draw the model end-of-test states and the RCL of each test's own B_lambda; returns
    the RCL void ratios drawn."""
    N, lam = theta.get("N", np.nan), theta.get("lam", np.nan)
    e_cs_ref, a = theta.get("e_cs_ref", np.nan), theta.get("a", np.nan)
    own = []
    for i, name in enumerate(prog.names):
        pe, ee, be = prog.end_p[i], prog.end_e[i], prog.end_b[i]
        if not (math.isfinite(pe) and math.isfinite(ee)):
            continue
        ax.plot(pe, ee, "o" if prog.drained[i] else "^", color=colors[i], ms=7, mec="k",
                mew=0.6, ls="", label=f"end of {name}, model (B_lambda = {be:.2g})")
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
                label="RCL of the test's own B_lambda at its end p")
    return own


# --- section 7: the PSD after each test (joint results) ------------------------------------

def psd_after_tests_figure(idata, prog: Programme) -> Figure:
    """Passing (%) against size (log): the initial grading and the PSD after each test,
    drained and undrained side by side; observed points, model band and predictive band."""
    cd, pr = idata.constant_data, idata.predictions
    tests = [str(t) for t in cd["curve_test"].values]
    grid, sieves = pr["size"].values, pr["sieve"].values
    model = samples(pr["passing_model"].transpose("chain", "draw", "sample", "size"))
    rep = samples(pr["passing_rep"].transpose("chain", "draw", "sample", "sieve"))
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
