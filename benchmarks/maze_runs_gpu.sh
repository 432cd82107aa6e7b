#!/usr/bin/env bash
# The paper-settings runs the Table II-sized mazes need, side by side on one GPU under CUDA MPS,
# over several calls on one warm machine (each later call resumes them all):
#   ours on maze2d_1way, 10 seeds (issue 30, part 7; the paper's discriminator data),
#   the same with C trained on its newest 250,000 labelled transitions (disc.window; issue 33), and
#   the five methods x 10 seeds on maze2d_4way in one program (issue 34, Table II).
# Each call ends inside BUDGET_S seconds (about 90 s under the call's limit: the stops save the
# buffers, evaluate and copy) and leaves in $OUT: ours_1way/, window_1way/ and table2_4way/ (each
# run's log and metrics gzipped, copied every 30 s by paper_run.sh), table2.md of ours_1way and table2_4way, and
# grids.tgz (each run's config.json and curriculum_grid, so the figures can be drawn where they
# land): eight files, what a call may return. With --versus DIR (an earlier commit's checkout,
# carried), the first call times DIR's 10- and 100-seed step against this one's, and this one's
# with scan_unroll=4 (time_versus.sh, about 2 minutes; its rows go into grids.tgz as versus.txt),
# then trains in what is left.
#   bash benchmarks/maze_runs_gpu.sh BUDGET_S [--versus DIR]      (carry .wheels and DIR)
# Steps: 1M for ours, 500k for the five methods (their 50 seeds' buffers, saved at every stop, stay
# about 2.8 GB).
set -uo pipefail
budget=${1:?seconds this call may take}; versus=
[ "${2:-}" != --versus ] || versus=${3:?--versus needs a directory}
export PYTHONPATH=/tmp/site:$PWD JAX_COMPILATION_CACHE_DIR=/tmp/jax_cache PYTHONUNBUFFERED=1
export XLA_PYTHON_CLIENT_PREALLOCATE=false
if [ ! -d /tmp/site/mujoco ]; then
  python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --target /tmp/site .wheels/*.whl
  nvidia-smi --query-gpu=name,memory.total,clocks.max.sm --format=csv,noheader
fi
[ -z "$versus" ] || [ -d /tmp/arl_runs ] || bash benchmarks/time_versus.sh "$versus" /tmp/versus.txt scan_unroll=4
source "$(dirname "$0")/start_mps.sh"
runs=/tmp/arl_runs
left=$((budget - SECONDS))
[ "$left" -gt 120 ] || { echo "no time left to train ($left s)"; exit 0; }
bash benchmarks/paper_run.sh "$runs/ours_1way" "$left" "$OUT/ours_1way" --env maze2d_1way --method ours \
  --seeds 10 --steps 1000000 --set eval_every=10000 --set checkpoint.every=100000000 &
bash benchmarks/paper_run.sh "$runs/window_1way" "$left" "$OUT/window_1way" --env maze2d_1way --method ours \
  --seeds 10 --steps 1000000 --set disc.window=250000 --set eval_every=10000 --set checkpoint.every=100000000 &
bash benchmarks/paper_run.sh "$runs/table2_4way" "$left" "$OUT/table2_4way" --env maze2d_4way --seeds 10 \
  --sweep method=ours,r3l,lnt,reset_rl,oracle_rl --steps 500000 \
  --set eval_every=10000 --set checkpoint.every=100000000 &
wait
python3 -m arl_jax.plot "$runs/ours_1way" "$runs/table2_4way" --out /tmp/plots > /dev/null \
  && cp /tmp/plots/table2.md "$OUT/" && cat /tmp/plots/table2.md
rm -f "$OUT"/*/config.json
cp /tmp/versus.txt "$runs/" 2>/dev/null
tar czf "$OUT/grids.tgz" -C "$runs" {ours_1way,window_1way,table2_4way}/{config.json,curriculum_grid} \
  $(cd "$runs" && ls versus.txt 2>/dev/null) 2>/dev/null
nvidia-smi --query-gpu=name,memory.used --format=csv,noheader
