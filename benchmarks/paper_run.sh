#!/usr/bin/env bash
# One training run at the paper's settings that outlasts a GPU command (10 minutes): the first call
# starts it, each later call on the same warm machine resumes it from the checkpoint the last call
# saved. Every call stops the run itself (SIGINT: it saves, evaluates the step it stopped at and
# logs it) BUDGET seconds after the call began, then copies the run's log, metrics and config to
# COPY_DIR (metrics gzipped: a 50-seed run's rows outgrow what one returned file may hold), so
# what the run learned so far is kept even if the machine goes.
#   bash benchmarks/paper_run.sh RUN_DIR BUDGET_S COPY_DIR [python -m arl_jax.train arguments]
# The train arguments are read on the first call only; a resumed run keeps its saved config.
# BUDGET_S must leave the call's own limit (the device's budget_left_s, at most 600 s) about 40 s
# for the save, the last evaluation and the copy.
set -uo pipefail
run=${1:?run directory}; budget=${2:?seconds for this call}; copy=${3:?directory to copy logs to}
shift 3
export PYTHONUNBUFFERED=1
mkdir -p "$copy" "$(dirname "$run")"
if compgen -G "$run/checkpoints/[0-9]*" > /dev/null; then
  args=(--resume "$run")
else
  args=(--out "$run" "$@")
fi
copy_metrics() {
  [ -f "$run/metrics.jsonl" ] && gzip -c "$run/metrics.jsonl" > "$copy/metrics.jsonl.gz.part" \
    && mv "$copy/metrics.jsonl.gz.part" "$copy/metrics.jsonl.gz"
}
left=$((budget - SECONDS))
echo "== $(date -u +%FT%TZ) python -m arl_jax.train ${args[*]} (stops in ${left} s)" >> "$run.log"
# Copies every 30 s too, so that a call cut off by its own limit still leaves the rows so far.
( while sleep 30; do
    cp "$run.log" "$copy/" 2>/dev/null; copy_metrics
  done ) &
copier=$!
timeout -k 30 -s INT "$left" python -m arl_jax.train "${args[@]}" --no-progress >> "$run.log" 2>&1
echo "== exit $? after ${SECONDS} s" >> "$run.log"
kill "$copier" 2>/dev/null
cp "$run.log" "$copy/"
copy_metrics; [ -f "$run/config.json" ] && cp "$run/config.json" "$copy/"
tail -n 5 "$run.log"
