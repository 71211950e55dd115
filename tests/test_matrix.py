"""Breakage matrix (theory.md §4.1): the thesis' printed numbers, validation, the
Bayesian replicate model (logp vs SciPy, recovery) and its figures."""

from pathlib import Path

import numpy as np
import pytest
import scipy.stats as st
from matplotlib.figure import Figure

from bayesgran._arviz import az
from bayesgran.errors import DataError, SceneError
from bayesgran.evolution.matrix import (ROW_SUM_TOL, BreakageMatrix, breakage_matrix,
                                        coarse_class_bias, mean_matrix, predict)
from bayesgran.io.matrix import read_breakage_matrices, read_mixtures
from bayesgran.report.matrix_figures import plot_breakage_matrix, plot_mixture_predictions
from bayesgran.inference.sampler import SamplerSettings
from bayesgran.inference.matrix import (build_breakage_matrix_model, calibrate_breakage_matrix,
                                        draw_replicate_matrices, mixture_arrays,
                                        mixture_coarse_bias, replicate_arrays,
                                        simulate_replicates)

DATA = Path(__file__).resolve().parents[1] / "data"
MATRICES = DATA / "breakage_matrix_ch4.csv"
MIXTURES = DATA / "mixtures_ch4.csv"
CLASSES = ("lt1mm", "1-2mm", "2-2.5mm", "2.5-3mm", "3-5mm")
REPLICATES = ("Tm1", "Tm2", "Tm3")
HALF_PRINTED_DIGIT_PCT = 0.05  # outputs T4.7-T4.16 are printed to 0.1 %


@pytest.fixture(scope="module")
def mats():
    return read_breakage_matrices(MATRICES)


@pytest.fixture(scope="module")
def mixtures():
    return read_mixtures(MIXTURES)


# ----------------------------------------------------------------------------- files

def test_reads_the_thesis_matrices_with_class_labels(mats):
    assert list(mats) == [*REPLICATES, "Tm_mean"]
    tm1 = mats["Tm1"]
    assert tm1.classes == CLASSES and tm1.name == "Tm1"
    assert tm1.values[3, 3] == 0.568 and tm1.values[4, 0] == 0.110  # T4.4
    assert not tm1.values.flags.writeable
    # printed rounding: row 4 of Tm1 sums to 1.001, inside ROW_SUM_TOL = 0.005
    assert tm1.row_sums[3] == pytest.approx(1.001, abs=1e-12)
    for m in mats.values():
        assert np.all(np.abs(m.row_sums - 1) <= ROW_SUM_TOL)
        np.testing.assert_array_equal(m.values, np.tril(m.values))


def test_renormalise_makes_rows_exact(mats):
    exact = read_breakage_matrices(MATRICES, renormalise=True)
    for name, m in exact.items():
        np.testing.assert_allclose(m.row_sums, 1.0, rtol=0, atol=1e-15)
        np.testing.assert_allclose(m.values, mats[name].values, atol=1.5e-3)


def test_reads_mixture_inputs_and_printed_outputs(mixtures):
    assert mixtures.classes == CLASSES
    assert list(mixtures.inputs)[:7] == [f"NCS{i}" for i in range(1, 8)]
    np.testing.assert_allclose(mixtures.inputs["NCS2"], [0, 0.143, 0.143, 0.143, 0.571])
    np.testing.assert_allclose(mixtures.inputs["UCS5"], [0, 0, 0, 0, 1])
    predicted = mixtures.predicted()
    assert set(predicted) == {("NCS1", "Tm1"), ("NCS1", "Tm2"), ("NCS1", "Tm3"),
                              *((f"NCS{i}", "Tm_mean") for i in range(2, 8))}
    assert mixtures.measured == {}
    assert mixtures.header[0].startswith("Copied from thesis ch. 4 (Tong 2020, UTS)")
    assert mixtures.records[0].line == 4  # provenance, quoted comment, header, NCS1
    assert list(mixtures.select(["NCS3", "NCS1"]).inputs) == ["NCS1", "NCS3"]


# ----------------------------------------------------------------------------- printed values

def test_mean_matrix_reproduces_t4_10_to_printed_digits(mats):
    """T4.10: Tm = (Tm1 + Tm2 + Tm3)/3, printed to 3 decimals (entries off by 1/3000 at most)."""
    mean = mean_matrix([mats[k] for k in REPLICATES], "mean")
    np.testing.assert_array_equal(np.round(mean.values, 3), mats["Tm_mean"].values)
    assert np.max(np.abs(mean.values - mats["Tm_mean"].values)) <= 0.0005


