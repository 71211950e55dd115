#!/usr/bin/env bash
# The whole GrainLearning comparison, on one core (run from the repository root):
#
#   bash benchmarks/grainlearning/run_all.sh [N_REPLICATES] [VARIANT ...]
#
# 1. a snapshot of bayesgran/ at HEAD (git archive into reports/bench/grainlearning/src-<tree>,
#    <tree> the hash of HEAD's bayesgran/ tree), put first on PYTHONPATH, so uncommitted
#    work in the tree does not enter the run;
# 2. make_replicates.py (N_REPLICATES, default 20: replicate 0 = the shipped data);
# 3. run_gl.py on every replicate, per VARIANT (default: main tutorial_linear tutorial_log
#    samples500);
# 4. compare.py (reads the bayesgran results that exist; see its docstring).
# Needs /work/venv (bayesgran's dev venv) and /work/venv-gl (setup.sh).
set -euo pipefail
N="${1:-20}"
shift || true
if [ $# -eq 0 ]; then set -- main tutorial_linear tutorial_log samples500; fi
REPO="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
cd "$REPO"
source benchmarks/grainlearning/snapshot.sh
export PYTHONPATH="$REPO/$SRC"
CORE="${CORE:-1}"
taskset -c "$CORE" /work/venv/bin/python benchmarks/grainlearning/make_replicates.py --n "$N"
DIRS=()
for k in $(seq 0 $((N - 1))); do DIRS+=("reports/bench/grainlearning/data/rep$(printf %02d "$k")"); done
for v in "$@"; do
    taskset -c "$CORE" /work/venv-gl/bin/python benchmarks/grainlearning/run_gl.py \
        --variant "$v" "${DIRS[@]}"
done
taskset -c "$CORE" /work/venv/bin/python benchmarks/grainlearning/compare.py
