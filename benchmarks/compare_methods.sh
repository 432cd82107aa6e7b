#!/usr/bin/env bash
# Train every method on one env in one compiled program (--sweep method=...: --seeds seeds each,
# each seed exactly as in a program of its own), then make the paper's curves and Table II layout.
#   bash benchmarks/compare_methods.sh ENV STEPS OUT_DIR [TIME_LIMIT_S] [EXTRA_TRAIN_ARGS...]
# A run still going at TIME_LIMIT_S is stopped (SIGINT: it saves a checkpoint and logs the step it
# stopped at; continue it with python -m arl_jax.train --resume OUT_DIR/run).
set -uo pipefail
env=${1:?env}; steps=${2:?steps}; out=${3:?out dir}; limit=${4:-0}; shift $(( $# < 4 ? $# : 4 ))
mkdir -p "$out"
cmd=(python -m arl_jax.train --env "$env" --steps "$steps" --sweep method=ours,r3l,lnt,reset_rl,oracle_rl
     --out "$out/run" --no-progress "$@")
if [ "$limit" -gt 0 ]; then cmd=(timeout -s INT "$limit" "${cmd[@]}"); fi
"${cmd[@]}" > "$out/run.log" 2>&1
python -m arl_jax.plot "$out/run" --out "$out/plots"
