"""Reading the results file of a triaxial calibration into NumPy arrays.

The parameters and their truth, fixed values and posterior medians from the posterior
and its attrs; the programme (``constant_data``) and its stored posterior predictive
curves (``predictions``) as a :class:`Programme` of quantile bands. Variables a file
written before they existed lacks (``status``, ``b_lambda``, ``e_shear``, the
oedometer and isotropic blocks) are read as absent.
"""

from __future__ import annotations

import json

import numpy as np
from matplotlib import colormaps
from matplotlib.colors import LogNorm, Normalize

from ..constitutive import model as cm
from ..inference.triaxial_spec import NOISE_PARAMETERS

__all__ = ["NOISE_PARAMS", "Programme", "draws", "json_attr", "median_params", "samples",
           "stress_unit", "triaxial_params", "truth"]

NOISE_PARAMS = NOISE_PARAMETERS
"""Noise parameters of the triaxial likelihood (sds, AR(1) correlation lengths,
between-test sds of the test effects), in this order; those present in a result are
calibrated quantities."""

_NOISE_TRUTH = {"sigma_q": "sd_rel_q", "sigma_eps_v": "sd_rel_eps_v",
                "sigma_u": "sd_rel_u", "sigma_e": "sd_e"}
"""Noise parameter -> its key in the truth of ``data/make_triaxial.py``."""


def json_attr(attrs, key: str, default):
    """The JSON-encoded attr ``key`` of ``attrs`` decoded, ``default`` when absent or
    blank (an attr that is not text is returned as stored)."""
    text = attrs.get(key, "")
    if isinstance(text, bytes):
        text = text.decode()
    if text is None or (isinstance(text, str) and not text.strip()):
        return default
    return json.loads(text) if isinstance(text, str) else text


def triaxial_params(idata) -> list[str]:
    """The free parameters (``posterior.attrs["free"]``) and the noise sds present."""
    free = json_attr(idata.posterior.attrs, "free", [])
    if not free:
        free = [n for n in cm.PARAM_NAMES if n in idata.posterior]
    return [n for n in free if n in idata.posterior] + [n for n in NOISE_PARAMS
                                                        if n in idata.posterior]


def truth(idata) -> dict[str, float]:
    """The known true values (``posterior.attrs["truth"]``) of the model parameters and
    noise parameters; empty for a result without a truth."""
    raw = json_attr(idata.posterior.attrs, "truth", {})
    out = {k: float(v) for k, v in raw.items() if k in cm.PARAM_NAMES}
    out.update({s: float(raw[t]) for s, t in _NOISE_TRUTH.items() if t in raw})
    return out


def draws(ds, name: str) -> np.ndarray:
    """All draws of ``name`` (chains stacked) as a 1-D array."""
    return np.asarray(ds[name].values, dtype=float).reshape(-1)


def median_params(idata) -> dict[str, float]:
    """Posterior median of the free parameters, fixed values of the others."""
    fixed = json_attr(idata.posterior.attrs, "fixed", {})
    out = {k: float(v) for k, v in fixed.items()}
    for name in cm.PARAM_NAMES:
        if name in idata.posterior:
            out[name] = float(np.median(draws(idata.posterior, name)))
    return out


def _no_chain(da) -> np.ndarray:
    """A predictions variable without its sample dims (older files kept a chain dim)."""
    for dim in ("chain", "draw"):
        if dim in da.dims:
            da = da.isel({dim: 0})
    return np.asarray(da.values, dtype=float)


def samples(da) -> np.ndarray:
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


