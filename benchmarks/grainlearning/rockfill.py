"""The synthetic rockfill programme as GrainLearning is given it: data, bounds, model.

Shared by ``run_gl.py`` (runs in /work/venv-gl) and ``compare.py`` (either venv; it uses
only :func:`fingerprint`, :func:`replicate_paths` and :data:`REPO`, which import no JAX).

Observations. GrainLearning's data is one array ``(num_obs, num_steps)``: here one row
per recorded curve, 17 rows of 25 steps: q (kPa) of the 8 triaxial tests, eps_v (-) of the
4 drained and u (kPa) of the 4 undrained tests, the isotropic void ratio e (15 points,
the row padded to 25 steps). Steps of a row past its last point hold 0 in the observation
and in every simulation, so their residual is identically 0 and changes no weight.

Scaling. Every row is divided by its largest-magnitude observed value, sign included
(bayesgran's noise scale ``max |observed|`` per test and channel), so each row peaks at
+1. With GrainLearning's ``scale_cov_with_max`` (covariance = sigma x the row's maximum
squared = sigma) its one variance ``sigma`` is then the relative noise variance of every
curve: the Gaussian likelihood of bayesgran's noise model with one relative sd
``sqrt(sigma)`` shared by q, eps_v, u and e instead of four sds inferred from the data
(the synthetic truth: 0.02 for q, eps_v and u; 0.002 / max e ~ 0.006 for e).

Model. ``bayesgran.inference.triaxial.make_forward`` (the forward part of the simulator
NUTS differentiates: adaptive Dormand-Prince 5(4), the scene's rtol / atol / max_steps,
fixed mu, a, b) and the ICL in closed form, ``jax.lax.map`` over a batch of parameter
sets (a ``vmap`` runs every set for as many steps as the slowest one: ~90 ms per set
against ~1.5 ms, measured). A set
whose simulation fails (status != 0: step limit, p <= 0, a drained limit point; or a
non-finite output) gets :data:`FAILED` in every entry of its rows, so its likelihood is
0 at every sigma GrainLearning reaches, as bayesgran's ``simulation_failed`` potential
makes its log-likelihood -inf.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[2]
SCENE = REPO / "models" / "rockfill_triaxial.toml"
MATERIAL = "changhe_rockfill"
FAILED = 1.0e3
"""Value of every entry of a failed simulation (the scaled curves peak at 1)."""


def bayesgran_file() -> str:
    """Where ``bayesgran`` is imported from (README.md: a snapshot of a commit)."""
    import bayesgran

    return bayesgran.__file__


def replicate_paths(folder) -> tuple[Path, Path, Path]:
    """Triaxial CSV, isotropic CSV and truth CSV of a replicate folder: the one file each
    of ``*triaxial*.csv`` (not ``*truth*``), ``*isotropic*.csv`` and ``*truth*.csv``
    (``data/`` has two materials: there the rockfill ones)."""
    folder = Path(folder)

    def one(pattern: str, exclude: str = "") -> Path:
        found = sorted(f for f in folder.glob(pattern) if not (exclude and exclude in f.name))
        if len(found) > 1:
            found = [f for f in found if MATERIAL in f.name or "truth" in pattern]
        if len(found) != 1:
            raise SystemExit(f"{folder}: expected one {pattern} file, found "
                             f"{[f.name for f in found]}")
        return found[0]

    return one("*triaxial*.csv", "truth"), one("*isotropic*.csv"), one("*truth*.csv")


def fingerprint(q, second, mask, iso_e, iso_mask) -> str:
    """SHA-256 (first 16 hex digits) of a programme's observed values, rounded to 1e-6.

    Pairs a GrainLearning run with a bayesgran result on the same data: the arguments
    are the ``Programme`` arrays, also stored in a posterior.nc's ``constant_data``.
    """
    mask, iso_mask = np.asarray(mask, bool), np.asarray(iso_mask, bool)
    parts = [np.asarray(q)[mask], np.asarray(second)[mask], np.asarray(iso_e)[iso_mask]]
    digest = hashlib.sha256(b"".join(np.round(p, 6).astype(np.float64).tobytes()
                                     for p in parts))
    return digest.hexdigest()[:16]


@dataclass(frozen=True, eq=False)
class Replicate:
    """One data set: the packed programme, the scene's spec, the truth of the free
    parameters, the GrainLearning observation rows and their scales."""

    name: str
    paths: tuple[Path, Path, Path]
    prog: object
    spec: object
    truth: dict[str, float]
    obs: np.ndarray
    obs_mask: np.ndarray
    obs_names: list[str]
    scales: np.ndarray

    def scaled(self, rows: np.ndarray, failed: np.ndarray) -> np.ndarray:
        """Model rows of :func:`make_forward` scaled like ``obs``; :data:`FAILED` where
        the simulation failed."""
        out = np.where(self.obs_mask, rows / self.scales[:, None], 0.0)
        return np.where(failed[:, None, None], FAILED, out)

    def fingerprint(self) -> str:
        p = self.prog
        return fingerprint(p.q, p.second, p.mask, p.iso_e, p.iso_mask)


def load_replicate(name: str, triaxial, isotropic, truth_csv, scene=SCENE) -> Replicate:
    """Read a replicate's data and truth; free / fixed parameters and tolerances from
    the rockfill scene (its own data paths are not used)."""
    from bayesgran.io.triaxial import read_isotropic_csv, read_triaxial_csv
    from bayesgran.inference.triaxial import programme
    from bayesgran.io.truth import read_truth
    from bayesgran.kinds.triaxial import triaxial_spec
    from bayesgran.scene import load_scene

    spec = triaxial_spec(load_scene(scene))
    prog = programme(read_triaxial_csv(triaxial), read_isotropic_csv(isotropic))
    truth = read_truth(truth_csv, MATERIAL)
    obs, mask, names = _rows(prog)
    scales = np.array([row[m][np.argmax(np.abs(row[m]))] for row, m in zip(obs, mask)])
    return Replicate(name, (Path(triaxial), Path(isotropic), Path(truth_csv)), prog, spec,
                     {n: truth[n] for n in spec.free_in_order},
                     np.where(mask, obs / scales[:, None], 0.0), mask, names, scales)


def _rows(prog) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """Unscaled observation rows (q of every test, then eps_v / u, then e), their masks
    and names."""
    width = max(prog.mask.shape[1], prog.iso_mask.shape[1] if prog.iso_names else 0)
    rows, masks, names = [], [], []
    second = ["eps_v" if d else "u" for d in prog.drained]
    for values, labels in ((prog.q, ["q"] * len(prog.names)), (prog.second, second)):
        for i, test in enumerate(prog.names):
            rows.append(_pad(values[i], width))
            masks.append(_pad(prog.mask[i], width).astype(bool))
            names.append(f"{labels[i]} {test}")
    for i, test in enumerate(prog.iso_names):
        rows.append(_pad(prog.iso_e[i], width))
        masks.append(_pad(prog.iso_mask[i], width).astype(bool))
        names.append(f"e {test}")
    return np.array(rows), np.array(masks), names


def _pad(row: np.ndarray, width: int) -> np.ndarray:
    out = np.zeros(width)
    out[:row.size] = row
    return out


def prior_bounds(spec, mass: float = 0.99) -> tuple[np.ndarray, np.ndarray]:
    """Central ``mass`` interval of each free parameter's prior (the scene's priors over
    ``CONSTITUTIVE_PRIORS``), in ``spec.free_in_order``."""
    from scipy import stats

    from bayesgran.inference.priors import CONSTITUTIVE_PRIORS

    tail = (1.0 - mass) / 2.0
    lo, hi = [], []
    for name in spec.free_in_order:
        p = dict(spec.priors.get(name, CONSTITUTIVE_PRIORS[name]))
        if p["dist"] == "LogNormal":
            dist = stats.lognorm(s=p["sigma"], scale=np.exp(p["mu"]))
        elif p["dist"] == "TruncatedNormal":
            dist = stats.truncnorm((p["lower"] - p["mu"]) / p["sigma"],
                                   (p["upper"] - p["mu"]) / p["sigma"], p["mu"], p["sigma"])
        else:
            raise ValueError(f"no bounds for a {p['dist']} prior ({name})")
        lo.append(float(dist.ppf(tail)))
        hi.append(float(dist.ppf(1.0 - tail)))
    return np.array(lo), np.array(hi)


def make_forward(rep: Replicate, batch: int):
    """``X (n, n_free) -> (rows (n, rows, steps), failed (n,))``: the model's curves in the
    layout of ``rep.obs``, unscaled (:meth:`Replicate.scaled` scales them), for every
    replicate of the same test programme; compiled once for batches of ``batch`` sets
    (shorter batches are padded). The triaxial curves are
    ``bayesgran.inference.triaxial.make_forward`` (q in kPa, eps_v or u in kPa), the
    isotropic void ratios the ICL in closed form."""
    import jax
    import jax.numpy as jnp

    from bayesgran.constitutive import model as cm
    from bayesgran.inference.triaxial import make_forward as triaxial_forward

    prog, spec = rep.prog, rep.spec
    curves = triaxial_forward(prog, spec)
    base = jnp.asarray([spec.fixed.get(n, 0.0) for n in cm.PARAM_NAMES], dtype=jnp.float64)
    idx = np.array([cm.PARAM_NAMES.index(n) for n in spec.free_in_order])
    iso_p, _, iso_e_init = prog.iso_points()
    n_tests, n_points = prog.mask.shape
    width = rep.obs.shape[1]
    iso_cols = np.nonzero(prog.iso_mask.ravel())[0] if prog.iso_names else np.zeros(0, int)

    def one(x):
        y, status = curves(x)
        rows = jnp.zeros((2 * n_tests, width)).at[:, :n_points].set(
            y.reshape(2 * n_tests, n_points))
        if prog.iso_names:
            th = cm.Params(*base.at[idx].set(x))
            e = cm.icl_void_ratio(iso_p, cm.icl_pressure(iso_e_init, th.N, th.lam, jnp),
                                  th.N, th.lam, jnp)
            iso = jnp.zeros(prog.iso_mask.size).at[iso_cols].set(e)
            iso = iso.reshape(prog.iso_mask.shape)
            rows = jnp.concatenate([rows, jnp.zeros((len(prog.iso_names), width))
                                    .at[:, :prog.iso_mask.shape[1]].set(iso)])
        return rows, jnp.any(status != 0) | ~jnp.all(jnp.isfinite(rows))

    run = jax.jit(lambda xs: jax.lax.map(one, xs))

    def forward(X):
        X = np.asarray(X, dtype=float)
        n = X.shape[0]
        if n > batch:
            raise ValueError(f"batch of {n} sets, compiled for {batch}")
        padded = np.concatenate([X, np.repeat(X[-1:], batch - n, axis=0)])
        sim, failed = run(padded)
        return np.asarray(sim)[:n], np.asarray(failed)[:n]

    return forward
