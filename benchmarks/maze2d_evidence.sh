#!/usr/bin/env bash
# The GPU evidence of the core and baselines issues in one go, all processes sharing one GPU:
#   ours on maze2d_1way (10 seeds)  +  the five methods on maze2d_2way (10 seeds each).
#   bash benchmarks/maze2d_evidence.sh OUT_DIR TIME_LIMIT_S
# Every run is interrupted at TIME_LIMIT_S (a final checkpoint and its logs are written). Uses the
# CUDA MPS daemon when the machine has one, so the six processes' kernels can overlap.
set -uo pipefail
out=${1:?out dir}; limit=${2:?time limit in seconds}
export XLA_PYTHON_CLIENT_PREALLOCATE=false PYTHONUNBUFFERED=1
source "$(dirname "$0")/start_mps.sh"
sets=(--set eval_every=10000 --set checkpoint.buffers=false --set checkpoint.every=100000000)
mkdir -p "$out"
timeout -s INT "$limit" python -m arl_jax.train --env maze2d_1way --method ours --out "$out/maze2d_1way_ours" \
  --no-progress --seeds 10 --steps 1000000 "${sets[@]}" > "$out/maze2d_1way_ours.log" 2>&1 &
bash benchmarks/compare_methods.sh maze2d_2way 1000000 "$out/maze2d_2way" "$limit" --seeds 10 "${sets[@]}"
wait
