"""Loading the data of every scene kind; checking and calibrating the non-PSD kinds
(see ``scene.KINDS``).

Each kind reads its own data, builds its PyMC model once before sampling (so every
data or scene error shows first) and calibrates; the CLI calls these three steps.
"""

from __future__ import annotations

from .errors import SceneError

__all__ = ["load_data", "check_model", "calibrate"]


def load_data(scene):
    """The scene's data: CrushingTests, (replicate matrices, mixtures), (triaxial tests,
    isotropic tests[, sieve curves after the tests]) or sieve curves (PSD and markov
    scenes; ``[data] samples`` selects curves)."""
    if scene.kind == "weibull":
        from .io_crushing import read_crushing_csv
        return read_crushing_csv(scene.data_path, **_layout(scene, "crushing"))
    if scene.kind in ("triaxial", "joint_triaxial_psd"):
        tests, iso, oed = _triaxial_data(scene)
        if scene.kind == "triaxial":
            return tests, iso, oed
        from .io import read_sieve_csv
        sieve = read_sieve_csv(scene.psd_path, **_layout(scene, "sieve"))
        return tests, iso, _Curves(sieve.curves, sieve.cleaning)
    if scene.kind == "breakage_matrix":
        from .evolution.matrix import read_breakage_matrices, read_mixtures
        matrices = read_breakage_matrices(scene.data_path)
        names = scene.replicates or [n for n in matrices if "mean" not in n.lower()]
        missing = [n for n in names if n not in matrices]
        if missing:
            raise SceneError(f"replicates {missing} are not in {scene.data_path}; it has "
                             f"{sorted(matrices)}", scene.path, "data.replicates")
        mixtures = read_mixtures(scene.mixtures_path) if scene.mixtures_path else None
        return [matrices[n] for n in names], mixtures
    from .io import read_sieve_csv
    data = read_sieve_csv(scene.data_path, **_layout(scene, "sieve"))
    if scene.samples is None:
        return _Curves(data.curves, data.cleaning)
    missing = [s for s in scene.samples if s not in data.samples()]
    if missing:
        raise SceneError(f"samples {missing} are not in {scene.data_path}; it has "
                         f"{data.samples()}", scene.path, "data.samples")
    return _Curves((data[s] for s in scene.samples), data.cleaning)


class _Curves(list):
    """The sieve curves of a scene, with the reader's cleaning records (``cleaning``)."""

    def __init__(self, curves, cleaning=()):
        super().__init__(curves)
        self.cleaning = tuple(cleaning)


def _layout(scene, block: str) -> dict:
    """The reader keywords of ``[data.format.<block>]`` (empty without one)."""
    return (scene.formats or {}).get(block, {})


def _triaxial_data(scene):
    """(triaxial tests, isotropic tests, oedometer tests), each file read with its
    block's ``[data.format]`` (lab column names, metadata lines, cleaning)."""
    from .io_oedometer import read_oedometer_csv
    from .io_triaxial import read_isotropic_csv, read_triaxial_csv

    formats = scene.formats or {}
    tests = [t for path in scene.data_paths
             for t in read_triaxial_csv(path, **formats.get("triaxial", {}))]
    names = [t.name for t in tests]
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:
        raise SceneError(f"tests {twice} appear in more than one file; each test needs its "
                         "own name (a test column, or the file name)", scene.path, "data.path")
    iso = (read_isotropic_csv(scene.isotropic_path, **formats.get("isotropic", {}))
           if scene.isotropic_path else [])
    oed = (read_oedometer_csv(scene.oedometer_path, **formats.get("oedometer", {}))
           if scene.oedometer_path else [])
    return tests, iso, oed


def cleaning_records(data) -> list[dict]:
    """The rows the readers dropped, merged or split off, over every dataset of ``data``
    (a kind's data tuple), as JSON-able dicts (path, line, rule, action, detail); path
    is the file's name (the provenance holds the full path and hash of every file)."""
    from dataclasses import asdict
    from pathlib import Path

    records = []
    for block in data if isinstance(data, tuple) else (data,):
        datasets = [block] if isinstance(block, _Curves) else (
            block if isinstance(block, list) else ())
        for dataset in datasets:
            records += [{**asdict(r), "path": Path(r.path).name if r.path else ""}
                        for r in getattr(dataset, "cleaning", ())]
    return records


def uninformed(scene, data) -> list:
    """Validate-time identifiability findings of a triaxial scene (free parameters no
    data block informs, :func:`bayesgran.inference.identifiability.uninformed_parameters`);
    [] for the other kinds."""
    if scene.kind not in ("triaxial", "joint_triaxial_psd"):
        return []
    import numpy as np

    from .inference.identifiability import b_reference, uninformed_parameters

    ks = scene.kind_spec
    tests = data[0]
    compression = bool(data[1]) or (scene.kind == "triaxial" and bool(data[2]))
    # the joint scene's sieve curves after the tests inform a and b directly
    free = [n for n in ks["free"] if scene.kind == "triaxial" or n not in ("a", "b")]
    return uninformed_parameters(
        free, has_compression_data=compression,
        p0_kPa=np.array([t.p0_kPa for t in tests]),
        q_max_kPa=np.array([np.max(np.abs(t.q_kPa)) for t in tests]),
        final_axial_strain=np.array([t.axial_strain[-1] for t in tests]),
        b_kPa=b_reference(ks["fixed"], ks["priors"]))


