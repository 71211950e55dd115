"""Bayesian calibration of the ch. 8 constitutive model on triaxial, isotropic and
oedometer tests.

Model. A programme of strain-controlled triaxial tests (drained and undrained, each
with its p0 and e_init or e_shear) is integrated in one ``vmap`` call by the adaptive
Dormand-Prince 5(4) scheme (:mod:`bayesgran.constitutive.adaptive`, default rtol
1e-6, atol 1e-9: its error against the Radau reference is ~1e-6 in q, 1-2 orders
below the noise of any laboratory curve, at ~1/10 of the work of the fixed-step RK2
of the same accuracy), output at the recorded axial strains. Isotropic compression
tests enter through the ICL (T8.4) in closed form: ``e(p) = N / ((p + p_ICL)/pr)^lam``
with ``p_ICL = pr (N / e_init)^(1/lam)``.

Initial state. A test gives e_init (void ratio at p = 0, before isotropic compression)
or e_shear (at the start of shear, after consolidation to p0: what labs report). For
the latter e_init is the ICL through (p0, e_shear) at the sampled N and lam
(:func:`~bayesgran.constitutive.model.initial_void_ratio`), inside the JAX simulation;
where e_shear lies on or above the LCL at p0 no ICL passes through it: the simulation
of that draw fails (status 3, -inf, counted); with N and lam fixed it is a data error.

Oedometer tests (1D, K0). Under a constant stress ratio eta the model's yield surface
``f = q - eta p`` moves with the stress: the loading index ``n_f . dsigma`` is 0 and
the shear mechanism gives no plastic strain, so 1D compression (eta constant at
``3 (1 - K0)/(1 + 2 K0)``) has no plastic volume change except through the
compression line. The loading branch is therefore taken on the ICL in mean stress
``p = sigma_v (1 + 2 K0)/3`` (:func:`~bayesgran.constitutive.model.oedometer_void_ratio`),
assuming the compression line in p does not depend on eta (elastic compression, as on
the ICL, neglected). K0: Jaky's ``1 - sin phi_cs``, ``sin phi_cs = 3M/(6 + M)`` from
the model's M (so the term depends on M as well), or ``TriaxialSpec.k0`` fixed. The
line is anchored at the first loading point (e_init from e0 at p(sigma_v,first) by
the same inversion; an anchor on or above the LCL gives -inf through the
``oedometer_above_lcl`` potential): the anchor is exact by construction and left out
of the likelihood, the other loading points enter ``e_oed_obs`` with sd ``sigma_e``.
Unloading points are left out by rule: the model has no unloading law for the
compression lines (they are kept in ``constant_data`` for the report).

Noise model (matched by ``data/make_triaxial.py`` and :mod:`bayesgran.study.triaxial`):

* q (kPa): sd ``sigma_q * s_q``, with ``s_q`` the largest |model q| of the test over
  its recorded points (:func:`channel_scales`, floored at :data:`SCALE_FLOOR`);
* eps_v (drained tests): sd ``sigma_eps_v * s_v``, ``s_v`` its largest |model eps_v|;
* u (undrained tests): sd ``sigma_u * s_u``, ``s_u`` its largest |model u|;
* e (isotropic and oedometer tests): sd ``sigma_e`` (absolute).

So one relative noise level per channel serves tests from 50 kPa to 70 MPa. The scale
is a function of the parameters (a proper density; piecewise differentiable), not of
the observations (the largest |observed| value sits above the curve's peak by about
one noise sd, which biased the sds low). Residuals (``TriaxialSpec.residuals``):

* ``"iid"``: the points of a curve are independent given the model;
* ``"ar1"``: per test and channel the residual is a stationary Ornstein-Uhlenbeck
  process in the axial strain, ``corr = exp(-|de1| / ell)``, one correlation length
  per channel shared by the tests (``ell_q``, ``ell_eps_v``, ``ell_u``). It is a
  Gaussian process with the exponential kernel, a Kennedy-O'Hagan discrepancy whose
  likelihood is exact and O(n): Markov, so a test's density factorises into one
  conditional term per point (:mod:`bayesgran.inference.residuals`), uneven strain
  steps need nothing special, and dense records stop narrowing the intervals once
  the points are closer than ell. A low-rank GP would need a rank and a basis (and
  their sensitivity study) and gives an approximate density. The terms are written
  as ``pm.Normal`` observations of the conditional ``N(model + phi r_prev, sd^2
  (1 - phi^2))``, r_prev the observed residual at the previous point (data), so
  ``log_likelihood`` holds the exact factorisation under the usual names and a LOO
  grouped by test sums them. (PyMC's own posterior predictive of these nodes would
  condition on the observed neighbours: replicated curves come from
  :func:`predict_paths` / :func:`predict_at_points`, which draw OU paths.)
  Dense records fix ``sigma^2 / ell`` rather than sigma and ell (a ridge, r = 0.96-0.97
  on Dobrany sand), so each sd is sampled as ``sigma / sqrt(ell)`` under the same prior
  (:mod:`bayesgran.inference.ou_scale`); ``sigma_*`` are deterministics.

Test effects (``TriaxialSpec.test_effects``). Under either residual model the model
curve of test j and channel c can be scaled by a factor of its own,
``y_model exp(beta_jc)``, ``beta_jc ~ N(0, tau_c^2)`` marginally, ``tau_c`` (``tau_q``,
``tau_eps_v``, ``tau_u``) the between-test sd, non-centred through ``z_jc ~ N(0, 1)``
and centred over the tests of the channel so that they sum to zero
(:func:`centred_effects`: the parameters give the mean curve). This is the
between-experiment part of a Kennedy-O'Hagan discrepancy: the misfit of one parameter
set that differs from test to test (on measured sands a peak strength 20-45 % off at
another confining pressure and density) and that points along one curve cannot
average away. It vanishes where the curve does (q = eps_v = 0 at the start of shear),
keeps the sign of the curve, and leaves the noise scale on the unscaled model. A test
that was fitted keeps its ``beta`` draws in predictions; a new test (leave-one-test-out)
draws ``beta`` from ``N(0, tau^2)`` (a new member of the population, independent of the
fitted effects), and its density integrates beta out by adaptive Gauss-Hermite
quadrature (:func:`test_log_density`). With few tests tau is informed mostly by its
prior. Because the effects sum to zero, the parameters' intervals stay about as wide as
without them (measured on Dobrany); what widens is the predictive band of a new test.

``log_likelihood`` holds one term per recorded point: ``q_obs``, ``eps_v_obs``,
``u_obs``, ``e_obs`` (isotropic) and ``e_oed_obs`` (oedometer).

Gradients. The adaptive loop is differentiable in forward mode only, so one call
returns the outputs and their Jacobian with respect to the free parameters
(``jax.jacfwd``: one batched pass with one tangent per free parameter), wrapped as a
PyTensor Op whose gradient is ``J^T g`` (the Jacobian is an output of the same node,
so the simulation runs once per logp-and-gradient evaluation) and, for the JAX
samplers, as a ``jax.custom_vjp`` function of the same JAX code.

Failures. A simulation whose status is not 0 (step limit, non-finite state or p <= 0
that step reduction could not avoid; 3: an impossible initial state) or whose Jacobian
is not finite gives a log-likelihood of -inf through the ``simulation_failed``
potential; its outputs are the frozen finite state and its Jacobian is set to 0, so no
NaN reaches the sampler. Liquefaction is not a failure: a path whose p falls to
:data:`~bayesgran.constitutive.model.LIQUEFIED_P_RATIO` p0 holds that state (a
property of the model, located as an event; it does not move with rtol), so the -inf
region does not depend on the integrator's tolerance there. With the PyMC sampler
every draw counts the failed simulations of its trajectory in ``sample_stats``
(``simulation_failures``, next to ``simulations``); with the JAX samplers the total
count of the run is in ``sample_stats.attrs``.

Parameters. The 12 parameters of table 8.1 (:class:`~bayesgran.constitutive.Params`)
are either free (a prior, default :data:`~bayesgran.inference.priors.CONSTITUTIVE_PRIORS`)
or fixed at a value given by the scene. This package imports JAX.

The modules, in the order of a calibration: :mod:`.programme` (the tests packed for
the simulator), :mod:`.simulator` (the JAX forward run and its Jacobian), :mod:`.op`
(the PyTensor Op), :mod:`.model` (the PyMC model), :mod:`.sampling` (Laplace start and
NUTS), :mod:`.predictive` (predictive paths, held-out density), :mod:`.calibration`
(the whole run) and :mod:`.identification` (which tests identify what). The names
below are the public ones of all of them.
"""

