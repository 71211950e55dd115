"""Posterior predictive paths and the held-out test density.

Part of :mod:`bayesgran.inference.triaxial` (see its docstring for the model)."""

from __future__ import annotations

from ..._jax import jax, jnp
import numpy as np
from scipy.special import logsumexp

from ...constitutive import model as cm
from ..residuals import ar1_log_terms, normal_log_density, ou_path
from ..triaxial_spec import CORRELATION, TEST_EFFECT, TriaxialSpec
from .model import channel_scales, oedometer_k0
from .programme import Programme
from .simulator import _full_theta, _simulate


def _thinned(posterior, n_draws: int, dim: str = "sample"):
    """About ``n_draws`` evenly spaced draws, chain x draw stacked on ``dim``. Variables
    already on a dim ``dim`` (the sieve curves of a joint model) are left out."""
    posterior = posterior[[v for v in posterior.data_vars if dim not in posterior[v].dims]]
    stacked = posterior.stack({dim: ("chain", "draw")})
    step = max(1, stacked.sizes[dim] // n_draws)
    return stacked.isel({dim: slice(None, None, step)})


def _free_draws(post, spec: TriaxialSpec) -> np.ndarray:
    return np.stack([post[n].values for n in spec.free_in_order], axis=1)    # (S, n_free)


def _run_draws(prog: Programme, spec: TriaxialSpec, x: np.ndarray, e1: np.ndarray) -> dict:
    """The programme at every draw ``x`` (S, n_free), output at ``e1`` (tests x n):
    q, p, eps_v, u, e, b_lambda, second (S, tests, n) and status (S, tests)."""
    def run(xi):
        th = _full_theta(xi, spec)
        r = _simulate(prog, spec, th, jnp.asarray(e1))
        return r.q, r.p, r.eps_v, r.u, r.e, cm.breakage_index(r.w_p, th.b, jnp), r.status

    out = dict(zip(("q", "p", "eps_v", "u", "e", "b_lambda", "status"),
                   (np.asarray(a) for a in jax.jit(jax.vmap(run))(x))))
    out["second"] = np.where(prog.drained[None, :, None], out["eps_v"], out["u"])
    return out


def _channel_sds(post, prog: Programme, scales: np.ndarray) -> np.ndarray:
    """Noise sd of each draw, channel and test (S, 2, tests) from the model ``scales``."""
    second = np.where(prog.drained[None, :], _noise(post, "sigma_eps_v")[:, :, 0],
                      _noise(post, "sigma_u")[:, :, 0])
    return np.stack([post["sigma_q"].values[:, None] * scales[:, 0], second * scales[:, 1]], 1)


def _channel_ells(post, prog: Programme, spec: TriaxialSpec):
    """Correlation length of each draw, channel and test (S, 2, tests); None for iid."""
    if spec.residuals != "ar1":
        return None
    n = (post.sizes["sample"], len(prog.names))
    ell = {k: (np.broadcast_to(post[v].values[:, None], n) if v in post else np.ones(n))
           for k, v in CORRELATION.items()}
    return np.stack([ell["q"], np.where(prog.drained[None, :], ell["eps_v"], ell["u"])], 1)


def _channels_of_tests(prog: Programme) -> list[list[str]]:
    """The channel names of each test: ``[["q", ...], ["eps_v" or "u", ...]]``."""
    return [["q"] * len(prog.names), ["eps_v" if d else "u" for d in prog.drained]]


def _test_betas(post, prog: Programme, spec: TriaxialSpec) -> tuple[np.ndarray, np.ndarray]:
    """``(beta, tau)`` of each draw, channel and test (S, 2, tests): a fitted test's
    posterior beta draws and NaN for a test the posterior has not seen; tau the draws
    of its channel's between-test sd (0 without test effects)."""
    shape = (post.sizes["sample"], 2, len(prog.names))
    beta, tau = np.zeros(shape), np.zeros(shape)
    if not spec.test_effects:
        return beta, tau
    for c, channels in enumerate(_channels_of_tests(prog)):
        for t, (test, channel) in enumerate(zip(prog.names, channels)):
            name = f"beta_{channel}"
            fitted = name in post and test in post[name].coords["test"].values
            beta[:, c, t] = post[name].sel(test=test).values if fitted else np.nan
            tau[:, c, t] = _noise(post, TEST_EFFECT[channel])[:, 0, 0]
    return beta, tau


def _test_factors(post, prog: Programme, spec: TriaxialSpec, rng) -> np.ndarray:
    """``exp(beta)`` of each draw, channel and test (S, 2, tests): 1 without test
    effects; a fitted test's posterior beta draws; for a test the posterior has not
    seen, beta = tau z with a new z ~ N(0, 1) per draw."""
    beta, tau = _test_betas(post, prog, spec)
    new = tau * rng.standard_normal(beta.shape)
    return np.exp(np.where(np.isnan(beta), new, beta))


def _replicates(model: np.ndarray, e1: np.ndarray, sd: np.ndarray, ell, factor: np.ndarray,
                rng) -> np.ndarray:
    """model (S, 2, tests, n) times the test factors (S, 2, tests) + residual paths of
    the residual model at ``e1`` (tests, n)."""
    return model * factor[..., None] + ou_path(e1[None, None], ell, sd, rng)


def predict_paths(idata, prog: Programme, spec: TriaxialSpec, n_draws: int = 200,
                  n_points: int = 101, seed: int = 0):
    """Posterior predictive paths of every test on a dense axial-strain grid.

    For ``n_draws`` evenly thinned posterior draws, each test is simulated (adaptive
    scheme of ``spec``) at ``n_points`` axial strains from 0 to its last recorded one
    (and at its recorded strains, for the noise scale: the largest |model| there).
    Returns an ``xarray.Dataset`` with dims (sample, test, step): the model curves
    ``q``, ``p``, ``eps_v``, ``u`` (kPa or -), ``e`` and ``b_lambda``, the replicated
    observations ``q_rep`` and ``second_rep`` (model + a path of the residual model:
    independent, or with ``"ar1"`` an OU path of the draw's sd and ell on the grid,
    marginally N(0, sd^2)), ``e1`` (test, step), ``status`` and the noise scales
    ``scale_q`` / ``scale_second`` (sample, test); with isotropic tests ``e_iso`` /
    ``e_iso_rep`` on ``p_iso`` (iso_test, iso_step); with oedometer tests ``e_oed`` /
    ``e_oed_rep`` on ``sigma_v_oed`` (oed_test, oed_step, kPa), the loading branch
    from its anchor to its last point.
    """
    import xarray as xr

    post = _thinned(idata.posterior, n_draws)
    x = _free_draws(post, spec)
    dense = np.linspace(0.0, 1.0, n_points)[None, :] * prog.axial_strain[:, None]
    grid = np.concatenate([dense, prog.e1], axis=1)
    order = np.argsort(grid, axis=1, kind="stable")
    rank = np.argsort(order, axis=1)            # position of each grid point after sorting
    runs = _run_draws(prog, spec, x, np.take_along_axis(grid, order, axis=1))
    at = {k: np.take_along_axis(v, rank[None], axis=2) for k, v in runs.items()
          if k != "status"}
    scales = channel_scales(np.stack([at["q"], at["second"]], 1)[..., n_points:], prog.mask)
    model = np.stack([at["q"], at["second"]], 1)[..., :n_points]
    rng = np.random.default_rng(seed)
    rep = _replicates(model, dense, _channel_sds(post, prog, scales),
                      _channel_ells(post, prog, spec), _test_factors(post, prog, spec, rng),
                      rng)
    dims = ("sample", "test", "step")
    data = {k: (dims, at[k][..., :n_points]) for k in ("q", "p", "eps_v", "u", "e", "b_lambda")}
    data.update(q_rep=(dims, rep[:, 0]), second_rep=(dims, rep[:, 1]),
                status=(("sample", "test"), runs["status"]), e1=(("test", "step"), dense),
                scale_q=(("sample", "test"), scales[:, 0]),
                scale_second=(("sample", "test"), scales[:, 1]))
    coords = {"test": list(prog.names)}
    rng = np.random.default_rng(seed + 1)
    for block in (_isotropic_predictions(post, prog, spec, n_points, rng),
                  _oedometer_predictions(post, prog, spec, n_points, rng)):
        if block:
            data.update(block[0])
            coords.update(block[1])
    ds = xr.Dataset(data, coords=coords)
    for k, units in dict(q="kPa", p="kPa", u="kPa", q_rep="kPa", eps_v="-", e="-",
                         scale_q="kPa").items():
        ds[k].attrs["units"] = units
    if "sigma_v_oed" in ds:
        ds["sigma_v_oed"].attrs["units"] = "kPa"
    ds.attrs["n_draws"] = int(x.shape[0])
    ds.attrs["residuals"] = spec.residuals
    return ds


def _isotropic_predictions(post, prog: Programme, spec: TriaxialSpec, n_points: int, rng):
    if not prog.iso_names:
        return None
    p_iso = np.geomspace(prog.iso_p[prog.iso_mask].min() / 2,
                         prog.iso_p[prog.iso_mask].max() * 2, n_points)
    lam = _param(post, spec, "lam")[:, None, None]
    N = _param(post, spec, "N")[:, None, None]
    p_icl = cm.icl_pressure(prog.iso_e_init[None, :, None], N, lam)
    e_iso = cm.icl_void_ratio(p_iso[None, None, :], p_icl, N, lam)
    sd_e = post["sigma_e"].values[:, None, None]
    dims = ("sample", "iso_test", "iso_step")
    return ({"e_iso": (dims, e_iso), "e_iso_rep": (dims, e_iso + rng.normal(size=e_iso.shape)
                                                   * sd_e),
             "p_iso": (("iso_step",), p_iso)}, {"iso_test": list(prog.iso_names)})


def _oedometer_predictions(post, prog: Programme, spec: TriaxialSpec, n_points: int, rng):
    if not prog.oed_names:
        return None
    anchor_sv, anchor_e = prog.oed_sigma_v[:, :1], prog.oed_e[:, :1]
    last = np.max(np.where(prog.oed_mask, prog.oed_sigma_v, 0.0), axis=1, keepdims=True)
    sv = anchor_sv * np.exp(np.linspace(0.0, 1.0, n_points)[None, :] * np.log(last / anchor_sv))
    par = {n: _param(post, spec, n)[:, None, None] for n in ("N", "lam", "M")}
    k0 = oedometer_k0(par, spec)
    e_oed = cm.oedometer_void_ratio(sv[None], anchor_sv[None], anchor_e[None], k0, par["N"],
                                    par["lam"])
    e_oed = np.broadcast_to(e_oed, (post.sizes["sample"],) + sv.shape)
    sd_e = post["sigma_e"].values[:, None, None]
    dims = ("sample", "oed_test", "oed_step")
    return ({"e_oed": (dims, e_oed), "e_oed_rep": (dims, e_oed + rng.normal(size=e_oed.shape)
                                                   * sd_e),
             "sigma_v_oed": (("oed_test", "oed_step"), sv)}, {"oed_test": list(prog.oed_names)})


def predict_at_points(idata, prog: Programme, spec: TriaxialSpec, n_draws: int = 200,
                      seed: int = 0):
    """Model curves and replicated observations at the recorded strains of ``prog``.

    ``prog`` may hold tests not used in the fit (leave-one-test-out validation). For
    ``n_draws`` evenly thinned posterior draws: an ``xarray.Dataset`` on (sample, test,
    point) with ``q``, ``second`` (model: q in kPa; eps_v, or u in kPa) and ``q_rep``,
    ``second_rep`` (model + a path of the spec's residual model, NaN at padded points),
    ``scale_q`` / ``scale_second`` and ``status`` (sample, test), and the observations
    ``q_obs``, ``second_obs``, ``e1`` and ``mask`` (test, point).
    """
    import xarray as xr

    post = _thinned(idata.posterior, n_draws)
    runs = _run_draws(prog, spec, _free_draws(post, spec), prog.e1)
    model = np.stack([runs["q"], runs["second"]], 1)
    scales = channel_scales(model, prog.mask)
    rng = np.random.default_rng(seed)
    rep = _replicates(model, prog.e1, _channel_sds(post, prog, scales),
                      _channel_ells(post, prog, spec), _test_factors(post, prog, spec, rng),
                      rng)
    rep = np.where(prog.mask, rep, np.nan)
    dims, obs = ("sample", "test", "point"), ("test", "point")
    return xr.Dataset(
        {"q": (dims, model[:, 0], {"units": "kPa"}), "second": (dims, model[:, 1]),
         "q_rep": (dims, rep[:, 0], {"units": "kPa"}), "second_rep": (dims, rep[:, 1]),
         "scale_q": (("sample", "test"), scales[:, 0], {"units": "kPa"}),
         "scale_second": (("sample", "test"), scales[:, 1]),
         "status": (("sample", "test"), runs["status"]),
         "q_obs": (obs, prog.q, {"units": "kPa"}), "second_obs": (obs, prog.second),
         "e1": (obs, prog.e1), "mask": (obs, prog.mask.astype(np.int8))},
        coords={"test": list(prog.names)}, attrs={"residuals": spec.residuals})


GAUSS_HERMITE_NODES = 32
"""Nodes of the adaptive Gauss-Hermite quadrature over a new test's effect beta in
:func:`test_log_density`."""


def log_integral_over_beta(log_f, tau: np.ndarray, nodes: int = GAUSS_HERMITE_NODES):
    """``log of the integral of exp(log_f(b)) db`` for each draw, by adaptive
    Gauss-Hermite quadrature (centred at the mode, scaled by the curvature there, as
    lme4's nAGQ): accurate where the integrand is narrower than the prior of beta (a
    held-out test with many points), where fixed nodes of N(0, tau^2) would miss it.

    log_f: vectorised ``b (S, K) -> (S, K)`` (the log density of the data given beta
    plus the log prior of beta); tau (S,): the prior sd of beta. The mode is searched
    on a grid of +-6 tau and of beta in [-2, 2] (curve factors 0.14-7.4), then refined
    by 5 Newton steps of at most 0.05 each (finite differences, step 1e-4 tau).
    """
    tau = np.maximum(np.asarray(tau, dtype=float), 1e-6)[:, None]
    grid = np.concatenate([tau * np.linspace(-6.0, 6.0, 121)[None, :],
                           np.broadcast_to(np.linspace(-2.0, 2.0, 81), (tau.size, 81))], 1)
    b = np.take_along_axis(grid, np.argmax(log_f(grid), axis=1)[:, None], axis=1)
    h = 1e-4 * np.minimum(tau, 1.0)
    for _ in range(5):
        lo, mid, hi = log_f(np.concatenate([b - h, b, b + h], axis=1)).T
        d1, d2 = (hi - lo) / (2 * h[:, 0]), (hi - 2 * mid + lo) / h[:, 0] ** 2
        step = np.where(d2 < 0, -d1 / np.where(d2 < 0, d2, -1.0), 0.0)
        b = b + np.clip(step, -0.05, 0.05)[:, None]
    lo, mid, hi = log_f(np.concatenate([b - h, b, b + h], axis=1)).T
    d2 = (hi - 2 * mid + lo) / h[:, 0] ** 2
    width = np.where(d2 < 0, 1.0 / np.sqrt(np.abs(d2)), tau[:, 0])[:, None]
    z, w = np.polynomial.hermite_e.hermegauss(nodes)
    values = log_f(b + width * z[None, :])
    return np.log(width[:, 0]) + logsumexp(values + np.log(w) + 0.5 * z**2, axis=1)


def test_log_density(idata, prog: Programme, spec: TriaxialSpec, n_draws: int = 200):
    """Joint log density of each test's recorded points (both channels) per draw.

    Under each of ``n_draws`` evenly thinned posterior draws and the spec's residual
    model (the terms of the likelihood: noise scale from the draw's model curve). With
    test effects a fitted test takes its posterior beta; for a test the posterior has
    not seen, beta ~ N(0, tau^2) is integrated out per channel
    (:func:`log_integral_over_beta`). Returns (draws, tests); -inf where the
    simulation fails. The exact leave-one-test-out elpd of a held-out test is
    ``logsumexp(out[:, t]) - log(n_draws)`` with the posterior of a fit without it.
    """
    post = _thinned(idata.posterior, n_draws)
    runs = _run_draws(prog, spec, _free_draws(post, spec), prog.e1)
    model = np.stack([runs["q"], runs["second"]], 1)
    observed = np.stack([prog.q, prog.second])
    sd = _channel_sds(post, prog, channel_scales(model, prog.mask))
    ell = _channel_ells(post, prog, spec)
    beta, tau = _test_betas(post, prog, spec)
    out = np.zeros((model.shape[0], len(prog.names)))
    for t in range(len(prog.names)):
        n = int(prog.mask[t].sum())
        d_e1 = np.diff(prog.e1[t, :n], prepend=prog.e1[t, 0])
        first = np.arange(n) == 0
        for c in range(2):
            def log_f(b, c=c):      # b (S, K): log density of the curve given beta
                r = observed[c, t, :n] - model[:, c, t, None, :n] * np.exp(b)[..., None]
                return ar1_log_terms(r, d_e1, first,
                                     None if ell is None else ell[:, c, t, None, None],
                                     sd[:, c, t, None, None]).sum(axis=-1)

            if np.isnan(beta[0, c, t]):
                tau_ct = tau[:, c, t, None]
                out[:, t] += log_integral_over_beta(
                    lambda b: log_f(b) + normal_log_density(b, tau_ct), tau[:, c, t])
            else:
                out[:, t] += log_f(beta[:, c, t, None])[:, 0]
    return np.where(runs["status"] == 0, out, -np.inf)


test_log_density.__test__ = False      # not a pytest test, whatever imports it


def _noise(post, name):
    if name in post:
        return post[name].values[:, None, None]
    return np.zeros((post.sizes["sample"], 1, 1))


def _param(post, spec: TriaxialSpec, name: str) -> np.ndarray:
    if name in post:
        return post[name].values
    return np.full(post.sizes["sample"], float(spec.fixed[name]))
