#!/usr/bin/env bash
# Every GPU figure of this session's issues in one command on one GPU (device time is scarce):
# throughput benchmarks first, each alone, then all training runs at once for TRAIN_S seconds.
#   bash benchmarks/gpu_evidence.sh OUT_DIR TRAIN_S [all|bench|train]
set -uo pipefail
out=${1:?out dir}; train_s=${2:?seconds of training}; part=${3:-all}
export PYTHONUNBUFFERED=1
mkdir -p "$out"
if [ "$part" != train ]; then
{
  python benchmarks/throughput.py --env maze2d_1way --seeds 10,100 --chunk 500 --repeats 3 --capacity 1000000 \
    --python-loop 100 --floor
  python benchmarks/throughput.py --env maze2d_1way --seeds 10 --chunk 500 --repeats 3 --capacity 1000000 \
    --set stack_roles=false
  python benchmarks/env_step.py --env antmaze_4way --batch 10,1000 --steps 200
  python benchmarks/throughput.py --env antmaze_4way --seeds 10 --chunk 200 --repeats 3 --capacity 1000000
  python benchmarks/env_step.py --env dclaw_pose --batch 10 --steps 100
  python benchmarks/env_step.py --env dclaw_turn --batch 10 --steps 50
  python benchmarks/throughput.py --env dclaw_pose --seeds 10 --chunk 200 --repeats 3 --capacity 1000000
} > "$out/benchmarks.txt" 2>&1
grep -v '^{' "$out/benchmarks.txt"
fi
[ "$part" = bench ] && exit 0
export XLA_PYTHON_CLIENT_PREALLOCATE=false
source "$(dirname "$0")/start_mps.sh"
sets=(--set checkpoint.buffers=false --set checkpoint.every=100000000)
for env in antmaze_4way dclaw_pose; do
  timeout -s INT "$train_s" python -m arl_jax.train --env "$env" --method ours --seeds 10 --steps 1000000 \
    --set eval_every=$([ "$env" = dclaw_pose ] && echo 4000 || echo 10000) "${sets[@]}" \
    --out "$out/${env}_ours" --no-progress > "$out/${env}_ours.log" 2>&1 &
done
bash benchmarks/maze2d_evidence.sh "$out" "$train_s"
wait
