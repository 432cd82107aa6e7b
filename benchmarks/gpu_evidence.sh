#!/usr/bin/env bash
# Every GPU figure of the open issues on one GPU (device time is scarce): throughput benchmarks
# first, each alone and under its own time limit (bench1 at most 570 s, bench2 at most 280 s),
# then all training runs at once for TRAIN_S seconds; or (learn) one run of ours on maze2d_2way
# alone on the card for TRAIN_S seconds, long enough to learn at the paper's settings.
#   bash benchmarks/gpu_evidence.sh OUT_DIR TRAIN_S [all|bench|bench1|bench2|train|learn]
set -uo pipefail
out=${1:?out dir}; train_s=${2:?seconds of training}; part=${3:-all}
export PYTHONUNBUFFERED=1
export PYTHONPATH="${PYTHONPATH:+$PYTHONPATH:}$PWD"  # benchmarks/*.py import arl_jax from the repository
mkdir -p "$out"
case $part in all|bench|bench1|bench2|train|learn) ;; *) echo "unknown part: $part" >&2; exit 2;; esac
sets=(--set checkpoint.buffers=false --set checkpoint.every=100000000)
if [ "$part" = learn ]; then
  # Alone on one card a 10-seed maze2d run does about 8,700 seed-steps/s (benchmarks/RESULTS.md):
  # 550 s reach roughly 400,000 steps per seed. SIGINT at the end: it saves, evaluates, logs.
  timeout -s INT "$train_s" python -m arl_jax.train --env maze2d_2way --method ours --seeds 10 \
    --steps 1000000 --set eval_every=20000 "${sets[@]}" --out "$out/maze2d_2way_ours" --no-progress \
    > "$out/maze2d_2way_ours.log" 2>&1
  exit 0
fi
if [ "$part" != train ]; then
# Each row has its own time limit, so one that hangs or runs long costs only its own; the rows
# come in the order of what is still unmeasured (benchmarks/RESULTS.md), and every line they print
# lands in benchmarks_PART.txt as it is made, so a call cut short keeps what it had.
row() { local limit=$1; shift; timeout "$limit" "$@" || echo "row stopped (rc $?): $*" >&2; }
tp=benchmarks/throughput.py
{
if [ "$part" != bench2 ]; then
  row 180 python $tp --env maze2d_1way --seeds 100 --chunk 200 --repeats 3 --capacity 100000 --python-loop 10 --floor
  row 100 python benchmarks/breakdown.py --env maze2d_1way --seeds 10 --chunk 200
  row 100 python benchmarks/breakdown.py --env maze2d_1way --seeds 100 --chunk 100
  # 1,000 seeds: buffers of 50k per seed and role keep the program inside one 80 GB card.
  row 90 python $tp --env maze2d_1way --seeds 1000 --chunk 50 --repeats 2 --capacity 50000
  row 100 python $tp --env dclaw_turn --seeds 10 --chunk 10 --repeats 2 --capacity 100000
fi
if [ "$part" != bench1 ]; then
  row 60 python $tp --env maze2d_1way --seeds 10 --chunk 200 --repeats 3 --capacity 100000 --set stack_roles=false
  # XLA's CUDA graphs (command buffers) around the scan's loop body: fewer kernel launches.
  row 60 env XLA_FLAGS=--xla_gpu_enable_command_buffer=FUSION,CUBLAS,CUBLASLT,CUSTOM_CALL,CUDNN,CONDITIONAL,WHILE \
    python $tp --env maze2d_1way --seeds 10 --chunk 200 --repeats 3 --capacity 100000
  # The bfloat16 opt-in (its learning effect: benchmarks/RESULTS.md, CPU preset).
  row 60 python $tp --env maze2d_1way --seeds 10,100 --chunk 200 --repeats 3 --capacity 100000 \
    --set compute_dtype=bfloat16
  row 60 python $tp --env maze2d_1way --seeds 1,10 --chunk 500 --repeats 3 --capacity 100000 --python-loop 100
  row 40 python benchmarks/env_step.py --env antmaze_4way --batch 1000 --steps 100 --repeats 3
fi
} > "$out/benchmarks_$part.txt" 2>&1
grep -v '^{' "$out/benchmarks_$part.txt"
python benchmarks/scaling.py "$out/benchmarks_$part.txt" benchmarks/results/*.jsonl --out "$out/scaling.png"
fi
[ "$part" != all ] && [ "$part" != train ] && exit 0
export XLA_PYTHON_CLIENT_PREALLOCATE=false
source "$(dirname "$0")/start_mps.sh"
# The ant's evaluation episodes are 2,000 steps: 10 per seed, not 100, so a short run evaluates
# often (and a stop evaluates the step it stopped at).
for spec in "antmaze_4way 2000 10" "dclaw_pose 2000 100"; do
  read -r env every episodes <<< "$spec"
  timeout -s INT "$train_s" python -m arl_jax.train --env "$env" --method ours --seeds 10 --steps 1000000 \
    --set eval_every="$every" --set eval_episodes="$episodes" "${sets[@]}" \
    --out "$out/${env}_ours" --no-progress > "$out/${env}_ours.log" 2>&1 &
done
bash benchmarks/maze2d_evidence.sh "$out" "$train_s"
wait
