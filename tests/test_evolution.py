"""Evolution laws against the thesis' printed numbers, and their joint calibration."""

import numpy as np
import pytest

from bayesgran.errors import DataError, SceneError
from bayesgran.evolution.laws import (LAWS, b_lambda_from_work, get_law,
                                      lambda_initial_uniform)
from bayesgran.inference.sampler import SamplerSettings
from bayesgran.inference.evolution import (EvolutionSpec, LawSpec, build_series_model,
                                           calibrate_series, series_loads)
from bayesgran.inference.recovery import replicate_series, simulate_curves
from bayesgran.io import sieve_curve

# Thesis table 6.5: initial gradings (mm) and the printed lambda_initial (T6.5).
TABLE_6_5 = [((0.3, 0.425), 8.24), ((0.425, 0.6), 8.32), ((0.6, 1.18), 4.53),
             ((1.0, 2.0), 4.44), ((0.8, 1.0), 12.59)]


@pytest.mark.parametrize("grading, printed", TABLE_6_5)
def test_lambda_initial_reproduces_table_6_5_to_printed_digits(grading, printed):
    rd = grading[1] / grading[0]
    assert round(float(lambda_initial_uniform(rd)), 2) == printed


def test_lambda_initial_is_d632_of_a_grading_linear_in_size():
    """T6.5 is lambda = d63.2/(dmax - d63.2) with d63.2 = dmin + (1 - 1/e)(dmax - dmin)."""
    dmin, dmax = 0.6, 1.18
    d632 = dmin + (1 - np.exp(-1)) * (dmax - dmin)
    assert lambda_initial_uniform(dmax / dmin) == pytest.approx(d632 / (dmax - d632), rel=1e-14)


@pytest.mark.parametrize("rd", [1.0, 0.5, -2.0])
def test_lambda_initial_refuses_rd_not_above_one(rd):
    with pytest.raises(ValueError, match="RD = dmax/dmin must be > 1"):
        lambda_initial_uniform(rd)


def test_exponential_law_is_thesis_fig_3_9a():
    law = LAWS["exponential"]
    s = np.array([5.0, 100.0])
    got = law(s, {"a": 0.1712, "b": 1.7561, "r": 0.1088})
    np.testing.assert_allclose(got, 0.1712 + 1.7561 * np.exp(-0.1088 * s), rtol=1e-15)


def test_hyperbolic_work_law_equals_t6_8_with_alpha_w():
    """Table 6.5, 0.3-0.425 mm in 1D compression: alpha_W = 0.16, W_VR = 258 kPa."""
    li, alpha_w, w_vr = 8.24, 0.16, 258.0
    w = np.array([10.0, 258.0, 5000.0])
    expected = li - w / (alpha_w * w + w_vr)
    got = LAWS["hyperbolic_work"](w, {"lambda_initial": li, "lambda_ultimate": li - 1 / alpha_w,
                                      "w_vr": w_vr})
    np.testing.assert_allclose(got, expected, rtol=1e-14)
    far = LAWS["hyperbolic_work"](np.array([1e12]), {"lambda_initial": li,
                                                     "lambda_ultimate": 2.0, "w_vr": w_vr})
    assert far[0] == pytest.approx(2.0, rel=1e-8)  # tends to lambda_ultimate


def test_kappa_laws_tend_to_the_ultimate_035():
    # T6.6 with the published fit: 3.96 Br*^-0.11 - 3.61 = 0.35 at Br* = 1
    assert LAWS["power_br"](np.array(1.0), {"a": 3.96, "b": 0.11, "c": -3.61}) == pytest.approx(0.35)
    # T6.9: a (W/W_VR)^-b + 0.35, table 6.6 1D compression a = 1.13, b = 0.29, W_VR = 293 kPa
    k = LAWS["power_work"](np.array([293.0, 2930.0]), {"a": 1.13, "b": 0.29, "w_ref": 293.0})
    np.testing.assert_allclose(k, [1.13 + 0.35, 1.13 * 10 ** -0.29 + 0.35], rtol=1e-14)


