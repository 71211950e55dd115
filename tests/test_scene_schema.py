"""The scene schema (issue 6): every refusal names the dotted key, at any depth, before
anything runs. Rules: unknown key (with the closest valid one), missing data file,
prior without a parameter / free parameter without a prior, unit mismatch, and the
sampler choice.

Fast: load_scene only reads TOML and looks at the files a scene names.
"""

from __future__ import annotations

import importlib.metadata
import importlib.util
from pathlib import Path

import pytest

from bayesgran.errors import SceneError
from bayesgran.scene import load_scene

from scenes import DATA, MARKOV, MATRIX, TRIAXIAL, TRUTH, WEIBULL, write_scene

PSD = f'[data]\npath = "{DATA}/bard1993_synthetic.csv"\n'
EVOLUTION = PSD + """
[evolution]
covariate = "stress_kPa"
scale = 0.001
units = "MPa"
[evolution.lambda_p]
law = "exponential"
[evolution.kappa_p]
law = "power_work"
"""
ENERGY = f"""
[data]
path = "{DATA}/energy_carbonate_sand_synthetic.csv"
[evolution]
covariate = "input_work_kPa"
units = "kPa"
[evolution.lambda_p]
law = "hyperbolic_work"
lambda_initial_from_rd = true
"""
def _refused(tmp_path: Path, text: str, key: str, fragment: str) -> SceneError:
    path = write_scene(tmp_path, text)
    with pytest.raises(SceneError) as info:
        load_scene(path)
    message = str(info.value)
    assert info.value.key == key, message
    assert f"{path}, key '{key}': " in message
    assert fragment in message, message
    assert "\n" not in message
    return info.value


# --- unknown keys, at every depth, with the closest valid one --------------------------------

UNKNOWN = [
    ("section", PSD + "[sampeler]\ndraws = 10\n", "sampeler", "did you mean 'sampler'?"),
    ("sampler key", PSD + "[sampler]\ndraw = 10\n", "sampler.draw", "did you mean 'draws'?"),
    ("data key", PSD + 'sample = ["A"]\n', "data.sample", "did you mean 'samples'?"),
    ("prior argument", PSD + '[priors.kappa_p]\ndist = "LogNormal"\nmu = 0.0\nsigm = 1.0\n',
     "priors.kappa_p.sigm", "did you mean 'sigma'?"),
    ("prior dist", PSD + '[priors]\nkappa_p = { dist = "lognormal", mu = 0, sigma = 1 }\n',
     "priors.kappa_p", "did you mean 'LogNormal'?"),
    ("law table key", EVOLUTION.replace('law = "exponential"', 'law = "exponential"\nfix = {}'),
     "evolution.lambda_p.fix", "did you mean 'fixed'?"),
    ("law name", EVOLUTION.replace('"exponential"', '"exponentail"'), "evolution.lambda_p.law",
     "did you mean 'exponential'?"),
    ("law fixed parameter",
     EVOLUTION.replace('law = "power_work"', 'law = "power_work"\nfixed = { w_rf = 293.0 }'),
     "evolution.kappa_p.fixed.w_rf", "did you mean 'w_ref'?"),
    ("law prior argument",
     EVOLUTION + '[evolution.lambda_p.priors.a]\ndist = "LogNormal"\nmu = 0.0\nsgma = 1.0\n',
     "evolution.lambda_p.priors.a.sgma", "did you mean 'sigma'?"),
    ("psd model", PSD + '[model]\npsd = "tongg"\n', "model.psd", "did you mean 'tong'?"),
    ("compare model", PSD + '[compare]\nmodels = ["tong", "fredlun"]\n', "compare.models",
     "did you mean 'fredlund'?"),
    ("sampler method", PSD + '[sampler]\nmethod = "smcc"\n', "sampler.method",
     "did you mean 'smc'?"),
    ("triaxial fixed", TRIAXIAL.replace("mu = 0.1,", "mu = 0.1, e_cs_rf = 0.6,"),
     "triaxial.fixed.e_cs_rf", "did you mean 'e_cs_ref'?"),
]


@pytest.mark.parametrize("text, key, fragment", [c[1:] for c in UNKNOWN],
                         ids=[c[0] for c in UNKNOWN])
def test_unknown_key_names_its_path_and_the_closest_key(tmp_path, text, key, fragment):
    _refused(tmp_path, text, key, fragment)


# --- missing datasets ------------------------------------------------------------------------

