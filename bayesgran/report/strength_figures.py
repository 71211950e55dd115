"""Weibull plot of crushing tests: data, classical line and posterior band (Figure API)."""

from __future__ import annotations

import numpy as np

from ..strength.weibull import log_cumulative_hazard, weibull_plot_points, weibull_regression

__all__ = ["plot_weibull"]

_PS_TICKS = (0.99, 0.9, 0.7, 0.5, 0.3, 0.1, 0.01)
_MAX_DRAWS = 2000


def _posterior_lines(idata, x):
    """5 %, 50 %, 95 % of ln ln(1/Ps) over the draws at the posterior's reference size (and
    coordination number), and a label saying which."""
    post = idata.posterior
    m = post["m"].values.ravel()
    sigma0 = post["sigma0"].values.ravel()
    keep = np.linspace(0, m.size - 1, min(m.size, _MAX_DRAWS)).astype(int)
    draws = {name: (post[name].values.ravel()[keep, None] if name in post else default)
             for name, default in (("k_c", 0.25), ("xi", 1.0))}
    spec = idata.constant_data.attrs if "constant_data" in idata.groups() else {}
    for name in ("k_c", "xi"):  # fixed values of a coordination run
        if name not in post and f"spec_{name}" in spec:
            draws[name] = float(spec[f"spec_{name}"])
    c_ref = post.attrs.get("coordination_ref", "none")
    c_ref = None if isinstance(c_ref, str) else float(c_ref)
    d0, d_ref = float(post.attrs["d0_mm"]), float(post.attrs["d_ref_mm"])
    y = log_cumulative_hazard(d_ref, np.exp(x), m[keep, None], sigma0[keep, None], d0, c_ref,
                              draws["xi"], draws["k_c"])
    where = f"d = {d_ref:.3g} mm" + ("" if c_ref is None else f", C = {c_ref:g}")
    return np.percentile(y, [5, 50, 95], axis=0), where


def plot_weibull(ax, tests, idata=None, *, label: str | None = None):
    """Weibull plot ``ln ln(1/Ps)`` against ``ln sigma`` of crushing tests.

    Draws the mean-rank points of the broken particles (T2.16; Johnson-adjusted ranks
    when some survived), ticks on the axis for the unbroken (censored) particles, the
    classical least-squares line (T2.15) and, with `idata` from
    :func:`bayesgran.inference.strength.calibrate_weibull`, the posterior median line
    and 90 % band at the median particle size. A top axis reads the stress in MPa and
    a right axis the survival probability.

    Parameters
    ----------
    ax : matplotlib.axes.Axes
    tests : CrushingTests
    idata : arviz.InferenceData, optional
    label : str, optional
        Title; default: the data's name and the particle counts.

    Returns
    -------
    matplotlib.axes.Axes
    """
    stress, broken = tests.stress_MPa, tests.broken
    x, y = weibull_plot_points(stress, broken)
    fit = weibull_regression(stress, broken)
    lo, hi = np.log(stress.min()), np.log(stress.max())
    pad = 0.15 * (hi - lo) + 0.05
    grid = np.linspace(lo - pad, hi + pad, 200)
    if idata is not None:
        (q05, q50, q95), where = _posterior_lines(idata, grid)
        ax.fill_between(grid, q05, q95, color="tab:orange", alpha=0.25, lw=0,
                        label="posterior 90 % band")
        m_med = float(np.median(idata.posterior["m"]))
        s_med = float(np.median(idata.posterior["sigma0"]))
        d0 = float(idata.posterior.attrs["d0_mm"])
        ax.plot(grid, q50, color="tab:orange", lw=2,
                label=f"posterior median at {where}\n(m = {m_med:.2f}, "
                      f"$\\sigma_0$ = {s_med:.3g} MPa at $d_0$ = {d0:.3g} mm)")
    ax.plot(grid, fit.slope * grid + fit.intercept, color="tab:blue", ls="--", lw=1.5,
            label=f"classical least squares\n(m = {fit.m:.2f}, $\\sigma_0$ = {fit.sigma0:.3g} "
                  f"MPa, $R^2$ = {fit.r_squared:.3f})")
    ax.plot(x, y, "o", color="black", ms=5, mfc="white", mew=1.2,
            label=f"broken, mean rank (n = {tests.n_broken})")
    if tests.n_censored:
        ax.plot(np.log(stress[~broken]), np.full(tests.n_censored, 0.02), "|",
                color="tab:red", ms=14, mew=2, transform=ax.get_xaxis_transform(),
                label=f"unbroken at the largest stress (n = {tests.n_censored})")
    ax.set_xlim(grid[0], grid[-1])
    ax.set_xlabel(r"ln $\sigma$  ($\sigma$ = F/d$^2$ in MPa)")
    ax.set_ylabel(r"ln ln(1/P$_s$)")
    top = ax.secondary_xaxis("top", functions=(_exp, _log))
    top.set_xlabel(r"$\sigma$ (MPa)")
    right = ax.secondary_yaxis("right", functions=(_survival, _weibull_ordinate))
    right.set_yticks(_PS_TICKS)
    right.set_ylabel(r"survival probability P$_s$")
    top_ticks = _stress_ticks(np.exp(grid[0]), np.exp(grid[-1]))
    top.set_xticks(top_ticks, [f"{t:g}" for t in top_ticks])
    ax.grid(True, alpha=0.3)
    ax.legend(loc="upper left", fontsize="small", framealpha=0.9)
    ax.set_title(label or f"{tests.name}: {len(tests)} particles")
    return ax


# Axis transforms: matplotlib also probes them at the axes' edges (0, inf), so they are
# clipped and silenced rather than warning there.
def _exp(v):
    with np.errstate(over="ignore"):
        return np.exp(v)


def _log(v):
    return np.log(np.clip(v, 1e-300, None))


def _survival(v):
    with np.errstate(over="ignore"):
        return np.exp(-np.exp(v))


def _weibull_ordinate(p):
    return np.log(-np.log(np.clip(p, 1e-300, 1.0 - 1e-16)))


def _stress_ticks(low: float, high: float) -> list[float]:
    """3-8 round stresses (1, 2, 5 x 10^k or finer steps on a narrow range) in [low, high]."""
    decades = range(int(np.floor(np.log10(low))), int(np.ceil(np.log10(high))) + 1)
    for mantissas in ((1,), (1, 3), (1, 2, 5), (1, 1.5, 2, 3, 5, 7),
                      (1, 1.2, 1.5, 2, 2.5, 3, 4, 5, 6, 7, 8, 9)):
        inside = [float(f"{m * 10.0**k:.3g}") for k in decades for m in mantissas
                  if low <= m * 10.0**k <= high]
        if len(inside) >= 4:
            return inside
    return [float(f"{t:.2g}") for t in np.geomspace(low, high, 5)[1:-1]]
