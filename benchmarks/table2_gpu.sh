#!/usr/bin/env bash
# Table II on one GPU (issue 18): the five methods x 10 seeds on maze2d_4way at the paper's settings
# in one program, over several commands on one warm machine. The first call installs the wheels
# carried in .wheels/ and starts the run; each later call resumes it. With --throughput, the call
# first times the methods together against apart (benchmarks/throughput.py --methods; seven
# compiles, about five minutes), then trains with what is left. Every call ends inside BUDGET_S
# seconds and leaves the run's log, metrics (gzipped) and config in $OUT/run, the curriculum
# figure in $OUT (the first call also the optimized HLO of the largest programs, train_hlo.tgz),
# and with --throughput the rows in $OUT/methods_throughput.txt and their optimized
# HLO in $OUT/hlo.tar (few files: a call returns at most eight).
# With --versus DIR (a checkout of an earlier commit, carried), the call first times the 10- and
# 100-seed maze2d step of DIR's code and of this one on the same card (time_versus.sh, about 80 s
# for both), rows in $OUT/versus.txt: a change's speed measured before and after.
#   bash benchmarks/table2_gpu.sh BUDGET_S [--throughput] [--versus DIR]   (under the call's limit: see paper_run.sh)
# BUDGET_S about 90 s under the call's limit (510 for 600): the stop saves 50 seeds' buffers (about
# 2.6 GB), evaluates and plots after the budget; on the CPU the stop alone took 19 s.
set -uo pipefail
budget=${1:?seconds this call may take}; shift
throughput=; versus=
while [ $# -gt 0 ]; do
  case $1 in
    --throughput) throughput=1 ;;
    --versus) versus=${2:?--versus needs a directory}; shift ;;
    *) echo "unknown option $1" >&2; exit 2 ;;
  esac
  shift
done
run=/tmp/arl_runs/table2_maze2d_4way
export PYTHONPATH=/tmp/site:$PWD JAX_COMPILATION_CACHE_DIR=/tmp/jax_cache PYTHONUNBUFFERED=1
if [ ! -d /tmp/site/mujoco ]; then
  python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --target /tmp/site .wheels/*.whl
  nvidia-smi --query-gpu=name,memory.total,clocks.max.sm --format=csv,noheader
fi
[ -z "$versus" ] || bash benchmarks/time_versus.sh "$versus" "$OUT/versus.txt"
if [ -n "$throughput" ]; then
  python3 benchmarks/throughput.py --env maze2d_4way --seeds 10 --chunk 100 --repeats 3 \
    --capacity 200000 --methods ours,r3l,lnt,reset_rl,oracle_rl --hlo-dir /tmp/hlo \
    > "$OUT/methods_throughput.txt" 2>&1
  tar cf "$OUT/hlo.tar" -C /tmp/hlo .
  grep -v '^{' "$OUT/methods_throughput.txt" | tail -n 12
fi
# The first call keeps XLA's optimized programs (the training chunk's kernels, for issue 17).
dump_hlo=; [ -d /tmp/xla_dump ] || { dump_hlo=1; export XLA_FLAGS="--xla_dump_to=/tmp/xla_dump --xla_dump_hlo_as_text"; }
left=$((budget - SECONDS))
[ "$left" -gt 90 ] || { echo "no time left to train ($left s)"; exit 0; }
bash benchmarks/paper_run.sh "$run" "$left" "$OUT/run" --env maze2d_4way --seeds 10 \
  --sweep method=ours,r3l,lnt,reset_rl,oracle_rl --steps 500000 \
  --set eval_every=10000 --set checkpoint.every=100000000
# Tables and curves are made again from the metrics wherever they land; the curriculum figure needs
# the checkpoint, so it comes back.
python3 -m arl_jax.plot "$run" --out /tmp/plots > /dev/null && cat /tmp/plots/table2.md
cp /tmp/plots/curriculum_*.png "$OUT/" 2>/dev/null
if [ -n "$dump_hlo" ]; then
  ls -S /tmp/xla_dump/*after_optimizations.txt | head -n 3 | tar czf "$OUT/train_hlo.tgz" -T -
fi