MISSING = [
    ("data path", '[data]\npath = "nowhere.csv"\n', "data.path"),
    ("mixtures", MATRIX.replace("mixtures_ch4.csv", "mixtures_nowhere.csv"), "data.mixtures"),
    ("isotropic", TRIAXIAL.replace("changhe_rockfill_isotropic", "nowhere_isotropic"),
     "data.isotropic"),
    ("truth", (TRIAXIAL + TRUTH).replace("triaxial_truth.csv", "nowhere_truth.csv"),
     "triaxial.truth_path"),
]


@pytest.mark.parametrize("text, key", [c[1:] for c in MISSING], ids=[c[0] for c in MISSING])
def test_missing_data_file_names_its_key(tmp_path, text, key):
    error = _refused(tmp_path, text, key, "not found")
    assert "nowhere" in error.rule


def test_data_path_naming_a_folder(tmp_path):
    (tmp_path / "curves").mkdir()
    _refused(tmp_path, '[data]\npath = "curves"\n', "data.path", "is a folder")


def test_data_path_is_relative_to_the_scene_file(tmp_path, monkeypatch):
    (tmp_path / "scenes").mkdir()
    (tmp_path / "curves.csv").touch()
    path = tmp_path / "scenes" / "s.toml"
    path.write_text('[data]\npath = "curves.csv"\n', encoding="utf-8")
    monkeypatch.chdir(tmp_path)  # the file is in the working directory, not next to the scene
    with pytest.raises(SceneError, match="relative to the scene file") as info:
        load_scene(path)
    assert info.value.key == "data.path"
    path.write_text('[data]\npath = "../curves.csv"\n', encoding="utf-8")
    assert load_scene(path).data_path == tmp_path / "curves.csv"


# --- priors and parameters -------------------------------------------------------------------

PRIORS = [
    ("not a parameter of the model", PSD + '[priors]\nm = { dist = "LogNormal", mu = 0, '
     'sigma = 1 }\n', "priors.m", "no parameter 'm' in model 'tong'"),
    ("noise of the other likelihood", PSD + '[priors]\nsigma_passing = { dist = "HalfNormal", '
     "sigma = 0.1 }\n", "priors.sigma_passing", "dirichlet_multinomial likelihood"),
    ("parameter driven by a law", EVOLUTION + '[priors]\nlambda_p = { dist = "LogNormal", '
     "mu = 0, sigma = 1 }\n", "priors.lambda_p", "[evolution.lambda_p.priors]"),
    ("not a parameter of the law", EVOLUTION + '[evolution.lambda_p.priors]\n'
     'c = { dist = "Normal", mu = 0, sigma = 1 }\n', "evolution.lambda_p.priors.c",
     "no parameter 'c' in law 'exponential'"),
    ("law parameter held fixed", ENERGY + '[evolution.lambda_p.priors]\n'
     'lambda_initial = { dist = "LogNormal", mu = 1, sigma = 1 }\n',
     "evolution.lambda_p.priors.lambda_initial", "held fixed"),
    ("weibull parameter not inferred", WEIBULL + '[priors]\nk_c = { dist = "Normal", mu = 0.2, '
     "sigma = 0.1 }\n", "priors.k_c", "infer"),
    ("markov k_c not inferred", MARKOV + '[priors]\nk_c = { dist = "Normal", mu = 0, '
     "sigma = 0.01 }\n", "priors.k_c", "infer_k_c = true"),
    ("markov unknown parameter", MARKOV + '[priors]\nsigma_0 = { dist = "LogNormal", mu = 8, '
     "sigma = 1 }\n", "priors.sigma_0", "did you mean 'sigma0'?"),
    ("argument missing", PSD + '[priors]\nkappa_p = { dist = "LogNormal", mu = 0 }\n',
     "priors.kappa_p.sigma", "'sigma' is missing"),
    ("argument not a number", PSD + '[priors]\nkappa_p = { dist = "LogNormal", mu = 0, '
     'sigma = "wide" }\n', "priors.kappa_p.sigma", "finite number"),
    ("no dist", PSD + "[priors]\nkappa_p = { mu = 0, sigma = 1 }\n", "priors.kappa_p",
     "prior 'dist' must be one of"),
]


@pytest.mark.parametrize("text, key, fragment", [c[1:] for c in PRIORS],
                         ids=[c[0] for c in PRIORS])
def test_prior_without_parameter_names_its_key(tmp_path, text, key, fragment):
    _refused(tmp_path, text, key, fragment)


