"""Where the training step's device time goes, from the profiler: one traced call of the compiled
chunk (as a run compiles it, ``throughput.chunk_program``), every kernel's measured time summed
by the step's named stage (``arl_jax.scopes``), per env step.

    python benchmarks/profile_step.py --env maze2d_1way --seeds 50 --chunk 100

The time is the profiler's (kernel durations on the device; on a CPU, the XLA thunks' durations).
The profiler gives no bytes per kernel, so each stage's bytes come from the shapes in the
compiled program of the kernels that actually ran, counted once per run: ``written`` is every
kernel's output (each byte a kernel writes, once), ``read at most`` its operands (an upper
bound: a gather or dynamic slice names its whole source buffer, of which it reads a few rows).
Prints one JSON row and a table, slowest stage first.

On a GPU the script turns XLA's command buffers (CUDA graphs) off before JAX starts: inside a graph
the profiler names every kernel after the graph (``command_buffer_175``), not after its instruction,
so no stage could be told (the H200's profile of 2026-12-24, benchmarks/RESULTS.md). At 50 lanes
the card is busy 99% of the step either way, so the graphs' launch savings hardly change the split;
the row records the flags it ran with.
"""

from __future__ import annotations

import argparse
import collections
import glob
import json
import os
import re
import sys
import tempfile

if "xla_gpu_enable_command_buffer" not in os.environ.get("XLA_FLAGS", ""):  # before jax starts
    os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + " --xla_gpu_enable_command_buffer=").strip()

import jax
import numpy as np
from jax.profiler import ProfileData

from arl_jax import scopes
from arl_jax.algorithm.trainer import Trainer
from arl_jax.run.host import check_memory, versions

sys.path.insert(0, __file__.rsplit("/", 1)[0])
from kernels import NO_KERNEL  # noqa: E402
from throughput import benchmark_config, chunk_program  # noqa: E402

_DTYPE_BYTES = {
    "f64": 8,
    "s64": 8,
    "u64": 8,
    "f32": 4,
    "s32": 4,
    "u32": 4,
    "bf16": 2,
    "f16": 2,
    "s16": 2,
    "u16": 2,
    "s8": 1,
    "u8": 1,
    "pred": 1,
}
_SHAPE = re.compile(r"\b(f64|s64|u64|f32|s32|u32|bf16|f16|s16|u16|s8|u8|pred)\[([\d,]*)\]")
_LINE = re.compile(r"^\s*(?:ROOT )?%?([\w.\-]+) = (.*?) ([\w\-]+)\((.*)$")


def _bytes(text: str) -> int:
    total = 0
    for dtype, dims in _SHAPE.findall(text):
        total += _DTYPE_BYTES[dtype] * int(np.prod([int(d) for d in dims.split(",") if d] or [1]))
    return total


def instructions(hlo_text: str, names: set[str]) -> dict[str, tuple[str, str, int, int]]:
    """Each instruction of the optimized HLO: its stage (the path of ``names`` its op_name passes
    through, repeats merged, or ``(other)``), its opcode, output bytes and operand bytes."""
    parsed = [m.groups() for line in hlo_text.splitlines() if (m := _LINE.match(line))]
    result_bytes = {name: _bytes(result) for name, result, _op, _rest in parsed}
    out = {}
    for name, _result, op, rest in parsed:
        op_name = re.search(r'op_name="([^"]*)"', rest)
        operands = re.findall(r"%([\w.\-]+)", rest.split(")")[0])
        out[name] = (
            (op_name and stage_of_op_name(op_name.group(1), names)) or "(other)",
            op,
            result_bytes[name],
            sum(result_bytes.get(o, 0) for o in operands),
        )
    return out


def _key(name: str) -> str:
    """An instruction's name as the compiled text and the trace may each spell it (``%`` and the
    ``.`` that a GPU kernel's name turns into ``_``)."""
    return name.lstrip("%").replace(".", "_").replace("-", "_")


def device_events(xplane: str):
    """(hlo_op, duration_ns, stats) of every kernel (GPU) or XLA thunk (CPU) the trace holds."""
    data = ProfileData.from_file(xplane)
    for plane in data.planes:
        if not (plane.name.startswith("/device:") or plane.name == "/host:CPU"):
            continue
        for line in plane.lines:
            for event in line.events:
                stats = {k: v for k, v in event.stats}
                op = stats.get("hlo_op")
                if op is not None:
                    yield str(op), float(event.duration_ns), stats


