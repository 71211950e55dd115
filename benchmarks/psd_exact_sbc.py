"""Exact simulation-based calibration of the Tong PSD recovery scene, without MCMC.

Why: the 200-replicate NUTS study (``bayesgran recover models/recover_psd.toml``) gave
``concentration`` a 50 % coverage of 0.41 and an SBC p of 0.017. This script separates
the sampler from the model: fresh truths from the scene's priors, one sieve curve each
simulated with :func:`bayesgran.inference.sieve.simulate_passing`, and the posterior
computed on a grid (41-81 points per axis: lambda_p and kappa_p around the truth,
+-8 sds of the curvature at concentration/3; ln concentration over the prior's
+-6 sd) with the same sieve likelihood terms as the PyMC model (the beta-binomial
factorisation of :mod:`bayesgran.inference.sieve`). Ranks are the grid posterior's
marginal CDF at the truth. Replicates whose lambda_p or kappa_p grid edges hold more
than 1e-3 of the mass are counted and left out.

Output: reports/bench/psd_exact_sbc.json. Usage:
python benchmarks/psd_exact_sbc.py [N=300] [SEED=11]   (~10 CPU minutes for 300)
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
from scipy import stats
from scipy.special import gammaln

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _benchutil import OUT_DIR, REPO, run_info, write_json

from bayesgran.inference.sieve import class_probabilities, log_class_probs, simulate_passing
from bayesgran.kinds import load_data
from bayesgran.scene import load_scene
from bayesgran.study.adapters import PsdAdapter

NAMES = ("lambda_p", "kappa_p", "concentration")


def _betaln(a, b):
    return gammaln(a) + gammaln(b) - gammaln(a + b)


def main(n_rep: int = 300, seed: int = 11) -> dict:
    scene = load_scene(REPO / "models" / "recover_psd.toml")
    ad = PsdAdapter.from_scene(scene, load_data(scene))
    psd, arr = ad.spec.psd_model(), ad.design
    dmax, sizes = float(arr.dmax[0]), arr.sieve_mm[arr.present[0]]
    n_units = int(round(1 / arr.resolution))
    conc = ad.priors["concentration"]
    lgrid = np.linspace(conc["mu"] - 6 * conc["sigma"], conc["mu"] + 6 * conc["sigma"], 81)
    lam_prior, kap_prior = ad.priors["lambda_p"], ad.priors["kappa_p"]

    def loglik(lam, kap, c, units, above):
        lp, lb = log_class_probs(psd, {"lambda_p": lam[..., None], "kappa_p": kap[..., None]},
                                 arr.lower[0], arr.upper[0], arr.is_top[0], dmax)
        a, b = c[..., None] * np.exp(lp), c[..., None] * np.exp(lb)
        return (_betaln(units + a, above - units + b) - _betaln(a, b)).sum(-1)

    def rank(marginal, grid, x):
        cdf = (np.cumsum(marginal) - 0.5 * marginal) / marginal.sum()
        return float(np.interp(x, grid, cdf))

    rng = np.random.default_rng(seed)
    rows = []
    for _ in range(n_rep):
        t = {k: float(v[0]) for k, v in ad.draw_prior(rng, 1).items()}
        cp = class_probabilities(psd, {k: np.float64(t[k]) for k in psd.params}, sizes, dmax)
        cum = np.round(np.append(simulate_passing(cp, t["concentration"], arr.resolution, rng),
                                 1.0) * n_units).astype(int)
        units, above = np.diff(np.append(0, cum))[1:], cum[1:]
        axes = []
        for name in ("lambda_p", "kappa_p"):
            h = 1e-3 * t[name]
            c_ref = np.array(min(t["concentration"], 1e5) / 3)

            def f(x):
                lam = np.array(x if name == "lambda_p" else t["lambda_p"])
                kap = np.array(x if name == "kappa_p" else t["kappa_p"])
                return float(loglik(lam, kap, c_ref, units, above))
            curv = -(f(t[name] + h) - 2 * f(t[name]) + f(t[name] - h)) / h ** 2
            half = 8 / np.sqrt(max(curv, 1e-12))
            axes.append(np.linspace(max(t[name] - half, 1e-6), t[name] + half, 81))
        lam, kap, c = np.meshgrid(*axes, np.exp(lgrid), indexing="ij")
        lpost = (loglik(lam, kap, c, units, above)
                 + stats.lognorm.logpdf(lam, lam_prior["sigma"], scale=np.exp(lam_prior["mu"]))
                 + stats.lognorm.logpdf(kap, kap_prior["sigma"], scale=np.exp(kap_prior["mu"]))
                 + stats.norm.logpdf(np.log(c), conc["mu"], conc["sigma"]))
        w = np.exp(lpost - lpost.max())
        marg = (w.sum((1, 2)), w.sum((0, 2)), w.sum((0, 1)))
        edge = max(m[[0, -1]].sum() / m.sum() for m in marg[:2])
        rows.append((rank(marg[0], axes[0], t["lambda_p"]), rank(marg[1], axes[1], t["kappa_p"]),
                     rank(marg[2], lgrid, np.log(t["concentration"])), edge))
    rows = np.array(rows)
    keep = rows[:, 3] <= 1e-3
    out = {"meta": run_info(sys.argv[1:]), "replicates": n_rep, "seed": seed,
           "left_out_grid_edge": int((~keep).sum()), "parameters": {}}
    for j, name in enumerate(NAMES):
        r = rows[keep, j]
        hist = np.histogram(r, bins=10, range=(0, 1))[0]
        k50 = int(np.sum(abs(r - 0.5) < 0.25))
        out["parameters"][name] = {
            "rank_histogram_10": hist.tolist(), "sbc_chi2_p": float(stats.chisquare(hist).pvalue),
            "coverage_50": k50 / r.size, "coverage_50_binom_p":
                float(stats.binomtest(k50, r.size, 0.5).pvalue),
            "coverage_90": float(np.mean(abs(r - 0.5) < 0.45))}
        p = out["parameters"][name]
        print(f"{name}: ranks {p['rank_histogram_10']}, SBC p {p['sbc_chi2_p']:.3f}, coverage "
              f"50 % {p['coverage_50']:.3f} (p {p['coverage_50_binom_p']:.3f}), "
              f"90 % {p['coverage_90']:.3f}")
    print(f"{int(keep.sum())} of {n_rep} replicates ({out['left_out_grid_edge']} left out: "
          "grid edge mass > 1e-3)")
    write_json(OUT_DIR / "psd_exact_sbc.json", out)
    return out


if __name__ == "__main__":
    main(*(int(a) for a in sys.argv[1:3]))
