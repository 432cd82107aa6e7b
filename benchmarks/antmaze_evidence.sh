#!/usr/bin/env bash
# The GPU evidence of the antmaze issue: env step and full training step throughput (run alone),
# then a short training run of ours with ten seeds, in the background beside whatever the caller
# runs next (wait for it).
#   bash benchmarks/antmaze_evidence.sh OUT_DIR TRAIN_TIME_LIMIT_S
set -uo pipefail
out=${1:?out dir}; limit=${2:?time limit in seconds}
export PYTHONUNBUFFERED=1
mkdir -p "$out"
python benchmarks/env_step.py --env antmaze_4way --batch 1,10,1000 --steps 200 > "$out/env_step.txt" 2>&1
python benchmarks/throughput.py --env antmaze_4way --seeds 10 --chunk 200 --repeats 3 \
  --capacity 1000000 > "$out/throughput.txt" 2>&1
tail -n 6 "$out/env_step.txt" "$out/throughput.txt"
XLA_PYTHON_CLIENT_PREALLOCATE=false timeout -s INT "$limit" python -m arl_jax.train --env antmaze_4way \
  --method ours --seeds 10 --steps 1000000 --set eval_every=10000 --set checkpoint.buffers=false \
  --set checkpoint.every=100000000 --out "$out/antmaze_4way_ours" --no-progress \
  > "$out/antmaze_4way_ours.log" 2>&1 &
