"""Sampling: the Laplace start, the dense mass matrix and NUTS (PyMC or numpyro).

Part of :mod:`bayesgran.inference.triaxial` (see its docstring for the model)."""

from __future__ import annotations

from collections.abc import Mapping

from ..._jax import jnp
import numpy as np
import pymc as pm
from pymc.exceptions import SamplingError

from ...errors import SceneError
from ...interrupt import stop_sampling
from ..triaxial_spec import NUTS_SAMPLERS, TRIAXIAL_METHODS
from ..laplace import PARETO_K_MAX, laplace_psis, laplace_start
from .op import failure_counts


class CountingNUTS(pm.NUTS):
    """PyMC NUTS that adds, per draw, the simulations run and failed in its trajectory
    (``sample_stats.simulations``, ``sample_stats.simulation_failures``)."""

    stats_dtypes_shapes = {**pm.NUTS.stats_dtypes_shapes,
                           "simulations": (np.int64, []),
                           "simulation_failures": (np.int64, [])}

    def astep(self, q0):
        before = failure_counts()
        q, stats = super().astep(q0)
        after = failure_counts()
        stats[0]["simulations"] = after["simulations"] - before["simulations"]
        stats[0]["simulation_failures"] = after["failures"] - before["failures"]
        return q, stats


def sample_triaxial(model, sampler, nuts_sampler: str = "pymc",
                    start_values: Mapping[str, float] | None = None,
                    chain_method: str = "sequential"):
    """Sample ``model`` with :class:`~bayesgran.inference.sampler.SamplerSettings`.

    ``sampler.method`` (:data:`~bayesgran.inference.triaxial_spec.TRIAXIAL_METHODS`):
    ``"nuts"``, or ``"laplace"``: :func:`~bayesgran.inference.laplace.laplace_psis`
    from the same start, and NUTS only where its Pareto k exceeds 0.7
    (``sample_stats.attrs["method"]`` says which ran, with ``pareto_k``), or, with
    ``sampler.fallback = "none"``, ``pymc.exceptions.SamplingError`` there.
    Both samplers start from :func:`laplace_start` with a dense mass matrix: the
    parameters of this model are strongly correlated (e.g. N and lam, H0 and G0), and
    a diagonal mass matrix needs trajectories of 256 leapfrog steps or more (measured
    on the rockfill programme), against ~2^3-2^4 with the dense one. PyMC: the dense
    matrix keeps adapting during tuning; numpyro: the Laplace covariance kept fixed
    (see ``_numpyro_kwargs``); its ``chain_method``: ``"sequential"`` (one chain after
    the other) or ``"vectorized"`` (all chains in one vmapped JAX call).
    Returns InferenceData with the pointwise log-likelihood and the simulation
    counts: per kept draw in ``sample_stats`` (``"pymc"`` only) and, for every
    sampler, ``simulations_total`` / ``simulation_failures_total`` in
    ``sample_stats.attrs`` (the Laplace start, tuning and draws of every chain).
    """
    import time
    import warnings

    from pymc.step_methods.hmc.quadpotential import QuadPotentialFullAdapt

    if nuts_sampler not in NUTS_SAMPLERS:
        hint = (" (blackjax: PyMC 5.28 cannot pass it the Laplace mass matrix, see "
                "bayesgran.inference.triaxial_spec.NUTS_SAMPLERS)"
                if nuts_sampler == "blackjax" else "")
        raise SceneError(f"nuts_sampler must be one of {NUTS_SAMPLERS}, got "
                         f"{nuts_sampler!r}{hint}", key="triaxial.nuts_sampler")
    common = {"draws": sampler.draws, "tune": sampler.tune, "chains": sampler.chains,
              "random_seed": sampler.random_seed, "progressbar": sampler.progressbar,
              "idata_kwargs": {"log_likelihood": True}}
    if sampler.method not in TRIAXIAL_METHODS:
        raise SceneError(f"[sampler] method must be one of {TRIAXIAL_METHODS} for a "
                         f"triaxial scene, got {sampler.method!r}", key="sampler.method")
    before = failure_counts()
    with model:
        clock = time.perf_counter()
        laplace = laplace_start(model, sampler.chains, sampler.random_seed,
                                start_values=start_values)
        starts, mode, cov, start_info = laplace
        start_info["start_seconds"] = round(time.perf_counter() - clock, 2)
        method = f"nuts ({nuts_sampler})"
        if sampler.method == "laplace":
            idata, start_info = laplace_psis(model, sampler, laplace=laplace)
            if idata is not None:
                _record(idata, "laplace + psis", "", start_info, before)
                return idata
            reason = (f"the Laplace approximation's Pareto k {start_info['pareto_k']:.2f} "
                      f"> {PARETO_K_MAX}")
            if sampler.fallback == "none":
                raise SamplingError(f"{reason} (importance-sampling ESS "
                                    f"{start_info['importance_ess']:.0f} of "
                                    f"{start_info['proposals']}), and [sampler] fallback = "
                                    "\"none\": no draws")
            method = f"nuts ({nuts_sampler}): {reason}"
        if nuts_sampler == "pymc":
            with warnings.catch_warnings():   # "QuadPotentialFullAdapt is experimental"
                warnings.simplefilter("ignore", UserWarning)
                potential = QuadPotentialFullAdapt(mode.size, mode, cov, 10)
            step = CountingNUTS(target_accept=sampler.target_accept, potential=potential)
            idata = pm.sample(step=step, cores=sampler.cores, mp_ctx="forkserver",
                              initvals=starts, discard_tuned_samples=False,
                              callback=stop_sampling, **common)
            chains_total = {k: int(idata.warmup_sample_stats[k].sum()
                                   + idata.sample_stats[k].sum())
                            for k in ("simulations", "simulation_failures")}
            idata = _drop_warmup(idata)
        else:
            idata = pm.sample(nuts_sampler=nuts_sampler,
                              nuts_sampler_kwargs=_numpyro_kwargs(cov, chain_method),
                              target_accept=sampler.target_accept, initvals=starts,
                              **common)
    # the start runs in this process; PyMC's chains in processes of their own when
    # there is more than one core for them (counted per draw), else in this one, like
    # the JAX samplers'
    chains_counted = (chains_total if nuts_sampler == "pymc" and
                      min(sampler.cores, sampler.chains) > 1 else None)
    _record(idata, method, nuts_sampler, start_info, before, chains_counted)
    return idata