def test_priors_of_inferred_parameters_are_accepted(tmp_path):
    markov = MARKOV.replace("e0 = 0.67", "e0 = 0.67\ninfer_k_c = true") + (
        '[priors]\nk_c = { dist = "Normal", mu = 0, sigma = 0.01 }\n')
    assert load_scene(write_scene(tmp_path, markov)).kind_spec.infer_k_c
    weibull = WEIBULL.replace("d0_mm = 1.5", 'd0_mm = 1.5\ninfer = ["k_c"]') + (
        '[priors]\nk_c = { dist = "Normal", mu = 0.2, sigma = 0.1 }\n')
    assert "k_c" in load_scene(write_scene(tmp_path, weibull)).kind_spec.priors
    law = EVOLUTION + '[evolution.lambda_p.priors]\na = { dist = "LogNormal", mu = 0, sigma = 1 }\n'
    assert "a" in load_scene(write_scene(tmp_path, law)).evolution.laws["lambda_p"].priors


def test_free_parameter_without_default_prior(tmp_path, monkeypatch):
    def without_kappa(model, dmax):
        priors = default_priors(model, dmax)
        del priors["kappa_p"]
        return priors

    import bayesgran.inference.priors as priors_module

    default_priors = priors_module.default_priors
    monkeypatch.setattr(priors_module, "default_priors", without_kappa)
    _refused(tmp_path, PSD, "priors.kappa_p", "has no default prior")
    given = PSD + '[priors]\nkappa_p = { dist = "LogNormal", mu = 0, sigma = 1 }\n'
    assert load_scene(write_scene(tmp_path, given)).spec.priors["kappa_p"]["dist"] == "LogNormal"


# --- units -----------------------------------------------------------------------------------

UNITS = [
    ("number with its unit", PSD + '[model]\ndmax_mm = "2 mm"\n', "model.dmax_mm",
     "without its unit: dmax_mm = 2"),
    ("another length unit", PSD + '[model]\ndmax_mm = "2360 um"\n', "model.dmax_mm",
     "unit mismatch: dmax_mm is in mm, '2360 um' is 2.36 mm; write dmax_mm = 2.36"),
    ("not a length", WEIBULL.replace("d0_mm = 1.5", 'd0_mm = "1.5 kPa"'), "strength.d0_mm",
     "unit mismatch: d0_mm is a length in mm"),
    ("covariate scale", EVOLUTION.replace("scale = 0.001\n", ""), "evolution.scale",
     "'stress_kPa' is in kPa and the law in MPa (evolution.units), so scale = 0.001; got 1"),
    ("covariate quantity", EVOLUTION.replace('units = "MPa"', 'units = "mm"'),
     "evolution.units", "is a stress in kPa, units 'mm' a length"),
    ("markov stress column", MARKOV + 'stress_column = "stress_MPa"\n', "markov.stress_column",
     "read in kPa, 'stress_MPa' is in MPa"),
    ("initial range column", PSD + '[indices]\ninitial_range_column = "initial_psd_um"\n',
     "indices.initial_range_column", "read in mm, 'initial_psd_um' is in um"),
    ("prior with a unit", PSD + '[priors]\nkappa_p = { dist = "LogNormal", mu = "0 mm", '
     "sigma = 1 }\n", "priors.kappa_p.mu", "the parameter's own units"),
]


@pytest.mark.parametrize("text, key, fragment", [c[1:] for c in UNITS],
                         ids=[c[0] for c in UNITS])
def test_unit_mismatch_names_the_key_and_the_unit(tmp_path, text, key, fragment):
    _refused(tmp_path, text, key, fragment)


def test_agreeing_units_are_accepted(tmp_path):
    scene = load_scene(write_scene(tmp_path, EVOLUTION))
    assert scene.evolution.scale == 0.001 and scene.evolution.units == "MPa"
    scene = load_scene(write_scene(tmp_path, ENERGY))  # kPa to kPa, scale 1 by default
    assert scene.evolution.scale == 1.0


# --- sampler choice --------------------------------------------------------------------------

