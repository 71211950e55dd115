"""How to sample: :class:`SamplerSettings` (NUTS with PyMC or a JAX NUTS, or SMC).

PyMC, ArviZ and xarray are imported when a model is sampled, not with this module, so
reading a scene's ``[sampler]`` stays light.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..interrupt import stop_sampling

__all__ = ["SAMPLING_METHODS", "NUTS_SAMPLERS", "LAPLACE_FALLBACKS", "SamplerSettings",
           "ReusableNuts", "smc_sample_stats"]

SAMPLING_METHODS = ("nuts", "smc", "laplace")
"""``SamplerSettings.method``: NUTS (default), sequential Monte Carlo (``pm.sample_smc``:
gradient-free, copes with multimodal posteriors, estimates the log marginal likelihood),
or, for triaxial scenes only, the Laplace approximation corrected by PSIS
(:func:`~bayesgran.inference.laplace.laplace_psis`, run by
:func:`~bayesgran.inference.triaxial.sample_triaxial`)."""
NUTS_SAMPLERS = ("pymc", "numpyro", "blackjax")
"""``SamplerSettings.nuts_sampler``: PyMC's NUTS (default) or a JAX NUTS (the PyTensor
graph translated to JAX; needs ``pip install -e ".[constitutive]"``)."""
LAPLACE_FALLBACKS = ("nuts", "none")
"""``SamplerSettings.fallback``: where the Laplace approximation's Pareto k is above 0.7,
NUTS from the same start (default), or none: stop with ``pymc``'s ``SamplingError``
(a recovery study then records the replicate as refused, which measures the method
itself)."""


@dataclass(frozen=True)
class SamplerSettings:
    """Sampler settings of a calibration; ``random_seed`` makes a run reproducible.

    Parameters
    ----------
    draws : int
        Posterior draws per chain (NUTS) or particles per chain (SMC).
    tune : int
        NUTS tuning steps per chain (not used by SMC, whose stages tune themselves).
    chains, cores : int
        Independent chains, and processes running them.
    target_accept : float
        NUTS target acceptance rate (not used by SMC).
    random_seed : int
    progressbar : bool
    method : str
        ``"nuts"`` or ``"smc"`` (:data:`SAMPLING_METHODS`).
    nuts_sampler : str
        NUTS implementation, ``"pymc"``, ``"numpyro"`` or ``"blackjax"``
        (:data:`NUTS_SAMPLERS`); JAX is imported only for the latter two.
    fallback : str
        With ``method = "laplace"``: what runs where Pareto k > 0.7
        (:data:`LAPLACE_FALLBACKS`).
    """

    draws: int = 1000
    tune: int = 1000
    chains: int = 4
    cores: int = 2
    target_accept: float = 0.9
    random_seed: int = 2020
    progressbar: bool = True
    method: str = "nuts"
    nuts_sampler: str = "pymc"
    fallback: str = "nuts"

    def sample(self, model):
        """Sample ``model`` with these settings, pointwise log-likelihood stored.

        NUTS runs ``pm.sample`` (with ``nuts_sampler``); SMC runs ``pm.sample_smc`` and
        stores each chain's log marginal likelihood (see :func:`smc_sample_stats`).
        Once JAX is loaded in this process the chain processes are started with
        ``forkserver``: forking a process that runs JAX's threads can deadlock.
        """
        if self.method not in SAMPLING_METHODS:
            raise ValueError(f"method must be one of {SAMPLING_METHODS}, got {self.method!r}")
        if self.nuts_sampler not in NUTS_SAMPLERS:
            raise ValueError(f"nuts_sampler must be one of {NUTS_SAMPLERS}, "
                             f"got {self.nuts_sampler!r}")
        if self.method == "laplace":
            raise ValueError("method 'laplace' runs triaxial models (inference.triaxial."
                             "sample_triaxial); sample this one with 'nuts' or 'smc'")
        if self.method == "smc":
            return self._smc(model)
        return self._nuts(model)

    def _nuts(self, model):
        import sys

        import pymc as pm

        common = {"draws": self.draws, "tune": self.tune, "chains": self.chains,
                  "target_accept": self.target_accept, "random_seed": self.random_seed,
                  "progressbar": self.progressbar, "idata_kwargs": {"log_likelihood": True}}
        with model:
            if self.nuts_sampler == "pymc":
                idata = pm.sample(cores=self.cores, callback=stop_sampling, **common,
                                  mp_ctx="forkserver" if "jax" in sys.modules else None)
            else:  # one CPU device: chains one after the other (numpyro) or vmapped
                method = "sequential" if self.nuts_sampler == "numpyro" else "vectorized"
                idata = pm.sample(nuts_sampler=self.nuts_sampler,
                                  nuts_sampler_kwargs={"chain_method": method}, **common)
        idata.sample_stats.attrs["sampler"] = f"nuts ({self.nuts_sampler})"
        return idata

    def _smc(self, model):
        import sys

        import pymc as pm

        from .._arviz import az

        with model:
            idata = pm.sample_smc(draws=self.draws, chains=self.chains, cores=self.cores,
                                  random_seed=self.random_seed, progressbar=self.progressbar,
                                  idata_kwargs={"log_likelihood": True},
                                  mp_ctx="forkserver" if "jax" in sys.modules else None)
        stats = smc_sample_stats(idata.sample_stats, idata.posterior.sizes["chain"])
        lml = stats["log_marginal_likelihood"].values
        idata.posterior.attrs.update(
            log_marginal_likelihood_mean=float(lml.mean()),
            log_marginal_likelihood_sd=float(lml.std(ddof=1)) if lml.size > 1 else np.nan)
        return az.InferenceData(**{g: idata[g] for g in idata.groups() if g != "sample_stats"},
                                sample_stats=stats)


class ReusableNuts:
    """PyMC's NUTS on one model whose data (``pm.Data``) change between runs, with its
    log-density and gradient compiled once.

    ``pm.sample`` compiles the model's ``logp`` and ``dlogp`` on every call (1.7 s of a
    3-parameter sieve model's 7.7 s, the log-likelihood and the predictive groups most
    of the rest); a study that calibrates many data sets of one design pays that once
    here. For the same data and settings the draws are those of
    :meth:`SamplerSettings.sample` (the same seeds, jittered start and adaptation);
    the result holds ``posterior`` and ``sample_stats`` only, no log-likelihood.

    Parameters
    ----------
    model : pymc.Model
        A model with only continuous free variables.
    """

    def __init__(self, model):
        self.model = model
        self._logp_dlogp = model.logp_dlogp_function(ravel_inputs=True)
        self._logp_dlogp.trust_input = True

    def _logp(self, point) -> float:
        from pymc.blocking import DictToArrayBijection

        return self._logp_dlogp([DictToArrayBijection.map(point).data], extra_vars={})[0]

    def sample(self, settings: SamplerSettings, data=None):
        """NUTS draws of the model with ``data`` (name -> array, for ``pm.set_data``)
        set first, as ``settings`` say (``method = "nuts"`` with the PyMC sampler)."""
        import pymc as pm
        from pymc.blocking import DictToArrayBijection
        from pymc.sampling.mcmc import _init_jitter
        from pymc.step_methods.hmc.quadpotential import QuadPotentialDiagAdapt
        from pymc.util import get_random_generator

        if (settings.method, settings.nuts_sampler) != ("nuts", "pymc"):
            raise ValueError("ReusableNuts runs PyMC's NUTS; sample method "
                             f"{settings.method!r} ({settings.nuts_sampler}) with "
                             "SamplerSettings.sample")
        if data:
            pm.set_data(data, model=self.model)
        # the seeds, start and potential of pm.sample's init_nuts("jitter+adapt_diag")
        rngs = get_random_generator(settings.random_seed).spawn(settings.chains)
        seeds = [rng.integers(2**30) for rng in rngs]
        starts = _init_jitter(self.model, None, seeds=seeds, jitter=True,
                              jitter_max_retries=10, logp_fn=self._logp)
        flat = np.array([DictToArrayBijection.map(p).data for p in starts])
        potential = QuadPotentialDiagAdapt(flat.shape[1], flat.mean(axis=0),
                                           np.ones(flat.shape[1]), 10, rng=seeds[0])
        names = {v.name for v in self.model.value_vars}
        with self.model:
            step = pm.NUTS(potential=potential, rng=seeds[0], initial_point=starts[0],
                           logp_dlogp_func=self._logp_dlogp,
                           target_accept=settings.target_accept)
            idata = pm.sample(draws=settings.draws, tune=settings.tune,
                              chains=settings.chains, cores=1, step=step,
                              initvals=[{k: v for k, v in p.items() if k in names}
                                        for p in starts],
                              random_seed=settings.random_seed, callback=stop_sampling,
                              progressbar=settings.progressbar,
                              compute_convergence_checks=False,
                              idata_kwargs={"log_likelihood": False})
        idata.sample_stats.attrs["sampler"] = "nuts (pymc)"
        return idata


def _per_chain(values, chains: int) -> list[np.ndarray]:
    """One float array per chain of an SMC stage-wise stat. PyMC stores it (chain, stage)
    when every chain took the same number of stages, else as one (1, chain) row of lists."""
    rows = values if values.shape[0] == chains else values[0]
    return [np.asarray(row, dtype=float).ravel() for row in rows]


def _attrs(long_name, units):
    return {"long_name": long_name, "units": units}


def smc_sample_stats(stats, chains: int):
    """The ``sample_stats`` of ``pm.sample_smc`` as plain arrays on dim ``chain``.

    PyMC keeps SMC's stats per tempering stage in object arrays (which NetCDF cannot
    store); kept here: ``log_marginal_likelihood`` of each chain (the value at its last
    stage, beta = 1; natural log, the density's units cancel in Bayes factors), the
    number of stages ``smc_stages`` and the acceptance rate of the last stage
    (``stats`` and the result: ``xarray.Dataset``).
    """
    import xarray as xr

    lml = _per_chain(stats["log_marginal_likelihood"].values, chains)
    out = xr.Dataset(
        {"log_marginal_likelihood": ("chain", [row[-1] for row in lml],
                                     _attrs("log marginal likelihood (SMC)", "1")),
         "smc_stages": ("chain", [row.size for row in lml],
                        _attrs("tempering stages", "count"))},
        coords={"chain": np.arange(chains)})
    for name in ("accept_rate", "mean_accept_rate"):
        if name in stats:
            out["final_accept_rate"] = ("chain", [r[-1] for r in _per_chain(
                stats[name].values, chains)], _attrs("acceptance rate, last stage", "1"))
    out.attrs.update({k: v for k, v in stats.attrs.items() if not k.startswith("_")})
    out.attrs.update(sampler="smc", draws=int(stats.attrs["_n_draws"]),
                     sampling_time=float(stats.attrs["_t_sampling"]))
    return out