class Programme:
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
        status = samples(pr["status"]) if "status" in pr else None
        q = samples(pr["q"])
        self.ok = (np.ones(q.shape[:2], bool) if status is None else status == 0)
        self.ok &= np.all(np.isfinite(q), axis=2)
        self.n_draws = q.shape[0]
        self.failed = int((~self.ok).sum())
        second = np.where(self.drained[None, :, None], samples(pr["eps_v"]),
                          samples(pr["u"]))
        self.q = _quantiles(q, self.ok)
        self.second = _quantiles(second, self.ok)
        self.q_rep = _quantiles(samples(pr["q_rep"]), self.ok)
        self.second_rep = _quantiles(samples(pr["second_rep"]), self.ok)
        self.p = _quantiles(samples(pr["p"]), self.ok)
        self.end_p = self.p[1, :, -1]
        self.end_e = _quantiles(samples(pr["e"]), self.ok)[1, :, -1]
        self.end_b = (_quantiles(samples(pr["b_lambda"]), self.ok)[1, :, -1]
                      if "b_lambda" in pr else np.full(len(self.names), np.nan))
        self.e_shear = (cd["e_shear"].values.astype(float) if "e_shear" in cd
                        else np.full(len(self.names), np.nan))
        self.e_init = cd["e_init"].values.astype(float)
        self.noise_sd = np.stack([_noise_sd(q, samples(pr["q_rep"]), self.ok),
                                  _noise_sd(second, samples(pr["second_rep"]), self.ok)])
        self.oed = _oedometer(cd, pr)
        self.iso = None
        if "e_iso" in pr and "iso_e" in cd:
            imask = cd["iso_mask"].values.astype(bool)
            self.iso = {
                "names": [str(t) for t in cd["iso_test"].values],
                "p": _no_chain(pr["p_iso"]),
                "band": np.quantile(samples(pr["e_iso"]), [0.05, 0.5, 0.95], axis=0),
                "rep": np.quantile(samples(pr["e_iso_rep"]), [0.05, 0.95], axis=0)
                if "e_iso_rep" in pr else None,
                "obs": [(cd["iso_p_kPa"].values[i][imask[i]], cd["iso_e"].values[i][imask[i]])
                        for i in range(imask.shape[0])]}

    def second_label(self, i: int) -> tuple[str, float, str]:
        """Name, display factor and units of the second channel of test ``i``."""
        return ("eps_v", 100.0, "%") if self.drained[i] else ("u", 1.0, "kPa")

    def colors(self):
        lo, hi = self.p0.min(), self.p0.max()
        norm = LogNorm(lo, hi) if hi > lo else Normalize(lo - 1.0, hi + 1.0)
        cmap = colormaps["viridis"]
        return [cmap(0.85 * float(norm(p))) for p in self.p0]


def _noise_sd(model: np.ndarray, rep: np.ndarray, ok: np.ndarray) -> np.ndarray:
    """Per test, the posterior median of the noise sd of a channel, read from the stored
    draws (S, T, K) of the model curve and of its replicate: each draw's rms of
    ``rep - model`` over the steps (the replicate's noise is zero-mean, so its mean
    square is the variance, for iid and AR(1) noise alike), median over the draws.
    This follows the noise model the file was made with, whatever its scale."""
    ms = np.sqrt(np.mean((rep - model) ** 2, axis=2))
    return np.array([np.median(ms[ok[:, t], t]) if ok[:, t].any() else np.nan
                     for t in range(model.shape[1])])


def _oedometer(cd, pr) -> dict | None:
    """The oedometer tests of a result (loading and unloading points, model bands), or
    None for a result without them."""
    if "oed_e" not in cd:
        return None
    n = cd.sizes["oed_test"]
    mask = cd["oed_mask"].values.astype(bool)
    out = {"names": [str(t) for t in cd["oed_test"].values],
           "load": [(cd["oed_sigma_v_kPa"].values[i][mask[i]], cd["oed_e"].values[i][mask[i]])
                    for i in range(n)],
           "unload": [], "sigma_v": None, "band": None, "rep": None}
    if "oed_unload_e" in cd:
        um = cd["oed_unload_mask"].values.astype(bool)
        out["unload"] = [(cd["oed_unload_sigma_v_kPa"].values[i][um[i]],
                          cd["oed_unload_e"].values[i][um[i]]) for i in range(n)]
    if "e_oed" in pr and "sigma_v_oed" in pr:
        out["sigma_v"] = _no_chain(pr["sigma_v_oed"])
        out["band"] = np.nanquantile(samples(pr["e_oed"]), [0.05, 0.5, 0.95], axis=0)
        if "e_oed_rep" in pr:
            out["rep"] = np.nanquantile(samples(pr["e_oed_rep"]), [0.05, 0.95], axis=0)
    return out


def stress_unit(values) -> tuple[float, str]:
    """kPa, or MPa when the stresses reach 20 MPa."""
    big = np.nanmax(np.abs(values)) if np.size(values) else 0.0
    return (1e-3, "MPa") if big > 2e4 else (1.0, "kPa")