def test_b_lambda_hyperbola_and_its_law():
    assert b_lambda_from_work(5408.0, 5408.0) == 0.5  # T8.15 at W_p = b pr (Cambria b)
    lam = LAWS["b_lambda_work"](np.array([5408.0]), {"lambda_initial": 4.0,
                                                     "lambda_ultimate": 1.0, "b": 5408.0,
                                                     "pr": 1.0})
    assert lam[0] == pytest.approx(4.0 - 3.0 * 0.5)  # B_lambda = (li - lc)/(li - lu)


def test_get_law_refuses_wrong_target():
    with pytest.raises(ValueError, match="gives kappa_p"):
        get_law("power_work", "lambda_p")
    with pytest.raises(KeyError, match="unknown evolution law"):
        get_law("sigmoid", "kappa_p")


SIZES = np.array([0.063, 0.15, 0.3, 0.6, 1.18, 1.7])
EXP = EvolutionSpec("stress_kPa", {"lambda_p": LawSpec("exponential"),
                                   "kappa_p": LawSpec("exponential")}, scale=1e-3, units="MPa")


def _curve(name, meta):
    return sieve_curve(np.append(SIZES, 2.0), [0.05, 0.1, 0.2, 0.4, 0.7, 0.9, 1.0],
                       sample=name, metadata={"dmax_mm": 2.0, **meta})


def test_series_loads_refuses_missing_negative_and_repeated_loads():
    with pytest.raises(DataError, match="no numeric 'stress_kPa'"):
        series_loads([_curve("a", {})], EXP)
    with pytest.raises(DataError, match="negative"):
        series_loads([_curve("a", {"stress_kPa": -5.0})], EXP)
    with pytest.raises(DataError, match="repeated stress_kPa"):
        series_loads([_curve("a", {"stress_kPa": 5.0}), _curve("b", {"stress_kPa": 5.0})], EXP)
    loads = series_loads([_curve("a", {"stress_kPa": 5000.0})], EXP)
    assert loads.tolist() == [5.0]


def test_work_law_refuses_zero_work_and_rd_is_required():
    evo = EvolutionSpec("w", {"lambda_p": LawSpec("hyperbolic_work",
                                                  lambda_initial_from_rd=True)})
    curves = [_curve("a", {"w": 0.0, "rd": 1.5}), _curve("b", {"w": 100.0, "rd": 1.5})]
    with pytest.raises(DataError, match="needs w > 0"):
        build_series_model(curves, evo)
    with pytest.raises(DataError, match="need a numeric rd > 1"):
        build_series_model([_curve("a", {"w": 10.0, "rd": 1.0})], evo)
    with pytest.raises(SceneError, match="no lambda_initial"):
        build_series_model([_curve("a", {"w": 10.0, "rd": 1.5})],
                           EvolutionSpec("w", {"kappa_p": LawSpec("power_work",
                                                                  lambda_initial_from_rd=True)}))


def test_law_values_enter_the_model_as_the_curves_parameters():
    curves = [_curve("a", {"stress_kPa": 5000.0}), _curve("b", {"stress_kPa": 50000.0})]
    model, _ = build_series_model(curves, EXP)
    names = {v.name for v in model.free_RVs}
    assert names == {"lambda_p_a", "lambda_p_b", "lambda_p_r", "kappa_p_a", "kappa_p_b",
                     "kappa_p_r", "concentration"}
    point = model.initial_point()
    (lam_of_values,) = model.replace_rvs_by_values([model["lambda_p"]])
    lam = model.compile_fn(lam_of_values, inputs=model.value_vars,
                           on_unused_input="ignore")(point)
    a, b, r = (np.exp(point[f"lambda_p_{k}_log__"]) for k in "abr")
    np.testing.assert_allclose(lam, a + b * np.exp(-r * np.array([5.0, 50.0])), rtol=1e-12)


# Bard (1993), thesis fig. 3.9a: the published law, s in MPa
BARD_LAW = {"lambda_p": {"a": 0.1712, "b": 1.7561, "r": 0.1088},
            "kappa_p": {"a": 0.6928, "b": 0.2925, "r": 0.1913}}
BARD_MPA = np.array([5.0, 7.5, 10.0, 20.0, 40.0, 57.0, 100.0])
BARD_SIEVES = [0.063, 0.075, 0.15, 0.212, 0.3, 0.425, 0.6, 0.85, 1.18, 1.7]


