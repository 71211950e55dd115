"""The reverse-mode derivative of the adaptive programme (the discrete adjoint of
``gradient="reverse"``) against the forward-mode reference and central differences,
on ordinary, softening, liquefying and failing paths."""

import numpy as np
import pytest

from bayesgran._jax import jax, jnp
from bayesgran.constitutive import CHANGHE_ROCKFILL as CH
from bayesgran.constitutive import adaptive as ad

# a dense drained path through the peak, a loose undrained path to liquefaction (the
# event ends it at 0.5 % of p0), and two ordinary ones
P0 = np.array([50.0, 50.0, 1600.0, 800.0])
E_INIT = np.array([0.20, 1.00, 0.35, 0.35])
DRAINED = np.array([True, False, True, False])
AXIAL = 0.25
E1 = np.linspace(0.0, AXIAL, 21)
THETA = np.array(CH, dtype=float)
G = np.random.default_rng(3).standard_normal((3, 4, 21))


def _channels(theta_vec, gradient, max_steps=10000):
    r = ad.simulate_programme_adaptive(ad.Params(*theta_vec), P0, E_INIT, AXIAL, DRAINED,
                                       e1_eval=E1, max_steps=max_steps, gradient=gradient)
    return jnp.stack([r.q, jnp.where(DRAINED[:, None], r.eps_v, r.u), r.w_p]), r


@pytest.fixture(scope="module")
def reverse_vjp():
    return jax.jit(lambda v, g: jax.vjp(lambda u: _channels(u, "reverse")[0], v)[1](g)[0])


@pytest.fixture(scope="module")
def reference():
    """Forward-mode values, Jacobian and path flags at table 8.1's Changhe rockfill."""
    value, r = jax.jit(lambda v: _channels(v, "forward"))(THETA)
    jac = jax.jit(jax.jacfwd(lambda v: _channels(v, "forward")[0]))(THETA)
    return np.asarray(value), np.asarray(jac), r


def test_the_programme_covers_softening_and_liquefaction(reference):
    _, _, r = reference
    assert np.all(np.asarray(r.status) == 0)
    assert list(np.asarray(r.liquefied)) == [False, True, False, False]
    q = np.asarray(r.q[0])
    assert q.max() > q[-1] * 1.05                      # through the peak, softening


def test_reverse_values_are_the_forward_ones():
    forward = np.asarray(jax.jit(lambda v: _channels(v, "forward")[0])(THETA))
    reverse = np.asarray(jax.jit(lambda v: _channels(v, "reverse")[0])(THETA))
    np.testing.assert_array_equal(reverse, forward)


def test_reverse_gradient_matches_forward_mode(reference, reverse_vjp):
    _, jac, _ = reference
    expected = np.tensordot(G, jac, axes=3)
    got = np.asarray(reverse_vjp(THETA, jnp.asarray(G)))
    np.testing.assert_allclose(got, expected, rtol=1e-6, atol=1e-9 * np.abs(expected).max())


def test_reverse_gradient_per_test_including_the_liquefying_one(reference, reverse_vjp):
    """Each test alone (cotangent zero elsewhere): the liquefying path's derivative goes
    through the event strain (the implicit derivative of the crossing)."""
    _, jac, _ = reference
    for i in range(len(P0)):
        g = np.zeros_like(G)
        g[:, i] = G[:, i]
        expected = np.tensordot(g, jac, axes=3)
        got = np.asarray(reverse_vjp(THETA, jnp.asarray(g)))
        np.testing.assert_allclose(got, expected, rtol=1e-6,
                                   atol=1e-9 * np.abs(expected).max(), err_msg=f"test {i}")


@pytest.mark.parametrize("name", ["G0", "M", "H0", "lam"])
def test_reverse_gradient_against_central_differences(reverse_vjp, name):
    """The discrete scheme's derivative is the derivative of the solution to within the
    integration error: central differences of the programme at rtol 1e-6 (the step
    sequence may change between the two evaluations) agree to 1e-4 relative."""
    k = ad.Params._fields.index(name)
    f = jax.jit(lambda v: jnp.sum(_channels(v, "forward")[0] * G))
    step = 1e-5 * THETA[k]
    e = np.zeros_like(THETA)
    e[k] = step
    fd = (float(f(THETA + e)) - float(f(THETA - e))) / (2 * step)
    got = float(np.asarray(reverse_vjp(THETA, jnp.asarray(G)))[k])
    assert got == pytest.approx(fd, rel=1e-4)


def test_failed_paths_have_a_zero_finite_gradient(reverse_vjp):
    """A failed test (status 2 here: a negative H0 or d0 makes p <= 0 or a non-finite
    state) adds a zero, finite cotangent, so nothing non-finite reaches a sampler (the
    likelihood maps the failure to -inf); the other tests keep theirs."""
    status = jax.jit(lambda v: _channels(v, "reverse")[1].status)
    jac = jax.jit(jax.jacfwd(lambda v: _channels(v, "forward")[0]))
    for name, value, failing in (("H0", -0.5, [0, 1, 2, 3]), ("d0", -5.0, [0])):
        theta = THETA.copy()
        theta[ad.Params._fields.index(name)] = value
        assert list(np.nonzero(np.asarray(status(theta)))[0]) == failing
        got = np.asarray(reverse_vjp(theta, jnp.asarray(G)))
        assert np.all(np.isfinite(got))
        ok = [i for i in range(len(P0)) if i not in failing]
        g = np.zeros_like(G)
        g[:, ok] = G[:, ok]
        np.testing.assert_allclose(got, np.tensordot(g, np.asarray(jac(theta)), axes=3),
                                   rtol=1e-6, atol=1e-12)


def test_unknown_gradient_mode_is_refused():
    with pytest.raises(ValueError, match="gradient must be"):
        ad.simulate_triaxial_adaptive(CH, 400.0, 0.35, 0.25, gradient="backward")
