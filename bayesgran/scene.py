"""Scene files: one calibration scenario in TOML, validated before anything runs.

A scene names its data, the PSD model, the likelihood, priors, sampler settings,
an optional model comparison and the output folder::

    [scene]
    name = "demo"                      # default: the file name without .toml
    description = "Tong model on one synthetic Bard (1993) curve"

    [data]
    path = "../data/bard1993_synthetic.csv"   # relative to the scene file
    samples = ["VS=20MPa"]                    # default: every curve in the file
    d_interp = "log"                          # sieve-data indices between sieves: "log"
                                              # (passing linear in log d) or "linear"

    [model]
    psd = "tong"                       # tong, ggsm, gaudin_meloy, fredlund, rosin_rammler,
                                       # lognormal
    shared = []                        # parameters common to all curves
    dmax_mm = 2.0                      # default: the data's dmax_mm column, else the
                                       # smallest sieve passing 100 %

    [likelihood]
    kind = "dirichlet_multinomial"     # or "normal"
    resolution = 0.001                 # mass unit, fraction of the sample
    class_floor = 0.001                # smallest expected class fraction (default:
                                       # resolution; 0: plain Dirichlet-multinomial)
    noise_per_sample = false           # true: a noise parameter per curve

    [priors]
    kappa_p = { dist = "LogNormal", mu = 0.0, sigma = 1.0 }

    [sampler]
    method = "nuts"                    # or "smc" (pm.sample_smc; PSD scenes): gradient-free,
                                       # multimodal posteriors, log marginal likelihood
    nuts_sampler = "pymc"              # or "numpyro", "blackjax" (JAX NUTS; not with smc)
    draws = 1000                       # per chain (SMC: particles per chain)
    tune = 1000                        # NUTS only
    chains = 4
    cores = 2
    target_accept = 0.9                # NUTS only
    random_seed = 2020

    [compare]
    models = ["tong", "ggsm", "gaudin_meloy", "fredlund"]

    [evolution]                        # instead of [compare]: one law-driven series
    covariate = "stress_kPa"           # metadata column with each curve's load
    scale = 0.001                      # to the law's units (kPa -> MPa)
    units = "MPa"
    predict_at = [15.0, 150.0]         # loads to predict the PSD at
    group = "initial_psd_mm"           # optional: series of several initial gradings
    [evolution.lambda_p]
    law = "exponential"                # see bayesgran.evolution.laws
    per_group = false                  # true: law parameters per group
    fixed = {}                         # law parameters held fixed, e.g. { w_ref = 293.0 }
    lambda_initial_from_rd = false     # T6.5 from the data's rd column
    [evolution.lambda_p.priors]
    a = { dist = "LogNormal", mu = -1.0, sigma = 1.0 }
    [evolution.kappa_p]
    law = "exponential"

    [indices]                          # breakage indices on the posterior (Tong model)
    initial_sample = "no shearing"     # or initial_range_mm = [1.18, 2.36]
                                       # or initial_range_column = "initial_psd_mm"
    du = 2.6                           # ultimate fractal dimension

    [psd_after_tests]                  # joint_triaxial_psd scenes: [triaxial] as a triaxial
                                       # scene's, [data] psd = sieve curves after the tests
    du = 2.7                           # ultimate fractal dimension (sets lambda_pu)
    dmax_mm = 60.0                     # default: the curves' dmax_mm column
    resolution = 0.001                 # mass unit of the sieve likelihood

    [output]
    dir = "reports/demo"               # relative to the working directory

A triaxial scene (``kind = "triaxial"``, see ``models/dobrany_triaxial.toml``) reads lab
files as delivered::

    [data]
    path = ["../data/lab/CID_1.csv", "../data/lab/CID_2.csv"]   # one test or more each
    oedometer = "../data/lab/OED_1.csv"          # or isotropic = "..." (e - p data)
    [data.format.triaxial]                       # also [data.format.oedometer|isotropic]
    header_line = 2                              # label,value metadata lines above it
    columns = { "q [kPa]" = "q_kPa", "epax [%]" = "axial_strain_pct" }
    metadata = { "void ratio at start of shear" = "e_shear" }
    constants = { drainage = "drained" }
    cleaning = { merge_repeated = true, backward_tolerance = 0.002 }  # file units
    limits = { q_kPa = [-2e6, 2e6] }             # widen a plausible range (file units)

    [triaxial]
    free = ["G0", "lam", "M", "N", "e_cs_ref", "m", "d0", "n", "H0"]
    fixed = { mu = 0.2, a = 1.0, b = 5408.0 }
    residuals = "ar1"                  # or "iid" (default: RESIDUAL_DEFAULT)
    k0 = 0.45                          # oedometer K0; default Jaky's 1 - sin phi_cs from M
    test_effects = true                # a scale factor per test and channel (default false)

Every key is checked before anything runs; a mistake is reported with the file and the
dotted key, at any depth (``priors.kappa_p.sigma``, ``evolution.lambda_p.fixed.w_ref``):
an unknown key (with the closest valid one), a data file that does not exist, a prior
for a parameter the model does not have, a free parameter without a prior, and a unit
mismatch. Units: a key ending in a unit (``dmax_mm``, ``d0_mm``) takes a number in that
unit, and a value written with a unit (``"2 mm"``, ``"2000 um"``) is refused with the
number to write; metadata columns named with a unit (``stress_kPa``) must agree with what
reads them: ``[evolution] scale`` must convert the covariate's unit to ``units``, the
Markov stress column is in kPa, the initial-range column in mm.
"""

from __future__ import annotations

import difflib
import importlib.metadata
import importlib.util
import math
import re
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import SceneError
from .evolution.laws import LAWS, get_law
from .inference.calibrate import (NOISE_PARAMETERS, NUTS_SAMPLERS, SAMPLING_METHODS,
                                  CalibrationSpec, SamplerSettings)
from .inference.derived import IndexSpec
from .inference.evolution import EvolutionSpec, LawSpec, default_law_priors
from .inference.priors import ALLOWED_DISTS, default_priors, prior_rule
from .inference.sieve import LIKELIHOODS
from .psd.grading import INTERPOLATIONS
from .psd.models import MODELS

__all__ = ["Scene", "load_scene"]

