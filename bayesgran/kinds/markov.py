"""The Markov kind: PSDs after 1D compression through the Markov chain of size classes
(``[markov]``)."""

from __future__ import annotations

from ..errors import SceneError
from .base import PRIORS, SceneKind, model_of
from .sieve import read_curves

__all__ = ["MarkovKind"]

PARAMETERS = ("m", "sigma0", "a", "b", "k_c", "concentration")
"""The quantities a Markov report summarises (those in the posterior)."""


class MarkovKind(SceneKind):
    """``[markov]``, ``[priors]``; ``[data] path`` the sieve curves after compression."""

    sections = {"markov": {"d_min_mm": float, "d_max_mm": float, "d0_mm": float,
                           "e0": float, "xi": float, "k_c": float, "infer_k_c": bool,
                           "stress_column": str},
                **PRIORS}
    format_blocks = ("sieve",)

    def parse_spec(self, raw, path, psd_spec=None, evolution=None):
        """:class:`~bayesgran.inference.markov.MarkovSpec` of ``[markov]``."""
        import numpy as np

        from ..inference.markov import MarkovSpec, default_markov_priors
        from ..scene_checks import check_prior_names, positive

        section = raw.get("markov", {})
        for key in ("d_min_mm", "d_max_mm", "d0_mm", "e0"):
            if key not in section:
                raise SceneError("a markov scene gives the initial grading d_min_mm, "
                                 "d_max_mm, the reference size d0_mm and the void ratio e0",
                                 path, f"markov.{key}")
            positive(section[key], path, f"markov.{key}")
        if not section["d_min_mm"] < section["d_max_mm"]:
            raise SceneError("d_min_mm must be below d_max_mm", path, "markov.d_min_mm")
        infer_k_c = section.get("infer_k_c", False)
        names = [n for n in default_markov_priors(np.ones(1)) if infer_k_c or n != "k_c"]
        check_prior_names(raw.get("priors", {}), names, path, "priors",
                          "the Markov-chain model",
                          None if infer_k_c else {"k_c": "[markov] k_c; set infer_k_c = "
                                                         "true to infer it"})
        return MarkovSpec(d_min=float(section["d_min_mm"]), d_max=float(section["d_max_mm"]),
                          d0=float(section["d0_mm"]), e0=float(section["e0"]),
                          xi=float(positive(section.get("xi", 1.0), path, "markov.xi")),
                          k_c=float(section.get("k_c", 0.0015)), infer_k_c=infer_k_c,
                          stress_column=section.get("stress_column", "stress_kPa"),
                          priors=raw.get("priors", {}))

    def load_data(self, scene):
        return read_curves(scene, scene.data_path, scene.samples)

    def check_model(self, scene, data) -> list:
        from ..inference.markov import build_markov_model
        return [model_of(build_markov_model(data, scene.kind_spec, str(scene.data_path)))]

    def calibrate(self, scene, data, sampler):
        from ..inference.markov import calibrate_markov
        return calibrate_markov(data, scene.kind_spec, sampler, str(scene.data_path))

    def report(self, idata, out_dir, title):
        from ..report.kinds import build_kind_report, markov_figures

        figures = markov_figures(idata, out_dir)
        return build_kind_report(idata, out_dir, title,
                                 [p for p in PARAMETERS if p in idata.posterior], figures)

    def recovery_adapter(self, scene, data):
        from ..study.markov import MarkovAdapter
        return MarkovAdapter.from_scene(scene, data)
