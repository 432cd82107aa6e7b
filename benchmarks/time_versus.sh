#!/usr/bin/env bash
# A change's speed before and after on one card: the 10- and 100-seed maze2d_1way training step of DIR's
# code (a checkout of an earlier commit) and of this one, timed back to back by
# benchmarks/throughput.py (about 80 s for both), then this code once more with each KEY=VALUE
# given (a speed option's row, e.g. scan_unroll=4). Rows in OUT_FILE; the summary lines printed.
#   bash benchmarks/time_versus.sh DIR OUT_FILE [KEY=VALUE ...]
# DIR made with: mkdir .baseline && git archive COMMIT arl_jax envs benchmarks configs \
#   pyproject.toml | tar x -C .baseline && echo COMMIT > .baseline/.commit   (.baseline is ignored)
set -uo pipefail
versus=${1:?checkout to time against}; out=${2:?file for the rows}; shift 2
step() {  # TREE [--set KEY=VALUE]
  local tree=$1; shift
  echo "== $tree ($(cat "$tree/.commit" 2>/dev/null || git -C "$tree" rev-parse --short HEAD 2>/dev/null)) $*"
  (cd "$tree" && PYTHONPATH=/tmp/site:$tree python3 benchmarks/throughput.py --env maze2d_1way --seeds 10,100 \
    --chunk 100 --repeats 3 --capacity 100000 "$@")
}
{
  step "$(cd "$versus" && pwd)"
  step "$PWD"
  for option in "$@"; do step "$PWD" --set "$option"; done
} > "$out" 2>&1
grep -v '^{' "$out" | grep -v -i warp