@pytest.mark.parametrize("matrix", REPLICATES)
def test_ncs1_outputs_reproduce_t4_7_to_t4_9_to_printed_digits(mats, mixtures, matrix):
    """p1 = f1 Tm_r (T4.7-T4.9): within half a printed digit (0.05 %)."""
    p = 100 * predict(mixtures.inputs["NCS1"], mats[matrix])
    printed = 100 * mixtures.predicted()[("NCS1", matrix)]
    assert np.max(np.abs(p - printed)) <= HALF_PRINTED_DIGIT_PCT + 1e-9


@pytest.mark.parametrize("test", [f"NCS{i}" for i in range(2, 8)])
def test_ncs2_to_7_outputs_match_t4_11_to_t4_16_within_0_2_percent(mats, mixtures, test):
    """f Tm_mean against T4.11-T4.16. These do NOT reproduce to the printed 0.1 %: the
    thesis evidently used a slightly different (unprinted) mean matrix. The largest
    deviation is NCS4 < 1 mm, 13.07 % computed vs 12.9 % printed."""
    p = 100 * predict(mixtures.inputs[test], mats["Tm_mean"])
    printed = 100 * mixtures.predicted()[(test, "Tm_mean")]
    assert np.max(np.abs(p - printed)) <= 0.2


def test_ncs2_to_7_discrepancy_is_pinned(mats, mixtures):
    worst = max(np.max(np.abs(predict(mixtures.inputs[f"NCS{i}"], mats["Tm_mean"])
                              - mixtures.predicted()[(f"NCS{i}", "Tm_mean")]))
                for i in range(2, 8))
    assert 100 * worst == pytest.approx(0.1724, abs=1e-3)  # NCS4, class < 1 mm


@pytest.mark.parametrize("test, row", [("UCS2", 1), ("UCS2.5", 2), ("UCS3", 3), ("UCS5", 4)])
def test_a_uniform_sample_gives_its_matrix_row(mats, mixtures, test, row):
    np.testing.assert_array_equal(predict(mixtures.inputs[test], mats["Tm1"]),
                                  mats["Tm1"].values[row])


def test_predict_conserves_mass(mats, mixtures):
    """sum p = sum f (T4.3): exactly for renormalised rows, within ROW_SUM_TOL as printed."""
    exact = read_breakage_matrices(MATRICES, renormalise=True)
    for f in mixtures.inputs.values():
        for name in mats:
            assert predict(f, exact[name]).sum() == pytest.approx(f.sum(), abs=1e-14)
            assert abs(predict(f, mats[name]).sum() - f.sum()) <= ROW_SUM_TOL * f.sum()


def test_predict_broadcasts_over_matrix_stacks_and_mixtures(mats, mixtures):
    stack = np.stack([mats[k].values for k in REPLICATES])  # (3, n, n)
    f = np.stack([mixtures.inputs[f"NCS{i}"] for i in range(1, 8)])  # (7, n)
    p = predict(f[None], stack[:, None])  # (3, 7, n)
    assert p.shape == (3, 7, 5)
    np.testing.assert_allclose(p[1, 3], f[3] @ stack[1], rtol=1e-15)
    with pytest.raises(ValueError, match="classes"):
        predict(np.ones(4) / 4, mats["Tm1"])


# ----------------------------------------------------------------------------- validation

GOOD = np.array([[1.0, 0, 0], [0.3, 0.7, 0], [0.1, 0.2, 0.7]])


@pytest.mark.parametrize("edit, message", [
    (lambda t: t[:2], "square n x n"),
    (lambda t: _set(t, (2, 1), -0.1, (2, 2), 0.9),
     r"row 3 \(parent class 'c'\): t_32 = -0.1 is negative"),
    (lambda t: _set(t, (1, 2), 0.1, (1, 1), 0.6), "row 2 .*t_23 = 0.1 lies above the diagonal"),
    (lambda t: _set(t, (0, 0), 0.9), "t_11 = 0.9, must be 1"),
    (lambda t: _set(t, (2, 2), 0.75), "row 3 .*sums to 1.05, not 1 within 0.005"),
    (lambda t: _set(t, (1, 0), np.nan), "t_21 = nan is not a finite number"),
])
def test_invalid_matrices_are_refused_naming_matrix_row_and_rule(edit, message):
    with pytest.raises(DataError, match=message) as err:
        breakage_matrix(edit(GOOD.copy()), ("a", "b", "c"), "Tx")
    assert "matrix 'Tx'" in str(err.value)


