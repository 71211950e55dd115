"""What the run path of each shipped scene imports and compiles (issue 6, lean scenes).

For every scene in ``models/``, in a fresh ``python -X importtime`` process (so no scene
inherits another's imports):

1. ``bayesgran validate <scene>`` through ``bayesgran.cli.main``: the run path up to
   sampling (read and check the scene, read the data, build the PyMC model); its wall
   time includes the imports;
2. the scene's model built again (imports done: the build alone), then its ``logp`` and
   ``dlogp`` compiled into one function, as NUTS evaluates them, and evaluated at the
   model's initial point: the compile time, the first evaluation and the median of 5
   later ones. For a comparison scene this is the scene's own model (a run builds one
   per compared model); for a triaxial scene the first evaluation includes JAX's
   compilation of the programme and its Jacobian.

From the child's stderr (``-X importtime``): the total import time (sum of the modules'
own times), the 10 top-level packages with the most import time and the 10 costliest
imports made at top level (cumulative, i.e. with what they import). Also the number of
modules loaded at the end and whether JAX or Dask was among them. PyTensor's compile
cache is whatever this machine holds (warm after a first run); on a shared machine the
compile waits for PyTensor's compile-directory lock while other processes compile, so
its CPU time (this process and the C compiler it starts) is given next to the wall time.

Output: reports/bench/scene_imports.json and scene_imports.md.
Usage: python benchmarks/scene_imports.py [--scenes demo,weibull_silica_sand]
"""

from __future__ import annotations

import argparse
import json
import re
import statistics
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

REPO = Path(__file__).resolve().parent.parent
_IMPORT_LINE = re.compile(r"import time:\s+(\d+) \|\s+(\d+) \|( *)(\S+)")
HEAVY = ("jax", "numpyro", "blackjax", "dask", "distributed", "bayesgran.constitutive")


def scene_model(scene, data):
    """The PyMC model the scene's run samples (built as ``bayesgran validate`` does)."""
    source = str(scene.data_path)
    if scene.kind == "psd":
        if scene.evolution is not None:
            from bayesgran.inference.evolution import build_series_model
            return build_series_model(data, scene.evolution, scene.spec, source)[0]
        from bayesgran.inference.calibrate import build_model
        return build_model(data, scene.spec, source)[0]
    if scene.kind == "weibull":
        from bayesgran.inference.strength import build_strength_model
        return build_strength_model(data, scene.kind_spec)
    if scene.kind == "breakage_matrix":
        from bayesgran.inference.matrix import build_breakage_matrix_model
        return build_breakage_matrix_model(
            data[0], concentration=scene.kind_spec["concentration"])[0]
    if scene.kind == "markov":
        from bayesgran.inference.markov import build_markov_model
        return build_markov_model(data, scene.kind_spec, source)[0]
    from bayesgran.inference.triaxial import build_triaxial_model, programme
    from bayesgran.kinds.triaxial import triaxial_spec
    return build_triaxial_model(programme(*data), triaxial_spec(scene), source)


def _child(scene_path: str) -> None:
    """Measure one scene in this process; print the result as the last stdout line."""
    start = time.perf_counter()
    from bayesgran.cli import main
    code = main(["validate", scene_path])
    validate_s = time.perf_counter() - start
    from _benchutil import Clock  # after the run path: its imports are loaded by now

    from bayesgran.kinds import load_data
    from bayesgran.scene import load_scene

    scene = load_scene(scene_path)
    data = load_data(scene)
    t = time.perf_counter()
    model = scene_model(scene, data)
    build_s = time.perf_counter() - t
    with Clock() as compile_clock:
        logp_dlogp = model.compile_fn([model.logp(), model.dlogp()])
    point = model.initial_point()
    t = time.perf_counter()
    logp_dlogp(point)
    first_s = time.perf_counter() - t
    later = []
    for _ in range(5):
        t = time.perf_counter()
        logp_dlogp(point)
        later.append(time.perf_counter() - t)
    print(json.dumps({
        "validate_exit_code": code, "validate_s": validate_s, "build_s": build_s,
        "compile_logp_dlogp_s": compile_clock.wall,
        "compile_logp_dlogp_cpu_s": compile_clock.cpu, "first_logp_dlogp_s": first_s,
        "logp_dlogp_s": statistics.median(later), "kind": scene.kind,
        "free_parameters": len(model.free_RVs), "modules_loaded": len(sys.modules),
        "loaded": [m for m in HEAVY if m in sys.modules]}))


