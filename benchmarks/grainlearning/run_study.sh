#!/usr/bin/env bash
# GrainLearning ("main" variant) on every finished replicate of the recovery study, as the
# study writes them (run from anywhere, while or after `bayesgran recover
# models/recover_rockfill_triaxial.toml --replicates 20` runs):
#
#   bash benchmarks/grainlearning/run_study.sh [POLL_SECONDS] [MAX_MINUTES] [STUDY_DIR]
#
# Every POLL_SECONDS (default 300) for at most MAX_MINUTES (default 70), or until every
# replicate of the study's manifest is written (failed ones are skipped): from_study.py exports the new replicate
# files (reports/bench/grainlearning/study_data/rep_NNNNN/), then run_gl.py runs on the
# exported replicates that have no result yet (reports/bench/grainlearning/study/main/
# rep_NNNNN.json), on one core (CORE, default 0) and on a git-archive snapshot of HEAD's
# bayesgran/ taken once at the start (as run_all.sh). compare.py afterwards.
set -euo pipefail
POLL="${1:-300}"
MAX_MINUTES="${2:-70}"
REPO="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
STUDY="${3:-$REPO/reports/recover_recover_rockfill_triaxial}"
cd "$REPO"
SRC="reports/bench/grainlearning/src-$(git rev-parse --short HEAD:bayesgran)"
if [ ! -d "$SRC/bayesgran" ]; then
    mkdir -p "$SRC"
    git archive HEAD bayesgran | tar -x -C "$SRC"
fi
export XLA_FLAGS="--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1"
export OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 MKL_NUM_THREADS=1
CORE="${CORE:-0}"
DATA="reports/bench/grainlearning/study_data"
OUT="reports/bench/grainlearning/study/main"
TOTAL="$(/work/venv/bin/python -c "import json, sys; print(json.load(open(sys.argv[1]))
['study']['n_replicates'])" "$STUDY/manifest.json")"
count() { compgen -G "$1" | wc -l || true; }
DEADLINE=$((SECONDS + 60 * MAX_MINUTES))
while :; do
    FILES="$(count "$STUDY/replicates/rep_*.nc")"
    echo "== $(date -u +%H:%M:%S) $FILES/$TOTAL replicate files"
    taskset -c "$CORE" /work/venv/bin/python benchmarks/grainlearning/from_study.py "$STUDY"
    NEW=()
    for d in "$DATA"/rep_*; do
        [ -f "$d/source.json" ] && [ ! -f "$OUT/$(basename "$d").json" ] && NEW+=("$d")
    done
    if [ ${#NEW[@]} -gt 0 ]; then
        PYTHONPATH="$REPO/$SRC" taskset -c "$CORE" /work/venv-gl/bin/python \
            benchmarks/grainlearning/run_gl.py --variant main --out "$OUT" "${NEW[@]}"
    fi
    if [ "$FILES" -ge "$TOTAL" ] || [ "$SECONDS" -ge "$DEADLINE" ]; then break; fi
    sleep "$POLL"
done
echo "== $(date -u +%H:%M:%S) GrainLearning results: $(count "$OUT/rep_*.json") of $TOTAL replicates"
