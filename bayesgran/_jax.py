"""JAX with float64 and the persistent compilation cache: the one place bayesgran sets up JAX.

Every bayesgran module that uses JAX imports it from here (``from .._jax import jax,
jnp``), so float64 is on before any JAX array exists, whichever module comes first:
the constitutive paths are integrated to rtol 1e-6 and differentiated, which float32
(7 digits) cannot carry.

Compilation cache: compiling a triaxial programme and its Jacobian takes 16-75 s, paid
again in every process (each run, each recovery replicate, each Dask worker). JAX's
persistent cache keeps the compiled programs on disk, keyed by the program, the JAX
version and the backend, so a second run of the same scene reads them back instead.
The folder (:func:`compilation_cache_dir`) is ``$BAYESGRAN_JAX_CACHE`` (``off`` turns
the cache off) or ``$XDG_CACHE_HOME/bayesgran/jax`` (``~/.cache/bayesgran/jax``); where
neither variable is set and JAX's own ``$JAX_COMPILATION_CACHE_DIR`` is, JAX uses that
folder as JAX configures it, and bayesgran leaves it alone. bayesgran's folder is used
only when it can be created and written; otherwise bayesgran compiles as if there were
no cache (nothing fails). Its size is capped at :data:`CACHE_MAX_BYTES`, which also
makes JAX guard every read and write with a file lock, so concurrent workers sharing
the folder never read a half-written entry (a folder JAX filled without the cap lacks
the access-time files the cap needs, hence a folder of bayesgran's own). Programs that
compile in under a second are not cached (JAX's default). Only share the folder with
users you trust: JAX treats its entries as trusted code.
"""

import os
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402  (after the float64 switch)

__all__ = ["CACHE_ENV", "CACHE_MAX_BYTES", "CACHE_DIR", "compilation_cache_dir",
           "enable_compilation_cache", "jax", "jnp"]

CACHE_ENV = "BAYESGRAN_JAX_CACHE"
"""Environment variable naming the compilation cache folder (``off``: no cache)."""

CACHE_MAX_BYTES = 4 * 1024 ** 3
"""Size cap of the compilation cache (bytes); the least recently used entries go first.
A triaxial programme's entries are 1-10 MB."""

_OFF = ("", "0", "off", "false", "no", "none")


def compilation_cache_dir(environ=os.environ) -> Path | None:
    """bayesgran's compilation cache folder, or None where it is turned off or JAX's
    own ``JAX_COMPILATION_CACHE_DIR`` is to be used instead."""
    if CACHE_ENV in environ:
        value = environ[CACHE_ENV].strip()
        return None if value.lower() in _OFF else Path(value).expanduser()
    if environ.get("JAX_COMPILATION_CACHE_DIR"):
        return None
    base = environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "bayesgran" / "jax"


def enable_compilation_cache(path: Path | None) -> Path | None:
    """Point JAX's persistent compilation cache at ``path`` (created if missing) with the
    size cap and its file lock; returns the folder, or None (and leaves the cache off)
    where ``path`` is None or cannot be created or written."""
    if path is None:
        return None
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError:
        return None
    if not os.access(path, os.W_OK | os.X_OK):
        return None
    jax.config.update("jax_compilation_cache_dir", str(path))
    jax.config.update("jax_compilation_cache_max_size", CACHE_MAX_BYTES)
    return path


CACHE_DIR = enable_compilation_cache(compilation_cache_dir())
"""bayesgran's compilation cache folder in use in this process (None: none)."""