def stage_of_op_name(op_name: str, names: set[str]) -> str | None:
    """The stage an op_name path (``jit(run)/.../update_learners/critic/dot``) passes through, as
    ``instructions`` spells it; None where it names none."""
    path = [p for p in op_name.split("/") if p in names]
    path = [p for i, p in enumerate(path) if i == 0 or p != path[i - 1]]
    return "/".join(path) or None


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--env", default="maze2d_1way")
    p.add_argument("--seeds", type=int, default=50)
    p.add_argument("--chunk", type=int, default=100, help="steps per compiled chunk (one traced call)")
    p.add_argument("--capacity", type=int, default=100_000, help="buffer capacity per seed and role")
    p.add_argument("--config", help="config file or name in configs/ (default: the paper's sizes)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument("--trace-dir", help="keep the trace here (default: a temporary folder)")
    args = p.parse_args(argv)

    cfg = benchmark_config(args, args.seeds, [])
    trainer = Trainer(cfg)
    check_memory(trainer, jax.devices()[0])
    state = trainer.init_all()
    compiled = chunk_program(trainer).lower(state).compile()
    table = instructions(compiled.as_text(), scopes.NAMES)
    for _ in range(2):  # warm-up: allocation, autotuning caches
        state = jax.block_until_ready(compiled(state))[0]
    trace_dir = args.trace_dir or tempfile.mkdtemp(prefix="profile_step_")
    jax.profiler.start_trace(trace_dir)
    state = jax.block_until_ready(compiled(state))[0]
    jax.profiler.stop_trace()
    xplane = sorted(glob.glob(f"{trace_dir}/**/*.xplane.pb", recursive=True))[-1]

    time_ns, written, read, launches = (collections.Counter() for _ in range(4))
    unknown: collections.Counter[str] = collections.Counter()
    modules: collections.Counter[str] = collections.Counter()
    stat_names: collections.Counter[str] = collections.Counter()
    by_key = {_key(name): row for name, row in table.items()}
    for op, duration, stats in device_events(xplane):
        stage, opcode, out_bytes, in_bytes = by_key.get(_key(op), ("(not in the program)", "", 0, 0))
        if opcode in NO_KERNEL:  # on a CPU a loop's or call's thunk times the kernels inside it
            continue
        modules[str(stats.get("hlo_module"))] += 1
        stat_names.update(stats.keys())
        if _key(op) not in by_key:
            unknown[op] += 1
        time_ns[stage] += duration
        written[stage] += out_bytes
        read[stage] += in_bytes
        launches[stage] += 1
    steps = args.chunk
    total_us = sum(time_ns.values()) / 1e3 / steps
    row = {
        "benchmark": "profile_step",
        "env": args.env,
        "seeds": args.seeds,
        "chunk": steps,
        "device": jax.devices()[0].device_kind,
        "command": " ".join(["python", *sys.argv]),
        "overrides": args.set,
        "xla_flags": os.environ["XLA_FLAGS"],
        "versions": versions(),
        "kernel_us_per_step": total_us,
        "events_not_in_program": sum(unknown.values()),
        "names_not_in_program": dict(unknown.most_common(12)),
        "program_names_sample": sorted(by_key)[:: max(1, len(by_key) // 12)][:12],
        "event_modules": dict(modules.most_common(6)),
        "event_stats": sorted(stat_names),
        "by_stage": {
            s: {
                "us_per_step": time_ns[s] / 1e3 / steps,
                "launches_per_step": launches[s] / steps,
                "mb_written_per_step": written[s] / 1e6 / steps,
                "mb_read_at_most_per_step": read[s] / 1e6 / steps,
            }
            for s in sorted(time_ns, key=time_ns.get, reverse=True)
        },
    }
    print(json.dumps(row), flush=True)
    print(f"{args.env}, {args.seeds} lanes, {row['device']}: {total_us:,.1f} us of kernels a step")
    print(f"{'stage':<44} {'us/step':>9} {'share':>6} {'kernels':>8} {'MB written':>11} {'MB read<=':>10}")
    for s, r in row["by_stage"].items():
        print(
            f"{s:<44} {r['us_per_step']:>9.1f} {r['us_per_step'] / total_us:>6.1%}"
            f" {r['launches_per_step']:>8.1f} {r['mb_written_per_step']:>11.2f}"
            f" {r['mb_read_at_most_per_step']:>10.2f}"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