_SCHEMA = {
    "scene": {"name": str, "description": str, "kind": str},
    "data": {"path": (str, list), "samples": list, "mixtures": str, "replicates": list,
             "isotropic": str, "oedometer": str, "psd": str, "format": dict,
             "d_interp": str},
    "model": {"psd": str, "shared": list, "dmax_mm": float, "fredlund_dm_mm": float},
    "likelihood": {"kind": str, "resolution": float, "class_floor": float,
                   "noise_per_sample": bool},
    "priors": None,  # free-form: parameter name -> prior spec, checked when the model is built
    "sampler": {"method": str, "nuts_sampler": str, "draws": int, "tune": int, "chains": int,
                "cores": int, "target_accept": float, "random_seed": int},
    "compare": {"models": list},
    "evolution": {"covariate": str, "scale": float, "units": str, "group": str,
                  "predict_at": list, "lambda_p": dict, "kappa_p": dict},
    "indices": {"initial_sample": str, "initial_range_mm": list, "initial_range_column": str,
                "du": float},
    "strength": {"d0_mm": float, "infer": list, "k_c": float, "xi": float},
    "matrix": {"concentration": str},
    "markov": {"d_min_mm": float, "d_max_mm": float, "d0_mm": float, "e0": float, "xi": float,
               "k_c": float, "infer_k_c": bool, "stress_column": str},
    "triaxial": {"free": list, "fixed": dict, "rtol": float, "atol": float, "max_steps": int,
                 "nuts_sampler": str, "predictive_draws": int, "truth_path": str,
                 "truth_material": str, "residuals": str, "k0": float,
                 "test_effects": bool},
    "psd_after_tests": {"du": float, "dmax_mm": float, "resolution": float},
    "output": {"dir": str},
}
KINDS = {  # scene kind: (its own section, the sections only PSD scenes take)
    "psd": (None, ()),
    "weibull": ("strength", ("model", "likelihood", "compare", "evolution", "indices")),
    "breakage_matrix": ("matrix", ("model", "likelihood", "compare", "evolution", "indices",
                                   "priors")),
    "markov": ("markov", ("model", "likelihood", "compare", "evolution", "indices")),
    "triaxial": ("triaxial", ("model", "likelihood", "compare", "evolution", "indices")),
    "joint_triaxial_psd": ("psd_after_tests", ("model", "likelihood", "compare", "evolution",
                                               "indices")),
}
"""What a scene calibrates: PSD curves (default), crushing tests (Weibull strength),
replicate breakage matrices, PSDs after compression through the Markov chain,
triaxial and isotropic compression tests (the ch. 8 constitutive model; needs JAX), or
those tests jointly with the sieve curves after them (``joint_triaxial_psd``: its
``[triaxial]`` section as a triaxial scene's, ``[psd_after_tests]``, ``[data] psd``;
see :mod:`bayesgran.inference.joint`)."""
_ALSO_TAKES = {"joint_triaxial_psd": ("triaxial",)}
"""Sections of another kind that a kind takes as well (a joint scene's blocks)."""
_TRIAXIAL_KINDS = ("triaxial", "joint_triaxial_psd")
"""Kinds with the triaxial block: [triaxial], [data] isotropic, NUTS from the Laplace start."""
RESIDUAL_DEFAULT = "ar1"
"""``[triaxial] residuals`` when a scene does not say (see
:mod:`bayesgran.inference.triaxial`): chosen on the measured Dobrany sand by exact
leave-one-test-out (``benchmarks/dobrany_loto.py``, ``reports/bench/dobrany_loto.md``),
where the held-out tests' log density is thousands of nats higher than with independent
noise and the predictive bands hold more of the held-out points. The synthetic scenes,
whose data have independent noise, say ``residuals = "iid"``. A library caller's
:class:`~bayesgran.inference.triaxial_spec.TriaxialSpec` keeps ``"iid"`` unless told."""
_LAW_KEYS = {"law": str, "per_group": bool, "fixed": dict, "priors": dict,
             "lambda_initial_from_rd": bool}
_UNITS = {"um": ("length", 1e-3), "µm": ("length", 1e-3), "mm": ("length", 1.0),
          "cm": ("length", 10.0), "m": ("length", 1e3),
          "Pa": ("stress", 1e-3), "kPa": ("stress", 1.0), "MPa": ("stress", 1e3),
          "GPa": ("stress", 1e6), "N": ("force", 1.0), "kN": ("force", 1e3),
          "1": ("fraction", 1.0), "pct": ("fraction", 0.01), "%": ("fraction", 0.01)}
"""Units a key or column name may end in (``dmax_mm``, ``stress_kPa``): quantity and factor
to mm, kPa, N or a fraction."""
_ONE_LOAD = np.ones(1)
"""A load to ask the law-prior table for its parameter names."""
_NUMBER_WITH_UNIT = re.compile(r"\s*([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)\s*(\S+)\s*")


@dataclass(frozen=True)
class Scene:
    """A validated scene. Paths are resolved (data against the scene file's folder)."""

    path: Path
    name: str
    description: str
    data_path: Path
    samples: tuple[str, ...] | None
    spec: CalibrationSpec
    sampler: SamplerSettings
    compare: tuple[str, ...]
    output_dir: Path
    evolution: EvolutionSpec | None = None
    indices: IndexSpec | None = None
    kind: str = "psd"
    kind_spec: object = None
    mixtures_path: Path | None = None
    replicates: tuple[str, ...] | None = None
    isotropic_path: Path | None = None
    psd_path: Path | None = None
    data_paths: tuple[Path, ...] = ()
    oedometer_path: Path | None = None
    formats: dict | None = None


def _did_you_mean(word: str, choices) -> str:
    """``" (did you mean 'x'?)"`` for the closest of ``choices`` (case-insensitive), or ""."""
    lower = {str(c).lower(): str(c) for c in choices}
    close = difflib.get_close_matches(str(word).lower(), list(lower), n=1, cutoff=0.6)
    return f" (did you mean '{lower[close[0]]}'?)" if close else ""


def _choice(value, choices, path: Path, key: str) -> str:
    """``value`` if it is one of ``choices``, else a SceneError naming ``key``."""
    if value not in choices:
        raise SceneError(f"must be one of {list(choices)}, got {value!r}"
                         f"{_did_you_mean(str(value), choices)}", path, key)
    return value