def law_series(n_rep, seed):
    """n_rep replicate Bard series simulated from the published law, one group each."""
    law = LAWS["exponential"]
    lam, kap = law(BARD_MPA, BARD_LAW["lambda_p"]), law(BARD_MPA, BARD_LAW["kappa_p"])
    thetas = [{"lambda_p": l, "kappa_p": k} for l, k in zip(lam, kap)]
    return replicate_series(thetas, 1000 * BARD_MPA, "stress_kPa", BARD_SIEVES, 2.0, n_rep,
                            random_seed=seed)


@pytest.mark.slow
@pytest.mark.long
def test_exponential_law_recovery_over_replicate_series():
    """Each replicate series is a group with its own law parameters (per_group), so one
    model calibrates them all; the 90 % intervals must cover the published law."""
    n_rep = 8
    evo = EvolutionSpec("stress_kPa", {t: LawSpec("exponential", per_group=True)
                                       for t in ("lambda_p", "kappa_p")},
                        scale=1e-3, units="MPa", group="replicate", predict_at=(30.0, 150.0))
    idata = calibrate_series(law_series(n_rep, 100), evo, sampler=SamplerSettings(
        draws=400, tune=600, chains=4, target_accept=0.95, progressbar=False, random_seed=5))
    post = idata.posterior
    covered = []
    for target, params in BARD_LAW.items():
        for name, truth in params.items():
            q = post[f"{target}_{name}"].quantile([0.05, 0.95], dim=("chain", "draw")).values
            covered.append((q[0] <= truth) & (truth <= q[1]))
    rate = np.mean(covered)
    assert rate >= 0.75, rate  # 48 intervals; Binomial(48, 0.9) < 0.75 has p ~ 0.2 %
    # the prediction at an unobserved 30 MPa brackets the law's value there
    lam30 = post["lambda_p_law"].sel(load=30.0).quantile([0.05, 0.95], dim=("chain", "draw"))
    truth30 = LAWS["exponential"](np.array(30.0), BARD_LAW["lambda_p"])
    inside = (lam30.values[0] <= truth30) & (truth30 <= lam30.values[1])
    assert inside.mean() >= 0.75
    assert idata.posterior_predictive["passing_law_grid"].dims[2:] == ("group", "load", "size")


@pytest.mark.slow
@pytest.mark.long
def test_breakage_index_laws_t6_4_t6_6_recover_the_published_fit():
    """lambda_p linear in Br* (T6.4, table 6.5 0.6-1.18 mm: lambda_initial from RD,
    alpha_lambda = 6.88) and kappa_p = 3.96 Br*^-0.11 - 3.61 (T6.6), Br* given per curve.
    One replicate, so the check is the central 99 % interval (coverage over many
    replicates is the job of benchmarks/recovery_evolution.py)."""
    br = np.array([0.05, 0.1, 0.2, 0.3, 0.4, 0.5])
    li = float(lambda_initial_uniform(1.18 / 0.6))
    lam = LAWS["linear_br"](br, {"lambda_initial": li, "alpha_lambda": 6.88})
    kap = LAWS["power_br"](br, {"a": 3.96, "b": 0.11, "c": -3.61})
    sieves = [0.063, 0.075, 0.106, 0.15, 0.212, 0.3, 0.425, 0.6, 0.85]
    curves = simulate_curves("tong", [{"lambda_p": l, "kappa_p": k} for l, k in zip(lam, kap)],
                             sieves, 1.18, 2000.0, 1e-3, 9,
                             metadata=[{"br_star": float(b), "rd": 1.18 / 0.6} for b in br])
    evo = EvolutionSpec("br_star", {
        "lambda_p": LawSpec("linear_br", lambda_initial_from_rd=True),
        "kappa_p": LawSpec("power_br", fixed={"c": -3.61})})
    idata = calibrate_series(curves, evo, sampler=SamplerSettings(
        draws=400, tune=600, chains=4, progressbar=False, random_seed=3))
    post = idata.posterior
    for name, truth in (("lambda_p_alpha_lambda", 6.88), ("kappa_p_a", 3.96),
                        ("kappa_p_b", 0.11)):
        q = post[name].quantile([0.005, 0.995], dim=("chain", "draw")).values
        assert q[0] <= truth <= q[1], (name, q)
