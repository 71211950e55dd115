"""Small helpers shared by the scripts in ``benchmarks/`` (not a benchmark itself).

Atomic output files, a wall + CPU clock that also counts the sampler's worker
processes, run metadata, and the NUTS diagnostics the benchmarks report.
"""

from __future__ import annotations

import json
import os
import platform
import resource
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from bayesgran.inference.store import atomic_write, atomic_write_text

REPO = Path(__file__).resolve().parent.parent
OUT_DIR = REPO / "reports" / "bench"

TONG_SIEVES_MM = [0.063, 0.075, 0.15, 0.212, 0.3, 0.425, 0.6, 0.85, 1.18, 1.7, 2.0]
"""Sieve set of the Coop et al. (2004) series in data/make_synthetic.py (mm)."""
TONG_DMAX_MM = 2.36


def write_text(path, text: str) -> Path:
    return atomic_write_text(text, path)


def _jsonable(obj):
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _jsonable(obj.tolist())
    if isinstance(obj, (np.bool_,)):
        return bool(obj)
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        v = float(obj)
        return v if np.isfinite(v) else None
    return obj


def write_json(path, data) -> Path:
    return write_text(path, json.dumps(_jsonable(data), indent=2, ensure_ascii=False) + "\n")


def save_figure(fig, path, dpi=150) -> Path:
    return atomic_write(path, lambda tmp: fig.savefig(tmp, format="png", dpi=dpi,
                                                      bbox_inches="tight"), force=True)


class Clock:
    """Wall time and CPU time (this process + waited-for children, i.e. the PyMC
    worker processes of ``pm.sample``) of a ``with`` block, in seconds."""

    @staticmethod
    def _cpu():
        s, c = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
        return s.ru_utime + s.ru_stime + c.ru_utime + c.ru_stime

    def __enter__(self):
        self._w, self._c = time.perf_counter(), self._cpu()
        return self

    def __exit__(self, *exc):
        self.wall = time.perf_counter() - self._w
        self.cpu = self._cpu() - self._c
        return False


def run_info(argv=None) -> dict:
    """Versions, machine and git state, so a result file says what produced it."""
    import arviz
    import pymc
    import pytensor
    import scipy

    def git(*args):
        try:
            return subprocess.run(["git", *args], cwd=REPO, capture_output=True, text=True,
                                  timeout=10).stdout.strip()
        except Exception:  # pragma: no cover - git missing
            return None

    return {
        "command": " ".join([Path(sys.executable).name, *(argv or sys.argv)]),
        "started_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "python": platform.python_version(), "platform": platform.platform(),
        "cpu_count": os.cpu_count(), "loadavg_at_start": list(os.getloadavg()),
        "versions": {"pymc": pymc.__version__, "pytensor": pytensor.__version__,
                     "arviz": arviz.__version__, "numpy": np.__version__,
                     "scipy": scipy.__version__},
        "git_commit": git("rev-parse", "HEAD"),
        "git_dirty_files": len([l for l in (git("status", "--porcelain") or "").splitlines() if l]),
    }


def diagnostics(idata, var_names) -> dict:
    """max r_hat, min bulk/tail ESS over ``var_names``, and the divergence count."""
    from bayesgran._arviz import az

    post = idata.posterior[list(var_names)]
    rhat = az.rhat(post)
    ess_b = az.ess(post, method="bulk")
    ess_t = az.ess(post, method="tail")
    return {
        "max_r_hat": max(float(rhat[v].max()) for v in var_names),
        "min_ess_bulk": min(float(ess_b[v].min()) for v in var_names),
        "min_ess_tail": min(float(ess_t[v].min()) for v in var_names),
        "divergences": int(idata.sample_stats["diverging"].sum()),
        "n_draws_total": int(idata.posterior.sizes["chain"] * idata.posterior.sizes["draw"]),
        "sampling_time_s": float(idata.posterior.attrs.get("sampling_time", float("nan"))),
    }


def quiet_pymc():
    """Keep PyMC's per-run INFO lines and the BLAS warning out of the benchmark output."""
    import logging
    import warnings

    warnings.filterwarnings("ignore", message="PyTensor could not link to a BLAS")
    warnings.filterwarnings("ignore", message="We recommend running at least 4 chains")
    import pymc  # noqa: F401  (pymc sets its logger to INFO on import)

    logging.getLogger("pymc").setLevel(logging.CRITICAL)


def coverage_summary(merged: dict) -> dict:
    """90 % coverage and its binomial standard error per key of ``{name: [covered, ...]}``."""
    out = {}
    for k, v in merged.items():
        c = float(np.mean(v))
        out[k] = {"coverage_90": c, "se": float(np.sqrt(c * (1 - c) / len(v))), "n": len(v)}
    return out

