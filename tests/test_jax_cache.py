"""The persistent compilation cache of bayesgran._jax: used when present, harmless when
absent, turned off or unwritable. Each case runs in a fresh process (the cache is set
up once, when bayesgran first imports JAX)."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from bayesgran._jax import compilation_cache_dir

# compile one program, report the cache folder in use and JAX's cache-hit events
PROGRAM = """
import json
import jax
hits = []
jax.monitoring.register_event_listener(
    lambda name, **_: hits.append(name) if name.endswith("cache_hits") else None)
from bayesgran._jax import CACHE_DIR, jnp
value = float(jax.jit(lambda x: jnp.sum(jnp.sin(x) ** 2))(jnp.arange(5.0)))
print(json.dumps({"dir": None if CACHE_DIR is None else str(CACHE_DIR),
                  "hits": len(hits), "value": value}))
"""


def _run(env_cache, tmp_path):
    env = {k: v for k, v in os.environ.items()
           if k not in ("BAYESGRAN_JAX_CACHE", "JAX_COMPILATION_CACHE_DIR")}
    env.update(BAYESGRAN_JAX_CACHE=env_cache, XDG_CACHE_HOME=str(tmp_path / "xdg"),
               JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS="0")
    out = subprocess.run([sys.executable, "-W", "error", "-c", PROGRAM], env=env,
                         capture_output=True, text=True, check=True, timeout=300)
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_second_process_reads_the_first_ones_compilation(tmp_path):
    cache = tmp_path / "cache"
    first = _run(str(cache), tmp_path)
    assert first["dir"] == str(cache) and first["hits"] == 0
    assert any(p.name.endswith("-cache") for p in cache.iterdir())
    second = _run(str(cache), tmp_path)
    assert second["hits"] >= 1 and second["value"] == first["value"]


def test_turned_off_and_unwritable_folders_compile_without_a_cache(tmp_path):
    reference = _run("off", tmp_path)
    assert reference["dir"] is None
    blocker = tmp_path / "a-file"
    blocker.write_text("not a folder")
    unwritable = _run(str(blocker / "cache"), tmp_path)     # mkdir fails
    assert unwritable["dir"] is None and unwritable["value"] == reference["value"]


@pytest.mark.skipif(hasattr(os, "geteuid") and os.geteuid() == 0,
                    reason="root writes into read-only folders")
def test_read_only_folder_is_not_used(tmp_path):
    cache = tmp_path / "ro"
    cache.mkdir()
    cache.chmod(0o555)
    try:
        assert _run(str(cache), tmp_path)["dir"] is None
    finally:
        cache.chmod(0o755)


def test_folder_precedence():
    assert compilation_cache_dir({"BAYESGRAN_JAX_CACHE": "OFF",
                                  "JAX_COMPILATION_CACHE_DIR": "/x"}) is None
    assert compilation_cache_dir({"BAYESGRAN_JAX_CACHE": "/a",
                                  "JAX_COMPILATION_CACHE_DIR": "/x"}) == Path("/a")
    assert compilation_cache_dir({"JAX_COMPILATION_CACHE_DIR": "/x"}) is None   # JAX's
    assert compilation_cache_dir({"XDG_CACHE_HOME": "/c"}) == Path("/c/bayesgran/jax")