def _unknown_key(key: str, valid, path: Path, dotted: str, where: str) -> SceneError:
    return SceneError(f"unknown key '{key}'{_did_you_mean(key, valid)}; {where} takes "
                      f"{sorted(valid)}", path, dotted)


def _name_unit(name: str) -> str | None:
    """The unit a key or column name ends in (``dmax_mm`` -> ``"mm"``), or None."""
    head, _, unit = name.rpartition("_")
    return unit if head and unit in _UNITS else None


def _number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _unit_rule(value: str, key: str) -> str | None:
    """What to write instead of a number given with a unit, e.g. ``dmax_mm = "2000 um"``."""
    match = _NUMBER_WITH_UNIT.fullmatch(value)
    want = _name_unit(key.rpartition(".")[2])
    if match is None or want is None:
        return None
    number, unit = float(match[1]), match[2]
    name = key.rpartition(".")[2]
    if unit == want:
        return f"write the number in {want} without its unit: {name} = {number:g}"
    quantity, factor = _UNITS[want]
    if _UNITS.get(unit, ("", 0.0))[0] != quantity:
        return (f"unit mismatch: {name} is a {quantity} in {want}, got {value!r}; write the "
                f"number in {want}")
    converted = number * _UNITS[unit][1] / factor
    return (f"unit mismatch: {name} is in {want}, {value!r} is {converted:g} {want}; write "
            f"{name} = {converted:g}")


def _check_value(item, want: type | tuple, path: Path, key: str) -> None:
    if isinstance(want, tuple):  # one of several types, e.g. a file or a list of files
        if not isinstance(item, want):
            names = " or ".join(w.__name__ for w in want)
            raise SceneError(f"must be {names}, got {type(item).__name__} {item!r}", path, key)
        return
    ok = isinstance(item, want) and not (want is int and isinstance(item, bool))
    if want is float and _number(item):
        ok = True
    if ok:
        return
    rule = _unit_rule(item, key) if isinstance(item, str) and want is float else None
    raise SceneError(rule or f"must be {want.__name__}, got {type(item).__name__} {item!r}",
                     path, key)


def _check_types(raw: dict, path: Path) -> None:
    for section, value in raw.items():
        if section not in _SCHEMA:
            raise SceneError(f"unknown section [{section}]{_did_you_mean(section, _SCHEMA)}; "
                             f"sections: {sorted(_SCHEMA)}", path, section)
        if not isinstance(value, dict):
            raise SceneError(f"'{section}' must be a table [{section}]", path, section)
        keys = _SCHEMA[section]
        if keys is None:
            continue
        for key, item in value.items():
            if key not in keys:
                raise _unknown_key(key, keys, path, f"{section}.{key}", f"[{section}]")
            _check_value(item, keys[key], path, f"{section}.{key}")


def _check_prior(prior, path: Path, key: str) -> None:
    """One prior table ``{ dist = ..., <its arguments> }`` (bayesgran.inference.priors)."""
    if not isinstance(prior, dict):
        raise SceneError("a prior is a table, e.g. { dist = \"LogNormal\", mu = 0, sigma = 1 }",
                         path, key)
    dist = prior.get("dist")
    if not isinstance(dist, str) or dist not in ALLOWED_DISTS:
        raise SceneError(f"prior 'dist' must be one of {sorted(ALLOWED_DISTS)}, got {dist!r}"
                         f"{_did_you_mean(dist, ALLOWED_DISTS) if dist else ''}", path, key)
    args = ALLOWED_DISTS[dist]
    for arg, value in prior.items():
        if arg != "dist" and arg not in args:
            raise _unknown_key(arg, args, path, f"{key}.{arg}", f"a {dist} prior")
    for arg in args:
        if arg not in prior:
            raise SceneError(f"a {dist} prior needs {list(args)}; '{arg}' is missing", path,
                             f"{key}.{arg}")
        value = prior[arg]
        if not (_number(value) and math.isfinite(value)):
            unit = (" (priors are numbers in the parameter's own units, see "
                    "bayesgran.inference.priors)" if isinstance(value, str) else "")
            raise SceneError(f"must be a finite number, got {value!r}{unit}", path,
                             f"{key}.{arg}")
    broken = prior_rule(dist, {arg: prior[arg] for arg in args})
    if broken:
        raise SceneError(broken[1], path, f"{key}.{broken[0]}")


def _check_prior_names(priors: dict, free, path: Path, prefix: str, what: str,
                       fixed: dict | None = None) -> None:
    """Each prior names a free parameter; ``fixed`` maps held parameters to where."""
    for name in priors:
        if fixed and name in fixed:
            raise SceneError(f"'{name}' is held fixed ({fixed[name]}), so it takes no prior",
                             path, f"{prefix}.{name}")
        if name not in free:
            raise SceneError(f"no parameter '{name}' in {what}{_did_you_mean(name, free)}; "
                             f"parameters: {sorted(free)}", path, f"{prefix}.{name}")


def _check_defaults(free, defaults, priors: dict, path: Path, prefix: str, what: str) -> None:
    """Every free parameter has a prior: a default one or the scene's."""
    for name in free:
        if name not in defaults and name not in priors:
            raise SceneError(f"free parameter '{name}' of {what} has no default prior; give "
                             f"one, e.g. {name} = {{ dist = \"LogNormal\", mu = 0.0, "
                             "sigma = 1.0 }", path, f"{prefix}.{name}")


def _str_list(value, path, key, allowed=None) -> tuple[str, ...]:
    if not all(isinstance(v, str) for v in value):
        raise SceneError("must be a list of strings", path, key)
    if allowed is not None:
        bad = [v for v in value if v not in allowed]
        if bad:
            raise SceneError(f"unknown {bad}{_did_you_mean(bad[0], allowed)}; choose from "
                             f"{sorted(allowed)}", path, key)
    return tuple(value)


def _positive(value, path, key, integer=False):
    if value is not None and not value > 0:
        raise SceneError(f"must be > 0, got {value}", path, key)
    return int(value) if integer and value is not None else value


def _sampler(raw: dict, path: Path, kind: str) -> SamplerSettings:
    s = raw.get("sampler", {})
    for key in ("draws", "tune", "chains", "cores"):
        _positive(s.get(key), path, f"sampler.{key}")
    if s.get("random_seed", 0) < 0:
        raise SceneError(f"must be >= 0, got {s['random_seed']}", path, "sampler.random_seed")
    if "target_accept" in s and not 0.5 <= s["target_accept"] < 1:
        raise SceneError("must be in [0.5, 1)", path, "sampler.target_accept")
    _sampler_choice(s, path, kind)
    return SamplerSettings(**{k: (float(v) if k == "target_accept" else v)
                              for k, v in s.items()})


