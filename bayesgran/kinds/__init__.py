"""The scene kinds: one registry, one module per kind.

:data:`REGISTRY` maps each ``[scene] kind`` to the ``"module:Class"`` of its
:class:`~bayesgran.kinds.base.SceneKind`; a kind's module is imported the first time
the kind is asked for (as xarray finds its backends), so a PSD scene imports no JAX.
Everything that depends on the kind asks :func:`get_kind`; a name the registry does
not hold is refused with the list of known kinds. :func:`register_kind` adds a kind
(a plugin, or a test's toy kind).

The functions below (:func:`load_data`, :func:`calibrate`, :func:`uninformed`) are the kind's methods for a scene, for callers that hold a scene;
:func:`report` those of a result.
"""

from __future__ import annotations

import importlib

from ..errors import SceneError
from .base import SceneKind

__all__ = ["REGISTRY", "SceneKind", "get_kind", "known_kinds", "register_kind",
           "recovering_kinds", "added_kinds", "load_data", "calibrate", "report",
           "uninformed", "cleaning_records"]

REGISTRY: dict[str, str] = {
    "psd": "bayesgran.kinds.psd:PsdKind",
    "weibull": "bayesgran.kinds.weibull:WeibullKind",
    "breakage_matrix": "bayesgran.kinds.matrix:BreakageMatrixKind",
    "markov": "bayesgran.kinds.markov:MarkovKind",
    "triaxial": "bayesgran.kinds.triaxial:TriaxialKind",
    "joint_triaxial_psd": "bayesgran.kinds.triaxial:JointKind",
}
"""Scene kind -> ``"module:Class"``: PSD curves (the default kind), crushing tests
(Weibull strength), replicate breakage matrices, PSDs after compression through the
Markov chain, triaxial and compression tests (the ch. 8 constitutive model; JAX), and
those tests jointly with the sieve curves after them."""

_BUILTIN = dict(REGISTRY)
"""The kinds bayesgran ships."""

_LOADED: dict[str, SceneKind] = {}


def known_kinds() -> list[str]:
    """The registered kind names, sorted."""
    return sorted(REGISTRY)


def register_kind(name: str, target: str) -> None:
    """Register (or replace) kind ``name`` as ``"module:Class"``; registering the same
    target again keeps the loaded kind."""
    module, sep, cls = target.partition(":")
    if not (module and sep and cls):
        raise ValueError(f"register_kind({name!r}, {target!r}): write 'module:Class'")
    if REGISTRY.get(name) != target:
        REGISTRY[name] = target
        _LOADED.pop(name, None)


def added_kinds(name: str) -> dict[str, str]:
    """``{name: "module:Class"}`` when kind ``name`` was added with :func:`register_kind`
    (so another process, e.g. a Dask worker, must register it too); {} for a built-in
    kind."""
    return {} if REGISTRY.get(name) == _BUILTIN.get(name) else {name: REGISTRY[name]}


def get_kind(name: str, path=None) -> SceneKind:
    """The kind registered as ``name``; a SceneError (of the scene file ``path``, key
    ``scene.kind``) listing the known kinds for any other name."""
    if name not in REGISTRY:
        raise SceneError(f"unknown scene kind '{name}'; kinds: {known_kinds()}", path,
                         "scene.kind")
    if name not in _LOADED:
        module, _, cls = REGISTRY[name].partition(":")
        kind = getattr(importlib.import_module(module), cls)()
        kind.name = name
        _LOADED[name] = kind
    return _LOADED[name]


def recovering_kinds() -> list[str]:
    """The kinds with a recovery-study adapter (those that override
    :meth:`SceneKind.recovery_adapter`)."""
    return [n for n in known_kinds()
            if type(get_kind(n)).recovery_adapter is not SceneKind.recovery_adapter]


def load_data(scene):
    """The scene's data (:meth:`SceneKind.load_data` of its kind)."""
    return get_kind(scene.kind, scene.path).load_data(scene)


def calibrate(scene, data, sampler):
    """The scene's posterior, with ``posterior.attrs["scene_kind"]`` (the kind whose
    report the result gets)."""
    kind = get_kind(scene.kind, scene.path)
    idata = kind.calibrate(scene, data, sampler)
    idata.posterior.attrs["scene_kind"] = kind.result_kind or kind.name
    return idata


def report(idata, out_dir, title: str | None = None):
    """Write the report of a result (the kind in ``posterior.attrs["scene_kind"]``; PSD
    when it has none) into ``out_dir``; the path of ``report.html``."""
    kind = idata.posterior.attrs.get("scene_kind", "psd")
    return get_kind(kind).report(idata, out_dir, title)


def uninformed(scene, data) -> list:
    """Free parameters of the scene that no data block informs."""
    return get_kind(scene.kind, scene.path).uninformed(scene, data)


def cleaning_records(data) -> list[dict]:
    """The rows the readers dropped, merged or split off, over every dataset of ``data``
    (a kind's data, or a tuple of them), as JSON-able dicts (path, line, rule, action,
    detail); path is the file's name (the provenance holds the full path and hash of
    every file)."""
    from dataclasses import asdict
    from pathlib import Path

    from .sieve import Curves

    records = []
    for block in data if isinstance(data, tuple) else (data,):
        datasets = [block] if isinstance(block, Curves) else (
            block if isinstance(block, list) else ())
        for dataset in datasets:
            records += [{**asdict(r), "path": Path(r.path).name if r.path else ""}
                        for r in getattr(dataset, "cleaning", ())]
    return records
