#!/usr/bin/env bash
# GrainLearning (variant main) on every finished replicate of the recovery study, as the
# study writes them (run from anywhere, while or after `bayesgran recover
# models/recover_rockfill_triaxial.toml --replicates 20` runs):
#
#   bash benchmarks/grainlearning/run_study.sh [POLL_SECONDS] [MAX_MINUTES] [STUDY_DIR]
#
# Every POLL_SECONDS (default 300) for at most MAX_MINUTES (default 70), or until every
# replicate of the study's manifest is written (failed ones are skipped): from_study.py
# exports the new replicate files (reports/bench/grainlearning/study_data/rep_NNNNN/),
# then run_gl.py runs on the exported replicates without a result yet, twice: with the
# box of section 2 (reports/bench/grainlearning/study/main/rep_NNNNN.json) and with the
# box from the study's priors (--box-scene models/recover_rockfill_triaxial.toml,
# study/main_studybox/), on one core (CORE, default 0) and on a git-archive snapshot of
# HEAD's bayesgran/ taken once at the start (as run_all.sh; SRC=reports/bench/grainlearning/
# src-<tree> reuses an earlier one). compare.py afterwards.
set -euo pipefail
POLL="${1:-300}"
MAX_MINUTES="${2:-70}"
REPO="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
STUDY="${3:-$REPO/reports/recover_recover_rockfill_triaxial}"
cd "$REPO"
source benchmarks/grainlearning/snapshot.sh
CORE="${CORE:-0}"
DATA="reports/bench/grainlearning/study_data"
OUT="reports/bench/grainlearning/study"
TOTAL="$(/work/venv/bin/python -c "import json, sys; print(json.load(open(sys.argv[1]))
['study']['n_replicates'])" "$STUDY/manifest.json")"
count() { compgen -G "$1" | wc -l || true; }
# run_gl.py VARIANT_DIR [ARGS...] on the exported replicates without a result in VARIANT_DIR
run_new() {
    local dir="$OUT/$1" new=() d
    shift
    for d in "$DATA"/rep_*; do
        [ -f "$d/source.json" ] && [ ! -f "$dir/$(basename "$d").json" ] && new+=("$d")
    done
    if [ ${#new[@]} -gt 0 ]; then
        PYTHONPATH="$REPO/$SRC" taskset -c "$CORE" /work/venv-gl/bin/python \
            benchmarks/grainlearning/run_gl.py --variant main --out "$dir" "$@" "${new[@]}"
    fi
}
DEADLINE=$((SECONDS + 60 * MAX_MINUTES))
while :; do
    FILES="$(count "$STUDY/replicates/rep_*.nc")"
    echo "== $(date -u +%H:%M:%S) $FILES/$TOTAL replicate files"
    taskset -c "$CORE" /work/venv/bin/python benchmarks/grainlearning/from_study.py "$STUDY"
    run_new main
    run_new main_studybox --box-scene models/recover_rockfill_triaxial.toml
    if [ "$FILES" -ge "$TOTAL" ] || [ "$SECONDS" -ge "$DEADLINE" ]; then break; fi
    sleep "$POLL"
done
echo "== $(date -u +%H:%M:%S) GrainLearning main: $(count "$OUT/main/rep_*.json") of $TOTAL"