def _sampler_choice(s: dict, path: Path, kind: str) -> None:
    """``method`` and ``nuts_sampler``: known, suited to the scene kind, installed."""
    for key, choices in (("method", SAMPLING_METHODS), ("nuts_sampler", NUTS_SAMPLERS)):
        if key in s and s[key] not in choices:
            raise SceneError(f"must be one of {list(choices)}, got {s[key]!r}"
                             f"{_did_you_mean(s[key], choices)}", path, f"sampler.{key}")
        if key in s and kind in _TRIAXIAL_KINDS:
            raise SceneError("a triaxial scene samples with NUTS from its Laplace start; "
                             "choose the implementation with [triaxial] nuts_sampler", path,
                             f"sampler.{key}")
    if s.get("method") == "smc":
        if kind != "psd":
            raise SceneError(f"SMC runs PSD scenes; a '{kind}' scene is sampled with NUTS "
                             "(its report reads NUTS diagnostics)", path, "sampler.method")
        for key in ("tune", "target_accept", "nuts_sampler"):
            if key in s:
                raise SceneError("a NUTS setting; SMC tunes its tempering stages itself: "
                                 "drop it, or set method = \"nuts\"", path, f"sampler.{key}")
    _jax_sampler_installed(s.get("nuts_sampler", "pymc"), path, "sampler.nuts_sampler")


def _jax_sampler_installed(name: str, path: Path, key: str) -> None:
    """A JAX NUTS must be installed (checked without importing it) and work with PyMC."""
    if name == "pymc":
        return
    if importlib.util.find_spec(name) is None:
        raise SceneError(f"{name} is not installed; install the JAX samplers with "
                         "pip install -e \".[constitutive]\", or use nuts_sampler = \"pymc\"",
                         path, key)
    if name == "blackjax" and _version(importlib.metadata.version("blackjax")) >= (1, 6):
        raise SceneError("pm.sample(nuts_sampler=\"blackjax\") fails during tuning with "
                         "blackjax >= 1.6 (PyMC issue 8367: a stale progress_bar argument); "
                         "use nuts_sampler = \"numpyro\", or pip install \"blackjax<1.6\"",
                         path, key)


def _version(text: str) -> tuple[int, ...]:
    return tuple(int(part) for part in re.findall(r"\d+", text)[:2])


def _law_spec(raw: dict, path: Path, target: str) -> LawSpec:
    key = f"evolution.{target}"
    for k, v in raw.items():
        if k not in _LAW_KEYS:
            raise _unknown_key(k, _LAW_KEYS, path, f"{key}.{k}", "a law table")
        if not isinstance(v, _LAW_KEYS[k]):
            raise SceneError(f"must be {_LAW_KEYS[k].__name__}, got {v!r}", path, f"{key}.{k}")
    if "law" not in raw:
        raise SceneError(f"name the law, e.g. law = \"exponential\"; laws: {sorted(LAWS)}",
                         path, f"{key}.law")
    try:
        law = get_law(raw["law"], target)
    except (KeyError, ValueError) as exc:
        raise SceneError(str(exc).strip("'\"") + _did_you_mean(raw["law"], LAWS), path,
                         f"{key}.law") from None
    _law_parameters(raw, law, path, key)
    return LawSpec(law=raw["law"], priors=raw.get("priors", {}),
                   fixed={k: float(v) for k, v in raw.get("fixed", {}).items()},
                   per_group=raw.get("per_group", False),
                   lambda_initial_from_rd=raw.get("lambda_initial_from_rd", False))


def _law_parameters(raw: dict, law, path: Path, key: str) -> None:
    """Fixed values and priors of a law table name the law's parameters.

    The free parameters are those with a default prior
    (:func:`bayesgran.inference.evolution.default_law_priors`; their names do not
    depend on the loads, their values do); fixed ones may be any parameter of the law.
    """
    free = list(default_law_priors(law.name, _ONE_LOAD))
    fixed = raw.get("fixed", {})
    for name, value in fixed.items():
        if name not in set(law.params) | set(free):
            raise SceneError(f"law '{law.name}' has no parameter '{name}'"
                             f"{_did_you_mean(name, law.params)}; parameters: "
                             f"{list(law.params)}", path, f"{key}.fixed.{name}")
        if not _number(value):
            raise SceneError(f"a fixed law parameter is a number, got {value!r}", path,
                             f"{key}.fixed.{name}")
    held = {name: f"{key}.fixed" for name in fixed}
    if raw.get("lambda_initial_from_rd", False):
        if "lambda_initial" not in law.params:
            raise SceneError(f"law '{law.name}' has no lambda_initial to take from RD", path,
                             f"{key}.lambda_initial_from_rd")
        held["lambda_initial"] = f"{key}.lambda_initial_from_rd"
    priors = raw.get("priors", {})
    _check_prior_names(priors, [p for p in free if p not in held], path, f"{key}.priors",
                       f"law '{law.name}'", held)
    for name, prior in priors.items():
        _check_prior(prior, path, f"{key}.priors.{name}")


def _evolution(raw: dict, path: Path, psd: str) -> EvolutionSpec | None:
    evo = raw.get("evolution")
    if evo is None:
        return None
    if psd != "tong":
        raise SceneError("evolution laws are written for the Tong model", path, "model.psd")
    if "covariate" not in evo:
        raise SceneError("name the metadata column holding each curve's load, e.g. "
                         "covariate = \"stress_kPa\"", path, "evolution.covariate")
    laws = {t: _law_spec(evo[t], path, t) for t in ("lambda_p", "kappa_p") if t in evo}
    if not laws:
        raise SceneError("give a law for lambda_p and/or kappa_p ([evolution.lambda_p])",
                         path, "evolution")
    if any(ls.per_group for ls in laws.values()) and "group" not in evo:
        raise SceneError("per_group laws need the group column", path, "evolution.group")
    predict_at = evo.get("predict_at")
    if predict_at is not None and not all(
            isinstance(v, (int, float)) and not isinstance(v, bool) and v >= 0
            for v in predict_at):
        raise SceneError("predict_at is a list of loads >= 0 in the law's units", path,
                         "evolution.predict_at")
    return EvolutionSpec(covariate=evo["covariate"], laws=laws,
                         scale=float(_positive(evo.get("scale", 1.0), path, "evolution.scale")),
                         units=evo.get("units", ""), group=evo.get("group"),
                         predict_at=None if predict_at is None else tuple(map(float, predict_at)))