def check_model(scene, data):
    """Build the kind's PyMC model without sampling; the model."""
    if scene.kind == "weibull":
        from .inference.strength import build_strength_model
        built = build_strength_model(data, scene.kind_spec)
    elif scene.kind == "breakage_matrix":
        from .inference.matrix import build_breakage_matrix_model
        built = build_breakage_matrix_model(data[0],
                                            concentration=scene.kind_spec["concentration"])
    elif scene.kind == "triaxial":
        from .inference.triaxial import build_triaxial_model, programme
        built = build_triaxial_model(programme(*data), _triaxial_spec(scene), str(scene.path))
    elif scene.kind == "joint_triaxial_psd":
        from .inference.joint import build_joint_model
        from .inference.triaxial import programme
        built = build_joint_model(programme(data[0], data[1]), _triaxial_spec(scene), data[2],
                                  _psd_block(scene), str(scene.psd_path))
    else:
        from .inference.markov import build_markov_model
        built = build_markov_model(data, scene.kind_spec, str(scene.data_path))
    return built[0] if isinstance(built, tuple) else built


def calibrate(scene, data, sampler):
    """Sample the kind's posterior; returns InferenceData with ``scene_kind`` in its attrs."""
    if scene.kind == "weibull":
        from .inference.strength import calibrate_weibull
        idata = calibrate_weibull(data, scene.kind_spec, sampler)
    elif scene.kind == "breakage_matrix":
        from .inference.matrix import calibrate_breakage_matrix
        idata = calibrate_breakage_matrix(data[0], data[1], sampler,
                                          concentration=scene.kind_spec["concentration"])
    elif scene.kind == "triaxial":
        from .inference.triaxial import calibrate_triaxial, read_truth
        ks = scene.kind_spec
        truth = (read_truth(ks["truth_path"], ks["truth_material"])
                 if ks["truth_path"] else None)
        idata = calibrate_triaxial(data[0], data[1], _triaxial_spec(scene), sampler,
                                   ks["nuts_sampler"], ks["predictive_draws"], truth,
                                   str(scene.path), oedometer=data[2])
        _triaxial_findings(idata, scene, data)
    elif scene.kind == "joint_triaxial_psd":
        return _calibrate_joint(scene, data, sampler)
    else:
        from .inference.markov import calibrate_markov
        idata = calibrate_markov(data, scene.kind_spec, sampler, str(scene.data_path))
    idata.posterior.attrs["scene_kind"] = scene.kind
    return idata


def _calibrate_joint(scene, data, sampler):
    """A joint result keeps ``scene_kind = "triaxial"``: it is a triaxial result (groups,
    report) with the sieve block added, listed in ``joint_blocks``."""
    from .inference.joint import calibrate_joint
    from .inference.triaxial import read_truth
    ks = scene.kind_spec
    truth = read_truth(ks["truth_path"], ks["truth_material"]) if ks["truth_path"] else None
    idata = calibrate_joint(data[0], data[1], data[2], _triaxial_spec(scene),
                            _psd_block(scene), sampler, ks["nuts_sampler"],
                            ks["predictive_draws"], truth, str(scene.psd_path))
    _triaxial_findings(idata, scene, data)
    return idata


def _triaxial_findings(idata, scene, data) -> None:
    """The rows the readers cleaned (``cleaning``) and the identifiability findings
    (``identifiability``) into the posterior attrs, as JSON."""
    import json

    from .inference.identifiability import identifiability_report
    from .inference.triaxial_spec import NOISE_PARAMETERS

    names = [n for n in (*scene.kind_spec["free"], *NOISE_PARAMETERS) if n in idata.posterior]
    report = identifiability_report(idata, names, uninformed=uninformed(scene, data))
    idata.posterior.attrs.update(cleaning=json.dumps(cleaning_records(data)),
                                 identifiability=json.dumps(report))


def _psd_block(scene):
    from .inference.joint_spec import PsdAfterTests
    return PsdAfterTests(**scene.kind_spec["psd"])


def _triaxial_spec(scene):
    from .inference.triaxial_spec import TriaxialSpec
    ks = scene.kind_spec
    return TriaxialSpec(free=ks["free"], fixed=ks["fixed"], priors=ks["priors"],
                        rtol=ks["rtol"], atol=ks["atol"], max_steps=ks["max_steps"],
                        residuals=ks["residuals"], k0=ks["k0"],
                        test_effects=ks["test_effects"])
