"""Time many physics options of the training step in one command: compiled side by side, timed in turn.

Each job is a line of a jobs file, ``LABEL | throughput.py ARGS`` (``#`` starts a comment). Up to
``--parallel`` copies of ``benchmarks/throughput.py`` run at once, so their compiles share the
host's cores; each takes an exclusive lock (``--turns``) before its timed chunks, and this script
holds that lock until every running copy has compiled (or ended), so the card times one at a time
on a host the others leave idle. With ``--parallel`` below the job count, later waves time while
the next compiles; timing runs on an idle host only when every job fits one wave (the default).
Prints each row's JSON line (as throughput.py wrote it, with ``label`` added) and then a table;
jobs still running at ``--budget`` seconds are stopped and listed as unfinished.

    python benchmarks/physics_matrix.py --jobs benchmarks/physics_matrix.txt --only ant --budget 500
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent


def read_jobs(path: str, only: list[str], skip: list[str]) -> list[tuple[str, list[str]]]:
    jobs = []
    for number, line in enumerate(Path(path).read_text().splitlines(), 1):
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        label, sep, args = line.partition("|")
        if not sep:
            raise SystemExit(f"{path}:{number}: a job is 'LABEL | ARGS', got {line!r}")
        label = label.strip()
        if only and not any(o in label for o in only):
            continue
        if any(s in label for s in skip):
            continue
        jobs.append((label, shlex.split(args)))
    return jobs


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--jobs", required=True, help="file of 'LABEL | throughput.py ARGS' lines")
    p.add_argument("--only", action="append", default=[], help="run jobs whose label contains this")
    p.add_argument("--skip", action="append", default=[], help="leave out jobs whose label contains this")
    p.add_argument("--parallel", type=int, default=0, help="copies at once (default: every job)")
    p.add_argument("--budget", type=float, default=540.0, help="seconds until unfinished jobs are stopped")
    args = p.parse_args(argv)
    jobs = read_jobs(args.jobs, args.only, args.skip)
    if not jobs:
        raise SystemExit("physics_matrix.py: no job matches")
    deadline = time.monotonic() + args.budget
    work = Path(tempfile.mkdtemp(prefix="physics_matrix."))
    lock = str(work / "turn.lock")
    import fcntl

    gate = open(lock, "a")  # noqa: SIM115 (held until every running copy has compiled)
    fcntl.flock(gate, fcntl.LOCK_EX)
    parallel = args.parallel or len(jobs)
    waiting = list(enumerate(jobs))
    running: dict[int, tuple[subprocess.Popen, Path]] = {}
    outputs: dict[int, Path] = {}
    while (waiting or running) and time.monotonic() < deadline:
        while waiting and len(running) < parallel:
            index, (label, job_args) = waiting.pop(0)
            out = work / f"{index}.txt"
            command = [sys.executable, str(HERE / "throughput.py"), *job_args, "--turns", lock]
            with open(out, "w") as f:
                running[index] = (subprocess.Popen(command, stdout=f, stderr=subprocess.STDOUT), out)
        for index, (proc, out) in list(running.items()):
            if proc.poll() is not None:
                outputs[index] = out
                del running[index]
        ready = {int(p.name.rsplit(".", 1)[1]) for p in work.glob("turn.lock.ready.*")}
        if not gate.closed and all(proc.pid in ready for proc, _ in running.values()):
            gate.close()  # every running copy has compiled: let them time, one at a time
        time.sleep(0.5)
    for index, (proc, out) in running.items():
        proc.kill()
        outputs[index] = out
    rows, failed = [], []
    for index, (label, _) in enumerate(jobs):
        text = outputs[index].read_text() if index in outputs else ""
        found = [json.loads(line) for line in text.splitlines() if line.startswith('{"benchmark"')]
        for row in found:
            row["label"] = label
            rows.append(row)
            print(json.dumps(row), flush=True)
        if not found:
            tail = [ln for ln in text.splitlines() if ln.strip() and "warp" not in ln.lower()][-3:]
            failed.append((label, "not started" if index not in outputs else " / ".join(tail)[-300:]))
    device = rows[0]["device"] if rows else "?"
    print(
        f"\n{'label':<44} {'seeds':>5} {'ms/step':>9} {'seed-steps/s':>13} {'kernels':>8} {'compile s':>9}"
        f"   ({device})"
    )
    for r in rows:
        print(
            f"{r['label']:<44} {r['seeds']:>5} {r['step_ms']:>9.3f} {r['seed_steps_per_s']:>13,.0f}"
            f" {r['kernels_per_step']:>8.0f} {r['compile_s']:>9.1f}"
        )
    for label, why in failed:
        print(f"{label:<44} unfinished: {why}")
    os.environ.get("OUT") and print("(rows also in throughput.txt)")
    return 0 if rows else 1


if __name__ == "__main__":
    sys.exit(main())
