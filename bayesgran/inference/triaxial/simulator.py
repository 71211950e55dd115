"""The JAX simulator of a programme and its Jacobian: :func:`make_forward`, :func:`make_simulator`.

Part of :mod:`bayesgran.inference.triaxial` (see its docstring for the model)."""

from __future__ import annotations

from ..._jax import jax, jnp
import numpy as np

from ...constitutive import model as cm
from ...constitutive.adaptive import simulate_programme_adaptive
from ..triaxial_spec import TriaxialSpec
from .programme import Programme


def _full_theta(x, spec: TriaxialSpec):
    # scatter into one vector: building Params from Python constants for the fixed
    # parameters makes jacfwd through the adaptive loop ~8x slower (measured)
    base = jnp.asarray([spec.fixed.get(n, 0.0) for n in cm.PARAM_NAMES], dtype=jnp.float64)
    idx = np.array([cm.PARAM_NAMES.index(n) for n in spec.free_in_order])
    return cm.Params(*base.at[idx].set(x))


def initial_void_ratios(prog: Programme, theta, xp=jnp):
    """(e_init, possible) of every test at the parameters ``theta`` (a Params).

    e_init as given, or :func:`~bayesgran.constitutive.model.initial_void_ratio` of
    e_shear at p0 for the tests that gave e_shear; ``possible`` is False where that
    state lies on or above the LCL (e_init is then replaced by e_shear, finite, and the
    simulation is flagged as failed).
    """
    e_given = xp.asarray(prog.e_given)
    if not prog.from_shear.any():
        return e_given, np.ones(len(prog.names), bool)
    from_shear = np.asarray(prog.from_shear)
    e_inv = cm.initial_void_ratio(e_given, xp.asarray(prog.p0), theta.N, theta.lam, xp)
    margin = cm.lcl_margin(e_given, xp.asarray(prog.p0), theta.N, theta.lam, xp)
    possible = xp.logical_or(~from_shear, margin > 0.0)
    return xp.where(xp.logical_and(from_shear, possible), e_inv, e_given), possible


def _simulate(prog: Programme, spec: TriaxialSpec, theta, e1, gradient="forward"):
    """The adaptive paths of the programme at ``theta`` (a Params), output at ``e1``
    (tests x points), with status 3 where the initial state is impossible; gradient:
    the derivative mode of :func:`simulate_programme_adaptive`."""
    e_init, possible = initial_void_ratios(prog, theta, jnp)
    r = simulate_programme_adaptive(theta, prog.p0, e_init, prog.axial_strain, prog.drained,
                                    e1_eval=e1, rtol=spec.rtol, atol=spec.atol,
                                    max_steps=spec.max_steps, gradient=gradient)
    return r._replace(status=jnp.where(possible, r.status, 3))


def make_forward(prog: Programme, spec: TriaxialSpec, b_lambda: bool = False,
                 gradient: str = "forward"):
    """The JAX function ``x -> (y, status)`` of the free parameters ``x``, differentiable
    in forward mode (``gradient="forward"``) or reverse mode (``"reverse"``: the discrete
    adjoint of :mod:`bayesgran.constitutive.adaptive`).

    ``y`` (2, tests, points): q (kPa) and the second channel (eps_v, or u in kPa) at
    the recorded axial strains, by the adaptive scheme of ``spec``; with ``b_lambda``,
    (3, tests, points) with the breakage index B_lambda (T8.15, -) as third channel
    (for likelihoods of the PSD after a test, :mod:`bayesgran.inference.joint`).
    ``status`` (tests,): 0 for a finished simulation (see
    :mod:`bayesgran.constitutive.adaptive`), 3 where e_shear is on or above the LCL
    at p0 for these N and lambda.
    """
    drained, e1 = jnp.asarray(prog.drained), jnp.asarray(prog.e1)

    def forward(x):
        theta = _full_theta(x, spec)
        r = _simulate(prog, spec, theta, e1, gradient)
        channels = [r.q, jnp.where(drained[:, None], r.eps_v, r.u)]
        if b_lambda:
            channels.append(cm.breakage_index(r.w_p, theta.b, jnp))
        return jnp.stack(channels), r.status

    return forward


