"""Seed-steps per second of the full training step, for several seed counts.

The full step is everything a training run compiles: env step, phase logic,
buffer writes, relabeling, and the SAC (forward and reset), RND and
discriminator updates. Compile time is reported separately. Prints one JSON
line per measurement and a table at the end.

    python benchmarks/throughput.py --env maze2d_1way --seeds 1,10,100

With ``--methods ours,r3l,lnt,reset_rl,oracle_rl`` it times, for each seed count, the named
methods in one program (``--seeds`` seeds each) against each in a program of its own (run one
after another: their seed-steps over the sum of their times), and the method axis's own cost: the
several-method program with every seed following the first method, against that method alone.
"""

from __future__ import annotations

import argparse
import gzip
import json
import os
import re
import sys
import time
from unittest import mock

import jax
from kernels import kernels_by_kind, kernels_by_scope  # beside this script

from arl_jax import config as config_lib
from arl_jax import scopes
from arl_jax.algorithm import chunk as chunk_lib
from arl_jax.algorithm.trainer import Trainer
from arl_jax.run import runner
from arl_jax.run.host import check_memory, compile_and_time, median, reduce_chunk, versions


def chunk_program(trainer: Trainer):
    """The jitted, vmapped training chunk as a run compiles it on one device: state in (donated),
    state and the chunk's reduced metrics out."""
    return chunk_lib.program(trainer, reduce_chunk)


def measure(
    cfg: config_lib.Config,
    repeats: int,
    loop_steps: int = 0,
    first_seeds: int | None = None,
    hlo_path: str | None = None,
    ready=None,
) -> dict:
    """The vmapped, scanned chunk's speed; with ``loop_steps``, also the per-seed Python loop's
    (``PythonLoop``), timed in turns with the chunk (one chunk, then ``loop_steps`` loop steps per
    seed, ``repeats`` times), so a host whose speed drifts (a shared CPU) slows both alike. With
    ``first_seeds``, only the program's first that many seeds run (one method of a method sweep).
    With ``hlo_path``, the compiled program's optimized HLO is written there, gzipped, to study
    its kernels away from the device. ``ready`` runs after the warm-up call, before the timing
    (``start_together``)."""
    trainer = Trainer(cfg)
    check_memory(trainer, jax.devices()[0])
    state = trainer.init_all()
    seeds = trainer.n_seeds
    if first_seeds is not None:
        state, seeds = jax.tree.map(lambda x: x[:first_seeds], state), first_seeds
    jax.block_until_ready(state)

    loop = PythonLoop(cfg) if loop_steps else None
    loop_times = []
    between = (lambda: loop_times.append(loop.run(loop_steps))) if loop else None
    run_chunk = chunk_program(trainer)
    compiled, compile_s, chunk_times, _ = compile_and_time(run_chunk, (state,), repeats, between, ready)
    chunk_s = median(chunk_times)
    hlo = compiled.as_text()
    kinds = kernels_by_kind(hlo)
    if hlo_path:
        with gzip.open(hlo_path, "wt") as f:
            f.write(hlo)
    memory = memory_per_seed(compiled, seeds)
    result = {
        "program_seeds": seeds,
        "compile_s": compile_s,
        "chunk_s_median": chunk_s,
        "step_ms": 1e3 * chunk_s / cfg.speed.chunk_steps,
        "seed_steps_per_s": seeds * cfg.speed.chunk_steps / chunk_s,
        # From the compiled program, so every change shows what it removed (host.kernels_by_kind).
        "kernels_per_step": sum(kinds.values()) / cfg.speed.chunk_steps,
        "kernels_per_step_by_kind": {k: v / cfg.speed.chunk_steps for k, v in kinds.most_common()},
        "kernels_per_step_by_scope": {
            k: v / cfg.speed.chunk_steps for k, v in kernels_by_scope(hlo, scopes.NAMES).most_common()
        },
        "turns_seed_steps_per_s": [seeds * cfg.speed.chunk_steps / t for t in chunk_times],
        **memory,
    }
    if loop:
        loop_s = median(loop_times)
        loop_rate = cfg.seeds * loop_steps / loop_s
        loop_rates = [cfg.seeds * loop_steps / t for t in loop_times]
        result["python_loop"] = {
            "compile_s": loop.compile_s,
            "steps_per_turn": loop_steps,
            "step_ms": 1e3 * loop_s / loop_steps,
            "seed_steps_per_s": loop_rate,
            "turns_seed_steps_per_s": loop_rates,
        }
        result["speedup_over_python_loop"] = result["seed_steps_per_s"] / loop_rate
        # Each turn's chunk against the loop steps right after it: the spread a drifting host leaves.
        chunk_rates = result["turns_seed_steps_per_s"]
        result["speedup_turns"] = [c / lo for c, lo in zip(chunk_rates, loop_rates, strict=True)]
    return result


