"""Regenerate the synthetic triaxial and isotropic compression tests shipped in data/.

    python data/make_triaxial.py [--force]        (run from the repo root)

The thesis (Tong 2020, ch. 8, table 8.1) gives the 12 parameters of the
breakage-dependent critical-state model for Cambria sand and Changhe rockfill, and shows
the measured test curves only in figures, so the shipped tests are simulated from those
parameters. Each material gets two files: a triaxial programme (drained and undrained
tests, read by ``bayesgran.io.triaxial.read_triaxial_csv``) and one isotropic
compression test (``read_isotropic_csv``). ``data/triaxial_truth.csv`` lists the true
parameters and the noise settings, so a posterior can be compared with the truth.

Settings (recorded in every file's header):

* e_init (void ratio before isotropic compression, at p = 0): 0.52 for Cambria sand
  (thesis); 0.35 for Changhe rockfill, chosen here (the thesis gives none).
* Programmes: a subset of the thesis' confining pressures (theory.md section 6), axial
  strain recorded at 0.01, 0.02, ... (no e1 = 0 point) up to 0.25 (Changhe) or 0.40
  (Cambria).
* Truth curves: the SciPy reference ``bayesgran.constitutive.reference.reference_triaxial``
  (``solve_ivp``, Radau, rtol 1e-10), not the JAX integrators the calibration uses, so
  the data does not share the calibration's integrator. A failed or non-finite
  reference path stops the generator (no test is silently dropped). Isotropic void
  ratios: the ICL through e_init, ``icl_void_ratio(p, icl_pressure(e_init, N, lam), N,
  lam)``.
* Noise (the triaxial likelihood is written to match it): per test, Gaussian iid with
  sd = SD_REL x max over the test's recorded points of |true value|, for q_kPa, for
  eps_v (drained tests) and for u_kPa (undrained tests); isotropic void ratio e: sd
  SD_E absolute. One ``numpy.random.default_rng(seed)`` per file, drawn in file order
  (per test: q, then eps_v or u; isotropic: e).
* Rounding: q and u to 0.01 kPa, eps_v to 1e-6, e to 1e-5, p of the isotropic tests to
  0.01 kPa (the true e is computed at the rounded p).

The output is deterministic: rerunning rewrites the files byte-identically (with the
same NumPy/SciPy builds). Existing files are kept unless ``--force`` is given.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from bayesgran.io.atomic import atomic_open
from bayesgran.constitutive import CAMBRIA_SAND, CHANGHE_ROCKFILL, PARAM_NAMES
from bayesgran.constitutive.model import icl_pressure, icl_void_ratio
from bayesgran.constitutive.reference import reference_triaxial

HERE = Path(__file__).resolve().parent

SD_REL = {"q": 0.02, "eps_v": 0.02, "u": 0.02}
"""Relative noise sd of q_kPa, eps_v (drained) and u_kPa (undrained), per test."""
SD_E = 0.002
"""Absolute noise sd of the void ratio of isotropic tests."""
METHOD, RTOL, ATOL = "Radau", 1e-10, 1e-12
STRAIN_STEP = 0.01

MATERIALS = {
    "changhe_rockfill": {
        "label": "Changhe rockfill", "theta": CHANGHE_ROCKFILL, "truth": "CHANGHE_ROCKFILL",
        "e_init": 0.35,
        "e_init_note": "chosen here: the thesis gives no e_init for Changhe rockfill",
        "drained": (400, 1200, 2500, 4000), "undrained": (400, 1200, 2500, 4000),
        "n_strain": 25, "seed_triaxial": 8101,
        "iso_p": (50.0, 4000.0), "n_iso": 15, "seed_iso": 8102},
    "cambria_sand": {
        "label": "Cambria sand", "theta": CAMBRIA_SAND, "truth": "CAMBRIA_SAND",
        "e_init": 0.52, "e_init_note": "thesis value",
        "drained": (2100, 8000, 26000, 52000), "undrained": (6400, 34000, 68900),
        "n_strain": 40, "seed_triaxial": 8103,
        "iso_p": (500.0, 70000.0), "n_iso": 15, "seed_iso": 8104},
}

COLUMNS = "test,drainage,p0_kPa,e_init,axial_strain,q_kPa,eps_v,u_kPa"


def strain_grid(n: int) -> np.ndarray:
    """Axial strains 0.01, 0.02, ..., n x 0.01 (each the double nearest its decimal)."""
    return np.round(STRAIN_STEP * np.arange(1, n + 1), 2)


def fixed(value: float, decimals: int) -> str:
    """``value`` rounded to ``decimals`` places, without a ``-0.00``."""
    return f"{round(float(value), decimals) + 0.0:.{decimals}f}"


def params_text(theta) -> str:
    return ", ".join(f"{name} = {float(v):g}" for name, v in zip(PARAM_NAMES, theta))


def true_test(theta, p0: float, e_init: float, e1: np.ndarray, drained: bool) -> dict:
    """q and eps_v (drained) or u (undrained) of the reference path at ``e1``."""
    ref = reference_triaxial(theta, float(p0), e_init, float(e1[-1]), drained,
                             e1_eval=e1, method=METHOD, rtol=RTOL, atol=ATOL)
    outputs = [ref.p, ref.q, ref.eps_v, ref.eps_s, ref.e, ref.w_p, ref.u]
    kind = "drained" if drained else "undrained"
    if not ref.success or ref.e1.size != e1.size or not all(
            np.all(np.isfinite(x)) for x in outputs):
        raise SystemExit(f"reference path failed: {kind} p0 = {p0} kPa (success = "
                         f"{ref.success}, {ref.e1.size} of {e1.size} points); drop this "
                         "p0 from MATERIALS and say so")
    if np.min(ref.p) <= 0:
        raise SystemExit(f"{kind} p0 = {p0} kPa reaches p <= 0 (liquefaction); drop it")
    second = ("eps_v", ref.eps_v) if drained else ("u", ref.u)
    return {"q": ref.q, second[0]: second[1], "p_min": float(np.min(ref.p))}


def triaxial_file(key: str, m: dict) -> tuple[str, list[dict]]:
    """Text of the triaxial CSV of material ``key`` and a summary row per test."""
    rng = np.random.default_rng(m["seed_triaxial"])
    e1 = strain_grid(m["n_strain"])
    programme = [(True, p0) for p0 in m["drained"]] + [(False, p0) for p0 in m["undrained"]]
    rows, summary = [], []
    for drained, p0 in programme:
        name = f"{'D' if drained else 'U'}{p0}"
        true = true_test(m["theta"], p0, m["e_init"], e1, drained)
        second = "eps_v" if drained else "u"
        sd = {k: SD_REL[k] * float(np.max(np.abs(true[k]))) for k in ("q", second)}
        q = true["q"] + rng.normal(0.0, sd["q"], e1.size)
        v = true[second] + rng.normal(0.0, sd[second], e1.size)
        for i, strain in enumerate(e1):
            cells = [name, "drained" if drained else "undrained", f"{p0:g}",
                     f"{m['e_init']:g}", f"{strain:.2f}", fixed(q[i], 2),
                     fixed(v[i], 6) if drained else "", "" if drained else fixed(v[i], 2)]
            rows.append(",".join(cells))
        summary.append({"material": key, "test": name, "p0": p0, "sd": sd,
                        "second": second, "q_peak_true": float(np.max(true["q"])),
                        "e1_peak_true": float(e1[np.argmax(true["q"])]),
                        "q_peak_shipped": float(np.max(np.round(q, 2))),
                        "p_min": true["p_min"]})
    sd_text = "; ".join(
        f"{s['test']} q {s['sd']['q']:.4g} kPa, "
        + (f"eps_v {s['sd']['eps_v']:.4g}" if s["second"] == "eps_v"
           else f"u {s['sd']['u']:.4g} kPa") for s in summary)
    header = [
        (f"Triaxial compression tests of {m['label']}, drained and undrained (thesis "
         "ch. 8): NOT measured data."),
        ("synthetic, generated by data/make_triaxial.py (python data/make_triaxial.py "
         "--force rewrites this file byte-identically)."),
        (f"Truth: table 8.1 (Tong 2020), bayesgran.constitutive.{m['truth']}: "
         f"{params_text(m['theta'])}; also in data/triaxial_truth.csv."),
        (f"e_init = {m['e_init']:g} (void ratio before isotropic compression, at p = 0; "
         f"{m['e_init_note']})."),
        (f"Programme: drained p0 = {', '.join(map(str, m['drained']))} kPa; undrained p0 = "
         f"{', '.join(map(str, m['undrained']))} kPa; axial strain {STRAIN_STEP:g} to "
         f"{e1[-1]:g} step {STRAIN_STEP:g} ({e1.size} points, no e1 = 0 point)."),
        ("Truth integrator: bayesgran.constitutive.reference.reference_triaxial (SciPy "
         f"solve_ivp {METHOD}, rtol {RTOL:g}, atol {ATOL:g} on the state scaled by p0; "
         "isotropic-stage plastic work by adaptive quad), not the JAX integrators."),
        ("Noise: per test, Gaussian iid, sd = "
         f"{SD_REL['q']:g} x max over the test's points of |true q| for q_kPa, "
         f"{SD_REL['eps_v']:g} x max |true eps_v| for eps_v (drained), "
         f"{SD_REL['u']:g} x max |true u| for u_kPa (undrained); "
         f"numpy.random.default_rng({m['seed_triaxial']}) for the whole file, drawn in "
         "file order (per test: q, then eps_v or u)."),
        f"Noise sd per test (4 significant figures): {sd_text}.",
        ("Rounding: q_kPa and u_kPa to 0.01 kPa, eps_v to 1e-6. Compression positive; "
         "eps_v < 0 is dilation; u = p0 + q/3 - p (excess pore pressure)."),
    ]
    return text(header, COLUMNS, rows), summary


def isotropic_file(m: dict) -> str:
    """Text of the isotropic compression CSV of a material."""
    rng = np.random.default_rng(m["seed_iso"])
    theta, e_init = m["theta"], m["e_init"]
    p = np.round(np.geomspace(*m["iso_p"], m["n_iso"]), 2)
    p_icl = float(icl_pressure(e_init, theta.N, theta.lam))
    e_true = icl_void_ratio(p, p_icl, theta.N, theta.lam)
    e = e_true + rng.normal(0.0, SD_E, p.size)
    rows = [f"ICL,{e_init:g},{fixed(ei, 5)},{fixed(pi, 2)}" for ei, pi in zip(e, p)]
    lo, hi = m["iso_p"]
    header = [
        f"Isotropic compression test of {m['label']} (thesis ch. 8): NOT measured data.",
        ("synthetic, generated by data/make_triaxial.py (python data/make_triaxial.py "
         "--force rewrites this file byte-identically)."),
        (f"Truth: table 8.1 (Tong 2020), bayesgran.constitutive.{m['truth']}: "
         f"{params_text(theta)}; the ICL uses N and lam only."),
        f"e_init = {e_init:g} (void ratio at p = 0; {m['e_init_note']}).",
        (f"p: {p.size} log-spaced values from {lo:g} to {hi:g} kPa (rounded to 0.01 kPa). "
         "True e on the ICL (T8.4) through e_init: "
         "bayesgran.constitutive.model.icl_void_ratio(p, icl_pressure(e_init, N, lam), N, "
         f"lam), p_ICL = {p_icl:.6g} kPa (closed form, no integrator)."),
        (f"Noise: Gaussian iid, sd = {SD_E:g} (absolute) on e; "
         f"numpy.random.default_rng({m['seed_iso']}). e rounded to 1e-5."),
    ]
    return text(header, "test,e_init,e,p_kPa", rows)


def truth_file() -> str:
    rows = []
    for key, m in MATERIALS.items():
        rows += [f"{key},{name},{float(v)!r}" for name, v in zip(PARAM_NAMES, m["theta"])]
        rows += [f"{key},sd_rel_{k},{v!r}" for k, v in SD_REL.items()]
        rows.append(f"{key},sd_e,{SD_E!r}")
    header = [
        ("True parameters of the synthetic tests data/{changhe_rockfill,cambria_sand}_"
         "{triaxial,isotropic}.csv: table 8.1 (Tong 2020), bayesgran.constitutive."
         "CHANGHE_ROCKFILL and CAMBRIA_SAND."),
        ("synthetic, generated by data/make_triaxial.py. Noise settings: sd_rel_* = sd / "
         "max over a test's points of |true value| (q_kPa; eps_v of drained tests; u_kPa "
         "of undrained tests); sd_e = absolute sd of the isotropic void ratio."),
        ("e_init (known, not calibrated): changhe_rockfill 0.35 (chosen; not in the "
         "thesis), cambria_sand 0.52 (thesis)."),
    ]
    return text(header, "material,parameter,value", rows)


def text(header: list[str], columns: str, rows: list[str]) -> str:
    return "".join(f"# {line}\n" for line in header) + columns + "\n" + "".join(
        row + "\n" for row in rows)


def write(filename: str, content: str) -> None:
    with atomic_open(str(HERE / filename)) as fh:
        fh.write(content)
    print(f"wrote data/{filename}")


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--force", action="store_true", help="overwrite existing files")
    args = parser.parse_args(argv)
    start = time.perf_counter()
    files, summary = {}, []
    for key, m in MATERIALS.items():
        files[f"{key}_triaxial.csv"], rows = triaxial_file(key, m)
        files[f"{key}_isotropic.csv"] = isotropic_file(m)
        summary += rows
    files["triaxial_truth.csv"] = truth_file()
    if not args.force:
        existing = [name for name in files if (HERE / name).exists()]
        if existing:
            raise SystemExit(f"{', '.join(existing)} exist in {HERE}; run with --force to "
                             "regenerate them")
    for filename, content in files.items():
        write(filename, content)
    print(f"{'material':<17}{'test':<7}{'peak q true':>12}{'at e1':>7}{'peak q file':>13}"
          f"{'min p':>10}")
    for s in summary:
        print(f"{s['material']:<17}{s['test']:<7}{s['q_peak_true']:>12.1f}"
              f"{s['e1_peak_true']:>7.2f}{s['q_peak_shipped']:>13.1f}{s['p_min']:>10.1f}")
    print(f"wall time {time.perf_counter() - start:.2f} s")


if __name__ == "__main__":
    main()
