"""What every scene kind provides: :class:`SceneKind`.

A kind is one module of :mod:`bayesgran.kinds` with one subclass of
:class:`SceneKind`, named in the registry (:data:`bayesgran.kinds.REGISTRY`). The
module imports at its top only what reading a scene needs; the data readers, PyMC
models, JAX and the report come in inside the methods, so a PSD scene never loads
JAX.
"""

from __future__ import annotations

from pathlib import Path

from ..errors import SceneError

__all__ = ["SceneKind", "model_of", "PRIORS"]

PRIORS = {"priors": None}
"""The ``[priors]`` section (free-form: parameter name -> prior table, checked by the
kind's ``parse_spec`` and the model) of the kinds that take it."""


class SceneKind:
    """One scene kind: its data, model, calibration, report and recovery adapter.

    Subclasses set :attr:`name` and implement :meth:`load_data`, :meth:`check_model`,
    :meth:`calibrate` and :meth:`report`; :meth:`uninformed`, :meth:`describe`,
    :meth:`compared_specs`, :meth:`recovery_adapter` and :meth:`design_adapter` have
    defaults (none, a line, refused, refused, refused).
    """

    name: str = ""
    """The ``[scene] kind`` value."""
    result_kind: str | None = None
    """``posterior.attrs["scene_kind"]`` of its results (the report they get); None: the
    kind's own name."""

    # the scene file (checked by bayesgran.scene before parse_spec)
    sections: dict[str, dict | None] = {}
    """Its sections beyond ``[scene]``, ``[data]``, ``[sampler]`` and ``[output]``: name
    -> {key: type of its value} (a type or a tuple of types), or None for a free-form
    table such as :data:`PRIORS`."""
    data_keys: dict[str, type] = {}
    """Its ``[data]`` keys beyond path, format, samples and d_interp, with their types."""
    required_data: dict[str, str] = {}
    """``[data]`` keys it needs: key -> what that file holds."""
    format_blocks: tuple[str, ...] = ()
    """The ``[data.format.<block>]`` reader blocks it takes."""
    data_path_list: bool = False
    """Whether ``[data] path`` may list several files."""
    nuts_from_laplace: bool = False
    """Sampled with NUTS from a Laplace start ([sampler] method and nuts_sampler refused)."""
    smc: bool = False
    """Whether ``[sampler] method = "smc"`` may run it."""

    def parse_spec(self, raw: dict, path: Path, psd_spec=None, evolution=None):
        """The kind's calibration settings (``Scene.kind_spec``) from the scene file's
        ``raw`` tables, checked (a SceneError naming ``path`` and the key); ``psd_spec``
        and ``evolution`` are the scene's PSD sections as :mod:`bayesgran.scene` read
        them. None here."""
        return None

    def load_data(self, scene):
        """The scene's data, read from its files with its ``[data.format]`` blocks."""
        raise NotImplementedError

    def check_model(self, scene, data) -> list:
        """Build the PyMC model(s) a run samples, without sampling, so every scene and
        data error shows before the run starts; the models."""
        raise NotImplementedError

    def calibrate(self, scene, data, sampler):
        """Sample the posterior: ``arviz.InferenceData`` (the registry's
        :func:`~bayesgran.kinds.calibrate` adds ``scene_kind``)."""
        raise NotImplementedError

    def report(self, idata, out_dir: Path, title: str | None) -> Path:
        """Write ``out_dir/report.html`` (and ``figures/``) from a result; its path."""
        raise NotImplementedError

    def uninformed(self, scene, data) -> list:
        """Validate-time identifiability findings: free parameters no data block
        informs (:class:`~bayesgran.inference.identifiability.Finding`); none here."""
        return []

    def describe(self, scene, data) -> str:
        """What ``bayesgran validate`` says of a valid scene, after "valid; "."""
        return f"{self.name} scene on {scene.data_path}"

    def compared_specs(self, scene, models: list[str]) -> list:
        """The calibration specs of ``bayesgran compare --models``; only PSD scenes
        compare models."""
        raise SceneError(f"bayesgran compare ranks PSD models; this is a {self.name} scene",
                         scene.path, "scene.kind")

    def compare(self, scene, data, specs, sampler):
        """Calibrate every model of ``specs`` and rank them: the comparison table."""
        raise NotImplementedError

    def design_adapter(self, scene, data):
        """The adapter of ``bayesgran design`` (:mod:`bayesgran.design.plan`) of the scene."""
        raise SceneError(f"bayesgran design plans weibull, triaxial and PSD-series "
                         f"scenes, not '{self.name}'", scene.path, "scene.kind")

    def recovery_adapter(self, scene, data):
        """The recovery-study adapter (:mod:`bayesgran.study.adapters`) of the scene."""
        from . import recovering_kinds

        raise SceneError(f"recovery studies are implemented for the scene kinds "
                         f"{recovering_kinds()}, not '{self.name}'", scene.path, "scene.kind")


def model_of(built):
    """The PyMC model of a builder that returns it alone or first in a tuple."""
    return built[0] if isinstance(built, tuple) else built
