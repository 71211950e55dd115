"""Small scene texts shared by the scene tests, on the shipped data files (absolute
paths), and the helper that writes one into a test's folder."""

from __future__ import annotations

from pathlib import Path

DATA = Path(__file__).resolve().parents[1] / "data"

WEIBULL = f"""
[scene]
kind = "weibull"
[data]
path = "{DATA}/crushing_silica_sand_synthetic.csv"
[strength]
d0_mm = 1.5
"""
MARKOV = f"""
[scene]
kind = "markov"
[data]
path = "{DATA}/markov_silica_sand_synthetic.csv"
[markov]
d_min_mm = 1.4
d_max_mm = 1.7
d0_mm = 1.5
e0 = 0.67
"""
MATRIX = f"""
[scene]
kind = "breakage_matrix"
[data]
path = "{DATA}/breakage_matrix_ch4.csv"
mixtures = "{DATA}/mixtures_ch4.csv"
"""
_FIXED = ("mu = 0.1, lam = 0.2, N = 2.05, e_cs_ref = 0.59, a = 1.0, b = 1055.0, m = 0.3, "
          "d0 = 1.5, n = 1.0")
TRIAXIAL = f"""
[scene]
kind = "triaxial"
[data]
path = "{DATA}/changhe_rockfill_triaxial.csv"
isotropic = "{DATA}/changhe_rockfill_isotropic.csv"
[triaxial]
free = ["G0", "M", "H0"]
fixed = {{ {_FIXED} }}
residuals = "iid"
"""
"""Three free parameters of the Changhe rockfill programme; ends inside ``[triaxial]``."""
TRUTH = f"""truth_path = "{DATA}/triaxial_truth.csv"
truth_material = "changhe_rockfill"
"""
"""The table 8.1 truth, for appending to :data:`TRIAXIAL`."""


def write_scene(tmp_path: Path, text: str) -> Path:
    """``text`` written as ``tmp_path/scene.toml``; its path."""
    path = tmp_path / "scene.toml"
    path.write_text(text, encoding="utf-8")
    return path