def _indices(raw: dict, path: Path, psd: str) -> IndexSpec | None:
    section = raw.get("indices")
    if section is None:
        return None
    if psd != "tong":
        raise SceneError("breakage indices on posterior draws are computed for the Tong model",
                         path, "model.psd")
    rng = section.get("initial_range_mm")
    if rng is not None and (len(rng) != 2 or not all(
            isinstance(v, (int, float)) and not isinstance(v, bool) for v in rng)
            or not 0 < rng[0] < rng[1]):
        raise SceneError(f"initial_range_mm is [dmin, dmax] in mm with 0 < dmin < dmax, "
                         f"got {rng}", path, "indices.initial_range_mm")
    try:
        return IndexSpec(initial_sample=section.get("initial_sample"),
                         initial_range_mm=None if rng is None else tuple(map(float, rng)),
                         initial_range_column=section.get("initial_range_column"),
                         du=float(section.get("du", 2.6)))
    except SceneError as exc:
        raise SceneError(exc.rule, path, exc.key) from None


def _kind(raw: dict, path: Path) -> str:
    kind = raw.get("scene", {}).get("kind", "psd")
    if kind not in KINDS:
        raise SceneError(f"unknown scene kind '{kind}'; kinds: {sorted(KINDS)}", path,
                         "scene.kind")
    own, psd_only = KINDS[kind]
    for section in raw:
        if section in psd_only:
            raise SceneError(f"a '{kind}' scene has no [{section}] section", path, section)
        if section in {s for s, _ in KINDS.values() if s} - {own, *_ALSO_TAKES.get(kind, ())}:
            raise SceneError(f"[{section}] belongs to another scene kind; this scene is "
                             f"'{kind}' ([scene] kind)", path, section)
    data = raw.get("data", {})
    if kind != "breakage_matrix" and ({"mixtures", "replicates"} & set(data)):
        raise SceneError("mixtures and replicates are keys of breakage_matrix scenes", path,
                         "data")
    for key in ("isotropic", "oedometer"):
        if kind not in _TRIAXIAL_KINDS and key in data:
            raise SceneError(f"{key} is a key of triaxial scenes", path, f"data.{key}")
    blocks = ({"sieve"} if kind in ("psd", "markov", "joint_triaxial_psd") else set()) | (
        {"triaxial", "isotropic", "oedometer"} if kind in _TRIAXIAL_KINDS else set()) | (
        {"crushing"} if kind == "weibull" else set())
    for block in data.get("format", {}) if isinstance(data.get("format"), dict) else ():
        if block in _FORMAT_BLOCKS and block not in blocks:
            raise SceneError(f"[data.format.{block}] does not apply to a '{kind}' scene; it "
                             f"takes {sorted(blocks) or 'none'}", path, f"data.format.{block}")
    if kind == "joint_triaxial_psd" and "oedometer" in data:
        raise SceneError("the joint triaxial + PSD model has no oedometer block yet; use a "
                         "triaxial scene for oedometer data", path, "data.oedometer")
    if kind not in _TRIAXIAL_KINDS and isinstance(data.get("path"), list):
        raise SceneError("a list of data files is taken by triaxial scenes; this scene reads "
                         "one file", path, "data.path")
    if (kind == "joint_triaxial_psd") != ("psd" in data):
        raise SceneError("a joint_triaxial_psd scene names the sieve curves after its tests, "
                         "[data] psd = \"...\" (and only such a scene)", path, "data.psd")
    return kind


def _kind_spec(kind: str, raw: dict, path: Path):
    """The calibration spec of a non-PSD scene kind."""
    section = raw.get(KINDS[kind][0] or "", {})
    if kind == "weibull":
        from .inference.strength import StrengthSpec
        infer = _str_list(section.get("infer", []), path, "strength.infer", {"k_c", "xi"})
        _check_prior_names(raw.get("priors", {}), ["m", "sigma0", *infer], path, "priors",
                           "the Weibull strength model",
                           {n: "[strength]; list it in [strength] infer to infer it"
                            for n in ("k_c", "xi") if n not in infer})
        return StrengthSpec(d0_mm=_positive(section.get("d0_mm"), path, "strength.d0_mm"),
                            priors=raw.get("priors", {}), infer=infer,
                            k_c=float(section.get("k_c", 0.25)),
                            xi=float(_positive(section.get("xi", 1.0), path, "strength.xi")))
    if kind == "breakage_matrix":
        conc = section.get("concentration", "shared")
        if conc not in ("shared", "per_row"):
            raise SceneError(f"must be 'shared' or 'per_row', got {conc!r}", path,
                             "matrix.concentration")
        return {"concentration": conc}
    if kind == "triaxial":
        return _triaxial_spec(section, raw, path)
    if kind == "joint_triaxial_psd":
        return _joint_spec(section, raw, path)
    from .inference.markov import MarkovSpec, default_markov_priors
    for key in ("d_min_mm", "d_max_mm", "d0_mm", "e0"):
        if key not in section:
            raise SceneError("a markov scene gives the initial grading d_min_mm, d_max_mm, "
                             "the reference size d0_mm and the void ratio e0", path,
                             f"markov.{key}")
        _positive(section[key], path, f"markov.{key}")
    if not section["d_min_mm"] < section["d_max_mm"]:
        raise SceneError("d_min_mm must be below d_max_mm", path, "markov.d_min_mm")
    infer_k_c = section.get("infer_k_c", False)
    _check_prior_names(raw.get("priors", {}), [n for n in default_markov_priors(_ONE_LOAD)
                                               if infer_k_c or n != "k_c"],
                       path, "priors", "the Markov-chain model",
                       None if infer_k_c else {"k_c": "[markov] k_c; set infer_k_c = true "
                                                      "to infer it"})
    return MarkovSpec(d_min=float(section["d_min_mm"]), d_max=float(section["d_max_mm"]),
                      d0=float(section["d0_mm"]), e0=float(section["e0"]),
                      xi=float(_positive(section.get("xi", 1.0), path, "markov.xi")),
                      k_c=float(section.get("k_c", 0.0015)),
                      infer_k_c=infer_k_c,
                      stress_column=section.get("stress_column", "stress_kPa"),
                      priors=raw.get("priors", {}))


