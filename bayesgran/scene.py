"""Scene files: one calibration scenario in TOML, validated before anything runs.

A scene names its data, the PSD model, the likelihood, priors, sampler settings,
an optional model comparison and the output folder::

    [scene]
    name = "demo"                      # default: the file name without .toml
    description = "Tong model on one synthetic Bard (1993) curve"

    [data]
    path = "../data/bard1993_synthetic.csv"   # relative to the scene file
    samples = ["VS=20MPa"]                    # default: every curve in the file

    [model]
    psd = "tong"                       # tong, ggsm, gaudin_meloy, fredlund, rosin_rammler, lognormal
    shared = []                        # parameters common to all curves
    dmax_mm = 2.0                      # default: the data's dmax_mm column, else the
                                       # smallest sieve passing 100 %

    [likelihood]
    kind = "dirichlet_multinomial"     # or "normal"
    resolution = 0.001                 # mass unit, fraction of the sample
    noise_per_sample = false           # true: a noise parameter per curve

    [priors]
    kappa_p = { dist = "LogNormal", mu = 0.0, sigma = 1.0 }

    [sampler]
    draws = 1000
    tune = 1000
    chains = 4
    cores = 2
    target_accept = 0.9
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

    [output]
    dir = "reports/demo"               # relative to the working directory

Every key is checked; a mistake is reported with the file and the dotted key.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass
from pathlib import Path

from .errors import SceneError
from .inference.calibrate import CalibrationSpec, SamplerSettings
from .evolution.laws import LAWS, get_law
from .inference.derived import IndexSpec
from .inference.evolution import EvolutionSpec, LawSpec
from .inference.sieve import LIKELIHOODS
from .psd.models import MODELS

__all__ = ["Scene", "load_scene"]

_SCHEMA = {
    "scene": {"name": str, "description": str, "kind": str},
    "data": {"path": str, "samples": list, "mixtures": str, "replicates": list,
             "isotropic": str},
    "model": {"psd": str, "shared": list, "dmax_mm": float, "fredlund_dm_mm": float},
    "likelihood": {"kind": str, "resolution": float, "noise_per_sample": bool},
    "priors": None,  # free-form: parameter name -> prior spec, checked when the model is built
    "sampler": {"draws": int, "tune": int, "chains": int, "cores": int,
                "target_accept": float, "random_seed": int},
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
                 "truth_material": str},
    "output": {"dir": str},
}
KINDS = {  # scene kind: (its own section, the sections only PSD scenes take)
    "psd": (None, ()),
    "weibull": ("strength", ("model", "likelihood", "compare", "evolution", "indices")),
    "breakage_matrix": ("matrix", ("model", "likelihood", "compare", "evolution", "indices",
                                   "priors")),
    "markov": ("markov", ("model", "likelihood", "compare", "evolution", "indices")),
    "triaxial": ("triaxial", ("model", "likelihood", "compare", "evolution", "indices")),
}
"""What a scene calibrates: PSD curves (default), crushing tests (Weibull strength),
replicate breakage matrices, PSDs after compression through the Markov chain, or
triaxial and isotropic compression tests (the ch. 8 constitutive model; needs JAX)."""
_LAW_KEYS = {"law": str, "per_group": bool, "fixed": dict, "priors": dict,
             "lambda_initial_from_rd": bool}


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


def _check_types(raw: dict, path: Path) -> None:
    for section, value in raw.items():
        if section not in _SCHEMA:
            raise SceneError(f"unknown section [{section}]; sections: {sorted(_SCHEMA)}",
                             path, section)
        if not isinstance(value, dict):
            raise SceneError(f"'{section}' must be a table [{section}]", path, section)
        keys = _SCHEMA[section]
        if keys is None:
            continue
        for key, item in value.items():
            if key not in keys:
                raise SceneError(f"unknown key; [{section}] takes {sorted(keys)}",
                                 path, f"{section}.{key}")
            want = keys[key]
            ok = isinstance(item, want) and not (want is int and isinstance(item, bool))
            if want is float and isinstance(item, int) and not isinstance(item, bool):
                ok = True
            if not ok:
                raise SceneError(f"must be {want.__name__}, got {type(item).__name__} {item!r}",
                                 path, f"{section}.{key}")


def _str_list(value, path, key, allowed=None) -> tuple[str, ...]:
    if not all(isinstance(v, str) for v in value):
        raise SceneError("must be a list of strings", path, key)
    if allowed is not None:
        bad = [v for v in value if v not in allowed]
        if bad:
            raise SceneError(f"unknown {bad}; choose from {sorted(allowed)}", path, key)
    return tuple(value)


def _positive(value, path, key, integer=False):
    if value is not None and not value > 0:
        raise SceneError(f"must be > 0, got {value}", path, key)
    return int(value) if integer and value is not None else value


def _sampler(raw: dict, path: Path) -> SamplerSettings:
    s = raw.get("sampler", {})
    for key in ("draws", "tune", "chains", "cores"):
        _positive(s.get(key), path, f"sampler.{key}")
    if s.get("random_seed", 0) < 0:
        raise SceneError(f"must be >= 0, got {s['random_seed']}", path, "sampler.random_seed")
    if "target_accept" in s and not 0.5 <= s["target_accept"] < 1:
        raise SceneError("must be in [0.5, 1)", path, "sampler.target_accept")
    return SamplerSettings(**{k: (float(v) if k == "target_accept" else v)
                              for k, v in s.items()})


def _law_spec(raw: dict, path: Path, target: str) -> LawSpec:
    key = f"evolution.{target}"
    for k, v in raw.items():
        if k not in _LAW_KEYS:
            raise SceneError(f"unknown key; a law table takes {sorted(_LAW_KEYS)}", path,
                             f"{key}.{k}")
        if not isinstance(v, _LAW_KEYS[k]):
            raise SceneError(f"must be {_LAW_KEYS[k].__name__}, got {v!r}", path, f"{key}.{k}")
    if "law" not in raw:
        raise SceneError(f"name the law, e.g. law = \"exponential\"; laws: {sorted(LAWS)}",
                         path, f"{key}.law")
    try:
        get_law(raw["law"], target)
    except (KeyError, ValueError) as exc:
        raise SceneError(str(exc).strip("'\""), path, f"{key}.law") from None
    for name, value in raw.get("fixed", {}).items():
        if not isinstance(value, (int, float)) or isinstance(value, bool):
            raise SceneError(f"a fixed law parameter is a number, got {value!r}", path,
                             f"{key}.fixed.{name}")
    return LawSpec(law=raw["law"], priors=raw.get("priors", {}),
                   fixed={k: float(v) for k, v in raw.get("fixed", {}).items()},
                   per_group=raw.get("per_group", False),
                   lambda_initial_from_rd=raw.get("lambda_initial_from_rd", False))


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
        if section in {s for s, _ in KINDS.values() if s} - {own}:
            raise SceneError(f"[{section}] belongs to another scene kind; this scene is "
                             f"'{kind}' ([scene] kind)", path, section)
    data = raw.get("data", {})
    if kind != "breakage_matrix" and ({"mixtures", "replicates"} & set(data)):
        raise SceneError("mixtures and replicates are keys of breakage_matrix scenes", path,
                         "data")
    if kind != "triaxial" and "isotropic" in data:
        raise SceneError("isotropic (compression tests) is a key of triaxial scenes", path,
                         "data.isotropic")
    return kind


def _kind_spec(kind: str, raw: dict, path: Path):
    """The calibration spec of a non-PSD scene kind."""
    section = raw.get(KINDS[kind][0] or "", {})
    if kind == "weibull":
        from .inference.strength import StrengthSpec
        infer = _str_list(section.get("infer", []), path, "strength.infer", {"k_c", "xi"})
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
    from .inference.markov import MarkovSpec
    for key in ("d_min_mm", "d_max_mm", "d0_mm", "e0"):
        if key not in section:
            raise SceneError("a markov scene gives the initial grading d_min_mm, d_max_mm, "
                             "the reference size d0_mm and the void ratio e0", path,
                             f"markov.{key}")
        _positive(section[key], path, f"markov.{key}")
    if not section["d_min_mm"] < section["d_max_mm"]:
        raise SceneError("d_min_mm must be below d_max_mm", path, "markov.d_min_mm")
    return MarkovSpec(d_min=float(section["d_min_mm"]), d_max=float(section["d_max_mm"]),
                      d0=float(section["d0_mm"]), e0=float(section["e0"]),
                      xi=float(_positive(section.get("xi", 1.0), path, "markov.xi")),
                      k_c=float(section.get("k_c", 0.0015)),
                      infer_k_c=section.get("infer_k_c", False),
                      stress_column=section.get("stress_column", "stress_kPa"),
                      priors=raw.get("priors", {}))


def _triaxial_spec(section: dict, raw: dict, path: Path) -> dict:
    """The [triaxial] section, checked without importing JAX (the spec is built later)."""
    from .constitutive.model import PARAM_NAMES

    free = _str_list(section.get("free", []), path, "triaxial.free", set(PARAM_NAMES))
    fixed = section.get("fixed", {})
    for name, value in fixed.items():
        if name not in PARAM_NAMES:
            raise SceneError(f"unknown parameter; the model has {list(PARAM_NAMES)}", path,
                             f"triaxial.fixed.{name}")
        if not isinstance(value, (int, float)) or isinstance(value, bool):
            raise SceneError(f"a fixed parameter is a number, got {value!r}", path,
                             f"triaxial.fixed.{name}")
    for key in ("rtol", "atol", "max_steps", "predictive_draws"):
        _positive(section.get(key), path, f"triaxial.{key}")
    sampler = section.get("nuts_sampler", "pymc")
    if sampler not in ("pymc", "numpyro", "blackjax"):
        raise SceneError(f"must be 'pymc', 'numpyro' or 'blackjax', got {sampler!r}", path,
                         "triaxial.nuts_sampler")
    if ("truth_path" in section) != ("truth_material" in section):
        raise SceneError("give both truth_path and truth_material (or neither)", path,
                         "triaxial.truth_path")
    spec = {"free": free, "fixed": {k: float(v) for k, v in fixed.items()},
            "priors": raw.get("priors", {}), "rtol": float(section.get("rtol", 1e-6)),
            "atol": float(section.get("atol", 1e-9)),
            "max_steps": int(section.get("max_steps", 10000)), "nuts_sampler": sampler,
            "predictive_draws": int(section.get("predictive_draws", 200)),
            "truth_path": (path.parent / section["truth_path"]).resolve()
            if "truth_path" in section else None,
            "truth_material": section.get("truth_material")}
    from .inference.triaxial_spec import TriaxialSpec
    try:
        TriaxialSpec(free=spec["free"], fixed=spec["fixed"], priors=spec["priors"]).check(path)
    except SceneError as exc:
        raise SceneError(exc.rule, path, exc.key) from None
    return spec


def load_scene(path) -> Scene:
    """Read and validate a scene file; raises :class:`SceneError` naming the key."""
    path = Path(path)
    if not path.is_file():
        raise SceneError("scene file not found", path)
    try:
        raw = tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise SceneError(f"not valid TOML: {exc}", path) from None
    _check_types(raw, path)
    if "path" not in raw.get("data", {}):
        raise SceneError("a scene needs its data file: [data] path = \"...\"", path, "data.path")
    scene_kind = _kind(raw, path)
    model = raw.get("model", {})
    psd = model.get("psd", "tong")
    if psd not in MODELS:
        raise SceneError(f"unknown PSD model '{psd}'; choose from {sorted(MODELS)}",
                         path, "model.psd")
    lik = raw.get("likelihood", {})
    kind = lik.get("kind", "dirichlet_multinomial")
    if kind not in LIKELIHOODS:
        raise SceneError(f"unknown likelihood '{kind}'; choose from {list(LIKELIHOODS)}",
                         path, "likelihood.kind")
    resolution = lik.get("resolution", 1e-3)
    if not 0 < resolution <= 0.05:
        raise SceneError(f"must be in (0, 0.05] (fraction of mass), got {resolution}",
                         path, "likelihood.resolution")
    noise = ("concentration", "sigma_passing")
    params = set(MODELS[psd].params) | set(noise)
    shared = _str_list(model.get("shared", []), path, "model.shared", params)
    priors = raw.get("priors", {})
    for name, prior in priors.items():
        if not isinstance(prior, dict):
            raise SceneError("a prior is a table, e.g. { dist = \"LogNormal\", mu = 0, sigma = 1 }",
                             path, f"priors.{name}")
    spec = CalibrationSpec(
        model=psd, likelihood=kind, priors=priors,
        shared=tuple(shared) + (() if lik.get("noise_per_sample", False) else noise),
        dmax_mm=_positive(model.get("dmax_mm"), path, "model.dmax_mm"),
        resolution=float(resolution),
        fredlund_dm_mm=_positive(model.get("fredlund_dm_mm", 0.001), path,
                                 "model.fredlund_dm_mm"))
    compare = _str_list(raw.get("compare", {}).get("models", []), path, "compare.models",
                        set(MODELS))
    if compare and kind != "dirichlet_multinomial":
        raise SceneError("model comparison needs the dirichlet_multinomial likelihood",
                         path, "compare.models")
    evolution = _evolution(raw, path, psd)
    if evolution is not None and compare:
        raise SceneError("a scene either compares PSD models or calibrates an evolution law",
                         path, "compare.models")
    if len(set(compare)) == 1:
        raise SceneError("list at least two different models to compare", path,
                         "compare.models")
    name = raw.get("scene", {}).get("name", path.stem)
    data = raw["data"]
    samples = data.get("samples")
    if samples is not None:
        samples = _str_list(samples, path, "data.samples")
        if not samples or len(set(samples)) != len(samples):
            raise SceneError(f"must list distinct sample names, got {list(samples)}; omit "
                             "it to use every curve in the file", path, "data.samples")
    return Scene(
        path=path, name=name, description=raw.get("scene", {}).get("description", ""),
        data_path=(path.parent / data["path"]).resolve(),
        samples=samples,
        spec=spec, sampler=_sampler(raw, path), compare=compare,
        output_dir=Path(raw.get("output", {}).get("dir", Path("reports") / name)),
        evolution=evolution, indices=_indices(raw, path, psd), kind=scene_kind,
        kind_spec=None if scene_kind == "psd" else _kind_spec(scene_kind, raw, path),
        mixtures_path=(path.parent / data["mixtures"]).resolve() if "mixtures" in data else None,
        replicates=None if "replicates" not in data else _str_list(
            data["replicates"], path, "data.replicates"),
        isotropic_path=(path.parent / data["isotropic"]).resolve() if "isotropic" in data
        else None)