def _record(idata, method: str, nuts_sampler: str, info, before,
            chains_total=None) -> None:
    """The method (and NUTS implementation, "" for none), the start's information and
    the simulations of the run (this process's since ``before``, plus the chain
    processes' ``chains_total``) in ``sample_stats.attrs``."""
    after = failure_counts()
    counted = {"simulations": after["simulations"] - before["simulations"],
               "simulation_failures": after["failures"] - before["failures"]}
    if chains_total is not None:
        counted = {k: counted[k] + chains_total[k] for k in counted}
    idata.sample_stats.attrs.update(
        method=method, nuts_sampler=nuts_sampler, **info,
        simulations_total=counted["simulations"],
        simulation_failures_total=counted["simulation_failures"])


def _numpyro_kwargs(cov, chain_method: str = "sequential"):
    """numpyro settings: the Laplace ``cov`` as a fixed dense mass matrix (only the step
    size is tuned), and the chains start exactly at their Laplace draws.

    Measured on the rockfill programme (13 unconstrained parameters):

    - starting from the identity, the first tuning draws ran at the maximum tree depth
      (1023 leapfrog steps of ~15-25 ms each);
    - PyMC's JAX path adds U(-1, 1) to every unconstrained coordinate of ``initvals``
      unless ``jitter=False``: hundreds of posterior sds here (step size 2.6e-6 after
      the first tuning draw, then tree depth 10 on every draw);
    - numpyro's windowed dense adaptation replaces ``cov`` by the sample covariance of
      each window: with 100 tuning draws the step size went from 0.4-0.6 (7-15 leapfrog
      steps, Laplace matrix) to 0.046 (63 steps) after the last window, and 4 chains of
      400 + 400 had not finished after 37 CPU minutes; PyMC's 4 chains sampled in
      878 s on 2 cores (its adaptation keeps the Laplace matrix as a prior of
      weight 10).

    ``chain_method``: ``"sequential"`` runs the chains one after the other (one
    compilation, no extra devices), ``"vectorized"`` all of them in one vmapped call.
    """
    if chain_method not in ("sequential", "vectorized"):
        raise ValueError("chain_method must be 'sequential' or 'vectorized', got "
                         f"{chain_method!r}")
    return {"chain_method": chain_method, "jitter": False,
            "nuts_kwargs": {"dense_mass": True, "inverse_mass_matrix": jnp.asarray(cov),
                            "adapt_mass_matrix": False}}


def _drop_warmup(idata):
    from ..._arviz import az

    return az.InferenceData(**{g: idata[g] for g in idata.groups()
                               if not g.startswith("warmup")})
