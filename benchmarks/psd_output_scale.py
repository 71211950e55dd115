"""How a PSD result scales with the number of curves: peak memory, file sizes, wall time.

Simulates ``--curves`` sieve analyses of the Tong model (each on its own 8-12 sieves of
a 21-sieve series from 0.063 to 63 mm, as a lab database holds them), writes them with
a scene, and runs ``bayesgran run`` on them in a child process, once per ``--pythonpath``
given (e.g. a checkout of an earlier commit, to measure before and after side by side
in one run on this shared machine). Reports the child's peak resident memory (its own
and its sampler processes', ``RUSAGE_CHILDREN``), wall time, the size of
``posterior.nc`` and ``report.html``, and the largest figure in pixels.

    python benchmarks/psd_output_scale.py --curves 200 --label after
    python benchmarks/psd_output_scale.py --curves 200 --label before --pythonpath /tmp/wt
"""

from __future__ import annotations

import argparse
import os
import resource
import struct
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from _benchutil import OUT_DIR, run_info, write_json

SERIES_MM = [0.063, 0.075, 0.106, 0.15, 0.212, 0.3, 0.425, 0.6, 0.85, 1.18, 2.0, 2.36,
             4.75, 6.3, 9.5, 12.5, 19.0, 25.0, 37.5, 50.0, 63.0]


def write_database(folder: Path, n_curves: int, seed: int) -> Path:
    """``n_curves`` Tong curves, Dirichlet-multinomial noise (concentration 2000), in one
    long CSV (sample, size_mm, passing_pct, dmax_mm); returns the scene file."""
    from bayesgran.inference.recovery import simulate_curves

    rng = np.random.default_rng(seed)
    rows = ["sample,size_mm,passing_pct,dmax_mm"]
    series = np.array(SERIES_MM)
    for i in range(n_curves):
        top = rng.integers(9, series.size)              # index of dmax in the series
        k = int(rng.integers(8, 13))
        low = max(0, top - k - int(rng.integers(0, 4)))
        sizes = np.sort(rng.choice(series[low:top], size=min(k, top - low), replace=False))
        theta = {"lambda_p": float(rng.lognormal(0.0, 0.6)),
                 "kappa_p": float(rng.lognormal(0.3, 0.4))}
        (curve,) = simulate_curves("tong", [theta], sizes, float(series[top]),
                                   random_seed=rng, names=[f"S{i:04d}"])
        for d, p in zip(curve.size_mm, curve.passing):
            rows.append(f"{curve.sample},{float(d)!r},{100 * p:.3f},{float(series[top])!r}")
    data = folder / "database.csv"
    data.write_text("\n".join(rows) + "\n")
    scene = folder / "database.toml"
    scene.write_text(f"""[scene]
name = "database"
[data]
path = "{data}"
[model]
psd = "tong"
[likelihood]
kind = "dirichlet_multinomial"
resolution = 0.001
[sampler]
draws = 1000
tune = 1000
chains = 4
cores = 2
random_seed = 1
""")
    return scene


def _png_size(path: Path) -> tuple[int, int]:
    with open(path, "rb") as fh:
        head = fh.read(24)
    return struct.unpack(">II", head[16:24])


def run_once(scene: Path, out: Path, pythonpath: str | None) -> dict:
    env = dict(os.environ)
    if pythonpath:
        env["PYTHONPATH"] = pythonpath
    start = time.perf_counter()
    proc = subprocess.run([sys.executable, "-m", "bayesgran.cli", "run", str(scene), "--out",
                           str(out), "--quiet"], env=env, capture_output=True, text=True)
    wall = time.perf_counter() - start
    peak_kib = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    figures = sorted((out / "figures").glob("*.png")) if (out / "figures").is_dir() else []
    pixels = {f.name: _png_size(f) for f in figures}
    return {"exit": proc.returncode, "stderr_tail": proc.stderr[-2000:], "wall_s": wall,
            "peak_rss_MiB_any_child_so_far": peak_kib / 1024,
            "posterior_nc_MB": (out / "posterior.nc").stat().st_size / 1e6
            if (out / "posterior.nc").exists() else None,
            "report_html_MB": (out / "report.html").stat().st_size / 1e6
            if (out / "report.html").exists() else None,
            "largest_figure_px": max(pixels.values(), key=lambda wh: wh[0] * wh[1])
            if pixels else None, "figures": len(pixels)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--curves", type=int, default=200)
    ap.add_argument("--seed", type=int, default=5)
    ap.add_argument("--label", default="run")
    ap.add_argument("--pythonpath", default=None,
                    help="a checkout whose bayesgran to run (default: the installed one)")
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        scene = write_database(Path(tmp), args.curves, args.seed)
        result = run_once(scene, Path(tmp) / "out", args.pythonpath)
    result.update(curves=args.curves, label=args.label, pythonpath=args.pythonpath,
                  run=run_info(argv))
    write_json(OUT_DIR / f"psd_output_scale_{args.label}.json", result)
    print({k: v for k, v in result.items() if k not in ("run", "stderr_tail")})
    return 0 if result["exit"] == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
