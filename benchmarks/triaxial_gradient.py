"""Cost of one log-density-and-gradient evaluation of the triaxial scenes (issue 5).

For each shipped triaxial scene (models/rockfill_triaxial.toml, cambria_triaxial.toml)
and the joint scene (models/joint_rockfill.toml: the rockfill programme with B_lambda as a
third channel, 11 free parameters, its PyMC model with the sieve curves): the wall time,
after compilation, of (a) the adaptive programme alone (forward, no derivative), (b) the
programme with its Jacobian (``jax.jacfwd``, one tangent per free parameter), (b1)
``jax.jvp`` with one tangent (all ones: what a derivative costs regardless of the number
of parameters), (b') the value and gradient of ``q . g`` (g fixed, random) in reverse
mode (``gradient="reverse"``, the discrete adjoint) and (c) the PyMC ``logp`` + ``dlogp``
of the whole model (the value Op, the Gaussian terms and the isotropic ICL term, and the
gradient through the reverse-mode VJP Op: what NUTS and the Laplace start evaluate),
each the median of repeats interleaved in one run, at the table 8.1 truth. Ratios
(b)/(a), (b1)/(a), (b')/(a), (c)/(a) and (c)/(b) are what to read on this shared
machine. Also the compile times (first call).

Output: reports/bench/triaxial_gradient.json (the scenes run, merged into the file's
earlier ones). Usage: python benchmarks/triaxial_gradient.py [SCENE ...]
"""

from __future__ import annotations

import json
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import jax
from _benchutil import OUT_DIR, REPO, write_json

from bayesgran.constitutive import CAMBRIA_SAND, CHANGHE_ROCKFILL
from bayesgran.constitutive.adaptive import simulate_programme_adaptive
from bayesgran.inference import triaxial as tx
from bayesgran.kinds import load_data
from bayesgran.inference.joint import build_joint_model
from bayesgran.kinds.triaxial import _psd_block, triaxial_spec
from bayesgran.scene import load_scene

TRUTH = {"rockfill_triaxial": CHANGHE_ROCKFILL, "cambria_triaxial": CAMBRIA_SAND,
         "joint_rockfill": CHANGHE_ROCKFILL}
REPEATS = 30


def _timed(fn, x):
    t = time.perf_counter()
    jax.block_until_ready(fn(x))
    return time.perf_counter() - t


def main(names=None):
    path = OUT_DIR / "triaxial_gradient.json"
    results = json.loads(path.read_text()) if path.exists() else {}
    for name in names or TRUTH:
        truth = TRUTH[name]
        scene = load_scene(REPO / "models" / f"{name}.toml")
        spec = triaxial_spec(scene)
        data = load_data(scene)
        joint = scene.kind == "joint_triaxial_psd"
        prog = tx.programme(data[0], data[1])
        x = np.array([getattr(truth, n) for n in spec.free_in_order])

        def forward(v, prog=prog, spec=spec):
            r = simulate_programme_adaptive(tx.simulator._full_theta(v, spec), prog.p0,
                                            prog.e_init,
                                            prog.axial_strain, prog.drained, e1_eval=prog.e1,
                                            rtol=spec.rtol, atol=spec.atol,
                                            max_steps=spec.max_steps)
            return r.q, r.n_rhs

        fwd = jax.jit(forward)
        jac = jax.jit(tx.make_simulator(prog, spec, b_lambda=joint))
        ones = np.ones_like(x)
        jvp1 = jax.jit(lambda v, f=forward, t=ones: jax.jvp(lambda w: f(w)[0], (v,), (t,)))
        g = np.random.default_rng(0).standard_normal(prog.e1.shape)

        def reverse(v, prog=prog, spec=spec, g=g):   # q . g and its gradient, reverse mode
            r = simulate_programme_adaptive(tx.simulator._full_theta(v, spec), prog.p0,
                                            prog.e_init, prog.axial_strain, prog.drained,
                                            e1_eval=prog.e1, rtol=spec.rtol, atol=spec.atol,
                                            max_steps=spec.max_steps, gradient="reverse")
            return jax.numpy.sum(r.q * g)

        rev = jax.jit(jax.value_and_grad(reverse))
        if joint:
            model = build_joint_model(prog, spec, data[2], _psd_block(scene),
                                      str(scene.psd_path))[0]
        else:
            model = tx.build_triaxial_model(prog, spec)
        # one function for both, as NUTS evaluates them (one simulation per call)
        logp_dlogp = model.compile_fn([model.logp(), model.dlogp()])
        point = model.initial_point()
        for rv in model.free_RVs:          # move the free parameters to the truth
            if rv.name in spec.free_in_order:
                tr = model.rvs_to_transforms[rv]
                value = np.asarray(getattr(truth, rv.name))
                point[model.rvs_to_values[rv].name] = (
                    tr.forward(value, *rv.owner.inputs).eval() if tr else value)
        compile_s = {"forward": _timed(fwd, x), "jacobian": _timed(jac, x),
                     "jvp_one_tangent": _timed(jvp1, x),
                     "reverse_gradient": _timed(rev, x)}
        t = time.perf_counter()
        logp_dlogp(point)
        compile_s["pymc_logp_dlogp"] = time.perf_counter() - t
        runs = {"forward": [], "jacobian": [], "jvp_one_tangent": [], "reverse_gradient": [],
                "pymc_logp_dlogp": []}
        for _ in range(REPEATS):
            runs["forward"].append(_timed(fwd, x))
            runs["jacobian"].append(_timed(jac, x))
            runs["jvp_one_tangent"].append(_timed(jvp1, x))
            runs["reverse_gradient"].append(_timed(rev, x))
            t = time.perf_counter()
            logp_dlogp(point)
            runs["pymc_logp_dlogp"].append(time.perf_counter() - t)
        med = {k: statistics.median(v) for k, v in runs.items()}
        n_rhs = int(np.sum(np.asarray(fwd(x)[1])))
        results[name] = {"n_tests": len(prog.names), "n_free": len(spec.free_in_order),
                         "n_points": int(prog.mask.sum()), "rhs_evaluations": n_rhs,
                         "compile_s": compile_s, "median_s": med,
                         "jacobian_over_forward": med["jacobian"] / med["forward"],
                         "jvp_one_tangent_over_forward": (med["jvp_one_tangent"]
                                                          / med["forward"]),
                         "reverse_gradient_over_forward": (med["reverse_gradient"]
                                                           / med["forward"]),
                         "pymc_over_forward": med["pymc_logp_dlogp"] / med["forward"],
                         "pymc_over_jacobian": med["pymc_logp_dlogp"] / med["jacobian"]}
        print(f"{name}: {len(prog.names)} tests, {len(spec.free_in_order)} free, "
              f"forward {1e3 * med['forward']:.2f} ms, with Jacobian "
              f"{1e3 * med['jacobian']:.2f} ms ({results[name]['jacobian_over_forward']:.1f}x), "
              f"one tangent {results[name]['jvp_one_tangent_over_forward']:.1f}x, "
              f"reverse gradient {1e3 * med['reverse_gradient']:.2f} ms "
              f"({results[name]['reverse_gradient_over_forward']:.1f}x), "
              f"PyMC logp+dlogp {1e3 * med['pymc_logp_dlogp']:.2f} ms "
              f"({results[name]['pymc_over_forward']:.1f}x); compile "
              f"{compile_s['jacobian']:.1f} s")
    print(f"wrote {write_json(path, results)}")


if __name__ == "__main__":
    main(sys.argv[1:])