from .calibration import add_triaxial_results, calibrate_triaxial, sampled_as
from .identification import contraction, fisher_groups, identification, posterior_mean
from .model import (SCALE_FLOOR, build_triaxial_model, centred_effects, channel_scales,
                    isotropic_fit, lcl_reference, oedometer_k0, triaxial_block,
                    triaxial_coords, triaxial_start)
from .op import ProgrammeOp, failure_counts
from .predictive import predict_at_points, predict_paths, test_log_density
from .programme import Programme, programme
from ..laplace import laplace_covariance, laplace_start
from .sampling import CountingNUTS, sample_triaxial
from .simulator import initial_void_ratios, make_forward, make_simulator, make_value
from ..triaxial_spec import CORRELATION, NOISE, NUTS_SAMPLERS, TEST_EFFECT, TriaxialSpec

__all__ = ["CORRELATION", "NOISE", "NUTS_SAMPLERS", "SCALE_FLOOR", "TEST_EFFECT",
           "CountingNUTS", "Programme", "ProgrammeOp", "TriaxialSpec",
           "add_triaxial_results", "build_triaxial_model", "calibrate_triaxial",
           "centred_effects", "channel_scales", "contraction", "failure_counts",
           "fisher_groups", "identification", "initial_void_ratios", "isotropic_fit",
           "laplace_covariance", "laplace_start", "lcl_reference", "make_forward",
           "make_simulator", "make_value", "oedometer_k0", "posterior_mean", "predict_at_points",
           "predict_paths", "programme", "sample_triaxial", "sampled_as",
           "test_log_density", "triaxial_block", "triaxial_coords", "triaxial_start"]
