"""The recovery study's replicates as data files GrainLearning (``run_gl.py``) reads.

    /work/venv/bin/python benchmarks/grainlearning/from_study.py [STUDY_DIR] [--out DIR]
        [--force]

``STUDY_DIR`` (default :data:`STUDY`) is the output folder of ``bayesgran recover
models/recover_rockfill_triaxial.toml``. For every ``replicates/rep_NNNNN.nc`` whose
status is "ok", its programme (group ``data``: the simulated q in kPa, eps_v of the
drained and u in kPa of the undrained tests, the isotropic void ratios) is written to
``DIR/rep_NNNNN/`` (default :data:`OUT`) as

* ``changhe_rockfill_triaxial.csv`` and ``changhe_rockfill_isotropic.csv``: the layout of
  ``data/changhe_rockfill_*.csv`` (test names, drainage, p0 and e_init from the study
  scene's design files, which the data group must match), every value written with
  ``repr`` (the shortest decimal that reads back as the same double), so reading the
  files back gives the replicate's arrays exactly (checked on every export);
* ``triaxial_truth.csv``: ``material,parameter,value`` rows (material
  ``changhe_rockfill``, what ``run_gl.py --truth`` reads) of the replicate's truth (the 9
  free parameters and the noise sds ``sigma_*``) and the scene's fixed parameters;
* ``source.json``: the replicate file, its SHA-256, the truth, and the parameters whose
  truth lies outside GrainLearning's box (:func:`rockfill.prior_bounds` of
  ``models/rockfill_triaxial.toml``: such a truth cannot be covered by GrainLearning).

A folder whose ``source.json`` names the same replicate file content is kept (``--force``
rewrites it). Failed replicates are listed and skipped.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import rockfill  # noqa: E402

STUDY = rockfill.REPO / "reports" / "recover_recover_rockfill_triaxial"
OUT = rockfill.REPO / "reports" / "bench" / "grainlearning" / "study_data"
FILES = {"triaxial": f"{rockfill.MATERIAL}_triaxial.csv",
         "isotropic": f"{rockfill.MATERIAL}_isotropic.csv", "truth": "triaxial_truth.csv"}


def sha256(path: Path) -> str:
    """SHA-256 of a file's bytes (hex)."""
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def study_design(scene_file: str):
    """``(scene, tests, isotropic)`` of the study's scene: its design files as read by
    bayesgran (names, drainage, p0 in kPa, e_init, axial strains, isotropic p in kPa)."""
    from bayesgran.kinds import load_data
    from bayesgran.scene import load_scene

    scene = load_scene(scene_file)
    tests, iso, _ = load_data(scene)
    return scene, tests, iso


def check_design(data, tests, iso) -> None:
    """Raise unless the replicate's data group has the design's tests, drainage, p0,
    axial strains and isotropic pressures."""
    same = (list(data["test"].values) == [t.name for t in tests]
            and np.array_equal(data["drained"].values, [t.drained for t in tests])
            and np.array_equal(data["p0"].values, [t.p0_kPa for t in tests])
            and all(np.array_equal(data["axial_strain"].values[i, :len(t)], t.axial_strain)
                    for i, t in enumerate(tests))
            and len(iso) == 1 and np.array_equal(data["iso0_p"].values, iso[0].p_kPa))
    if not same:
        raise SystemExit("the replicate's data group is not the programme of the study "
                         "scene's design files")


def triaxial_text(data, tests, header: str) -> str:
    """The triaxial CSV of a replicate's data group (values by ``repr``)."""
    lines = [header, "test,drainage,p0_kPa,e_init,axial_strain,q_kPa,eps_v,u_kPa"]
    for i, t in enumerate(tests):
        drainage = "drained" if t.drained else "undrained"
        for j in range(len(t)):
            second = repr(float(data["second"].values[i, j]))
            eps_v, u = (second, "") if t.drained else ("", second)
            lines.append(",".join([t.name, drainage, repr(float(t.p0_kPa)),
                                   repr(float(t.metadata["e_init"])),
                                   repr(float(data["axial_strain"].values[i, j])),
                                   repr(float(data["q"].values[i, j])), eps_v, u]))
    return "\n".join(lines) + "\n"


def isotropic_text(data, iso, header: str) -> str:
    """The isotropic CSV of a replicate's data group (one test, values by ``repr``)."""
    t = iso[0]
    lines = [header, "test,e_init,e,p_kPa"]
    for e, p in zip(data["iso0_e"].values, data["iso0_p"].values):
        lines.append(f"{t.name},{float(t.metadata['e_init'])!r},{float(e)!r},{float(p)!r}")
    return "\n".join(lines) + "\n"