def _triaxial_spec(section: dict, raw: dict, path: Path) -> dict:
    """The [triaxial] section, checked without importing JAX (the spec is built later)."""
    from .constitutive.model import PARAM_NAMES

    free = _str_list(section.get("free", []), path, "triaxial.free", set(PARAM_NAMES))
    fixed = section.get("fixed", {})
    for name, value in fixed.items():
        if name not in PARAM_NAMES:
            raise SceneError(f"unknown parameter{_did_you_mean(name, PARAM_NAMES)}; the model "
                             f"has {list(PARAM_NAMES)}", path, f"triaxial.fixed.{name}")
        if not isinstance(value, (int, float)) or isinstance(value, bool):
            raise SceneError(f"a fixed parameter is a number, got {value!r}", path,
                             f"triaxial.fixed.{name}")
    for key in ("rtol", "atol", "max_steps", "predictive_draws"):
        _positive(section.get(key), path, f"triaxial.{key}")
    sampler = section.get("nuts_sampler", "pymc")
    if sampler not in NUTS_SAMPLERS:
        raise SceneError(f"must be 'pymc', 'numpyro' or 'blackjax', got {sampler!r}", path,
                         "triaxial.nuts_sampler")
    _jax_sampler_installed(sampler, path, "triaxial.nuts_sampler")
    if ("truth_path" in section) != ("truth_material" in section):
        raise SceneError("give both truth_path and truth_material (or neither)", path,
                         "triaxial.truth_path")
    spec = {"free": free, "fixed": {k: float(v) for k, v in fixed.items()},
            "priors": raw.get("priors", {}), "rtol": float(section.get("rtol", 1e-6)),
            "atol": float(section.get("atol", 1e-9)),
            "max_steps": int(section.get("max_steps", 10000)), "nuts_sampler": sampler,
            "predictive_draws": int(section.get("predictive_draws", 200)),
            "truth_path": _resolve(path, section["truth_path"], "triaxial.truth_path")
            if "truth_path" in section else None,
            "truth_material": section.get("truth_material"),
            "residuals": section.get("residuals", RESIDUAL_DEFAULT),
            "k0": None if "k0" not in section else float(section["k0"]),
            "test_effects": bool(section.get("test_effects", False))}
    from .inference.triaxial_spec import TriaxialSpec
    try:
        TriaxialSpec(free=spec["free"], fixed=spec["fixed"], priors=spec["priors"],
                     residuals=spec["residuals"], k0=spec["k0"],
                     test_effects=spec["test_effects"]).check(path)
    except SceneError as exc:
        raise SceneError(exc.rule, path, exc.key) from None
    return spec


def _joint_spec(section: dict, raw: dict, path: Path) -> dict:
    """[triaxial] and [psd_after_tests] of a joint scene, checked without importing JAX;
    the [priors] of the sieve block (``PSD_PRIORS``) go to the latter."""
    from .inference.joint_spec import PSD_PRIORS

    priors = raw.get("priors", {})
    if "lambda_p" in priors:
        raise SceneError("the lambda_p of the curves after the tests follow from B_lambda; "
                         "the initial grading's takes its prior as priors.lambda_pi", path,
                         "priors.lambda_p")
    du = section.get("du", 2.6)
    if not 0 < du < 3:
        raise SceneError(f"the ultimate fractal dimension is in (0, 3), got {du}", path,
                         "psd_after_tests.du")
    resolution = section.get("resolution", 1e-3)
    if not 0 < resolution <= 0.05:
        raise SceneError(f"must be in (0, 0.05] (fraction of mass), got {resolution}", path,
                         "psd_after_tests.resolution")
    triaxial = {k: v for k, v in priors.items() if k not in PSD_PRIORS}
    spec = _triaxial_spec(raw.get("triaxial", {}), {**raw, "priors": triaxial}, path)
    spec["psd"] = {"du": float(du), "resolution": float(resolution),
                   "dmax_mm": _positive(section.get("dmax_mm"), path,
                                        "psd_after_tests.dmax_mm"),
                   "priors": {k: v for k, v in priors.items() if k in PSD_PRIORS}}
    return spec


def _psd_spec(raw: dict, path: Path) -> CalibrationSpec:
    """The [model], [likelihood] and [priors] of a PSD scene (defaults for other kinds)."""
    model = raw.get("model", {})
    psd = model.get("psd", "tong")
    if psd not in MODELS:
        raise SceneError(f"unknown PSD model '{psd}'{_did_you_mean(psd, MODELS)}; choose from "
                         f"{sorted(MODELS)}", path, "model.psd")
    lik = raw.get("likelihood", {})
    kind = lik.get("kind", "dirichlet_multinomial")
    if kind not in LIKELIHOODS:
        raise SceneError(f"unknown likelihood '{kind}'{_did_you_mean(kind, LIKELIHOODS)}; "
                         f"choose from {list(LIKELIHOODS)}", path, "likelihood.kind")
    resolution = lik.get("resolution", 1e-3)
    if not 0 < resolution <= 0.05:
        raise SceneError(f"must be in (0, 0.05] (fraction of mass), got {resolution}",
                         path, "likelihood.resolution")
    floor = lik.get("class_floor")
    if floor is not None and not 0 <= floor <= 0.01:
        raise SceneError(f"must be in [0, 0.01] (fraction of mass per sieve class), got "
                         f"{floor}", path, "likelihood.class_floor")
    noise = tuple(NOISE_PARAMETERS.values())
    params = set(MODELS[psd].params) | set(noise)
    shared = _str_list(model.get("shared", []), path, "model.shared", params)
    return CalibrationSpec(
        model=psd, likelihood=kind, priors=raw.get("priors", {}),
        shared=tuple(shared) + (() if lik.get("noise_per_sample", False) else noise),
        dmax_mm=_positive(model.get("dmax_mm"), path, "model.dmax_mm"),
        resolution=float(resolution),
        class_floor=None if floor is None else float(floor),
        d_interp=_choice(raw.get("data", {}).get("d_interp", "log"), INTERPOLATIONS, path,
                         "data.d_interp"),
        fredlund_dm_mm=_positive(model.get("fredlund_dm_mm", 0.001), path,
                                 "model.fredlund_dm_mm"))


