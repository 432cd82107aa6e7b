#!/usr/bin/env bash
# Every GPU figure of this session's issues in one command on one GPU (device time is scarce):
# throughput benchmarks first, each alone (the rows each issue needs before the big ones), then all training runs at once for TRAIN_S seconds.
#   bash benchmarks/gpu_evidence.sh OUT_DIR TRAIN_S [all|bench|train]
set -uo pipefail
out=${1:?out dir}; train_s=${2:?seconds of training}; part=${3:-all}
export PYTHONUNBUFFERED=1
mkdir -p "$out"
if [ "$part" != train ]; then
{
  # Buffers of 100k transitions per seed and role so that 1,000 seeds fit on one 80 GB card.
  python benchmarks/throughput.py --env maze2d_1way --seeds 1,10,100 --chunk 500 --repeats 3 --capacity 100000 \
    --python-loop 100 --floor
  python benchmarks/breakdown.py --env maze2d_1way --seeds 10 --chunk 200
  python benchmarks/breakdown.py --env maze2d_1way --seeds 100 --chunk 100
  python benchmarks/env_step.py --env antmaze_4way --batch 10,1000 --steps 200
  python benchmarks/throughput.py --env antmaze_4way --seeds 10 --chunk 200 --repeats 3 --capacity 100000
  python benchmarks/env_step.py --env dclaw_pose --batch 10 --steps 100
  python benchmarks/env_step.py --env dclaw_turn --batch 10 --steps 50
  python benchmarks/throughput.py --env dclaw_pose --seeds 10 --chunk 200 --repeats 3 --capacity 100000
  python benchmarks/throughput.py --env dclaw_turn --seeds 10 --chunk 100 --repeats 3 --capacity 100000
  python benchmarks/throughput.py --env maze2d_1way --seeds 1000 --chunk 200 --repeats 2 --capacity 100000
  python benchmarks/throughput.py --env maze2d_1way --seeds 10 --chunk 500 --repeats 3 --capacity 100000 \
    --set stack_roles=false
} > "$out/benchmarks.txt" 2>&1
grep -v '^{' "$out/benchmarks.txt"
python benchmarks/scaling.py "$out/benchmarks.txt" --out "$out/scaling.png"
fi
[ "$part" = bench ] && exit 0
export XLA_PYTHON_CLIENT_PREALLOCATE=false
source "$(dirname "$0")/start_mps.sh"
sets=(--set checkpoint.buffers=false --set checkpoint.every=100000000)
# The ant's evaluation episodes are 2,000 steps: 20 per seed, not 100, so a short run evaluates.
for spec in "antmaze_4way 10000 20" "dclaw_pose 4000 100"; do
  read -r env every episodes <<< "$spec"
  timeout -s INT "$train_s" python -m arl_jax.train --env "$env" --method ours --seeds 10 --steps 1000000 \
    --set eval_every="$every" --set eval_episodes="$episodes" "${sets[@]}" \
    --out "$out/${env}_ours" --no-progress > "$out/${env}_ours.log" 2>&1 &
done
bash benchmarks/maze2d_evidence.sh "$out" "$train_s"
wait