def _set(t, *pairs):
    for where, value in zip(pairs[::2], pairs[1::2]):
        t[where] = value
    return t


def test_renormalise_does_not_hide_a_typo():
    rounded = _set(GOOD.copy(), (2, 2), 0.701)  # row sum 1.001: printed rounding
    m = breakage_matrix(rounded, renormalise=True)
    assert m.row_sums[2] == pytest.approx(1.0, abs=1e-15)
    with pytest.raises(DataError, match="sums to 1.1"):
        breakage_matrix(_set(GOOD.copy(), (2, 2), 0.8), renormalise=True)
    assert breakage_matrix(_set(GOOD.copy(), (2, 2), 0.8), row_sum_tol=0.2).name == "T"
    with pytest.raises(DataError, match="sums to"):
        BreakageMatrix(_set(GOOD.copy(), (2, 2), 0.8), ("a", "b", "c"))  # no bypass


def test_class_labels_must_match_the_matrix():
    with pytest.raises(DataError, match="3 x 3 matrix but 2 class labels"):
        breakage_matrix(GOOD, ("a", "b"))


def _write(tmp_path, text, name="m.csv"):
    path = tmp_path / name
    path.write_text(text)
    return path


MATRIX_HEAD = "# test\nmatrix,parent_class,a,b\n"


@pytest.mark.parametrize("rows, message", [
    ("T,a,1,0\nT,a,0.3,0.7\n", r"line 4, column 'parent_class': matrix 'T': row 2 must be "
                               r"parent class 'b'"),
    ("T,a,1,0\n", "line 3: matrix 'T' has 1 rows; it needs one per size class"),
    ("T,a,1,0\nT,b,0.3,x\n", "line 4, column 'b': 'x' is not a number"),
    ("T,a,1,0\nT,b,0.3,0.6\n", r"line 4: matrix 'T', row 2 \(parent class 'b'\): row sums to 0.9"),
    ("T,a,1,0.1\nT,b,0.3,0.7\n", "line 3, column 'b': matrix 'T', row 1 .* above the diagonal"),
    ("T,a,1,0\nT,b,0.3,0.7\nT,a,1,0\n", "line 5, column 'matrix': matrix 'T' already has"),
    ("T,a,1\n", "line 3: row has 3 fields but the header has 4 columns"),
])
def test_matrix_file_errors_name_line_column_and_rule(tmp_path, rows, message):
    path = _write(tmp_path, MATRIX_HEAD + rows)
    with pytest.raises(DataError, match=message) as err:
        read_breakage_matrices(path)
    assert str(path) in str(err.value)


def test_matrix_file_header_must_name_classes(tmp_path):
    with pytest.raises(DataError, match="header must start with matrix,parent_class"):
        read_breakage_matrices(_write(tmp_path, "name,parent,a\nT,a,1\n"))
    with pytest.raises(DataError, match="file not found"):
        read_breakage_matrices(tmp_path / "missing.csv")


MIX_HEAD = "test,kind,matrix,a,b\n"


@pytest.mark.parametrize("rows, message", [
    ("M,input,,50,40\n", "line 2: mass fractions sum to 90 %"),
    ("M,input,,120,-20\n", "line 2, column 'a': mass fraction 120 % is outside 0-100 %"),
    ("M,input,,50,50\nM,predicted_thesis,,40,60\n", "line 3, column 'matrix': a "
                                                    "predicted_thesis row must name"),
    ("M,input,T,50,50\n", "column 'matrix': an input row takes no matrix"),
    ("M,output,,50,50\n", "column 'kind': kind must be 'input', 'measured'"),
    ("M,measured,,40,60\n", "line 2, column 'test': measured output of test 'M' has no input"),
    ("M,input,,50,50\nM,input,,50,50\n", "line 3: test 'M' has a second input row"),
])
def test_mixture_file_errors_name_line_column_and_rule(tmp_path, rows, message):
    with pytest.raises(DataError, match=message):
        read_mixtures(_write(tmp_path, MIX_HEAD + rows))


