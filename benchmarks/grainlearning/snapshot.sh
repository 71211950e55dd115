# Sourced by run_all.sh and run_study.sh (from the repository root): SRC, the snapshot of
# HEAD's bayesgran/ (git archive into reports/bench/grainlearning/src-<tree>, <tree> the
# hash of HEAD's bayesgran/ tree; a SRC set beforehand names an earlier one), made once,
# so uncommitted work in the tree does not enter a run; one thread for XLA and BLAS.
SRC="${SRC:-reports/bench/grainlearning/src-$(git rev-parse --short HEAD:bayesgran)}"
if [ ! -d "$SRC/bayesgran" ]; then
    mkdir -p "$SRC"
    git archive HEAD bayesgran | tar -x -C "$SRC"
fi
export XLA_FLAGS="--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1"
export OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 MKL_NUM_THREADS=1