def _psd_prior_names(spec: CalibrationSpec, evolution: EvolutionSpec | None,
                     path: Path) -> None:
    """[priors] of a PSD scene: parameters of the model and likelihood, each with a prior.

    A PSD parameter that follows an evolution law has no prior of its own (its law
    parameters take theirs in ``[evolution.<parameter>.priors]``).
    """
    laws = {t: f"[evolution.{t}] law; its law parameters take priors in "
               f"[evolution.{t}.priors]" for t in (evolution.laws if evolution else ())}
    free = [p for p in MODELS[spec.model].params if p not in laws]
    free.append(NOISE_PARAMETERS[spec.likelihood])
    what = f"model '{spec.model}' with the {spec.likelihood} likelihood"
    _check_prior_names(spec.priors, free, path, "priors", what, laws)
    _check_defaults(free, default_priors(spec.model, 1.0), spec.priors, path, "priors", what)


def _compare(raw: dict, path: Path, spec: CalibrationSpec, evolution) -> tuple[str, ...]:
    compare = _str_list(raw.get("compare", {}).get("models", []), path, "compare.models",
                        set(MODELS))
    if compare and spec.likelihood != "dirichlet_multinomial":
        raise SceneError("model comparison needs the dirichlet_multinomial likelihood",
                         path, "compare.models")
    if evolution is not None and compare:
        raise SceneError("a scene either compares PSD models or calibrates an evolution law",
                         path, "compare.models")
    if len(set(compare)) == 1:
        raise SceneError("list at least two different models to compare", path,
                         "compare.models")
    return compare


def _samples(data: dict, path: Path) -> tuple[str, ...] | None:
    samples = data.get("samples")
    if samples is None:
        return None
    samples = _str_list(samples, path, "data.samples")
    if not samples or len(set(samples)) != len(samples):
        raise SceneError(f"must list distinct sample names, got {list(samples)}; omit "
                         "it to use every curve in the file", path, "data.samples")
    return samples


def _column_unit(column: str, want: str, path: Path, key: str) -> None:
    """A metadata column named with a unit must be in the unit its reader takes."""
    unit = _name_unit(column)
    if unit is not None and unit != want:
        raise SceneError(f"unit mismatch: this column is read in {want}, '{column}' is in "
                         f"{unit}; convert the column to {want} (and name it so)", path, key)


def _check_units(raw: dict, path: Path) -> None:
    """Unit agreement of the columns a scene names with what reads them."""
    evo = raw.get("evolution", {})
    have, want = _name_unit(evo.get("covariate", "")), evo.get("units")
    if have is not None and want in _UNITS:
        if _UNITS[have][0] != _UNITS[want][0]:
            raise SceneError(f"unit mismatch: the covariate '{evo['covariate']}' is a "
                             f"{_UNITS[have][0]} in {have}, units '{want}' a "
                             f"{_UNITS[want][0]}", path, "evolution.units")
        factor = _UNITS[have][1] / _UNITS[want][1]
        scale = evo.get("scale", 1.0)
        if not math.isclose(scale, factor, rel_tol=1e-9):
            raise SceneError(f"unit mismatch: the covariate '{evo['covariate']}' is in {have} "
                             f"and the law in {want} (evolution.units), so scale = {factor:g}; "
                             f"got {scale:g}", path, "evolution.scale")
    column = raw.get("indices", {}).get("initial_range_column")
    if column is not None:
        _column_unit(column, "mm", path, "indices.initial_range_column")
    column = raw.get("markov", {}).get("stress_column")
    if column is not None:
        _column_unit(column, "kPa", path, "markov.stress_column")


_FORMAT_BLOCKS = ("triaxial", "isotropic", "oedometer", "sieve", "crushing")
"""The data blocks whose lab layout ``[data.format.<block>]`` describes (``sieve``: the
sieve curves of a PSD or markov scene, and a joint scene's ``psd`` file; ``crushing``:
a weibull scene's crushing tests)."""
_FORMAT_KEYS = {"header_line": int, "columns": dict, "metadata": dict, "constants": dict,
                "sieving_loss_pct": float, "cleaning": dict, "sheet": (str, int),
                "limits": dict}


def _check_limits(limits: dict, path: Path, key: str) -> None:
    """``limits = { q_kPa = [lo, hi], ... }``: two finite numbers, lo < hi
    (:func:`bayesgran._table.limit_bounds`; which names have a range is the reader's to
    say)."""
    from ._table import limit_bounds

    for name, bounds in limits.items():
        if limit_bounds(bounds) is None:
            raise SceneError(f"a plausible range is [lo, hi], two finite numbers with "
                             f"lo < hi (got {bounds!r})", path, f"{key}.{name}")