def test_coarse_class_bias_is_predicted_minus_observed_of_the_coarsest_class():
    pred = np.array([[0.2, 0.3, 0.5], [0.25, 0.3, 0.45]])
    np.testing.assert_allclose(coarse_class_bias(pred, [0.2, 0.25, 0.55]), [-0.05, -0.1])


# ----------------------------------------------------------------------------- Bayesian model

def _model_point(model, values):
    """Value-variable point (transformed space) from natural-space values."""
    point = {}
    for rv in model.free_RVs:
        value_var, transform = model.rvs_to_values[rv], model.rvs_to_transforms.get(rv)
        v = np.asarray(values[rv.name], dtype=np.float64)  # a Python 800.0 would be float32
        point[value_var.name] = (transform.forward(v, *rv.owner.inputs).eval()
                                 if transform is not None else v)
    return point


@pytest.mark.parametrize("concentration", ["shared", "per_row"])
def test_logp_equals_scipy_dirichlet_sums(mats, concentration):
    """log p = LogNormal(c | ln 1000, 1.5) + sum_k Dirichlet(theta_k | 1.5)
    + sum_k sum_r Dirichlet(T_r[k, :k] | c_k theta_k), evaluated with SciPy."""
    reps = [mats[k] for k in REPLICATES]
    model, arr = build_breakage_matrix_model(reps, concentration=concentration, theta_alpha=1.5)
    theta = {k: np.linspace(1, 2, k) / np.linspace(1, 2, k).sum() for k in range(2, 6)}
    c = 800.0 if concentration == "shared" else np.array([500.0, 900.0, 1200.0, 2000.0])
    got = model.compile_logp(jacobian=False)(_model_point(
        model, {"concentration": c, **{f"theta_row{k}": v for k, v in theta.items()}}))
    c_rows = np.broadcast_to(c, (4,))
    expected = st.lognorm.logpdf(np.atleast_1d(c), s=1.5, scale=1000.0).sum()
    for k, th in theta.items():
        expected += st.dirichlet.logpdf(th, np.full(k, 1.5))
        renormalised = [mats[r].values[k - 1, :k] / mats[r].values[k - 1, :k].sum()
                        for r in REPLICATES]
        expected += sum(st.dirichlet.logpdf(y, c_rows[k - 2] * th) for y in renormalised)
    assert got == pytest.approx(expected, rel=1e-12)


def test_model_refuses_bad_settings_and_data(mats):
    reps = [mats[k] for k in REPLICATES]
    with pytest.raises(SceneError, match="concentration must be one of"):
        build_breakage_matrix_model(reps, concentration="per_replicate")
    with pytest.raises(SceneError, match="theta_alpha must be a number > 0"):
        build_breakage_matrix_model(reps, theta_alpha=0.0)
    with pytest.raises(DataError, match=">= 2 replicate matrices"):
        replicate_arrays(reps[:1])
    zero = breakage_matrix(_set(GOOD.copy(), (2, 1), 0.0, (2, 2), 0.9), name="Z")
    with pytest.raises(DataError, match=r"matrix 'Z', row 3 .*t_32 = 0 on the row's support"):
        replicate_arrays([zero, breakage_matrix(GOOD, name="G")])
    with pytest.raises(DataError, match="classes"):
        replicate_arrays([mats["Tm1"], breakage_matrix(GOOD)])
    with pytest.raises(DataError, match="divide percent by 100"):
        mixture_arrays({"M": [0, 25, 25, 25, 25]}, CLASSES)


def test_replicate_draws_have_dirichlet_moments():
    """Row k of a draw ~ Dirichlet(c theta_k): mean theta_k, var theta (1 - theta)/(c + 1)."""
    theta = np.array([[1.0, 0, 0], [0.3, 0.7, 0], [0.1, 0.2, 0.7]])
    c = np.array([50.0, 200.0])
    draws = draw_replicate_matrices(np.broadcast_to(theta, (40000, 3, 3)),
                                    np.broadcast_to(c, (40000, 2)), np.random.default_rng(3))
    np.testing.assert_allclose(draws.sum(axis=-1), 1.0, atol=1e-14)
    assert np.all(np.triu(draws, k=1) == 0) and np.all(draws[:, 0, 0] == 1)
    var = theta * (1 - theta) / (np.array([1.0, 51.0, 201.0])[:, None])
    se = np.sqrt(var / 40000)
    assert np.all(np.abs(draws.mean(axis=0) - theta) <= 4 * se + 1e-15)
    np.testing.assert_allclose(draws.var(axis=0)[1:], var[1:], rtol=0.05, atol=1e-12)


