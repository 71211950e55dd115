#!/usr/bin/env bash
# Recreate /work/venv-gl: GrainLearning (PyPI) with bayesgran installed in the same venv.
#
#   bash benchmarks/grainlearning/setup.sh [VENV]      (run from anywhere; default /work/venv-gl)
#
# GrainLearning 2.0.5 pins numpy < 2.0; bayesgran allows numpy >= 1.26 and jax >= 0.4.30,
# so pip resolves both into one venv (jax 0.7.1, pymc 5.25.1, pytensor 2.31.7 with
# numpy 1.26.4 when this was written) and run_gl.py calls bayesgran's model in-process.
# The dev venv /work/venv has jax 0.10.2 (numpy 2.x); see README.md for the check that
# both give the same curves. Prints the installed versions at the end.
set -euo pipefail
VENV="${1:-/work/venv-gl}"
REPO="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
PYTHON="${PYTHON:-python3.11}"
command -v "$PYTHON" >/dev/null || PYTHON=python3

"$PYTHON" -m venv "$VENV"
"$VENV/bin/pip" install --quiet --upgrade pip
"$VENV/bin/pip" install --quiet "grainlearning==2.0.5"
"$VENV/bin/pip" install --quiet -e "$REPO[constitutive]" "numpy<2"
"$VENV/bin/pip" check
"$VENV/bin/python" - <<'EOF'
import importlib.metadata as md
for name in ("grainlearning", "numpy", "scipy", "scikit-learn", "jax", "jaxlib", "pymc",
             "pytensor", "bayesgran"):
    print(f"{name} {md.version(name)}")
EOF