def memory_per_seed(compiled, seeds: int) -> dict:
    """Device memory of the compiled chunk per seed, from XLA's memory analysis: the state it
    holds (arguments, donated so reused as outputs) and the scratch it needs while running."""
    analysis = compiled.memory_analysis()
    if analysis is None:
        return {}
    state = analysis.argument_size_in_bytes
    temp = analysis.temp_size_in_bytes
    return {"state_mb_per_seed": state / seeds / 1e6, "temp_mb_per_seed": temp / seeds / 1e6}


class PythonLoop:
    """The same step written as most RL code runs it: one seed at a time, one jitted call per env
    step from a Python loop (no vmap over seeds, no scan over steps). Built and warmed up (the
    step compiled once) on construction."""

    def __init__(self, cfg: config_lib.Config):
        trainer = Trainer(cfg)
        # A chunk of one step: the step as the chunk runs it (one SAC update, of the acting role).
        self.step = jax.jit(lambda s: chunk_lib.one_step(trainer, s), donate_argnums=0)
        every = trainer.init_all()
        states = [jax.tree.map(lambda x, i=i: x[i], every) for i in range(cfg.seeds)]
        del every
        t0 = time.perf_counter()
        self.states = jax.block_until_ready([self.step(s)[0] for s in states])
        self.compile_s = time.perf_counter() - t0

    def run(self, steps: int) -> float:
        """Seconds for ``steps`` env steps of every seed."""
        t0 = time.perf_counter()
        for _ in range(steps):
            self.states = [self.step(s)[0] for s in self.states]
        jax.block_until_ready(self.states)
        return time.perf_counter() - t0


def together_spec(spec: str) -> tuple[str, int]:
    """``--together DIR:N`` as (DIR, N); SystemExit in one line if it is not that."""
    folder, _, count = spec.rpartition(":")
    if not folder or not count.isdigit() or int(count) < 1:
        raise SystemExit(f"throughput.py: --together is DIR:N (N copies), got {spec!r}")
    return folder, int(count)


def start_together(folder: str, count: int, round_name: str, timeout_s: float = 900.0):
    """For ``--together DIR:N``: a callable that marks this process ready in DIR and waits until N
    processes are, so that N copies started at once (``benchmarks/gpu.sh``'s ``timeN:`` job) time
    their chunks over the same seconds, after each has compiled. Each ``round_name`` (one seed
    count) has its own marks."""
    folder = os.path.join(folder, round_name)

    def wait():
        os.makedirs(folder, exist_ok=True)
        open(os.path.join(folder, str(os.getpid())), "w").close()
        deadline = time.monotonic() + timeout_s
        while len(os.listdir(folder)) < count:
            if time.monotonic() > deadline:
                marks = len(os.listdir(folder))
                raise SystemExit(f"throughput.py: {marks} of {count} copies ready in {folder}")
            time.sleep(0.05)

    return wait