def _fake_idata(mats, mixtures, rng):
    """An InferenceData shaped like calibrate_breakage_matrix's, without sampling."""
    t_bar = mean_matrix([mats[k] for k in REPLICATES]).renormalised().values
    theta = draw_replicate_matrices(np.broadcast_to(t_bar, (2, 200, 5, 5)), 20000.0, rng)
    t_new = draw_replicate_matrices(theta, 1500.0, rng)
    names = [f"NCS{i}" for i in range(1, 8)]
    f = np.stack([mixtures.inputs[n] for n in names])
    pub = np.full((7, 2, 5), np.nan)
    pub[0, 0] = mixtures.predicted()[("NCS1", "Tm1")]
    pub[1, 1] = mixtures.predicted()[("NCS2", "Tm_mean")]
    measured = np.full((7, 5), np.nan)
    measured[1] = [0.14, 0.19, 0.17, 0.16, 0.34]
    coords = {"parent_class": list(CLASSES), "size_class": list(CLASSES), "mixture": names,
              "published_matrix": ["Tm1", "Tm_mean"]}
    mix = ["mixture", "size_class"]
    return az.from_dict(
        posterior={"theta": theta, "p_mean": predict(f, theta[:, :, None])},
        posterior_predictive={"T_replicate": t_new, "p_replicate": predict(f, t_new[:, :, None])},
        constant_data={"f": f, "p_plugin": predict(f, t_bar), "p_published": pub,
                       "p_measured": measured},
        coords=coords,
        dims={"theta": ["parent_class", "size_class"], "T_replicate": ["parent_class",
                                                                       "size_class"],
              "p_mean": mix, "p_replicate": mix, "f": mix, "p_plugin": mix,
              "p_published": ["mixture", "published_matrix", "size_class"], "p_measured": mix})


def test_figures_draw_matrix_cells_and_mixture_bands(mats, mixtures, tmp_path):
    idata = _fake_idata(mats, mixtures, np.random.default_rng(0))
    fig = Figure(figsize=(13, 5), layout="constrained")
    left, right = fig.subplots(1, 2, width_ratios=[1, 1.4])
    plot_breakage_matrix(left, idata)
    texts = [t.get_text() for t in left.texts]
    assert len(texts) == 15 and texts[0] == "1.00\n(fixed)"
    assert all("\n[" in t for t in texts[1:])
    assert [t.get_text() for t in left.get_yticklabels()] == list(CLASSES)
    plot_mixture_predictions(right, idata, "NCS2")
    labels = right.get_legend_handles_labels()[1]
    assert "measured" in labels and "thesis, printed (f·Tm_mean)" in labels
    assert any("under-predicts the coarsest class" in t.get_text() for t in right.texts)
    fig.savefig(tmp_path / "matrix.png", dpi=80)
    fig2 = Figure()
    image = plot_breakage_matrix(fig2.add_subplot(), mats["Tm1"], colorbar=False)
    assert image.get_array().mask[0, 1]
    assert [t.get_text() for t in fig2.axes[0].texts][3:6] == ["0.166", "0.219", "0.615"]


def test_mixture_coarse_bias_reads_draws_from_the_inference_data(mats, mixtures):
    idata = _fake_idata(mats, mixtures, np.random.default_rng(1))
    observed = {"NCS2": np.array([0.14, 0.19, 0.17, 0.16, 0.34])}
    bias = mixture_coarse_bias(idata, observed)
    assert bias.dims == ("chain", "draw", "mixture")
    expected = idata.posterior_predictive["p_replicate"].sel(mixture="NCS2").values[..., -1] - 0.34
    np.testing.assert_allclose(bias.sel(mixture="NCS2").values, expected)
    assert float((bias < 0).mean()) > 0.9  # 0.34 lies above the predicted ~0.323
    with pytest.raises(KeyError, match="no mixtures"):
        mixture_coarse_bias(idata, {"NCS9": observed["NCS2"]})


# ----------------------------------------------------------------------------- sampling

