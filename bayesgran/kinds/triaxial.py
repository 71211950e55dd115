"""The triaxial kind (drained and undrained triaxial, isotropic and oedometer tests
through the ch. 8 constitutive model; JAX) and the joint kind (those tests with the
sieve curves after them, ``[psd_after_tests]``)."""

from __future__ import annotations

from pathlib import Path

from ..errors import SceneError
from .base import PRIORS, SceneKind, model_of
from .sieve import data_format, read_curves

__all__ = ["TriaxialKind", "JointKind", "triaxial_spec", "RESIDUAL_DEFAULT"]

RESIDUAL_DEFAULT = "ar1"
"""``[triaxial] residuals`` when a scene does not say (see
:mod:`bayesgran.inference.triaxial`): chosen on the measured Dobrany sand by exact
leave-one-test-out (``benchmarks/dobrany_loto.py``, ``reports/bench/dobrany_loto.md``),
where the held-out tests' log density is thousands of nats higher than with independent
noise and the predictive bands hold more of the held-out points. The synthetic scenes,
whose data have independent noise, say ``residuals = "iid"``. A library caller's
:class:`~bayesgran.inference.triaxial_spec.TriaxialSpec` keeps ``"iid"`` unless told."""


class TriaxialKind(SceneKind):
    """``[triaxial]``, ``[priors]``; ``[data]`` path (a file or a list), isotropic,
    oedometer."""

    sections = {"triaxial": {"free": list, "fixed": dict, "rtol": float, "atol": float,
                             "max_steps": int, "nuts_sampler": str, "predictive_draws": int,
                             "truth_path": str, "truth_material": str, "residuals": str,
                             "k0": float, "test_effects": bool},
                **PRIORS}
    data_keys = {"isotropic": str, "oedometer": str}
    format_blocks = ("triaxial", "isotropic", "oedometer")
    data_path_list = True
    nuts_from_laplace = True

    def parse_spec(self, raw, path, psd_spec=None, evolution=None):
        """The checked ``[triaxial]`` settings as a dict (:func:`triaxial_spec` builds
        the :class:`~bayesgran.inference.triaxial_spec.TriaxialSpec`: JAX)."""
        return _parse_triaxial(raw.get("triaxial", {}), raw, path)

    def load_data(self, scene):
        """(triaxial tests, isotropic tests, oedometer tests), each file read with its
        block's ``[data.format]`` (lab column names, metadata lines, cleaning)."""
        from ..io.oedometer import read_oedometer_csv
        from ..io.triaxial import read_isotropic_csv, read_triaxial_csv

        tests = [t for path in scene.data_paths
                 for t in read_triaxial_csv(path, **data_format(scene, "triaxial"))]
        names = [t.name for t in tests]
        twice = sorted({n for n in names if names.count(n) > 1})
        if twice:
            raise SceneError(f"tests {twice} appear in more than one file; each test needs "
                             "its own name (a test column, or the file name)", scene.path,
                             "data.path")
        iso = (read_isotropic_csv(scene.isotropic_path, **data_format(scene, "isotropic"))
               if scene.isotropic_path else [])
        oed = (read_oedometer_csv(scene.oedometer_path, **data_format(scene, "oedometer"))
               if scene.oedometer_path else [])
        return tests, iso, oed

    def check_model(self, scene, data) -> list:
        from ..inference.triaxial import build_triaxial_model, programme
        return [model_of(build_triaxial_model(programme(*data), triaxial_spec(scene),
                                              str(scene.path)))]

    def calibrate(self, scene, data, sampler):
        from ..inference.triaxial import calibrate_triaxial

        ks = scene.kind_spec
        idata = calibrate_triaxial(data[0], data[1], triaxial_spec(scene), sampler,
                                   ks["nuts_sampler"], ks["predictive_draws"], _truth(scene),
                                   str(scene.path), oedometer=data[2])
        self._findings(idata, scene, data)
        return idata

    def report(self, idata, out_dir, title):
        from ..report.kinds import build_kind_report
        from ..report.triaxial import triaxial_params, triaxial_sections

        figures = triaxial_sections(idata, out_dir)
        return build_kind_report(idata, out_dir, title, triaxial_params(idata), figures)

    def uninformed(self, scene, data) -> list:
        """Free parameters no data block informs
        (:func:`bayesgran.inference.identifiability.uninformed_parameters`)."""
        import numpy as np

        from ..inference.identifiability import b_reference, uninformed_parameters

        ks = scene.kind_spec
        tests = data[0]
        return uninformed_parameters(
            self._free_informed_by_tests(ks["free"]),
            has_compression_data=self._has_compression_data(data),
            p0_kPa=np.array([t.p0_kPa for t in tests]),
            q_max_kPa=np.array([np.max(np.abs(t.q_kPa)) for t in tests]),
            final_axial_strain=np.array([t.axial_strain[-1] for t in tests]),
            b_kPa=b_reference(ks["fixed"], ks["priors"]))

    def design_adapter(self, scene, data):
        from ..design.triaxial import TriaxialDesign
        return TriaxialDesign(scene, data)

    def recovery_adapter(self, scene, data):
        from ..study.triaxial import TriaxialAdapter
        return TriaxialAdapter.from_scene(scene, data)

    def _has_compression_data(self, data) -> bool:
        return bool(data[1]) or bool(data[2])

    def _free_informed_by_tests(self, free):
        """The free parameters only the tests (and compression data) can inform."""
        return list(free)

    def _findings(self, idata, scene, data) -> None:
        """The rows the readers cleaned (``cleaning``) and the identifiability findings
        (``identifiability``) into the posterior attrs, as JSON."""
        import json

        from ..inference.identifiability import identifiability_report
        from ..inference.triaxial_spec import NOISE_PARAMETERS
        from . import cleaning_records

        names = [n for n in (*scene.kind_spec["free"], *NOISE_PARAMETERS)
                 if n in idata.posterior]
        report = identifiability_report(idata, names, uninformed=self.uninformed(scene, data))
        idata.posterior.attrs.update(cleaning=json.dumps(cleaning_records(data)),
                                     identifiability=json.dumps(report))