def _flagged(y, status):
    """``(y, failed)``: y with non-finite entries set to 0, and the number of tests whose
    simulation failed (at least 1 where y is not finite; 0 when all is well)."""
    bad = status != 0
    ok = ~jnp.any(bad) & jnp.all(jnp.isfinite(y))
    failed = jnp.where(ok, 0.0, jnp.maximum(jnp.sum(bad), 1).astype(jnp.float64))
    return jnp.where(jnp.isfinite(y), y, 0.0), failed


def make_value(prog: Programme, spec: TriaxialSpec, b_lambda: bool = False):
    """The JAX function ``x -> (y, failed)`` (no derivative): ``y`` as in
    :func:`make_forward` (non-finite entries 0), ``failed`` the number of tests whose
    simulation failed (float; the likelihood is -inf where it is > 0)."""
    forward = make_forward(prog, spec, b_lambda)

    def value(x):
        return _flagged(*forward(x))

    return value


def make_reverse_value(prog: Programme, spec: TriaxialSpec, b_lambda: bool = False):
    """:func:`make_value` differentiable in reverse mode (``jax.vjp``, ``jax.grad``):
    the discrete adjoint, whose cost does not grow with the number of free parameters
    (value and ``J^T g`` about 5x the forward programme on the rockfill programme,
    against 8x for ``J`` by forward mode). The cotangent of x is 0 where a simulation
    failed, and its non-finite entries 0 (as :func:`make_simulator`'s ``J``). Its
    value alone costs more than :func:`make_value`'s (the forward pass records its
    steps for the adjoint)."""
    forward = make_forward(prog, spec, b_lambda, gradient="reverse")

    def flagged(x):
        return _flagged(*forward(x))

    @jax.custom_vjp
    def value(x):
        return flagged(x)

    def fwd(x):
        out, pull = jax.vjp(flagged, x)
        return out, (pull, out[1])

    def bwd(res, cts):
        pull, failed = res
        grad = pull((cts[0], jnp.zeros_like(failed)))[0]
        return (jnp.where((failed == 0) & jnp.isfinite(grad), grad, 0.0),)

    value.defvjp(fwd, bwd)
    return value


def make_vjp(prog: Programme, spec: TriaxialSpec, b_lambda: bool = False):
    """The JAX function ``(x, g) -> J^T g`` (n_free,) of :func:`make_value`'s ``y`` by
    :func:`make_reverse_value`."""
    value = make_reverse_value(prog, spec, b_lambda)

    def vjp(x, g):
        (_, failed), pull = jax.vjp(value, x)
        return pull((g, jnp.zeros_like(failed)))[0]

    return vjp


def make_simulator(prog: Programme, spec: TriaxialSpec, b_lambda: bool = False):
    """The JAX function ``x -> (y, failed, J)`` of the free parameters ``x``.

    ``y`` and ``failed`` as in :func:`make_value`; ``J`` = dy/dx (channels, tests,
    points, n_free) by forward mode, 0 where a simulation failed, and where it is not
    finite (rare; leapfrog with any position-dependent force is still reversible and
    volume-preserving, so a zeroed gradient costs NUTS efficiency there, not
    correctness). A ``jax.custom_vjp`` whose backward pass is ``J^T g``.
    """
    forward = make_forward(prog, spec, b_lambda)

    def outputs(x):
        y, status = forward(x)
        return y, (y, status)

    def with_jacobian(x):
        jac, (y, status) = jax.jacfwd(outputs, has_aux=True)(x)
        y, failed = _flagged(y, status)
        jac = jnp.where((failed == 0) & jnp.isfinite(jac), jac, 0.0)
        return y, failed, jac

    @jax.custom_vjp
    def simulate(x):
        return with_jacobian(x)

    def fwd(x):
        out = with_jacobian(x)
        return out, out[2]

    def bwd(jac, cts):
        ct_y = cts[0]
        return (jnp.tensordot(ct_y, jac, axes=ct_y.ndim),)

    simulate.defvjp(fwd, bwd)
    return simulate
