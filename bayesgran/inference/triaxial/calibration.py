"""The calibration as a whole: :func:`calibrate_triaxial` and the results it adds.

Part of :mod:`bayesgran.inference.triaxial` (see its docstring for the model)."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import pymc as pm

from ..lcl import LCL_REFERENCE
from ..ou_scale import per_root_ell_name
from ..triaxial_spec import NOISE, NOISE_PARAMETERS, TriaxialSpec
from .identification import identification
from .model import build_triaxial_model, lcl_reference, triaxial_start
from .predictive import predict_paths
from .programme import Programme, programme
from .sampling import sample_triaxial


def _constant_data(prog: Programme, scales: np.ndarray):
    """The programme; ``scales`` (2, tests): the posterior-mean noise scales (largest
    |model| over the recorded points) of q and the second channel."""
    import xarray as xr

    ds = xr.Dataset(
        {"p0": ("test", prog.p0), "e_init": ("test", prog.e_init),
         "e_shear": ("test", prog.e_shear),
         "drained": ("test", prog.drained.astype(np.int8)),
         "axial_strain": ("test", prog.axial_strain),
         "e1_obs": (("test", "point"), prog.e1),
         "mask": (("test", "point"), prog.mask.astype(np.int8)),
         "q_kPa": (("test", "point"), prog.q), "second": (("test", "point"), prog.second),
         "scale_q": ("test", scales[0]), "scale_second": ("test", scales[1])},
        coords={"test": list(prog.names)})
    if prog.iso_names:
        ds = ds.assign(iso_e_init=("iso_test", prog.iso_e_init),
                       iso_p_kPa=(("iso_test", "iso_point"), prog.iso_p),
                       iso_e=(("iso_test", "iso_point"), prog.iso_e),
                       iso_mask=(("iso_test", "iso_point"), prog.iso_mask.astype(np.int8)))
        ds = ds.assign_coords(iso_test=list(prog.iso_names))
    if prog.oed_names:
        oed, unload = ("oed_test", "oed_point"), ("oed_test", "oed_unload_point")
        ds = ds.assign(oed_sigma_v_kPa=(oed, prog.oed_sigma_v, {"units": "kPa"}),
                       oed_e=(oed, prog.oed_e), oed_mask=(oed, prog.oed_mask.astype(np.int8)),
                       oed_unload_sigma_v_kPa=(unload, prog.oed_unload_sigma_v,
                                               {"units": "kPa"}),
                       oed_unload_e=(unload, prog.oed_unload_e),
                       oed_unload_mask=(unload, prog.oed_unload_mask.astype(np.int8)))
        ds = ds.assign_coords(oed_test=list(prog.oed_names))
        ds["oed_unload_e"].attrs["long_name"] = ("void ratio of the unloading branch (not in "
                                                 "the likelihood: no unloading law)")
    ds["second"].attrs["long_name"] = "eps_v (drained, -) or u (undrained, kPa)"
    ds["scale_q"].attrs.update(units="kPa", long_name="posterior mean of the noise scale "
                               "(largest |model q| over the recorded points)")
    ds["scale_second"].attrs["long_name"] = ("posterior mean of the noise scale (largest "
                                             "|model eps_v or u| over the recorded points)")
    return ds


def calibrate_triaxial(tests, isotropic, spec: TriaxialSpec, sampler,
                       nuts_sampler: str = "pymc", predictive_draws: int = 200,
                       truth: Mapping[str, float] | None = None, source=None, oedometer=()):
    """Calibrate the programme; InferenceData with prior, predictions and the programme.

    Groups added to the sampler's: ``prior`` (the parameters' prior draws, for the
    posterior/prior contraction), ``predictions`` (:func:`predict_paths`, dims chain=1,
    draw, test, step) and ``constant_data`` (the programme). Posterior attrs: the
    fixed values, the integrator settings, ``residuals``, ``k0``, ``test_effects`` (0/1),
    the truth when given
    and :func:`identification` (JSON).
    """
    import json

    prog = programme(tests, isotropic, oedometer)
    model = build_triaxial_model(prog, spec, source)
    idata = sample_triaxial(model, sampler, nuts_sampler, triaxial_start(prog, spec))
    add_triaxial_results(idata, model, prog, spec, sampler.random_seed, predictive_draws,
                         truth)
    idata.posterior.attrs["identification"] = json.dumps(identification(idata, prog, spec))
    return idata


def add_triaxial_results(idata, model, prog: Programme, spec: TriaxialSpec, random_seed: int,
                         predictive_draws: int = 200,
                         truth: Mapping[str, float] | None = None) -> None:
    """Add to a sampled ``idata`` the ``prior``, ``predictions`` and ``constant_data``
    groups and the posterior attrs of :func:`calibrate_triaxial` (but ``identification``),
    in place; ``model`` is the sampled model (the triaxial block of a joint one too)."""
    import json
    import warnings

    names = [*spec.free_in_order, *(v for v in (LCL_REFERENCE, *NOISE_PARAMETERS)
                                    if v in model.named_vars)]
    with model, warnings.catch_warnings():
        # "The effect of Potentials ... is ignored": wanted here, the contraction is
        # against the priors as written (the potentials only flag failed simulations)
        warnings.filterwarnings("ignore", "The effect of Potentials", UserWarning)
        prior = pm.sample_prior_predictive(draws=2000, var_names=names,
                                           random_seed=random_seed)
    idata.extend(prior)
    pred = predict_paths(idata, prog, spec, n_draws=predictive_draws)
    scales = np.stack([pred["scale_q"].mean("sample").values,
                       pred["scale_second"].mean("sample").values])
    pred = pred.rename_dims(sample="draw")
    pred = pred.assign({k: pred[k].expand_dims(chain=1) for k in pred.data_vars
                        if "draw" in pred[k].dims})
    idata.add_groups(predictions=pred, constant_data=_constant_data(prog, scales))
    idata.posterior.attrs.update(
        scene_kind="triaxial", fixed=json.dumps(dict(spec.fixed)),
        free=json.dumps(list(spec.free_in_order)), rtol=spec.rtol, atol=spec.atol,
        max_steps=spec.max_steps, scheme="adaptive Dormand-Prince 5(4)",
        residuals=spec.residuals, k0=spec.k0_label, test_effects=int(spec.test_effects),
        truth=json.dumps(dict(truth)) if truth else "")
    p_ref = lcl_reference(prog, spec)
    if p_ref is not None:
        idata.posterior.attrs.update(p_lcl_ref_kPa=p_ref)
    sampled = sampled_as(model, p_ref)
    if sampled:
        idata.posterior.attrs.update(sampled_as=json.dumps(sampled))


def sampled_as(model, p_ref: float | None) -> dict[str, str]:
    """The parameters of a triaxial ``model`` sampled through another quantity: N as
    ``e_lcl_ref`` where ``p_ref`` (kPa) is not None (:mod:`~bayesgran.inference.lcl`), a
    residual sd as ``<sd>_per_root_ell`` (:mod:`~bayesgran.inference.ou_scale`)."""
    out = {n: per_root_ell_name(n) for n in NOISE.values()
           if per_root_ell_name(n) in model.named_vars}
    return out | ({"N": LCL_REFERENCE} if p_ref is not None else {})
