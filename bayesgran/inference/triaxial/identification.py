"""Which tests identify which parameter: linearised Fisher information and contraction.

Part of :mod:`bayesgran.inference.triaxial` (see its docstring for the model)."""

from __future__ import annotations

from collections.abc import Mapping

from ..._jax import jax, jnp
import numpy as np

from ...constitutive import model as cm
from ..residuals import ar1_conditional
from ..triaxial_spec import CORRELATION, TriaxialSpec
from .model import channel_scales, oedometer_k0
from .programme import Programme
from .simulator import _full_theta, make_forward, make_simulator


def identification(idata, prog: Programme, spec: TriaxialSpec) -> dict:
    """Linearised posterior/prior contraction of each free parameter, per test group.

    At the posterior mean, the Fisher information of a group of tests is
    ``F = sum J^T J / sd^2`` over its points (``J`` from the simulator's Jacobian, sd
    from the noise model at the posterior mean noise), in log parameters (all 12 are
    positive). With the prior's variance of each log parameter (from the ``prior``
    group) as a diagonal Gaussian prior, the contraction is
    ``1 - var_(prior + F) / var_prior`` per parameter: 1 when that group alone pins
    the parameter down, 0 when it says nothing about it. Groups: every test, all
    drained, all undrained, the isotropic tests and everything ("all"), whose row can
    be checked against the sampled posterior (``posterior_log_contraction``).
    Returns a JSON-able dict: ``parameters``, ``groups``, ``contraction`` (groups x
    parameters) and ``posterior_log_contraction``.
    """
    x = posterior_mean(idata, spec)
    _, _, jac = (np.asarray(a) for a in jax.jit(make_simulator(prog, spec))(x))
    return contraction(idata, spec, fisher_groups(idata, prog, spec, x, jac))


def posterior_mean(idata, spec: TriaxialSpec) -> np.ndarray:
    """The posterior mean of the free parameters, in :attr:`TriaxialSpec.free_in_order`."""
    return np.array([float(idata.posterior[n].mean()) for n in spec.free_in_order])


def fisher_groups(idata, prog: Programme, spec: TriaxialSpec, x: np.ndarray,
                  jac: np.ndarray) -> dict[str, np.ndarray]:
    """Fisher information in log parameters of each test group of :func:`identification`.

    ``x``: the free parameters, ``jac``: the simulator's Jacobian there (its first two
    channels are used). The noise sds are the posterior-mean sigmas times the model's
    scales at ``x`` (held fixed: their dependence on the parameters is left out); with
    ``"ar1"`` residuals the Jacobian is whitened by the AR(1) conditionals at the
    posterior-mean correlation lengths (``J_i - phi_i J_(i-1)`` over
    ``sd sqrt(1 - phi_i^2)``, the exact ``J^T Sigma^-1 J`` of the OU covariance).
    Groups: every test, all drained, all undrained, "isotropic" and "oedometer" (with
    such tests), "all" last. Returns group name -> (n_free, n_free).
    """
    post = idata.posterior
    y, _ = (np.asarray(a) for a in jax.jit(make_forward(prog, spec))(x))
    scales = channel_scales(y, prog.mask)
    sd_second = np.where(prog.drained, _mean(post, "sigma_eps_v"), _mean(post, "sigma_u"))
    sd = np.stack([_mean(post, "sigma_q") * scales[0], sd_second * scales[1]])   # (2, tests)
    white = _whitened(jac[:2] * x, prog, spec, post) / sd[:, :, None, None]
    white = white * prog.mask[None, :, :, None]
    fisher = np.einsum("ctpi,ctpj->tij", white, white)
    groups = {name: fisher[i] for i, name in enumerate(prog.names)}
    groups["all drained"] = fisher[prog.drained].sum(axis=0)
    groups["all undrained"] = fisher[~prog.drained].sum(axis=0)
    compression = _compression_fisher(prog, spec, post, x)
    groups.update(compression)
    groups["all"] = fisher.sum(axis=0) + sum(compression.values(), np.zeros_like(fisher[0]))
    return groups


def _whitened(jac_log: np.ndarray, prog: Programme, spec: TriaxialSpec, post) -> np.ndarray:
    """``jac_log`` (2, tests, points, n_free) through the AR(1) conditionals (unit sd)."""
    if spec.residuals != "ar1":
        return jac_log
    ell = np.stack([np.full(len(prog.names), _mean(post, CORRELATION["q"], 1.0)),
                    np.where(prog.drained, _mean(post, CORRELATION["eps_v"], 1.0),
                             _mean(post, CORRELATION["u"], 1.0))])
    d_e1 = np.diff(prog.e1, axis=1, prepend=prog.e1[:, :1])
    first = ~prog.mask.copy()                         # padded points: no conditional
    first[:, 0] = True
    prev = np.concatenate([jac_log[:, :, :1], jac_log[:, :, :-1]], axis=2)
    shift, factor = ar1_conditional(prev, d_e1[None, :, :, None], first[None, :, :, None],
                                    ell[:, :, None, None])
    return (jac_log - shift) / factor


def _mean(post, name, missing=np.inf):
    return float(post[name].mean()) if name in post else missing


def _compression_fisher(prog: Programme, spec: TriaxialSpec, post, x) -> dict:
    """Fisher information of the isotropic and the oedometer tests (log parameters)."""
    out = {}
    log_x = jnp.log(jnp.asarray(x))
    if prog.iso_names:
        p, _, e_init = (jnp.asarray(a) for a in prog.iso_points())

        def e_iso(lx):
            th = _full_theta(jnp.exp(lx), spec)
            return cm.icl_void_ratio(p, cm.icl_pressure(e_init, th.N, th.lam, jnp), th.N,
                                     th.lam, jnp)

        out["isotropic"] = e_iso
    if prog.oed_names:
        sv, _, sv_anchor, e_anchor = (jnp.asarray(a) for a in prog.oed_points())

        def e_oed(lx):
            th = _full_theta(jnp.exp(lx), spec)
            k0 = oedometer_k0({"M": th.M}, spec, jnp)
            return cm.oedometer_void_ratio(sv, sv_anchor, e_anchor, k0, th.N, th.lam, jnp)

        out["oedometer"] = e_oed
    fisher = {}
    for name, e_model in out.items():
        jac = np.asarray(jax.jacfwd(e_model)(log_x))
        fisher[name] = jac.T @ jac / _mean(post, "sigma_e") ** 2
    return fisher


def contraction(idata, spec: TriaxialSpec, groups: Mapping[str, np.ndarray]) -> dict:
    """The JSON-able contraction table of :func:`identification` for Fisher ``groups``."""
    post = idata.posterior
    free = list(spec.free_in_order)
    prior_var = np.array([np.var(np.log(idata.prior[n].values)) for n in free])
    table = {}
    for name, f in groups.items():
        cov = np.linalg.inv(np.diag(1.0 / prior_var) + f)
        table[name] = (1.0 - np.diag(cov) / prior_var).tolist()
    post_var = np.array([np.var(np.log(post[n].values)) for n in free])
    return {"parameters": free, "groups": list(groups), "at": "posterior mean",
            "contraction": [table[g] for g in groups],
            "posterior_log_contraction": (1.0 - post_var / prior_var).tolist()}