@pytest.mark.slow
def test_calibrates_the_thesis_replicates(mats, mixtures, tmp_path):
    table = mixtures.select([f"NCS{i}" for i in range(1, 8)])
    idata = calibrate_breakage_matrix(
        [mats[k] for k in REPLICATES], table,
        SamplerSettings(draws=400, tune=400, chains=2, cores=2, progressbar=False))
    post, pp, cd = idata.posterior, idata.posterior_predictive, idata.constant_data
    assert post["theta"].dims == ("chain", "draw", "parent_class", "size_class")
    assert post["p_mean"].dims == pp["p_replicate"].dims == ("chain", "draw", "mixture",
                                                             "size_class")
    assert post["mixture"].values.tolist() == [f"NCS{i}" for i in range(1, 8)]
    assert post["size_class"].values.tolist() == list(CLASSES)
    np.testing.assert_allclose(post["theta"].values.sum(-1), 1.0, atol=1e-12)
    np.testing.assert_allclose(pp["p_replicate"].values.sum(-1), 1.0, atol=1e-12)
    assert np.all(np.triu(post["theta"].values, k=1) == 0)
    t_bar = mean_matrix([mats[k] for k in REPLICATES]).values
    assert np.max(np.abs(post["theta"].mean(("chain", "draw")).values - t_bar)) < 0.01
    np.testing.assert_allclose(cd["p_plugin"].values, predict(cd["f"].values,
                                                              cd["T_mean_replicates"].values))
    assert cd["p_published"].sel(mixture="NCS1", published_matrix="Tm2").values[0] == 0.158
    # the replicate-level predictive is wider than the mean composition's
    assert float(pp["p_replicate"].std(("chain", "draw")).mean()) > 1.5 * float(
        post["p_mean"].std(("chain", "draw")).mean())
    for group in ("posterior", "posterior_predictive", "observed_data", "constant_data"):
        for name, var in idata[group].data_vars.items():
            assert {"units", "long_name"} <= set(var.attrs), (group, name)
    az.from_netcdf(idata.to_netcdf(str(tmp_path / "bm.nc")))  # writes and reads back
    assert float(az.rhat(idata, var_names=["theta_row5"])["theta_row5"].max()) < 1.05


@pytest.mark.slow
@pytest.mark.long
def test_recovery_covers_theta_at_close_to_nominal():
    """Three synthetic data sets of 10 replicate matrices each, from a known theta (the
    thesis' mean matrix) and c = 1500: the central 90 % intervals of the 3 x 14 free
    entries of theta should cover the truth ~90 % of the time (required >= 75 %)."""
    truth = read_breakage_matrices(MATRICES, renormalise=True)["Tm_mean"]
    support = np.tril(np.ones((5, 5), bool))
    support[0, 0] = False  # t_11 = 1 is fixed, not inferred
    covered, c_covered = [], []
    for seed in range(3):
        reps = simulate_replicates(truth.values, 1500.0, 10, truth.classes, random_seed=seed)
        idata = calibrate_breakage_matrix(reps, None, SamplerSettings(
            draws=500, tune=500, chains=2, cores=2, progressbar=False, random_seed=seed))
        theta = idata.posterior["theta"].values.reshape(-1, 5, 5)
        lo, hi = np.quantile(theta, [0.05, 0.95], axis=0)
        covered.extend(((lo <= truth.values) & (truth.values <= hi))[support])
        c_lo, c_hi = np.quantile(idata.posterior["concentration"].values, [0.05, 0.95])
        c_covered.append(c_lo <= 1500.0 <= c_hi)
    assert len(covered) == 42
    assert np.mean(covered) >= 0.75
    assert sum(c_covered) >= 2


def test_mixture_arrays_collect_published_and_measured_outputs(mixtures, tmp_path):
    names, f, extra = mixture_arrays(mixtures.select(["NCS1", "NCS2"]), CLASSES)
    assert names == ("NCS1", "NCS2") and f.shape == (2, 5)
    p, published = extra["p_published"]
    assert published == ("Tm1", "Tm2", "Tm3", "Tm_mean")
    assert np.isfinite(p[0, :3]).all() and np.isnan(p[0, 3]).all()  # NCS1: Tm1-Tm3 only
    assert np.isnan(p[1, :3]).all() and p[1, 3, 4] == 0.324  # NCS2: Tm_mean (T4.11)
    path = _write(tmp_path, "test,kind,matrix,a,b\nM,input,,50,50\nM,measured,,30,70\n")
    _, _, extra = mixture_arrays(read_mixtures(path), ("a", "b"))
    np.testing.assert_allclose(extra["p_measured"], [[0.3, 0.7]])
    with pytest.raises(DataError, match="the mixtures have classes"):
        mixture_arrays(read_mixtures(path), CLASSES)
