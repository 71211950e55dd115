"""Noise replicates of the synthetic Changhe rockfill programme, with the shipped generator.

    /work/venv/bin/python benchmarks/grainlearning/make_replicates.py [--n 12] [--force]

Replicate 0 is the shipped programme (``data/changhe_rockfill_*.csv``, seeds 8101 and
8102): it is regenerated here and must equal the shipped files byte for byte, which
checks that this script runs the generator unchanged. Replicate k >= 1 is the same
programme, the same truth (table 8.1) and the same noise model, with other seeds:
``numpy.random.default_rng(8101000 + k)`` for the triaxial file and
``default_rng(8102000 + k)`` for the isotropic one. Everything is done by the functions of
``data/make_triaxial.py`` (``triaxial_file``, ``isotropic_file``, ``truth_file``:
Radau reference curves at rtol 1e-10, Gaussian noise of sd 0.02 x the test's largest
|true value| per test and channel, sd 0.002 on the isotropic void ratio, the same
rounding); only the seeds differ.

Written to ``reports/bench/grainlearning/data/repNN/``: the two data files (one header
line naming the replicate and its seeds before the generator's header),
``triaxial_truth.csv`` and ``scene.toml`` (``models/rockfill_triaxial.toml`` with its data
and truth paths pointed at the replicate and its output at
``reports/bench/grainlearning/bayesgran/repNN``), so the bayesgran side of the comparison
can be run with ``bayesgran run reports/bench/grainlearning/data/repNN/scene.toml``.
"""

from __future__ import annotations

import argparse
import importlib.util
import re
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
OUT = REPO / "reports" / "bench" / "grainlearning" / "data"
MATERIAL = "changhe_rockfill"
SEED_BASE = {"seed_triaxial": 8101000, "seed_iso": 8102000}


def generator():
    """``data/make_triaxial.py`` imported as a module (the data folder is no package)."""
    spec = importlib.util.spec_from_file_location("make_triaxial",
                                                  REPO / "data" / "make_triaxial.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def seeds(k: int, gen) -> dict[str, int]:
    """Seeds of replicate ``k``: the shipped ones for k = 0."""
    if k == 0:
        m = gen.MATERIALS[MATERIAL]
        return {key: m[key] for key in SEED_BASE}
    return {key: base + k for key, base in SEED_BASE.items()}


def scene_text(name: str) -> str:
    """The shipped rockfill scene with its paths pointed at a replicate folder."""
    text = (REPO / "models" / "rockfill_triaxial.toml").read_text()
    text = re.sub(r'(?m)^name = .*$', f'name = "{name}"', text)
    text = text.replace("../data/changhe_rockfill_triaxial.csv", "changhe_rockfill_triaxial.csv")
    text = text.replace("../data/changhe_rockfill_isotropic.csv", "changhe_rockfill_isotropic.csv")
    text = text.replace("../data/triaxial_truth.csv", "triaxial_truth.csv")
    out_dir = (OUT.parent / "bayesgran" / name.split("_")[-1]).relative_to(REPO)
    return text + f'\n[output]\ndir = "{out_dir}"    # relative to the repository root\n'


def replicate_files(k: int, gen) -> dict[str, str]:
    """File name -> text of replicate ``k``."""
    s = seeds(k, gen)
    m = {**gen.MATERIALS[MATERIAL], **s}
    triaxial, _ = gen.triaxial_file(MATERIAL, m)
    isotropic = gen.isotropic_file(m)
    if k == 0:
        for name, text in (("triaxial", triaxial), ("isotropic", isotropic)):
            shipped = (REPO / "data" / f"{MATERIAL}_{name}.csv").read_text()
            if text != shipped:
                raise SystemExit(f"replicate 0 differs from data/{MATERIAL}_{name}.csv: the "
                                 "generator does not reproduce the shipped file here")
    note = (f"# Replicate {k} of benchmarks/grainlearning/make_replicates.py: data/make_triaxial"
            f".py's functions with seeds {s['seed_triaxial']} (triaxial) and {s['seed_iso']} "
            "(isotropic); the generator's header follows.\n")
    return {f"{MATERIAL}_triaxial.csv": note + triaxial,
            f"{MATERIAL}_isotropic.csv": note + isotropic,
            "triaxial_truth.csv": gen.truth_file(),
            "scene.toml": scene_text(f"gl_bench_rep{k:02d}")}


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=12, help="replicates 0 .. n-1 (default 12)")
    parser.add_argument("--force", action="store_true", help="rewrite existing replicates")
    args = parser.parse_args(argv)
    gen = generator()
    for k in range(args.n):
        folder = OUT / f"rep{k:02d}"
        if (folder / "scene.toml").exists() and not args.force:
            print(f"{folder.relative_to(REPO)} exists (--force rewrites it)")
            continue
        start = time.perf_counter()
        files = replicate_files(k, gen)
        folder.mkdir(parents=True, exist_ok=True)
        for name, text in files.items():
            (folder / name).write_text(text)
        print(f"wrote {folder.relative_to(REPO)} ({time.perf_counter() - start:.1f} s)")


if __name__ == "__main__":
    main()