class JointKind(TriaxialKind):
    """``[triaxial]`` and ``[psd_after_tests]``; ``[data]`` psd, the sieve curves after
    the tests (no oedometer block). Its results are triaxial results (groups, report)
    with the sieve block added, listed in ``joint_blocks``."""

    result_kind = "triaxial"
    sections = {"triaxial": TriaxialKind.sections["triaxial"],
                "psd_after_tests": {"du": float, "dmax_mm": float, "resolution": float},
                **PRIORS}
    data_keys = {"isotropic": str, "psd": str}
    required_data = {"psd": "the sieve curves after the tests"}
    format_blocks = ("triaxial", "isotropic", "sieve")

    def parse_spec(self, raw, path, psd_spec=None, evolution=None):
        """The ``[triaxial]`` settings with ``psd``: those of ``[psd_after_tests]``."""
        return _parse_joint(raw.get("psd_after_tests", {}), raw, path)

    def load_data(self, scene):
        """(triaxial tests, isotropic tests, the sieve curves after the tests)."""
        tests, iso, _ = super().load_data(scene)
        return tests, iso, read_curves(scene, scene.psd_path)

    def check_model(self, scene, data) -> list:
        from ..inference.joint import build_joint_model
        from ..inference.triaxial import programme
        return [model_of(build_joint_model(programme(data[0], data[1]), triaxial_spec(scene),
                                           data[2], _psd_block(scene), str(scene.psd_path)))]

    def calibrate(self, scene, data, sampler):
        from ..inference.joint import calibrate_joint

        ks = scene.kind_spec
        idata = calibrate_joint(data[0], data[1], data[2], triaxial_spec(scene),
                                _psd_block(scene), sampler, ks["nuts_sampler"],
                                ks["predictive_draws"], _truth(scene), str(scene.psd_path))
        self._findings(idata, scene, data)
        return idata

    def design_adapter(self, scene, data):
        from ..design.joint import JointDesign
        return JointDesign(scene, data)

    def recovery_adapter(self, scene, data):
        from ..study.joint import JointAdapter
        return JointAdapter.from_scene(scene, data)

    def _has_compression_data(self, data) -> bool:
        return bool(data[1])

    def _free_informed_by_tests(self, free):
        # the sieve curves after the tests inform a and b directly
        return [n for n in free if n not in ("a", "b")]