def _data_formats(data: dict, path: Path) -> dict | None:
    """``[data.format.<block>]``: how the lab files of a block are laid out and cleaned.

    Each block's table takes ``header_line`` (1-based line of the column header; the
    ``label,value`` lines above it are metadata), ``columns`` (lab column -> canonical
    name, or "ignore"), ``metadata`` (label of a metadata line -> canonical field),
    ``constants`` (canonical field -> value the files do not carry, e.g. drainage) and
    ``cleaning`` (the opt-in rules of :class:`bayesgran._table.CleaningPolicy`),
    ``limits`` (canonical column -> ``[lo, hi]``, a widened plausible range) and, for
    workbooks, ``sheet`` (name or 1-based position).
    Returns block -> reader keyword arguments (``cleaning`` as a policy object).
    """
    formats = data.get("format")
    if formats is None:
        return None
    from ._table import cleaning_policy

    out = {}
    for block, table in formats.items():
        key = f"data.format.{block}"
        if block not in _FORMAT_BLOCKS:
            raise _unknown_key(block, _FORMAT_BLOCKS, path, key, "[data.format]")
        if block == "oedometer" and "oedometer" not in data:
            raise SceneError("a format for oedometer files, but no [data] oedometer file",
                             path, key)
        if block == "isotropic" and "isotropic" not in data:
            raise SceneError("a format for isotropic files, but no [data] isotropic file",
                             path, key)
        if not isinstance(table, dict):
            raise SceneError(f"must be a table [{key}]", path, key)
        kwargs = {}
        for name, value in table.items():
            if name not in _FORMAT_KEYS:
                raise _unknown_key(name, _FORMAT_KEYS, path, f"{key}.{name}", f"[{key}]")
            _check_value(value, _FORMAT_KEYS[name], path, f"{key}.{name}")
            if name == "sieving_loss_pct" and (block != "sieve" or not 0 < value <= 5):
                raise SceneError("sieving_loss_pct (percent of the mass sieved, in (0, 5]: "
                                 "0.3 ASTM C136, 1.0 EN 933-1) belongs to [data.format.sieve]",
                                 path, f"{key}.{name}")
            if name == "limits":
                _check_limits(value, path, f"{key}.{name}")
            if name in ("columns", "metadata"):
                bad = [k for k, v in value.items() if not isinstance(v, str)]
                if bad:
                    raise SceneError("maps a lab name to a canonical name (both strings)",
                                     path, f"{key}.{name}.{bad[0]}")
            if name == "sheet" and isinstance(value, bool):
                raise SceneError(f"must be a sheet name or a position >= 1, got {value!r}",
                                 path, f"{key}.{name}")
            if name == "header_line" or (name == "sheet" and not isinstance(value, str)):
                _positive(value, path, f"{key}.{name}")
            kwargs[name] = value
        if "cleaning" in kwargs:
            try:
                kwargs["cleaning"] = cleaning_policy(kwargs["cleaning"])
            except SceneError as exc:
                raise SceneError(exc.rule, path, f"{key}.cleaning"
                                 + (f".{exc.key}" if exc.key else "")) from None
        out[block] = kwargs
    return out


def _data_paths(data: dict, path: Path) -> tuple[Path, ...]:
    """``[data] path``: one file, or (triaxial scenes) a list of files, one test or more each."""
    files = data["path"] if isinstance(data["path"], list) else [data["path"]]
    files = _str_list(files, path, "data.path")
    if not files:
        raise SceneError("list at least one data file", path, "data.path")
    if len(set(files)) != len(files):
        raise SceneError(f"a file is listed twice: {list(files)}", path, "data.path")
    return tuple(_resolve(path, f, "data.path") for f in files)


_NAME = re.compile(r"\w[\w.+ -]*")


def _folder_name(name: str, path: Path) -> str:
    """``[scene] name`` (default: the scene file's stem): it names the output folder
    (``reports/<name>``), so letters (any script), digits, spaces and ``. _ + -`` only,
    starting with a letter or digit (no path separators, no ``..``, no leading dot: a
    name cannot write outside ``reports/``)."""
    if not _NAME.fullmatch(name) or ".." in name:
        raise SceneError(f"the scene name {name!r} names its output folder reports/<name>: "
                         "use letters, digits, spaces and . _ + - only, starting with a "
                         "letter or digit (no / or ..)", path, "scene.name")
    return name


def _resolve(path: Path, name: str, key: str) -> Path:
    """``name`` (a path relative to the scene file's folder) made absolute; a symlink
    loop is a SceneError naming ``key``."""
    try:
        return (path.parent / name).resolve()
    except (RuntimeError, OSError) as exc:   # RuntimeError: "Symlink loop from ..."
        raise SceneError(f"data file {name} cannot be resolved ({exc})", path, key) from None


def _check_files(scene: Scene) -> None:
    """Every file the scene names exists (paths relative to the scene file's folder)."""
    truth = scene.kind_spec.get("truth_path") if isinstance(scene.kind_spec, dict) else None
    for key, file in (*(("data.path", f) for f in scene.data_paths),
                      ("data.mixtures", scene.mixtures_path),
                      ("data.isotropic", scene.isotropic_path),
                      ("data.oedometer", scene.oedometer_path), ("data.psd", scene.psd_path),
                      ("triaxial.truth_path", truth)):
        if file is not None and not file.is_file():
            what = ("is a folder, not a file" if file.is_dir() else
                    "is not a regular file (a device, FIFO or socket)" if file.exists()
                    else "not found")
            raise SceneError(f"data file {file} {what} (paths are relative to the scene "
                             "file's folder)", scene.path, key)


def load_scene(path) -> Scene:
    """Read and validate a scene file; raises :class:`SceneError` naming the key.

    Nothing is imported beyond the scene's own kind (JAX only for a triaxial scene) and
    no model is built: the checks are on the file and on the files it names.
    """
    path = Path(path)
    if not path.is_file():
        raise SceneError("scene file not found", path)
    try:
        raw = tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise SceneError(f"not valid TOML: {exc}", path) from None
    except UnicodeDecodeError as exc:
        raise SceneError(f"not UTF-8 text ({exc.reason} at byte {exc.start}): save the scene "
                         "file as UTF-8", path) from None
    _check_types(raw, path)
    if "path" not in raw.get("data", {}):
        raise SceneError("a scene needs its data file: [data] path = \"...\"", path, "data.path")
    scene_kind = _kind(raw, path)
    for name, prior in raw.get("priors", {}).items():
        _check_prior(prior, path, f"priors.{name}")
    spec = _psd_spec(raw, path)
    evolution = _evolution(raw, path, spec.model)
    if scene_kind == "psd":
        _psd_prior_names(spec, evolution, path)
    compare = _compare(raw, path, spec, evolution)
    _check_units(raw, path)
    name = _folder_name(raw.get("scene", {}).get("name", path.stem), path)
    data = raw["data"]
    data_paths = _data_paths(data, path)
    extra = {f"{k}_path": _resolve(path, data[k], f"data.{k}") if k in data else None
             for k in ("oedometer", "mixtures", "isotropic", "psd")}
    scene = Scene(
        path=path, name=name, description=raw.get("scene", {}).get("description", ""),
        data_path=data_paths[0], data_paths=data_paths,
        formats=_data_formats(data, path),
        samples=_samples(data, path),
        spec=spec, sampler=_sampler(raw, path, scene_kind), compare=compare,
        output_dir=Path(raw.get("output", {}).get("dir", Path("reports") / name)),
        evolution=evolution, indices=_indices(raw, path, spec.model), kind=scene_kind,
        kind_spec=None if scene_kind == "psd" else _kind_spec(scene_kind, raw, path),
        replicates=None if "replicates" not in data else _str_list(
            data["replicates"], path, "data.replicates"), **extra)
    _check_files(scene)
    return scene