SAMPLER = [
    ("smc with tune", PSD + '[sampler]\nmethod = "smc"\ntune = 500\n', "sampler.tune",
     "SMC tunes its tempering stages itself"),
    ("smc with a nuts sampler", PSD + '[sampler]\nmethod = "smc"\nnuts_sampler = "numpyro"\n',
     "sampler.nuts_sampler", "a NUTS setting"),
    ("smc on a weibull scene", WEIBULL + '[sampler]\nmethod = "smc"\n', "sampler.method",
     "SMC runs PSD scenes"),
    ("triaxial smc", TRIAXIAL + '[sampler]\nmethod = "smc"\n', "sampler.method",
     'method = "nuts" (from its Laplace start) or "laplace"'),
    ("triaxial sampler.nuts_sampler", TRIAXIAL + '[sampler]\nnuts_sampler = "numpyro"\n',
     "sampler.nuts_sampler", "[triaxial] nuts_sampler"),
    ("laplace on a psd scene", PSD + '[sampler]\nmethod = "laplace"\n', "sampler.method",
     'method = "laplace" runs triaxial scenes'),
    ("fallback without laplace", TRIAXIAL + '[sampler]\nfallback = "none"\n',
     "sampler.fallback", 'a setting of method = "laplace"'),
    ("unknown fallback", TRIAXIAL + '[sampler]\nmethod = "laplace"\nfallback = "smc"\n',
     "sampler.fallback", "must be one of ['nuts', 'none']"),
    ("unknown nuts sampler", PSD + '[sampler]\nnuts_sampler = "nutpie"\n',
     "sampler.nuts_sampler", "must be one of ['pymc', 'numpyro', 'blackjax']"),
]


@pytest.mark.parametrize("text, key, fragment", [c[1:] for c in SAMPLER],
                         ids=[c[0] for c in SAMPLER])
def test_bad_sampler_choice_names_its_key(tmp_path, text, key, fragment):
    _refused(tmp_path, text, key, fragment)


def test_sampler_choice_is_read(tmp_path):
    smc = PSD + '[sampler]\nmethod = "smc"\ndraws = 500\n'
    smc = load_scene(write_scene(tmp_path, smc)).sampler
    assert (smc.method, smc.draws, smc.nuts_sampler) == ("smc", 500, "pymc")
    jax = load_scene(write_scene(tmp_path, PSD + '[sampler]\nnuts_sampler = "numpyro"\n')).sampler
    assert (jax.method, jax.nuts_sampler) == ("nuts", "numpyro")
    assert load_scene(write_scene(tmp_path, PSD)).sampler.method == "nuts"
    laplace = TRIAXIAL + '[sampler]\nmethod = "laplace"\n'
    assert load_scene(write_scene(tmp_path, laplace)).sampler.method == "laplace"
    assert load_scene(write_scene(tmp_path, laplace)).sampler.fallback == "nuts"
    stop = load_scene(write_scene(tmp_path, laplace + 'fallback = "none"\n')).sampler
    assert (stop.method, stop.fallback) == ("laplace", "none")


def test_jax_sampler_not_installed(tmp_path, monkeypatch):
    find_spec = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec",
                        lambda name, *a: None if name == "numpyro" else find_spec(name, *a))
    _refused(tmp_path, PSD + '[sampler]\nnuts_sampler = "numpyro"\n', "sampler.nuts_sampler",
             'pip install -e ".[constitutive]"')


@pytest.mark.parametrize("version, refused", [("1.7.1", True), ("1.5.2", False)])
def test_blackjax_versions_pymc_cannot_drive(tmp_path, monkeypatch, version, refused):
    """pm.sample(nuts_sampler="blackjax") passes blackjax >= 1.6 a stale progress_bar
    argument (PyMC issue 8367); those versions are refused before anything runs."""
    real = importlib.metadata.version
    monkeypatch.setattr(importlib.metadata, "version",
                        lambda name: version if name == "blackjax" else real(name))
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: object())
    text = PSD + '[sampler]\nnuts_sampler = "blackjax"\n'
    if refused:
        _refused(tmp_path, text, "sampler.nuts_sampler", "PyMC issue 8367")
    else:
        assert load_scene(write_scene(tmp_path, text)).sampler.nuts_sampler == "blackjax"


# --- before anything runs --------------------------------------------------------------------

def test_validate_stops_at_the_schema(tmp_path, capsys, monkeypatch):
    """A nested unknown key ends `bayesgran validate` before the data are read."""
    from bayesgran import kinds
    from bayesgran.cli import main

    def refuse(scene):
        raise AssertionError("the data were read although the scene is invalid")

    monkeypatch.setattr(kinds, "load_data", refuse)
    path = write_scene(tmp_path, PSD + '[priors.kappa_p]\ndist = "LogNormal"\nmu = 0\nsd = 1\n')
    assert main(["validate", str(path)]) == 2
    err = capsys.readouterr().err
    assert "key 'priors.kappa_p.sd'" in err and "takes ['mu', 'sigma']" in err