def truth_text(truth: dict[str, float], fixed: dict[str, float], header: str) -> str:
    """The truth CSV: free parameters and noise sds of the replicate, fixed ones of the
    scene (b in kPa, the rest dimensionless)."""
    rows = {**truth, **fixed}
    return "\n".join([header, "material,parameter,value"]
                     + [f"{rockfill.MATERIAL},{k},{float(v)!r}" for k, v in rows.items()]) + "\n"


def header(path: Path, root) -> str:
    """Comment line naming the replicate a file was exported from."""
    return (f"# Replicate {int(root.attrs['replicate'])} of the recovery study "
            f"{path.parent.parent.name} (bayesgran recover, base seed "
            f"{int(root.attrs['base_seed'])}): {path.name}, simulated at the truth of "
            "triaxial_truth.csv with the study's noise model; exported by "
            "benchmarks/grainlearning/from_study.py, values by repr (exact round trip). "
            "q_kPa and u_kPa in kPa, strains and void ratios as fractions.")


def verify(folder: Path, data, truth: dict[str, float]) -> None:
    """Raise unless the written files read back (bayesgran's readers) as the replicate's
    arrays and truth exactly."""
    from bayesgran.io.truth import read_truth
    from bayesgran.io.triaxial import read_isotropic_csv, read_triaxial_csv

    tests = read_triaxial_csv(folder / FILES["triaxial"])
    iso = read_isotropic_csv(folder / FILES["isotropic"])
    back = read_truth(folder / FILES["truth"], rockfill.MATERIAL)
    ok = all(np.array_equal(t.q_kPa, data["q"].values[i, :len(t)])
             and np.array_equal(t.eps_v if t.drained else t.u_kPa,
                                data["second"].values[i, :len(t)])
             for i, t in enumerate(tests))
    ok = ok and np.array_equal(iso[0].e, data["iso0_e"].values)
    ok = ok and all(back[k] == v for k, v in truth.items())
    if not ok:
        raise SystemExit(f"{folder}: the files do not read back as the replicate's data")


def outside_box(truth: dict[str, float]) -> dict[str, list[float]]:
    """Free parameters whose truth lies outside GrainLearning's box: name -> [lo, hi]."""
    from bayesgran.kinds.triaxial import triaxial_spec
    from bayesgran.scene import load_scene

    spec = triaxial_spec(load_scene(rockfill.SCENE))
    lo, hi = rockfill.prior_bounds(spec)
    return {n: [float(a), float(b)] for n, a, b in zip(spec.free_in_order, lo, hi)
            if not a <= truth[n] <= b}


def export(path: Path, out: Path, force: bool) -> str:
    """Export one replicate file; a one-line message of what was done."""
    import xarray as xr

    from bayesgran.study.replicate import read_replicate

    root = read_replicate(path)
    if root.attrs.get("status") != "ok":
        return f"{path.name}: status {root.attrs.get('status')!r}, skipped"
    folder, digest = out / path.stem, sha256(path)
    source = folder / "source.json"
    if source.exists() and not force and json.loads(source.read_text())["sha256"] == digest:
        return f"{path.name}: exported before"
    with xr.open_dataset(path, group="data", engine="netcdf4") as ds:
        data = ds.load()
    scene, tests, iso = study_design(root.attrs["scene_file"])
    check_design(data, tests, iso)
    truth = {str(p): float(v) for p, v in zip(root["parameter"].values, root["truth"].values)}
    fixed = dict(scene.kind_spec["fixed"])
    note = header(path, root)
    folder.mkdir(parents=True, exist_ok=True)
    (folder / FILES["triaxial"]).write_text(triaxial_text(data, tests, note))
    (folder / FILES["isotropic"]).write_text(isotropic_text(data, iso, note))
    (folder / FILES["truth"]).write_text(truth_text(truth, fixed, note))
    verify(folder, data, {**truth, **fixed})
    outside = outside_box(truth)
    source.write_text(json.dumps({"replicate_file": str(path), "sha256": digest,
                                  "replicate": int(root.attrs["replicate"]), "truth": truth,
                                  "fixed": fixed, "outside_gl_box": outside}, indent=2) + "\n")
    return (f"{path.name} -> {folder} (read back exactly"
            + (f"; outside GrainLearning's box: {sorted(outside)})" if outside else ")"))


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("study", nargs="?", default=str(STUDY), help="study output folder")
    parser.add_argument("--out", default=str(OUT), help="where the rep_NNNNN folders go")
    parser.add_argument("--force", action="store_true", help="rewrite exported replicates")
    args = parser.parse_args(argv)
    files = sorted(Path(args.study).glob("replicates/rep_*.nc"))
    if not files:
        print(f"no replicate files in {args.study}/replicates yet")
    for path in files:
        print(export(path, Path(args.out), args.force))


if __name__ == "__main__":
    main()
