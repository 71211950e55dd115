"""The PSD kind: sieve curves, the breakage PSD model and the comparison models,
evolution laws over a covariate, breakage indices and internal stability."""

from __future__ import annotations

from ..errors import SceneError
from .base import PRIORS, SceneKind
from .sieve import read_curves

__all__ = ["PsdKind", "compared_specs", "check_start"]


class PsdKind(SceneKind):
    """``[model]``, ``[likelihood]``, ``[priors]``, ``[compare]``, ``[evolution]``,
    ``[indices]`` (read by :mod:`bayesgran.scene` into ``Scene.spec``, ``evolution``,
    ``indices``, ``compare``); ``[data] path`` one sieve file."""

    sections = {
        "model": {"psd": str, "shared": list, "dmax_mm": float, "fredlund_dm_mm": float,
                  "pool_by": str},
        "likelihood": {"kind": str, "resolution": float, "class_floor": float,
                       "noise_per_sample": bool, "sample_mass_g": float,
                       "sample_mass_column": str, "particle_density_Mg_m3": float,
                       "shape_factor": float},
        **PRIORS,
        "compare": {"models": list},
        "evolution": {"covariate": str, "scale": float, "units": str, "group": str,
                      "predict_at": list, "lambda_p": dict, "kappa_p": dict},
        "indices": {"initial_sample": str, "initial_range_mm": list,
                    "initial_range_column": str, "du": float}}
    format_blocks = ("sieve",)
    smc = True

    def parse_spec(self, raw, path, psd_spec=None, evolution=None):
        """None (the PSD settings are the scene's own, ``[model] pool_by`` included:
        :mod:`bayesgran.inference.pooled`); checks that ``[priors]`` name the parameters
        of the model and likelihood, each with a prior, and that ``pool_by`` comes without
        ``[evolution]`` and ``[compare]``. A PSD parameter that follows an evolution law
        has no prior of its own (its law parameters take theirs in
        ``[evolution.<parameter>.priors]``)."""
        from ..inference.psd_spec import NOISE_PARAMETERS
        from ..inference.priors import default_priors
        from ..psd.models import MODELS
        from ..scene_checks import check_prior_names

        spec = psd_spec
        laws = {t: f"[evolution.{t}] law; its law parameters take priors in "
                   f"[evolution.{t}.priors]" for t in (evolution.laws if evolution else ())}
        free = [p for p in MODELS[spec.model].params if p not in laws]
        free.append(NOISE_PARAMETERS[spec.likelihood])
        what = f"model '{spec.model}' with the {spec.likelihood} likelihood"
        check_prior_names(spec.priors, free, path, "priors", what, laws)
        defaults = default_priors(spec.model, 1.0)
        for name in free:
            if name not in defaults and name not in spec.priors:
                raise SceneError(f"free parameter '{name}' of {what} has no default prior; "
                                 f"give one, e.g. {name} = {{ dist = \"LogNormal\", "
                                 "mu = 0.0, sigma = 1.0 }", path, f"priors.{name}")
        if spec.pool_by is not None and (evolution is not None
                                         or raw.get("compare", {}).get("models")):
            raise SceneError("[model] pool_by pools the curves of each group in one "
                             "calibration; it does not combine with [evolution] (which has "
                             "its own group) or [compare]", path, "model.pool_by")
        return None

    def load_data(self, scene):
        return read_curves(scene, scene.data_path, scene.samples)

    def check_model(self, scene, data, specs=None) -> list:
        """The models of the scene's PSD model and every model it compares with (or of
        ``specs``, ``bayesgran compare``), or of its evolution law; each with a finite
        log density at the sampler's start."""
        from ..inference.calibrate import build_model
        from ..inference.evolution import build_series_model

        if scene.indices is not None:
            from ..inference.derived import check_index_spec
            check_index_spec(data, scene.indices)
        if scene.evolution is not None:
            model, _ = build_series_model(data, scene.evolution, scene.spec,
                                          str(scene.data_path))
            return [model]
        if scene.spec.pool_by is not None and specs is None:
            from ..inference.pooled import build_pooled_model
            model, _ = build_pooled_model(data, scene.spec, scene.spec.pool_by,
                                          str(scene.data_path))
            check_start(model, scene.spec)
            return [model]
        models = []
        for spec in specs or compared_specs(scene):
            model, _ = build_model(data, spec, str(scene.data_path))
            check_start(model, spec)
            models.append(model)
        return models

    def design_adapter(self, scene, data):
        """Series with evolution laws plan compression candidates
        (:mod:`bayesgran.design.evolution`); a set of independent curves has no model of a
        new curve to plan with."""
        if scene.evolution is None:
            raise SceneError("bayesgran design plans PSD scenes with [evolution] laws (a new "
                             "sample loaded to a load and sieved); this scene's curves are "
                             "independent", scene.path, "evolution")
        from ..design.evolution import EvolutionDesign
        return EvolutionDesign(scene, data)

    def calibrate(self, scene, data, sampler):
        from ..inference.calibrate import calibrate
        from ..inference.compare import compare_models, comparison_dataset

        if scene.compare:
            models = list(dict.fromkeys((scene.spec.model,) + scene.compare))
            table, fits = compare_models(data, models, scene.spec, sampler,
                                         str(scene.data_path))
            idata = fits[scene.spec.model]
            if table is not None:
                idata.add_groups(model_comparison=comparison_dataset(table),
                                 warn_on_custom_groups=False)
        elif scene.evolution is not None:
            from ..inference.evolution import calibrate_series
            idata = calibrate_series(data, scene.evolution, scene.spec, sampler,
                                     str(scene.data_path))
        elif scene.spec.pool_by is not None:
            from ..inference.pooled import calibrate_pooled
            idata = calibrate_pooled(data, scene.spec, sampler, scene.spec.pool_by,
                                     str(scene.data_path))
        else:
            idata = calibrate(data, scene.spec, sampler, str(scene.data_path))
        _derived(idata, scene, data)
        return idata

    def report(self, idata, out_dir, title):
        from ..report import build_report
        return build_report(idata, out_dir, title=title)

    def describe(self, scene, data) -> str:
        return (f"{len(data)} curve(s) from {scene.data_path}, model {scene.spec.model}, "
                f"likelihood {scene.spec.likelihood}")

    def compared_specs(self, scene, models: list[str]) -> list:
        """The specs of ``models`` (at least two different PSD models) on the scene's
        data and priors; the comparison needs the dirichlet_multinomial likelihood."""
        from ..errors import BayesgranError
        from ..inference.compare import compared_spec
        from ..psd.models import MODELS

        unknown = [m for m in models if m not in MODELS]
        if unknown:
            raise BayesgranError(f"--models: unknown {unknown}; choose from {sorted(MODELS)}")
        if len(set(models)) < 2:
            raise BayesgranError(f"--models: list at least two different models, got {models}")
        if scene.spec.likelihood != "dirichlet_multinomial":
            raise SceneError("model comparison needs the dirichlet_multinomial likelihood",
                             scene.path, "likelihood.kind")
        return [compared_spec(scene.spec, name) for name in models]

    def compare(self, scene, data, specs, sampler):
        from ..inference.compare import compare_models

        table, _ = compare_models(data, [s.model for s in specs], scene.spec, sampler,
                                  str(scene.data_path))
        return table

    def recovery_adapter(self, scene, data):
        from ..study.adapters import PsdAdapter
        return PsdAdapter.from_scene(scene, data)


def compared_specs(scene):
    """The calibration spec of the scene's model and of each model it compares with."""
    from ..inference.compare import compared_spec

    names = dict.fromkeys((scene.spec.model,) + tuple(scene.compare or ()))
    return [compared_spec(scene.spec, name) for name in names]


def check_start(model, spec) -> None:
    """The sampler's start (the priors' initial point) must have a finite log density."""
    import numpy as np

    bad = [name for name, value in model.point_logps().items() if not np.isfinite(value)]
    if bad:
        raise SceneError(f"model '{spec.model}': the sampler's start gives log density -inf "
                         f"for {', '.join(bad)} on these data; give the parameters a prior "
                         f"that starts where the data can be ([priors] of {spec.model})",
                         None, "priors")


def _derived(idata, scene, curves) -> None:
    """Internal stability of every Tong draw; breakage indices when the scene asks."""
    from ..inference.derived import add_indices, add_stability

    if scene.spec.model != "tong":
        return
    add_stability(idata)
    if scene.indices is not None:
        try:
            add_indices(idata, curves, scene.indices)
        except SceneError as exc:
            raise SceneError(exc.rule, scene.path, exc.key) from None
