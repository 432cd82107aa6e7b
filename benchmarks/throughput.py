"""Seed-steps per second of the full training step, for several seed counts.

The full step is everything a training run compiles: env step, phase logic,
buffer writes, relabeling, and the SAC (forward and reset), RND and
discriminator updates. Compile time is reported separately. Prints one JSON
line per measurement and a table at the end.

    python benchmarks/throughput.py --env maze2d_1way --seeds 1,10,100
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import jax

from arl_jax import config as config_lib
from arl_jax.runner import check_memory, reduce_chunk, versions
from arl_jax.trainer import Trainer


def measure(cfg: config_lib.Config, repeats: int) -> dict:
    trainer = Trainer(cfg)
    check_memory(trainer, jax.devices()[0])
    state = trainer.init_all()
    jax.block_until_ready(state)

    def run(s):
        s, metrics = jax.vmap(trainer.chunk)(s)
        return s, reduce_chunk(metrics)

    run_chunk = jax.jit(run, donate_argnums=0)
    t0 = time.perf_counter()
    compiled = run_chunk.lower(state).compile()
    compile_s = time.perf_counter() - t0
    state, m = compiled(state)  # first call: allocation and warm-up
    jax.block_until_ready((state, m))
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        state, m = compiled(state)
        jax.block_until_ready((state, m))
        times.append(time.perf_counter() - t0)
    times.sort()
    median = times[len(times) // 2]
    return {
        "compile_s": compile_s,
        "chunk_s_median": median,
        "step_ms": 1e3 * median / cfg.chunk_steps,
        "seed_steps_per_s": cfg.seeds * cfg.chunk_steps / median,
    }


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--env", default="maze2d_1way")
    p.add_argument("--seeds", default="1,10,100", help="comma-separated seed counts")
    p.add_argument("--chunk", type=int, default=200, help="steps per compiled chunk")
    p.add_argument("--repeats", type=int, default=5, help="timed chunks per seed count (median)")
    p.add_argument("--capacity", type=int, default=200_000, help="buffer capacity per seed and role")
    p.add_argument("--config", help="config file or name in configs/ (default: the paper's sizes)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    args = p.parse_args(argv)

    device = jax.devices()[0]
    rows = []
    for n in [int(s) for s in args.seeds.split(",")]:
        cfg = config_lib.load(
            args.config,
            args.set,
            env=args.env,
            seeds=n,
            chunk_steps=args.chunk,
            eval_every=args.chunk,
            steps=max(args.capacity, args.chunk),
            warmup_steps=0,
            buffer={"capacity": args.capacity},
        )
        try:
            result = measure(cfg, args.repeats)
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
            "versions": versions(),
            **result,
        }
        rows.append(row)
        print(json.dumps(row), flush=True)

    print(f"\n{'seeds':>6} {'compile s':>10} {'ms/step':>9} {'seed-steps/s':>13}   ({device.device_kind})")
    for r in rows:
        print(f"{r['seeds']:>6} {r['compile_s']:>10.1f} {r['step_ms']:>9.3f} {r['seed_steps_per_s']:>13,.0f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