def take_turn(lock_path: str):
    """For ``--turns FILE``: a callable that marks this process compiled (``FILE.ready.PID``), then
    waits for an exclusive lock on FILE and holds it until this process exits, so copies compiled
    side by side (``physics_matrix.py``, which holds the lock until every copy has compiled) time
    their chunks one at a time on a card and a host the others leave idle."""

    def wait():
        import fcntl

        open(f"{lock_path}.ready.{os.getpid()}", "w").close()
        handle = open(lock_path, "a")  # noqa: SIM115 (held open: the lock lasts until exit)
        fcntl.flock(handle, fcntl.LOCK_EX)
        _held_locks.append(handle)

    return wait


_held_locks: list = []


def cost(cfg: config_lib.Config) -> dict:
    """XLA's cost analysis of one env step of all seeds as a chunk runs it
    (``chunk.step``, its carry donated as a run's chunk donates its state; undonated, every
    layout counts some 100-200 MB less at 10 seeds and the stacked pass's excess is the same):
    FLOPs and bytes accessed. One step, not the scanned chunk: the
    analysis counts a loop's body once, whatever its trip count, and so counts
    the swap of the two roles' slots (``chunk.RoleSlots.acting_as``), a loop run only on the steps where
    some seed's role changes, as if it ran on every step; with role slots the row adds
    ``bytes_without_role_change_per_step``, the same step compiled with the swap left out: what a
    step on which no seed's role changes accesses."""
    trainer = Trainer(cfg)
    slots = chunk_lib.uses_role_slots(cfg)
    carry = jax.eval_shape(lambda: jax.vmap(lambda s: chunk_lib.carry_of(s, slots))(trainer.init_all()))

    def analysed():
        return donated_cost(jax.vmap(lambda c: chunk_lib.step(trainer, c)), carry)

    row = analysed()
    if slots:
        with mock.patch.object(chunk_lib.RoleSlots, "acting_as", lambda slots, forward_now: slots):
            row["bytes_without_role_change_per_step"] = analysed()["bytes_per_step"]
    return row


def donated_cost(fn, carry) -> dict:
    """XLA's cost analysis of one call of ``fn`` (carry -> carry), its carry donated as a run's
    chunk donates its state."""
    return cost_of(jax.jit(fn, donate_argnums=0).lower(carry).compile())


def cost_of(compiled) -> dict:
    """A compiled program's FLOPs and bytes accessed, from XLA's cost analysis (NaN for a figure it
    lacks)."""
    analysis = compiled.cost_analysis()
    analysis = analysis[0] if isinstance(analysis, list) else analysis
    return {
        "flops_per_step": float(analysis.get("flops", float("nan"))),
        "bytes_per_step": float(analysis.get("bytes accessed", float("nan"))),
    }


def device_peaks(size: int = 8192, repeats: int = 5) -> dict:
    """Measured float32 matmul rate and on-device copy bandwidth (the floor's denominators)."""
    a = jax.random.normal(jax.random.PRNGKey(0), (size, size), jax.numpy.float32)
    matmul = jax.jit(lambda x: x @ x)
    copy = jax.jit(lambda x: x * 1.0001)
    out = {}
    for name, fn, work in (
        ("matmul_flops_per_s", matmul, 2 * size**3),
        ("copy_bytes_per_s", copy, 8 * size**2),
    ):
        jax.block_until_ready(fn(a))
        t0 = time.perf_counter()
        for _ in range(repeats):
            r = fn(a)
        jax.block_until_ready(r)
        out[name] = work * repeats / (time.perf_counter() - t0)
    return out


def benchmark_config(args, seeds: int, overrides: list[str]) -> config_lib.Config:
    """The config a benchmark row runs: ``args``' config, env, chunk and buffer capacity, no warm-up."""
    return config_lib.load(
        args.config,
        [*args.set, *overrides],
        env=args.env,
        seeds=seeds,
        speed={"chunk_steps": args.chunk},
        eval_every=args.chunk,
        steps=max(args.capacity, args.chunk),
        warmup_steps=0,
        buffer={"capacity": args.capacity},
    )


def _hlo_path(args, name: str) -> str | None:
    if not args.hlo_dir:
        return None
    os.makedirs(args.hlo_dir, exist_ok=True)
    return os.path.join(args.hlo_dir, f"{args.env}_{name}.hlo.txt.gz")