def parse_importtime(stderr: str) -> dict:
    """Total import time and the costliest packages / top-level imports (seconds)."""
    own, top, total = {}, [], 0
    for line in stderr.splitlines():
        match = _IMPORT_LINE.match(line)
        if match is None:
            continue
        self_us, cumulative_us, indent, name = (int(match[1]), int(match[2]), match[3],
                                                match[4])
        total += self_us
        root = name.split(".")[0]
        own[root] = own.get(root, 0) + self_us
        if len(indent) <= 1:
            top.append((name, cumulative_us))
    by_package = sorted(own.items(), key=lambda kv: -kv[1])[:10]
    by_import = sorted(top, key=lambda kv: -kv[1])[:10]
    return {"import_s": total / 1e6,
            "top_packages_s": {name: us / 1e6 for name, us in by_package},
            "top_imports_cumulative_s": {name: us / 1e6 for name, us in by_import}}


def measure(scene_path: Path) -> dict:
    """Run the child for one scene under ``-X importtime``."""
    start = time.perf_counter()
    done = subprocess.run([sys.executable, "-X", "importtime", __file__, "--child",
                           str(scene_path)], cwd=REPO, capture_output=True, text=True,
                          timeout=3600)
    wall = time.perf_counter() - start
    if done.returncode != 0:
        raise RuntimeError(f"{scene_path.name}: {done.stderr[-2000:]}")
    result = json.loads(done.stdout.strip().splitlines()[-1])
    return {"scene": scene_path.stem, **result, "process_wall_s": wall,
            **parse_importtime(done.stderr)}


def markdown(rows: list[dict]) -> str:
    head = ("| scene | kind | modules | imports (s) | JAX | Dask | validate (s) | build (s) | "
            "compile logp+dlogp, wall / CPU (s) | first eval (s) | eval (ms) | "
            "top packages (s) |\n"
            "|---|---|---|---|---|---|---|---|---|---|---|---|\n")
    lines = []
    for r in rows:
        top = ", ".join(f"{k} {v:.2f}" for k, v in list(r["top_packages_s"].items())[:4])
        lines.append(
            f"| {r['scene']} | {r['kind']} | {r['modules_loaded']} | {r['import_s']:.2f} | "
            f"{'yes' if 'jax' in r['loaded'] else 'no'} | "
            f"{'yes' if {'dask', 'distributed'} & set(r['loaded']) else 'no'} | "
            f"{r['validate_s']:.2f} | {r['build_s']:.3f} | {r['compile_logp_dlogp_s']:.2f} / "
            f"{r['compile_logp_dlogp_cpu_s']:.2f} | "
            f"{r['first_logp_dlogp_s']:.3f} | {1e3 * r['logp_dlogp_s']:.2f} | {top} |")
    return head + "\n".join(lines) + "\n"


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--child", help=argparse.SUPPRESS)
    ap.add_argument("--scenes", help="comma-separated scene names (default: all in models/)")
    args = ap.parse_args(argv)
    if args.child:
        return _child(args.child)
    from _benchutil import OUT_DIR, run_info, write_json, write_text

    paths = sorted((REPO / "models").glob("*.toml"))
    if args.scenes:
        names = args.scenes.split(",")
        paths = [p for p in paths if p.stem in names]
    rows = []
    for path in paths:
        rows.append(measure(path))
        print(f"{path.stem}: {rows[-1]['process_wall_s']:.1f} s", flush=True)
    write_json(OUT_DIR / "scene_imports.json", {"run": run_info(argv), "scenes": rows})
    table = markdown(rows)
    write_text(OUT_DIR / "scene_imports.md", "# Imports and compile time of each scene's "
               "run path (benchmarks/scene_imports.py)\n\n" + table)
    print(table)


if __name__ == "__main__":
    main()
