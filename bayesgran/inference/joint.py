"""Joint model of triaxial tests and the sieve analyses after them (scene kind
``joint_triaxial_psd``): the constitutive model and the PSD share B_lambda.

The link (theory.md sections 2 and 6). The constitutive model breaks particles by
plastic work, ``B_lambda = W_p / (b pr + W_p)`` (T8.15), and the relative PSD index is
``B_lambda = (lambda_pi - lambda_pc) / (lambda_pi - lambda_pu)`` (T8.11) with
``lambda = d63.2 / (dmax - d63.2)``, which for the Tong PSD model is exactly its scale
parameter lambda_p (P(d63.2) = 1 - 1/e for every kappa_p, T3.7). So the sieve curve
after a test has

    lambda_pc = lambda_pi - B_lambda,end (lambda_pi - lambda_pu)

with B_lambda,end the simulated index at the test's last recorded axial strain (the
third channel of :func:`bayesgran.inference.triaxial.make_simulator`, whose Jacobian
gives the exact gradient), lambda_pi the lambda_p of the initial grading and
lambda_pu that of the ultimate fractal grading, ``d63.2u = dmax (1 - 1/e)^(1/(3 - Du))``
(T8.12; independent of dmax, Du fixed by the scene).

Model. One PyMC model holds (i) the triaxial block of
:func:`~bayesgran.inference.triaxial.triaxial_block` (priors of the free constitutive
parameters, noise sds, the ``simulation_failed`` potential that makes a failed
simulation -inf) and (ii) the Dirichlet-multinomial sieve likelihood of
:func:`bayesgran.inference.calibrate.build_model` on every curve of the PSD file: the
initial grading (the curve without a ``test`` value) with lambda_p = ``lambda_pi``
(free, prior ``priors.lambda_pi``, default the Tong lambda_p prior) and one curve per
sieved test (``test`` metadata naming a triaxial test) with lambda_p from its
B_lambda,end. Each curve has its own kappa_p (prior ``priors.kappa_p``): breakage
changes the shape of the PSD as well as its scale (T6.6), and the link says nothing
about kappa_p, so a shared kappa_p would be a misspecification the sieve data can
refute. ``concentration`` (the sieve noise) is shared by all curves.

What the PSDs add: b enters the triaxial curves only through e_CS0 = e_cs_ref
exp(-a B_lambda), where it trades off against a and e_cs_ref; the sieve curves measure
B_lambda,end of each test directly, so they pin b, and then a (the spread of the
critical states between low and high p0). :func:`joint_identification` puts a number
on it (linearised contraction with and without the sieve curves).
This module imports JAX.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence

import numpy as np
import pymc as pm
import pytensor.tensor as pt

from .._jax import jax
from ..errors import DataError, SceneError
from ..evolution.laws import lambda_after_breakage
from ..psd.models import get_model
from .calibrate import build_model, informative_log_likelihood, size_grid
from .joint_spec import PSD_PRIORS, PsdAfterTests
from .priors import make_prior
from .sieve import class_probabilities, sieve_arrays, simulate_passing
from .triaxial import (TriaxialSpec, add_triaxial_results, contraction, fisher_groups,
                       make_simulator, posterior_mean, programme, sample_triaxial,
                       triaxial_block, triaxial_coords, triaxial_start)
from .triaxial.predictive import _thinned

__all__ = ["PSD_PRIORS", "PsdAfterTests", "build_joint_model", "calibrate_joint",
           "curve_tests", "joint_identification", "predict_psds"]


def curve_tests(curves, test_names: Sequence[str], source=None) -> np.ndarray:
    """Index into ``test_names`` of the test each curve was sieved after; -1 for the
    initial grading (the one curve without a ``test`` value)."""
    index = []
    for c in curves:
        test = c.metadata.get("test")
        if test is None:
            index.append(-1)
            continue
        test = str(test)
        if test not in test_names:
            raise DataError(f"sample '{c.sample}' names test '{test}', which is not in the "
                            f"triaxial programme {list(test_names)}", source, column="test")
        index.append(list(test_names).index(test))
    index = np.array(index, dtype=int)
    initial = [c.sample for c, i in zip(curves, index) if i < 0]
    if len(initial) != 1:
        raise DataError(f"the PSD file needs exactly one initial grading (a curve with an "
                        f"empty 'test' cell), found {initial or 'none'}", source, column="test")
    return index


def _check_dmax(arr, source) -> None:
    if not np.allclose(arr.dmax, arr.dmax[0], rtol=1e-12):
        raise DataError(f"the curves have different dmax {sorted(set(arr.dmax.tolist()))} mm; "
                        "B_lambda compares lambda_p of one dmax: give [psd_after_tests] "
                        "dmax_mm or a common dmax_mm column", source, column="dmax_mm")


def build_joint_model(prog, spec: TriaxialSpec, curves, psd: PsdAfterTests, source=None):
    """The joint PyMC model (module docstring) of a programme and its sieve curves.

    Returns ``(model, arrays)``: coords ``parameter``, ``test``, ``sample``, ``sieve``;
    deterministics ``b_lambda_end`` (test) and ``lambda_p`` (sample); and the
    :class:`~bayesgran.inference.sieve.SieveArrays` of the curves.
    """
    unknown = sorted(set(psd.priors) - set(PSD_PRIORS))
    if unknown:
        raise SceneError(f"priors {unknown} are not parameters of the sieve block "
                         f"{list(PSD_PRIORS)}", source, f"priors.{unknown[0]}")
    cal = psd.calibration_spec()
    _check_dmax(sieve_arrays(curves, cal.dmax_mm, cal.resolution, source), source)
    test_of = curve_tests(curves, prog.names, source)
    last = prog.mask.sum(axis=1) - 1
    initial = test_of < 0

    def joint_params(_model, _spec, priors, src):
        _, y = triaxial_block(prog, spec, src, b_lambda=True)
        b_end = pm.Deterministic("b_lambda_end", y[2][np.arange(last.size), last],
                                 dims="test")
        lambda_pi = make_prior("lambda_pi", priors["lambda_p"], None, src)
        final = lambda_after_breakage(lambda_pi, psd.lambda_pu, b_end[np.maximum(test_of, 0)])
        lambda_p = pm.Deterministic("lambda_p", pt.switch(initial, lambda_pi, final),
                                    dims="sample")
        kappa_p = make_prior("kappa_p", priors["kappa_p"], "sample", src)
        return {"lambda_p": lambda_p, "kappa_p": kappa_p}

    return build_model(curves, cal, source, joint_params, coords=triaxial_coords(prog, spec))


# --- results ---------------------------------------------------------------------------

def predict_psds(idata, arr, n_draws: int = 200, n_sizes: int = 100, seed: int = 0):
    """Posterior predictive sieve curves on the draws of the triaxial ``predictions``.

    The same evenly thinned draws as :func:`~bayesgran.inference.triaxial.predict_paths`
    with ``n_draws``. Returns an ``xarray.Dataset`` on dims ``draw`` (the thinned
    draws), ``sample`` (the curves) and ``size`` / ``sieve`` (mm): ``passing_model``,
    the Tong curve on a log-spaced size grid, and ``passing_rep``, a replicated sieve
    analysis (Dirichlet-multinomial, NaN where a curve has no such sieve).
    """
    import xarray as xr

    post = _thinned(idata.posterior[["lambda_p", "kappa_p", "concentration"]], n_draws,
                    dim="draw_sample")
    th = {k: post[k].transpose("draw_sample", "sample").values[..., None]
          for k in ("lambda_p", "kappa_p")}
    conc = post["concentration"].values[:, None]
    psd = get_model("tong")
    grid = size_grid(arr, n_sizes)
    dmax = arr.dmax[None, :, None]
    # the sieve block's class floor is its CalibrationSpec's default, one mass unit
    cp = class_probabilities(psd, th, arr.sieve_mm, dmax, arr.resolution)
    rep = np.where(arr.present[None], simulate_passing(cp, conc, arr.resolution, seed), np.nan)
    dims = ("draw", "sample")
    return xr.Dataset(
        {"passing_model": (dims + ("size",), psd.cdf(grid, th, dmax),
                           {"long_name": "model passing fraction", "units": "1"}),
         "passing_rep": (dims + ("sieve",), rep,
                         {"long_name": "replicated passing fraction", "units": "1"})},
        coords={"sample": list(arr.samples), "size": grid, "sieve": arr.sieve_mm})


def _psd_constant_data(arr, test_of: np.ndarray, prog, psd: PsdAfterTests):
    import xarray as xr

    tests = np.array(["" if i < 0 else prog.names[i] for i in test_of])
    ds = xr.Dataset(
        {"size_mm": (("sample", "sieve"), np.where(arr.present, arr.lower, np.nan),
                     {"long_name": "sieve aperture size", "units": "mm"}),
         "passing_obs": (("sample", "sieve"), arr.passing,
                         {"long_name": "observed passing fraction", "units": "1"}),
         "dmax": ("sample", arr.dmax, {"long_name": "largest particle size", "units": "mm"}),
         "curve_test": ("sample", tests,
                        {"long_name": "test sieved after ('' = initial grading)"})},
        coords={"sample": list(arr.samples), "sieve": arr.sieve_mm})
    ds.attrs.update(du=psd.du, lambda_pu=psd.lambda_pu, resolution=arr.resolution)
    return ds


def _lambda_information(arr, k: int, lambda_p: float, kappa_p: float,
                        concentration: float) -> float:
    """Fisher information of curve ``k`` about ln lambda_p, kappa_p profiled out.

    The multinomial information of the sieve classes, ``n J^T diag(1/p) J`` with
    ``J = dp / d(ln lambda_p, ln kappa_p)`` (central differences), divided by the
    Dirichlet-multinomial over-dispersion ``(n + c)/(1 + c)``, n = 1/resolution.
    """
    psd = get_model("tong")
    sizes = arr.lower[k][arr.present[k]]
    z0 = np.log([lambda_p, kappa_p])

    def probs(z):
        th = {"lambda_p": np.exp(z[0]), "kappa_p": np.exp(z[1])}
        return class_probabilities(psd, th, sizes, arr.dmax[k])

    h = 1e-6
    jac = np.stack([(probs(z0 + h * e) - probs(z0 - h * e)) / (2 * h) for e in np.eye(2)], 1)
    n = 1.0 / arr.resolution
    info = n * (1.0 + concentration) / (n + concentration) * (jac.T / probs(z0)) @ jac
    return float(info[0, 0] - info[0, 1] ** 2 / info[1, 1])


def joint_identification(idata, prog, spec: TriaxialSpec, arr, test_of: np.ndarray,
                         psd: PsdAfterTests) -> dict:
    """:func:`~bayesgran.inference.triaxial.identification` with the sieve curves.

    Two groups are added to the triaxial ones: "final PSDs" (the curves after the
    tests alone) and "all + final PSDs". A final curve of test t carries the
    information ``I_k`` (:func:`_lambda_information`, at the posterior means) about
    ln lambda_pc, so about the log constitutive parameters ``I_k g g^T`` with
    ``g = d ln lambda_pc / d ln theta = -(lambda_pi - lambda_pu) x dB_end/d theta x
    theta / lambda_pc`` (dB_end/d theta from the simulator's B_lambda channel);
    lambda_pi is taken as known (the initial curve pins it).
    """
    x = posterior_mean(idata, spec)
    _, _, jac = (np.asarray(a) for a in jax.jit(make_simulator(prog, spec, True))(x))
    groups = fisher_groups(idata, prog, spec, x, jac)
    post = idata.posterior
    mean = {k: post[k].mean(("chain", "draw")).values
            for k in ("lambda_p", "kappa_p", "concentration", "lambda_pi")}
    last = prog.mask.sum(axis=1) - 1
    f_psd = np.zeros_like(groups["all"])
    for k, t in enumerate(test_of):
        if t < 0:
            continue
        g = (-(float(mean["lambda_pi"]) - psd.lambda_pu) * jac[2, t, last[t]] * x
             / mean["lambda_p"][k])
        info = _lambda_information(arr, k, float(mean["lambda_p"][k]),
                                   float(mean["kappa_p"][k]), float(mean["concentration"]))
        f_psd += info * np.outer(g, g)
    groups["final PSDs"] = f_psd
    groups["all + final PSDs"] = groups["all"] + f_psd
    return contraction(idata, spec, groups)


def calibrate_joint(tests, isotropic, curves, spec: TriaxialSpec, psd: PsdAfterTests,
                    sampler, nuts_sampler: str = "pymc", predictive_draws: int = 200,
                    truth: Mapping[str, float] | None = None, source=None):
    """Calibrate the joint model (module docstring) of a programme and its sieve curves.

    Sampling and groups as :func:`~bayesgran.inference.triaxial.calibrate_triaxial`
    (Laplace start, dense mass matrix; ``prior``, ``predictions``, ``constant_data``),
    plus: ``lambda_pi``, ``kappa_p``, ``lambda_p`` (sample), ``b_lambda_end`` (test),
    ``concentration`` in the posterior; ``passing_model`` / ``passing_rep`` of
    :func:`predict_psds` in ``predictions``; the curves (``size_mm``, ``passing_obs``,
    ``dmax``, ``curve_test``) in ``constant_data``; ``identification`` from
    :func:`joint_identification`. ``posterior.attrs``: ``scene_kind = "triaxial"`` (the
    result is read by the triaxial report) and ``joint_blocks``.
    """
    prog = programme(tests, isotropic)
    model, arr = build_joint_model(prog, spec, curves, psd, source)
    idata = sample_triaxial(model, sampler, nuts_sampler, triaxial_start(prog, spec))
    informative_log_likelihood(idata, arr)
    add_triaxial_results(idata, model, prog, spec, sampler.random_seed, predictive_draws,
                         truth)
    pred = predict_psds(idata, arr, predictive_draws, seed=sampler.random_seed + 1)
    for name, value in pred.data_vars.items():
        idata.predictions[name] = value.expand_dims(chain=1)
    test_of = curve_tests(curves, prog.names, source)
    cd = _psd_constant_data(arr, test_of, prog, psd)
    for name, value in cd.data_vars.items():
        idata.constant_data[name] = value
    idata.constant_data.attrs.update(cd.attrs)
    ident = joint_identification(idata, prog, spec, arr, test_of, psd)
    idata.posterior.attrs.update(identification=json.dumps(ident),
                                 joint_blocks=json.dumps(["triaxial", "psd_after_tests"]),
                                 du=psd.du, lambda_pu=psd.lambda_pu)
    return idata
