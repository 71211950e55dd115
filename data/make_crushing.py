"""Regenerate the synthetic crushing tests shipped in data/ (run from the repo root).

    python data/make_crushing.py [--force]

The thesis (Tong 2020, §5.3.1 and §5.3.3 validation settings) gives Weibull parameters of a silica
sand (Nakata et al. 2001) and of glass beads (Hagerty et al. 1993), not the crushing
tests behind them, so the shipped files are simulated from those parameters with
bayesgran.inference.strength.simulate_crushing. Particle counts, the size draw
(uniform over the tested range) and the machine force limit (particles still intact
at the limit are recorded unbroken: right-censored) are chosen here and recorded in
each file's header. Sizes are rounded to 0.001 mm and forces to 0.01 N, as a lab sheet
would hold them.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from bayesgran.inference.strength import simulate_crushing
from bayesgran.io.crushing import crushing_tests, write_crushing_csv

HERE = Path(__file__).resolve().parent

SERIES = {
    "crushing_silica_sand_synthetic.csv": dict(
        material="silica sand", source="Nakata et al. (2001), via Tong (2020) §5.3.1, fig. 5.10",
        m=4.2, sigma0=18.5, d0=1.5, size_range=(1.4, 1.7), n=30, limit_N=50.0, seed=2001),
    "crushing_glass_beads_synthetic.csv": dict(
        material="glass beads", source="Hagerty et al. (1993), via Tong (2020) §5.3.3, fig. 5.12",
        m=8.0, sigma0=150.0, d0=0.7, size_range=(0.6, 0.84), n=30, limit_N=84.0, seed=1993),
}


def make(filename: str, s: dict, force: bool) -> Path:
    rng = np.random.default_rng(s["seed"])
    sizes = rng.uniform(*s["size_range"], s["n"])
    raw = simulate_crushing(s["n"], sizes, s["m"], s["sigma0"], s["d0"],
                            censor_force_N=s["limit_N"], random_seed=rng)
    metadata = {"material": s["material"], "source": s["source"],
                **raw.metadata, "machine_limit_N": s["limit_N"]}
    tests = crushing_tests(np.round(raw.size_mm, 3), np.round(raw.force_N, 2), raw.broken,
                           sample=[f"p{i + 1:02d}" for i in range(s["n"])], metadata=metadata)
    lo, hi = s["size_range"]
    header = [
        f"Synthetic single-particle crushing tests of {s['material']} ({s['source']}).",
        "Generator: data/make_crushing.py (bayesgran.inference.strength.simulate_crushing); "
        f"Weibull m = {s['m']:g}, sigma0 = {s['sigma0']:g} MPa at d0 = {s['d0']:g} mm, "
        "size effect (d/d0)^3 (T2.12), no coordination factor (two platens, C = 2).",
        f"{s['n']} particles, sizes uniform in {lo:g}-{hi:g} mm; machine force limit "
        f"{s['limit_N']:g} N: {tests.n_censored} particles unbroken at the limit "
        f"(broken = false, force_N = the limit); seed {s['seed']}.",
        "Stress = force_N / size_mm^2 (Jaeger, MPa). Sizes rounded to 0.001 mm, forces to "
        "0.01 N.",
        "NOT measured data: the true parameters are in columns m_true, sigma0_true_MPa, "
        "d0_true_mm.",
    ]
    path = HERE / filename
    write_crushing_csv(tests, path, header, overwrite=force)
    return path


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--force", action="store_true", help="overwrite existing files")
    args = parser.parse_args(argv)
    for filename, settings in SERIES.items():
        try:
            path = make(filename, settings, args.force)
        except FileExistsError:
            raise SystemExit(f"{HERE / filename} exists; run with --force to regenerate it")
        print(f"wrote {path}")


if __name__ == "__main__":
    main()
