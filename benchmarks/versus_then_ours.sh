#!/usr/bin/env bash
# One GPU call that answers two questions at once: how much faster this commit's 10-seed maze2d
# step is than an earlier commit's on the same card (table2_gpu.sh --versus: about a minute), and
# whether ours bootstraps on ENV (default maze2d_1way) at the paper's settings (10 seeds, the rest
# of the call; session 6's run on maze2d_1way had 2 of 10 seeds reach the goal by 300k steps).
# Later calls on the same warm machine resume the run. Leaves $OUT/versus.txt (first call) and
# $OUT/ours/ (the run's log, metrics gzipped, config).
#   bash benchmarks/versus_then_ours.sh BUDGET_S DIR [ENV]   (DIR: the earlier commit's checkout, carried)
# DIR made here with: mkdir .baseline && git archive COMMIT arl_jax envs benchmarks configs \
#   pyproject.toml | tar x -C .baseline && echo COMMIT > .baseline/.commit   (.baseline is ignored)
set -uo pipefail
budget=${1:?seconds this call may take}; versus=${2:?checkout to time against}; env=${3:-maze2d_1way}
export PYTHONPATH=/tmp/site:$PWD JAX_COMPILATION_CACHE_DIR=/tmp/jax_cache PYTHONUNBUFFERED=1
run=/tmp/arl_runs/${env}_ours
if [ ! -d "$run" ]; then
  bash benchmarks/table2_gpu.sh 0 --versus "$versus" | tail -n 12
fi
bash benchmarks/paper_run.sh "$run" $((budget - SECONDS)) "$OUT/ours" --env "$env" --method ours \
  --seeds 10 --steps 1000000 --set eval_every=25000 --set checkpoint.every=100000000