def triaxial_spec(scene):
    """The :class:`~bayesgran.inference.triaxial_spec.TriaxialSpec` of a triaxial or
    joint scene."""
    from ..inference.triaxial_spec import TriaxialSpec

    ks = scene.kind_spec
    return TriaxialSpec(free=ks["free"], fixed=ks["fixed"], priors=ks["priors"],
                        rtol=ks["rtol"], atol=ks["atol"], max_steps=ks["max_steps"],
                        residuals=ks["residuals"], k0=ks["k0"],
                        test_effects=ks["test_effects"])


def _parse_triaxial(section: dict, raw: dict, path: Path) -> dict:
    """The [triaxial] section, checked without importing JAX (the spec is built later)."""
    from ..constitutive.model import PARAM_NAMES
    from ..inference.sampler import NUTS_SAMPLERS
    from ..scene_checks import did_you_mean, jax_sampler_installed, positive, resolve, str_list

    free = str_list(section.get("free", []), path, "triaxial.free", set(PARAM_NAMES))
    fixed = section.get("fixed", {})
    for name, value in fixed.items():
        if name not in PARAM_NAMES:
            raise SceneError(f"unknown parameter{did_you_mean(name, PARAM_NAMES)}; the model "
                             f"has {list(PARAM_NAMES)}", path, f"triaxial.fixed.{name}")
        if not isinstance(value, (int, float)) or isinstance(value, bool):
            raise SceneError(f"a fixed parameter is a number, got {value!r}", path,
                             f"triaxial.fixed.{name}")
    for key in ("rtol", "atol", "max_steps", "predictive_draws"):
        positive(section.get(key), path, f"triaxial.{key}")
    sampler = section.get("nuts_sampler", "pymc")
    if sampler not in NUTS_SAMPLERS:
        raise SceneError(f"must be 'pymc', 'numpyro' or 'blackjax', got {sampler!r}", path,
                         "triaxial.nuts_sampler")
    jax_sampler_installed(sampler, path, "triaxial.nuts_sampler")
    if ("truth_path" in section) != ("truth_material" in section):
        raise SceneError("give both truth_path and truth_material (or neither)", path,
                         "triaxial.truth_path")
    spec = {"free": free, "fixed": {k: float(v) for k, v in fixed.items()},
            "priors": raw.get("priors", {}), "rtol": float(section.get("rtol", 1e-6)),
            "atol": float(section.get("atol", 1e-9)),
            "max_steps": int(section.get("max_steps", 10000)), "nuts_sampler": sampler,
            "predictive_draws": int(section.get("predictive_draws", 200)),
            "truth_path": resolve(path, section["truth_path"], "triaxial.truth_path")
            if "truth_path" in section else None,
            "truth_material": section.get("truth_material"),
            "residuals": section.get("residuals", RESIDUAL_DEFAULT),
            "k0": None if "k0" not in section else float(section["k0"]),
            "test_effects": bool(section.get("test_effects", False))}
    from ..inference.triaxial_spec import TriaxialSpec
    try:
        TriaxialSpec(free=spec["free"], fixed=spec["fixed"], priors=spec["priors"],
                     residuals=spec["residuals"], k0=spec["k0"],
                     test_effects=spec["test_effects"]).check(path)
    except SceneError as exc:
        raise SceneError(exc.rule, path, exc.key) from None
    return spec


def _parse_joint(section: dict, raw: dict, path: Path) -> dict:
    """[triaxial] and [psd_after_tests] of a joint scene, checked without importing JAX;
    the [priors] of the sieve block (``PSD_PRIORS``) go to the latter."""
    from ..inference.joint_spec import PSD_PRIORS
    from ..scene_checks import positive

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
    spec = _parse_triaxial(raw.get("triaxial", {}), {**raw, "priors": triaxial}, path)
    spec["psd"] = {"du": float(du), "resolution": float(resolution),
                   "dmax_mm": positive(section.get("dmax_mm"), path,
                                        "psd_after_tests.dmax_mm"),
                   "priors": {k: v for k, v in priors.items() if k in PSD_PRIORS}}
    return spec


def _truth(scene) -> dict | None:
    """The scene's ``truth_path`` values (synthetic data), or None."""
    from ..io.truth import read_truth

    ks = scene.kind_spec
    return read_truth(ks["truth_path"], ks["truth_material"]) if ks["truth_path"] else None


def _psd_block(scene):
    from ..inference.joint_spec import PsdAfterTests
    return PsdAfterTests(**scene.kind_spec["psd"])
