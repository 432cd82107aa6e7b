"""Env steps per second of one env alone (uniform random actions, a batch vmapped, a scan jitted).

    python benchmarks/env_step.py --env antmaze_4way --batch 1,10,100 --steps 200

One JSON line per measurement, then a table. Physics steps per second = env steps x n_substeps.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time

import jax

import envs
from arl_jax.run.host import versions


def measure(env: envs.Env, batch: int, steps: int, repeats: int) -> dict:
    @jax.jit
    def run(state, key):
        def body(s, k):
            a = jax.random.uniform(k, (batch, env.action_size), minval=-1.0, maxval=1.0)
            return jax.vmap(env.step)(s, a), None

        return jax.lax.scan(body, state, jax.random.split(key, steps))[0]

    state = jax.vmap(env.sample_valid_state)(jax.random.split(jax.random.PRNGKey(0), batch))
    t0 = time.perf_counter()
    compiled = run.lower(state, jax.random.PRNGKey(1)).compile()
    compile_s = time.perf_counter() - t0
    state = jax.block_until_ready(compiled(state, jax.random.PRNGKey(1)))
    times = []
    for i in range(repeats):
        t0 = time.perf_counter()
        state = jax.block_until_ready(compiled(state, jax.random.PRNGKey(2 + i)))
        times.append(time.perf_counter() - t0)
    median = sorted(times)[len(times) // 2]
    return {
        "compile_s": compile_s,
        "step_us": 1e6 * median / steps,
        "env_steps_per_s": batch * steps / median,
        "physics_steps_per_s": batch * steps * env.n_substeps / median,
    }


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--env", default="maze2d_1way", help=f"one of {', '.join(envs.names())}")
    p.add_argument("--batch", default="1,10,100", help="comma-separated batch sizes")
    p.add_argument("--steps", type=int, default=200, help="env steps per timed call")
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument(
        "--physics", default="default", help="physics options, e.g. substeps=2,integrator=implicitfast"
    )
    args = p.parse_args(argv)
    env = envs.make(args.env, envs.PhysicsOptions.parse(args.physics))
    device = jax.devices()[0]
    rows = []
    for batch in [int(b) for b in args.batch.split(",")]:
        row = {
            "benchmark": "env_step",
            "env": args.env,
            "batch": batch,
            "physics": dataclasses.asdict(env.options),
            "device": device.device_kind,
            "platform": device.platform,
            "command": " ".join(["python", *sys.argv]),
            "versions": versions(),
            **measure(env, batch, args.steps, args.repeats),
        }
        rows.append(row)
        print(json.dumps(row), flush=True)
    header = f"{'batch':>6} {'compile s':>10} {'us/step':>9} {'env steps/s':>12} {'physics/s':>11}"
    print(f"\n{header}   ({device.device_kind})")
    for r in rows:
        print(
            f"{r['batch']:>6} {r['compile_s']:>10.1f} {r['step_us']:>9.1f} {r['env_steps_per_s']:>12,.0f}"
            f" {r['physics_steps_per_s']:>11,.0f}"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
