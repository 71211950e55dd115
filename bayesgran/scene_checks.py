"""Checks of scene-file values shared by :mod:`bayesgran.scene` and the scene kinds
(:mod:`bayesgran.kinds`): each raises :class:`~bayesgran.errors.SceneError` naming the
scene file and the dotted key."""

from __future__ import annotations

import difflib
import importlib.metadata
import importlib.util
import re
from pathlib import Path

from .errors import SceneError

__all__ = ["did_you_mean", "choice", "check_prior_names", "str_list", "positive",
           "jax_sampler_installed", "resolve"]


def did_you_mean(word: str, choices) -> str:
    """``" (did you mean 'x'?)"`` for the closest of ``choices`` (case-insensitive), or ""."""
    lower = {str(c).lower(): str(c) for c in choices}
    close = difflib.get_close_matches(str(word).lower(), list(lower), n=1, cutoff=0.6)
    return f" (did you mean '{lower[close[0]]}'?)" if close else ""


def choice(value, choices, path: Path, key: str) -> str:
    """``value`` if it is one of ``choices``, else a SceneError naming ``key``."""
    if value not in choices:
        raise SceneError(f"must be one of {list(choices)}, got {value!r}"
                         f"{did_you_mean(str(value), choices)}", path, key)
    return value


def check_prior_names(priors: dict, free, path: Path, prefix: str, what: str,
                      fixed: dict | None = None) -> None:
    """Each prior names a free parameter; ``fixed`` maps held parameters to where."""
    for name in priors:
        if fixed and name in fixed:
            raise SceneError(f"'{name}' is held fixed ({fixed[name]}), so it takes no prior",
                             path, f"{prefix}.{name}")
        if name not in free:
            raise SceneError(f"no parameter '{name}' in {what}{did_you_mean(name, free)}; "
                             f"parameters: {sorted(free)}", path, f"{prefix}.{name}")


def str_list(value, path, key, allowed=None) -> tuple[str, ...]:
    """``value`` as a tuple of strings, each one of ``allowed`` when given."""
    if not all(isinstance(v, str) for v in value):
        raise SceneError("must be a list of strings", path, key)
    if allowed is not None:
        bad = [v for v in value if v not in allowed]
        if bad:
            raise SceneError(f"unknown {bad}{did_you_mean(bad[0], allowed)}; choose from "
                             f"{sorted(allowed)}", path, key)
    return tuple(value)


def positive(value, path, key, integer=False):
    """``value`` (None passes) if it is > 0; an int when ``integer``."""
    if value is not None and not value > 0:
        raise SceneError(f"must be > 0, got {value}", path, key)
    return int(value) if integer and value is not None else value


def jax_sampler_installed(name: str, path: Path, key: str) -> None:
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


def resolve(path: Path, name: str, key: str) -> Path:
    """``name`` (a path relative to the scene file's folder) made absolute; a symlink
    loop is a SceneError naming ``key``."""
    try:
        return (path.parent / name).resolve()
    except (RuntimeError, OSError) as exc:   # RuntimeError: "Symlink loop from ..."
        raise SceneError(f"data file {name} cannot be resolved ({exc})", path, key) from None