def compare_methods(args) -> int:
    """Rows for the methods apart, together, and the method axis's cost (module docstring)."""
    device = jax.devices()[0]
    names = [m.strip() for m in args.methods.split(",") if m.strip()]
    together = [f"sweep_method={','.join(names)}"]
    summary = []
    for n in [int(s) for s in args.seeds.split(",")]:
        # The rows that answer most come first, so a run cut short still has them.
        runs = [(f"{'+'.join(names)} together", together, None)]
        runs += [(f"{names[0]} in the {len(names)}-method program", together, n)]
        runs += [(f"{m} alone", [f"method={m}"], None) for m in names]
        results = {}
        for label, overrides, first in runs:
            hlo = _hlo_path(args, f"{n}seeds_" + re.sub(r"[^A-Za-z0-9]+", "_", label))
            result = measure(
                benchmark_config(args, n, overrides), args.repeats, first_seeds=first, hlo_path=hlo
            )
            results[label] = result
            row = {
                "benchmark": "methods",
                "program": label,
                "env": args.env,
                "seeds_per_method": n,
                "device": device.device_kind,
                "command": " ".join(["python", *sys.argv]),
                "overrides": args.set,
                "versions": versions(),
                **result,
            }
            print(json.dumps(row), flush=True)
        apart_s = sum(results[f"{m} alone"]["chunk_s_median"] for m in names)
        apart = len(names) * n * args.chunk / apart_s
        joint = results[f"{'+'.join(names)} together"]
        axis = results[f"{names[0]} in the {len(names)}-method program"]
        alone = results[f"{names[0]} alone"]
        summary.append(
            (n, apart, joint["seed_steps_per_s"], axis["chunk_s_median"] / alone["chunk_s_median"] - 1)
        )
        for label, r in results.items():
            print(
                f"  {label:<40} {r['program_seeds']:>4} seeds {r['seed_steps_per_s']:>10,.0f} seed-steps/s"
                f"  {r['kernels_per_step']:,.0f} kernels/step  compile {r['compile_s']:.1f} s"
            )
            print(f"  {'':<40} {_kinds_line(r['kernels_per_step_by_kind'])}")
            print(f"  {'':<40} {_kinds_line(r['kernels_per_step_by_scope'], top=8)}")
    print(
        f"\n{'seeds/method':>12} {'apart':>10} {'together':>10} {'ratio':>6} {'axis cost':>9}"
        f"   ({device.device_kind})"
    )
    for n, apart, joint, axis_cost in summary:
        print(f"{n:>12} {apart:>10,.0f} {joint:>10,.0f} {joint / apart:>5.2f}x {100 * axis_cost:>8.1f}%")
    return 0


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--env", default="maze2d_1way")
    p.add_argument("--seeds", default="1,10,100", help="comma-separated seed counts")
    p.add_argument("--chunk", type=int, default=200, help="steps per compiled chunk")
    p.add_argument("--repeats", type=int, default=5, help="timed chunks per seed count (median)")
    p.add_argument("--capacity", type=int, default=200_000, help="buffer capacity per seed and role")
    p.add_argument("--config", help="config file or name in configs/ (default: the paper's sizes)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument(
        "--python-loop",
        type=int,
        default=0,
        metavar="STEPS",
        help="also time the per-seed Python-loop version: STEPS env steps per seed after each timed chunk",
    )
    p.add_argument("--hlo-dir", help="write each row's optimized HLO here (gzipped text)")
    p.add_argument("--floor", action="store_true", help="also report XLA's cost analysis against the device")
    p.add_argument(
        "--together",
        metavar="DIR:N",
        help="one of N copies started at once: time only once all N have compiled (marks kept in DIR)",
    )
    p.add_argument("--turns", metavar="FILE", help="time only while holding an exclusive lock on FILE")
    p.add_argument(
        "--methods",
        help="comma-separated methods: time them in one program against one program each, and the "
        "method axis's cost (see above)",
    )
    args = p.parse_args(argv)
    if args.methods:
        return compare_methods(args)

    together = together_spec(args.together) if args.together else None
    device = jax.devices()[0]
    peaks = device_peaks() if args.floor else {}
    if peaks:
        print(json.dumps({"benchmark": "device_peaks", "device": device.device_kind, **peaks}), flush=True)
    rows = []
    for n in [int(s) for s in args.seeds.split(",")]:
        cfg = benchmark_config(args, n, [])
        try:
            ready = start_together(*together, f"{n}seeds") if together else None
            if args.turns:
                ready = take_turn(args.turns)
            result = measure(
                cfg, args.repeats, args.python_loop, hlo_path=_hlo_path(args, f"{n}seeds"), ready=ready
            )
        except config_lib.ConfigError as e:
            print(f"seeds={n}: skipped: {e}", file=sys.stderr)
            continue
        row = {
            "benchmark": "full_training_step",
            "env": args.env,
            "seeds": n,
            "device": device.device_kind,
            "platform": device.platform,
            "chunk_steps": args.chunk,
            "buffer_capacity": args.capacity,
            "hidden_sizes": list(cfg.forward.hidden_sizes),
            "batch_size": cfg.batch_size,
            "command": " ".join(["python", *sys.argv]),
            "overrides": args.set,
            "xla_flags": os.environ.get("XLA_FLAGS", ""),
            "copies_at_once": together[1] if together else 1,
            "versions": versions(),
            **result,
        }
        if device.platform == "cpu":
            # What `train` sizes its chunks by on a CPU, beside what the step took.
            row["estimated_step_ms"] = 1e3 * runner.step_seconds_estimate(Trainer(cfg))
        if args.floor:
            work = cost(cfg)
            floor_s = max(
                work["flops_per_step"] / peaks["matmul_flops_per_s"],
                work["bytes_per_step"] / peaks["copy_bytes_per_s"],
            )
            row["floor"] = {
                **work,
                "floor_ms_per_step": 1e3 * floor_s,
                "fraction_of_floor": floor_s / (result["step_ms"] / 1e3),
            }
        rows.append(row)
        print(json.dumps(row), flush=True)

    print(
        f"\n{'seeds':>6} {'compile s':>10} {'ms/step':>9} {'seed-steps/s':>13} {'kernels':>8} {'MB/seed':>8}"
        f"   ({device.device_kind})"
    )
    for r in rows:
        mb = r.get("state_mb_per_seed", float("nan")) + r.get("temp_mb_per_seed", float("nan"))
        line = (
            f"{r['seeds']:>6} {r['compile_s']:>10.1f} {r['step_ms']:>9.3f} {r['seed_steps_per_s']:>13,.0f}"
            f" {r['kernels_per_step']:>8.0f} {mb:>8.1f}"
        )
        if "python_loop" in r:
            loop, ratio = r["python_loop"]["seed_steps_per_s"], r["speedup_over_python_loop"]
            turns = r.get("speedup_turns", [ratio])
            line += f"   python loop {loop:,.0f} ({ratio:.1f}x; turns {min(turns):.2f}x to {max(turns):.2f}x)"
        if "floor" in r:
            f = r["floor"]
            line += (
                f"   {f['flops_per_step'] / 1e9:.2f} GFLOP, {f['bytes_per_step'] / 1e6:.0f} MB per step;"
                f" floor {f['floor_ms_per_step']:.3f} ms ({100 * f['fraction_of_floor']:.0f}% of the time)"
            )
        print(line)
        print(f"{'':>6} kernels per step: {_kinds_line(r['kernels_per_step_by_kind'])}")
        print(f"{'':>6} by stage: {_kinds_line(r['kernels_per_step_by_scope'], top=8)}")
    return 0


def _kinds_line(kinds: dict[str, float], top: int = 6) -> str:
    shown = ", ".join(f"{k} {v:,.0f}" for k, v in list(kinds.items())[:top])
    rest = sum(list(kinds.values())[top:])
    return shown + (f", other {rest:,.0f}" if rest else "")


if __name__ == "__main__":
    sys.exit(main())
