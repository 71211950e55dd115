"""The breakage-matrix kind: replicate breakage matrices of single-size tests and the
mixtures they predict (``[matrix]``)."""

from __future__ import annotations

from ..errors import SceneError
from .base import SceneKind, model_of

__all__ = ["BreakageMatrixKind"]


class BreakageMatrixKind(SceneKind):
    """``[matrix]`` (no priors: the Dirichlet rows take flat ones); ``[data]`` path (the
    replicate matrices), replicates, mixtures."""

    sections = {"matrix": {"concentration": str}}
    data_keys = {"mixtures": str, "replicates": list}

    def parse_spec(self, raw, path, psd_spec=None, evolution=None):
        """``{"concentration": "shared" | "per_row"}`` of ``[matrix]``."""
        conc = raw.get("matrix", {}).get("concentration", "shared")
        if conc not in ("shared", "per_row"):
            raise SceneError(f"must be 'shared' or 'per_row', got {conc!r}", path,
                             "matrix.concentration")
        return {"concentration": conc}

    def load_data(self, scene):
        """(the replicate matrices ``[data] replicates``, the mixtures or None)."""
        from ..io.matrix import read_breakage_matrices, read_mixtures

        matrices = read_breakage_matrices(scene.data_path)
        names = scene.replicates or [n for n in matrices if "mean" not in n.lower()]
        missing = [n for n in names if n not in matrices]
        if missing:
            raise SceneError(f"replicates {missing} are not in {scene.data_path}; it has "
                             f"{sorted(matrices)}", scene.path, "data.replicates")
        mixtures = read_mixtures(scene.mixtures_path) if scene.mixtures_path else None
        return [matrices[n] for n in names], mixtures

    def check_model(self, scene, data) -> list:
        from ..inference.matrix import build_breakage_matrix_model
        return [model_of(build_breakage_matrix_model(
            data[0], concentration=scene.kind_spec["concentration"]))]

    def calibrate(self, scene, data, sampler):
        from ..inference.matrix import calibrate_breakage_matrix
        return calibrate_breakage_matrix(data[0], data[1], sampler,
                                         concentration=scene.kind_spec["concentration"])

    def report(self, idata, out_dir, title):
        from ..report.kinds import build_kind_report, matrix_figures

        figures = matrix_figures(idata, out_dir)
        params = [p for p in ("concentration",) if p in idata.posterior] + sorted(
            v for v in idata.posterior if v.startswith("theta_row"))
        return build_kind_report(idata, out_dir, title, params, figures)

    def recovery_adapter(self, scene, data):
        from ..study.matrix import BreakageMatrixAdapter
        return BreakageMatrixAdapter.from_scene(scene, data)
