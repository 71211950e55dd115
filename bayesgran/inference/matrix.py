"""Bayesian breakage matrix from replicate matrices (theory.md §4.1; thesis T4.4-T4.10).

Model
-----
Classes 1..n fine -> coarse; row 1 is fixed (``t_11 = 1``, the finest class does
not break). Each parent row k >= 2 is a composition over its support, the classes
1..k (entries above the diagonal are structural zeros and never enter the model):

    theta_k              ~ Dirichlet(theta_alpha * 1_k)               mean composition
    concentration (c_k)  ~ LogNormal(mu = ln 1000, sigma = 1.5)       shared or per row
    T_r[k, 1:k]          ~ Dirichlet(c_k * theta_k),  r = 1..R        replicate rows

Each replicate matrix (one uniform-sample test per row, e.g. the thesis' Tm1-Tm3) is a
noisy observation of theta; the concentration is learned from the replicate scatter
(sd of an entry ~ sqrt(theta (1 - theta) / (c + 1)): c = 1000 is ~1.3 percentage
points at theta = 0.2). ``theta_alpha = 1`` is the flat prior on each row's simplex.
With three replicates a shared c is the default (``concentration="per_row"`` gives
each row its own). Printed replicate rows are renormalised to sum to exactly 1
before they enter the Dirichlet likelihood (they are validated within
``bayesgran.evolution.matrix.ROW_SUM_TOL`` first), and every entry on a row's
support must be > 0.

Predictions for mixtures with initial fractions f (dim ``mixture``):

- ``posterior["p_mean"]`` = f theta per draw: the *mean-composition* prediction
  (uncertainty of the mean matrix only);
- ``posterior_predictive["p_replicate"]`` = f T_new with T_new's rows drawn from
  Dirichlet(c_k theta_k): what one new test would give (replicate scatter included);
  ``posterior_predictive["T_replicate"]`` holds those matrices.

Known bias, not modelled: a matrix measured on uniformly graded samples always
under-predicts the coarsest class of a mixture (thesis §4.4: the coarse particles
of a mixture have more contacts and are cushioned, Muir Wood & Maeda 2008). The
thesis printed no measured mixture outputs (figures 4.3-4.9 only), so the size of
the bias cannot be calibrated here; pass measured outputs (``kind = measured`` in the
mixtures file) and use :func:`mixture_coarse_bias` to measure it.

InferenceData
-------------
``posterior``: ``theta_row<k>`` (dims ``row<k>_class``), ``concentration`` (scalar or
``breaking_class``), ``theta`` (``parent_class, size_class``), ``p_mean``
(``mixture, size_class``); ``posterior_predictive``: ``T_row<k>`` (replicated
observations), ``T_replicate``, ``p_replicate``; ``observed_data``: ``T_row<k>``;
``constant_data``: ``f``, ``T_mean_replicates`` (entry-wise mean of the replicates,
T4.10), ``p_plugin`` (= f T_mean_replicates, the thesis' deterministic prediction),
and when given ``p_published`` (``mixture, published_matrix, size_class``) and
``p_measured``; ``log_likelihood``, ``sample_stats``. Fractions are 0-1 (``units``
"1"); every variable has ``long_name`` and ``units``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import xarray as xr

from ..errors import DataError, SceneError
from ..evolution.matrix import (PERCENT_SUM_TOL, BreakageMatrix, _entry, breakage_matrix,
                                coarse_class_bias, mean_matrix, predict)
from ..io.matrix import MixtureTable
from .sampler import SamplerSettings
from .priors import make_prior

__all__ = ["DEFAULT_PRIORS", "ReplicateArrays", "replicate_arrays", "mixture_arrays",
           "build_breakage_matrix_model", "calibrate_breakage_matrix", "simulate_replicates",
           "draw_replicate_matrices", "mixture_coarse_bias"]

DEFAULT_PRIORS = {"concentration": {"dist": "LogNormal", "mu": math.log(1000.0), "sigma": 1.5}}
"""Default prior of the Dirichlet concentration (central 95 %: 53 - 19000)."""

THETA_ALPHA = 1.0
"""Default Dirichlet prior parameter of each row of theta (flat on the simplex)."""

_CONCENTRATION = ("shared", "per_row")


def _attrs(long_name: str, units: str = "1") -> dict:
    return {"long_name": long_name, "units": units}


@dataclass(frozen=True)
class ReplicateArrays:
    """Replicate matrices stacked for the likelihood.

    ``values`` is ``(R, n, n)`` with rows renormalised to sum to 1 exactly.
    """

    names: tuple[str, ...]
    classes: tuple[str, ...]
    values: np.ndarray

    @property
    def n(self) -> int:
        return len(self.classes)


def replicate_arrays(replicates: Sequence[BreakageMatrix] | Mapping[str, BreakageMatrix]
                     ) -> ReplicateArrays:
    """Check replicate matrices (same classes, > 0 on each row's support) and stack them."""
    mats = list(replicates.values()) if isinstance(replicates, Mapping) else list(replicates)
    if len(mats) < 2:
        raise DataError(f"a Bayesian breakage matrix needs >= 2 replicate matrices to learn "
                        f"the replicate scatter, got {len(mats)}")
    names = tuple(m.name for m in mats)
    if len(set(names)) != len(names):
        raise DataError(f"replicate matrix names repeat: {list(names)}")
    classes = mats[0].classes
    if len(classes) < 2:
        raise DataError("a breakage matrix with one class has nothing to infer")
    for m in mats[1:]:
        if m.classes != classes:
            raise DataError(f"replicate '{m.name}' has classes {list(m.classes)}, "
                            f"'{mats[0].name}' has {list(classes)}")
    for m in mats:
        for i in range(1, len(classes)):
            zero = np.flatnonzero(m.values[i, :i + 1] <= 0)
            if zero.size:
                j = zero[0]
                raise DataError(
                    f"matrix '{m.name}', row {i + 1} (parent class '{classes[i]}'): "
                    f"{_entry(i, j)} = 0 on the row's support (classes 1..{i + 1}); the "
                    "Dirichlet replicate model needs every fragment class present. Merge "
                    "the empty class with a neighbour", column=classes[j])
    values = np.stack([m.values / m.values.sum(axis=1, keepdims=True) for m in mats])
    return ReplicateArrays(names, classes, values)


def mixture_arrays(mixtures, classes: tuple[str, ...]
                   ) -> tuple[tuple[str, ...], np.ndarray, dict[str, np.ndarray]]:
    """Mixture names, inputs f ``(m, n)`` (fractions) and extra constant data.

    ``mixtures`` is a :class:`~bayesgran.io.matrix.MixtureTable` (its inputs,
    published predictions and measured outputs are used), a mapping ``{name: f}`` of
    fractions, or None (no predictions).
    """
    if mixtures is None:
        return (), np.zeros((0, len(classes))), {}
    extra = {}
    if isinstance(mixtures, MixtureTable):
        if mixtures.classes != classes:
            raise DataError(f"the mixtures have classes {list(mixtures.classes)} but the "
                            f"matrices {list(classes)}", mixtures.path)
        inputs = mixtures.inputs
        names = tuple(inputs)
        kinds = sorted({r.kind for r in mixtures.records if r.kind.startswith("predicted_")})
        label = ((lambda r: r.matrix) if len(kinds) == 1
                 else (lambda r: f"{r.kind.removeprefix('predicted_')}:{r.matrix}"))
        rows = [r for r in mixtures.records if r.kind in kinds]
        published = list(dict.fromkeys(label(r) for r in rows))
        if published:
            p = np.full((len(names), len(published), len(classes)), np.nan)
            for r in rows:
                p[names.index(r.test), published.index(label(r))] = r.fractions
            extra["p_published"] = (p, tuple(published))
        measured = mixtures.measured
        if measured:
            p = np.full((len(names), len(classes)), np.nan)
            for test, value in measured.items():
                p[names.index(test)] = value
            extra["p_measured"] = p
    else:
        inputs = {str(k): np.asarray(v, float) for k, v in mixtures.items()}
        names = tuple(inputs)
        for name, f in inputs.items():
            if f.shape != (len(classes),) or not np.all(np.isfinite(f)) or np.any(f < 0):
                raise DataError(f"mixture '{name}': f must hold {len(classes)} finite mass "
                                f"fractions >= 0 (classes {list(classes)}), got {f.tolist()}")
            if abs(f.sum() - 1.0) > PERCENT_SUM_TOL / 100:
                raise DataError(f"mixture '{name}': f sums to {f.sum():.4g}; give mass "
                                "fractions summing to 1 (divide percent by 100)")
    f = np.stack([inputs[n] for n in names]) if names else np.zeros((0, len(classes)))
    return names, f, extra


def _concentration_spec(prior: dict | None) -> dict:
    # numpy float64 arguments: PyTensor would make a Python float that float32 holds
    # exactly (sigma = 1.5) a float32 constant and lose ~1e-8 in the log-density.
    spec = dict(DEFAULT_PRIORS["concentration"] if prior is None else prior)
    return {k: np.float64(v) if isinstance(v, (int, float)) and not isinstance(v, bool) else v
            for k, v in spec.items()}


def build_breakage_matrix_model(replicates, *, concentration: str = "shared",
                                theta_alpha: float = THETA_ALPHA,
                                concentration_prior: dict | None = None):
    """The PyMC model of replicate matrices (see the module docstring).

    Returns ``(model, arrays)`` with arrays a :class:`ReplicateArrays`.
    """
    import pymc as pm
    import pytensor.tensor as pt

    if concentration not in _CONCENTRATION:
        raise SceneError(f"concentration must be one of {_CONCENTRATION}, got "
                         f"{concentration!r}", key="matrix.concentration")
    if not (isinstance(theta_alpha, (int, float)) and math.isfinite(theta_alpha)
            and theta_alpha > 0):
        raise SceneError(f"theta_alpha must be a number > 0, got {theta_alpha!r}",
                         key="matrix.theta_alpha")
    arr = replicate_arrays(replicates)
    n, labels = arr.n, list(arr.classes)
    coords = {"parent_class": labels, "size_class": labels, "replicate": list(arr.names),
              "breaking_class": labels[1:],
              **{f"row{k}_class": labels[:k] for k in range(2, n + 1)}}
    with pm.Model(coords=coords) as model:
        c = make_prior("concentration", _concentration_spec(concentration_prior),
                       "breaking_class" if concentration == "per_row" else None)
        rows = [pt.concatenate([pt.ones(1), pt.zeros(n - 1)])]
        for k in range(2, n + 1):
            theta_k = pm.Dirichlet(f"theta_row{k}", a=np.full(k, float(theta_alpha)),
                                   dims=f"row{k}_class")
            c_k = c[k - 2] if concentration == "per_row" else c
            pm.Dirichlet(f"T_row{k}", a=c_k * theta_k, observed=arr.values[:, k - 1, :k],
                         dims=("replicate", f"row{k}_class"))
            rows.append(pt.concatenate([theta_k, pt.zeros(n - k)]))
        pm.Deterministic("theta", pt.stack(rows), dims=("parent_class", "size_class"))
    return model, arr


def draw_replicate_matrices(theta: np.ndarray, concentration, rng) -> np.ndarray:
    """Matrices of new tests: row k ~ Dirichlet(c_k theta_k) on its support 1..k.

    Parameters
    ----------
    theta : array, shape ``(..., n, n)``
        Lower-triangular mean matrices, rows summing to 1.
    concentration : array
        Shape ``(..., n - 1)`` (one value per breaking row 2..n, same batch shape as
        ``theta``), or anything broadcasting against the batch shape ``(...)``
        (one value shared by the rows).
    rng : numpy.random.Generator

    Returns an array like ``theta``; row 1 stays ``[1, 0, ..., 0]``.
    """
    theta = np.asarray(theta, float)
    batch, n = theta.shape[:-2], theta.shape[-1]
    c = np.asarray(concentration, float)
    if not (c.ndim == theta.ndim - 1 and c.shape[-1] == n - 1):
        c = np.broadcast_to(c, batch)[..., None] * np.ones(n - 1)
    alpha = np.concatenate([np.ones(batch + (1,)), c], axis=-1)[..., None] * theta
    support = np.tril(np.ones((n, n), bool))
    g = np.where(support, rng.gamma(np.where(support & (alpha > 0), alpha, 1.0)), 0.0)
    g[..., 0, :] = 0.0
    g[..., 0, 0] = 1.0
    return g / g.sum(axis=-1, keepdims=True)


def simulate_replicates(theta, concentration, n_replicates: int, classes=None,
                        random_seed=None, prefix: str = "sim") -> list[BreakageMatrix]:
    """Replicate matrices drawn from the model (for recovery studies).

    ``theta`` ``(n, n)``: the true mean matrix; ``concentration``: scalar or
    ``(n - 1,)`` per breaking row.
    """
    rng = np.random.default_rng(random_seed)
    true = breakage_matrix(theta, classes, "theta")
    theta = true.values
    c = np.asarray(concentration, float)
    draws = draw_replicate_matrices(np.broadcast_to(theta, (n_replicates,) + theta.shape),
                                    np.broadcast_to(c, (n_replicates,) + c.shape), rng)
    return [breakage_matrix(t, true.classes, f"{prefix}{r + 1}") for r, t in enumerate(draws)]


def _add_predictions(idata, arr: ReplicateArrays, names, f, extra, concentration, rng):
    post = idata.posterior
    theta = post["theta"].values  # (chain, draw, n, n)
    c = post["concentration"].values
    t_new = draw_replicate_matrices(theta, c, rng)
    pp = {"T_replicate": xr.DataArray(
        t_new, dims=("chain", "draw", "parent_class", "size_class"),
        attrs=_attrs("breakage matrix of a new replicate test: row k ~ Dirichlet(c_k theta_k)"))}
    # replicated observations, drawn afresh per replicate from the same Dirichlet
    for k in range(2, arr.n + 1):
        ck = c[..., k - 2] if concentration == "per_row" else c
        a = (ck[..., None] * theta[..., k - 1, :k])[:, :, None, :]
        g = rng.gamma(np.broadcast_to(a, a.shape[:2] + (len(arr.names), k)))
        pp[f"T_row{k}"] = xr.DataArray(
            g / g.sum(axis=-1, keepdims=True),
            dims=("chain", "draw", "replicate", f"row{k}_class"),
            attrs=_attrs(f"replicated row {k} (parent class '{arr.classes[k - 1]}') of a "
                         "replicate matrix"))
    if names:
        dims = ("chain", "draw", "mixture", "size_class")
        mix = {"mixture": list(names), "size_class": list(arr.classes)}
        post["p_mean"] = xr.DataArray(
            predict(f, theta[:, :, None]), dims=dims, coords=mix,
            attrs=_attrs("predicted mass fraction p = f theta (mean composition)"))
        pp["p_replicate"] = xr.DataArray(
            predict(f, t_new[:, :, None]), dims=dims, coords=mix,
            attrs=_attrs("predicted mass fraction of one new test p = f T_replicate"))
    coords = {"parent_class": list(arr.classes), "size_class": list(arr.classes),
              "replicate": list(arr.names),
              **{f"row{k}_class": list(arr.classes[:k]) for k in range(2, arr.n + 1)}}
    if names:
        coords["mixture"] = list(names)
    idata.add_groups(posterior_predictive=xr.Dataset(
        pp, coords={**coords, "chain": post.chain, "draw": post.draw}))
    t_bar = mean_matrix([breakage_matrix(v, arr.classes, nm)
                         for v, nm in zip(arr.values, arr.names)]).values
    cd = {"T_mean_replicates": (("parent_class", "size_class"), t_bar,
                                _attrs("entry-wise mean of the replicate matrices (T4.10)"))}
    if names:
        cd["f"] = (("mixture", "size_class"), f, _attrs("initial mass fraction of the mixture"))
        cd["p_plugin"] = (("mixture", "size_class"), predict(f, t_bar),
                          _attrs("deterministic prediction f T_mean_replicates (T4.2, T4.10)"))
    published_names = ()
    if "p_published" in extra:
        p, published_names = extra["p_published"]
        cd["p_published"] = (("mixture", "published_matrix", "size_class"), p,
                             _attrs("published prediction p = f T (NaN: none printed)"))
    if "p_measured" in extra:
        cd["p_measured"] = (("mixture", "size_class"), extra["p_measured"],
                            _attrs("measured mass fraction after loading (NaN: not measured)"))
    cd_coords = {k: v for k, v in coords.items()
                 if k in ("parent_class", "size_class", "mixture")}
    if published_names:
        cd_coords["published_matrix"] = list(published_names)
    idata.add_groups(constant_data=xr.Dataset(cd, coords=cd_coords))


def _label_everything(idata, arr: ReplicateArrays):
    post = idata.posterior
    for k in range(2, arr.n + 1):
        label = f"mean composition of parent class '{arr.classes[k - 1]}' (row {k})"
        post[f"theta_row{k}"].attrs.update(_attrs(label))
        idata.observed_data[f"T_row{k}"].attrs.update(
            _attrs(f"replicate row {k} (parent class '{arr.classes[k - 1]}'), renormalised"))
    post["theta"].attrs.update(_attrs("mean breakage matrix: mass fraction of parent class "
                                      "(row) ending in size class (column)"))
    post["concentration"].attrs.update(_attrs("Dirichlet concentration of a replicate row"))
    for group in idata.groups():
        ds = idata[group]
        for coord, label in (("parent_class", "parent size class (row), fine -> coarse"),
                             ("size_class", "destination size class (column), fine -> coarse"),
                             ("breaking_class", "parent classes 2..n (the ones that break)"),
                             ("replicate", "replicate matrix"), ("mixture", "mixture test"),
                             ("published_matrix", "matrix of a published prediction")):
            if coord in ds.coords:
                ds[coord].attrs.update(_attrs(label, ""))


def calibrate_breakage_matrix(replicates, mixtures=None,
                              sampler: SamplerSettings = SamplerSettings(), *,
                              concentration: str = "shared",
                              theta_alpha: float = THETA_ALPHA,
                              concentration_prior: dict | None = None):
    """Calibrate the Bayesian breakage matrix on replicate matrices with NUTS.

    Parameters
    ----------
    replicates : sequence or mapping of BreakageMatrix
        Replicate matrices of one material and load (e.g. the thesis' Tm1-Tm3), same
        classes; row sums within their ``row_sum_tol`` (they are renormalised).
    mixtures : MixtureTable, mapping ``{name: f}`` or None
        Initial gradings to predict (fractions 0-1 for a mapping). A
        :class:`~bayesgran.io.matrix.MixtureTable` also supplies published
        predictions and measured outputs (``MixtureTable.select`` picks tests).
    sampler : SamplerSettings
    concentration : {"shared", "per_row"}
        One Dirichlet concentration for all rows, or one per parent row.
    theta_alpha : float
        Dirichlet prior parameter of each row of theta (1: flat).
    concentration_prior : dict, optional
        Prior spec (``bayesgran.inference.priors.make_prior`` form) replacing
        :data:`DEFAULT_PRIORS` ``["concentration"]``.

    Returns
    -------
    arviz.InferenceData
        Groups and variables as in the module docstring.
    """

    model, arr = build_breakage_matrix_model(replicates, concentration=concentration,
                                             theta_alpha=theta_alpha,
                                             concentration_prior=concentration_prior)
    names, f, extra = mixture_arrays(mixtures, arr.classes)
    idata = sampler.sample(model)
    _add_predictions(idata, arr, names, f, extra, concentration,
                     np.random.default_rng(sampler.random_seed + 1))
    _label_everything(idata, arr)
    idata.posterior.attrs.update({"matrix_concentration": concentration,
                                  "matrix_theta_alpha": float(theta_alpha),
                                  "matrix_known_bias": "coarsest class under-predicted by "
                                  "matrices from uniform samples (thesis ch. 4.4)"})
    return idata


def mixture_coarse_bias(idata, observed: Mapping[str, Sequence[float]],
                        var: str = "p_replicate") -> xr.DataArray:
    """Predicted minus measured coarsest-class fraction, per draw and mixture.

    ``observed`` maps mixture names to measured fractions (0-1); ``var`` is
    ``"p_replicate"`` (a new test, the fair comparison with one measurement) or
    ``"p_mean"``. Negative values are the thesis' under-prediction; the share of
    negative draws is the posterior probability of it.
    """
    group = idata.posterior_predictive if var in idata.posterior_predictive else idata.posterior
    pred = group[var]
    missing = [m for m in observed if m not in pred["mixture"].values]
    if missing:
        raise KeyError(f"no mixtures {missing} in {var}; mixtures: "
                       f"{pred['mixture'].values.tolist()}")
    names = list(observed)
    p = pred.sel(mixture=names)
    bias = coarse_class_bias(p.values, np.array([observed[m] for m in names], float))
    return xr.DataArray(bias, dims=p.dims[:-1], coords={d: p[d] for d in p.dims[:-1]},
                        attrs=_attrs("predicted minus measured fraction of the coarsest class"))
