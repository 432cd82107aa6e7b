#!/usr/bin/env bash
# Train every method on one env, all at once on one GPU (each a separate process: at 10 seeds one
# program leaves the GPU mostly idle), then make the paper's curves and table from the runs.
#   bash benchmarks/compare_methods.sh ENV STEPS OUT_DIR [TIME_LIMIT_S] [EXTRA_TRAIN_ARGS...]
# A run still going at TIME_LIMIT_S is interrupted (its metrics up to the last eval are kept) and
# the table is cut at the last step every method reached.
set -uo pipefail
env=${1:?env}; steps=${2:?steps}; out=${3:?out dir}; limit=${4:-0}; shift $(( $# < 4 ? $# : 4 ))
export XLA_PYTHON_CLIENT_PREALLOCATE=false  # several processes share the GPU
mkdir -p "$out"
pids=()
for method in ours r3l lnt reset_rl oracle_rl; do
  cmd=(python -m arl_jax.train --env "$env" --method "$method" --steps "$steps" --out "$out/$method" --no-progress "$@")
  if [ "$limit" -gt 0 ]; then cmd=(timeout -s INT "$limit" "${cmd[@]}"); fi
  "${cmd[@]}" > "$out/$method.log" 2>&1 &
  pids+=($!)
done
for pid in "${pids[@]}"; do wait "$pid"; done
common=$(python - "$out" <<'PY'
import json, sys, pathlib
last = []
for m in ("ours", "r3l", "lnt", "reset_rl", "oracle_rl"):
    p = pathlib.Path(sys.argv[1], m, "metrics.jsonl")
    if p.is_file() and p.stat().st_size:
        last.append(max(json.loads(line)["step"] for line in p.read_text().splitlines()))
print(min(last) if last else 0)
PY
)
python -m arl_jax.plot "$out"/ours "$out"/r3l "$out"/lnt "$out"/reset_rl "$out"/oracle_rl --out "$out/plots" --max-step "$common"
