#!/usr/bin/env bash
# The one GPU launcher. Sets the machine up once (the carried .wheels installed into /tmp/site, CUDA
# MPS started or, if running, kept), then runs its jobs, each an argument:
#   time:ARGS    benchmarks/throughput.py ARGS, in the foreground, rows appended to throughput.txt;
#                time@DIR:ARGS runs DIR's copy of it over DIR's code (a checkout of an earlier commit,
#                carried: git archive COMMIT arl_jax envs benchmarks configs pyproject.toml | tar x -C DIR);
#                ARGS may begin with NAME=VALUE words, its environment (time:XLA_FLAGS=--flag --seeds 10)
#   py:ARGS      python3 ARGS (another benchmarks/ script, e.g. breakdown.py), in the foreground,
#                output appended to throughput.txt
#   timeK:ARGS   K copies of it at once (K = 2..9), each timing over the same seconds once all K have
#                compiled (throughput.py --together), and their total: several runs sharing the card
#   NAME=ARGS    python -m arl_jax.train --out /tmp/arl_runs/NAME ARGS, detached (setsid) so that it
#                trains on between commands while the machine is held; a later command naming the
#                same job finds it running and only watches it, or resumes it (--resume) if it
#                stopped with a checkpoint and has not finished
# and, until BUDGET_S seconds after the command began or every job has ended, copies every job's
# log, config and metrics into $OUT/runs.tgz every 30 s (one file: a command returns at most 8),
# so what the runs learned comes back even if the machine goes. Carry .wheels.
#   bash benchmarks/gpu.sh BUDGET_S [--stop] JOB...
# What travels: a command carries at most 64 MiB, and results/ alone is 41 MiB, so leave it out of the
# working tree for a hold (git sparse-checkout set --no-cone '/*' '!/results/'; git sparse-checkout
# disable after). .wheels: mujoco, mujoco-core, mujoco-mjx, brax, tensorboardX, trimesh (18 MiB; the
# rendering wheels mujoco-studio, glfw and pyopengl only for rendering); warp-lang in two parts
# (benchmarks/bring_warp.sh).
# --stop: at the end, stop the jobs (SIGINT: each saves a checkpoint and evaluates the step it
# stopped at), for the last command of a hold. BUDGET_S must leave the command's limit (at most
# 600 s) about 40 s, and 60 s more with --stop.
set -uo pipefail
budget=${1:?seconds this command may take}; shift
stop=0; [ "${1:-}" != --stop ] || { stop=1; shift; }
export PYTHONPATH=/tmp/site:$PWD JAX_COMPILATION_CACHE_DIR=/tmp/jax_cache PYTHONUNBUFFERED=1
export XLA_PYTHON_CLIENT_PREALLOCATE=false
runs=/tmp/arl_runs; mkdir -p "$runs"
if ! python3 -c "import mujoco, mujoco.mjx, brax" 2>/dev/null; then
  python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --target /tmp/site .wheels/*.whl
fi
{ nvidia-smi --query-gpu=name,memory.total,clocks.max.sm --format=csv,noheader 2>/dev/null || echo "no GPU"; } \
  | tee -a "$runs/card.txt"
source "$(dirname "$0")/start_mps.sh"

alive() { [ -f "$runs/$1.pid" ] && kill -0 "$(cat "$runs/$1.pid")" 2>/dev/null; }
names=()
for job in "$@"; do
  case $job in
    time[2-9]:*)
      copies=${job:4:1}; args=${job#*:}; mark=/tmp/together.$$.$RANDOM
      echo "== $(date -u +%FT%TZ) this tree: $copies x throughput.py $args" >> "$runs/throughput.txt"
      for ((c = 0; c < copies; c++)); do
        # shellcheck disable=SC2086
        python3 benchmarks/throughput.py $args --together "$mark:$copies" > "$runs/together.$c.txt" 2>&1 &
      done
      wait
      cat "$runs"/together.*.txt >> "$runs/throughput.txt"
      python3 - "$runs"/together.*.txt <<'PY' | tee -a "$runs/throughput.txt"
import collections, json, sys
total = collections.Counter()
for name in sys.argv[1:]:
    for line in open(name):
        if line.startswith("{"):
            row = json.loads(line)
            total[row["seeds"]] += row["seed_steps_per_s"]
for seeds, rate in sorted(total.items()):
    print(f"{len(sys.argv) - 1} copies at once, {seeds} seeds each: {rate:,.0f} seed-steps/s in total")
PY
      rm -f "$runs"/together.*.txt ;;
    py:*)
      echo "== $(date -u +%FT%TZ) this tree: python3 ${job#py:}" >> "$runs/throughput.txt"
      # shellcheck disable=SC2086
      python3 ${job#py:} >> "$runs/throughput.txt" 2>&1
      grep -v -i warp "$runs/throughput.txt" | tail -n 14 ;;
    time:*|time@*)
      spec=${job#time}; tree=.  # spec: ":ARGS" or "@DIR:ARGS"
      if [ "${spec:0:1}" = @ ]; then tree=${spec%%:*}; tree=${tree#@}; fi
      tree=$(cd "$tree" && pwd); args=${spec#*:}
      label=$(cat "$tree/.commit" 2>/dev/null || echo "this tree")
      echo "== $(date -u +%FT%TZ) $label: throughput.py $args" >> "$runs/throughput.txt"
      read -ra words <<< "$args"; assigns=()  # leading NAME=VALUE words: its environment
      while [ ${#words[@]} -gt 0 ] && [[ ${words[0]} =~ ^[A-Z_][A-Z0-9_]*= ]]; do
        assigns+=("${words[0]}"); words=("${words[@]:1}")
      done
      (cd "$tree" && env PYTHONPATH="/tmp/site:$tree" "${assigns[@]}" python3 benchmarks/throughput.py "${words[@]}") \
        >> "$runs/throughput.txt" 2>&1
      grep -v '^{' "$runs/throughput.txt" | grep -v -i warp | tail -n 6 ;;
    *=*)
      name=${job%%=*}; dir=$runs/$name; names+=("$name")
      if alive "$name"; then echo "$name: running"; continue; fi
      if [ -f "$dir/rc" ] && [ "$(cat "$dir/rc")" = 0 ]; then echo "$name: finished"; continue; fi
      if compgen -G "$dir/checkpoints/[0-9]*" > /dev/null; then
        args="--resume $dir"
      else
        args="--out $dir ${job#*=}"
      fi
      echo "== $(date -u +%FT%TZ) python -m arl_jax.train $args" >> "$runs/$name.log"
      # shellcheck disable=SC2016
      setsid bash -c 'echo $$ > "$1.pid"; python3 -m arl_jax.train $2 --no-progress >> "$1.log" 2>&1;
        rc=$?; mkdir -p "$1"; echo $rc > "$1/rc"; echo "== exit $rc" >> "$1.log"' _ "$dir" "$args" &
      sleep 1; echo "$name: started" ;;
    *) echo "gpu.sh: a job is time:ARGS, py:ARGS or NAME=ARGS, got '$job'" >&2; exit 2 ;;
  esac
done

copy_out() {
  local files=(card.txt) n
  [ -f "$runs/throughput.txt" ] && files+=(throughput.txt)
  for n in "${names[@]}"; do
    [ -f "$runs/$n.log" ] && files+=("$n.log")
    for f in config.json metrics.jsonl curriculum_grid; do [ -e "$runs/$n/$f" ] && files+=("$n/$f"); done
  done
  tar czf "$OUT/runs.tgz.part" -C "$runs" "${files[@]}" 2>/dev/null && mv "$OUT/runs.tgz.part" "$OUT/runs.tgz"
}
any_alive() { local n; for n in "${names[@]}"; do alive "$n" && return 0; done; return 1; }
margin=$((stop ? 60 : 10))
while [ ${#names[@]} -gt 0 ] && any_alive && [ $SECONDS -lt $((budget - margin)) ]; do
  copy_out; sleep 30
done
if [ $stop = 1 ]; then
  for n in "${names[@]}"; do alive "$n" && kill -INT -- "-$(cat "$runs/$n.pid")"; done
  while any_alive && [ $SECONDS -lt $((budget - 5)) ]; do sleep 2; done
fi
copy_out
for n in "${names[@]}"; do echo "-- $n"; grep -v '^ *$' "$runs/$n.log" | tail -n 2; done
nvidia-smi --query-gpu=name,memory.used --format=csv,noheader 2>/dev/null
